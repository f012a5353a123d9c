"""Leave-one-object-out evaluation against real human grasps (YCB-Affordance).

For each object of a database imported with ``graspmatch db import ycb-affordance``:

1. **Human maps.**  The object's human grasps are the source ManoHand grasps its records were
   retargeted from (each record's ``provenance.source_file``), posed with GraspIt!'s kinematics.
   Contact-map protocol (:mod:`graspmatch.retarget.contactmap`): 20,000 object-surface samples
   (seed 0); a sample is in a grasp's map when it lies within 5 mm of the posed hand's surface.
2. **Human reference.**  For each human grasp, the IoU with the nearest *other* human grasp of the
   same object; an object's reference is the median over its grasps (objects with one grasp have
   none).
3. **Synthesis without the object.**  :func:`graspmatch.synthesize` with the database minus that
   object's records (:class:`LeaveOutDatabase`: the E^w weights of Eq. 5 are recomputed without
   the held-out poses, so nothing of the object is left in them), and the same call with the
   built-in database beside it.
4. **Score.**  A synthesised grasp's score is its best IoU over the object's human grasps (our
   hand posed as synthesised); the object's score is the best of its top 3.

Reported per object and overall: both scores against the reference, whether each reaches it,
and the validity of the top 3 (Q > 0, penetration <= 5 mm, >= 3 contacts within 5 mm with the
thumb) and the synthesis times.
"""

from __future__ import annotations

import json
import statistics
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from graspmatch.database.record import GraspRecord
from graspmatch.database.store import Database, PoseFeatures, load_database, pose_epsilon, record_features
from graspmatch.errors import GraspmatchError, NoGraspError
from graspmatch.features import scaled
from graspmatch.params import Params

Progress = Callable[[str, float], None]

#: Validity of a synthesised grasp (the synthesis issue's rules).
MAX_PENETRATION_M = 0.005
CONTACT_ACHIEVED_M = 0.005
#: A grasp's palm "faces up" (the hand below the object) above this elevation [deg].
PALM_UP_DEG = 30.0


def object_of(record: GraspRecord) -> str:
    """The object a record grasps (``provenance.object_id``, else its mesh file's stem)."""
    oid = record.provenance.get("object_id")
    return str(oid) if oid else Path(record.object.mesh).stem


class LeaveOutWeights:
    """E^w weights of every pose with the Eq. 5 denominators split by object, so that the weights
    of a database without some objects are exact (the numerators, matches on the pose's own
    object region, do not depend on the other poses)."""

    def __init__(self, db: Database, params: Params) -> None:
        feats = db.pose_features(params)
        alpha = params.alpha_m_per_rad
        objects = [object_of(r) for r in db.records]
        self.names = db.names
        self.objects = np.array(objects)
        vals = [record_features(r).values for r in db.records]
        owner = np.concatenate([np.full(len(v), i) for i, v in enumerate(vals)])
        tree = cKDTree(np.concatenate([scaled(v, alpha) for v in vals]))
        self.features = feats
        self.num: list[np.ndarray] = []
        self.neighbour_objects: list[list[np.ndarray]] = []
        for i, (f, v) in enumerate(zip(feats, vals, strict=True)):
            eps = pose_epsilon(v, params)
            hits = tree.query_ball_point(scaled(v, alpha), eps)
            others = [owner[np.asarray(h, dtype=np.int64)] for h in hits]
            others = [o[o != i] for o in others]
            den = np.array([len(o) for o in others], dtype=float)
            self.num.append(f.weights * (den + params.weight_smoothing))
            self.neighbour_objects.append([self.objects[o] for o in others])
        self.smoothing = params.weight_smoothing

    def without(self, held_out: set[str]) -> list[tuple[int, PoseFeatures]]:
        """(index, features) of the poses not on ``held_out`` objects, weights recomputed."""
        out = []
        for i, f in enumerate(self.features):
            if self.objects[i] in held_out:
                continue
            den = np.array([np.count_nonzero(~np.isin(o, list(held_out))) for o in self.neighbour_objects[i]], float)
            out.append((i, PoseFeatures(f.values, self.num[i] / (den + self.smoothing), f.epsilon)))
        return out


