"""A ``graspmatch synthesize --out DIR`` folder, as the viewer reads it.

The viewer shows exactly the files ``synthesize`` wrote (``grasps.json``, ``grasp_NN.glb``); the
only thing it computes is the region's face selection, which the page cannot (region specs are
evaluated by :mod:`graspmatch.region`), and which it hands over as ``_viewer/region.json``::

    {"spec": {...}, "name": "neck" | null, "faces": [i, ...], "n_faces": F, "error": null}

``faces`` index the triangles of the object node of every GLB (the object mesh the pipeline used,
written with its faces in order); ``error`` says why the selection could not be computed (then
``faces`` is empty and the page says so instead of failing).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import Any

from graspmatch.errors import GraspFileError, GraspmatchError, InputFileError

#: The file name ``synthesize --out`` writes the results to.
GRASPS_JSON = "grasps.json"

#: What ``format`` in grasps.json must say (graspmatch.grasp.GRASPS_FORMAT; not imported: the
#: folder check stays light).
GRASPS_FORMAT = "graspmatch.grasps"

#: The page's name for the region selection (served by the server, embedded by the export).
REGION_JSON = "_viewer/region.json"


def _plain_name(value: object) -> bool:
    """True if ``value`` is a bare file name (no folder part), safe to serve from the folder."""
    if not isinstance(value, str) or not value:
        return False
    p = PurePosixPath(value)
    return len(p.parts) == 1 and value not in (".", "..") and "\\" not in value


@dataclass(frozen=True)
class ResultFolder:
    """A validated result folder.

    Attributes:
        root: the folder.
        data: parsed ``grasps.json``.
        files: names of the files the page may read from the folder (``grasps.json`` and the GLBs).
        region: the region selection (see the module docstring), or None without a region.
    """

    root: Path
    data: dict[str, Any]
    files: tuple[str, ...]
    region: dict[str, Any] | None

    @property
    def name(self) -> str:
        """The object's name (for titles)."""
        return str(self.data.get("object", {}).get("name") or self.root.name)

    def read(self, name: str) -> bytes:
        """Bytes of one of :attr:`files`, or of :data:`REGION_JSON`.

        Raises:
            FileNotFoundError: for any other name.
        """
        if name == REGION_JSON:
            return region_json_bytes(self.region)
        if name not in self.files:
            raise FileNotFoundError(name)
        return (self.root / name).read_bytes()


def region_json_bytes(region: dict[str, Any] | None) -> bytes:
    """``_viewer/region.json`` as served and embedded (``null`` without a region)."""
    return json.dumps(region, separators=(",", ":")).encode("utf-8")


def region_selection(root: Path, obj_ref: dict[str, Any]) -> dict[str, Any] | None:
    """The face selection of ``obj_ref["region"]`` on the folder's object mesh (see module doc).

    Returns None when the object has no region.  Problems (an invalid spec, a part mesh that is
    not found, a region that selects nothing) are reported in ``"error"``, not raised.
    """
    spec = obj_ref.get("region")
    if spec is None:
        return None
    from graspmatch.objects import load_object
    from graspmatch.region import region_from_dict

    out: dict[str, Any] = {
        "spec": spec,
        "name": spec.get("name") if isinstance(spec, dict) else None,
        "faces": [],
        "n_faces": 0,
        "error": None,
    }
    try:
        region = region_from_dict(spec, f"{root / GRASPS_JSON}: object.region", base_dir=root)
        mesh_path = root / str(obj_ref.get("path", "object.ply"))
        obj = load_object(mesh_path, units=str(obj_ref.get("units", "m")), up=str(obj_ref.get("up", "auto")))
        mask = region.face_mask(obj)
    except GraspmatchError as e:
        out["error"] = str(e)
        return out
    out["faces"] = [int(i) for i in mask.nonzero()[0]]
    out["n_faces"] = len(mask)
    return out


def load_result_folder(path: str | Path) -> ResultFolder:
    """Read and check a ``synthesize --out`` folder.

    Raises:
        InputFileError: the folder or its grasps.json is missing.
        GraspFileError: grasps.json is not a graspmatch result, holds no ranked grasp, or names a
            GLB file that is missing.
    """
    root = Path(path)
    if not root.is_dir():
        raise InputFileError(root, "no such folder (expected the --out folder of `graspmatch synthesize`)")
    gj = root / GRASPS_JSON
    if not gj.is_file():
        raise InputFileError(gj, "not found: this is not a `graspmatch synthesize --out` folder")
    try:
        data = json.loads(gj.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise GraspFileError(gj, f"cannot be read as JSON: {e}") from None
    if not isinstance(data, dict) or data.get("format") != GRASPS_FORMAT:
        got = data.get("format") if isinstance(data, dict) else type(data).__name__
        raise GraspFileError(gj, f"format is {got!r}, not {GRASPS_FORMAT!r} (written by `graspmatch synthesize --out`)")
    from graspmatch._checks import check_version
    from graspmatch.grasp import VERSION as GRASP_VERSION

    check_version(data, GRASP_VERSION, "grasps file", lambda problem: GraspFileError(gj, problem))
    grasps = data.get("grasps")
    if not isinstance(grasps, list) or not grasps:
        raise GraspFileError(gj, "holds no ranked grasp (the 'grasps' list is empty or missing)")
    from graspmatch.grasp import load_grasps

    load_grasps(gj)  # every grasp validates as the grasp model (GraspFileError names the field)
    files = [GRASPS_JSON]
    for i, g in enumerate(grasps):
        glb = g.get("glb") if isinstance(g, dict) else None
        if not isinstance(glb, str) or not _plain_name(glb):
            raise GraspFileError(gj, f"grasps[{i}].glb must name a GLB file in the folder, got {glb!r}")
        if not (root / glb).is_file():
            raise GraspFileError(gj, f"grasps[{i}] names {glb}, which is not in {root}")
        for key in ("rank", "pose", "quality", "contacts"):
            if key not in g:
                raise GraspFileError(gj, f"grasps[{i}] has no {key!r}")
        files.append(glb)
    obj_ref = data.get("object")
    if not isinstance(obj_ref, dict):
        raise GraspFileError(gj, "has no 'object' section")
    return ResultFolder(root=root, data=data, files=tuple(dict.fromkeys(files)), region=region_selection(root, obj_ref))
