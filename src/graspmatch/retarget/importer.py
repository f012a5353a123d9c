"""``graspmatch db import ycb-affordance``: build a database of retargeted human grasps.

For every grasp pickle (:mod:`graspmatch.retarget.ycb_affordance`) whose YCB mesh is found, the
ManoHand grasp is retargeted to our hand (:class:`graspmatch.retarget.core.Retargeter`) and
written as a normal database record named ``<object id>__<grasp file stem>``:

* contacts exactly as ``graspmatch db add`` records them (the potential contact points within
  5 mm, at their nearest surface points with those points' normals; alignment triangle the
  largest), found by :func:`graspmatch.database.add.find_contacts`;
* ``grasp_type`` ``feix_<k>``, the dataset's Feix taxonomy index ``k`` (the dataset gives the
  index, not the name);
* ``region``: the part of the surface near the hand, a sphere around the recorded contacts
  (centre their centroid, radius the farthest contact's distance plus :data:`REGION_MARGIN_M`),
  so that a handle grasp's region is the handle and not the whole skillet;
* ``hand``: the size fitted to the ManoHand once;
* ``provenance``: the source file, the taxonomy index, and the retarget figures (keypoint RMS,
  fingertip error, contacts kept, max penetration, retarget IoU).

Grasps that cannot be imported (a corrupt pickle, no mesh for the object, a grasp the retarget
rejects) are skipped with their reason; the import goes on.  Re-running on the same inputs writes
the same records (every step is deterministic) and removes records of an earlier import that are
no longer produced.  Work is spread over ``processes`` worker processes, one object at a time.
"""

from __future__ import annotations

import hashlib
import json
import time
from collections import Counter
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from graspmatch.retarget.core import Retargeter, RetargetError, make_retargeter
from graspmatch.retarget.ycb_affordance import (
    GraspPickleError,
    SourceGrasp,
    check_models_folder,
    find_mesh,
    list_grasp_files,
    read_grasp_pickle,
)

SOURCE = "graspmatch db import ycb-affordance"
#: The region sphere reaches this far beyond the farthest contact [m].
REGION_MARGIN_M = 0.02
SUMMARY_FILE = "import_summary.json"
#: Smallest alignment triangle the synthesis accepts (``graspmatch.align``: 0.1 cm^2) [m^2].
MIN_TRIANGLE_AREA_M2 = 1e-5


@dataclass(frozen=True)
class ImportRow:
    """One grasp's outcome: ``imported`` (with figures) or ``skipped`` (with the reason)."""

    name: str
    source: str
    status: str
    reason: str = ""
    figures: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class ImportSummary:
    """What an import did."""

    out: Path
    rows: tuple[ImportRow, ...]
    seconds: float
    processes: int
    hand: dict[str, Any]
    #: CPU time of the per-object work summed over the workers [s] (independent of other load)
    cpu_seconds: float = 0.0

    @property
    def imported(self) -> list[ImportRow]:
        return [r for r in self.rows if r.status == "imported"]

    @property
    def skipped(self) -> list[ImportRow]:
        return [r for r in self.rows if r.status == "skipped"]

    def skip_reasons(self) -> Counter[str]:
        """Skipped grasps by reason kind (the reason up to its first colon or parenthesis)."""
        return Counter(_reason_kind(r.reason) for r in self.skipped)

    def medians(self) -> dict[str, float]:
        out = {}
        for key in ("keypoint_rms_mm", "fingertip_error_mm", "max_penetration_mm", "retarget_iou", "contacts"):
            vals = [r.figures[key] for r in self.imported if r.figures.get(key) is not None]
            if vals:
                out[key] = float(np.median(vals))
        return out

    def to_json(self) -> dict[str, Any]:
        return {
            "format": "graspmatch.import_summary",
            "source": SOURCE,
            "seconds": round(self.seconds, 2),
            "cpu_seconds": round(self.cpu_seconds, 2),
            "processes": self.processes,
            "hand": self.hand,
            "imported": len(self.imported),
            "skipped": len(self.skipped),
            "skip_reasons": dict(self.skip_reasons()),
            "medians": self.medians(),
            "grasps": [r.__dict__ for r in self.rows],
        }


