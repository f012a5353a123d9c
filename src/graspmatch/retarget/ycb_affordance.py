"""Reading YCB-Affordance (Corona et al., CVPR 2020) grasp files and finding their YCB meshes.

A grasp is a Python pickle (``pickle.load(f, encoding="latin1")``) of a dict with ``body`` (the
path the object was loaded from in GraspIt!; the object id is ``body.split('/')[-3]``), ``pose``
= [x, y, z, qx, qy, qz, qw] (metres; the ManoHand's palm frame in the object's YCB frame), ``dofs``
(16 radians for GraspIt!'s ``ManoHand.xml``) and ``taxonomy`` (the dataset's Feix grasp type
index).  Other fields (``mano_*``, ``contacts``, ...) are not used.

Pickles can run code when loaded, so they are read with an unpickler that only builds plain
Python values and NumPy arrays/scalars (:class:`_DataUnpickler`); anything else is refused as an
unsupported pickle.
"""

from __future__ import annotations

import pickle
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from graspmatch.errors import InputFileError

FloatArray = NDArray[np.float64]

#: Classes a grasp pickle may contain (NumPy's array and scalar reconstruction).
_ALLOWED = {
    ("numpy.core.multiarray", "_reconstruct"),
    ("numpy._core.multiarray", "_reconstruct"),
    ("numpy.core.multiarray", "scalar"),
    ("numpy._core.multiarray", "scalar"),
    ("numpy", "ndarray"),
    ("numpy", "dtype"),
    ("copy_reg", "_reconstructor"),
    ("copyreg", "_reconstructor"),
    ("__builtin__", "object"),
    ("builtins", "object"),
    ("_codecs", "encode"),  # bytes in protocol-2 pickles written by Python 3
}


class GraspPickleError(InputFileError):
    """A YCB-Affordance grasp file cannot be read or lacks a field."""


class _DataUnpickler(pickle.Unpickler):
    def find_class(self, module: str, name: str):
        if (module, name) in _ALLOWED:
            return super().find_class(module, name)
        raise pickle.UnpicklingError(f"refusing to load {module}.{name}")


@dataclass(frozen=True)
class SourceGrasp:
    """One grasp of the dataset.

    Attributes:
        path: the pickle file.
        object_id: YCB object id, e.g. ``006_mustard_bottle``.
        T_object_palm: (4, 4) the ManoHand's palm frame in the object frame [m].
        dofs: (16,) ManoHand DOF values [rad].
        taxonomy: the dataset's Feix grasp type index (None if absent).
    """

    path: Path
    object_id: str
    T_object_palm: FloatArray
    dofs: FloatArray
    taxonomy: int | None

    @property
    def record_name(self) -> str:
        """``<object id>__<grasp file stem>``."""
        return f"{self.object_id}__{self.path.stem}"


def read_grasp_pickle(path: str | Path, n_dofs: int = 16) -> SourceGrasp:
    """Read one grasp file; GraspPickleError names the file and the problem."""
    from scipy.spatial.transform import Rotation

    p = Path(path)
    try:
        with p.open("rb") as f:
            data = _DataUnpickler(f, encoding="latin1").load()
    except OSError as e:
        raise GraspPickleError(p, f"cannot read the grasp file ({e.strerror or e})") from None
    except Exception as e:  # any unpickling failure: truncated, garbage, refused class
        raise GraspPickleError(p, f"not a readable grasp pickle ({type(e).__name__}: {e})") from None
    if not isinstance(data, dict):
        raise GraspPickleError(p, f"holds a {type(data).__name__}, not a grasp dict")
    for key in ("body", "pose", "dofs"):
        if key not in data:
            raise GraspPickleError(p, f"has no '{key}' field")
    body = str(data["body"]).replace("\\", "/").split("/")
    if len(body) < 3 or not body[-3]:
        raise GraspPickleError(p, f"'body' {data['body']!r} does not name an object (.../<id>/google_16k/...)")
    try:
        pose = np.asarray(data["pose"], dtype=np.float64).reshape(-1)
        dofs = np.asarray(data["dofs"], dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise GraspPickleError(p, "'pose' and 'dofs' must be lists of numbers") from None
    if pose.shape != (7,) or not np.isfinite(pose).all():
        raise GraspPickleError(p, f"'pose' must be 7 finite numbers (x y z qx qy qz qw), got {pose.size}")
    if dofs.shape != (n_dofs,) or not np.isfinite(dofs).all():
        raise GraspPickleError(p, f"'dofs' must be {n_dofs} finite numbers, got {dofs.size}")
    qn = np.linalg.norm(pose[3:])
    if not 0.5 < qn < 2.0:
        raise GraspPickleError(p, f"'pose' quaternion has norm {qn:.3g}, not about 1")
    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat(pose[3:] / qn).as_matrix()
    T[:3, 3] = pose[:3]
    tax = data.get("taxonomy")
    try:
        taxonomy = None if tax is None else int(tax)
    except (TypeError, ValueError):
        taxonomy = None
    return SourceGrasp(p, body[-3], T, dofs, taxonomy)


def list_grasp_files(folder: str | Path) -> list[Path]:
    """The ``*.pickle`` files of a folder (sorted); GraspPickleError if there are none."""
    d = Path(folder).expanduser()
    if not d.is_dir():
        raise GraspPickleError(d, "no such folder (expected YCB-Affordance grasp pickles)")
    files = sorted(d.glob("*.pickle")) + sorted(d.glob("*.pkl"))
    if not files:
        raise GraspPickleError(d, "holds no YCB-Affordance grasp pickles (*.pickle)")
    return files


def find_mesh(models: str | Path, object_id: str) -> Path | None:
    """``DIR/<id>.ply`` or ``DIR/<id>/google_16k/nontextured.ply`` (the layouts of
    ``../shared/data/ycb`` and of the YCB download), or None."""
    d = Path(models)
    for cand in (d / f"{object_id}.ply", d / object_id / "google_16k" / "nontextured.ply"):
        if cand.is_file():
            return cand
    return None


def check_models_folder(models: str | Path) -> Path:
    """The models folder; InputFileError if it is missing or holds no mesh in either layout."""
    d = Path(models).expanduser()
    if not d.is_dir():
        raise InputFileError(d, "no such folder (expected YCB meshes)")
    if not any(d.glob("*.ply")) and not any(d.glob("*/google_16k/nontextured.ply")):
        raise InputFileError(d, "holds no YCB meshes (neither <id>.ply nor <id>/google_16k/nontextured.ply)")
    return d
