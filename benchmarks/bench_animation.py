"""Issue 16's export costs on a real scan: the reach_and_grasp planning per grasp, the object's
distance grid, the skinned hand from its disk cache against a fresh build, and write_outputs.

    python benchmarks/bench_animation.py [MESH]      (default: the YCB mustard bottle;
                                                      "builtin": the built-in spray bottle)
    python benchmarks/bench_animation.py table [MESH ...]
        per grasp of each object (default: TABLE_SCANS, the built-in spray bottle and YCB scans):
        the clip's deepest penetration (exact, every skin vertex, every key) and where, the
        final pose's own, the start's clearance, the plan chosen and its planning time; a
        Markdown table and the summary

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


YCB = Path("/work/shared/data/ycb")
#: The table's objects: the built-in spray bottle (YCB's own spray bottles, 021/022, are not in
#: the data) and YCB scans: bottles, mug, boxes, cans, balls, fruit, tools, a cup.
TABLE_SCANS = (
    "builtin",
    "006_mustard_bottle",
    "025_mug",
    "003_cracker_box",
    "004_sugar_box",
    "005_tomato_soup_can",
    "010_potted_meat_can",
    "054_softball",
    "053_mini_soccer_ball",
    "013_apple",
    "042_adjustable_wrench",
    "043_phillips_screwdriver",
    "037_scissors",
    "065-a_cups",
)


def _phase(frame: int, n: int, close_moving: bool) -> str:
    from graspmatch.export.animation import T_CLOSE, T_PREGRASP, T_SHAPE_START

    u = frame / (n - 1)
    if frame == n - 1:
        return "final"
    if u < T_SHAPE_START:
        return "approach"
    if u < T_PREGRASP:
        return "approach, pre-shaping"
    if close_moving:
        return "closing while moving in"
    return "last move in" if u < T_CLOSE else "closing"


def table(names: list[str]) -> None:
    """Per grasp: the clip's penetration, start clearance and planning time (module docstring)."""
    import graspmatch.export.animation as animation
    from graspmatch.errors import NoGraspError
    from graspmatch.export.animation import MAX_PENETRATION_M, reach_and_grasp
    from graspmatch.export.distance_grid import distance_grid
    from graspmatch.export.skinned import skinned_hand
    from graspmatch.objects import object_from_mesh
    from graspmatch.pipeline import synthesize

    print(f"load average at start: {os.getloadavg()}")
    rows, times, over = [], [], []
    per_object: dict[str, list[tuple[float, float, float, float, bool]]] = {}
    for name in names:
        path = None if name == "builtin" else (Path(name) if Path(name).is_file() else YCB / f"{name}.ply")
        label = "spray bottle (built-in)" if path is None else path.stem
        try:
            res = synthesize(None, seed=0) if path is None else synthesize(str(path), units="m", seed=0)
        except NoGraspError:
            res = None
        if res is None or not res.grasps:
            print(f"{label}: no ranked grasp")
            rows.append(f"| {label} | - | no ranked grasp | | | | | |")
            continue
        obj = object_from_mesh(res.mesh)
        obj.signed_distance(np.zeros((1, 3)))
        skinned_hand(res.hand)
        c = time.process_time()
        distance_grid(obj)
        grid_s = time.process_time() - c
        for g in res.grasps:
            c = time.process_time()
            a = reach_and_grasp(res.hand, g.q, g.T, obj)
            dt = time.process_time() - c
            times.append(dt)
            pen = a.penetration_per_frame_m
            k = int(np.argmax(pen))
            groups: dict[str, list[str]] = {}
            # (a planner before the per-digit motions has none: the table then measures it too)
            default = getattr(animation, "DIGIT_OPTIONS", (None,))[0]
            close_moving = bool(getattr(a, "close_moving", False))
            for d, m in getattr(a, "digit_motions", ()):
                if m != default:
                    how = f"{m.reference} {m.opening:g}" + ("" if m.order == "together" else f" {m.order}")
                    groups.setdefault(how, []).append(d)
            extracted = bool(getattr(a, "extracted", False))
            changed = [f"{how}: {' '.join(ds)}" for how, ds in groups.items()]
            per_object.setdefault(label, []).append(
                (
                    a.max_penetration_m,
                    a.final_penetration_m,
                    a.start_clearance_m,
                    dt,
                    bool(changed) or close_moving or extracted,
                )
            )
            palm = float(a.approach_direction @ g.T[:3, 1])
            plan = (
                ("extraction path reversed, " if extracted else "")
                + ("palm normal" if palm > 1 - 1e-9 else f"tilted ({np.degrees(np.arccos(min(palm, 1.0))):.0f} deg)")
                + (", closing while moving in" if close_moving else "")
                + ("; " + ", ".join(changed) if changed and not extracted else "")
                + f"; {getattr(a, 'paths_tried', 0)} paths"
                + (" (budget)" if getattr(a, "budget_exhausted", False) else "")
            )
            if a.max_penetration_m > MAX_PENETRATION_M:
                over.append((label, g.rank, a.max_penetration_m, a.final_penetration_m))
            rows.append(
                f"| {label} | {g.rank} | {1000 * a.max_penetration_m:.2f} "
                f"| {k} ({_phase(k, len(pen), close_moving)}) "
                f"| {1000 * a.final_penetration_m:.2f} | {100 * a.start_clearance_m:.1f} | {dt:.2f} | {plan} |"
            )
            print(rows[-1], flush=True)
        print(f"  ({label}: distance grid {grid_s:.2f} s CPU)")
    print()
    print(
        "| object | rank | clip max penetration [mm] | at key | final pose [mm] | start clearance [cm] "
        "| planning [s CPU] | plan |"
    )
    print("|---|---|---|---|---|---|---|---|")
    print("\n".join(rows))
    print()
    print(
        "| object | grasps | clip max penetration by rank [mm] | final pose's own, largest [mm] "
        "| start clearance [cm] | planning per grasp, median (max) [s CPU] | plans off the default |"
    )
    print("|---|---|---|---|---|---|---|")
    for label, r in per_object.items():
        pen, fin, clear, dt, changed = (np.array(x) for x in zip(*r, strict=True))
        print(
            f"| {label} | {len(r)} | {', '.join(f'{1000 * x:.2f}' for x in pen)} | {1000 * fin.max():.2f} "
            f"| {100 * clear.min():.1f}-{100 * clear.max():.1f} | {np.median(dt):.2f} ({dt.max():.2f}) "
            f"| {int(changed.sum())} |"
        )
    print()
    t = np.array(times)
    print(
        f"{len(t)} grasps on {len(names)} objects: planning median {np.median(t):.2f} s CPU, mean {t.mean():.2f}, "
        f"max {t.max():.2f}; over {1000 * MAX_PENETRATION_M:.0f} mm: {len(over)} {over}"
    )
    print(f"load average at end: {os.getloadavg()}")


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == "table":
        table(sys.argv[2:] or list(TABLE_SCANS))
        return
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
