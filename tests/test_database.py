"""Grasp database: records, the folder store and its cache, ``db add``, and the ``db`` commands."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh
from pydantic import ValidationError

from graspmatch.commands import db as db_cmd
from graspmatch.commands import match as match_cmd
from graspmatch.database import store
from graspmatch.database.add import add_grasp, find_contacts, parse_pose, read_pose_file
from graspmatch.database.record import GraspRecord, largest_triangle, load_record, save_record
from graspmatch.database.store import builtin_database_path, load_database, write_database_meta
from graspmatch.errors import DatabaseError, GraspFileError, MeshError
from graspmatch.example import EXAMPLE_CYLINDER_HEIGHT_M, EXAMPLE_CYLINDER_RADIUS_M, example_grasp
from graspmatch.hand.model import JOINT_NAMES, HandModel
from graspmatch.objects import load_object
from graspmatch.region import RegionError
from helpers import invoke

SMALL = ("baseball", "mug", "phone")


# ----------------------------------------------------------------------------- helpers
def _builtin_record(name: str = "mug") -> dict:
    return json.loads((builtin_database_path() / "records" / f"{name}.json").read_text())


def _make_small_db(root: Path, names=SMALL) -> Path:
    """A database folder holding copies of some built-in records and meshes."""
    write_database_meta(root, "small", list(names))
    for n in names:
        rec = _builtin_record(n)
        shutil.copyfile(builtin_database_path() / rec["object"]["mesh"], root / rec["object"]["mesh"])
        (root / "records" / f"{n}.json").write_text(json.dumps(rec))
    return root



def run_cli(*args: str):
    """Invoke the db and match commands as ``graspmatch.cli.main`` does (errors -> exit 2)."""
    return invoke([db_cmd, match_cmd], *args)


@pytest.fixture(scope="module")
def cylinder_case(tmp_path_factory):
    """The example power grasp of a 6 cm x 12 cm cylinder: a mesh file and a pose file."""
    d = tmp_path_factory.mktemp("cyl")
    g = example_grasp()
    mesh = trimesh.creation.cylinder(radius=EXAMPLE_CYLINDER_RADIUS_M, height=EXAMPLE_CYLINDER_HEIGHT_M, sections=128)
    mesh.export(d / "cylinder.stl")
    pose = {"T_object_hand": g.T_object_hand, "joint_angles": g.joint_angles, "hand": g.hand.model_dump()}
    (d / "pose.json").write_text(json.dumps(pose))
    return d / "cylinder.stl", d / "pose.json", g


# ----------------------------------------------------------------------------- records
def test_record_validation_errors():
    good = _builtin_record("mug")
    GraspRecord.model_validate(good)

    bad = json.loads(json.dumps(good))
    bad["contacts"][0]["id"] = 38
    with pytest.raises(ValidationError, match="less than or equal to 37"):
        GraspRecord.model_validate(bad)

    bad = json.loads(json.dumps(good))
    bad["contacts"][0]["name"] = "thumb_tip"
    with pytest.raises(ValidationError, match="contact id 0 is 'index_distal_pad', not 'thumb_tip'"):
        GraspRecord.model_validate(bad)

    bad = json.loads(json.dumps(good))
    bad["contacts"][1] = dict(bad["contacts"][0])
    with pytest.raises(ValidationError, match="unique"):
        GraspRecord.model_validate(bad)

    bad = json.loads(json.dumps(good))
    T = np.asarray(bad["T_object_hand"])
    T[:3, :3] *= 1.5  # scaled: not rigid
    bad["T_object_hand"] = T.tolist()
    with pytest.raises(ValidationError, match="rigid"):
        GraspRecord.model_validate(bad)

    bad = json.loads(json.dumps(good))
    T = np.asarray(bad["T_object_hand"])
    T[:3, 0] *= -1.0  # a reflection
    bad["T_object_hand"] = T.tolist()
    with pytest.raises(ValidationError, match="rigid"):
        GraspRecord.model_validate(bad)

    bad = json.loads(json.dumps(good))
    bad["contacts"] = bad["contacts"][:2]
    with pytest.raises(ValidationError, match="at least 3 contacts, got 2"):
        GraspRecord.model_validate(bad)

    bad = json.loads(json.dumps(good))
    bad["joint_angles"]["wrist_flex"] = 0.1
    with pytest.raises(ValidationError, match="unknown joint names"):
        GraspRecord.model_validate(bad)


def test_load_record_names_file_and_field(tmp_path):
    bad = _builtin_record("mug")
    bad["contacts"] = bad["contacts"][:1]
    p = tmp_path / "bad.json"
    p.write_text(json.dumps(bad))
    with pytest.raises(DatabaseError, match=r"bad\.json: invalid record at 'contacts'"):
        load_record(p)
    p.write_text("{not json")
    with pytest.raises(DatabaseError, match=r"bad\.json: not valid JSON"):
        load_record(p)


def test_record_round_trip(tmp_path):
    rec = GraspRecord.model_validate(_builtin_record("phone"))
    save_record(rec, tmp_path / "phone.json")
    back = load_record(tmp_path / "phone.json")
    assert back == rec
    np.testing.assert_array_equal(back.T, rec.T)
    np.testing.assert_array_equal(back.q, rec.q)
    assert back.q.shape == (21,)
    assert list(tmp_path.iterdir()) == [tmp_path / "phone.json"]  # no temporary file left


def test_largest_triangle_hand_computed():
    ids = np.array([4, 7, 9, 11])
    P = np.array([[0, 0, 0], [0.01, 0, 0], [0, 0.01, 0], [0.05, 0.05, 0]], float)
    # areas: (4,7,9) 5e-5, (4,7,11) 2.5e-4, (4,9,11) 2.5e-4, (7,9,11) 0.5 |(-1,1) x (4,5)| 1e-4 = 4.5e-4
    assert largest_triangle(ids, P) == (7, 9, 11)
    P[3] = [0.05, -0.05, 0.0]  # now (4,9,11): 2.5e-4, (4,7,11): 2.5e-4, (7,9,11): 0.5 |(-1,1) x (4,-5)| = 0.5e-4
    assert largest_triangle(ids, P) == (4, 7, 11)  # ties: the first in combination order


def test_store_round_trip(tmp_path):
    root = _make_small_db(tmp_path / "db")
    db = load_database(root)
    assert db.names == list(SMALL)
    assert db.name == "small"
    for n in SMALL:
        assert db.record(n) == GraspRecord.model_validate(_builtin_record(n))
    with pytest.raises(DatabaseError, match="no record named 'nope'"):
        db.record("nope")
    obj = db.object(db.record("mug"))
    assert 0.08 < obj.extents_m.max() < 0.14  # the mug is ~12 cm with its handle
    assert db.region_mask(db.record("phone")) is None
    assert db.region_mask(db.record("mug")).sum() > 100


def test_load_database_errors(tmp_path):
    with pytest.raises(DatabaseError, match=r"no database\.json"):
        load_database(tmp_path)
    write_database_meta(tmp_path, "empty", [])
    with pytest.raises(DatabaseError, match="no records"):
        load_database(tmp_path)


# ----------------------------------------------------------------------------- cache
def test_cache_reused_then_rebuilt_on_change(tmp_path, monkeypatch):
    root = _make_small_db(tmp_path / "db")
    calls = []
    real = store.compute_pose_features

    def counting(db, params, progress=None):
        calls.append(db.names)
        return real(db, params, progress=progress)

    monkeypatch.setattr(store, "compute_pose_features", counting)
    db = load_database(root)
    first = db.pose_features()
    assert len(calls) == 1 and len(first) == 3
    caches = sorted((root / "cache").glob("match-*.npz"))
    assert len(caches) == 1

    # same content: reused (a fresh load, no recomputation), identical arrays
    again = load_database(root).pose_features()
    assert len(calls) == 1
    for a, b in zip(first, again, strict=True):
        np.testing.assert_array_equal(a.values, b.values)
        np.testing.assert_array_equal(a.weights, b.weights)
        assert a.epsilon == b.epsilon
    # weights are real numbers: positive somewhere, finite everywhere
    for f in first:
        assert f.values.shape == (len(f.weights), 3) and np.isfinite(f.weights).all() and f.weights.max() > 0
        assert f.epsilon > 0

    # a record changes: new content hash, rebuilt
    rec = load_record(root / "records" / "phone.json")
    save_record(rec.model_copy(update={"grasp_type": "changed"}), root / "records" / "phone.json")
    db2 = load_database(root)
    assert db2.content_hash(store.Params()) != db.content_hash(store.Params())
    db2.pose_features()
    assert len(calls) == 2

    # a mesh file changes: rebuilt too
    mesh = root / "meshes" / "baseball.ply"
    m = trimesh.load(mesh)
    m.apply_scale(1.02)
    m.export(mesh)
    load_database(root).pose_features()
    assert len(calls) == 3
    # a parameter changes: rebuilt
    load_database(root).pose_features(store.Params(match_epsilon_fraction=0.2))
    assert len(calls) == 4
    assert len(list((root / "cache").glob("match-*.npz"))) == 4
    assert not list((root / "cache").glob("*.tmp"))


def test_cache_of_the_per_pose_layout_is_read_and_rewritten_packed(tmp_path, monkeypatch):
    root = _make_small_db(tmp_path / "db")
    first = load_database(root).pose_features()
    (cache,) = (root / "cache").glob("match-*.npz")
    with np.load(cache) as z:
        assert set(z.files) == {"values", "weights", "epsilon", "offsets"}  # a few arrays for all poses
    # the layout of earlier versions: three arrays per pose
    arrays = {}
    for i, f in enumerate(first):
        arrays[f"v{i}"], arrays[f"w{i}"], arrays[f"e{i}"] = f.values, f.weights, np.float64(f.epsilon)
    np.savez(cache, **arrays)
    monkeypatch.setattr(store, "compute_pose_features", lambda *a, **k: pytest.fail("the cache was not read"))
    again = load_database(root).pose_features()
    for a, b in zip(first, again, strict=True):
        np.testing.assert_array_equal(a.values, b.values)
        np.testing.assert_array_equal(a.weights, b.weights)
        assert a.epsilon == b.epsilon
    with np.load(cache) as z:
        assert "offsets" in z.files  # rewritten packed
    assert not list((root / "cache").glob("*.tmp"))


def test_cache_write_is_atomic(tmp_path, monkeypatch):
    root = _make_small_db(tmp_path / "db", names=("baseball", "phone", "mug"))
    db = load_database(root)

    def broken_savez(fh, **arrays):
        fh.write(b"partial")
        raise OSError("disk full")

    monkeypatch.setattr(store.np, "savez", broken_savez)
    with pytest.raises(OSError, match="disk full"):
        db.pose_features()
    assert list((root / "cache").iterdir()) == []  # neither a partial cache nor a temporary file
    monkeypatch.undo()
    db.pose_features()
    files = [p.name for p in (root / "cache").iterdir()]
    assert len(files) == 1 and files[0].startswith("match-") and files[0].endswith(".npz")


def test_corrupt_cache_is_rebuilt(tmp_path):
    root = _make_small_db(tmp_path / "db")
    db = load_database(root)
    good = db.pose_features()
    cache = db.cache_path()
    cache.write_bytes(b"garbage")
    again = db.pose_features()
    np.testing.assert_allclose(again[1].weights, good[1].weights)
    with np.load(cache) as z:
        assert "offsets" in z and "weights" in z  # rewritten, a valid cache again


# ----------------------------------------------------------------------------- db add
def test_add_recovers_cylinder_contacts(tmp_path, cylinder_case):
    mesh, pose_path, g = cylinder_case
    pose = read_pose_file(pose_path)
    rec = add_grasp(tmp_path / "db", mesh, pose.T, pose.q, units="m", grasp_type="power_cylinder")
    ids = set(rec.contact_ids.tolist())
    # every contact of the example (touching within 1 mm) is found at the default 5 mm
    assert set(g.contact_ids.tolist()) <= ids
    assert 20 <= len(ids) <= 38
    hand = HandModel(pose.hand.params())
    P = hand.contact_positions(pose.q) @ pose.T[:3, :3].T + pose.T[:3, 3]
    # recorded positions are the nearest surface points of the hand points, at most 5 mm away
    gap = np.linalg.norm(rec.contact_positions - P[rec.contact_ids], axis=1)
    assert gap.max() <= 0.005 + 1e-9
    r = np.hypot(rec.contact_positions[:, 0], rec.contact_positions[:, 1])
    side = np.abs(rec.contact_positions[:, 2]) < EXAMPLE_CYLINDER_HEIGHT_M / 2 - 0.005
    # on the 128-gon's surface: between the apothem and the radius
    apothem = EXAMPLE_CYLINDER_RADIUS_M * np.cos(np.pi / 128)
    assert np.all((r[side] >= apothem - 1e-6) & (r[side] <= EXAMPLE_CYLINDER_RADIUS_M + 1e-6))
    # normals of the nearest object points: radial on the side (128-gon: within half a facet, 1.4 deg)
    radial = rec.contact_positions[side, :2] / r[side, None]
    n = rec.contact_normals[side]
    assert np.all(np.abs(n[:, 2]) < 1e-9)
    ang = np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", n[:, :2], radial), -1, 1)))
    assert ang.max() < 1.5
    # the example's own normals agree
    ex = {c.id: np.asarray(c.normal) for c in g.contacts}
    for c in rec.contacts:
        if c.id in ex:
            assert np.dot(ex[c.id], c.normal) > np.cos(np.radians(2.0))
    # names, triangle, files
    names = HandModel().contact_names
    assert all(c.name == names[c.id] for c in rec.contacts)
    assert set(rec.alignment_triangle) <= ids
    assert rec.alignment_triangle == largest_triangle(rec.contact_ids, rec.contact_positions)
    root = tmp_path / "db"
    assert (root / "meshes" / "cylinder.stl").read_bytes() == mesh.read_bytes()
    assert rec.object.mesh == "meshes/cylinder.stl" and rec.object.units == "m"
    assert json.loads((root / "database.json").read_text())["order"] == ["cylinder"]
    db = load_database(root)
    assert db.names == ["cylinder"] and db.record("cylinder") == rec
    assert rec.provenance["source"] == "graspmatch db add"


def test_add_contact_distance_is_the_stated_one(tmp_path, cylinder_case):
    mesh, pose_path, _ = cylinder_case
    pose = read_pose_file(pose_path)
    obj = load_object(mesh, units="m")
    hand = HandModel(pose.hand.params())
    for dist in (0.001, 0.005, 0.02):
        found = find_contacts(obj, hand, pose.q, pose.T, dist)
        inside = np.abs(found.all_distances) <= dist
        np.testing.assert_array_equal(found.ids, np.flatnonzero(inside))
    assert len(find_contacts(obj, hand, pose.q, pose.T, 0.001).ids) < len(
        find_contacts(obj, hand, pose.q, pose.T, 0.02).ids)


def test_add_too_few_contacts_says_how_many_and_nearest(tmp_path, cylinder_case):
    mesh, _, g = cylinder_case
    T = g.T.copy()
    T[0, 3] += 0.2  # the hand 20 cm away
    with pytest.raises(DatabaseError, match=r"found 0 potential contact point\(s\) within 5 mm") as e:
        add_grasp(tmp_path / "db", mesh, T, g.q, units="m")
    assert "nearest" in str(e.value) and " mm" in str(e.value) and "--contact-distance" in str(e.value)
    assert not (tmp_path / "db").exists()  # nothing written


def test_add_errors(tmp_path, cylinder_case):
    mesh, _, g = cylinder_case
    root = tmp_path / "db"
    add_grasp(root, mesh, g.T, g.q, units="m", name="a")
    with pytest.raises(DatabaseError, match="already exists"):
        add_grasp(root, mesh, g.T, g.q, units="m", name="a")
    rec = add_grasp(root, mesh, g.T, g.q, units="m", name="a", replace=True, grasp_type="power")
    assert load_database(root).record("a").grasp_type == "power" == rec.grasp_type
    with pytest.raises(DatabaseError, match="not usable as a file name"):
        add_grasp(root, mesh, g.T, g.q, units="m", name="../evil")
    with pytest.raises(DatabaseError, match="built-in database"):
        add_grasp(builtin_database_path(), mesh, g.T, g.q, units="m")
    with pytest.raises(GraspFileError, match="rigid"):
        add_grasp(root, mesh, 2 * g.T, g.q, units="m", name="b")
    with pytest.raises(RegionError, match="selects no face"):
        add_grasp(root, mesh, g.T, g.q, units="m", name="b",
                  region={"sphere": {"center": [1.0, 1.0, 1.0], "radius": 0.01}})
    with pytest.raises(MeshError, match="not found"):
        add_grasp(root, tmp_path / "missing.stl", g.T, g.q, name="b")
    assert load_database(root).names == ["a"]


def test_add_copies_meshes_without_clobbering(tmp_path, cylinder_case):
    mesh, _, g = cylinder_case
    root = tmp_path / "db"
    other = tmp_path / "other" / "cylinder.stl"
    other.parent.mkdir()
    trimesh.creation.cylinder(radius=0.03, height=0.14, sections=64).export(other)
    part = tmp_path / "part.stl"
    trimesh.creation.box(extents=(0.1, 0.1, 0.05)).export(part)
    a = add_grasp(root, mesh, g.T, g.q, units="m", name="a")
    b = add_grasp(root, other, g.T, g.q, units="m", name="b",
                  region={"mesh": {"path": str(part), "distance": 0.003}})
    c = add_grasp(root, mesh, g.T, g.q, units="m", name="c")
    assert a.object.mesh == c.object.mesh == "meshes/cylinder.stl"
    assert b.object.mesh.startswith("meshes/cylinder-") and b.object.mesh.endswith(".stl")
    assert (root / b.object.mesh).read_bytes() == other.read_bytes()
    assert b.region["mesh"]["path"] == "meshes/part.stl"
    db = load_database(root)
    assert db.names == ["a", "b", "c"]
    m = db.region_mask(db.record("b"))
    cz = db.object(db.record("b")).mesh.triangles_center[:, 2]
    assert m.any() and np.all(np.abs(cz[m]) <= 0.025 + 0.003 + 1e-9)


def test_pose_file_errors(tmp_path):
    good = {"T_object_hand": np.eye(4).tolist(), "joint_angles": {"index_mcp_flex": 0.5}}
    p = parse_pose(good)
    assert p.q[JOINT_NAMES.index("index_mcp_flex")] == 0.5 and p.q.sum() == 0.5
    assert parse_pose({**good, "joint_angles": [0.1] * 21}).q.sum() == pytest.approx(2.1)
    assert parse_pose({**good, "hand": {"side": "left"}}).hand.side == "left"
    cases = [
        ({"joint_angles": {}}, 'has no "T_object_hand"'),
        ({**good, "T_object_hand": [[1, 0], [0, 1]]}, "4x4"),
        ({**good, "T_object_hand": (np.eye(4) * 2).tolist()}, "rigid"),
        ({**good, "joint_angles": {"elbow": 1.0}}, "unknown joint name"),
        ({**good, "joint_angles": [0.0] * 5}, "needs 21 numbers"),
        ({**good, "hand": {"length_m": 2.0}}, r"hand\.length_m: Input should be less than or equal to 0\.3"),
        ({**good, "hands": {}}, "hands: Extra inputs are not permitted"),
        ([1, 2], "JSON object"),
    ]
    for data, msg in cases:
        with pytest.raises(GraspFileError, match=msg):
            parse_pose(data, "p.json")
    f = tmp_path / "pose.json"
    f.write_text("{oops")
    with pytest.raises(GraspFileError, match=r"pose\.json: not valid JSON"):
        read_pose_file(f)
    with pytest.raises(GraspFileError, match="cannot read"):
        read_pose_file(tmp_path / "none.json")


# ----------------------------------------------------------------------------- validate
def test_validate_builtin_is_clean():
    from graspmatch.database.validate import validate_database

    report = validate_database(builtin_database_path())
    assert report.records_checked == 17
    assert report.ok, "\n".join(map(str, report.problems))


def test_validate_lists_every_problem(tmp_path):
    from graspmatch.database.validate import validate_database

    root = _make_small_db(tmp_path / "db")
    rec = _builtin_record("mug")
    rec["alignment_triangle"] = [0, 1, 36]  # 36 is not a contact of the mug grasp
    rec["region"] = {"sphere": {"center": [1, 1, 1], "radius": 0.01}}
    (root / "records" / "mug.json").write_text(json.dumps(rec))
    (root / "meshes" / "phone.ply").unlink()
    (root / "records" / "broken.json").write_text("{")
    far = _builtin_record("baseball")
    far["name"] = "far"
    far["contacts"][0]["position"] = [0.5, 0.0, 0.0]
    (root / "records" / "far.json").write_text(json.dumps(far))
    report = validate_database(root)
    text = "\n".join(map(str, report.problems))
    assert report.records_checked == 5 and not report.ok
    assert "mug.json: alignment triangle ids [36] are not contacts" in text
    assert "mug.json: region:" in text and "selects no face" in text
    assert "phone.json: mesh meshes/phone.ply not found" in text
    assert "broken.json: not valid JSON" in text
    assert "far.json: contact 0 (index_distal_pad) is +4" in text  # ~463 mm off the 37 mm ball
    assert len(report.problems) == 5, text

    code, res = run_cli("db", "validate", "--database", root)
    assert code == 1
    assert "5 problem(s) in 5 records" in res.output and "broken.json" in res.output


# ----------------------------------------------------------------------------- CLI
def test_cli_list_and_show():
    code, res = run_cli("db", "list")
    assert code == 0, res.output
    for name in ("softball", "mouse", "remote_control", "power_cylinder", "thumb_along_axis"):
        assert name in res.output
    db = load_database()
    for r in db.records:  # contact counts per row
        assert any(r.name in line and f" {len(r.contacts)} " in line for line in res.output.splitlines())

    code, res = run_cli("db", "show", "mug")
    assert code == 0, res.output
    rec = db.record("mug")
    for c in rec.contacts:
        assert c.name in res.output
    assert "alignment triangle" in res.output and "T_object_hand" in res.output
    assert f"{rec.T[0, 3] * 1000:+8.1f}" in res.output

    code, res = run_cli("db", "show", "nope")
    assert code == 2 and "no record named 'nope'" in str(res.exception)
    code, res = run_cli("db", "list", "--database", "/nonexistent/db")
    assert code == 2 and "no database.json" in str(res.exception)


def test_cli_validate_builtin():
    code, res = run_cli("db", "validate")
    assert code == 0 and "17 records, no problems" in res.output


def test_cli_add_build_match(tmp_path, cylinder_case):
    mesh, pose, _ = cylinder_case
    root = tmp_path / "mydb"
    box = '{"box": {"min": [-1, -1, -0.05], "max": [1, 1, 0.05]}}'
    code, res = run_cli("db", "add", "--mesh", mesh, "--pose", pose, "--database", root, "--units", "m",
                        "--grasp-type", "power_cylinder", "--region", box)
    assert code == 0, res.output
    assert "added cylinder" in res.output
    rec = load_database(root).record("cylinder")
    assert rec.region == {"units": "m", "box": {"min": [-1.0, -1.0, -0.05], "max": [1.0, 1.0, 0.05]}}
    assert "db simulate" not in res.output  # no verdicts in this database: nothing to say
    (root / "held.json").write_text('{"format": "graspmatch.held", "version": 1, "records": {}}')
    code, res = run_cli("db", "add", "--mesh", mesh, "--pose", pose, "--database", root, "--units", "m",
                        "--name", "tight", "--contact-distance", "0.5")
    assert code == 0, res.output
    assert f"but none for tight: 'graspmatch db simulate --database {root}' tests it" in res.output.replace("\n", " ")
    assert len(load_database(root).record("tight").contacts) < len(rec.contacts)
    code, res = run_cli("db", "add", "--mesh", mesh, "--pose", pose, "--database", root, "--units", "m")
    assert code == 2 and "already exists" in str(res.exception)
    code, res = run_cli("db", "add", "--mesh", mesh, "--pose", tmp_path / "none.json", "--database", root)
    assert code == 2 and isinstance(res.exception, GraspFileError)
    code, res = run_cli("db", "add", "--mesh", mesh, "--database", root)  # --pose missing: usage error
    assert code == 2 and "--pose" in res.output

    code, res = run_cli("db", "build", root)
    assert code == 0 and "cache built" in res.output
    code, res = run_cli("db", "build", root)
    assert code == 0 and "cache up to date" in res.output
    code, res = run_cli("db", "build", root, "--force")
    assert code == 0 and "cache built" in res.output
    assert len(list((root / "cache").glob("match-*.npz"))) == 1
    code, res = run_cli("db", "validate", "-d", root)
    assert code == 0 and "2 records, no problems" in res.output

    code, res = run_cli("match", mesh, "--units", "m", "--database", root, "--json")
    assert code == 0, res.output
    scores = json.loads(res.stdout)
    assert [s["pose"] for s in scores] == ["cylinder", "tight"] or [s["pose"] for s in scores] == ["tight", "cylinder"]
    assert all(0 < s["E"] < 0.002 and 0 < s["Ew"] < 0.002 for s in scores)


def test_cli_build_builtin_into_folder(tmp_path, monkeypatch):
    """``db build DIR --builtin`` regenerates the 17 records (deterministically) and builds the
    cache; the records equal the shipped ones."""
    from graspmatch.commands import db as db_cmd

    built = []
    monkeypatch.setattr(db_cmd, "build_cache", lambda db, **kw: (built.append(db.names) or (db.root / "c.npz", True)))
    root = tmp_path / "copy"
    code, res = run_cli("db", "build", root, "--builtin")
    assert code == 0, res.output
    assert "wrote 17 built-in records" in res.output
    assert built and len(built[0]) == 17
    shipped = load_database()
    copy = load_database(root)
    assert copy.names == shipped.names
    # Tolerance 1e-6 (m for positions and translations, unitless for rotation entries): the
    # records come out of a bisection and an IK solve, whose last bits differ between CPUs and
    # BLAS builds (1.8e-9 m measured on a second machine); 1 um is 5000 times below the 0.5 cm
    # triangle tolerance, so any record within it aligns and scores as the shipped one.  The
    # discrete choices (which contacts) must be identical.
    for a, b in zip(copy.records, shipped.records, strict=True):
        assert a.contact_ids.tolist() == b.contact_ids.tolist(), a.name
        np.testing.assert_allclose(a.T, b.T, rtol=0, atol=1e-6, err_msg=a.name)
        np.testing.assert_allclose(a.contact_positions, b.contact_positions, rtol=0, atol=1e-6, err_msg=a.name)


def test_main_prints_errors_with_exit_code_2():
    r = subprocess.run([sys.executable, "-c", "from graspmatch.cli import main; main()", "db", "show", "nope"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    assert r.stderr.startswith("error:") and "no record named 'nope'" in r.stderr
    assert "Traceback" not in r.stderr
