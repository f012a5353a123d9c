"""Property-based test of the command-line contract (issue 15).

Drives the real entry point in-process (:func:`graspmatch._checks.run_app` on ``cli.app``, what
``cli.main`` runs) with random option values and random files: random bytes, random JSON and
valid files with random edits (meshes, regions, tasks, grasp, grasps, pose, database, record and
result files; output folders that exist as files, lie under files, hold other files or a previous
result).  For every run it asserts:

* no exception escapes (no traceback);
* the exit code is one of :data:`graspmatch._checks.EXIT_CODES` (1 only from ``db validate``);
* a non-zero exit prints exactly one ``error:`` line on stderr, naming an input of the command
  line (a path given, or an option given).

The expensive work after the inputs are read is replaced by a stub (feature matching, rendering,
the experiments), so a run that gets past every check ends at the stub; quality evaluations run
for real (milliseconds each).  Hypothesis is derandomised: the same examples run every time.
"""

from __future__ import annotations

import copy
import functools
import io
import itertools
import json
import math
import os
import shutil
import tempfile
import warnings
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from graspmatch import _checks, cli
from graspmatch.database.store import builtin_database_path

#: Examples per test function (5 functions: 200 runs, about 45 s on 2 shared cores);
#: GRASPMATCH_FUZZ_EXAMPLES=N runs more (still derandomised) when hunting for bugs.
EXAMPLES = int(os.environ.get("GRASPMATCH_FUZZ_EXAMPLES", "40"))
SETTINGS = settings(
    max_examples=EXAMPLES,
    derandomize=True,
    deadline=None,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture, HealthCheck.data_too_large],
)

BUILTIN_DB = builtin_database_path()


class Reached(Exception):
    """Raised by the stubs: the command got past every input check to its real work."""


def _reached(*args: Any, **kwargs: Any) -> Any:
    raise Reached


@pytest.fixture(autouse=True)
def _stubs(monkeypatch):
    import graspmatch.commands.db as db_cmd
    import graspmatch.commands.match as match_cmd
    import graspmatch.experiments
    import graspmatch.pipeline
    import graspmatch.render

    monkeypatch.setattr(graspmatch.pipeline, "query_features", _reached)
    monkeypatch.setattr(match_cmd, "match_query", _reached)
    monkeypatch.setattr(db_cmd, "build_cache", _reached)
    monkeypatch.setattr(graspmatch.render, "render_grasp_png", _reached)

    def fake_experiments(out, config, progress=None):
        (Path(out) / "report.md").write_text("# report\n")
        (Path(out) / "results.json").write_text("{}\n")

    monkeypatch.setattr(graspmatch.experiments, "run_experiments", fake_experiments)


# --------------------------------------------------------------------------- valid documents


def _valid_docs() -> dict[str, Any]:
    import trimesh

    from graspmatch.example import example_grasp

    g = example_grasp().to_json()
    g["contacts"] = g["contacts"][::4]  # 5 of its 20 contacts: a cheap Ferrari-Canny hull
    g["object"].pop("shape", None)
    g["object"]["path"] = "object.obj"
    cyl = trimesh.creation.cylinder(radius=0.03, height=0.12, sections=16)
    return {
        "grasp": g,
        "grasps": {
            "format": "graspmatch.grasps",
            "version": 2,
            "object": {"name": "cyl", "path": "object.obj", "units": "m", "up": "+z"},
            "grasps": [{**g, "rank": 1, "glb": "grasp_01.glb", "pose": "mug"}],
        },
        "task": {"name": "t", "frame": "world", "wrenches": [[0, 0, 5, 0, 0, 0], [1, 0, 5, 0, 0, 0.1]]},
        "region": {"box": {"min": [-0.05, -0.05, 0.0], "max": [0.05, 0.05, 0.06]}},
        "pose": {"T_object_hand": g["T_object_hand"], "joint_angles": g["joint_angles"], "hand": g["hand"]},
        "database": json.loads((BUILTIN_DB / "database.json").read_text()) | {"order": ["mug"]},
        "record": json.loads((BUILTIN_DB / "records" / "mug.json").read_text()),
        "mesh": cyl.export(file_type="obj").encode(),
        "db_mesh": (BUILTIN_DB / "meshes" / "mug.ply").read_bytes(),
    }


VALID = _valid_docs()

# --------------------------------------------------------------------------- strategies

_floats = st.floats(allow_nan=True, allow_infinity=True)
_numbers = st.one_of(
    st.integers(-(2**70), 2**70), _floats, st.sampled_from([0, 1, -1, 1e-300, 1e300, 1e30, 0.5, 3, 999])
)
json_values = st.recursive(
    st.one_of(st.none(), st.booleans(), _numbers, st.text(max_size=8)),
    lambda inner: st.one_of(st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=6), inner, max_size=4)),
    max_leaves=10,
)


