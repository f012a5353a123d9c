"""Benchmark: one match query against the human database (``db import ycb-affordance``, ~300
poses) and against the built-in 17-pose database, in one run.

For each database: the feature and weight cache is built once (timed; the database's own cache
is removed first only with ``--rebuild``; the build uses every core, one object per worker), then
each repeat computes the query's features (the same for both databases) and
E, E^w of every pose (:func:`graspmatch.match.match_scores`).  Prints the medians and the ratio of
the per-query times (features + scores).  The query is a real scan (default: the YCB mustard
bottle) or ``builtin:NAME``.

Run: ``python benchmarks/bench_match_human.py [--database ycb-affordance] [--mesh FILE] [--repeats 7] [--rebuild]``.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from pathlib import Path

from graspmatch.database.store import load_database
from graspmatch.match import match_scores, query_features
from graspmatch.params import Params
from graspmatch.query import load_query

DEFAULT_MESH = Path(__file__).resolve().parents[2] / "shared" / "data" / "ycb" / "006_mustard_bottle.ply"


def _cpu() -> float:
    """CPU seconds of this process and its finished worker processes."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--database", default="ycb-affordance")
    ap.add_argument("--mesh", default=str(DEFAULT_MESH))
    ap.add_argument("--units", default="m")
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--rebuild", action="store_true", help="delete the caches first and time their build")
    args = ap.parse_args()
    params = Params()
    dbs = {"builtin": load_database("builtin"), args.database: load_database(args.database)}
    for name, db in dbs.items():
        cache = db.cache_path(params)
        if args.rebuild and cache.exists() and name != "builtin":
            cache.unlink()
        t0 = time.perf_counter()
        c0 = _cpu()
        db.pose_features(params)
        t1 = time.perf_counter()
        cpu = _cpu() - c0
        db.pose_features(params)  # now from the cache
        t2 = time.perf_counter()
        print(
            f"database {name}: {len(db)} poses; cache ready in {t1 - t0:.1f} s "
            f"({cpu:.1f} CPU-s with its workers; {'built' if args.rebuild else 'built or read'}; "
            f"load average {os.getloadavg()[0]:.1f}), "
            f"read again in {t2 - t1:.2f} s"
        )
    q = load_query(args.mesh, units=args.units)
    obj = q.object
    print(f"query {q.label}: {len(obj.mesh.faces)} faces, area {obj.area_m2 * 1e4:.1f} cm^2")
    t_feat: list[float] = []
    t_score: dict[str, list[float]] = {n: [] for n in dbs}
    for r in range(args.repeats):
        p = params.with_(seed=r)
        t0 = time.perf_counter()
        qf = query_features(obj, q.region, p)
        t_feat.append(time.perf_counter() - t0)
        for name, db in dbs.items():  # interleaved, so both see the same machine load
            t0 = time.perf_counter()
            match_scores(db, qf, params)
            t_score[name].append(time.perf_counter() - t0)
    f = statistics.median(t_feat)
    print(f"query features: median {f * 1000:.0f} ms over {args.repeats} repeats")
    totals = {}
    for name in dbs:
        s = statistics.median(t_score[name])
        totals[name] = f + s
        print(
            f"scores against {name} ({len(dbs[name])} poses): median {s * 1000:.1f} ms; one query "
            f"(features + scores) {totals[name] * 1000:.0f} ms"
        )
    print(f"one query, {args.database} / builtin: {totals[args.database] / totals['builtin']:.2f}x")


if __name__ == "__main__":
    main()