class LeaveOutDatabase(Database):
    """A database without one object's records, with the weights recomputed without them."""

    def __init__(self, db: Database, weights: LeaveOutWeights, held_out: set[str]) -> None:
        kept = weights.without(held_out)
        super().__init__(db.root, [db.records[i] for i, _ in kept], name=f"{db.name} without {', '.join(held_out)}")
        self._objects = db._objects
        self._feats = [f for _, f in kept]

    def pose_features(
        self, params: Params | None = None, progress: Callable[[str], None] | None = None
    ) -> list[PoseFeatures]:
        return list(self._feats)


def _grasp_valid(g: dict[str, Any]) -> bool:
    ok = [c for c in g["contacts"] if c["achieved"] and abs(c["distance"]) <= CONTACT_ACHIEVED_M]
    return (
        g["quality"]["Q"] > 0
        and g["max_penetration_m"] <= MAX_PENETRATION_M
        and len(ok) >= 3
        and any(c["name"].startswith("thumb") for c in ok)
    )


def _hand_dir(db: Database, data_dir: Path | None) -> Path:
    summ = db.root / "import_summary.json"
    if summ.is_file():
        try:
            folder = json.loads(summ.read_text()).get("hand", {}).get("folder")
        except (OSError, json.JSONDecodeError):
            folder = None
        if folder and Path(folder).is_dir():
            return Path(folder)
    if data_dir is not None and (Path(data_dir) / "graspit_manohand").is_dir():
        return Path(data_dir) / "graspit_manohand"
    raise GraspmatchError(
        f"{db.root}: cannot find the ManoHand folder the database was imported with "
        "(import_summary.json names none; pass --data with graspit_manohand/)"
    )


def _source_file(rec: GraspRecord, data_dir: Path | None) -> Path | None:
    p = Path(str(rec.provenance.get("source_file", "")))
    if p.is_file():
        return p
    if data_dir is not None:
        alt = Path(data_dir) / "ycb_affordance" / "grasps" / p.name
        if alt.is_file():
            return alt
    return None


@dataclass(eq=False)
class _EvalContext:
    """What every object's evaluation reads (built once; the forked workers inherit it)."""

    human: Database
    builtin: Database
    weights: LeaveOutWeights
    groups: dict[str, list[GraspRecord]]
    src_hand: Any
    data_dir: Path | None
    seed: int
    poses: int
    synth_jobs: int | None


_CTX: _EvalContext | None = None


def _object_work(oid: str) -> dict[str, Any]:
    assert _CTX is not None
    return _evaluate_object(_CTX, oid)


