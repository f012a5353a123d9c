"""The grasp model (versioned, validated JSON), the built-in example and ``graspmatch quality``."""

from __future__ import annotations

import copy
import json
import sys

import numpy as np
import pytest
import trimesh

from graspmatch import cli
from graspmatch.errors import GraspFileError
from graspmatch.example import EXAMPLE_CYLINDER_RADIUS_M, example_grasp
from graspmatch.grasp import Grasp, load_grasp, load_grasps, parse_grasp, save_grasp
from graspmatch.params import DEFAULT_DENSITY_KG_M3
from graspmatch.quality import evaluate
from graspmatch.transforms import rotation_world_object


@pytest.fixture
def example_dict() -> dict:
    return example_grasp().model_dump(mode="json")


def _write(tmp_path, data, name: str = "grasp.json"):
    p = tmp_path / name
    p.write_text(json.dumps(data) if not isinstance(data, str) else data)
    return p


# --------------------------------------------------------------------------- the example
def test_example_is_a_cylinder_power_grasp() -> None:
    g = example_grasp()
    assert g.format == "graspmatch.grasp" and g.version == 2
    names = {c.name for c in g.contacts}
    assert {"thumb_distal_pad", "index_distal_pad", "little_distal_pad", "palm_distal_middle"} <= names
    assert len(g.contacts) == 20
    P, N = g.contact_positions, g.contact_normals
    r = np.linalg.norm(P[:, :2], axis=1)
    assert np.allclose(r, EXAMPLE_CYLINDER_RADIUS_M)  # on the surface
    assert np.all(np.abs(P[:, 2]) <= 0.06)
    assert np.allclose(N[:, :2], P[:, :2] / r[:, None]) and np.allclose(N[:, 2], 0)  # radial
    # the hand's contact points (forward kinematics) are within 1 mm of the file's positions
    hand = g.hand_model()
    p_fk = hand.contact_positions(g.q, g.contact_ids) @ g.T[:3, :3].T + g.T[:3, 3]
    assert np.abs(np.linalg.norm(p_fk[:, :2], axis=1) - EXAMPLE_CYLINDER_RADIUS_M).max() < 1e-3
    lim = hand.joint_limits
    assert np.all(g.q >= lim[:, 0] - 1e-9) and np.all(g.q <= lim[:, 1] + 1e-9)
    assert g.object.mass_kg == pytest.approx(np.pi * 0.03**2 * 0.12 * DEFAULT_DENSITY_KG_M3)
    left = example_grasp("left")
    assert left.hand.side == "left"
    # the left example is the mirror image of the right one: the same strength
    assert evaluate(left).quality.Q == pytest.approx(evaluate(g).quality.Q, rel=1e-6)


def test_round_trip(tmp_path) -> None:
    g = example_grasp()
    p = save_grasp(g, tmp_path / "g.json")
    h = load_grasp(p)
    assert h.model_dump() == g.model_dump()
    assert h.source == p
    assert np.allclose(h.T, g.T) and np.allclose(h.q, g.q)


def test_synthesis_fields_load_and_unknown_fields_are_errors(tmp_path, example_dict) -> None:
    d = {**example_dict, "rank": 1, "quality": {"Q": 3.2, "alphas": [1.0]}, "pose": "mug"}
    d["contacts"][0]["distance"] = 0.001
    g = load_grasp(_write(tmp_path, d))
    dumped = g.model_dump(mode="json")
    assert dumped["rank"] == 1 and dumped["quality"]["Q"] == 3.2 and dumped["quality"]["epsilon"] is None
    assert dumped["contacts"][0]["distance"] == 0.001
    d["contacts"][0]["distance_m"] = 0.001  # a misspelt field never passes silently
    with pytest.raises(GraspFileError, match=r"contacts\[0\]\.distance_m: Extra inputs are not permitted"):
        load_grasp(_write(tmp_path, d, "bad.json"))


