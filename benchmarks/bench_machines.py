"""Benchmark: does the answer survive another CPU?  (issue 11, item 4: "across machines")

NumPy picks its SIMD kernels (sorting, reductions, elementwise maths) by the CPU it runs on, and
OpenBLAS its matrix kernels: another machine can give other last bits, and a tie sorted in
another order.  Both can be told to act as an older CPU on this one: ``NPY_DISABLE_CPU_FEATURES``
turns NumPy's dispatch targets off (``X86_V4 AVX512_ICL``: an AVX2 machine without AVX-512;
``X86_V3 ...``: the x86-64-v2 baseline) and ``OPENBLAS_CORETYPE`` picks OpenBLAS's kernels
(``Sandybridge``: AVX without FMA).  Each configuration runs ``graspmatch synthesize`` on each
scan (a process each, ``--no-animation``), and its grasps.json is compared with the native run's:

* **identical**: every value the same, bit for bit (the stage seconds aside);
* **max diff.**: the largest difference of a number in grasps.json, relative above 1 and absolute
  below (``|x - y| / max(|x|, |y|, 1)``: metres, radians, unit normals and Q alike; None when the
  structure differs: another count of grasps);
* **... of the ranked grasps**: the same over the ranked grasps only (``grasps``: what a user
  takes; ``rejected`` and ``candidates`` aside);
* **same ranking**: the ranked grasps' poses and clusters in the same order;
* **Q ratio**: the rank-1 grasp's Q over the native run's.

    python benchmarks/bench_machines.py [--scans a,b,...] [--seed 0] [--mode fast] [--jobs 0]

A configuration this NumPy build cannot take (a feature it does not know) is reported and skipped.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from bench_stability import DATA, SCANS  # the stability benchmark's 8 YCB scans (run from benchmarks/)

#: Magnitude below which a difference counts as absolute (module docstring).
TINY = 1.0
#: (name, environment) of the emulated machines; the native run is the reference.
CONFIGS: tuple[tuple[str, dict[str, str]], ...] = (
    ("AVX2, no AVX-512", {"NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR"}),
    ("x86-64-v2 baseline", {"NPY_DISABLE_CPU_FEATURES": "X86_V3 X86_V4 AVX512_ICL AVX512_SPR"}),
    ("AVX2 + OpenBLAS Sandybridge", {"NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR",
                                     "OPENBLAS_CORETYPE": "Sandybridge"}),
)  # fmt: skip


def _run(scan: Path, out: Path, env: dict[str, str], args: argparse.Namespace) -> dict[str, Any]:
    cmd = [sys.executable, "-m", "graspmatch", "synthesize", str(scan), "--units", "m", "--mode", args.mode,
           "--seed", str(args.seed), "--jobs", str(args.jobs), "--no-animation", "--quiet", "--force",
           "--out", str(out)]  # fmt: skip
    res = subprocess.run(cmd, capture_output=True, text=True, env={**os.environ, **env})
    if res.returncode != 0:
        return {"error": (res.stderr.strip().splitlines() or [f"exit {res.returncode}"])[-1]}
    return json.loads((out / "grasps.json").read_text())


def _works(env: dict[str, str]) -> str | None:
    """None if numpy imports under ``env``, else why not."""
    res = subprocess.run([sys.executable, "-c", "import numpy"], capture_output=True, text=True,
                         env={**os.environ, **env})  # fmt: skip
    return None if res.returncode == 0 else (res.stderr.strip().splitlines() or ["?"])[-1]


def _numbers(x: Any, path: str = "") -> list[tuple[str, Any]]:
    """Every leaf of grasps.json with its path, the stage seconds left out."""
    if isinstance(x, dict):
        return [kv for k in sorted(x) if k != "seconds" for kv in _numbers(x[k], f"{path}/{k}")]
    if isinstance(x, list):
        return [kv for i, v in enumerate(x) for kv in _numbers(v, f"{path}[{i}]")]
    return [(path, x)]


def compare(ref: dict[str, Any], other: dict[str, Any]) -> dict[str, Any]:
    """The figures of the module docstring for one scan and configuration."""
    if "error" in ref or "error" in other:
        same = ref.get("error") == other.get("error")  # both found no grasp, say, with the same message
        note = ("both: " if same else "") + str(other.get("error") or ref.get("error"))[:80]
        return {"identical": same, "max_rel": None, "ranked_rel": None, "same_ranking": same, "q_ratio": None,
                "note": note}  # fmt: skip
    a, b = _numbers(ref), _numbers(other)
    same_shape = [p for p, _ in a] == [p for p, _ in b]
    max_rel: float | None = None
    identical = same_shape and all(x == y for (_, x), (_, y) in zip(a, b, strict=True))
    worst = ""
    ranked_rel: float | None = None
    if same_shape:
        max_rel = ranked_rel = 0.0
        for (path, x), (_, y) in zip(a, b, strict=True):
            if isinstance(x, bool) or isinstance(y, bool) or not isinstance(x, (int, float)):
                rel = 0.0 if x == y else math.inf
            else:
                # relative above 1, absolute below (a distance of 1e-12 m against -1e-12 m is no
                # difference a user sees)
                rel = abs(x - y) / max(abs(x), abs(y), TINY)
            if rel > max_rel:
                max_rel, worst = rel, path
            if path.startswith("/grasps[") and rel > ranked_rel:
                ranked_rel = rel
    rank = [(g["pose"], g["cluster"]) for g in ref["grasps"]]
    rank_b = [(g["pose"], g["cluster"]) for g in other["grasps"]]
    q = None
    if ref["grasps"] and other["grasps"]:
        q = other["grasps"][0]["quality"]["Q"] / ref["grasps"][0]["quality"]["Q"]
    return {"identical": identical, "max_rel": max_rel, "ranked_rel": ranked_rel, "same_ranking": rank == rank_b,
            "q_ratio": q, "note": f"(largest at {worst})" if max_rel else ""}  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scans", default=",".join(SCANS), help="YCB scan names under ../shared/data/ycb")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--mode", default="fast", choices=("fast", "paper"))
    ap.add_argument("--jobs", type=int, default=0)
    args = ap.parse_args()
    scans = [s for s in args.scans.split(",") if s]
    for s in scans:
        if not (DATA / "ycb" / f"{s}.ply").exists():
            raise SystemExit(f"{DATA / 'ycb' / (s + '.ply')} not found (the benchmark needs ../shared/data)")
    configs = []
    for name, env in CONFIGS:
        why = _works(env)
        if why:
            print(f"skipped {name}: numpy does not start with {env} ({why})")
        else:
            configs.append((name, env))
    t0 = time.perf_counter()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for s in scans:
            mesh = DATA / "ycb" / f"{s}.ply"
            ref = _run(mesh, Path(tmp) / f"{s}_native", {}, args)
            for name, env in configs:
                other = _run(mesh, Path(tmp) / f"{s}_{len(rows)}", env, args)
                rows.append((s, name, compare(ref, other)))
                r = rows[-1][2]
                print(f"{s} / {name}: identical {r['identical']}, max diff. {r['max_rel']}, "
                      f"same ranking {r['same_ranking']}", flush=True)  # fmt: skip
    print(f"\nmode {args.mode}, seed {args.seed}, {len(scans)} scans x {len(configs)} emulated machines, "
          f"{time.perf_counter() - t0:.0f} s\n")  # fmt: skip
    print("| scan | machine | identical | max diff. | ... of the ranked grasps | same ranking | rank-1 Q ratio |")
    print("|---|---|---|---|---|---|---|")
    for s, name, r in rows:
        mr = "-" if r["max_rel"] is None else f"{r['max_rel']:.1e}"
        rr = "-" if r["ranked_rel"] is None else f"{r['ranked_rel']:.1e}"
        qr = "-" if r["q_ratio"] is None else f"{r['q_ratio']:.3f}"
        print(f"| {s} | {name} | {r['identical']} | {mr} | {rr} | {r['same_ranking']} | {qr} |"
              + (f" {r['note']}" if r["note"] else ""))  # fmt: skip
    same = sum(r["same_ranking"] for _, _, r in rows)
    print(f"\nsame ranking: {same}/{len(rows)}; bit-identical: {sum(r['identical'] for _, _, r in rows)}/{len(rows)}")


if __name__ == "__main__":
    main()
