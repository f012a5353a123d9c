"""Issue 15: every bad input gets a clear error (one line naming the input) or a warning.

One test (or parametrised group) per class of the issue; each runs the real entry point
(``graspmatch.cli.main``) in-process.  The expensive work is replaced by a stub where a test only
checks that the error comes *before* the work starts.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import sys
from pathlib import Path

import pytest

from graspmatch import _checks, cli
from graspmatch.database.store import builtin_database_path, load_database
from graspmatch.errors import DatabaseError, GraspFileError, OptionError, TaskError

BUILTIN_DB = builtin_database_path()


def run(monkeypatch, capsys, *args: object) -> tuple[int, str, str]:
    """(exit code, stdout, stderr) of ``graspmatch ARGS`` run in-process through ``cli.main``."""
    monkeypatch.setattr(sys, "argv", ["graspmatch", *(str(a) for a in args)])
    with pytest.raises(SystemExit) as ex:
        cli.main()
    out = capsys.readouterr()
    return int(ex.value.code or 0), out.out, out.err


def one_error_line(err: str, *names: object) -> str:
    """The single ``error:`` line of ``err``; it must name each of ``names``."""
    assert "Traceback" not in err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    errors = [ln for ln in lines if ln.startswith("error: ")]
    assert len(errors) == 1, err
    for n in names:
        assert str(n) in errors[0], (n, errors[0])
    return errors[0]


class _Reached(Exception):
    """Raised by a stub standing for the real work."""


@pytest.fixture
def no_synthesis(monkeypatch):
    """synthesize's pipeline replaced by a stub: any call fails the test."""
    import graspmatch.pipeline

    def fail(*a, **k):
        raise AssertionError("the synthesis ran before the --out check")

    monkeypatch.setattr(graspmatch.pipeline, "synthesize", fail)


@pytest.fixture
def fake_experiments(monkeypatch):
    """run_experiments replaced by a stub that writes a minimal report (and records its folder)."""
    import graspmatch.experiments

    calls: list[Path] = []

    def fake(out, config, progress=None):
        out = Path(out)
        calls.append(out)
        (out / "renders").mkdir()
        (out / "report.md").write_text("# report\n")
        (out / "results.json").write_text("{}\n")

    monkeypatch.setattr(graspmatch.experiments, "run_experiments", fake)
    return calls


# --------------------------------------------------------------------------- --out folders


@pytest.mark.parametrize("command", ["synthesize", "experiments"])
def test_out_is_an_existing_file(monkeypatch, capsys, tmp_path, no_synthesis, fake_experiments, command):
    f = tmp_path / "afile"
    f.write_text("x")
    code, _, err = run(monkeypatch, capsys, command, "--quiet", "--out", f)
    assert code == 2
    assert "existing file" in one_error_line(err, f, "--out")
    assert f.read_text() == "x" and not fake_experiments


@pytest.mark.parametrize("command", ["synthesize", "experiments"])
def test_out_under_a_file(monkeypatch, capsys, tmp_path, no_synthesis, fake_experiments, command):
    f = tmp_path / "afile"
    f.write_text("x")
    code, _, err = run(monkeypatch, capsys, command, "--quiet", "--out", f / "sub" / "dir")
    assert code == 2
    assert "is a file" in one_error_line(err, f / "sub" / "dir")
    assert not fake_experiments


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders (see the test below)")
def test_out_in_a_read_only_folder(monkeypatch, capsys, tmp_path, no_synthesis):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        code, _, err = run(monkeypatch, capsys, "synthesize", "--quiet", "--out", ro / "res")
    finally:
        ro.chmod(0o700)
    assert code == 2 and "no permission" in one_error_line(err, ro / "res")


def test_out_without_permission(monkeypatch, capsys, tmp_path, no_synthesis):
    """As root nothing is read-only, so the permission check is made to fail."""
    monkeypatch.setattr(_checks.os, "access", lambda path, mode: False)
    code, _, err = run(monkeypatch, capsys, "synthesize", "--quiet", "--out", tmp_path / "res")
    assert code == 2 and "no permission to write in" in one_error_line(err, tmp_path / "res")
    assert not (tmp_path / "res").exists()


