"""Benchmark: does the best grasp depend on the seed?  (issue 11, item 4)

Runs :func:`graspmatch.pipeline.synthesize` for seeds 0..N-1 on real YCB scans from
``../shared/data/ycb`` and prints, per scan, each seed's best Q, its pose, the candidate poses (the
first ``--poses`` by E^w) and the valid alignments per candidate pose; then the three figures the
issue names:

* **Q ratio**: the worst seed's best Q (its rank-1 grasp's) over the best seed's (target >= 0.7);
  beside it, for information, the same ratio of each seed's largest Q over its ranked grasps
  (fast mode's rank 1 is chosen by the record's turn against gravity, not by Q: that ratio is
  the search's own spread, without the ranking's choice);
* **same candidates**: seeds whose candidate poses (as a set) are the modal set (target >= 9/10);
* **same best pose**: seeds whose best grasp's pose is the modal one, or whose hand placement (wrist
  pose ``T_object_hand``) is within 1 cm and 15 deg of the modal placement (target >= 8/10).  The
  modal placement is the medoid of the best-grasp placements of the seeds with the modal pose.

    python benchmarks/bench_stability.py [--seeds 10] [--mode fast] [--jobs 2] [--scans a,b,...]
    python benchmarks/bench_stability.py --jitter 1e-7 [--seed 0] ...
    python benchmarks/bench_stability.py --query-seed 0 ...
    python benchmarks/bench_stability.py --simulate ...
    python benchmarks/bench_stability.py --database ycb-affordance --leave-out --simulate ...

``--simulate`` also runs each run's rank-1 grasp (the one grasps.json lists first) and its
largest-Q grasp through the MuJoCo protocol of :mod:`graspmatch.simulate` and prints, per scan, in
how many runs each is held under gravity and its mean held directions (of 6): whether another seed
gives a grasp that holds as well, in physics rather than in Q.

``--database DIR`` synthesises with another database (a folder or a named one, e.g. the imported
``ycb-affordance``) instead of the built-in one; with ``--leave-out`` each scan's own records are
left out of it first, as the leave-one-object-out evaluation does
(:class:`graspmatch.experiments.human.LeaveOutDatabase`, E^w weights recomputed without them).

``--jitter M`` asks the issue's other question, whether the answer survives last-bit differences
(another CPU, another BLAS build): every run uses the one seed ``--seed``, and run ``k`` moves each
vertex of the scan by ``M`` metres in a random direction (drawn with ``k``; run 0 leaves the scan as
it is).  The same three figures are printed over the runs.

``--query-seed S`` samples the query object's oriented points and pair features with the seed ``S`` in
every run (the E^w matching and the points triangle matching aligns to), so that the runs differ
only by the later random steps (alignment, clustering, the prescreen's draws): which of the two
the spread comes from.

``--set FIELD=VALUE`` (repeatable) runs every synthesis with that field of
:class:`graspmatch.params.Params` changed (after the mode's preset; the value read as a Python
literal), to measure a setting against the shipped one in the same hour.

Each run's row also gives its best grasp's turn against gravity (``turn``: the angle the fast
mode's ranking orders by, :func:`graspmatch.ranking.record_up_angle`, in degrees): a seed whose
rank 1 is much stronger than the others' is often one that found no grasp near the record's turn.

Scans run in parallel worker processes (``--jobs``); the figures do not depend on it.
"""

from __future__ import annotations

import argparse
import math
import multiprocessing
import time
import warnings
from collections import Counter
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"

#: Hand-sized YCB scans (16k faces each): bottles, boxes, cans, fruit, balls, a mug.
SCANS = (
    "004_sugar_box",
    "005_tomato_soup_can",
    "006_mustard_bottle",
    "010_potted_meat_can",
    "013_apple",
    "025_mug",
    "054_softball",
    "055_baseball",
)
#: Placement tolerances of "the same grasp" (issue 11).
PLACE_M = 0.01
PLACE_RAD = math.radians(15.0)