@st.composite
def mutated(draw, doc: Any) -> Any:
    """``doc`` with 1-3 random edits (replace, delete or add a value somewhere inside)."""
    doc = copy.deepcopy(doc)
    for _ in range(draw(st.integers(1, 3))):
        parent: Any = None
        key: Any = None
        node = doc
        for _ in range(draw(st.integers(0, 4))):
            if isinstance(node, dict) and node:
                k: Any = draw(st.sampled_from(sorted(node)))
            elif isinstance(node, list) and node:
                k = draw(st.integers(0, len(node) - 1))
            else:
                break
            parent, key, node = node, k, node[k]
        action = draw(st.sampled_from(["replace", "delete", "add"]))
        if parent is None:
            if action == "replace":
                doc = draw(json_values)
            continue
        if action == "replace":
            parent[key] = draw(json_values)
        elif action == "delete":
            del parent[key]
        elif isinstance(node, dict):
            node[draw(st.text(max_size=6))] = draw(json_values)
        elif isinstance(node, list):
            node.append(draw(json_values))
    return doc


def _dump(doc: Any) -> bytes:
    return json.dumps(doc).encode()  # NaN and Infinity as Python writes them (json.loads reads them)


def json_file(kind: str) -> st.SearchStrategy[bytes]:
    """Bytes of a file of ``kind``: random bytes, random JSON, the valid file or a random edit of it."""
    return st.one_of(
        st.binary(max_size=64),
        json_values.map(_dump),
        st.just(_dump(VALID[kind])),
        mutated(VALID[kind]).map(_dump),
    )


@st.composite
def mesh_file(draw, key: str = "mesh") -> bytes:
    """Random bytes, the valid mesh, or the valid mesh truncated or with bytes overwritten."""
    good = VALID[key]
    how = draw(st.sampled_from(["random", "valid", "truncated", "edited"]))
    if how == "random":
        return draw(st.binary(max_size=64))
    if how == "valid":
        return good
    if how == "truncated":
        return good[: draw(st.integers(0, len(good) - 1))]
    b = bytearray(good)
    for _ in range(draw(st.integers(1, 8))):
        b[draw(st.integers(0, len(b) - 1))] = draw(st.integers(0, 255))
    return bytes(b)


@st.composite
def file_arg(draw, s: Scratch, name: str, content: st.SearchStrategy[bytes], *, option: bool = True) -> str:
    """A file argument: mostly a file holding ``content``, else (an option's value) an empty
    string, a folder or a missing file."""
    how = draw(st.sampled_from(["file"] * 6 + (["empty", "folder", "missing"] if option else ["missing"])))
    if how == "file":
        return str(s.write(name, draw(content)))
    if how == "empty":
        return ""
    if how == "folder":
        return str(s.root)
    return str(s.root / "missing" / name)


def _fmt(x: Any) -> str:
    if isinstance(x, float) and not math.isfinite(x):
        return str(x)
    return repr(x) if isinstance(x, float) else str(x)


def int_text() -> st.SearchStrategy[str]:
    return st.one_of(st.integers(-3, 12).map(str), st.integers(-(2**70), 2**70).map(str), st.text(max_size=5))


def float_text() -> st.SearchStrategy[str]:
    return st.one_of(
        st.sampled_from(["0.5", "1", "0", "-1", "1e-300", "1e300", "nan", "inf", "-inf", "0.01", "5"]),
        _floats.map(_fmt),
        st.text(max_size=5),
    )


def choice_text(valid: list[str]) -> st.SearchStrategy[str]:
    return st.one_of(st.sampled_from(valid), st.text(max_size=6))


# --------------------------------------------------------------------------- the harness


class Scratch:
    """A temporary folder for one example (hypothesis runs many examples per test)."""

    def __init__(self) -> None:
        self.root = Path(tempfile.mkdtemp(prefix="gm-fuzz-"))

    def write(self, name: str, data: bytes) -> Path:
        p = self.root / name
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(data)
        return p

    def close(self) -> None:
        shutil.rmtree(self.root, ignore_errors=True)


@st.composite
def out_folder(draw, scratch: Scratch, marker: str) -> Path:
    """A --out folder: new, nested new, empty, an existing file, under a file, holding other
    files, or holding a previous result (``marker``)."""
    how = draw(st.sampled_from(["new", "nested", "empty", "file", "under_file", "foreign", "previous"]))
    p = scratch.root / "out"
    if how == "nested":
        return p / "a" / "b"
    if how == "empty":
        p.mkdir()
    elif how == "file":
        p.write_text("x")
    elif how == "under_file":
        p.write_text("x")
        return p / "sub"
    elif how == "foreign":
        p.mkdir()
        (p / "notes.txt").write_text("keep")
    elif how == "previous":
        p.mkdir()
        (p / marker).write_text("{}")
    return p