# --------------------------------------------------------------------------- validation
def _mutations():
    def drop(key):
        return lambda d: d.pop(key)

    def set_(path, value):
        def f(d):
            node = d
            for k in path[:-1]:
                node = node[k]
            node[path[-1]] = value

        return f

    return {
        "missing joint_angles": (drop("joint_angles"), "joint_angles"),
        "missing T": (drop("T_object_hand"), "T_object_hand: Field required"),
        "unknown field": (set_(["colour"], "red"), "colour: Extra inputs are not permitted"),
        "T 3x4": (set_(["T_object_hand"], [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0]]), "T_object_hand"),
        "T scaled": (set_(["T_object_hand"], np.diag([2.0, 2.0, 2.0, 1.0]).tolist()), "rigid transform"),
        "T reflection": (set_(["T_object_hand"], np.diag([1.0, 1.0, -1.0, 1.0]).tolist()), "rigid transform"),
        "T last row": (set_(["T_object_hand", 3], [0, 0, 1, 1]), "rigid transform"),
        "unknown joint": (set_(["joint_angles", "index_mcp_twist"], 0.1), "index_mcp_twist"),
        "bad joint value": (set_(["joint_angles", "index_mcp_flex"], "bent"), "joint_angles.index_mcp_flex"),
        "id/name mismatch": (set_(["contacts", 0, "name"], "thumb_tip"), "contacts[0]"),
        "id out of range": (set_(["contacts", 0, "id"], 38), "contacts[0].id"),
        "normal not unit": (set_(["contacts", 1, "normal"], [0, 0, 2.0]), "contacts[1].normal"),
        "position shape": (set_(["contacts", 2, "position"], [0, 0]), "contacts[2].position"),
        "version": (set_(["version"], 3), "version"),
        "format": (set_(["format"], "graspit.grasp"), "format"),
        "units": (set_(["object", "units"], "inch"), "object.units"),
        "up axis": (set_(["object", "up"], "up"), "object.up"),
        "mass": (set_(["object", "mass_kg"], -1.0), "object.mass_kg"),
        "hand size": (set_(["hand", "length_m"], 1.85), "hand.length_m"),
        "nan": (set_(["contacts", 0, "position"], [float("nan"), 0, 0]), "contacts[0].position"),
    }


@pytest.mark.parametrize("case", sorted(_mutations()))
def test_bad_grasp_files_name_the_file_and_field(tmp_path, example_dict, case) -> None:
    mutate, expected = _mutations()[case]
    d = copy.deepcopy(example_dict)
    mutate(d)
    p = tmp_path / "bad.json"
    p.write_text(json.dumps(d))  # NaN is written as NaN, which Python's json reads back
    with pytest.raises(GraspFileError) as err:
        load_grasp(p)
    assert str(p) in str(err.value)
    assert expected in str(err.value)


def test_unreadable_and_invalid_json(tmp_path) -> None:
    with pytest.raises(GraspFileError, match="cannot read"):
        load_grasp(tmp_path / "missing.json")
    with pytest.raises(GraspFileError, match=r"not valid JSON \(line 1"):
        load_grasp(_write(tmp_path, "{nope"))
    with pytest.raises(GraspFileError, match="top level"):
        load_grasp(_write(tmp_path, [1, 2]))


def test_duplicate_contacts_rejected(example_dict) -> None:
    d = copy.deepcopy(example_dict)
    d["contacts"].append(d["contacts"][0])
    with pytest.raises(GraspFileError, match="more than once"):
        parse_grasp(d)


