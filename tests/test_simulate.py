"""MuJoCo validation: the scene matches our hand, the sanity ladder, bad input, the CLI."""

from __future__ import annotations

import json
from pathlib import Path

import mujoco
import numpy as np
import pytest
import trimesh
from scipy.optimize import least_squares

from graspmatch.errors import SimulationError
from graspmatch.hand.model import FINGERS, JOINT_INDEX, JOINT_NAMES, SEGMENT_NAMES, HandModel, HandParams
from graspmatch.hand.tendons import load_tendon_model
from graspmatch.simulate import run as simrun
from graspmatch.simulate import sim_sort_key, simulate_result
from graspmatch.simulate.decompose import convex_pieces
from graspmatch.simulate.run import Simulator, prepare_object
from graspmatch.simulate.scene import SATURATION_RAD, actuator_gains, build_scene, compile_scene
from helpers import invoke

HAND = HandModel()
#: Hand-frame columns of world x, y, z for a palm-up hand (palm normal = hand +y = world +z).
R_WORLD_HAND_PALM_UP = np.column_stack([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]])


@pytest.fixture(autouse=True)
def _cache(tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("GRASPMATCH_CACHE", str(tmp_path_factory.getbasetemp() / "cache"))


def _pinch(side_m: float = 0.04) -> tuple[np.ndarray, np.ndarray, float]:
    """Joint angles, T_object_hand and cube side of a thumb-index pinch of a cube (object frame =
    cube frame: x along the pinch line, the palm toward +z so a dropped cube falls away from it)."""
    lim = HAND.joint_limits
    q = HAND.zero_pose()
    for f in FINGERS[1:]:  # the other fingers curled out of the way
        for k, v in (("mcp_flex", 85), ("pip_flex", 100), ("dip_flex", 60)):
            q[JOINT_INDEX[f"{f}_{k}"]] = np.deg2rad(v)
    ii = np.array([HAND.contact_id("index_distal_pad")])
    ti = np.array([HAND.contact_id("thumb_distal_pad")])
    names = (
        "index_mcp_flex",
        "index_mcp_abd",
        "index_pip_flex",
        "index_dip_flex",
        "thumb_cmc_flex",
        "thumb_cmc_abd",
        "thumb_mcp_flex",
        "thumb_mcp_abd",
        "thumb_ip_flex",
    )
    idx = [JOINT_INDEX[n] for n in names]

    def res(x: np.ndarray) -> np.ndarray:
        qq = q.copy()
        qq[idx] = x
        pi, ni = HAND.contact_positions(qq, ii)[0], HAND.contact_outward(qq, ii)[0]
        pt, nt = HAND.contact_positions(qq, ti)[0], HAND.contact_outward(qq, ti)[0]
        return np.r_[pt - pi - side_m * ni, 0.03 * (nt + ni)]

    sol = least_squares(res, np.deg2rad([30, 0, 30, 10, 20, 0, 10, 0, 10]), bounds=(lim[idx, 0], lim[idx, 1]))
    q[idx] = sol.x
    pi, pt = HAND.contact_positions(q, ii)[0], HAND.contact_positions(q, ti)[0]
    a = (pt - pi) / np.linalg.norm(pt - pi)
    c = 0.5 * (pi + pt)
    z = np.array([0.06, 0.0, 0.0]) - c
    z -= a * (a @ z)
    z /= np.linalg.norm(z)
    T_hand_obj = np.eye(4)
    T_hand_obj[:3, :3] = np.column_stack([a, np.cross(z, a), z])
    T_hand_obj[:3, 3] = c
    return q, np.linalg.inv(T_hand_obj), float(np.linalg.norm(pt - pi)) - 0.001


def _cube(side: float) -> trimesh.Trimesh:
    return trimesh.creation.box(extents=(side, side, side))


def _palm_up() -> tuple[np.ndarray, np.ndarray, trimesh.Trimesh]:
    """A 6 x 6 x 3 cm box lying on the palm of an upturned hand, thumb spread out of the way."""
    from graspmatch.hand.geometry import local_meshes

    V = np.asarray(local_meshes(HAND)[0].vertices)
    x0 = 0.06
    top = V[(np.abs(V[:, 0] - x0) < 0.03) & (np.abs(V[:, 2]) < 0.03), 1].max()
    T = np.eye(4)
    T[:3, :3] = R_WORLD_HAND_PALM_UP
    T[:3, 3] = -R_WORLD_HAND_PALM_UP @ np.array([x0, top + 0.0155, 0.0])
    q = HAND.zero_pose()
    q[JOINT_INDEX["thumb_cmc_abd"]] = np.deg2rad(-50)
    q[JOINT_INDEX["thumb_cmc_flex"]] = np.deg2rad(-20)
    return q, T, trimesh.creation.box(extents=(0.06, 0.06, 0.03))


# ------------------------------------------------------------------ the scene is our hand
@pytest.mark.parametrize("side", ["right", "left"])
def test_mujoco_kinematics_match_hand_model(side: str) -> None:
    hand = HandModel(HandParams(side=side))
    T = np.eye(4)
    T[:3, :3] = trimesh.transformations.euler_matrix(0.3, -0.5, 1.1)[:3, :3]
    T[:3, 3] = [0.3, 0.1, -0.2]
    box = _cube(0.05)
    spec = build_scene(
        hand,
        load_tendon_model("anatomical"),
        [(box.vertices, box.faces)],
        mass_kg=0.1,
        com_object=np.zeros(3),
        inertia_object=np.eye(3) * 1e-4,
        R_world_object=np.eye(3),
        T_object_hand=T,
        mu=0.5,
    )
    m = compile_scene(spec)
    d = mujoco.MjData(m)
    lim = hand.joint_limits
    rng = np.random.default_rng(3)
    for _ in range(3):
        q = rng.uniform(lim[:, 0], lim[:, 1])
        for j, n in enumerate(JOINT_NAMES):
            d.qpos[m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n)]] = q[j]
            jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n)
            assert m.jnt_range[jid] == pytest.approx(lim[j])
        mujoco.mj_kinematics(m, d)
        kin = hand.forward(q)
        for i, s in enumerate(SEGMENT_NAMES):
            b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"hand_{s}")
            Tw = T @ kin.T_hand_segment[i]
            np.testing.assert_allclose(d.xpos[b], Tw[:3, 3], atol=1e-7)
            np.testing.assert_allclose(d.xmat[b].reshape(3, 3), Tw[:3, :3], atol=1e-7)


