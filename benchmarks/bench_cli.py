"""Benchmark: the whole ``graspmatch synthesize`` process, as a user runs it (issue 11, items 1-2).

Times, as separate processes (``python -m graspmatch``, the source ``graspmatch`` imports):

* ``graspmatch --help`` and ``python -c "import graspmatch"``;
* the floor: ``python -c pass`` and importing the libraries synthesis needs (numpy, scipy.spatial,
  trimesh, pydantic, highspy);
* ``graspmatch synthesize SCAN --out DIR`` (start-up, load, synthesis, grasps.json and the GLBs)
  in fast and in paper mode, alternating, in the same run;

graspmatch's sources are byte-compiled first (``compileall``, into the ignored ``__pycache__``
folders), as ``pip install`` does for an installed package: with ``PYTHONDONTWRITEBYTECODE`` set
(as on the development machine) an editable install would otherwise compile every module of
graspmatch in every process (about 0.1 s of ``--help``, 0.2 s of ``synthesize``).

Each figure is the median of ``--repeats`` (default 5) runs: wall time and the child's CPU time (user +
system; CPU time is less inflated than wall time when other jobs share the cores).  Then the median
of each stage of grasps.json's ``seconds``, the fast/paper ratios, the pipeline's total over its
features stage, and the valid alignments per candidate pose of each mode.

    python benchmarks/bench_cli.py [--scan 006_mustard_bottle] [--repeats 5] [--markdown]

``--markdown`` prints the README's figures table.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
STAGES = ("load", "features", "match", "index", "align", "cluster", "refine", "quality", "total")


def timed(cmd: list[str]) -> tuple[float, float]:
    """(wall, CPU) seconds of one child process; raises if it fails."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    res = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if res.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({res.returncode}):\n{res.stderr[-2000:]}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


def med(xs: list[float]) -> float:
    return statistics.median(xs)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scan", default="006_mustard_bottle", help="YCB scan name under ../shared/data/ycb")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--markdown", action="store_true", help="also print the README figures table")
    args = ap.parse_args()
    mesh = DATA / "ycb" / f"{args.scan}.ply"
    if not mesh.exists():
        raise SystemExit(f"{mesh} not found (the benchmark needs ../shared/data)")
    py = sys.executable
    import compileall

    import graspmatch

    compileall.compile_dir(str(Path(graspmatch.__file__).parent), quiet=1)
    load = os.getloadavg()
    help_t = [timed([py, "-m", "graspmatch", "--help"]) for _ in range(args.repeats)]
    import_t = [timed([py, "-c", "import graspmatch"]) for _ in range(args.repeats)]
    # the floor a synthesize process cannot go below: the interpreter and the libraries it needs
    bare_t = [timed([py, "-c", "pass"]) for _ in range(args.repeats)]
    deps_t = [timed([py, "-c", "import numpy, scipy.spatial, trimesh, pydantic, highspy"]) for _ in range(args.repeats)]
    runs: dict[str, list[tuple[float, float, dict]]] = {"fast": [], "paper": []}
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(args.repeats):
            for mode in ("fast", "paper"):
                out = Path(tmp) / f"{mode}{k}"
                cmd = [
                    py,
                    "-m",
                    "graspmatch",
                    "synthesize",
                    str(mesh),
                    "--units",
                    "m",
                    "--mode",
                    mode,
                    "--seed",
                    str(args.seed),
                    "--quiet",
                    "--out",
                    str(out),
                ]
                wall, cpu = timed(cmd)
                data = json.loads((out / "grasps.json").read_text())
                runs[mode].append((wall, cpu, data))
    load_end = os.getloadavg()

    print(
        f"scan {args.scan}, seed {args.seed}, median of {args.repeats}; load average "
        f"{load[0]:.1f} at the start, {load_end[0]:.1f} at the end ({os.cpu_count()} cores)"
    )
    print(f"{'':28s} {'wall s':>8s} {'CPU s':>8s}")
    print(f"{'graspmatch --help':28s} {med([w for w, _ in help_t]):8.3f} {med([c for _, c in help_t]):8.3f}")
    print(f"{'import graspmatch':28s} {med([w for w, _ in import_t]):8.3f} {med([c for _, c in import_t]):8.3f}")
    print(f"{'python -c pass':28s} {med([w for w, _ in bare_t]):8.3f} {med([c for _, c in bare_t]):8.3f}")
    print(f"{'import numpy..trimesh (deps)':28s} {med([w for w, _ in deps_t]):8.3f} {med([c for _, c in deps_t]):8.3f}")
    for mode in ("fast", "paper"):
        r = runs[mode]
        print(f"{'synthesize --mode ' + mode:28s} {med([x[0] for x in r]):8.3f} {med([x[1] for x in r]):8.3f}")
    wf, wp = med([x[0] for x in runs["fast"]]), med([x[0] for x in runs["paper"]])
    cf, cp = med([x[1] for x in runs["fast"]]), med([x[1] for x in runs["paper"]])
    print(f"fast / paper: wall {wf / wp:.2f}, CPU {cf / cp:.2f}")

    print(f"\nstage seconds (grasps.json, median of {args.repeats})")
    print(f"{'stage':10s} {'fast':>8s} {'paper':>8s}")
    stage = {m: {s: med([x[2]["seconds"].get(s, 0.0) for x in runs[m]]) for s in STAGES} for m in runs}
    for s in STAGES:
        print(f"{s:10s} {stage['fast'][s]:8.3f} {stage['paper'][s]:8.3f}")
    for m in ("fast", "paper"):
        print(f"{m}: total / features = {stage[m]['total'] / max(stage[m]['features'], 1e-9):.2f}")

    print("\nvalid alignments per candidate pose (median over the runs)")
    poses = [c["pose"] for c in runs["paper"][0][2]["candidates"] if not c["extra"]]
    print(f"{'pose':14s} {'fast':>6s} {'paper':>6s}")
    for p in poses:
        v = {
            m: med([next((c["alignments"] for c in x[2]["candidates"] if c["pose"] == p), 0) for x in runs[m]])
            for m in runs
        }
        print(f"{p:14s} {v['fast']:6.0f} {v['paper']:6.0f}")
    for m in ("fast", "paper"):
        g = runs[m][0][2]["grasps"]
        best = f"{g[0]['pose']} Q {g[0]['quality']['Q']:.2f}" if g else "none"
        print(f"{m}: {len(g)} ranked grasps, best {best}")

    if args.markdown:
        print("\n| figure | fast | paper |\n|---|---|---|")
        print(f"| `graspmatch --help` (wall s) | {med([w for w, _ in help_t]):.2f} | |")
        print(f"| `import graspmatch` (wall s) | {med([w for w, _ in import_t]):.2f} | |")
        floor = med([w for w, _ in deps_t])
        print(f"| floor: `python -c 'import numpy, scipy.spatial, trimesh, ...'` (wall s) | {floor:.2f} | |")
        print(f"| `synthesize` whole process, {args.scan} (wall s) | {wf:.2f} | {wp:.2f} |")
        print(f"| same, CPU s | {cf:.2f} | {cp:.2f} |")
        for s in STAGES:
            print(f"| stage {s} (s) | {stage['fast'][s]:.3f} | {stage['paper'][s]:.3f} |")


if __name__ == "__main__":
    main()
