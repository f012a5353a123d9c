"""``graspmatch batch``: inputs, summary, errors as rows, resumption, identity with synthesize, Dask.

The Dask tests run real clusters on 127.0.0.1: a local cluster killed with SIGKILL mid-run and
resumed, and a batch submitted through ``--scheduler`` to a ``dask scheduler`` and a
``dask worker`` started as separate processes.  Objects are built-in shapes with one candidate
pose (a few seconds each on a quiet machine).
"""

from __future__ import annotations

import csv
import json
import os
import pickle
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

import graspmatch
from graspmatch.catalogue import PreloadedDatabase, collect_inputs, prepare_database
from graspmatch.errors import InputFileError, OptionError
from graspmatch.viewer import load_result_folder

CLI = [sys.executable, "-c", "from graspmatch.cli import main; main()"]

#: Quick options for every test batch.
QUICK = {"poses": 1, "top": 2}
QUICK_ARGS = ["--poses", "1", "--top", "2"]

OBJECTS = ["builtin:mug", "builtin:phone", "builtin:water_bottle"]


def _corrupt(tmp: Path) -> Path:
    p = tmp / "broken.ply"
    p.write_text("ply\nformat ascii 1.0\nelement vertex 3\nthis is not a mesh\n")
    return p


def _env() -> dict[str, str]:
    """The environment for subprocesses: this checkout's graspmatch first on the path."""
    src = str(Path(__file__).resolve().parents[1] / "src")
    env = dict(os.environ)
    env["PYTHONPATH"] = src + os.pathsep + env.get("PYTHONPATH", "")
    return env


@pytest.fixture(scope="module")
def done(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[dict], Path]:
    """One in-process batch of two built-in objects and a corrupt mesh."""
    tmp = tmp_path_factory.mktemp("batch")
    bad = _corrupt(tmp)
    out = tmp / "out"
    rows = graspmatch.batch([OBJECTS[0], OBJECTS[1], bad], out, workers=0, **QUICK)
    return out, rows, bad


# ------------------------------------------------------------------ inputs


def test_inputs_folders_manifests_and_unique_names(tmp_path: Path) -> None:
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    for p in ("a/cup.ply", "a/cup.stl", "b/cup.obj", "a/notes.txt"):
        (tmp_path / p).write_text("x")
    (tmp_path / "m.csv").write_text("path,units,up,mass_kg,region\nb/cup.obj,mm,+y,0.2,\nbuiltin:mug,,,,\n")
    items = collect_inputs([tmp_path / "a", tmp_path / "m.csv", "builtin:mug"])
    assert [i.name for i in items] == ["cup", "cup-2", "cup-3", "mug", "mug-2"]
    assert items[2].source == str((tmp_path / "b/cup.obj").resolve())
    assert items[2].overrides == {"units": "mm", "up": "+y", "mass_kg": 0.2}
    assert items[3].overrides == {}
    # a manifest without a header: columns in order
    (tmp_path / "n.csv").write_text("b/cup.obj,cm\n")
    (item,) = collect_inputs([tmp_path / "n.csv"])
    assert item.overrides == {"units": "cm"}
    with pytest.raises(InputFileError, match="no such file or folder"):
        collect_inputs([tmp_path / "missing.ply"])
    (tmp_path / "bad.csv").write_text("path,colour\nx.ply,red\n")
    with pytest.raises(InputFileError, match="unknown column"):
        collect_inputs([tmp_path / "bad.csv"])
    (tmp_path / "mass.csv").write_text("path,mass_kg\nx.ply,heavy\n")
    with pytest.raises(InputFileError, match="row 1: mass_kg 'heavy' is not a number"):
        collect_inputs([tmp_path / "mass.csv"])