def _reason_kind(reason: str) -> str:
    """A reason without its particulars (numbers, lists in parentheses, folder names)."""
    import re

    if reason.startswith("mesh not found"):
        return "mesh not found"
    return re.sub(r"\d+(\.\d+)?", "N", reason.split(" (")[0]).strip()


# --------------------------------------------------------------------------------------------
# the per-object work (runs in worker processes)
# --------------------------------------------------------------------------------------------

_WORKER: dict[str, Any] = {}


def _init_worker(rt: Retargeter) -> None:
    _WORKER["rt"] = rt


def _record_payload(rt: Retargeter, obj, g: SourceGrasp, res) -> dict[str, Any]:
    from graspmatch.database.add import find_contacts
    from graspmatch.database.record import largest_triangle

    found = find_contacts(obj, rt.hand, res.q, res.T_object_hand)
    P = np.asarray(found.positions)
    c = P.mean(axis=0)
    radius = float(np.linalg.norm(P - c, axis=1).max() + REGION_MARGIN_M)
    return {
        "ids": [int(i) for i in found.ids],
        "positions": P.tolist(),
        "normals": np.asarray(found.normals).tolist(),
        "triangle": list(largest_triangle(found.ids, P)),
        "max_contact_penetration_m": round(found.max_penetration_m, 6),
        "region": {"name": "near the hand", "sphere": {"center": c.tolist(), "radius": radius}},
        "T_object_hand": np.asarray(res.T_object_hand).tolist(),
        "q": np.asarray(res.q).tolist(),
    }


def _process_object(
    task: tuple[str, str, list[SourceGrasp], bool],
) -> tuple[float, list[tuple[SourceGrasp, str, Any]], bytes | None]:
    """Retarget every grasp of one object: (CPU seconds, [(grasp, "ok", (figures, payload)) or
    (grasp, "skip", reason)], the bytes to store for its mesh or None when nothing imported)."""
    c0 = time.process_time()
    return _object_items(task, c0)


def _object_items(
    task: tuple[str, str, list[SourceGrasp], bool], c0: float
) -> tuple[float, list[tuple[SourceGrasp, str, Any]], bytes | None]:
    import warnings

    from graspmatch.errors import GraspmatchError
    from graspmatch.objects import load_object
    from graspmatch.retarget.contactmap import object_samples

    object_id, mesh_path, grasps, with_iou = task
    rt: Retargeter = _WORKER["rt"]
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            obj = load_object(mesh_path, units="m", up="+z", name=object_id)
    except GraspmatchError as e:
        return time.process_time() - c0, [(g, "skip", f"mesh does not load: {e}") for g in grasps], None
    samples = object_samples(obj.mesh) if with_iou else None
    out: list[tuple[SourceGrasp, str, Any]] = []
    for g in grasps:
        try:
            res = rt.retarget(obj, g.T_object_palm, g.dofs, samples)
        except RetargetError as e:
            out.append((g, "skip", f"cannot be retargeted: {e}"))
            continue
        payload = _record_payload(rt, obj, g, res)
        P = {i: np.asarray(p) for i, p in zip(payload["ids"], payload["positions"], strict=True)}
        a, b, c = (P[i] for i in payload["triangle"])
        area = 0.5 * float(np.linalg.norm(np.cross(b - a, c - a)))
        if area < MIN_TRIANGLE_AREA_M2:
            out.append(
                (
                    g,
                    "skip",
                    f"cannot be retargeted: its contacts span no alignment triangle "
                    f"(largest {area * 1e4:.3f} cm^2, alignment needs {MIN_TRIANGLE_AREA_M2 * 1e4:.1f})",
                )
            )
            continue
        out.append((g, "ok", (res.figures(), payload)))
    mesh_bytes = _stored_mesh_bytes(Path(mesh_path)) if any(st == "ok" for _, st, _ in out) else None
    return time.process_time() - c0, out, mesh_bytes


# --------------------------------------------------------------------------------------------
# the import
# --------------------------------------------------------------------------------------------


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _stored_mesh_bytes(src: Path) -> bytes:
    """The bytes the database keeps for a source mesh: a PLY as binary PLY of its vertex
    positions and triangles (the same mesh when loaded, read 2-3x faster than YCB's ASCII PLY),
    any other format as it is."""
    if src.suffix.lower() != ".ply":
        return src.read_bytes()
    import trimesh

    raw = trimesh.load(str(src), process=False)
    if not isinstance(raw, trimesh.Trimesh):
        return src.read_bytes()
    mesh = trimesh.Trimesh(vertices=np.asarray(raw.vertices), faces=np.asarray(raw.faces), process=False)
    return bytes(mesh.export(file_type="ply", encoding="binary"))