def test_actuators_come_from_the_tendon_capacity() -> None:
    tendons = load_tendon_model("anatomical")
    kp, frange = actuator_gains(tendons)
    tr = tendons.torque_range()
    np.testing.assert_allclose(frange, tr)
    np.testing.assert_allclose(kp * SATURATION_RAD, np.maximum(-tr[:, 0], tr[:, 1]))
    flex = [JOINT_INDEX[n] for n in JOINT_NAMES if n.endswith("_flex")]
    assert np.all(tr[flex, 1] > -tr[flex, 0])  # flexors stronger than extensors
    m = compile_scene(
        build_scene(
            HAND,
            tendons,
            [(_cube(0.04).vertices, _cube(0.04).faces)],
            mass_kg=0.1,
            com_object=np.zeros(3),
            inertia_object=np.eye(3) * 1e-4,
            R_world_object=np.eye(3),
            T_object_hand=np.eye(4),
            mu=0.5,
        )
    )
    assert m.nu == 21
    np.testing.assert_allclose(m.actuator_forcerange, tr)
    np.testing.assert_allclose(m.actuator_gainprm[:, 0], kp)


# ------------------------------------------------------------------ the sanity ladder
def test_palm_up_box_is_held_under_minus_z_not_plus_z() -> None:
    q, T, box = _palm_up()
    s = Simulator(prepare_object(box, 0.1, np.eye(3)), HAND, mu=0.5).run(q, T)
    assert "error" not in s
    assert s["held"] is True
    assert s["directions"]["-z"]["held"] and s["directions"]["-z"]["displacement_m"] < 0.01
    assert not s["directions"]["+z"]["held"] and s["directions"]["+z"]["displacement_m"] > 0.5  # flew off
    assert s["held_directions"] < 6


def test_pinch_of_a_light_cube_holds_with_friction_and_slips_without() -> None:
    q, T, side = _pinch()
    obj = prepare_object(_cube(side), 0.03, np.eye(3))
    held = Simulator(obj, HAND, mu=0.5).run(q, T)
    slippery = Simulator(obj, HAND, mu=0.01).run(q, T)
    assert held["held"] is True and held["held_directions"] == 6
    assert held["directions"]["-z"]["displacement_m"] < 0.01
    assert slippery["held"] is False
    assert slippery["directions"]["-z"]["displacement_m"] > 0.1
    assert slippery["mu"] == 0.01 and held["mu"] == 0.5


