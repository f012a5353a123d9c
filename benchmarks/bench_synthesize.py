"""Benchmark: whole synthesis, fast mode against the paper-faithful mode, in the same run.

Prints, per object and mode, the median seconds of each stage over ``--repeats`` runs, the total,
the fast/paper ratio, and the valid alignments per candidate pose of each mode (fast mode must
find at least as many).  Objects: the 16k-face YCB mustard bottle (if ``../shared/data`` is
present) and the paper's spray bottle, whole and partial.

    python benchmarks/bench_synthesize.py [--repeats 3]
"""

from __future__ import annotations

import argparse
import statistics
import warnings
from pathlib import Path

from graspmatch.database.shapes import SHAPES
from graspmatch.errors import NoGraspError
from graspmatch.pipeline import synthesize

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    queries = []
    mustard = DATA / "ycb" / "006_mustard_bottle.ply"
    if mustard.exists():
        queries.append(("YCB mustard bottle (16k faces)", str(mustard), None))
    queries.append(("spray bottle, whole", "builtin:spray_bottle", None))
    queries.append(("spray bottle, partial", "builtin:spray_bottle", SHAPES["spray_bottle"].region))
    import json

    for label, mesh, region in queries:
        totals = {}
        for mode in ("paper", "fast"):
            runs = []
            for _ in range(args.repeats):
                try:
                    r = synthesize(
                        mesh, units="m", region=None if region is None else json.dumps(region), mode=mode, seed=0
                    )
                except NoGraspError as e:
                    print(f"{label:32s} {mode:5s} no grasp: {e}")
                    break
                runs.append(r)
            if not runs:
                totals[mode] = float("nan")
                continue
            stages = {k: statistics.median(r.seconds[k] for r in runs) for k in runs[0].seconds}
            totals[mode] = stages["total"]
            valid = {c["pose"]: c["alignments"] for c in runs[0].candidates}
            print(
                f"{label:32s} {mode:5s} total {stages['total']:6.2f} s  "
                + "  ".join(f"{k} {v:.3f}" for k, v in stages.items() if k != "total")
            )
            print(f"{'':32s} {'':5s} valid alignments per pose: {valid}  ranked grasps: {len(runs[0].grasps)}")
        print(f"{label:32s} fast/paper time ratio {totals['fast'] / totals['paper']:.2f}\n")


if __name__ == "__main__":
    main()