def jittered(scan: str, metres: float, draw: int) -> Any:
    """The scan as a GraspObject with every vertex moved by ``metres`` in a random direction
    (``draw`` 0: unmoved), read, repaired and framed as ``synthesize`` reads the file."""
    from graspmatch.objects import load_object, object_from_mesh

    obj = load_object(DATA / "ycb" / f"{scan}.ply", units="m")
    if draw == 0 or metres == 0.0:
        return obj
    mesh = obj.mesh.copy()
    u = np.random.default_rng([int(draw), 0x5EED]).normal(size=mesh.vertices.shape)
    mesh.vertices = mesh.vertices + metres * u / np.linalg.norm(u, axis=1, keepdims=True)
    return object_from_mesh(mesh, name=obj.name, units="m", up=obj.up)


#: The database of the runs (``--database``, ``--leave-out``), loaded in the main process before
#: the worker processes are forked (they inherit it): (database or "builtin", leave out?).
_DATABASE: tuple[Any, bool] = ("builtin", False)
#: The leave-one-object-out weights of one seed, per process (:func:`database_for`): they depend
#: on the seed (the poses' features are sampled with it) and take 10-15 s and a few GB for the
#: imported human database, so one seed's are kept at a time and the runs go seed by seed.
_WEIGHTS: dict[int, Any] = {}


def prepare_database(database: str, leave_out: bool) -> None:
    """Load ``database`` once (before forking)."""
    global _DATABASE
    if database == "builtin" and not leave_out:
        _DATABASE = ("builtin", False)
        return
    from graspmatch.database.store import load_database

    _DATABASE = (load_database(database), leave_out)


def database_for(scan: str, seed: int) -> Any:
    """What a run synthesises with: the database, without the scan's own records with
    ``--leave-out``."""
    db, leave_out = _DATABASE
    if not leave_out:
        return db
    from graspmatch.experiments.human import LeaveOutDatabase, LeaveOutWeights
    from graspmatch.params import Params

    if seed not in _WEIGHTS:
        _WEIGHTS.clear()
        _WEIGHTS[seed] = LeaveOutWeights(db, Params(seed=seed))
    return LeaveOutDatabase(db, _WEIGHTS[seed], {scan})


def simulated(r: Any) -> dict[str, Any]:
    """MuJoCo's verdict (:func:`graspmatch.simulate.simulate_result`) on a result's rank-1 grasp and
    its largest-Q grasp (one simulation when they are the same grasp)."""
    import copy

    from graspmatch.simulate import grasp_field, grasp_Q, simulate_result

    first = r.grasps[0]
    top = max(r.grasps, key=grasp_Q)
    sub = copy.copy(r)
    sub.grasps = [first] if top is first else [first, top]
    sub.parameters = dict(r.parameters)
    simulate_result(sub)
    s1, sq = (grasp_field(g, "simulation") for g in (first, top))
    return {
        "held": bool(s1["held"]),
        "dirs": int(s1["held_directions"]),
        "held_q": bool(sq["held"]),
        "dirs_q": int(sq["held_directions"]),
    }


def run_one(
    scan: str,
    seed: int,
    mode: str,
    poses: int,
    jobs: int = 1,
    jitter: float = 0.0,
    draw: int = 0,
    simulate: bool = False,
    query_seed: int | None = None,
) -> dict[str, Any]:
    """One synthesis (``jobs`` worker processes of its own); the figures the table needs (best Q 0
    and pose None when nothing holds).  ``jitter > 0``: of the scan moved by
    :func:`jittered` (``draw``), reported under ``seed`` = ``draw``.  ``query_seed``: the query's
    points and features sampled with this seed (module docstring)."""
    from graspmatch.errors import NoGraspError
    from graspmatch.pipeline import synthesize

    warnings.simplefilter("ignore")
    fixed_query_sampling(query_seed)
    t0 = time.perf_counter()
    c0 = time.process_time()
    src: Any = str(DATA / "ycb" / f"{scan}.ply") if jitter <= 0.0 else jittered(scan, jitter, draw)
    run_id = draw if jitter > 0.0 else seed  # the table's row: the seed, or the jitter's draw
    try:
        r = synthesize(src, units="m", mode=mode, seed=seed, poses=poses, jobs=jobs, database=database_for(scan, seed))
    except NoGraspError as e:
        cands = e.candidates
        return {
            "scan": scan,
            "seed": run_id,
            "Q": 0.0,
            "Q_top": 0.0,
            "pose": None,
            "T": None,
            "turn": None,
            "candidates": [c["pose"] for c in cands if not c.get("extra")],
            "alignments": {c["pose"]: c["alignments"] for c in cands},
            "wall": time.perf_counter() - t0,
            "cpu": time.process_time() - c0,
            **({"held": False, "dirs": 0, "held_q": False, "dirs_q": 0} if simulate else {}),
        }
    best = _plain(r.grasps[0]) if r.grasps else None
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0  # synthesis only
    turn = turn_deg(r.grasps[0], database_for(scan, seed)) if r.grasps else None
    physics = simulated(r) if simulate and r.grasps else {}
    return {
        "scan": scan,
        "seed": run_id,
        "Q": float(best["quality"]["Q"]) if best else 0.0,
        "Q_top": max((float(_plain(g)["quality"]["Q"]) for g in r.grasps), default=0.0),
        "pose": best["pose"] if best else None,
        "T": np.asarray(best["T_object_hand"]) if best else None,
        "turn": turn,
        "candidates": [c["pose"] for c in r.candidates if not c["extra"]],
        "alignments": {c["pose"]: c["alignments"] for c in r.candidates},
        "wall": wall,
        "cpu": cpu,
        **physics,
    }


