"""Task quality Q (Eq. 15-18), its wrist bound, tasks, and Ferrari-Canny epsilon.

Grasps are built by posing the hand around analytic shapes (cylinder, sphere, box) with
normals computed analytically.
"""

from __future__ import annotations

import json
from functools import lru_cache

import numpy as np
import pytest
from scipy.optimize import least_squares

from graspmatch import params
from graspmatch.errors import OptionError, TaskError
from graspmatch.example import example_grasp, random_contact_sets
from graspmatch.hand import JOINT_INDEX, HandModel, HandParams
from graspmatch.hand.tendons import load_tendon_model
from graspmatch.quality import (
    DEFAULT_WRIST,
    Task,
    WristModel,
    alpha_upper_bound,
    estimated_mass,
    ferrari_canny_epsilon,
    grasp_quality,
    gravity_task,
    load_task,
    mass_from_volume,
    max_fingertip_force,
    primitive_wrenches,
    pyramid_edges,
    resolve_task,
    torque_scale_from_vertices,
)

# hand-frame orientations in the world: palm up (hand +y = world +z) and palm down
R_WORLD_HAND_PALM_UP = np.column_stack([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]])
R_WORLD_HAND_PALM_DOWN = np.column_stack([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])


def _quality(hand, q, T, ids, normals, positions, task, **kw):
    return grasp_quality(
        hand, q, T, ids, normals, task, center_of_mass_object=np.zeros(3),
        contact_positions_object=positions, **kw,
    )


# --------------------------------------------------------------------------- Valero-Cuevas check
def test_index_fingertip_palmar_force_matches_valero_cuevas() -> None:
    """Mid-flexed index (MCP/PIP/DIP = 45/45/10 deg): palmar force 20-45 N (VC 1998: ~28 N)."""
    hand = HandModel()
    q = np.zeros(21)
    for j, deg in (("mcp_flex", 45), ("pip_flex", 45), ("dip_flex", 10)):
        q[JOINT_INDEX[f"index_{j}"]] = np.deg2rad(deg)
    cid = hand.contact_id("index_distal_pad")
    pad_normal = hand.contact_outward(q, [cid])[0]  # perpendicular to the distal phalanx
    f_phalanx = max_fingertip_force(hand, q, cid, pad_normal)
    f_hand = max_fingertip_force(hand, q, cid, [0.0, 1.0, 0.0])  # palmar in the hand frame
    assert f_phalanx == pytest.approx(44.24, abs=0.05)
    assert f_hand == pytest.approx(25.29, abs=0.05)
    assert 20.0 <= f_hand <= 45.0 and 20.0 <= f_phalanx <= 45.0
    # constant moment arms: a single finger cannot push dorsally (NOTES "Model check")
    assert max_fingertip_force(hand, q, cid, -pad_normal) == 0.0
    # the left hand is the mirror image: same strength
    left = HandModel(HandParams(side="left"))
    n_left = left.contact_outward(q, [cid])[0]
    assert max_fingertip_force(left, q, cid, n_left) == pytest.approx(f_phalanx, rel=1e-6)


# --------------------------------------------------------------------------- palm up vs down
def _turned(g, R_world_hand: np.ndarray) -> np.ndarray:
    return R_world_hand @ g.T[:3, :3].T


@pytest.mark.parametrize(("variant", "side"), [("paper", "right"), ("anatomical", "right"), ("paper", "left")])
def test_palm_up_beats_palm_down(variant: str, side: str) -> None:
    """The same cylinder power grasp under the gravity task: Q(palm up) > Q(palm down)."""
    g = example_grasp(side)  # type: ignore[arg-type]
    hand, tm = g.hand_model(), load_tendon_model(variant)
    task = gravity_task(g.object.mass_kg)
    Q = {}
    for name, R_wh in (("up", R_WORLD_HAND_PALM_UP), ("down", R_WORLD_HAND_PALM_DOWN)):
        r = _quality(
            hand, g.q, g.T, g.contact_ids, g.contact_normals, g.contact_positions, task,
            R_world_object=_turned(g, R_wh), tendons=tm,
        )
        assert r.statuses == ("Optimal",) * 5
        Q[name] = r.Q
    assert Q["down"] > 0
    assert Q["up"] > 3 * Q["down"]
    if variant == "paper":
        assert Q["up"] == pytest.approx(67.25, abs=0.05)
        assert Q["down"] == pytest.approx(3.64, abs=0.05)