def test_every_synthesize_option_is_a_batch_option() -> None:
    """The batch command's options are built from synthesize's: a new synthesize option appears in batch."""
    import inspect

    from graspmatch.catalogue import OUTPUT_OPTIONS
    from graspmatch.commands import batch as batch_cmd
    from graspmatch.commands import synthesize as synth_cmd
    from graspmatch.pipeline import synthesize

    theirs = set(inspect.signature(synth_cmd.synthesize_cmd).parameters) - set(batch_cmd._NOT_PASSED)
    ours = set(inspect.signature(batch_cmd.batch_cmd).parameters)
    assert theirs <= ours
    assert {"inputs", "out", "workers", "scheduler", "retry_failed", "quiet"} <= ours
    keywords = set(inspect.signature(synthesize).parameters) | set(OUTPUT_OPTIONS)
    assert {batch_cmd._RENAMED.get(n, n) for n in theirs} <= keywords  # each reaches synthesize() by name


def test_unknown_option_is_refused(tmp_path: Path) -> None:
    with pytest.raises(OptionError, match="unknown synthesize option"):
        graspmatch.batch(["builtin:mug"], tmp_path, workers=0, colour="red")


# ------------------------------------------------------------------ one batch


def test_summary_rows_and_files(done: tuple[Path, list[dict], Path]) -> None:
    out, rows, bad = done
    assert [r["object"] for r in rows] == ["mug", "phone", "broken"]
    ok = [r for r in rows if r["status"] == "ok"]
    assert len(ok) == 2
    for r in ok:
        data = json.loads((out / r["folder"] / "grasps.json").read_text())
        best = data["grasps"][0]
        assert r["pose"] == best["pose"] and r["Q"] == best["quality"]["Q"] > 0
        assert r["contacts_achieved"] == best["contacts_achieved"] <= r["contacts_desired"]
        assert r["max_penetration_m"] == best["max_penetration_m"]
        assert r["grasps"] == len(data["grasps"]) <= QUICK["top"]
        assert r["seconds"] > 0 and r["features"] == "preloaded"
        load_result_folder(out / r["folder"])  # a complete synthesize --out folder
    err = rows[2]
    assert err["status"] == "error" and str(bad) in err["reason"] and err["folder"] == ""
    assert not (out / "broken").exists()
    with open(out / "summary.csv", newline="") as f:
        table = list(csv.DictReader(f))
    assert [t["object"] for t in table] == ["mug", "phone", "broken"]
    assert [t["status"] for t in table] == ["ok", "ok", "error"]
    assert float(table[0]["Q"]) == pytest.approx(rows[0]["Q"])
    summary = json.loads((out / "summary.json").read_text())
    assert summary["ok"] == 2 and summary["failed"] == 1 and len(summary["rows"]) == 3
    index = (out / "index.html").read_text()
    for r in ok:
        assert f'href="{r["view"]}"' in index and (out / r["view"]).is_file()
        if r.get("thumbnail"):
            assert f'src="{r["thumbnail"]}"' in index and (out / r["thumbnail"]).stat().st_size > 1000
    assert not list((out / "_batch" / "tmp").glob("*"))


def test_results_identical_to_synthesize_one_by_one(done: tuple[Path, list[dict], Path], tmp_path: Path) -> None:
    from graspmatch.pipeline import synthesize, write_outputs

    out = done[0]
    for name, src in (("mug", OBJECTS[0]), ("phone", OBJECTS[1])):
        write_outputs(synthesize(src, **QUICK), tmp_path / name)
        a = json.loads((out / name / "grasps.json").read_text())
        b = json.loads((tmp_path / name / "grasps.json").read_text())
        for d in (a, b):
            d.pop("seconds")
        assert a == b, name
        assert sorted(p.name for p in (out / name).iterdir()) == sorted(p.name for p in (tmp_path / name).iterdir())