@functools.cache
def _command() -> Any:
    """The click command of ``cli.app`` (typer builds it anew on every call: 0.3 s)."""
    import typer.main

    return typer.main.get_command(cli.app)


def drive(argv: list[str]) -> tuple[int | None, str, str]:
    """(exit code or None if a stub was reached, stdout, stderr) of ``graspmatch ARGV``."""
    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err), warnings.catch_warnings():
        warnings.showwarning = cli._show_warning
        try:
            code: int | None = _checks.run_app(_command(), argv)
        except Reached:
            code = None
    return code, out.getvalue(), err.getvalue()


def check(argv: list[str], scratch: Scratch) -> None:
    """Run ``argv`` and assert the contract (module docstring)."""
    code, out, err = drive(argv)
    context = f"argv={argv}\nstdout={out[-800:]}\nstderr={err[-800:]}"
    assert "Traceback" not in err, context
    if code is None or code == 0:
        return
    assert code in _checks.EXIT_CODES, context
    if code == 1:
        assert argv[:2] == ["db", "validate"], context
    errors = [ln for ln in err.splitlines() if ln.startswith("error: ")]
    assert len(errors) == 1, context
    # the line names an input: a path given (or a file inside a folder given), or an option given
    names = [a for a in argv if a.startswith("--") or str(scratch.root) in a or a.startswith("builtin:")]
    names += [v for k, v in itertools.pairwise(argv) if k.startswith("--")]  # option values
    names = [" ".join(n.split()) for n in names if n.strip()]  # as the one-line message shows them
    if argv[0] == "view" and "three.js (npm package 'three') is not installed" in errors[0]:
        return  # the result folder was valid; the viewer's own dependency is missing (names where)
    assert any(n in errors[0] for n in names), context


# --------------------------------------------------------------------------- the properties


@SETTINGS
@given(st.data())
def test_quality_contract(data) -> None:
    s = Scratch()
    try:
        grasp_kind = data.draw(st.sampled_from(["grasp", "grasps"] * 4 + ["example"]))
        argv = ["quality"]
        if grasp_kind == "example":
            argv.append("--example")
        else:
            s.write("object.obj", VALID["mesh"])
            argv.append(data.draw(file_arg(s, f"{grasp_kind}.json", json_file(grasp_kind), option=False)))
        if data.draw(st.booleans()):
            task = data.draw(st.one_of(st.just("gravity"), file_arg(s, "t.json", json_file("task"))))
            argv += ["--task", task]
        for opt, strat in (
            ("--mass", float_text()),
            ("--mu", float_text()),
            ("--index", int_text()),
            ("--tendons", choice_text(["paper", "anatomical"])),
        ):
            if data.draw(st.booleans()):
                argv += [opt, data.draw(strat)]
        if data.draw(st.booleans()):
            argv.append("--json")
        check(argv, s)
    finally:
        s.close()


@SETTINGS
@given(st.data())
def test_match_and_region_contract(data) -> None:
    s = Scratch()
    try:
        ext = data.draw(st.sampled_from(["obj", "stl", "ply", "off", "glb"]))
        if data.draw(st.booleans()):
            mesh = str(s.write(f"object.{ext}", data.draw(mesh_file())))
        else:
            mesh = "builtin:" + data.draw(choice_text(["mug", "small_ball", "cd_case"]))
        argv = ["match", mesh]
        for opt, strat in (
            ("--units", choice_text(["auto", "m", "cm", "mm"])),
            ("--up", choice_text(["auto", "+z", "-y"])),
            ("--top", int_text()),
        ):
            if data.draw(st.booleans()):
                argv += [opt, data.draw(strat)]
        how = data.draw(st.sampled_from(["none", "file", "string", "builtin"]))
        if how == "file":
            argv += ["--region", data.draw(file_arg(s, "region.json", json_file("region")))]
        elif how == "string":
            argv += ["--region", data.draw(json_file("region")).decode("utf-8", "replace")]
        elif how == "builtin":
            argv += ["--region", "builtin"]
        check(argv, s)
    finally:
        s.close()


@st.composite
def database_folder(draw, s: Scratch) -> Path:
    """A database folder with a random database.json, record and mesh (or parts missing)."""
    d = s.root / "db"
    d.mkdir()
    if draw(st.integers(0, 9)) > 0:
        s.write("db/database.json", draw(json_file("database")))
    if draw(st.integers(0, 9)) > 0:
        s.write("db/records/mug.json", draw(json_file("record")))
    if draw(st.booleans()):
        s.write("db/meshes/mug.ply", draw(mesh_file("db_mesh")))
    return d