def test_out_creation_fails_cleanly(monkeypatch, tmp_path):
    def refuse(*a, **k):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(_checks.tempfile, "mkdtemp", refuse)
    with pytest.raises(OptionError, match="cannot create the folder \\(Permission denied\\)"):
        with _checks.staged_output(tmp_path / "res", _checks.SYNTHESIS_RESULT):
            pass


@pytest.mark.parametrize("command", ["synthesize", "experiments"])
def test_out_non_empty_foreign_folder_needs_force(monkeypatch, capsys, tmp_path, fake_experiments, command):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "thesis.tex").write_text("keep me")
    if command == "synthesize":
        import graspmatch.pipeline

        monkeypatch.setattr(graspmatch.pipeline, "synthesize", lambda *a, **k: (_ for _ in ()).throw(_Reached()))
    code, _, err = run(monkeypatch, capsys, command, "--quiet", "--out", out)
    assert code == 2
    line = one_error_line(err, out, "--force")
    assert "not empty" in line and "thesis.tex" in line
    if command == "experiments":
        code, _, err = run(monkeypatch, capsys, command, "--quiet", "--out", out, "--force")
        assert code == 0, err
        assert (out / "thesis.tex").read_text() == "keep me" and (out / "report.md").is_file()


def test_experiments_previous_result_is_replaced(monkeypatch, capsys, tmp_path, fake_experiments):
    out = tmp_path / "rep"
    assert run(monkeypatch, capsys, "experiments", "--quiet", "--out", out)[0] == 0
    (out / "stale.png").write_text("old figure")  # a previous report may hold more figures
    code, stdout, err = run(monkeypatch, capsys, "experiments", "--quiet", "--out", out)
    assert code == 0, err
    assert sorted(p.name for p in out.iterdir()) == ["renders", "report.md", "results.json"]
    assert fake_experiments[-1] != out and not fake_experiments[-1].exists()  # written beside, renamed
    assert str(out / "report.md") in stdout
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary folder left


@pytest.mark.parametrize("interrupt", [KeyboardInterrupt, RuntimeError])
def test_interrupted_experiments_leave_no_result(monkeypatch, capsys, tmp_path, interrupt):
    import graspmatch.experiments

    def half(out, config, progress=None):
        (Path(out) / "report.md").write_text("half")
        raise interrupt("stop")

    monkeypatch.setattr(graspmatch.experiments, "run_experiments", half)
    out = tmp_path / "rep"
    if interrupt is KeyboardInterrupt:
        code, _, err = run(monkeypatch, capsys, "experiments", "--quiet", "--out", out)
        assert code == 130 and "interrupted" in one_error_line(err)
    else:
        with pytest.raises(RuntimeError):
            run(monkeypatch, capsys, "experiments", "--quiet", "--out", out)
    assert list(tmp_path.iterdir()) == []  # neither the result nor the temporary folder


def test_interrupted_synthesis_keeps_the_previous_result(monkeypatch, capsys, tmp_path):
    import graspmatch.pipeline

    out = tmp_path / "res"
    out.mkdir()
    (out / "grasps.json").write_text('{"old": true}')
    (out / "grasp_01.glb").write_bytes(b"old")

    def half(res, d, **kw):
        (Path(d) / "grasps.json").write_text("{")  # half written
        raise KeyboardInterrupt

    monkeypatch.setattr(graspmatch.pipeline, "synthesize", lambda *a, **k: object())
    monkeypatch.setattr(graspmatch.pipeline, "write_outputs", half)
    code, _, err = run(monkeypatch, capsys, "synthesize", "--quiet", "--out", out)
    assert code == 130 and "interrupted" in one_error_line(err)
    assert (out / "grasps.json").read_text() == '{"old": true}'
    assert sorted(p.name for p in tmp_path.iterdir()) == ["res"]


def test_check_out_dir_modes(tmp_path):
    kind = _checks.SYNTHESIS_RESULT
    assert _checks.check_out_dir(tmp_path / "new", kind) == "new"
    assert _checks.check_out_dir(tmp_path, kind) == "new"  # empty
    (tmp_path / "grasps.json").write_text("{}")
    (tmp_path / "grasp_01.glb").write_bytes(b"")
    (tmp_path / "grasp_01.png").write_bytes(b"")  # `render` writes these beside
    assert _checks.check_out_dir(tmp_path, kind) == "replace"
    (tmp_path / "notes.txt").write_text("")
    with pytest.raises(OptionError, match="not empty"):
        _checks.check_out_dir(tmp_path, kind)
    assert _checks.check_out_dir(tmp_path, kind, force=True) == "merge"