# --------------------------------------------------------------------------- Fig. 26
@lru_cache(maxsize=1)
def _ball_grasp() -> dict:
    """Fingertips around a 4 cm-radius ball, the thumb pad on the opposite side."""
    hand = HandModel()
    lim = hand.joint_limits
    c, R = np.array([0.115, 0.05, 0.0]), 0.04
    q = np.zeros(21)

    def solve(idx: list[int], name: str, x0: np.ndarray, target: np.ndarray | None = None) -> None:
        cid = hand.contact_id(name)

        def res(x: np.ndarray) -> np.ndarray:
            qq = q.copy()
            qq[idx] = x
            p = hand.contact_positions(qq, [cid])[0]
            n = hand.contact_outward(qq, [cid])[0]
            d = p - c
            dist = np.linalg.norm(d)
            out = [[dist - R], 0.02 * (n + d / dist)]
            if target is not None:
                out.append(0.05 * (d / dist - target))
            return np.concatenate(out)

        q[idx] = least_squares(res, x0, bounds=(lim[idx, 0] + 1e-6, lim[idx, 1] - 1e-6)).x

    for f in ("index", "middle", "ring", "little"):
        idx = [JOINT_INDEX[f"{f}_{j}"] for j in ("mcp_flex", "pip_flex", "dip_flex")]
        solve(idx, f"{f}_distal_pad", np.deg2rad([30.0, 40.0, 20.0]))
    p_index = hand.contact_positions(q, [hand.contact_id("index_distal_pad")])[0]
    opposite = -(p_index - c) / np.linalg.norm(p_index - c)
    thumb = ("thumb_cmc_flex", "thumb_cmc_abd", "thumb_mcp_flex", "thumb_mcp_abd", "thumb_ip_flex")
    tidx = [JOINT_INDEX[n] for n in thumb]
    solve(tidx, "thumb_distal_pad", np.zeros(5), opposite)
    names = ["index_distal_pad", "middle_distal_pad", "ring_distal_pad", "little_distal_pad", "thumb_distal_pad"]
    ids = np.array([hand.contact_id(n) for n in names])
    P = hand.contact_positions(q, ids)
    n = (P - c) / np.linalg.norm(P - c, axis=1, keepdims=True)  # the ball's outward normals
    T = np.eye(4)
    T[:3, 3] = -c  # object frame at the ball's centre
    return {"hand": hand, "q": q, "T": T, "ids": ids, "normals": n, "positions": R * n, "names": names}


def test_contacts_on_one_side_give_zero_then_thumb_gives_positive() -> None:
    b = _ball_grasp()
    assert np.allclose(np.linalg.norm(b["positions"], axis=1), 0.04)
    task = gravity_task(0.18)  # a softball
    pick = {n: i for i, n in enumerate(b["names"])}
    one_side = [pick["index_distal_pad"], pick["ring_distal_pad"], pick["little_distal_pad"]]
    with_thumb = [*one_side, pick["thumb_distal_pad"]]

    def q_of(sel: list[int]):
        return _quality(b["hand"], b["q"], b["T"], b["ids"][sel], b["normals"][sel], b["positions"][sel], task)

    r0 = q_of(one_side)
    assert r0.Q == 0.0 and np.all(r0.alphas == 0.0)
    assert r0.reason is not None and "cannot apply" in r0.reason
    r1 = q_of(with_thumb)
    assert r1.Q > 0.5 and r1.reason is None
    assert r1.Q == pytest.approx(6.017, abs=0.01)
    # all four fingertips on one side are still not enough; with the thumb they are
    assert q_of([0, 1, 2, 3]).Q == 0.0


