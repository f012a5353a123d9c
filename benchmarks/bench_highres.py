"""Benchmark: high-resolution scans, simplified at load or not (``graspmatch.objects``, step 5).

A real scan often has hundreds of thousands of faces, where ``../shared/data``'s have at most 16k.
This makes such meshes from a YCB scan by Loop subdivision (``trimesh``'s ``subdivide_loop``: a
smooth, curved surface of 4**k times the faces, unlike a midpoint subdivision, which a simplifier
undoes exactly), writes them to a temporary folder and times the whole ``graspmatch synthesize``
process on each, as a user runs it:

* **simplified** (the default): a closed mesh of more than ``SIMPLIFY_ABOVE_FACES`` faces is
  simplified within ``SIMPLIFY_TOLERANCE_M`` at load;
* **as given**: the same command with that rule off (``SIMPLIFY_ABOVE_FACES`` set above the face
  count in the child process before the command runs);
* **first run**: an empty ``GRASPMATCH_CACHE`` (the repair and the simplification are built and
  stored), then a run with the cache filled; ``--repeats`` times, alternating the two ways
  (medians).

It prints wall time, peak memory, the stage seconds of grasps.json, the face count the synthesis
worked on and the ranked grasps' Q of each, and the simplified/as-given ratios.

With ``--open`` the faces within 4 mm of the scan's lowest point are removed first (a scan open at
its base, as turntable scans often are); such a mesh is simplified with its holes capped, and the
caps dropped again.

    python benchmarks/bench_highres.py [--scan 025_mug] [--levels 2,3] [--repeats 3] [--mode fast] [--open]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"

#: The child: the CLI, with the simplification off when asked (argv[1] == "off").
CHILD = (
    "import atexit, resource, sys\n"
    "atexit.register(lambda: print(f'maxrss={resource.getrusage(resource.RUSAGE_SELF).ru_maxrss}', file=sys.stderr))\n"
    "import graspmatch.objects as o\n"
    "if sys.argv.pop(1) == 'off':\n"
    "    o.SIMPLIFY_ABOVE_FACES = 1 << 62\n"
    "from graspmatch.cli import entry\n"
    "sys.argv[0] = 'graspmatch'\n"
    "entry()\n"
)


def run(way: str, mesh: Path, out: Path, cache: Path, mode: str) -> tuple[float, float, dict]:
    """(wall s, peak RSS MB, grasps.json) of one synthesize process."""
    cmd = [sys.executable, "-c", CHILD, way, "synthesize", str(mesh), "--units", "m", "--mode", mode]
    cmd += ["--quiet", "--force", "--out", str(out)]
    env = {**os.environ, "GRASPMATCH_CACHE": str(cache)}
    t0 = time.perf_counter()
    res = subprocess.run(cmd, capture_output=True, text=True, env=env)
    wall = time.perf_counter() - t0
    if res.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({res.returncode}):\n{res.stderr[-2000:]}")
    peak = int(res.stderr.rsplit("maxrss=", 1)[1].split()[0]) / 1024  # this process's peak (not its workers')
    return wall, peak, json.loads((out / "grasps.json").read_text())


def faces_used(data: dict, out: Path) -> int:
    import trimesh

    return len(trimesh.load(out / data["object"]["path"], process=False).faces)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scan", default="025_mug", help="YCB scan name under ../shared/data/ycb")
    ap.add_argument("--levels", default="2,3", help="Loop subdivision levels (4**k times the faces)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--mode", default="fast", choices=("fast", "paper"))
    ap.add_argument("--open", action="store_true", help="cut the base open (faces within 4 mm of the lowest point)")
    args = ap.parse_args()
    src = DATA / "ycb" / f"{args.scan}.ply"
    if not src.exists():
        raise SystemExit(f"{src} not found (the benchmark needs ../shared/data)")
    import trimesh

    base = trimesh.load(src, process=False)
    with tempfile.TemporaryDirectory() as tmp:
        tmpd = Path(tmp)
        for level in (int(x) for x in args.levels.split(",")):
            mesh = tmpd / f"{args.scan}_loop{level}.ply"
            fine = base.subdivide_loop(level)
            if args.open:
                z = fine.triangles_center[:, 2]
                fine.update_faces(z > z.min() + 0.004)
                fine.remove_unreferenced_vertices()
            fine.export(mesh)
            rows: dict[str, dict[str, list]] = {w: {"first": [], "cached": []} for w in ("on", "off")}
            for k in range(args.repeats):  # alternating; each repeat: a fresh cache, then it filled
                for way in ("on", "off"):
                    cache = tmpd / f"cache-{level}-{way}-{k}"
                    out = tmpd / f"out-{level}-{way}"
                    rows[way]["first"].append(run(way, mesh, out, cache, args.mode))
                    rows[way]["cached"].append(run(way, mesh, out, cache, args.mode))
            n_in = len(trimesh.load(mesh, process=False).faces)
            kind = "open at its base, " if args.open else ""
            print(
                f"\n{args.scan}, Loop subdivision x{level}, {kind}{n_in:,} faces; {args.mode} mode; "
                f"medians of {args.repeats}: the first run (an empty cache), then one with it filled"
            )
            print(f"{'':26s} {'simplified':>12s} {'as given':>12s} {'ratio':>7s}")
            for when in ("first", "cached"):
                for k, what in ((0, "wall s"), (1, "peak MB")):
                    on = statistics.median(r[k] for r in rows["on"][when])
                    off = statistics.median(r[k] for r in rows["off"][when])
                    print(f"{what + ', ' + when + ' run':26s} {on:12.2f} {off:12.2f} {on / off:7.2f}")
            for way in ("on", "off"):
                d = rows[way]["cached"][-1][2]
                stages = ", ".join(f"{k} {v:.2f}" for k, v in d["seconds"].items())
                used = faces_used(d, tmpd / f"out-{level}-{way}")
                qs = [round(g["quality"]["Q"], 1) for g in d["grasps"][:6]]
                label = "simplified" if way == "on" else "as given"
                print(f"  {label}: {used:,} faces used; stages: {stages}")
                print(f"  {label}: {len(d['grasps'])} ranked grasps, Q of the first: {qs}")


if __name__ == "__main__":
    main()