# --------------------------------------------------------------------------- option values


@pytest.mark.parametrize(
    ("args", "option"),
    [
        (["synthesize", "--seed", "-1"], "--seed"),
        (["experiments", "--out", "x", "--seed", "-1"], "--seed"),
        (["synthesize", "--top", "0"], "--top"),
        (["synthesize", "--top", "-1"], "--top"),
        (["synthesize", "--poses", "0"], "--poses"),
        (["synthesize", "--mass", "-2"], "--mass"),
        (["synthesize", "--mass", "nan"], "--mass"),
        (["synthesize", "--mass", "1e-300"], "--mass"),
        (["quality", "--example", "--index", "-1"], "--index"),
        (["quality", "--example", "--mass", "inf"], "--mass"),
        (["quality", "--example", "--mu", "abc"], "--mu"),
        (["synthesize", "--no-such-option"], "--no-such-option"),
        (["view", "folder", "--port", "70000"], "--port"),
        (["render", "grasps.json", "--out", "/dev/null/x"], "/dev/null"),
    ],
)
def test_bad_option_values(monkeypatch, capsys, no_synthesis, fake_experiments, args, option):
    tail = {"quality": ["--json"], "view": [], "render": []}.get(args[0], ["--quiet"])
    code, _, err = run(monkeypatch, capsys, *args, *tail)
    assert code == 2
    one_error_line(err, option)
    assert not fake_experiments


def test_pipeline_rejects_bad_seed_and_top():
    from graspmatch.pipeline import synthesize

    with pytest.raises(OptionError, match="--seed"):
        synthesize("builtin:mug", seed=-1)
    with pytest.raises(OptionError, match="--top"):
        synthesize("builtin:mug", top=0)


def test_quality_index_out_of_range(monkeypatch, capsys, tmp_path):
    from graspmatch.example import example_grasp
    from graspmatch.grasp import load_grasp

    g = example_grasp().to_json()
    p = tmp_path / "grasps.json"
    p.write_text(json.dumps({"format": "graspmatch.grasps", "version": 2, "grasps": [g, g]}))
    with pytest.raises(GraspFileError, match="index -1 out of range"):
        load_grasp(p, -1)
    assert run(monkeypatch, capsys, "quality", p, "--index", "1", "--json")[0] == 0
    code, _, err = run(monkeypatch, capsys, "quality", p, "--index", "2")
    assert code == 2 and "out of range" in one_error_line(err, p)


# --------------------------------------------------------------------------- task files


@pytest.mark.parametrize(("value", "message"), [(1e-300, "has size 1e-300"), (1e200, "has size 1e+200")])
def test_task_wrench_too_small_or_large(monkeypatch, capsys, tmp_path, value, message):
    p = tmp_path / "task.json"
    p.write_text(json.dumps({"wrenches": [[0, 0, value, 0, 0, 0]]}))
    from graspmatch.quality.task import load_task

    with pytest.raises(TaskError, match=re.escape(message)):
        load_task(p)
    code, _, err = run(monkeypatch, capsys, "quality", "--example", "--task", p)
    assert code == 2 and message in one_error_line(err, p)


def test_huge_task_warns_and_says_cannot_hold(monkeypatch, capsys, tmp_path):
    p = tmp_path / "task.json"
    p.write_text(json.dumps({"wrenches": [[0, 0, 1e30, 0, 0, 0]]}))
    code, out, err = run(monkeypatch, capsys, "quality", "--example", "--task", p, "--json")
    assert code == 0
    res = json.loads(out)[0]
    assert res["holds"] is False and res["Q"] < 1e-25
    assert any("above what a human hand can exert" in w for w in res["warnings"])
    assert "warning:" in err and "609 N" in err and "cannot hold" in err
    code, out, _ = run(monkeypatch, capsys, "quality", "--example", "--task", p)
    assert code == 0 and "cannot hold" in out


def test_normal_task_gives_no_warning(monkeypatch, capsys):
    code, out, err = run(monkeypatch, capsys, "quality", "--example", "--json")
    assert code == 0
    res = json.loads(out)[0]
    assert res["holds"] is True and res["warnings"] == [] and "warning" not in err


