"""Issue 16's export costs on a real scan: the reach_and_grasp planning per grasp, the object's
distance grid, the skinned hand from its disk cache against a fresh build, and write_outputs.

    python benchmarks/bench_animation.py [MESH]      (default: the YCB mustard bottle;
                                                      "builtin": the built-in spray bottle)

CPU seconds (``time.process_time``) and wall seconds; the 2 cores are shared, so say the load.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

DEFAULT = Path("/work/shared/data/ycb/006_mustard_bottle.ply")

_SKIN = """
import time, numpy, trimesh
from graspmatch.hand.model import HandModel
from graspmatch.export.skinned import skinned_hand
c, w = time.process_time(), time.perf_counter()
skinned_hand(HandModel())
print(time.process_time() - c, time.perf_counter() - w)
"""


def _skin_process(cache: str) -> tuple[float, float]:
    env = {**os.environ, "GRASPMATCH_CACHE": cache}
    out = subprocess.run([sys.executable, "-c", _SKIN], env=env, capture_output=True, text=True, check=True).stdout
    cpu, wall = (float(x) for x in out.split())
    return cpu, wall


def main() -> None:
    arg = sys.argv[1] if len(sys.argv) > 1 else str(DEFAULT)
    mesh = None if arg == "builtin" else Path(arg)
    from graspmatch.export.animation import reach_and_grasp
    from graspmatch.export.distance_grid import DistanceGrid
    from graspmatch.objects import object_from_mesh
    from graspmatch.pipeline import synthesize, write_outputs

    print(f"load average at start: {os.getloadavg()}")
    with tempfile.TemporaryDirectory() as cache:
        cold = _skin_process(cache)
        warm = [_skin_process(cache) for _ in range(3)]
    print(
        f"skinned hand in a new process: built {cold[0]:.2f} s CPU ({cold[1]:.2f} s wall); "
        f"from the disk cache {min(w[0] for w in warm):.3f} s CPU ({min(w[1] for w in warm):.3f} s wall, best of 3)"
    )

    res = synthesize(None, seed=0) if mesh is None else synthesize(str(mesh), units="m", seed=0)
    print(f"{res.object.get('name')}: {len(res.grasps)} ranked grasps")
    for animation in (False, True):
        with tempfile.TemporaryDirectory() as d:
            c, w = time.process_time(), time.perf_counter()
            write_outputs(res, d, animation=animation)
            print(
                f"write_outputs animation={animation}: {time.process_time() - c:.2f} s CPU, "
                f"{time.perf_counter() - w:.2f} s wall"
            )
    from graspmatch.export.gltf import write_grasp_glb
    from graspmatch.export.openxr import openxr_joints

    with tempfile.TemporaryDirectory() as d:
        c = time.process_time()
        for i, g in enumerate(res.grasps):
            write_grasp_glb(Path(d) / f"{i}.glb", res.mesh, res.hand, g.q, g.T, g.contact_positions)
            openxr_joints(res.hand, g.q, g.T)
        print(f"one GLB (no animation) and its OpenXR joints: {(time.process_time() - c) / len(res.grasps):.3f} s CPU")
    obj = object_from_mesh(res.mesh)
    obj.signed_distance(np.zeros((1, 3)))
    c = time.process_time()
    grid = DistanceGrid(obj)
    print(
        f"distance grid: {time.process_time() - c:.2f} s CPU, {grid.exact_queries} exact queries, "
        f"{int(np.prod(grid.shape))} nodes"
    )
    reach_and_grasp(res.hand, res.grasps[0].q, res.grasps[0].T, obj)  # the grid and skin groups, once
    per = []
    for _ in range(3):
        for g in res.grasps:
            c = time.process_time()
            a = reach_and_grasp(res.hand, g.q, g.T, obj)
            per.append(time.process_time() - c)
    print(
        f"reach_and_grasp per grasp: median {np.median(per):.3f} s CPU, mean {np.mean(per):.3f} s, "
        f"max {max(per):.3f} s ({len(per)} runs)"
    )
    for g in res.grasps:
        a = reach_and_grasp(res.hand, g.q, g.T, obj).summary()
        print(
            f"  rank {g.rank}: max penetration {1000 * a['max_penetration_m']:.2f} mm at frame "
            f"{a['max_penetration_frame']}, final pose {1000 * a['final_penetration_m']:.2f} mm, start >= "
            f"{100 * a['start_clearance_m']:.1f} cm{'  NOTE: ' + a['note'] if 'note' in a else ''}"
        )
    print(f"load average at end: {os.getloadavg()}")


if __name__ == "__main__":
    main()