def test_grasps_json_entries_load_as_grasp_files(tmp_path, example_dict) -> None:
    v2_only = ("object", "hand", "format", "version", "task", "mu", "tendons", "mode")
    entry = {k: v for k, v in example_dict.items() if k not in v2_only}
    doc = {
        "format": "graspmatch.grasps",
        "version": 1,
        "object": example_dict["object"],
        "grasps": [{**entry, "rank": 1}, {**entry, "rank": 2, "hand": {"side": "left"}}],
    }
    p = _write(tmp_path, doc, "grasps.json")
    with pytest.warns(UserWarning, match="version 1 grasp without task, mu, tendons, mode"):
        g0, g1 = load_grasps(p)
    assert g0.tendons == "paper" and g0.task == "gravity" and g0.mu == 0.5
    assert g0.model_dump(mode="json")["rank"] == 1 and g0.hand.side == "right"
    assert g1.hand.side == "left" and g1.object.mass_kg == example_dict["object"]["mass_kg"]
    # a version-1 grasps.json takes the settings from its parameters (no warning)
    doc["parameters"] = {"task": "gravity", "mu": 0.4, "tendons": "anatomical", "mode": "fast"}
    p = _write(tmp_path, doc, "grasps.json")
    g1 = load_grasp(p, index=1)
    assert (g1.mu, g1.tendons, g1.mode) == (0.4, "anatomical", "fast")
    with pytest.raises(GraspFileError, match="out of range"):
        load_grasp(p, index=5)
    doc["grasps"][1]["joint_angles"] = {"elbow": 1.0}
    p = _write(tmp_path, doc, "grasps.json")
    with pytest.raises(GraspFileError, match=r"grasps\[1\]: field joint_angles"):
        load_grasp(p, index=1)


def test_rotation_world_object() -> None:
    for axis in ("+x", "-x", "+y", "-y", "+z", "-z"):
        R = rotation_world_object(axis)
        u = np.zeros(3)
        u["xyz".index(axis[1])] = 1.0 if axis[0] == "+" else -1.0
        assert np.allclose(R @ u, [0, 0, 1])
        assert np.allclose(R.T @ R, np.eye(3)) and np.linalg.det(R) == pytest.approx(1.0)
    with pytest.raises(ValueError, match="up axis 'up' is not one of"):
        rotation_world_object("up")


def test_from_arrays_round_trip() -> None:
    g = example_grasp()
    h = Grasp.from_arrays(
        q=g.q,
        T_object_hand=g.T,
        contact_ids=g.contact_ids,
        contact_positions=g.contact_positions,
        contact_normals=g.contact_normals * 3.0,
        object=g.object,
    )
    assert np.allclose(h.contact_normals, g.contact_normals)
    assert [c.name for c in h.contacts] == [c.name for c in g.contacts]


# --------------------------------------------------------------------------- mass from a mesh
def test_mass_and_centre_of_mass_from_the_mesh(tmp_path, example_dict) -> None:
    box = trimesh.creation.box(extents=[60.0, 60.0, 120.0])  # millimetres
    box.apply_translation([0.0, 0.0, 10.0])
    box.export(tmp_path / "box.stl")
    d = copy.deepcopy(example_dict)
    d["object"] = {"path": "box.stl", "units": "mm", "up_axis": "+z"}
    g = load_grasp(_write(tmp_path, d))
    ev = evaluate(g)
    assert ev.object.mass_source == "mesh volume x density"
    assert ev.object.mass_kg == pytest.approx(0.06 * 0.06 * 0.12 * DEFAULT_DENSITY_KG_M3)
    assert np.allclose(ev.object.center_of_mass, [0, 0, 0.01])
    assert ev.object.torque_scale_m == pytest.approx(np.linalg.norm([0.03, 0.03, 0.06]))
    assert ev.quality.Q > 0
    # no mass, no mesh: a clear error naming what to add
    d["object"] = {"path": "nothere.stl", "center_of_mass": [0, 0, 0]}
    g = load_grasp(_write(tmp_path, d, "g2.json"))
    with pytest.raises(GraspFileError, match=r"give --mass KG or add object\.mass_kg"):
        evaluate(g)
    assert evaluate(g, mass_kg=0.2).object.mass_source == "option"


