"""Benchmark: pose alignment and pruning, paper mode versus fast mode (Sec. III-C.1-2).

For each query object (built-in database objects, and YCB meshes from ``../shared/data/ycb``
when that folder is present), the query's oriented points and features are computed at the
paper's densities, the best ``--poses`` database poses by E^w are taken (as the pipeline does),
and each pose is aligned in both modes with the same seed and the same points.  Per pose it prints
the median seconds over ``--repeats`` runs (the KD-tree and grid of :func:`index_points` are
built once per query and timed apart), the valid alignments, and the ratios; then the totals.

Run: ``python benchmarks/bench_align.py [--repeats N] [--poses N] [--objects a,b,...]``.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

from graspmatch.align import align_pose, index_points
from graspmatch.database.store import load_database
from graspmatch.hand.model import HandModel
from graspmatch.match import match_scores, query_features
from graspmatch.objects import GraspObject, load_object
from graspmatch.params import Params

YCB = Path(__file__).resolve().parents[2] / "shared" / "data" / "ycb"
BUILTIN = ("coke_bottle", "mug", "phone", "softball")
YCB_MESHES = ("006_mustard_bottle", "025_mug", "054_softball")


def queries(names: list[str] | None) -> list[tuple[str, GraspObject]]:
    db = load_database()
    out = []
    for n in names or BUILTIN:
        if n in db.names:
            out.append((n, db.object(db.record(n))))
    for n in names or YCB_MESHES:
        p = YCB / f"{n}.ply"
        if p.is_file():
            out.append((n, load_object(p, units="m", up="+z", name=n)))
        elif names is None and n == YCB_MESHES[0]:
            print(f"({YCB} not found; YCB meshes skipped)")
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--poses", type=int, default=5)
    ap.add_argument("--objects", type=str, default=None, help="comma-separated names")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    db = load_database()
    base = Params(seed=args.seed)
    names = args.objects.split(",") if args.objects else None
    head = (
        f"{'object':20s} {'pose':15s} {'paper s':>8s} {'valid':>6s} {'fast s':>8s} "
        f"{'valid':>6s} {'t ratio':>7s} {'v ratio':>7s}"
    )
    tot = {"paper": 0.0, "fast": 0.0}
    valid = {"paper": 0, "fast": 0}
    rows = 0
    for qname, obj in queries(names):
        t0 = time.perf_counter()
        q = query_features(obj, None, base)
        t1 = time.perf_counter()
        idx = index_points(q.points, base)
        t2 = time.perf_counter()
        print(
            f"\n{qname}: {len(obj.mesh.faces)} faces, {len(q.points)} points, "
            f"{len(q.features)} features ({t1 - t0:.2f} s), index {1e3 * (t2 - t1):.0f} ms"
        )
        print(head)
        for score in match_scores(db, q, base)[: args.poses]:
            rec = db.record(score.pose)
            hand = HandModel(rec.hand.params())
            res, sec = {}, {}
            for mode in ("paper", "fast"):
                p = base.with_(mode=mode)
                times = []
                for _ in range(args.repeats):
                    r = align_pose(rec, obj, q.points, q.features, p, hand=hand, index=idx)
                    times.append(r.seconds)
                res[mode], sec[mode] = r, statistics.median(times)
                tot[mode] += sec[mode]
                valid[mode] += r.n_valid
            rows += 1
            vr = res["fast"].n_valid / max(res["paper"].n_valid, 1)
            print(
                f"{qname:20s} {rec.name:15s} {sec['paper']:8.3f} {res['paper'].n_valid:6d} "
                f"{sec['fast']:8.3f} {res['fast'].n_valid:6d} "
                f"{sec['paper'] / sec['fast']:7.2f} {vr:7.2f}"
            )
    if rows:
        print(
            f"\n{rows} poses: paper {tot['paper']:.2f} s, {valid['paper']} valid; fast "
            f"{tot['fast']:.2f} s, {valid['fast']} valid; time ratio paper/fast "
            f"{tot['paper'] / tot['fast']:.2f}; mean per pose paper {tot['paper'] / rows:.3f} s, "
            f"fast {tot['fast'] / rows:.3f} s"
        )


if __name__ == "__main__":
    main()
