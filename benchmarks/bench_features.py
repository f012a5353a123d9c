"""Benchmark: oriented points and object features of a 16k-face YCB bottle at the paper's densities.

Loads ``../shared/data/ycb/006_mustard_bottle.ply`` (16k faces, metres, z up), or, if that folder
is absent, a procedurally made bottle-sized capsule of about 16k faces, then times
:func:`~graspmatch.sampling.sample_oriented_points` (100 points per cm^2) and
:func:`~graspmatch.features.object_features` (1000 features per cm^2), median over repeats.
Target: at most 1 s together.  Run: ``python benchmarks/bench_features.py [--repeats N]``.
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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    args = ap.parse_args()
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