# --------------------------------------------------------------------------- invariances
def test_Q_scales_as_one_over_mass_and_alpha_does_not_change() -> None:
    g = example_grasp()
    hand = g.hand_model()
    args = (hand, g.q, g.T, g.contact_ids, g.contact_normals, g.contact_positions)
    r1 = _quality(*args, gravity_task(0.2))
    r2 = _quality(*args, gravity_task(0.8))
    assert r1.Q > 0
    assert r2.Q == pytest.approx(r1.Q / 4.0, rel=1e-9)
    assert np.allclose(r1.alphas, r2.alphas, rtol=1e-9)


def test_Q_does_not_depend_on_contact_order() -> None:
    g = example_grasp()
    hand = g.hand_model()
    task = gravity_task(g.object.mass_kg)
    base = _quality(hand, g.q, g.T, g.contact_ids, g.contact_normals, g.contact_positions, task)
    rng = np.random.default_rng(3)
    for _ in range(3):
        perm = rng.permutation(len(g.contact_ids))
        r = _quality(hand, g.q, g.T, g.contact_ids[perm], g.contact_normals[perm], g.contact_positions[perm], task)
        assert r.Q == pytest.approx(base.Q, rel=1e-6)
        assert np.allclose(r.alphas, base.alphas, rtol=1e-6)


def test_inscribed_pyramid_is_weaker_and_mu_matters() -> None:
    g = example_grasp()
    hand = g.hand_model()
    task = gravity_task(g.object.mass_kg)
    args = (hand, g.q, g.T, g.contact_ids, g.contact_normals, g.contact_positions, task)
    outer = _quality(*args)
    inner = _quality(*args, friction="inscribed")
    more = _quality(*args, mu=1.0)
    assert 0 < inner.Q < outer.Q < more.Q
    assert outer.Q == pytest.approx(12.58, abs=0.02)
    edges = pyramid_edges(np.array([[0.0, 0.0, 1.0]]), 0.5)
    assert np.allclose(edges[0, :, 2], -1.0)  # unit normal component, pushing into the object
    assert np.allclose(np.abs(edges[0, :, :2]), 0.5)


# --------------------------------------------------------------------------- the wrist bound
def _palm_box(R_world_hand: np.ndarray, com_hand: np.ndarray) -> dict:
    """A box lying on the flat palm: palm contacts only, box bottom normal = hand -y."""
    hand = HandModel()
    q = np.zeros(21)
    ids = np.array([
        i for i, cp in enumerate(hand.contact_points)
        if cp.segment == 0 and hand.contact_outward(q, [i])[0][1] > 0.9
    ])
    T = np.eye(4)
    T[:3, 3] = -com_hand  # object frame at the box's centre of mass
    return {
        "hand": hand, "q": q, "T": T, "ids": ids,
        "normals": np.tile([0.0, -1.0, 0.0], (len(ids), 1)),
        "positions": hand.contact_positions(q, ids) - com_hand,
        "R_world_object": R_world_hand,
    }