def test_rerun_skips_finished_and_redoes_on_change(done: tuple[Path, list[dict], Path], tmp_path: Path) -> None:
    import shutil

    src, first, bad = done  # a copy: the module's folder stays as the other tests expect it
    out = tmp_path / "out"
    shutil.copytree(src, out)
    stamp = (out / "mug" / "grasps.json").stat().st_mtime_ns
    rows = graspmatch.batch([OBJECTS[0], OBJECTS[1], bad], out, workers=0, **QUICK)
    assert [r["resumed"] for r in rows] == [True, True, True]
    assert [r["status"] for r in rows] == [r["status"] for r in first]
    assert (out / "mug" / "grasps.json").stat().st_mtime_ns == stamp
    # another option: the object is redone (and only the ones asked for are in the summary)
    rows = graspmatch.batch([OBJECTS[0]], out, workers=0, poses=1, top=1)
    assert rows[0]["resumed"] is False and rows[0]["grasps"] == 1
    assert len(json.loads((out / "mug" / "grasps.json").read_text())["grasps"]) == 1


def test_warnings_of_an_object_go_into_its_row(tmp_path: Path) -> None:
    from graspmatch.database.shapes import SHAPES

    mesh = tmp_path / "phone.ply"
    SHAPES["phone"].build().export(mesh)  # metres, but the file does not say so
    (row,) = graspmatch.batch([mesh], tmp_path / "out", workers=0, **QUICK)
    assert row["status"] == "ok", row["reason"]
    assert "units not given; assumed metres" in row["warnings"]
    with open(tmp_path / "out" / "summary.csv", newline="") as f:
        assert "units not given" in next(csv.DictReader(f))["warnings"]


def test_cli_exit_codes(tmp_path: Path) -> None:
    bad = _corrupt(tmp_path)
    r = subprocess.run(
        [*CLI, "batch", str(bad), "--out", str(tmp_path / "o"), "--workers", "0", *QUICK_ARGS],
        capture_output=True,
        text=True,
        timeout=300,
        env=_env(),
    )
    assert r.returncode == 1, r.stderr
    assert "0 of 1 objects ok, 1 failed" in r.stdout and "broken" in r.stdout
    r = subprocess.run(
        [*CLI, "batch", str(tmp_path / "nothing"), "--out", str(tmp_path / "o")],
        capture_output=True,
        text=True,
        timeout=120,
        env=_env(),
    )
    assert r.returncode == 2 and "no such file or folder" in r.stderr and "Traceback" not in r.stderr


# ------------------------------------------------------------------ the feature cache


def test_preloaded_database_never_recomputes_features(monkeypatch: pytest.MonkeyPatch) -> None:
    """Workers receive the features in the pickled database: none is computed there."""
    db = prepare_database({"mode": "fast", "seed": 0})
    clone = pickle.loads(pickle.dumps(db))
    import graspmatch.database.store as store

    def fail(*a: object, **k: object) -> None:
        raise AssertionError("features recomputed")

    monkeypatch.setattr(store, "compute_pose_features", fail)
    monkeypatch.setattr(store.Database, "cache_path", lambda self, params=None: Path("/nonexistent/cache.npz"))
    from graspmatch.params import Params

    feats = clone.pose_features(Params(mode="fast", seed=0))
    assert len(feats) == len(clone.records) and clone.misses == 0
    assert isinstance(clone, PreloadedDatabase) and clone._objects == {}


# ------------------------------------------------------------------ Dask


def _records(out: Path) -> list[Path]:
    return sorted((out / "_batch" / "records").glob("*.json"))


def test_jobs_above_one_is_refused_with_dask_workers(tmp_path: Path) -> None:
    """A Dask worker (a daemon process) cannot fork synthesize's pose workers, so each task runs
    with jobs=1 (the sigkill test below runs two poses per object through a local cluster with
    the default jobs); an explicit --jobs > 1 with Dask workers is refused before anything runs."""
    with pytest.raises(OptionError, match="--jobs 2 cannot be used with Dask workers"):
        graspmatch.batch(["builtin:phone"], tmp_path / "out", workers=1, jobs=2)
    assert not (tmp_path / "out").exists()