def test_fingers_3_cm_off_the_object_do_not_hold() -> None:
    q, T, side = _pinch()
    T_off = T.copy()
    T_off[2, 3] += 0.03  # the hand 3 cm above the cube (the palm side): the pads miss it
    s = Simulator(prepare_object(_cube(side), 0.03, np.eye(3)), HAND, mu=0.5).run(q, T_off)
    assert s["held"] is False and s["held_directions"] == 0
    assert s["directions"]["-z"]["displacement_m"] > 1.0  # free fall for 1 s: 4.9 m


def test_result_fields_and_units() -> None:
    q, T, side = _pinch()
    s = Simulator(prepare_object(_cube(side), 0.03, np.eye(3)), HAND).run(q, T, duration_s=0.2)
    assert set(s["directions"]) == {"+x", "-x", "+y", "-y", "+z", "-z"}
    for v in s["directions"].values():
        assert v["held"] == (v["displacement_m"] < 0.02 and v["rotation_deg"] < 20.0)
    assert s["held_directions"] == sum(v["held"] for v in s["directions"].values())
    assert s["duration_s"] == 0.2 and s["mass_kg"] == 0.03 and s["settle_drift_m"] < 0.005


# ------------------------------------------------------------------ decomposition and bad input
def _l_shape() -> trimesh.Trimesh:
    a = trimesh.creation.box(extents=(0.08, 0.02, 0.02))
    b = trimesh.creation.box(extents=(0.02, 0.08, 0.02))
    b.apply_translation((0.03, 0.03, 0.0))
    return trimesh.boolean.union([a, b])


