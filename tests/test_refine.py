"""Pose refinement: contacts reach an analytic cylinder, limits hold, far contacts stay, skin is
pushed out of the object."""

from __future__ import annotations

import numpy as np
import pytest

from graspmatch.hand.geometry import surface_samples
from graspmatch.hand.model import JOINT_INDEX, SEGMENT_INDEX, HandModel
from graspmatch.params import Params
from graspmatch.refine import Refinement, refine_grasp, settle
from graspmatch.transforms import apply_T, make_T, random_rotation
from helpers import curl

HAND = HandModel()
SKIN = surface_samples(HAND)
#: A random but fixed wrist pose, so that every frame conversion is exercised.
T_OH = make_T(random_rotation(4), np.array([0.1, -0.2, 0.3]))
#: The cylinder in the hand frame: axis along the hand's z (across the palm) through this point,
#: inside the curl of the fingers (a circle fitted to the finger contacts of a power grasp).
AXIS_POINT_HAND = np.array([0.073, 0.038, 0.0])
PADS = np.array([HAND.contact_id(f"{f}_distal_pad") for f in ("index", "middle", "ring")])


def cylinder_sdf(radius: float, shift_hand: np.ndarray | None = None):
    """Exact signed distance to an infinite cylinder, in the object frame.

    Returns (distance (n,), closest surface point (n, 3), outward normal (n, 3)).
    """
    c_h = AXIS_POINT_HAND + (0.0 if shift_hand is None else shift_hand)
    c = apply_T(T_OH, c_h)
    a = T_OH[:3, :3] @ np.array([0.0, 0.0, 1.0])

    def sdf(p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        v = p - c
        along = v @ a
        radial = v - np.outer(along, a)
        r = np.linalg.norm(radial, axis=1)
        u = radial / np.maximum(r, 1e-12)[:, None]
        return r - radius, c + np.outer(along, a) + radius * u, u

    return sdf


def skin_distance(q: np.ndarray, sdf, T: np.ndarray = T_OH) -> np.ndarray:
    kin = HAND.forward(q)
    return sdf(apply_T(T, HAND.points_on_segments(kin, SKIN.segment, SKIN.local)))[0]


def in_limits(q: np.ndarray) -> bool:
    lim = HAND.joint_limits
    return bool(np.all(q >= lim[:, 0]) and np.all(q <= lim[:, 1]))


# --------------------------------------------------------------------------- contacts
def test_contacts_are_pulled_onto_the_surface() -> None:
    sdf = cylinder_sdf(0.024)
    q0 = curl(0.8, 1.0, 0.45)  # pads 8-16 mm outside the cylinder
    params = Params().with_(refine_max_gap_m=0.02)  # all three are close enough to move
    res = refine_grasp(HAND, q0, T_OH, PADS, sdf, params=params)
    before, after = res.contact_distance_before, res.contact_distance_after
    assert np.all(before > 0.008)
    assert res.moved.all()
    assert np.all(np.abs(after) < 0.003)
    assert np.abs(after).mean() < 0.25 * np.abs(before).mean()
    assert res.max_penetration_m < 0.002
    assert in_limits(res.q)
    # the paper moves joints only: the wrist pose is returned unchanged
    assert np.array_equal(res.T_object_hand, T_OH)
    # the targets are the nearest surface points at the start, on the surface
    assert np.allclose(sdf(res.targets)[0], 0.0, atol=1e-12)
    p0 = apply_T(T_OH, HAND.contact_positions(q0, PADS))
    assert np.allclose(res.targets, sdf(p0)[1])


def test_targets_are_fixed_at_the_start() -> None:
    # each contact ends at the target chosen at the start (it is not re-projected as it moves,
    # which would let it slide along the surface)
    sdf = cylinder_sdf(0.024)
    q0 = curl(0.8, 1.0, 0.45)
    res = refine_grasp(HAND, q0, T_OH, PADS, sdf, params=Params().with_(refine_max_gap_m=0.02))
    p1 = apply_T(T_OH, HAND.contact_positions(res.q, PADS))
    gap_to_target = np.linalg.norm(p1 - res.targets, axis=1)
    assert np.all(gap_to_target < 0.004)


def test_contacts_too_far_outside_are_not_moved() -> None:
    sdf = cylinder_sdf(0.024)
    q0 = curl(0.8, 1.0, 0.45)
    ids = np.append(PADS, HAND.contact_id("little_distal_pad"))  # the little finger is straight
    res = refine_grasp(HAND, q0, T_OH, ids, sdf)  # refine_max_gap_m = 1 cm
    gap = Params().refine_max_gap_m
    assert np.array_equal(res.moved, res.contact_distance_before <= gap)
    # the middle pad starts 16 mm out, the little pad 4 cm
    assert res.moved.tolist() == [True, False, True, False]
    # the little finger had no target and no penetration: its joints did not move at all
    little = [JOINT_INDEX[f"little_{j}"] for j in ("mcp_flex", "mcp_abd", "pip_flex", "dip_flex")]
    assert np.array_equal(res.q[little], q0[little])
    assert res.contact_distance_after[3] == pytest.approx(res.contact_distance_before[3], abs=1e-12)
    # the middle finger's proximal skin touches, so it may be nudged, but it is not pulled in
    assert res.contact_distance_after[1] > res.contact_distance_before[1] - 0.001
    # the moved ones reached the surface
    assert np.all(np.abs(res.contact_distance_after[res.moved]) < 0.002)


# --------------------------------------------------------------------------- penetration
def test_penetrating_contacts_and_skin_are_pushed_out() -> None:
    sdf = cylinder_sdf(0.024)
    q0 = curl(1.0, 1.2, 0.6)  # curled too far: the fingers dig into the cylinder
    d0 = skin_distance(q0, sdf)
    res = refine_grasp(HAND, q0, T_OH, PADS, sdf)
    d1 = skin_distance(res.q, sdf)
    assert res.max_penetration_before_m == pytest.approx(max(0.0, -d0.min()), abs=1e-12)
    assert res.max_penetration_m == pytest.approx(max(0.0, -d1.min()), abs=1e-12)
    assert res.max_penetration_before_m > 0.008
    assert res.max_penetration_m < 0.25 * res.max_penetration_before_m
    assert res.max_penetration_m < 0.0025
    # every finger segment that started more than 3 mm deep (seven of them, up to 10 mm) is out
    # to within 1 mm; the palm and the untouched fingers did not move
    deep = [s for s in range(len(SEGMENT_INDEX)) if d0[SKIN.segment == s].min() < -0.003]
    assert len(deep) >= 6
    for s in deep:
        assert d1[SKIN.segment == s].min() > -0.001
    for name in ("palm", "little_distal", "thumb_distal"):
        on = SKIN.segment == SEGMENT_INDEX[name]
        assert d1[on].min() == pytest.approx(d0[on].min(), abs=1e-12)
    # penetrating contacts were moved out to (near) the surface
    assert np.any(res.contact_distance_before < -0.001)
    assert np.all(np.abs(res.contact_distance_after) < 0.003)
    assert in_limits(res.q)


def test_skin_samples_can_be_given_explicitly() -> None:
    # only distal-segment skin: the proximal segments are free to stay inside
    sdf = cylinder_sdf(0.024)
    q0 = curl(1.0, 1.2, 0.6)
    distal = [SEGMENT_INDEX[f"{f}_distal"] for f in ("index", "middle", "ring")]
    keep = np.isin(SKIN.segment, distal)
    res = refine_grasp(HAND, q0, T_OH, PADS, sdf, skin_segment=SKIN.segment[keep], skin_local=SKIN.local[keep])
    d1 = skin_distance(res.q, sdf)
    assert d1[keep].min() > -0.0015
    with pytest.raises(ValueError, match="skin_local"):
        refine_grasp(HAND, q0, T_OH, PADS, sdf, skin_segment=SKIN.segment, skin_local=SKIN.local[:5])


def test_wrist_option_clears_a_penetrating_palm() -> None:
    # the cylinder moved 4 mm into the palm: no finger joint can fix the palm
    sdf = cylinder_sdf(0.024, shift_hand=np.array([0.0, -0.008, 0.0]))
    q0 = curl(0.8, 1.0, 0.45)
    palm = SKIN.segment == 0
    d0 = skin_distance(q0, sdf)
    joints = refine_grasp(HAND, q0, T_OH, PADS, sdf)
    wrist = refine_grasp(HAND, q0, T_OH, PADS, sdf, optimise_wrist=True)
    assert np.array_equal(joints.T_object_hand, T_OH)
    assert skin_distance(joints.q, sdf)[palm].min() == pytest.approx(d0[palm].min(), abs=1e-12)
    assert d0[palm].min() < -0.003
    d_w = skin_distance(wrist.q, sdf, wrist.T_object_hand)
    assert d_w[palm].min() > -0.0015
    assert wrist.max_penetration_m < joints.max_penetration_m
    # the correction is a small rigid move
    R = wrist.T_object_hand[:3, :3]
    assert np.allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.linalg.norm(wrist.T_object_hand[:3, 3] - T_OH[:3, 3]) < 0.03


# --------------------------------------------------------------------------- joint limits
def _sphere_sdf(centre_hand: np.ndarray, radius: float):
    c = apply_T(T_OH, centre_hand)

    def sdf(p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        v = p - c
        r = np.linalg.norm(v, axis=1)
        u = v / np.maximum(r, 1e-12)[:, None]
        return r - radius, c + radius * u, u

    return sdf


def test_joint_limits_hold_when_targets_ask_for_more() -> None:
    # a ball behind the back of the fingertips: reaching it needs hyperextension
    sdf = _sphere_sdf(np.array([0.17, -0.06, 0.0]), 0.03)
    q0 = np.zeros(21)
    q0[JOINT_INDEX["thumb_cmc_abd"]] = -0.8
    fingers = ("index", "middle", "ring", "little")
    ids = np.array([HAND.contact_id(f"{f}_distal_pad") for f in fingers])
    res = refine_grasp(HAND, q0, T_OH, ids, sdf, params=Params().with_(refine_max_gap_m=0.1))
    lim = HAND.joint_limits
    assert in_limits(res.q)
    # the extension limits are reached: MCP -10 deg, PIP 0, DIP -5 deg for every finger
    for f in ("index", "middle", "ring", "little"):
        for j in ("mcp_flex", "pip_flex", "dip_flex"):
            i = JOINT_INDEX[f"{f}_{j}"]
            assert res.q[i] == pytest.approx(lim[i, 0], abs=1e-9)
    # and the pads still got closer
    assert np.all(res.contact_distance_after < res.contact_distance_before - 0.01)


def test_start_outside_limits_is_clipped() -> None:
    sdf = cylinder_sdf(0.024)
    q0 = curl(0.8, 1.0, 0.45)
    q0[JOINT_INDEX["index_pip_flex"]] = 3.0  # beyond the 105 deg limit
    res = refine_grasp(HAND, q0, T_OH, PADS, sdf)
    assert in_limits(res.q)


# --------------------------------------------------------------------------- behaviour
def test_deterministic() -> None:
    sdf = cylinder_sdf(0.024)
    q0 = curl(1.0, 1.2, 0.6)
    a = refine_grasp(HAND, q0, T_OH, PADS, sdf)
    b = refine_grasp(HAND, q0, T_OH, PADS, sdf)
    assert np.array_equal(a.q, b.q) and a.iterations == b.iterations
    assert 0 < a.iterations <= Params().ik_iterations


def _cost(res: Refinement, sdf) -> float:
    """The refinement's least-squares cost at its returned pose (contacts and penetrating skin,
    default weight 3 and margin 0.5 mm)."""
    kin = HAND.forward(res.q)
    pts = np.array([HAND.contact_points[i].local for i in PADS])
    seg = np.array([HAND.contact_points[i].segment for i in PADS])
    p = apply_T(res.T_object_hand, HAND.points_on_segments(kin, seg, pts))
    e = (res.targets - p)[res.moved]
    d = skin_distance(res.q, sdf, res.T_object_hand)
    pen = d[d < 0.0]
    return float(np.sum(e * e) + 9.0 * np.sum((5e-4 - pen) ** 2))


@pytest.mark.parametrize(("q0", "radius"), [(curl(1.0, 1.2, 0.6), 0.024), (curl(1.2, 1.4, 0.8), 0.030)])
def test_fixed_iterations_run_past_the_stall_and_end_on_the_best_pose(q0, radius) -> None:
    # Params.refine_fixed_iterations (off by default): no stall rule, the best pose seen
    sdf = cylinder_sdf(radius)
    stalled = refine_grasp(HAND, q0, T_OH, PADS, sdf)
    fixed = refine_grasp(HAND, q0, T_OH, PADS, sdf, fixed_iterations=30)
    assert not stalled.converged and stalled.iterations < 30  # the stall rule ended it
    assert fixed.iterations == 30 and not fixed.converged and in_limits(fixed.q)
    # the same iterates up to the stall, then more: its best pose is at least as good
    assert _cost(fixed, sdf) <= _cost(stalled, sdf) + 1e-15
    again = refine_grasp(HAND, q0, T_OH, PADS, sdf, fixed_iterations=30)
    assert np.array_equal(again.q, fixed.q)


def test_skin_hinge_keeps_a_finger_resting_outside_instead_of_swinging_through() -> None:
    # Params.refine_skin_hinge (fast mode): a skin sample closer than the margin (0.5 mm) gets a
    # row, not only one inside.  The cylinder is set so the nearest sample starts 0.25 mm outside
    # while the pads are pulled in: without the hinge it dips inside (its row appears only
    # then, and its cost term jumps), with it the sample stays outside at every iterate.
    q0 = curl(1.0, 1.2, 0.6)
    radius = 0.024 + skin_distance(q0, cylinder_sdf(0.024)).min() - 2.5e-4
    sdf = cylinder_sdf(radius)
    assert skin_distance(q0, sdf).min() == pytest.approx(2.5e-4, abs=1e-12)
    plain, hinged = [], []
    for n in (1, 2, 3):
        plain.append(skin_distance(refine_grasp(HAND, q0, T_OH, PADS, sdf, fixed_iterations=n).q, sdf).min())
        res = refine_grasp(HAND, q0, T_OH, PADS, sdf, fixed_iterations=n, skin_hinge=True)
        assert res.iterations == n and in_limits(res.q)
        hinged.append(skin_distance(res.q, sdf).min())
    assert min(plain) < -3e-4  # through the surface by more than the margin
    assert min(hinged) > 1e-4  # never inside, never at the surface
    # the pads still close in
    res = refine_grasp(HAND, q0, T_OH, PADS, sdf, skin_hinge=True)
    before = refine_grasp(HAND, q0, T_OH, PADS, sdf, fixed_iterations=1, skin_hinge=True)
    assert np.abs(res.contact_distance_after[res.moved]).max() < np.abs(before.contact_distance_before[res.moved]).max()
    fast, paper = Params(mode="fast"), Params(mode="paper")
    assert fast.refine_skin_hinge is True and paper.refine_skin_hinge is False
    assert fast.refine_skin_margin_m == 2e-4 and paper.refine_skin_margin_m == 5e-4  # paper: the default


def test_queries_only_samples_near_the_surface() -> None:
    # the Lipschitz bound skips samples that cannot have reached the surface
    base = cylinder_sdf(0.024)
    counted: list[int] = []

    def sdf(p: np.ndarray):
        counted.append(len(p))
        return base(p)

    res = refine_grasp(HAND, curl(1.0, 1.2, 0.6), T_OH, PADS, sdf)
    n_skin = len(SKIN.segment)
    # one full look at the skin at the start; afterwards only samples that may be near
    assert counted[1] == n_skin
    assert sum(counted) - n_skin < 0.3 * n_skin * (res.iterations + 2)
    # the reported penetration is still exact
    d1 = skin_distance(res.q, base)
    assert res.max_penetration_m == pytest.approx(max(0.0, -d1.min()), abs=1e-12)
    assert res.max_penetration_m < 0.0025


def test_left_hand_mirrors_the_right() -> None:
    # the cylinder (axis along the hand z through z = 0) is symmetric under the mirror z -> -z that
    # turns the right hand into the left, so both hands must refine identically
    from graspmatch.hand.model import HandParams

    left = HandModel(HandParams(side="left"))
    sdf = cylinder_sdf(0.024)
    q0 = curl(1.0, 1.2, 0.6)
    a = refine_grasp(HAND, q0, T_OH, PADS, sdf)
    b = refine_grasp(left, q0, T_OH, PADS, sdf)
    assert np.allclose(a.q, b.q, atol=1e-9)
    assert np.allclose(a.contact_distance_after, b.contact_distance_after, atol=1e-9)
    assert a.max_penetration_m == pytest.approx(b.max_penetration_m, abs=1e-9)


def test_no_targets_no_penetration_is_a_no_op() -> None:
    sdf = cylinder_sdf(0.024, shift_hand=np.array([0.0, 0.2, 0.0]))  # far away
    q0 = curl(0.8, 1.0, 0.45)
    res = refine_grasp(HAND, q0, T_OH, PADS, sdf)
    assert res.converged and res.iterations == 0
    assert np.array_equal(res.q, q0)
    assert not res.moved.any()
    assert res.max_penetration_m == 0.0


def test_bad_inputs() -> None:
    sdf = cylinder_sdf(0.024)
    with pytest.raises(ValueError, match="21"):
        refine_grasp(HAND, np.zeros(20), T_OH, PADS, sdf)
    with pytest.raises(ValueError, match="contact ids"):
        refine_grasp(HAND, np.zeros(21), T_OH, np.array([38]), sdf)
    with pytest.raises(ValueError, match="signed_distance"):
        refine_grasp(HAND, np.zeros(21), T_OH, PADS, lambda p: (np.zeros(1), p, p))


# --------------------------------------------------------------------------- settle (issue 16)
def _fake_refinement(depth: float, q: np.ndarray) -> Refinement:
    z = np.zeros(0)
    return Refinement(q, T_OH, np.zeros((0, 3)), z, z, np.zeros(0, dtype=bool), 1, False, depth, depth)


def test_settle_repeats_while_deeper_and_shallower_each_round() -> None:
    depths = iter([0.004, 0.002, 0.0025, 0.0001])
    calls = []

    def refine_from(q, T):
        calls.append(q[0])
        return _fake_refinement(next(depths), q + 1.0)

    out = list(settle(refine_from, np.zeros(21), T_OH, 0.006, rounds=5, above_m=0.001))
    # 6 -> 4 -> 2 mm kept; the round that went deeper (2.5 mm) ends it and is not yielded
    assert [r.max_penetration_m for r in out] == [0.004, 0.002]
    assert calls == [0.0, 1.0, 2.0]  # each round starts where the one before ended
    assert list(settle(refine_from, np.zeros(21), T_OH, 0.0009, rounds=5, above_m=0.001)) == []  # shallow
    depths = iter([0.004, 0.002, 0.001])
    assert len(list(settle(refine_from, np.zeros(21), T_OH, 0.006, rounds=2, above_m=0.001))) == 2  # rounds


def test_settle_clears_what_one_refinement_leaves() -> None:
    # fingers curled deep into the cylinder and the palm 6 mm in: one refinement stalls at 6.3 mm
    # (12 iterations, its targets and wrist allowance fixed at its start); one more round clears it
    sdf = cylinder_sdf(0.024, shift_hand=np.array([0.0, -0.010, 0.0]))
    q0 = curl(1.0, 1.2, 0.6)

    def refine_from(q, T):
        return refine_grasp(HAND, q, T, PADS, sdf, optimise_wrist=True)

    first = refine_from(q0, T_OH)
    assert first.max_penetration_m > 0.004 and not first.converged
    out = list(settle(refine_from, first.q, first.T_object_hand, first.max_penetration_m, rounds=2, above_m=0.001))
    assert out, "no round was shallower"
    last = out[-1]
    assert last.max_penetration_m < 0.001
    assert skin_distance(last.q, sdf, last.T_object_hand).min() > -0.001
    assert np.abs(last.contact_distance_after).max() < 0.002  # the pads stay on the surface
    assert in_limits(last.q)
    assert np.linalg.norm(last.T_object_hand[:3, 3] - first.T_object_hand[:3, 3]) < 0.03


def test_distance_bounds_spare_queries_and_change_nothing() -> None:
    """With a closed object's distance grid, the start's look at the skin queries only the samples
    the grid cannot clear, and the refinement ends exactly where it ends without the grid."""
    import trimesh

    from graspmatch.export.distance_grid import distance_grid
    from graspmatch.objects import object_from_mesh

    T_cyl = make_T(T_OH[:3, :3], apply_T(T_OH, AXIS_POINT_HAND))  # the cylinder's axis is T's z
    obj = object_from_mesh(trimesh.creation.cylinder(radius=0.024, height=0.3, sections=64, transform=T_cyl))
    assert obj.watertight
    counted: list[int] = []

    def sdf(p: np.ndarray):
        counted.append(len(p))
        return obj.distance_arrays(p)

    q0 = curl(1.1, 1.3, 0.7)
    plain = refine_grasp(HAND, q0, T_OH, PADS, sdf, link_collision=True)
    n_plain = sum(counted)
    counted.clear()
    bounded = refine_grasp(
        HAND, q0, T_OH, PADS, sdf, link_collision=True, distance_bounds=distance_grid(obj).bounds
    )
    np.testing.assert_array_equal(bounded.q, plain.q)
    np.testing.assert_array_equal(bounded.T_object_hand, plain.T_object_hand)
    assert bounded.iterations == plain.iterations
    assert bounded.max_penetration_m == plain.max_penetration_m
    assert bounded.max_penetration_before_m == plain.max_penetration_before_m
    assert sum(counted) < n_plain