def _copy_mesh(root: Path, src: Path, object_id: str, data: bytes | None = None) -> str:
    dest = root / "meshes" / f"{object_id}{src.suffix.lower()}"
    data = _stored_mesh_bytes(src) if data is None else data
    if not dest.exists() or _sha(dest) != hashlib.sha256(data).hexdigest():
        tmp = dest.with_name(dest.name + ".tmp")
        tmp.write_bytes(data)
        tmp.replace(dest)
    return dest.relative_to(root).as_posix()


def import_ycb_affordance(
    grasps: str | Path,
    models: str | Path,
    hand: str | Path,
    out: str | Path,
    *,
    processes: int = 2,
    with_iou: bool = True,
    progress: Callable[[str, int, int], None] | None = None,
    retargeter: Retargeter | None = None,
) -> ImportSummary:
    """Import YCB-Affordance grasps into the database folder ``out`` (see the module docstring).

    Args:
        grasps: folder of grasp pickles.
        models: folder of YCB meshes (``<id>.ply`` or ``<id>/google_16k/nontextured.ply``).
        hand: GraspIt! ManoHand folder (``ManoHand.xml`` in it or in its ``raw/``).
        out: database folder (created if absent).
        processes: worker processes (1: in this process).
        with_iou: compute each grasp's retarget IoU (20,000 object samples).
        progress: callback(item, done, total) after each object.
        retargeter: a prepared :class:`Retargeter` (default: made from ``hand``).

    Raises:
        GraspPickleError / InputFileError / HandFolderError: a wrong folder (no pickles, no
            meshes, not a ManoHand folder), naming it.
        DatabaseError: ``out`` exists and is not a graspmatch database.
    """
    from graspmatch import __version__
    from graspmatch.database.add import DEFAULT_CONTACT_DISTANCE_M
    from graspmatch.database.record import GraspRecord, RecordContact, RecordHand, RecordObject, save_record
    from graspmatch.database.store import DB_FORMAT, write_database_meta
    from graspmatch.errors import DatabaseError
    from graspmatch.hand.model import HandModel

    t0 = time.perf_counter()
    files = list_grasp_files(grasps)
    models_dir = check_models_folder(models)
    rt = retargeter if retargeter is not None else make_retargeter(hand)
    root = Path(out).expanduser()
    meta_path = root / "database.json"
    meta: dict[str, Any] = {}
    if meta_path.exists():
        try:
            meta = json.loads(meta_path.read_text())
        except (OSError, json.JSONDecodeError):
            meta = {}
        if not isinstance(meta, dict) or meta.get("format") != DB_FORMAT:
            raise DatabaseError(f"{meta_path}: not a graspmatch database file; choose another --out")
    elif root.exists() and any(root.iterdir()):
        raise DatabaseError(f"{root}: exists and is not a graspmatch database (no database.json); choose another --out")

    rows: list[ImportRow] = []
    by_object: dict[str, list[SourceGrasp]] = {}
    for f in files:
        try:
            g = read_grasp_pickle(f, rt.source.n_dofs)
        except GraspPickleError as e:
            rows.append(ImportRow(f.stem, str(f), "skipped", f"corrupt grasp file: {e.problem}"))
            continue
        by_object.setdefault(g.object_id, []).append(g)
    tasks = []
    for oid in sorted(by_object):
        mesh = find_mesh(models_dir, oid)
        if mesh is None:
            rows += [
                ImportRow(
                    g.record_name,
                    str(g.path),
                    "skipped",
                    f"mesh not found: no {oid}.ply or {oid}/google_16k/nontextured.ply in {models_dir}",
                )
                for g in by_object[oid]
            ]
            continue
        tasks.append((oid, str(mesh), by_object[oid], with_iou))

    results: list[tuple[str, list[tuple[SourceGrasp, str, Any]], bytes | None]] = []
    total = len(tasks)
    cpu = 0.0
    if processes <= 1 or total <= 1:
        _init_worker(rt)
        outputs = map(_process_object, tasks)
        pool = None
    else:
        pool = ProcessPoolExecutor(max_workers=processes, initializer=_init_worker, initargs=(rt,))
        outputs = pool.map(_process_object, tasks)
    try:
        for i, (t, (c, r, b)) in enumerate(zip(tasks, outputs, strict=True)):
            results.append((t[1], r, b))
            cpu += c
            if progress:
                progress(t[0], i + 1, total)
    finally:
        if pool is not None:
            pool.shutdown()

    # write
    write_database_meta(root, str(meta.get("name") or root.resolve().name), list(meta.get("order", [])))
    names = HandModel().contact_names
    hp = rt.size.params
    written: set[str] = set()
    for mesh_path, items, mesh_bytes in results:
        mesh_rel = None
        for g, status, payload in items:
            if status != "ok":
                rows.append(ImportRow(g.record_name, str(g.path), "skipped", str(payload)))
                continue
            figures, rec = payload
            if mesh_rel is None:
                mesh_rel = _copy_mesh(root, Path(mesh_path), g.object_id, mesh_bytes)
            contacts = [
                RecordContact(id=i, name=names[i], position=tuple(p), normal=tuple(n))  # type: ignore[arg-type]
                for i, p, n in zip(rec["ids"], rec["positions"], rec["normals"], strict=True)
            ]
            record = GraspRecord(
                name=g.record_name,
                object=RecordObject(mesh=mesh_rel, units="m", up="+z"),
                region=rec["region"],
                hand=RecordHand(length_m=hp.length_m, breadth_m=hp.breadth_m, side="right"),
                T_object_hand=rec["T_object_hand"],
                joint_angles=HandModel.angles_to_dict(np.asarray(rec["q"])),
                contacts=contacts,
                alignment_triangle=tuple(rec["triangle"]),  # type: ignore[arg-type]
                grasp_type=f"feix_{g.taxonomy}" if g.taxonomy is not None else "unknown",
                provenance={
                    "source": SOURCE,
                    "dataset": "YCB-Affordance (Corona et al., CVPR 2020), research use only",
                    "source_file": str(g.path),
                    "object_id": g.object_id,
                    "feix_taxonomy_index": g.taxonomy,
                    "source_hand": rt.source.name,
                    "method": "ManoHand keypoints fitted by bounded least squares, fingers that touched closed "
                    "by the refinement IK; contacts: potential contact points within the contact distance of "
                    "the surface; normals of the nearest object points",
                    "contact_distance_m": DEFAULT_CONTACT_DISTANCE_M,
                    "max_contact_penetration_m": rec["max_contact_penetration_m"],
                    "region": f"sphere around the contacts, radius farthest contact + {REGION_MARGIN_M * 100:.0f} cm",
                    "retarget": figures,
                    "graspmatch_version": __version__,
                },
            )
            save_record(record, root / "records" / f"{g.record_name}.json")
            written.add(g.record_name)
            rows.append(ImportRow(g.record_name, str(g.path), "imported", "", figures))
    # records of an earlier import that this one did not produce
    for f in sorted((root / "records").glob("*.json")):
        if f.stem in written:
            continue
        try:
            prov = json.loads(f.read_text()).get("provenance", {})
        except (OSError, json.JSONDecodeError):
            continue
        if isinstance(prov, dict) and prov.get("source") == SOURCE:
            f.unlink()
    kept = [n for n in meta.get("order", []) if (root / "records" / f"{n}.json").exists() and n not in written]
    write_database_meta(root, str(meta.get("name") or root.resolve().name), kept + sorted(written))
    rows.sort(key=lambda r: r.name)
    hand_info = {
        "source": rt.source.name,
        "folder": str(Path(hand).expanduser().resolve()),
        "length_m": round(hp.length_m, 5),
        "breadth_m": round(hp.breadth_m, 5),
        "rest_fit_rms_mm": round(rt.size.rms_m * 1000, 3),
    }
    summary = ImportSummary(root, tuple(rows), time.perf_counter() - t0, max(1, processes), hand_info, cpu)
    data = summary.to_json()
    data.pop("seconds")
    data.pop("cpu_seconds")  # the summary file is deterministic; the time is reported on the console
    (root / SUMMARY_FILE).write_text(json.dumps(data, indent=1) + "\n")
    return summary