def test_convex_mesh_is_not_decomposed_and_concave_one_is_cached(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("GRASPMATCH_CACHE", str(tmp_path))
    p = convex_pieces(_cube(0.05))
    assert not p.decomposed and len(p.pieces) == 1
    L = _l_shape()
    first = convex_pieces(L)
    assert first.decomposed and not first.cached and len(first.pieces) >= 2
    assert list((tmp_path / "coacd").glob(f"{first.key}.npz"))
    again = convex_pieces(L)
    assert again.cached and len(again.pieces) == len(first.pieces)
    vol = sum(trimesh.Trimesh(v, f).volume for v, f in first.pieces)
    assert vol == pytest.approx(L.volume, rel=0.15)  # the pieces cover the L, not its hull


def _pieces_in_worker(mesh: trimesh.Trimesh) -> int:
    return len(convex_pieces(mesh, use_cache=False).pieces)


def test_decomposition_in_a_forked_worker_after_one_here_finishes() -> None:
    # CoACD's OpenMP threads do not survive a fork: once this process had run CoACD, a forked
    # worker's CoACD call waited forever (the test suite hung in the experiments' simulation
    # section); CoACD now runs in a process of its own
    import multiprocessing as mp

    L = _l_shape()
    here = convex_pieces(L, use_cache=False)
    assert here.decomposed and len(here.pieces) >= 2
    with mp.get_context("fork").Pool(1) as pool:
        n = pool.apply_async(_pieces_in_worker, (L,)).get(timeout=120)
    assert n == len(here.pieces)  # CoACD is seeded: the same pieces in any process


def test_decomposition_failure_names_the_mesh(monkeypatch: pytest.MonkeyPatch) -> None:
    from graspmatch.simulate import decompose

    monkeypatch.setitem(decompose.COACD_OPTIONS, "threshold", "not a number")
    with pytest.raises(SimulationError, match=r"^L-shape: the mesh cannot be decomposed into convex pieces \(.+\)"):
        convex_pieces(_l_shape(), name="L-shape", use_cache=False)


def test_flat_mesh_and_bad_mass_are_clear_errors() -> None:
    flat = trimesh.Trimesh(
        vertices=[[0, 0, 0], [0.05, 0, 0], [0, 0.05, 0], [0.05, 0.05, 0]], faces=[[0, 1, 2], [1, 3, 2]]
    )
    with pytest.raises(SimulationError, match="no volume"):
        prepare_object(flat, 0.1, np.eye(3), name="sheet")
    with pytest.raises(SimulationError, match="mass"):
        prepare_object(_cube(0.04), 0.0, np.eye(3))


def test_diverging_simulation_is_an_error_not_held(monkeypatch: pytest.MonkeyPatch) -> None:
    q, T, side = _pinch()
    monkeypatch.setattr(simrun, "MAX_SPEED_M_S", 1e-9)  # any motion now counts as exploding
    s = Simulator(prepare_object(_cube(side), 0.03, np.eye(3)), HAND).run(q, T, duration_s=0.1)
    assert s["held"] is False and "diverged" in s["error"]


# ------------------------------------------------------------------ ranking and the result hook
def _result(tmp_path: Path):
    from graspmatch.pipeline import SynthesisResult

    q, T, side = _pinch()
    T_off = T.copy()
    T_off[2, 3] += 0.03
    mesh = _cube(side)

    def g(Tg: np.ndarray, Q: float, rank: int) -> dict:
        return {
            "rank": rank,
            "pose": "pinch",
            "cluster": 0,
            "quality": {"Q": Q, "alphas": [Q]},
            "T_object_hand": Tg.tolist(),
            "joint_angles": HAND.angles_to_dict(q),
            "contacts": [],
            "contacts_achieved": 2,
            "contacts_desired": 2,
            "max_penetration_m": 0.0,
        }

    obj = {"path": None, "name": "cube", "units": "m", "up": "+z", "mass_kg": 0.03}
    return SynthesisResult(
        obj, [g(T_off, 2.0, 1), g(T, 1.0, 2)], [], [], {"mu": 0.5, "tendons": "anatomical"}, {}, mesh, HAND
    )


def test_simulate_result_ranks_by_simulation(tmp_path: Path) -> None:
    res = simulate_result(_result(tmp_path), rank="q", duration_s=0.5)
    assert [g["quality"]["Q"] for g in res.grasps] == [2.0, 1.0]  # the paper's order kept
    assert [g["simulation"]["held"] for g in res.grasps] == [False, True]
    assert res.parameters["simulation"]["rank"] == "q" and res.parameters["simulation"]["squeeze_deg"] == 10.0
    res = simulate_result(_result(tmp_path), rank="sim", duration_s=0.5)
    assert [g["quality"]["Q"] for g in res.grasps] == [1.0, 2.0]
    assert [g["rank"] for g in res.grasps] == [1, 2]
    assert sorted(res.grasps, key=sim_sort_key) == res.grasps
    json.dumps(res.grasps)  # the simulation fields are plain JSON


def test_rank_one_note_only_when_rank_1_drops_what_another_holds() -> None:
    from graspmatch.simulate import rank_one_note

    def g(rank: int, pose: str, held: bool, dirs: int, error: str | None = None) -> dict:
        sim = {"held": held, "held_directions": dirs, **({"error": error} if error else {})}
        return {"rank": rank, "pose": pose, "quality": {"Q": 10.0 / rank}, "simulation": sim}

    note = rank_one_note([g(1, "phone", False, 0), g(2, "drill", True, 4), g(3, "mouse", True, 6)])
    assert note is not None
    assert note.startswith("rank 1 (phone) drops the object in simulation (it holds in none of the 6 directions)")
    assert "rank 3 (mouse) holds it in 6 of 6" in note and "--rank sim" in note  # the most directions, not rank 2
    some = rank_one_note([g(1, "a", False, 2), g(2, "b", True, 6)]) or ""
    assert "2 of the 6 directions, but not under gravity" in some
    assert "diverged" in (rank_one_note([g(1, "a", False, 0, "non-finite state"), g(2, "b", True, 1)]) or "")
    assert rank_one_note([g(1, "a", True, 6), g(2, "b", True, 6)]) is None  # rank 1 holds
    assert rank_one_note([g(1, "a", False, 3), g(2, "b", False, 5)]) is None  # none holds under gravity
    # the one named holds under gravity, even when one that does not holds in more directions
    assert "rank 3 (c) holds it in 4 of 6" in (
        rank_one_note([g(1, "a", False, 0), g(2, "b", False, 5), g(3, "c", True, 4)]) or ""
    )
    assert rank_one_note([g(1, "a", False, 0)]) is None and rank_one_note([]) is None
    assert rank_one_note([{"rank": 1, "pose": "a"}, g(2, "b", True, 6)]) is None  # not simulated


def test_simulate_result_rejects_unknown_rank(tmp_path: Path) -> None:
    from graspmatch.errors import OptionError

    with pytest.raises(OptionError, match="rank"):
        simulate_result(_result(tmp_path), rank="best")


# ------------------------------------------------------------------ the command
def _folder(tmp_path: Path) -> Path:
    res = _result(tmp_path)
    d = tmp_path / "out"
    d.mkdir()
    res.mesh.export(d / "object.ply")
    data = {  # a synthesize result as written by graspmatch 0.1 (version 1, which still loads)
        "format": "graspmatch.grasps",
        "version": 1,
        "object": {**res.object, "path": "object.ply"},
        "parameters": res.parameters,
        "grasps": res.grasps,
    }
    (d / "grasps.json").write_text(json.dumps(data))
    return d


def test_simulate_command_writes_simulation_json(tmp_path: Path) -> None:
    from graspmatch.commands import simulate

    d = _folder(tmp_path)
    code, r = invoke([simulate], "simulate", d, "--duration", "0.5", "--quiet")
    assert code == 0, r.output
    assert "held" in r.output and "simulation.json" in r.output.replace("\n", "")
    out = json.loads((d / "simulation.json").read_text())
    assert out["format"] == "graspmatch.simulation" and out["protocol"]["mu"] == 0.5
    assert [g["simulation"]["held"] for g in out["grasps"]] == [False, True]
    text = " ".join(r.output.split())  # rank 1 drops the cube, rank 2 holds it: the user is told
    assert "rank 1 (pinch) drops the object in simulation" in text and "rank 2 (pinch) holds it" in text
    code, r = invoke([simulate], "simulate", d, "--duration", "0.5", "--index", "0", "--quiet")
    assert code == 0 and "drops the object" not in r.output  # one grasp: nothing to compare
    code, r = invoke(
        [simulate], "simulate", d / "grasps.json", "--index", "1", "--mu", "0.01", "--json", "--duration", "0.5"
    )
    assert code == 0, r.output
    one = json.loads(r.output)
    assert [g["index"] for g in one["grasps"]] == [1] and one["grasps"][0]["simulation"]["held"] is False


def test_export_mjcf_opens_in_mujoco(tmp_path: Path) -> None:
    from graspmatch.commands import simulate

    d = _folder(tmp_path)
    code, r = invoke([simulate], "simulate", d, "--index", "1", "--export-mjcf", tmp_path / "scene.xml")
    assert code == 0, r.output
    m = mujoco.MjModel.from_xml_path(str(tmp_path / "scene.xml"))
    assert m.nu == 21 and m.nkey == 1 and (tmp_path / "scene_meshes" / "hand_palm.stl").is_file()
    data = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, data, 0)
    mujoco.mj_forward(m, data)
    assert data.ncon > 0  # the exported grasp touches the cube