def evaluate_human_database(
    database: str | Path = "ycb-affordance",
    *,
    data_dir: Path | None = None,
    seed: int = 0,
    poses: int = 5,
    objects: list[str] | None = None,
    progress: Progress | None = None,
    jobs: int | None = None,
) -> dict[str, Any]:
    """Run the leave-one-object-out evaluation (see the module docstring); JSON-ready results.

    ``jobs``: worker processes, one object at a time each (None or 0: every core; 1: in this
    process).  Every object's row depends only on the object, so the results are the same for
    any number of jobs (only the seconds differ).
    """
    import multiprocessing as mp

    from graspmatch._parallel import forked_pool
    from graspmatch.pipeline import resolve_jobs
    from graspmatch.retarget.graspit import load_graspit_hand

    note = progress or (lambda stage, frac: None)
    params = Params(seed=seed)
    human = load_database(database)
    builtin = load_database("builtin")
    note("human database: features and weights", 0.0)
    weights = LeaveOutWeights(human, params)
    builtin.pose_features(params)
    src_hand = load_graspit_hand(_hand_dir(human, data_dir))
    _source_surface(src_hand)
    groups: dict[str, list[GraspRecord]] = {}
    for r in human.records:
        groups.setdefault(object_of(r), []).append(r)
    chosen = sorted(groups) if objects is None else [o for o in sorted(groups) if o in objects]
    n_jobs = min(resolve_jobs(jobs), max(len(chosen), 1))
    if "fork" not in mp.get_all_start_methods():
        n_jobs = 1
    ctx = _EvalContext(human, builtin, weights, groups, src_hand, data_dir, seed, poses, 1 if n_jobs > 1 else jobs)
    rows: list[dict[str, Any]] = []
    t0 = time.perf_counter()
    if n_jobs <= 1:
        for k, oid in enumerate(chosen):
            note(f"human database: {oid}", k / max(len(chosen), 1))
            rows.append(_evaluate_object(ctx, oid))
    else:
        global _CTX
        _CTX = ctx
        try:
            with forked_pool(n_jobs) as pool:
                for k, row in enumerate(pool.imap(_object_work, chosen)):
                    rows.append(row)
                    note(f"human database: {row['object']} ({k + 1}/{len(chosen)})", (k + 1) / len(chosen))
        finally:
            _CTX = None
    wall = time.perf_counter() - t0
    all_refs = [x for r in rows for x in r.pop("_refs")]
    with_ref = [r for r in rows if r["reference"] is not None]
    summary: dict[str, Any] = {
        "database": str(human.root),
        "poses_in_database": len(human),
        # records that drop their own object in simulation (held.json; fast mode skips them)
        "records_dropping_own_object": _dropped_count(human),
        "objects": len(rows),
        "objects_with_reference": len(with_ref),
        "human_reference_median": float(np.median(all_refs)) if all_refs else None,
    }
    for label in ("human", "builtin"):
        sc = [r[label]["score"] for r in rows]
        valid = [v for r in rows for v in r[label]["valid_top3"]]
        secs = [r[label]["seconds"] for r in rows]
        summary[label] = {
            "median_score": float(np.median(sc)) if sc else None,
            "objects_reaching_reference": sum(bool(r[label]["reaches_reference"]) for r in with_ref),
            "top3_grasps": len(valid),
            "top3_valid": sum(valid),
            "objects_without_grasp": sum(1 for r in rows if not r[label]["top3_poses"]),
            "median_seconds": statistics.median(secs) if secs else None,
            "top3_palm_up_share": _share_above([e for r in rows for e in r[label]["palm_elevation_deg"]]),
        }
    summary["human_grasps_palm_up_share"] = _share_above([e for r in rows for e in r["human_palm_elevation_deg"]])
    summary["objects_human_above_builtin"] = sum(r["human"]["score"] > r["builtin"]["score"] for r in with_ref)
    summary["objects_builtin_above_human"] = sum(r["builtin"]["score"] > r["human"]["score"] for r in with_ref)
    if rows:
        summary["time_ratio_human_over_builtin"] = (
            summary["human"]["median_seconds"] / summary["builtin"]["median_seconds"]
        )
    note("human database: done", 1.0)
    return {
        "summary": summary,
        "objects": rows,
        "seed": seed,
        "poses": poses,
        "timing": {"jobs": n_jobs, "wall_s": wall},
    }