def test_palm_only_lps_are_bounded_by_the_wrist() -> None:
    com = np.array([0.05, 0.05, 0.0])
    b = _palm_box(R_WORLD_HAND_PALM_UP, com)
    assert len(b["ids"]) == 12
    args = (b["hand"], b["q"], b["T"], b["ids"], b["normals"], b["positions"])
    # known answer: lifting straight up through the centre of mass, the wrist flexors hold the
    # torque x_com * alpha, so alpha = 12.2 N m / 0.05 m = 244 N
    up = Task("up", np.array([[0.0, 0.0, 1.0, 0.0, 0.0, 0.0]]))
    r = _quality(*args, up, R_world_object=b["R_world_object"])
    assert r.statuses == ("Optimal",)
    assert r.alphas[0] == pytest.approx(DEFAULT_WRIST.flexion_Nm / 0.05, rel=1e-6)
    assert r.wrist_torque_hand[0, 2] == pytest.approx(DEFAULT_WRIST.flexion_Nm, rel=1e-6)
    # every gravity-task LP bounded, below the analytic bound
    g = _quality(*args, gravity_task(1.0), R_world_object=b["R_world_object"])
    assert g.statuses == ("Optimal",) * 5
    bound = alpha_upper_bound(DEFAULT_WRIST, "right", float(np.linalg.norm(com)))
    assert np.all(np.isfinite(g.alphas)) and np.all(g.alphas <= bound)
    assert g.Q == pytest.approx(19.41, abs=0.02)
    # without the wrist model the same LPs are unbounded (why the wrist is needed)
    nw = _quality(*args, gravity_task(1.0), R_world_object=b["R_world_object"], wrist=None)
    assert nw.statuses == ("Unbounded",) * 5 and nw.Q == np.inf and nw.reason
    # a weaker wrist gives proportionally less
    weak = WristModel(flexion_Nm=6.1)
    r_weak = _quality(*args, up, R_world_object=b["R_world_object"], wrist=weak)
    assert r_weak.alphas[0] == pytest.approx(122.0, rel=1e-6)


def test_palm_cannot_pull_palm_down() -> None:
    b = _palm_box(R_WORLD_HAND_PALM_DOWN, np.array([0.05, 0.05, 0.0]))
    r = _quality(b["hand"], b["q"], b["T"], b["ids"], b["normals"], b["positions"], gravity_task(1.0),
                 R_world_object=b["R_world_object"])
    assert r.Q == 0.0 and r.reason


def test_flexion_is_stronger_than_extension() -> None:
    """Sec. VI-D: the wrist flexors are stronger; a palm-up lift is limited by flexion."""
    com = np.array([0.05, 0.05, 0.0])
    up = Task("up", np.array([[0.0, 0.0, 1.0, 0.0, 0.0, 0.0]]))
    b = _palm_box(R_WORLD_HAND_PALM_UP, com)
    w = WristModel(flexion_Nm=DEFAULT_WRIST.extension_Nm, extension_Nm=DEFAULT_WRIST.flexion_Nm)
    r = _quality(b["hand"], b["q"], b["T"], b["ids"], b["normals"], b["positions"], up,
                 R_world_object=b["R_world_object"], wrist=w)
    assert r.alphas[0] == pytest.approx(7.1 / 0.05, rel=1e-6)
    lo, hi = DEFAULT_WRIST.torque_box("right")
    assert hi[2] > -lo[2]  # flexion (+z) stronger than extension


def test_no_contacts_and_bad_inputs() -> None:
    hand = HandModel()
    r = grasp_quality(hand, np.zeros(21), np.eye(4), [], np.zeros((0, 3)), gravity_task(1.0),
                      center_of_mass_object=np.zeros(3))
    assert r.Q == 0.0 and r.reason == "the grasp has no contacts"
    with pytest.raises(ValueError, match="distinct"):
        grasp_quality(hand, np.zeros(21), np.eye(4), [1, 1], np.ones((2, 3)), gravity_task(1.0),
                      center_of_mass_object=np.zeros(3))
    with pytest.raises(ValueError, match="normals"):
        grasp_quality(hand, np.zeros(21), np.eye(4), [1, 2], np.ones((3, 3)), gravity_task(1.0),
                      center_of_mass_object=np.zeros(3))
    with pytest.raises(ValueError, match="friction"):
        grasp_quality(hand, np.zeros(21), np.eye(4), [1], np.ones((1, 3)), gravity_task(1.0),
                      center_of_mass_object=np.zeros(3), friction="cone")