_QUERY_FEATURES: Any = None  # pipeline.query_features as shipped, before fixed_query_sampling


def fixed_query_sampling(query_seed: int | None) -> None:
    """In this (worker) process, sample every query object with ``query_seed`` instead of the run's
    seed (None: the run's own seed, as shipped)."""
    import dataclasses

    import graspmatch.pipeline as pipeline

    global _QUERY_FEATURES
    if _QUERY_FEATURES is None:
        _QUERY_FEATURES = pipeline.query_features
    shipped = _QUERY_FEATURES
    if query_seed is None:
        pipeline.query_features = shipped
        return

    def query_features(obj: Any, region: Any = None, params: Any = None) -> Any:
        return shipped(obj, region, dataclasses.replace(params, seed=int(query_seed)))

    pipeline.query_features = query_features


def apply_settings(settings: list[str]) -> dict[str, Any]:
    """``--set FIELD=VALUE`` items as a dict, and every synthesis of this process (and of the workers
    it forks) made with them: ``Params.preset`` applies them over its own changes."""
    import ast
    import dataclasses

    from graspmatch.params import Params

    names = {f.name for f in dataclasses.fields(Params)}
    out: dict[str, Any] = {}
    for item in settings:
        name, sep, text = item.partition("=")
        if not sep or name not in names:
            raise SystemExit(f"--set wants FIELD=VALUE with a field of graspmatch.params.Params, not {item!r}")
        try:
            out[name] = ast.literal_eval(text)
        except (ValueError, SyntaxError):
            out[name] = text
    if out:
        shipped = Params.preset.__func__  # type: ignore[attr-defined]

        def preset(cls: type[Params], mode: str, **changes: Any) -> Params:
            return shipped(cls, mode, **{**changes, **out})

        Params.preset = classmethod(preset)  # type: ignore[method-assign,assignment]
    return out


def turn_deg(g: Any, database: Any) -> float | None:
    """The grasp's turn against gravity against its record's [deg] (module docstring); None when
    its pose is not a record of ``database`` (a scaled or relaxed copy keeps its name)."""
    from graspmatch.database.store import load_database
    from graspmatch.ranking import record_up_angle

    db = load_database() if isinstance(database, str) else database
    records = {rec.name: rec for rec in db.records}
    d = _plain(g)
    rec = records.get(d["pose"])
    if rec is None:
        return None
    return math.degrees(record_up_angle(np.asarray(d["T_object_hand"]), d["object"]["up"], rec))


def _plain(g: Any) -> dict[str, Any]:
    """A grasp as grasps.json's dict (the pipeline returns dicts or pydantic models by version)."""
    return g if isinstance(g, dict) else g.model_dump(mode="json")


def placement_distance(A: np.ndarray, B: np.ndarray) -> tuple[float, float]:
    """(translation [m], rotation angle [rad]) between two wrist poses."""
    dt = float(np.linalg.norm(A[:3, 3] - B[:3, 3]))
    c = (np.trace(A[:3, :3].T @ B[:3, :3]) - 1.0) / 2.0
    return dt, float(math.acos(max(-1.0, min(1.0, c))))