@SETTINGS
@given(st.data())
def test_db_contract(data) -> None:
    s = Scratch()
    try:
        d = data.draw(database_folder(s))
        sub = data.draw(st.sampled_from(["validate", "list", "show", "build", "add"]))
        if sub == "show":
            argv = ["db", "show", data.draw(choice_text(["mug", "ghost"])), "--database", str(d)]
        elif sub == "build":
            argv = ["db", "build", str(d)] + (["--force"] if data.draw(st.booleans()) else [])
        elif sub == "add":
            mesh = data.draw(file_arg(s, "new.obj", mesh_file()))
            pose = data.draw(file_arg(s, "pose.json", json_file("pose")))
            argv = ["db", "add", "--mesh", mesh, "--pose", pose, "--database", str(d)]
            for opt, strat in (
                ("--contact-distance", float_text()),
                ("--mass", float_text()),
                ("--name", st.text(max_size=6)),
                ("--units", choice_text(["auto", "m"])),
            ):
                if data.draw(st.booleans()):
                    argv += [opt, data.draw(strat)]
            if data.draw(st.booleans()):
                argv += ["--region", data.draw(file_arg(s, "region.json", json_file("region")))]
        else:
            argv = ["db", sub, "--database", str(d)]
        check(argv, s)
    finally:
        s.close()


@SETTINGS
@given(st.data())
def test_synthesize_contract(data) -> None:
    s = Scratch()
    try:
        argv = ["synthesize"]
        if data.draw(st.booleans()):
            argv.append(str(s.write("object.obj", data.draw(mesh_file()))))
        if data.draw(st.booleans()):
            argv += ["--region", data.draw(file_arg(s, "region.json", json_file("region")))]
        if data.draw(st.booleans()):
            argv += ["--task", data.draw(file_arg(s, "task.json", json_file("task")))]
        if data.draw(st.booleans()):
            argv += ["--database", str(data.draw(database_folder(s)))]
        for opt, strat in (
            ("--units", choice_text(["auto", "m", "cm", "mm"])),
            ("--up", choice_text(["auto", "+z", "-y"])),
            ("--mass", float_text()),
            ("--poses", int_text()),
            ("--top", int_text()),
            ("--seed", int_text()),
            ("--mode", choice_text(["fast", "paper"])),
            ("--tendons", choice_text(["paper", "anatomical"])),
        ):
            if data.draw(st.booleans()):
                argv += [opt, data.draw(strat)]
        if data.draw(st.booleans()):
            argv += ["--out", str(data.draw(out_folder(s, "grasps.json")))]
            if data.draw(st.booleans()):
                argv.append("--force")
        check([*argv, "--quiet"], s)
    finally:
        s.close()


@st.composite
def result_folder(draw, s: Scratch) -> Path:
    """A synthesize --out folder with a random grasps.json, GLB and object mesh."""
    d = s.root / "res"
    d.mkdir()
    if draw(st.integers(0, 9)) > 0:
        s.write("res/grasps.json", draw(json_file("grasps")))
    if draw(st.booleans()):
        s.write("res/grasp_01.glb", draw(st.binary(max_size=32)))
    if draw(st.booleans()):
        s.write("res/object.obj", draw(mesh_file()))
    return d


@SETTINGS
@given(st.data())
def test_render_view_experiments_contract(data) -> None:
    s = Scratch()
    try:
        cmd = data.draw(st.sampled_from(["render", "view", "experiments"]))
        if cmd == "render":
            res = data.draw(result_folder(s))
            argv = ["render", str(res / "grasps.json")]
            if data.draw(st.booleans()):
                argv += ["--out", str(data.draw(out_folder(s, "grasp_01.png")))]
            if data.draw(st.booleans()):
                argv += ["--size", data.draw(st.one_of(st.just("64x48"), st.text(max_size=8)))]
        elif cmd == "view":
            res = data.draw(result_folder(s))
            argv = ["view", str(res), "--export", str(data.draw(out_folder(s, "x")) / "v.html")]
        else:
            argv = ["experiments", "--quick", "--quiet", "--out", str(data.draw(out_folder(s, "report.md")))]
            if data.draw(st.booleans()):
                argv += ["--seed", data.draw(int_text())]
            if data.draw(st.booleans()):
                argv += ["--data", str(s.root / data.draw(st.sampled_from(["nope", "out"])))]
            if data.draw(st.booleans()):
                argv.append("--force")
        check(argv, s)
    finally:
        s.close()