# --------------------------------------------------------------------------- tasks
def test_gravity_task_angles_and_magnitudes() -> None:
    t = gravity_task(2.0)
    assert t.wrenches.shape == (5, 6) and t.frame == "world"
    w = 2.0 * params.GRAVITY
    assert np.allclose(t.norms, w)
    assert np.allclose(t.wrenches[0], [0, 0, w, 0, 0, 0])
    tilt = np.degrees(np.arccos(t.wrenches[1:, 2] / w))
    assert np.allclose(tilt, 20.0)
    az = np.degrees(np.arctan2(t.wrenches[1:, 1], t.wrenches[1:, 0])) % 360
    assert np.allclose(az, [0, 90, 180, 270])
    assert np.all(t.wrenches[:, 3:] == 0)
    assert gravity_task(1.0, count=0).wrenches.shape == (1, 6)
    with pytest.raises(OptionError):
        gravity_task(0.0)
    assert mass_from_volume(1e-3) == pytest.approx(0.5)
    # the default mass: the volume's, no less than a 0.5 mm sheet over half the surface
    assert estimated_mass(1e-3, 0.06) == (pytest.approx(0.5), "mesh volume x density")
    assert estimated_mass(-1e-3, 0.06)[0] == pytest.approx(0.5)  # an open scan's signed volume
    assert estimated_mass(0.0, 0.02) == (
        pytest.approx(0.5 * 0.02 * 5e-4 * 500.0),
        "mesh area x 0.5 mm sheet x density",
    )
    assert estimated_mass(float("nan"), 0.02)[0] == pytest.approx(0.0025)
    with pytest.raises(OptionError, match="surface area must be positive"):
        estimated_mass(1e-3, 0.0)
    with pytest.raises(OptionError):
        resolve_task("gravity", None)


def test_task_files(tmp_path) -> None:
    good = tmp_path / "pour.json"
    good.write_text(json.dumps({"name": "pour", "wrenches": [[0, 0, 5, 0, 0, 0], [0, 0, 0, 0.2, 0, 0]]}))
    t = load_task(good)
    assert t.name == "pour" and t.wrenches.shape == (2, 6)
    assert resolve_task(str(good), None).name == "pour"
    bad_cases = {
        "notjson.json": "{nope",
        "empty.json": json.dumps({"wrenches": []}),
        "short.json": json.dumps({"wrenches": [[1, 2, 3]]}),
        "zero.json": json.dumps({"wrenches": [[0, 0, 0, 0, 0, 0]]}),
        "frame.json": json.dumps({"wrenches": [[0, 0, 1, 0, 0, 0]], "frame": "hand"}),
        "extra.json": json.dumps({"wrenches": [[0, 0, 1, 0, 0, 0]], "wrenchez": 1}),
    }
    for name, text in bad_cases.items():
        p = tmp_path / name
        p.write_text(text)
        with pytest.raises(TaskError, match=name):
            load_task(p)
    with pytest.raises(TaskError, match="no such task file"):
        resolve_task(str(tmp_path / "missing.json"), 1.0)


def test_object_frame_task_equals_rotated_world_task() -> None:
    g = example_grasp()
    hand = g.hand_model()
    R = _turned(g, R_WORLD_HAND_PALM_UP)
    world = gravity_task(g.object.mass_kg)
    obj = Task("g-obj", np.hstack([world.wrenches[:, :3] @ R, world.wrenches[:, 3:] @ R]), "object")
    a = _quality(hand, g.q, g.T, g.contact_ids, g.contact_normals, g.contact_positions, world, R_world_object=R)
    b = _quality(hand, g.q, g.T, g.contact_ids, g.contact_normals, g.contact_positions, obj, R_world_object=R)
    assert b.Q == pytest.approx(a.Q, rel=1e-6)


# --------------------------------------------------------------------------- epsilon
def _box_contacts(mu_axes: int = 6) -> tuple[np.ndarray, np.ndarray]:
    """Contacts at the centres of the faces of a 6 cm cube (outward normals)."""
    n = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)[:mu_axes]
    return 0.03 * n, n