def test_a_sheet_weighs_a_1mm_sheet_not_its_volume(tmp_path, example_dict) -> None:
    """A flat card encloses next to no volume: its default mass is a 0.5 mm sheet's (half its two
    faces' area x 0.5 mm x density), not ~0 kg (a task force of ~0 N, Q in the billions)."""
    card = trimesh.creation.box(extents=[0.08, 0.05, 1e-7])
    card.export(tmp_path / "card.stl")
    d = copy.deepcopy(example_dict)
    d["object"] = {"path": "card.stl", "units": "m", "up_axis": "+z"}
    ev = evaluate(load_grasp(_write(tmp_path, d)))
    assert ev.object.mass_source == "mesh area x 0.5 mm sheet x density"
    area = 2 * 0.08 * 0.05  # the sides add 2.6e-8 m^2
    assert ev.object.mass_kg == pytest.approx(0.5 * area * 5e-4 * DEFAULT_DENSITY_KG_M3, rel=1e-4)
    # a thick-walled object keeps its volume's mass
    d["object"] = {"path": "box.stl", "units": "m", "up_axis": "+z"}
    trimesh.creation.box(extents=[0.08, 0.05, 0.004]).export(tmp_path / "box.stl")
    ev = evaluate(load_grasp(_write(tmp_path, d, "g2.json")))
    assert ev.object.mass_source == "mesh volume x density"
    assert ev.object.mass_kg == pytest.approx(0.08 * 0.05 * 0.004 * DEFAULT_DENSITY_KG_M3)


# --------------------------------------------------------------------------- the command line
def _run_cli(monkeypatch, capsys, *args: str) -> tuple[int, str, str]:
    monkeypatch.setattr(sys, "argv", ["graspmatch", *args])
    with pytest.raises(SystemExit) as ex:
        cli.main()
    out = capsys.readouterr()
    return int(ex.value.code or 0), out.out, out.err


def test_cli_quality_example_json(monkeypatch, capsys) -> None:
    code, out, _ = _run_cli(monkeypatch, capsys, "quality", "--example", "--json")
    assert code == 0
    res = json.loads(out)[0]
    assert res["Q"] == pytest.approx(12.58, abs=0.02)
    assert len(res["alphas"]) == 5 and res["statuses"] == ["Optimal"] * 5
    assert res["epsilon"] == pytest.approx(0.0697, abs=5e-4)
    assert res["mass_source"] == "file"


def test_cli_quality_file_mass_mu_task(monkeypatch, capsys, tmp_path) -> None:
    p = save_grasp(example_grasp(), tmp_path / "g.json")
    code, out, _ = _run_cli(monkeypatch, capsys, "quality", str(p), "--json")
    base = json.loads(out)[0]["Q"]
    code, out, _ = _run_cli(monkeypatch, capsys, "quality", str(p), "--json", "--mass", "0.5")
    assert code == 0 and json.loads(out)[0]["Q"] == pytest.approx(base * 0.16964600329 / 0.5, rel=1e-6)
    code, out, _ = _run_cli(monkeypatch, capsys, "quality", str(p), "--json", "--mu", "1.0")
    assert json.loads(out)[0]["Q"] > base
    task = _write(tmp_path, {"name": "twist", "wrenches": [[0, 0, 0, 0, 0, 0.05]]}, "twist.json")
    code, out, _ = _run_cli(monkeypatch, capsys, "quality", str(p), "--json", "--task", str(task))
    res = json.loads(out)[0]
    assert code == 0 and res["task"]["name"] == "twist" and len(res["alphas"]) == 1
    code, out, _ = _run_cli(monkeypatch, capsys, "quality", str(p))
    assert code == 0 and "Q = " in out and "epsilon = " in out and "alpha_i" in out


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["quality"], "give a grasps file"),
        (["quality", "--example", "--mu", "-1"], "--mu"),
        (["quality", "--example", "--tendons", "x"], "--tendons"),
        (["quality", "--example", "--task", "nope.json"], "no such task file"),
    ],
)
def test_cli_bad_options(monkeypatch, capsys, args, message) -> None:
    code, _, err = _run_cli(monkeypatch, capsys, *args)
    assert code == 2 and message in err and err.count("\n") == 1 and "Traceback" not in err


def test_cli_bad_file_one_line(monkeypatch, capsys, tmp_path, example_dict) -> None:
    d = copy.deepcopy(example_dict)
    d["T_object_hand"][0][0] = 3.0
    p = _write(tmp_path, d)
    code, _, err = _run_cli(monkeypatch, capsys, "quality", str(p))
    assert code == 2
    assert err.startswith(f"error: {p}: field T_object_hand") and err.count("\n") == 1