def test_simulate_command_bad_input(tmp_path: Path) -> None:
    from graspmatch.commands import simulate

    code, r = invoke([simulate], "simulate", tmp_path / "nothing")
    assert code == 2 and "no such file or folder" in str(r.exception)
    d = _folder(tmp_path)
    code, r = invoke([simulate], "simulate", d, "--index", "7")
    assert code == 2 and "out of range" in str(r.exception)
    (d / "grasps.json").write_text("{")
    code, r = invoke([simulate], "simulate", d)
    assert code == 2 and "not valid JSON" in str(r.exception)


def test_render_caption_shows_held(tmp_path: Path) -> None:
    from graspmatch.commands.render import read_grasps_for_render

    d = _folder(tmp_path)
    data = json.loads((d / "grasps.json").read_text())
    data["grasps"][0]["simulation"] = {"held": True, "held_directions": 5}
    data["grasps"][1]["simulation"] = {"held": False, "held_directions": 2}
    (d / "grasps.json").write_text(json.dumps(data))
    caps = [g.caption for g in read_grasps_for_render(d / "grasps.json")]
    assert caps[0].endswith("held 5/6") and caps[1].endswith("not held 2/6")


def test_experiments_section_reports_the_fractions() -> None:
    from graspmatch.experiments.report import Document
    from graspmatch.experiments.simulation import write_section
    from graspmatch.simulate import protocol

    def row(f: str, held: bool, dirs: int, sim_held: bool) -> dict:
        t = {
            "pose": "mug",
            "Q": 1.0,
            "held": held,
            "held_directions": dirs,
            "error": None,
            "displacement_m": 0.004,
            "rotation_deg": 1.0,
        }
        return {
            "file": f,
            "mode": "fast",
            "error": None,
            "ranked": 2,
            "held_all": 0.5,
            "top_rank": {**t, "pose": "drill", "held": True, "held_directions": 5},
            "top_q": t,
            "top_sim": {**t, "held": sim_held, "held_directions": 6 if sim_held else dirs},
        }

    rows = [row("a.ply", True, 6, True), row("b.ply", False, 2, True), row("c.ply", False, 0, False)]
    sim = {
        "objects": rows,
        "human": "not available",
        "protocol": protocol(),
        "summary": {
            "fast": {
                "objects": 3,
                "with_grasps": 3,
                "top_rank_held": 3,
                "top_rank_mean_held_directions": 5.0,
                "top_q_held": 1,
                "top_q_mean_held_directions": 8 / 3,
                "all_ranked_held": 0.5,
                "top_sim_held": 2,
                "top_sim_mean_held_directions": 4.0,
            }
        },
    }
    doc = Document("t")
    write_section(doc, sim)
    text = doc.markdown()
    assert "Physical validation in MuJoCo" in text and "1/3 (33 %)" in text and "2/3 (67 %)" in text
    assert "2.67" in text and "not available" in text
    # rank 1 (the grasp grasps.json lists first) beside the top grasp by Q, in both tables
    assert "| fast | 3 | 3 | 3/3 (100 %) | 5.00 | 1/3 (33 %) | 2.67 |" in text
    assert "| b.ply | fast | 2 | drill: held 5/6 | mug: not held 2/6 |" in text
    # a result made before rank 1 was measured still prints, with dashes
    del sim["summary"]["fast"]["top_rank_held"], sim["summary"]["fast"]["top_rank_mean_held_directions"]
    for r in rows:
        del r["top_rank"]
    doc = Document("t")
    write_section(doc, sim)
    assert "| fast | 3 | 3 | - | - | 1/3 (33 %) |" in doc.markdown()