def test_epsilon_known_cases() -> None:
    p, n = _box_contacts()
    rho = torque_scale_from_vertices(0.03 * np.array([[1, 1, 1], [-1, -1, -1]]), np.zeros(3))
    assert rho == pytest.approx(0.03 * np.sqrt(3))
    e = ferrari_canny_epsilon(p, n, np.zeros(3), torque_scale_m=rho, mu=0.5)
    assert e.epsilon > 0 and e.reason is None and e.n_edges == 8
    # epsilon is the support function's minimum: no direction has less, facet normals reach it
    W = primitive_wrenches(p, n, np.zeros(3), mu=0.5, n_edges=8, torque_scale_m=rho)
    rng = np.random.default_rng(0)
    u = rng.normal(size=(2000, 6))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    assert (W @ u.T).max(axis=0).min() >= e.epsilon - 1e-12
    # invariant under rotating the whole grasp, and growing with friction
    c, s = np.cos(0.7), np.sin(0.7)
    R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    assert e.epsilon == pytest.approx(0.23570, abs=1e-5)  # reference value of this cube grasp
    e_rot = ferrari_canny_epsilon(p @ R.T, n @ R.T, np.zeros(3), torque_scale_m=rho, mu=0.5)
    assert e_rot.epsilon == pytest.approx(e.epsilon, rel=5e-3)  # cone edges turn a little
    shift = np.array([0.3, -0.2, 0.1])
    e_moved = ferrari_canny_epsilon(p[::-1] + shift, n[::-1], shift, torque_scale_m=rho, mu=0.5)
    assert e_moved.epsilon == pytest.approx(e.epsilon, rel=1e-9)
    assert ferrari_canny_epsilon(p, n, np.zeros(3), torque_scale_m=rho, mu=1.0).epsilon > e.epsilon
    # frictionless: the normals all pass through the centre, no torque -> degenerate, 0
    assert ferrari_canny_epsilon(p, n, np.zeros(3), torque_scale_m=rho, mu=0.0).epsilon == 0.0
    # all contacts on one side: no force closure
    one = ferrari_canny_epsilon(p[[0, 2, 4]], n[[0, 2, 4]], np.zeros(3), torque_scale_m=rho)
    assert one.epsilon == 0.0 and one.reason
    assert ferrari_canny_epsilon(p[:1], n[:1], np.zeros(3), torque_scale_m=rho).epsilon == 0.0
    assert ferrari_canny_epsilon(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(3), torque_scale_m=rho).reason


