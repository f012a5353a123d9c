"""Benchmark: ``graspmatch batch`` on N real meshes with 2 workers against 1, in the same run.

Runs :func:`graspmatch.batch` on the first ``--n`` YCB meshes of ``../shared/data/ycb`` (sorted by
name) into a fresh folder with ``--workers 1`` and then ``--workers 2`` (each a local Dask cluster,
single-threaded workers; the wall time includes starting the cluster), prints both wall times,
the speed-up, the load average before and after each run (other users of the machine inflate
every figure), and checks that the results are the same as ``synthesize`` run object by object
(``grasps.json`` without its timings) for the first ``--check`` objects that succeeded.

Fair by construction: in both runs each worker synthesises one object at a time with ``jobs=1``
(:func:`graspmatch.batch` sets it for Dask workers), so ``--workers 1`` uses one core and
``--workers 2`` two; before that fix each task's synthesize forked its own pose processes (every
core) and so one worker already used both cores (and, since Dask workers are daemon processes,
the fork failed outright once several poses ran in parallel).  The objects that fail in either
run are printed (the same status per object in both runs is checked), so that the times compare
the same work.

    nice -n 10 python benchmarks/bench_batch.py [--n 20] [--check 3] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
import warnings
from pathlib import Path

import graspmatch

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"


def _without_timings(path: Path) -> dict:
    data = json.loads(path.read_text())
    data.pop("seconds", None)
    return data


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=20, help="number of meshes")
    ap.add_argument("--check", type=int, default=3, help="objects compared with synthesize one by one")
    ap.add_argument("--json", type=Path, default=None, help="write the figures here")
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    meshes = sorted((DATA / "ycb").glob("*.ply"))[: args.n]
    if len(meshes) < args.n:
        raise SystemExit(f"need {args.n} meshes in {DATA / 'ycb'}, found {len(meshes)}")
    # the feature cache is built once here, so neither timed run pays for it
    from graspmatch.catalogue import prepare_database

    prepare_database({})
    figures: dict = {
        "meshes": [m.name for m in meshes],
        "cores": os.cpu_count(),
        "nice": os.nice(0),
        "jobs_per_worker": 1,
    }
    print(f"{len(meshes)} meshes, {os.cpu_count()} cores, nice {os.nice(0)}, synthesize jobs=1 in every worker")
    with tempfile.TemporaryDirectory() as tmp:
        rows_by_workers = {}
        for workers in (1, 2):
            out = Path(tmp) / f"w{workers}"
            load0 = os.getloadavg()[0]
            t = time.perf_counter()
            rows = graspmatch.batch(meshes, out, workers=workers)
            wall = time.perf_counter() - t
            load1 = os.getloadavg()[0]
            ok = sum(r["status"] == "ok" for r in rows)
            figures[f"workers_{workers}"] = {
                "seconds": wall,
                "ok": ok,
                "failed": len(rows) - ok,
                "load_before": load0,
                "load_after": load1,
                "object_seconds": sum(r.get("seconds", 0.0) for r in rows),
            }
            rows_by_workers[workers] = rows
            print(
                f"--workers {workers}: {wall:.1f} s for {len(rows)} meshes ({ok} ok, {len(rows) - ok} failed); "
                f"load average {load0:.1f} before, {load1:.1f} after"
            )
        for w in (1, 2):
            bad = [r for r in rows_by_workers[w] if r["status"] != "ok"]
            for r in bad:
                print(f"  --workers {w}: {r['object']} failed: {r['reason'][:200]}")
        speedup = figures["workers_1"]["seconds"] / figures["workers_2"]["seconds"]
        figures["speedup"] = speedup
        print(f"speed-up, 2 workers against 1: {speedup:.2f}x")
        same_status = [r1["status"] for r1 in rows_by_workers[1]] == [r2["status"] for r2 in rows_by_workers[2]]
        print(f"same status per object with 1 and 2 workers: {same_status}")
        # identical to synthesize run object by object
        from graspmatch.pipeline import synthesize, write_outputs

        checked = []
        for r in [r for r in rows_by_workers[2] if r["status"] == "ok"][: args.check]:
            ref = Path(tmp) / "ref" / r["object"]
            write_outputs(synthesize(r["input"]), ref)
            same = all(
                _without_timings(Path(tmp) / f"w{w}" / r["folder"] / "grasps.json")
                == _without_timings(ref / "grasps.json")
                for w in (1, 2)
            )
            checked.append({"object": r["object"], "identical": same})
            print(f"{r['object']}: batch (1 and 2 workers) == synthesize: {same}")
        figures["identical"] = checked
    if args.json:
        args.json.write_text(json.dumps(figures, indent=1) + "\n")


if __name__ == "__main__":
    main()
