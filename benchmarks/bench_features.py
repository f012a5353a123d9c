"""Benchmark: oriented points and object features of a 16k-face YCB bottle at the paper's densities.

Loads ``../shared/data/ycb/006_mustard_bottle.ply`` (16k faces, metres, z up), or, if that folder
is absent, a procedurally made bottle-sized capsule of about 16k faces, then times
:func:`~graspmatch.sampling.sample_oriented_points` (100 points per cm^2) and
:func:`~graspmatch.features.object_features` (1000 features per cm^2), median over repeats.
Target: at most 1 s together.  Run: ``python benchmarks/bench_features.py [--repeats N]``.

``--large`` times a query's features and matching on objects larger than a hand instead: a
60 x 40 x 40 cm box and a 50 cm rod (made here, 2 cm faces), sampling and pair features, then the
features' KD-tree of the pairs up to :data:`graspmatch.match.NEAR_FEATURE_M` with the matching of
the built-in database, against one tree over every pair (the paper's) with the same matching, in
the same run; the scores must be the same numbers.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import trimesh

from graspmatch.features import object_features
from graspmatch.objects import GraspObject, load_object, object_from_mesh
from graspmatch.params import Params
from graspmatch.sampling import sample_oriented_points

MESH = Path(__file__).resolve().parents[2] / "shared" / "data" / "ycb" / "006_mustard_bottle.ply"


def bench_object() -> GraspObject:
    """The YCB mustard bottle, or a stand-in of the same size and face count if it is absent."""
    if MESH.is_file():
        return load_object(MESH, units="m", up="+z")
    print(f"{MESH} not found; using a procedural 16k-face capsule instead")
    mesh = trimesh.creation.capsule(height=0.13, radius=0.03, count=[128, 64])
    return object_from_mesh(mesh, name="capsule_bottle")


def large(repeats: int) -> None:
    """``--large`` (module docstring)."""
    from graspmatch.database.store import load_database
    from graspmatch.features import scaled
    from graspmatch.match import QueryFeatures, _feature_tree, match_scores, query_features

    db = load_database()
    objects = {
        "box 60 x 40 x 40 cm": trimesh.creation.box((0.6, 0.4, 0.4)).subdivide_to_size(0.02),
        "rod 50 cm x 4 cm": trimesh.creation.cylinder(radius=0.02, height=0.5, sections=40),
    }
    med = statistics.median
    for mode in ("fast", "paper"):
        params = Params.preset(mode)
        alpha = params.alpha_m_per_rad
        db.pose_features(params)
        for name, mesh in objects.items():
            obj = object_from_mesh(mesh, name=name.split()[0])
            t_q, t_near_tree, t_full_tree, t_near_match, t_full_match = [], [], [], [], []
            for _ in range(repeats):
                t0 = time.perf_counter()
                q = query_features(obj, None, params)  # sampling, pairs, the near tree
                t1 = time.perf_counter()
                near = match_scores(db, q, params)
                t2 = time.perf_counter()
                _feature_tree(scaled(q.features.values[q.features.values[:, 0] <= q.near_m], alpha))
                t3 = time.perf_counter()
                every = QueryFeatures(q.points, q.features, _feature_tree(q.features.scaled(alpha)), q.surface)
                t4 = time.perf_counter()
                full = match_scores(db, every, params)
                t5 = time.perf_counter()
                if [(x.pose, x.E, x.Ew) for x in near] != [(y.pose, y.E, y.Ew) for y in full]:
                    raise SystemExit(f"{name}, {mode} mode: the near tree's scores differ from one tree's")
                t_q.append(t1 - t0)
                t_near_match.append(t2 - t1)
                t_near_tree.append(t3 - t2)
                t_full_tree.append(t4 - t3)
                t_full_match.append(t5 - t4)
            n_long = int((q.features.values[:, 0] > q.near_m).sum())
            ours = med(t_q) + med(t_near_match)
            paper = med(t_q) - med(t_near_tree) + med(t_full_tree) + med(t_full_match)
            print(f"{mode:5s} {name:20s} {len(q.features):>10,d} pairs, {n_long / len(q.features):4.0%} longer than "
                  f"{q.near_m * 100:.0f} cm: tree {med(t_near_tree):5.2f} s against {med(t_full_tree):5.2f} s over "
                  f"every pair; features + matching {ours:5.2f} s against {paper:5.2f} s ({ours / paper:.2f}); "
                  "the same scores")  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--large", action="store_true", help="objects larger than a hand (module docstring)")
    args = ap.parse_args()
    if args.large:
        large(args.repeats)
        return
    params = Params()
    obj = bench_object()
    print(f"{obj.name}: {len(obj.mesh.faces)} faces, area {obj.area_m2 * 1e4:.1f} cm^2")
    t_pts, t_feat = [], []
    for r in range(args.repeats):
        t0 = time.perf_counter()
        pts = sample_oriented_points(obj, params.points_per_m2, seed=r)
        t1 = time.perf_counter()
        feats = object_features(pts, density_per_m2=params.features_per_m2, seed=r)
        t2 = time.perf_counter()
        t_pts.append(t1 - t0)
        t_feat.append(t2 - t1)
    total = [a + b for a, b in zip(t_pts, t_feat, strict=True)]
    print(f"oriented points: {len(pts)}  median {statistics.median(t_pts):.3f} s")
    print(f"object features: {len(feats)}  median {statistics.median(t_feat):.3f} s")
    med = statistics.median(total)
    print(
        f"total median {med:.3f} s over {args.repeats} repeats (target <= 1 s): " + ("OK" if med <= 1.0 else "TOO SLOW")
    )


if __name__ == "__main__":
    main()