def test_epsilon_equals_the_full_hull_on_random_grasps() -> None:
    """The expanding subset hull gives the full hull's epsilon (to 1e-9) on random grasps: 2-10
    contacts on spheres, boxes and flat patches, normals tilted, three friction coefficients
    (0 when the full hull's value is <= 1e-10, i.e. no force closure)."""
    from graspmatch.quality.epsilon import full_hull_epsilon

    rng = np.random.default_rng(11)
    n_positive = 0
    for case in range(24):
        m = int(rng.integers(2, 11))
        d = rng.normal(size=(m, 3))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        kind = case % 3
        if kind == 0:  # sphere of radius 3-6 cm
            p, n = rng.uniform(0.03, 0.06) * d, d
        elif kind == 1:  # on the faces of a box, face normals
            k = np.argmax(np.abs(d), axis=1)
            n = np.zeros((m, 3))
            n[np.arange(m), k] = np.sign(d[np.arange(m), k])
            p = 0.04 * d / np.abs(d[np.arange(m), k])[:, None]
        else:  # one-sided patch: often no force closure
            p = np.c_[rng.uniform(-0.03, 0.03, (m, 2)), np.zeros(m)]
            n = np.tile([0.0, 0.0, 1.0], (m, 1))
        n = n + 0.2 * rng.normal(size=(m, 3))
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        mu = (0.3, 0.5, 1.0)[case % 3]
        com = 0.005 * rng.normal(size=3)
        rho = float(np.linalg.norm(p - com, axis=1).max())
        e = ferrari_canny_epsilon(p, n, com, torque_scale_m=rho, mu=mu)
        W = primitive_wrenches(p, n, com, mu=mu, n_edges=8, torque_scale_m=rho)
        if np.linalg.matrix_rank(W - W.mean(axis=0), tol=1e-9) < 6:
            assert e.epsilon == 0.0
            continue
        ref = max(full_hull_epsilon(W), 0.0)
        assert e.epsilon == pytest.approx(ref if ref > 1e-10 else 0.0, abs=1e-9)
        n_positive += e.epsilon > 0
    assert n_positive >= 8  # the cases include force-closure grasps


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_epsilon_equals_the_full_hull_on_whole_hand_like_grasps(seed: int) -> None:
    """The incrementally updated subset hull gives the full hull's epsilon to 1e-9 (relative) on
    grasps of 8-16 contacts, for two friction coefficients (0 without force closure); so does the
    previous search (the subset hull rebuilt by Qhull every round), kept for the benchmark."""
    from graspmatch.quality.epsilon import _rebuilt_nearest_facet_distance, full_hull_epsilon

    n_positive = 0
    for i, (p, n, com, rho) in enumerate(random_contact_sets(6, seed)):
        mu = (0.5, 0.3)[i % 2]
        e = ferrari_canny_epsilon(p, n, com, torque_scale_m=rho, mu=mu)
        W = primitive_wrenches(p, n, com, mu=mu, n_edges=8, torque_scale_m=rho)
        ref = full_hull_epsilon(W)
        if ref <= 1e-10:
            assert e.epsilon == 0.0 and e.reason
            continue
        assert e.reason is None
        assert e.epsilon == pytest.approx(ref, rel=1e-9, abs=1e-12)
        assert _rebuilt_nearest_facet_distance(W) == pytest.approx(ref, rel=1e-9, abs=1e-12)
        n_positive += 1
    assert n_positive >= 4


@pytest.mark.parametrize("force", ["unsafe_update", "updated_facets_fail"])
def test_epsilon_hands_over_to_qhull(monkeypatch: pytest.MonkeyPatch, force: str) -> None:
    """When the incremental update refuses a point (ill-conditioned plane, broken horizon) or the
    updated facets do not hold the subset, the subset's hull is rebuilt by Qhull: same value."""
    from graspmatch.quality import epsilon as eps_mod

    if force == "unsafe_update":
        monkeypatch.setattr(eps_mod, "PENCIL_TOL", np.inf)
    else:
        monkeypatch.setattr(eps_mod, "HOLDS_TOL", -1.0)
    for p, n, com, rho in random_contact_sets(3, 7):
        e = ferrari_canny_epsilon(p, n, com, torque_scale_m=rho)
        W = primitive_wrenches(p, n, com, mu=params.Params().mu, n_edges=8, torque_scale_m=rho)
        assert e.epsilon == pytest.approx(eps_mod.full_hull_epsilon(W), rel=1e-9, abs=1e-12)
    p, n = _box_contacts()  # symmetric: coplanar points and merged facets
    rho = 0.03 * np.sqrt(3)
    assert ferrari_canny_epsilon(p, n, np.zeros(3), torque_scale_m=rho, mu=0.5).epsilon == pytest.approx(
        0.23570, abs=1e-5
    )


def test_epsilon_of_the_example_and_fig26() -> None:
    g = example_grasp()
    e = ferrari_canny_epsilon(g.contact_positions, g.contact_normals, np.zeros(3),
                              torque_scale_m=g.object.torque_scale_m)
    assert e.epsilon == pytest.approx(0.0697, abs=5e-4)
    b = _ball_grasp()
    one = ferrari_canny_epsilon(b["positions"][[0, 2, 3]], b["normals"][[0, 2, 3]], np.zeros(3), torque_scale_m=0.04)
    assert one.epsilon == 0.0
