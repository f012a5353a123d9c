"""The package's shape: no import cycle between graspmatch's modules (issue 12)."""

from __future__ import annotations

import ast
from pathlib import Path

import graspmatch

ROOT = Path(graspmatch.__file__).resolve().parent


def _modules() -> dict[str, Path]:
    out = {}
    for p in ROOT.rglob("*.py"):
        parts = list(p.relative_to(ROOT.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = p
    return out


def _imports(name: str, path: Path, modules: dict[str, Path]) -> set[str]:
    """graspmatch modules ``name`` imports, at module level or inside functions (a lazy import
    closes a cycle as surely at run time), but not under ``if TYPE_CHECKING:``.  Importing
    ``a.b.c`` also imports the package ``a.b`` (its ``__init__``); the root package ``graspmatch``
    is left out of that rule (every module would otherwise depend on it)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    typing_only: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            typing_only.update(id(n) for stmt in node.body for n in ast.walk(stmt))
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(tree):
        if id(node) in typing_only:
            continue
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names if a.name in modules)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*up, *([node.module] if node.module else [])])
            for a in node.names:
                full = f"{base}.{a.name}"
                if full in modules:
                    out.add(full)
                elif base in modules:
                    out.add(base)
    for target in list(out):
        parts = target.split(".")
        for k in range(2, len(parts)):
            parent = ".".join(parts[:k])
            if parent in modules and not name.startswith(parent + ".") and name != parent:
                out.add(parent)
    out.discard(name)
    return out


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_no_import_cycles() -> None:
    modules = _modules()
    assert "graspmatch.pipeline" in modules and "graspmatch.align.pose" in modules
    graph = {m: _imports(m, p, modules) for m, p in modules.items()}
    assert "graspmatch.quality" in graph["graspmatch.pipeline"]  # the walk sees lazy imports
    assert _cycles(graph) == []


def test_the_cycle_finder_finds_a_cycle() -> None:
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert _cycles(graph) == [["a", "b", "c"]]


def test_cli_start_up_imports_no_heavy_module() -> None:
    """``graspmatch --help`` stays fast (issue 11): the CLI and its command modules import heavy
    libraries only inside the commands that need them."""
    import subprocess
    import sys

    heavy = ("numpy", "scipy", "trimesh", "pydantic", "rich", "highspy", "matplotlib", "moderngl", "playwright")
    code = f"import sys, graspmatch, graspmatch.cli; print([m for m in {heavy!r} if m in sys.modules])"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, check=True)
    assert out.stdout.strip() == "[]", out.stdout


def test_the_command_process_runs_one_blas_thread_unless_told_otherwise() -> None:
    """``python -m graspmatch`` (and the console script) set ``OPENBLAS_NUM_THREADS=1`` before
    NumPy loads OpenBLAS, keep a value the user gave, and raise the collector's first threshold
    (issue 11: the second BLAS thread only spins on the core a worker needs)."""
    import os
    import subprocess
    import sys

    code = (
        "import gc, os, sys; sys.argv = ['graspmatch', '--help']; import graspmatch.cli as c\n"
        "c._process_settings()\n"
        "import numpy\n"
        "from threadpoolctl import threadpool_info\n"
        "blas = [i['num_threads'] for i in threadpool_info() if i.get('internal_api') == 'openblas']\n"
        "print(os.environ['OPENBLAS_NUM_THREADS'], blas[0] if blas else None, gc.get_threshold()[0])"
    )
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}
    got = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True, timeout=300)
    value, threads, threshold = got.stdout.split()
    assert value == "1" and threshold == "10000"
    assert threads in ("1", "None")  # None: a NumPy built on another BLAS (MKL, Accelerate)
    env["OPENBLAS_NUM_THREADS"] = "2"
    got = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True, timeout=300)
    assert got.stdout.split()[0] == "2"