def test_experiments_section_skips_without_data(tmp_path: Path) -> None:
    from graspmatch.experiments.report import Document
    from graspmatch.experiments.simulation import experiment_section, write_section

    sim, timings = experiment_section(None, quick=True, seed=0)
    assert "absent" in sim["skipped"] and timings == {}
    doc = Document("t")
    write_section(doc, sim)
    assert "Skipped: the shared data folder" in doc.markdown()
    sim2, _ = experiment_section(tmp_path, quick=True, seed=0)  # a folder without the meshes
    assert sim2["objects"] == [] and len(sim2["missing"]) == 2


def test_human_reference_simulates_each_record_with_the_protocol(tmp_path: Path) -> None:
    """The reference row's mechanics on database records (the built-in database's mug and phone
    stand in for the imported human grasps): every record of the measured objects is simulated
    on our hand at the record's size, exactly as one simulate_grasp call would."""
    from graspmatch.database.store import load_database
    from graspmatch.experiments.simulation import run_human_reference
    from graspmatch.hand.model import HandModel
    from graspmatch.quality.task import mass_from_volume
    from graspmatch.simulate import prepare_object, simulate_grasp

    objects = (("x/mug.ply", "+z"), ("x/phone.ply", "+z"), ("x/not_in_db.ply", "+z"))
    h = run_human_reference("builtin", objects=objects)
    assert [r["object"] for r in h["objects"]] == ["mug", "phone"] and h["missing"] == ["not_in_db"]
    s = h["summary"]
    assert s["objects"] == 2 and s["grasps"] == 2 and 0 <= s["held"] <= 2
    assert s["held_fraction"] == pytest.approx(s["held"] / 2)
    db = load_database("builtin")
    rec = next(r for r in db.records if r.name == h["objects"][0]["grasps_detail"][0]["record"])
    obj = db.object(rec)
    hand = HandModel(rec.hand.params())
    ref = simulate_grasp(
        prepare_object(obj.mesh, mass_from_volume(obj.volume_m3), obj.R_world_object),
        hand,
        hand.angles_from_dict(rec.joint_angles),
        np.asarray(rec.T_object_hand),
    )
    mug = h["objects"][0]
    assert mug["held"] == int(ref["held"]) and mug["best_held_directions"] == ref["held_directions"]
    assert h["hands"] == [{"length_m": rec.hand.length_m, "breadth_m": rec.hand.breadth_m, "side": rec.hand.side}]
    # no database, or none of the objects in it: said, not raised
    gone = run_human_reference(tmp_path / "no_db", objects=objects)
    assert "cannot be loaded" in gone["unavailable"] and "no_db" in gone["unavailable"]
    assert "holds no human grasp" in run_human_reference("builtin", objects=(("x/nothing.ply", "+z"),))["unavailable"]


