"""Records that drop their own object in simulation (graspmatch.database.held, ``db simulate``)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from graspmatch.commands import db as db_cmd
from graspmatch.commands import match as match_cmd
from graspmatch.database.held import HELD_FILE, HELD_FORMAT, load_held, record_hash, simulate_database
from graspmatch.database.record import load_record, save_record
from graspmatch.database.store import builtin_database_path, load_database, write_database_meta
from graspmatch.match import match_scores, query_features
from graspmatch.params import Params
from graspmatch.pipeline import _without_dropped_records, synthesize
from helpers import invoke


def _copy_builtin(dest: Path, names: list[str] | None = None) -> Path:
    """The built-in database's records (``names``, default all) and meshes in ``dest``."""
    src = builtin_database_path()
    db = load_database(src)
    keep = db.names if names is None else names
    write_database_meta(dest, "copy", keep)
    for n in keep:
        rec = db.record(n)
        shutil.copy(src / "records" / f"{n}.json", dest / "records" / f"{n}.json")
        mesh = dest / rec.object.mesh
        mesh.parent.mkdir(parents=True, exist_ok=True)
        if not mesh.exists():
            shutil.copy(src / rec.object.mesh, mesh)
    return dest


def _write_verdicts(root: Path, dropped: set[str]) -> None:
    """A held.json marking ``dropped`` as dropping their object and the others as held."""
    db = load_database(root)
    doc = {
        "format": HELD_FORMAT,
        "version": 1,
        "protocol": {},
        "records": {
            r.name: {
                "hash": record_hash(db, r),
                "held": r.name not in dropped,
                "held_directions": 0 if r.name in dropped else 6,
                "error": None,
            }
            for r in db.records
        },
    }
    (root / HELD_FILE).write_text(json.dumps(doc))


def test_verdicts_of_changed_records_are_ignored(tmp_path) -> None:
    root = _copy_builtin(tmp_path / "db")
    db = load_database(root)
    assert load_held(db).records == {} and load_held(db).path is None  # no file: no verdicts
    _write_verdicts(root, {"mouse", "phone"})
    v = load_held(load_database(root))
    assert v.dropped() == {"mouse", "phone"} and len(v.records) == len(db)
    # a record edited since its verdict: the verdict no longer counts
    rec = load_record(root / "records" / "mouse.json")
    save_record(rec.model_copy(update={"grasp_type": "edited"}), root / "records" / "mouse.json")
    v = load_held(load_database(root))
    assert "mouse" not in v.records and v.dropped() == {"phone"}
    code, res = invoke([db_cmd], "db", "validate", "--database", root)
    assert code == 0 and "no problems" in res.stdout
    assert "1 record(s) have no current simulation verdict" in res.stderr and "(mouse)" in res.stderr
    # ... nor a verdict whose mesh changed
    mesh = root / db.record("phone").object.mesh
    mesh.write_bytes(mesh.read_bytes() + b"\n")
    assert "phone" not in load_held(load_database(root)).records
    # a file that is not a verdict file: a clear error naming it
    (root / HELD_FILE).write_text('{"format": "something else"}')
    with pytest.raises(Exception, match=r"held\.json: not a graspmatch\.held file"):
        load_held(load_database(root))


def test_fast_mode_skips_dropped_records_and_paper_mode_does_not(tmp_path) -> None:
    root = _copy_builtin(tmp_path / "db")
    params = Params.preset("fast")
    mesh = None  # the built-in spray bottle
    # the two best poses by E^w for the spray bottle, with every record tried
    before = synthesize(mesh, database=root, poses=3, seed=0)
    order = [c["pose"] for c in before.candidates]
    assert before.parameters["dropped_records_skipped"] == 0
    first = order[0]
    _write_verdicts(root, {first})
    # `graspmatch match` says which poses fast mode skips (and says nothing without held.json)
    code, res = invoke([match_cmd], "match", "--database", root, "--json")
    assert code == 0, res.output
    rows = json.loads(res.stdout)
    assert {r["pose"] for r in rows if r["drops_own_object"]} == {first}
    code, res = invoke([match_cmd], "match", "--json")
    assert code == 0 and all("drops_own_object" not in r for r in json.loads(res.stdout))
    after = synthesize(mesh, database=root, poses=3, seed=0)
    assert first not in {c["pose"] for c in after.candidates}
    assert all(g.pose != first for g in [*after.grasps, *after.rejected, *after.unranked])
    assert after.parameters["dropped_records_skipped"] == 1
    # the others keep their E^w order
    db = load_database(root)
    q = query_features(after.graspable, None, params)
    full = [s.pose for s in match_scores(db, q, params)]
    assert [c["pose"] for c in after.candidates][:3] == [p for p in full if p != first][:3]
    # paper mode tries every record
    paper = synthesize(mesh, database=root, poses=3, seed=0, mode="paper")
    assert paper.parameters["dropped_records_skipped"] == 0
    assert paper.candidates[0]["pose"] == match_scores(db, q, Params.preset("paper"))[0].pose
    # when every record drops its object, none is left out (a result rather than no candidate)
    _write_verdicts(root, set(db.names))
    scores = match_scores(db, q, params)
    assert _without_dropped_records(load_database(root), scores, params) == (scores, 0)


def test_simulate_database_writes_verdicts_incrementally(tmp_path) -> None:
    pytest.importorskip("mujoco")
    root = _copy_builtin(tmp_path / "db", ["softball", "cd_case"])
    db = load_database(root)
    verdicts, n = simulate_database(db, jobs=1)
    assert n == 2 and set(verdicts.records) == {"softball", "cd_case"}
    data = json.loads((root / HELD_FILE).read_text())
    assert data["format"] == HELD_FORMAT and data["version"] == 1 and data["protocol"]["held_direction"] == "-z"
    for name, v in data["records"].items():
        assert v["hash"] == record_hash(db, db.record(name))
        assert isinstance(v["held"], bool) and 0 <= v["held_directions"] <= 6
        assert v["held"] == (verdicts.records[name]["held"])
    # nothing new: nothing simulated again; the same verdicts
    again, n = simulate_database(load_database(root), jobs=1)
    assert n == 0 and again.records == verdicts.records
    # an edited record is simulated again, alone; --force: all of them
    rec = load_record(root / "records" / "cd_case.json")
    save_record(rec.model_copy(update={"grasp_type": "edited"}), root / "records" / "cd_case.json")
    _, n = simulate_database(load_database(root), jobs=1)
    assert n == 1
    _, n = simulate_database(load_database(root), jobs=1, force=True)
    assert n == 2


def test_cli_db_simulate(tmp_path) -> None:
    pytest.importorskip("mujoco")
    root = _copy_builtin(tmp_path / "db", ["softball"])
    code, res = invoke([db_cmd], "db", "simulate", "--database", root, "--quiet", "--jobs", "1")
    assert code == 0, res.output
    assert "records hold their own object in simulation (1 simulated now)" in res.output
    assert (root / HELD_FILE).is_file()
    verdict = load_held(load_database(root)).records["softball"]
    code, res = invoke([db_cmd], "db", "list", "--database", root)
    assert code == 0 and "holds its object" in res.output
    assert f"{'yes' if verdict['held'] else 'no'} ({verdict['held_directions']})" in res.output
    # the built-in database is part of the package: refused, with what to do instead
    code, res = invoke([db_cmd], "db", "simulate", "--database", "builtin", "--quiet")
    assert code == 2
    assert "graspmatch db build DIR --builtin" in str(res.exception)
    assert not (builtin_database_path() / HELD_FILE).exists()