def figures(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """The issue's three figures for the runs of one scan."""
    n = len(runs)
    qs = [r["Q"] for r in runs]
    qmax = max(qs)
    q_ratio = min(qs) / qmax if qmax > 0 else 0.0
    tops = [r.get("Q_top", r["Q"]) for r in runs]
    top_ratio = min(tops) / max(tops) if max(tops) > 0 else 0.0
    sets = Counter(frozenset(r["candidates"]) for r in runs)
    modal_set, n_same_set = sets.most_common(1)[0]
    poses = Counter(r["pose"] for r in runs)
    modal_pose, _ = poses.most_common(1)[0]
    modal = [r for r in runs if r["pose"] == modal_pose and r["T"] is not None]
    ref = None
    if modal:  # medoid of the modal pose's placements

        def cost(a: dict[str, Any]) -> float:
            return sum(
                placement_distance(a["T"], b["T"])[0] / PLACE_M + placement_distance(a["T"], b["T"])[1] / PLACE_RAD
                for b in modal
            )

        ref = min(modal, key=cost)["T"]
    same = 0
    for r in runs:
        if r["pose"] is not None and r["pose"] == modal_pose:
            same += 1
        elif ref is not None and r["T"] is not None:
            dt, da = placement_distance(r["T"], ref)
            same += dt <= PLACE_M and da <= PLACE_RAD
    return {
        "n": n,
        "q_ratio": q_ratio,
        "top_ratio": top_ratio,
        "q_min": min(qs),
        "q_max": qmax,
        "same_set": n_same_set,
        "modal_set": sorted(modal_set),
        "same_pose": same,
        "modal_pose": modal_pose,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--mode", default="fast", choices=("fast", "paper"))
    ap.add_argument("--poses", type=int, default=5)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--scans", default=",".join(SCANS), help="comma-separated YCB scan names")
    ap.add_argument("--jitter", type=float, default=0.0, help="runs differ by a vertex jitter of this many metres")
    ap.add_argument("--seed", type=int, default=0, help="the one seed of every --jitter run")
    ap.add_argument("--simulate", action="store_true", help="also simulate each run's rank-1 and largest-Q grasps")
    ap.add_argument("--database", default="builtin", help="the database: builtin, a folder or a named one")
    ap.add_argument("--leave-out", action="store_true", help="leave each scan's own records out of --database")
    ap.add_argument("--query-seed", type=int, default=None, help="sample every run's query object with this seed")
    ap.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE", help="a Params field changed")
    args = ap.parse_args()
    settings = apply_settings(args.set)
    if args.jitter < 0.0:
        raise SystemExit(f"--jitter must be at least 0, got {args.jitter}")
    label = "draw" if args.jitter > 0.0 else "seed"
    scans = [s for s in args.scans.split(",") if s]
    missing = [s for s in scans if not (DATA / "ycb" / f"{s}.ply").exists()]
    if missing:
        raise SystemExit(f"scans not found under {DATA / 'ycb'}: {', '.join(missing)}")
    jobs = [(s, k) for s in scans for k in range(args.seeds)]
    t0 = time.perf_counter()
    prepare_database(args.database, args.leave_out)
    if not isinstance(_DATABASE[0], str):
        from graspmatch.experiments.human import object_of

        db = _DATABASE[0]
        own = {s: sum(object_of(r) == s for r in db.records) for s in scans}
        left = f"; left out per scan: {', '.join(f'{s} {n}' for s, n in own.items())}" if args.leave_out else ""
        print(f"database {db.name}: {len(db.records)} records{left}", flush=True)
        if args.leave_out:  # seed by seed: each worker keeps one seed's weights (database_for)
            jobs = [(s, k) for k in range(args.seeds) for s in scans]
    results = []
    # forked workers inherit the database (prepare_database)
    with ProcessPoolExecutor(max_workers=max(1, args.jobs), mp_context=multiprocessing.get_context("fork")) as ex:
        inner = 1 if args.jobs > 1 else 0  # one synthesis per core (the figures do not depend on it)
        if args.jitter > 0.0:
            futs = [
                ex.submit(
                    run_one, s, args.seed, args.mode, args.poses, inner, args.jitter, k, args.simulate, args.query_seed
                )
                for s, k in jobs
            ]
        else:
            futs = [
                ex.submit(run_one, s, k, args.mode, args.poses, inner, 0.0, 0, args.simulate, args.query_seed)
                for s, k in jobs
            ]
        for f in futs:  # one line per run as it completes (in order), for long runs
            r = f.result()
            results.append(r)
            print(f"{r['scan']} {label} {r['seed']}: best Q {r['Q']:.2f} {r['pose']}, {r['wall']:.1f} s", flush=True)
    wall = time.perf_counter() - t0
    runs_are = (
        f"seed {args.seed}, vertices jittered by {args.jitter:g} m, draws 0..{args.seeds - 1} (0: unmoved)"
        if args.jitter > 0.0
        else f"seeds 0..{args.seeds - 1}"
    )
    if args.query_seed is not None:
        runs_are += f", every query sampled with seed {args.query_seed}"
    if settings:
        runs_are += ", " + ", ".join(f"{k}={v!r}" for k, v in settings.items())
    print(
        f"mode {args.mode}, {runs_are}, {len(scans)} scans, {wall:.0f} s wall "
        f"({args.jobs} jobs), median per run {np.median([r['wall'] for r in results]):.2f} s wall, "
        f"{np.median([r['cpu'] for r in results]):.2f} s CPU"
    )
    summary = []
    for s in scans:
        runs = sorted((r for r in results if r["scan"] == s), key=lambda r: r["seed"])
        print(f"\n## {s}")
        print(f"{label:>4}  {'best Q':>8}  {'turn':>5}  {'best pose':14s} candidate poses (valid alignments)")
        for r in runs:
            al = ", ".join(f"{p} {r['alignments'].get(p, 0)}" for p in r["candidates"])
            turn = f"{r['turn']:5.1f}" if r.get("turn") is not None else "    -"
            print(f"{r['seed']:>4}  {r['Q']:8.2f}  {turn}  {r['pose']!s:14s} {al}")
        f = figures(runs)
        summary.append((s, f))
        print(
            f"Q ratio {f['q_ratio']:.2f} (min {f['q_min']:.2f}, max {f['q_max']:.2f}; largest Q ratio "
            f"{f['top_ratio']:.2f}); same candidates "
            f"{f['same_set']}/{f['n']}; same best pose/placement {f['same_pose']}/{f['n']} "
            f"(modal {f['modal_pose']})"
        )
    n = args.seeds
    print(
        f"\n| scan | Q ratio (>= 0.7) | largest-Q ratio | same candidates (>= {math.ceil(0.9 * n)}/{n}) | "
        f"same best pose (>= {math.ceil(0.8 * n)}/{n}) |"
    )
    print("|---|---|---|---|---|")
    for s, f in summary:
        print(
            f"| {s} | {f['q_ratio']:.2f} | {f['top_ratio']:.2f} | {f['same_set']}/{n} | "
            f"{f['same_pose']}/{n} ({f['modal_pose']}) |"
        )
    ok = [f["q_ratio"] >= 0.7 and f["same_set"] >= 0.9 * n and f["same_pose"] >= 0.8 * n for _, f in summary]
    print(f"\nscans meeting all three: {sum(ok)}/{len(ok)}")
    if args.simulate:
        print(
            f"\nMuJoCo (`graspmatch.simulate`'s protocol), per scan over the {n} runs: rank 1 (grasps.json's "
            "first) and the largest-Q grasp, held under gravity (-z) and mean held directions (of 6)\n"
        )
        print("| scan | rank 1 held | rank 1: mean dirs | largest Q held | largest Q: mean dirs |")
        print("|---|---|---|---|---|")
        for s in scans:
            runs = [r for r in results if r["scan"] == s]
            print(
                f"| {s} | {sum(r['held'] for r in runs)}/{len(runs)} | {np.mean([r['dirs'] for r in runs]):.2f} | "
                f"{sum(r['held_q'] for r in runs)}/{len(runs)} | {np.mean([r['dirs_q'] for r in runs]):.2f} |"
            )
        print(
            f"| all | {sum(r['held'] for r in results)}/{len(results)} | "
            f"{np.mean([r['dirs'] for r in results]):.2f} | {sum(r['held_q'] for r in results)}/{len(results)} | "
            f"{np.mean([r['dirs_q'] for r in results]):.2f} |"
        )


if __name__ == "__main__":
    main()