@pytest.mark.parametrize(("mu", "warned"), [(0.01, True), (5.0, True), (0.05, False), (2.0, False), (0.5, False)])
def test_mu_outside_skin_range_warns(monkeypatch, capsys, mu, warned):
    code, out, err = run(monkeypatch, capsys, "quality", "--example", "--mu", mu, "--json")
    assert code == 0
    warns = json.loads(out)[0]["warnings"]
    assert any("friction coefficient" in w for w in warns) == warned
    assert ("0.05-2" in err) == warned


def test_heavy_object_cannot_hold(monkeypatch, capsys):
    code, out, err = run(monkeypatch, capsys, "quality", "--example", "--mass", "1000", "--json")
    res = json.loads(out)[0]
    assert code == 0 and res["holds"] is False and 0 < res["Q"] < 1
    assert "cannot hold the task" in err


def test_synthesis_warnings():
    w = _checks.synthesis_warnings([[0, 0, 2000.0, 0, 0, 0]], 3.0, [3.0, 0.5])
    assert len(w) == 3 and "1 of 2 grasp(s) have Q < 1" in w[2] and "mu = 3" in w[1] and "2e+03 N" in w[0]
    assert _checks.synthesis_warnings([[0, 0, 5.0, 0, 0, 0]], 0.5, [3.0]) == []
    assert _checks.synthesis_warnings([[0, 0, 0, 0, 0, 200.0]], 0.5, []) != []  # 200 N m > 113 N m


def test_synthesize_huge_task_end_to_end(monkeypatch, capsys, tmp_path):
    """A real (small) synthesis with a 1e30 N task: every grasp says it cannot hold, the result
    carries the warnings, and the staged --out folder is complete."""
    p = tmp_path / "task.json"
    p.write_text(json.dumps({"wrenches": [[0, 0, 1e30, 0, 0, 0]]}))
    out = tmp_path / "res"
    code, stdout, err = run(
        monkeypatch, capsys, "synthesize", "builtin:mug", "--poses", 2, "--top", 2, "--task", p, "--out", out, "--quiet"
    )
    assert code == 0, err
    data = json.loads((out / "grasps.json").read_text())
    assert data["grasps"] and all(g["quality"]["Q"] < 1 for g in data["grasps"])
    assert any("above what a human hand can exert" in w for w in data["warnings"])
    assert any(f"{len(data['grasps'])} of {len(data['grasps'])} grasp(s) have Q < 1" in w for w in data["warnings"])
    assert "(cannot hold)" in stdout and "warning:" in err
    glbs = [f"grasp_{i:02d}.glb" for i in range(1, len(data["grasps"]) + 1)]
    assert sorted(x.name for x in out.iterdir()) == sorted([*glbs, "grasps.json", "object.ply"])
    assert [x.name for x in tmp_path.iterdir() if x.name.startswith(".")] == []


# --------------------------------------------------------------------------- databases


def _db_copy(tmp_path: Path, **meta_changes) -> Path:
    d = tmp_path / "db"
    shutil.copytree(BUILTIN_DB / "records", d / "records")
    shutil.copytree(BUILTIN_DB / "meshes", d / "meshes")
    meta = json.loads((BUILTIN_DB / "database.json").read_text())
    meta.update(meta_changes)
    (d / "database.json").write_text(json.dumps(meta))
    return d


def test_database_json_not_utf8(monkeypatch, capsys, tmp_path):
    d = _db_copy(tmp_path)
    (d / "database.json").write_bytes((d / "database.json").read_bytes().replace(b'"builtin"', b'"caf\xe9"'))
    code, out, err = run(monkeypatch, capsys, "db", "validate", "--database", d)
    assert code == 1 and "cannot read the database file" in out
    one_error_line(err, d)
    code, _, err = run(monkeypatch, capsys, "db", "list", "--database", d)
    assert code == 2 and "utf-8" in one_error_line(err, d / "database.json")