def test_experiments_section_has_the_human_reference_table() -> None:
    from graspmatch.experiments.report import Document
    from graspmatch.experiments.simulation import human_rows, write_section
    from graspmatch.simulate import protocol

    top = {
        "pose": "mug",
        "Q": 1.0,
        "held": True,
        "held_directions": 6,
        "error": None,
        "displacement_m": 0.003,
        "rotation_deg": 1.0,
    }
    sim = {
        "objects": [
            {
                "file": "ycb/a.ply",
                "mode": "fast",
                "error": None,
                "ranked": 4,
                "held_all": 0.5,
                "top_rank": {**top, "held": False, "held_directions": 2},
                "top_q": top,
                "top_sim": top,
            },
            {
                "file": "grab/b.stl",
                "mode": "fast",
                "error": None,
                "ranked": 2,
                "held_all": 1.0,
                "top_q": top,
                "top_sim": top,
            },
        ],
        "summary": {"fast": {}},
        "protocol": protocol(),
        "human": {
            "database": "db",
            "objects": [
                {
                    "object": "a",
                    "grasps": 4,
                    "held": 3,
                    "held_fraction": 0.75,
                    "mean_held_directions": 4.5,
                    "best_held_directions": 6,
                    "any_held": True,
                    "error": None,
                }
            ],
            "summary": {
                "objects": 1,
                "grasps": 4,
                "held": 3,
                "held_fraction": 0.75,
                "mean_held_directions": 4.5,
                "objects_any_held": 1,
                "errors": 0,
            },
            "hands": [],
            "missing": ["b"],
        },
    }
    rows = human_rows(sim)
    assert rows[0] == ("human (YCB-Affordance)", "1", "4", "3/4 (75 %)", "4.50", "1/1 (100 %)", "6.00")
    # the built-in rows cover the objects that have human grasps only (a, not b)
    assert rows[1][:5] == ("built-in, fast: rank 1", "1", "1", "0/1 (0 %)", "2.00")
    assert rows[2][:4] == ("built-in, fast: top by Q", "1", "1", "1/1 (100 %)")
    assert rows[3][:4] == ("built-in, fast: all ranked", "1", "4", "2/4 (50 %)")
    sim["summary"] = {
        "fast": {
            "objects": 2,
            "with_grasps": 2,
            "top_q_held": 2,
            "top_q_mean_held_directions": 6.0,
            "all_ranked_held": 0.75,
            "top_sim_held": 2,
            "top_sim_mean_held_directions": 6.0,
        }
    }
    doc = Document("t")
    write_section(doc, sim)
    text = doc.markdown()
    assert "human (YCB-Affordance)" in text and "3/4 (75 %)" in text and "not available" not in text


def test_synthesize_command_says_when_rank_1_drops_what_another_holds(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """``synthesize --simulate`` keeps the ranking by Q, and tells the user when its rank 1 falls
    in simulation while a lower-ranked grasp holds (the physics faked: rank 1 dropped, the others
    held), and which; ``--rank sim`` puts the holding grasp first, so there is nothing to say."""
    import graspmatch.simulate as sim_mod
    from graspmatch.commands import synthesize

    def fake(result, *, rank="q", **_):
        for i, g in enumerate(result.grasps):  # rank 2 holds in the most directions, whatever the Qs
            g.simulation = {"held": i > 0, "held_directions": {0: 1, 1: 6}.get(i, 5)}
        if rank == "sim":
            result.grasps.sort(key=sim_sort_key)
            for r, g in enumerate(result.grasps, 1):
                g.rank = r
        return result

    monkeypatch.setattr(sim_mod, "simulate_result", fake)
    code, r = invoke([synthesize], "synthesize", "--simulate", "--top", "3", "--quiet")
    assert code == 0, r.output
    text = " ".join(r.output.split())
    assert "drops the object in simulation (it holds in 1 of the 6 directions, but not under gravity)" in text
    assert "rank 2 (" in text and "holds it in 6 of 6" in text and "--rank sim" in text
    code, r = invoke([synthesize], "synthesize", "--rank", "sim", "--top", "3", "--quiet")
    assert code == 0 and "drops the object" not in r.output