def _complete(out: Path) -> set[str]:
    """The objects whose record and result folder are both written (a batch writes the record
    first, then moves the folder into place)."""
    return {p.stem for p in _records(out) if (out / p.stem / "grasps.json").is_file()}


def test_sigkill_mid_run_then_resume(tmp_path: Path) -> None:
    out = tmp_path / "out"
    objects = ["builtin:mug", "builtin:phone", "builtin:water_bottle", "builtin:mug"]  # the last is "mug-2"
    # two candidate poses: synthesize would fork pose workers, which a Dask worker cannot (jobs=1 there)
    cmd = [*CLI, "batch", *objects, "--out", str(out), "--workers", "1", "--quiet", "--poses", "2", "--top", "2"]
    proc = subprocess.Popen(cmd, env=_env(), start_new_session=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    t = time.perf_counter()
    try:
        while len(_complete(out)) < 1:
            assert proc.poll() is None, proc.stderr.read().decode()
            assert time.perf_counter() - t < 400, "no object finished in 400 s"
            time.sleep(0.2)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the batch and its Dask workers, at once
        proc.wait(timeout=30)
    finished = _complete(out)
    assert 1 <= len(finished) < len(objects), "kill came too late to test anything"
    stamps = {n: (out / n / "grasps.json").stat().st_mtime_ns for n in finished}
    # only complete folders: every object folder is a complete, loadable result
    folders = [p.name for p in out.iterdir() if p.is_dir() and p.name != "_batch"]
    assert set(folders) <= finished
    for n in folders:
        load_result_folder(out / n)
    r = subprocess.run(cmd, env=_env(), capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr
    rows = json.loads((out / "summary.json").read_text())["rows"]
    names = [row["object"] for row in rows]
    assert names == ["mug", "phone", "water_bottle", "mug-2"]  # every object, once
    assert all(row["status"] == "ok" for row in rows)
    for row in rows:
        assert row["resumed"] == (row["object"] in finished), row["object"]
        assert row["features"] == "preloaded"
        load_result_folder(out / row["folder"])
    for n, s in stamps.items():  # finished ones were not redone
        assert (out / n / "grasps.json").stat().st_mtime_ns == s
    assert sorted(p.name for p in out.iterdir() if p.is_dir()) == sorted([*names, "_batch"])
    assert not list((out / "_batch" / "tmp").glob("*"))


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_batch_on_an_existing_scheduler(tmp_path: Path) -> None:
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    dask = [sys.executable, "-m", "dask", "scheduler"]  # `dask scheduler`, this interpreter's
    worker = [sys.executable, "-m", "dask", "worker"]
    procs = [
        subprocess.Popen(
            [*dask, "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
            env=_env(),
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
    ]
    try:
        t = time.perf_counter()
        while True:
            try:
                socket.create_connection(("127.0.0.1", port), timeout=1).close()
                break
            except OSError:
                assert time.perf_counter() - t < 60, "dask scheduler did not start"
                time.sleep(0.3)
        procs.append(
            subprocess.Popen(
                [*worker, address, "--nthreads", "1", "--nworkers", "1", "--no-dashboard", "--host", "127.0.0.1"],
                env=_env(),
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
            )
        )
        bad = _corrupt(tmp_path)
        out = tmp_path / "out"
        r = subprocess.run(
            [*CLI, "batch", "builtin:phone", str(bad), "--out", str(out), "--scheduler", address, *QUICK_ARGS],
            env=_env(),
            capture_output=True,
            text=True,
            timeout=600,
        )
        assert r.returncode == 1, r.stderr  # the corrupt mesh failed, the phone did not
        rows = json.loads((out / "summary.json").read_text())["rows"]
        assert [(row["object"], row["status"]) for row in rows] == [("phone", "ok"), ("broken", "error")]
        assert rows[0]["features"] == "preloaded"
        load_result_folder(out / "phone")
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
