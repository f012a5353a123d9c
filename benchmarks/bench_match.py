"""Benchmark: match one query object against the built-in database (features + E, E^w scores).

The query is the built-in spray bottle (whole object, paper Sec. VI-B) unless ``--mesh FILE`` or
``--mesh builtin:NAME`` is given.  Each repeat computes the query's oriented points and pair
features at the paper's densities (100 points and 1000 features per cm^2,
:func:`graspmatch.match.query_features`) and the scores of all 17 poses
(:func:`graspmatch.match.match_scores`, which reads the database's feature and weight cache); the
cache is built once before timing.  Prints the median over repeats of each part and of the total.
Run: ``python benchmarks/bench_match.py [--repeats N] [--mesh FILE] [--units m]``.
"""

from __future__ import annotations

import argparse
import statistics
import time

from graspmatch.database.store import load_database
from graspmatch.match import match_scores, query_features
from graspmatch.params import Params
from graspmatch.query import load_query


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--mesh", default=None, help="mesh file or builtin:NAME (default: builtin:spray_bottle)")
    ap.add_argument("--units", default="auto")
    ap.add_argument("--database", default="builtin")
    args = ap.parse_args()
    params = Params()
    db = load_database(args.database)
    t0 = time.perf_counter()
    db.pose_features(params)
    t_cache = time.perf_counter() - t0
    q = load_query(args.mesh, units=args.units)
    obj = q.object
    print(f"database {args.database}: {len(db)} poses (cache ready in {t_cache:.2f} s)")
    print(f"query {q.label}: {len(obj.mesh.faces)} faces, area {obj.area_m2 * 1e4:.1f} cm^2")
    t_feat, t_score, t_total = [], [], []
    n_feat = 0
    for r in range(args.repeats):
        p = params.with_(seed=r)
        t0 = time.perf_counter()
        qf = query_features(obj, q.region, p)
        t1 = time.perf_counter()
        scores = match_scores(db, qf, params)
        t2 = time.perf_counter()
        t_feat.append(t1 - t0)
        t_score.append(t2 - t1)
        t_total.append(t2 - t0)
        n_feat = len(qf.features)
    print(
        f"{len(qf.points)} oriented points, {n_feat} features; best pose {scores[0].pose} "
        f"(E^w {scores[0].Ew * 1000:.4f} mm)"
    )
    print(f"query features: median {statistics.median(t_feat) * 1000:.0f} ms")
    print(f"scores (17 poses): median {statistics.median(t_score) * 1000:.1f} ms")
    print(f"total per query: median {statistics.median(t_total) * 1000:.0f} ms over {args.repeats} repeats")


if __name__ == "__main__":
    main()