def _evaluate_object(ctx: _EvalContext, oid: str) -> dict[str, Any]:
    """One object's row: its human maps and reference, and both databases' top-3 scores."""
    from graspmatch.hand.model import HandModel, HandParams
    from graspmatch.pipeline import synthesize
    from graspmatch.retarget import contactmap
    from graspmatch.retarget.core import posed_hand_surface
    from graspmatch.retarget.ycb_affordance import read_grasp_pickle

    src_hand = ctx.src_hand
    recs = ctx.groups[oid]
    obj = ctx.human.object(recs[0])
    S = contactmap.object_samples(obj.mesh, contactmap.N_SAMPLES, contactmap.SAMPLE_SEED)
    maps = []
    for r in recs:
        f = _source_file(r, ctx.data_dir)
        if f is None:
            continue
        g = read_grasp_pickle(f, src_hand.n_dofs)
        V, F, _ = src_hand.posed_mesh(g.dofs, g.T_object_palm)
        Ts = [g.T_object_palm @ T for T in src_hand.link_transforms(g.dofs)]
        surf = _source_surface(src_hand)
        maps.append(contactmap.contact_map(S, surf.posed(Ts), V, F))
    refs = (
        [max(contactmap.iou(maps[i], maps[j]) for j in range(len(maps)) if j != i) for i in range(len(maps))]
        if len(maps) >= 2
        else []
    )
    row: dict[str, Any] = {
        "object": oid,
        "human_grasps": len(maps),
        "reference": float(np.median(refs)) if refs else None,
        "_refs": refs,
        "human_palm_elevation_deg": [palm_elevation_deg(r.T_object_hand, obj.up) for r in recs],
    }
    for label, db in (("human", LeaveOutDatabase(ctx.human, ctx.weights, {oid})), ("builtin", ctx.builtin)):
        t0 = time.perf_counter()
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                res = synthesize(obj, database=db, poses=ctx.poses, seed=ctx.seed, jobs=ctx.synth_jobs)
            grasps, err = [g.to_json() for g in res.grasps], None
        except NoGraspError as e:
            grasps, err = [], str(e)
        dt = time.perf_counter() - t0
        top = grasps[:3]
        scores = []
        for g in top:
            h = HandModel(HandParams(**g["hand"]))
            m = contactmap.contact_map(
                S, *posed_hand_surface(h, h.angles_from_dict(g["joint_angles"]), np.asarray(g["T_object_hand"]))
            )
            scores.append(max((contactmap.iou(m, hm) for hm in maps), default=0.0))
        row[label] = {
            "score": max(scores, default=0.0),
            "top3_scores": scores,
            "top3_poses": [g["pose"] for g in top],
            "valid_top3": [_grasp_valid(g) for g in top],
            "max_penetration_mm": [round(g["max_penetration_m"] * 1000, 2) for g in top],
            "contacts_achieved": [g["contacts_achieved"] for g in top],
            "palm_elevation_deg": [palm_elevation_deg(g["T_object_hand"], obj.up) for g in top],
            "seconds": dt,
            "error": err,
        }
        ref = row["reference"]
        row[label]["reaches_reference"] = None if ref is None else bool(row[label]["score"] >= ref)
    return row


def palm_elevation_deg(T_object_hand: Any, up: str) -> float:
    """Angle [deg] of the palm normal (the hand frame's +y, out of the palm) above the object's
    horizontal plane: +90 when the palm faces up (the hand below the object, carrying it), -90
    when it faces down (a grasp from the top), 0 from the side."""
    from graspmatch.transforms import rotation_world_object

    up_obj = rotation_world_object(up).T @ np.array([0.0, 0.0, 1.0])
    palm = np.asarray(T_object_hand, dtype=float)[:3, 1]
    return float(np.degrees(np.arcsin(np.clip(palm @ up_obj / np.linalg.norm(palm), -1.0, 1.0))))


def _share_above(values: list[float], deg: float = PALM_UP_DEG) -> float | None:
    return float(np.mean(np.asarray(values) > deg)) if values else None


_SURFACES: dict[int, Any] = {}


def _source_surface(hand):
    from graspmatch.retarget import contactmap

    key = id(hand)
    if key not in _SURFACES:
        _SURFACES.clear()
        _SURFACES[key] = contactmap.surface_points([(lk.vertices, lk.faces) for lk in hand.links])
    return _SURFACES[key]


def _dropped_count(db: Database) -> int | None:
    """How many of ``db``'s records drop their own object in simulation (None: no held.json)."""
    from graspmatch.database.held import load_held

    held = load_held(db)
    return None if held.path is None else len(held.dropped())