def test_database_future_version(monkeypatch, capsys, tmp_path):
    d = _db_copy(tmp_path, version=999)
    with pytest.raises(DatabaseError, match="version 999 is newer"):
        load_database(d)
    code, _, err = run(monkeypatch, capsys, "db", "list", "--database", d)
    assert code == 2 and "newer than this graspmatch" in one_error_line(err, d / "database.json")
    code, out, _ = run(monkeypatch, capsys, "db", "validate", "--database", d)
    assert code == 1 and "version 999 is newer" in out


def test_record_future_version(tmp_path):
    d = _db_copy(tmp_path)
    rec = d / "records" / "mug.json"
    rec.write_text(json.dumps({**json.loads(rec.read_text()), "version": 2}))
    with pytest.raises(DatabaseError, match=re.escape("mug.json: record version 2 is newer")):
        load_database(d)


def test_database_order_names_a_missing_record(monkeypatch, capsys, tmp_path):
    import graspmatch.query as query_mod

    d = _db_copy(tmp_path)
    meta = json.loads((d / "database.json").read_text())
    (d / "database.json").write_text(json.dumps({**meta, "order": [*meta["order"], "ghost"]}))
    with pytest.raises(DatabaseError, match=re.escape("order lists 'ghost', but there is no records/ghost.json")):
        load_database(d)
    monkeypatch.setattr(query_mod, "load_query", lambda *a, **k: None)  # the query is not the point here
    code, _, err = run(monkeypatch, capsys, "match", "--database", d)
    assert code == 2 and "ghost" in one_error_line(err, d / "database.json")


@pytest.mark.parametrize("order", ["mug", [1, 2]])
def test_database_order_wrong_type(tmp_path, order):
    d = _db_copy(tmp_path, order=order)
    with pytest.raises(DatabaseError, match="order must be a list of record names"):
        load_database(d)


# --------------------------------------------------------------------------- grasp, grasps and pose files


def test_grasps_file_future_version(monkeypatch, capsys, tmp_path):
    from graspmatch.commands.render import read_grasps_for_render
    from graspmatch.example import example_grasp
    from graspmatch.grasp import load_grasps
    from graspmatch.viewer import load_result_folder

    g = example_grasp().to_json()
    p = tmp_path / "grasps.json"
    p.write_text(json.dumps({"format": "graspmatch.grasps", "version": 999, "grasps": [{**g, "glb": "g.glb"}]}))
    (tmp_path / "g.glb").write_bytes(b"")
    for read in (load_grasps, read_grasps_for_render, lambda _: load_result_folder(tmp_path)):
        with pytest.raises(GraspFileError, match="grasps file version 999 is newer"):
            read(p)
    code, _, err = run(monkeypatch, capsys, "quality", p)
    assert code == 2 and "version 999" in one_error_line(err, p)
    single = tmp_path / "one.json"
    single.write_text(json.dumps({**g, "version": 999}))
    code, _, err = run(monkeypatch, capsys, "quality", single)
    assert code == 2 and "version 999" in one_error_line(err, single)


def test_pose_file_future_version(tmp_path):
    from graspmatch.database.add import read_pose_file
    from graspmatch.example import example_grasp

    p = tmp_path / "pose.json"
    p.write_text(json.dumps({**example_grasp().to_json(), "version": 7}))
    with pytest.raises(GraspFileError, match="pose file version 7 is newer"):
        read_pose_file(p)


# --------------------------------------------------------------------------- the entry point


def test_usage_errors_are_one_line(monkeypatch, capsys):
    code, _, err = run(monkeypatch, capsys, "db", "show")
    assert code == 2 and "Missing argument" in one_error_line(err, "db show")


def test_os_error_naming_a_file_is_one_line(monkeypatch, capsys, tmp_path):
    import graspmatch.pipeline

    def full(res, d, **kw):
        raise OSError(28, "No space left on device", str(Path(d) / "grasp_01.glb"))

    monkeypatch.setattr(graspmatch.pipeline, "synthesize", lambda *a, **k: object())
    monkeypatch.setattr(graspmatch.pipeline, "write_outputs", full)
    code, _, err = run(monkeypatch, capsys, "synthesize", "--quiet", "--out", tmp_path / "res")
    assert code == 2 and "No space left on device" in one_error_line(err, "grasp_01.glb")
    assert list(tmp_path.iterdir()) == []


def test_exit_codes_are_documented():
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    section = readme[readme.index("## Exit codes") :]
    for code in _checks.EXIT_CODES:
        assert f"| {code} |" in section
