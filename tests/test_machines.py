"""Another CPU gives the same grasps (issue 11, item 4).

NumPy chooses its SIMD kernels (sorts, reductions, elementwise maths) by the CPU, OpenBLAS its
matrix kernels: on another machine the last bits differ and ties sort in another order (measured:
``np.argsort`` of float32 distances with ties gives three different orders with AVX-512, with AVX2
and on the x86-64-v2 baseline).  ``NPY_DISABLE_CPU_FEATURES`` and ``OPENBLAS_CORETYPE`` make this
machine act as an older one (``benchmarks/bench_machines.py`` runs the 8 YCB scans the same way).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

#: NumPy as on an AVX2 machine without AVX-512, OpenBLAS with its Sandybridge (AVX, no FMA) kernels.
OLDER_CPU = {"NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR", "OPENBLAS_CORETYPE": "Sandybridge"}
#: Tolerance of the ranked grasps' numbers between the two runs: relative above 1, absolute below
#: (metres, radians, unit normals, Q alike; the benchmark's 8 YCB scans measured at most 9e-10).
TOL = 1e-6


def _synthesize(out: Path, env: dict[str, str]) -> dict[str, Any]:
    cmd = [sys.executable, "-m", "graspmatch", "synthesize", "--no-animation", "--quiet", "--out", str(out)]
    res = subprocess.run(cmd, capture_output=True, text=True, env={**os.environ, **env}, timeout=600)
    assert res.returncode == 0, res.stderr[-2000:]
    return json.loads((out / "grasps.json").read_text())


def _leaves(x: Any, path: str = "") -> list[tuple[str, Any]]:
    if isinstance(x, dict):
        return [kv for k in sorted(x) if k != "seconds" for kv in _leaves(x[k], f"{path}/{k}")]
    if isinstance(x, list):
        return [kv for i, v in enumerate(x) for kv in _leaves(v, f"{path}[{i}]")]
    return [(path, x)]


def test_an_older_cpu_gives_the_same_ranked_grasps(tmp_path: Path) -> None:
    """The default synthesis (the built-in spray bottle, fast mode) on this CPU and as an older
    one: the same ranked grasps in the same order, every number within TOL."""
    probe = subprocess.run([sys.executable, "-c", "import numpy"], capture_output=True, text=True,
                           env={**os.environ, **OLDER_CPU}, timeout=300)  # fmt: skip
    if probe.returncode != 0:
        pytest.skip(f"this NumPy does not start with {OLDER_CPU}: {probe.stderr.strip()[-200:]}")
    here = _synthesize(tmp_path / "here", {})
    older = _synthesize(tmp_path / "older", OLDER_CPU)
    assert here["grasps"], "the default synthesis ranks grasps"
    assert [(g["pose"], g["cluster"]) for g in older["grasps"]] == [(g["pose"], g["cluster"]) for g in here["grasps"]]
    a, b = _leaves(here["grasps"]), _leaves(older["grasps"])
    assert [p for p, _ in a] == [p for p, _ in b]
    for (path, x), (_, y) in zip(a, b, strict=True):
        if isinstance(x, bool) or not isinstance(x, (int, float)):
            assert x == y, path
        else:
            assert abs(x - y) <= TOL * max(abs(x), abs(y), 1.0), (path, x, y)