def markdown_section(doc: Any, res: dict[str, Any]) -> None:
    """Add the section to a :class:`graspmatch.experiments.report.Document`."""
    s = res["summary"]
    doc.h(2, "Human grasps: leave-one-object-out against YCB-Affordance")
    n_drop = s.get("records_dropping_own_object")
    dropped = (
        ""
        if n_drop is None
        else f"; {n_drop} of them drop their own object in simulation and are not fast mode's candidate poses"
    )
    doc.p(
        f"Database {s['database']} ({s['poses_in_database']} retargeted human grasps{dropped}). For each object, "
        "synthesis uses the database without that object's grasps (E^w weights recomputed without them), and the "
        "built-in database beside it in the same run. Contact maps: 20,000 surface samples (seed 0), a sample is in a "
        "grasp's map within 5 mm of the posed hand; a grasp's score is its best IoU with the object's human "
        "(source ManoHand) grasps, an object's score the best of its top 3. Reference: each human grasp's IoU "
        "with the nearest other human grasp of the object (per object: the median)."
    )
    h, b = s["human"], s["builtin"]
    n = s["objects_with_reference"]
    doc.table(
        ["", "human database", "built-in database"],
        [
            ("median object score (IoU)", _f(h["median_score"]), _f(b["median_score"])),
            (
                f"objects reaching the human reference (of {n})",
                h["objects_reaching_reference"],
                b["objects_reaching_reference"],
            ),
            (
                "top-3 grasps valid (Q > 0, pen. <= 5 mm, >= 3 contacts with thumb)",
                f"{h['top3_valid']} / {h['top3_grasps']}",
                f"{b['top3_valid']} / {b['top3_grasps']}",
            ),
            (
                f"objects where this database scores higher (of {n})",
                s.get("objects_human_above_builtin", "-"),
                s.get("objects_builtin_above_human", "-"),
            ),
            ("objects without a grasp", h["objects_without_grasp"], b["objects_without_grasp"]),
            ("median synthesis time (s)", _f(h["median_seconds"]), _f(b["median_seconds"])),
            (
                f"top-3 grasps with the palm facing up (> {PALM_UP_DEG:.0f} deg, hand below the object)",
                _pct(h.get("top3_palm_up_share")),
                _pct(b.get("top3_palm_up_share")),
            ),
        ],
        caption=f"Median human reference IoU: {_f(s['human_reference_median'])}. The human grasps themselves "
        f"face up in {_pct(s.get('human_grasps_palm_up_share'))} of cases (retargeted records).",
    )
    rows = []
    for r in res["objects"]:
        rows.append(
            (
                r["object"],
                r["human_grasps"],
                _f(r["reference"]),
                _f(r["human"]["score"]),
                len(r["human"]["top3_poses"]),
                _best_pose(r["human"]),
                _f(r["builtin"]["score"]),
                len(r["builtin"]["top3_poses"]),
                _best_pose(r["builtin"]),
            )
        )
    doc.table(
        ["object", "human grasps", "reference", "human DB score", "ranked", "best pose", "built-in score", "ranked",
         "best pose"],
        rows,
        caption="ranked: grasps in the top 3; best pose: the database pose of the best-scoring one.",
    )  # fmt: skip


def _best_pose(r: dict[str, Any]) -> str:
    sc = r["top3_scores"]
    return r["top3_poses"][int(np.argmax(sc))] if sc else "none"


def _pct(x: float | None) -> str:
    return "-" if x is None else f"{100 * x:.0f} %"


def _f(x: float | None) -> str:
    return "-" if x is None else f"{x:.3g}"


def write_human_report(out: str | Path, database: str | Path = "ycb-affordance", **kw: Any) -> dict[str, Any]:
    """Run :func:`evaluate_human_database` alone and write ``human.json`` and ``report_human.md``."""
    from graspmatch.experiments.report import Document

    res = evaluate_human_database(database, **kw)
    d = Path(out)
    d.mkdir(parents=True, exist_ok=True)
    (d / "human.json").write_text(json.dumps(res, indent=1) + "\n")
    doc = Document("graspmatch: synthesis with human grasps (YCB-Affordance), leave-one-object-out")
    markdown_section(doc, res)
    (d / "report_human.md").write_text(doc.markdown())
    return res
