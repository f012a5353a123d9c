"""The reach-and-grasp animation stays within 2 mm of the object at every key (issue 16), on the
built-in spray bottle (no real data needed): two of its grasps on which the plain plan (every
digit's default pre-shape, straight in along the palm normal) goes about 1 cm deep, and every
grasp that ``synthesize`` writes."""

from __future__ import annotations

import json

import numpy as np
import pytest

from graspmatch.export.animation import (
    MAX_PENETRATION_M,
    MIN_START_CLEARANCE_M,
    _Checker,
    keyframes,
    open_pose,
    reach_and_grasp,
)
from graspmatch.export.skinned import skinned_hand
from graspmatch.hand.model import HandModel, HandParams
from helpers import DATA

# Two ranked grasps of the built-in spray bottle (synthesize(None, seed=0), ranks 6 and 9): the
# fingers nearly straight against the bottle, the thumb in opposition.  The plain plan's relaxed
# pre-shape curls the fingers more than the grasp does, into the bottle, and its thumb (kept in
# opposition) sweeps through it on the way in.
HAND = HandParams(0.185, 0.085, "right")
GRASPS = {
    "rank6": (
        [0.007652046021142215, 0.003796000539712111, 0.0, 0.02221106529710998, -0.00735148403606665,
         0.0029956863161162174, 0.0, 0.026400377060081102, 0.009081477202349518, -0.0026555207790214105, 0.0,
         -0.006520164547915687, 0.05475365656718491, 0.006993638976558995, 0.0, 0.0008193003948004946,
         0.8461680334043431, -0.7878064851515255, 0.8476279968256761, 0.08649986841552876, 0.6459558107640151],
        [[0.057440534931640995, 0.005480882504109883, -0.9983338844663863, -0.018236367233617608],
         [-0.052184095674654575, -0.9986014358655967, -0.008484836226327671, 0.04068510100883412],
         [-0.9969841548918348, 0.052584524473891225, -0.05707418576264838, 0.19559286384368907],
         [0.0, 0.0, 0.0, 1.0]],
    ),
    "rank9": (
        [0.002942609912873456, 0.0007224434491068608, 0.0, -0.011725706578251338, -0.016223580902149547,
         0.017074550445844817, 0.0, -0.007309795631518811, -0.008606608372709717, -0.014143619439460893, 0.0,
         0.03689635841420609, 0.03584323162646444, -0.010241852505891647, 0.0, 0.04832359242511748,
         0.8726646259971648, -0.5054744016765187, 0.5443181103679826, 0.019406638216988688, 0.8539135609037148],
        [[0.0674746316779313, 0.007279484161505664, -0.9976944337773322, -0.02146031546103018],
         [-0.059759916949846496, -0.9981485412633575, -0.011324394022601943, 0.04096608206145491],
         [-0.995929679448341, 0.06038624581950834, -0.0669146838126805, 0.19717761485116259],
         [0.0, 0.0, 0.0, 1.0]],
    ),
}  # fmt: skip


@pytest.fixture(scope="module")
def spray():
    from graspmatch.pipeline import resolve_object

    return resolve_object(None)


def _brute_penetration(hand: HandModel, obj, T: np.ndarray, q: np.ndarray) -> float:
    """Deepest point of the posed skin inside the object, every vertex, exact signed distance."""
    V, _ = skinned_hand(hand).posed(hand, q, T)
    return max(0.0, -float(obj.signed_distance(V).distance.min()))


@pytest.mark.parametrize("name", sorted(GRASPS))
def test_planner_keeps_the_failing_spray_grasps_out_of_the_bottle(spray, name):
    hand = HandModel(HAND)
    q, T = (np.asarray(x, dtype=float) for x in GRASPS[name])
    # the plain plan goes deep: the failure this planner fixes
    _times, Ts, qs = keyframes(hand, q, T, T[:3, 1], 0.4, 0.15)
    plain = _Checker(hand, spray).penetration(Ts, qs)
    k = int(np.argmax(plain))
    assert _brute_penetration(hand, spray, Ts[k], qs[k]) == pytest.approx(plain[k], abs=1e-9)
    assert plain[k] > 3 * MAX_PENETRATION_M
    anim = reach_and_grasp(hand, q, T, spray)
    pen = anim.penetration_per_frame_m
    assert len(pen) == 37 and anim.max_penetration_m == pytest.approx(pen.max())
    assert anim.max_penetration_m <= MAX_PENETRATION_M, pen.round(5).tolist()
    assert anim.summary()["within_bound"] and "note" not in anim.summary()
    # independent check at every skin vertex: the new plan's worst key and where the plain one
    # went deepest
    for key in sorted({int(np.argmax(pen)), k}):
        got = _brute_penetration(hand, spray, anim.T_object_hand[key], anim.q[key])
        assert got == pytest.approx(pen[key], abs=1e-9), key
    # it is still the animation: open relaxed hand far away, ending on the grasp
    np.testing.assert_allclose(anim.q[0], open_pose(hand))
    np.testing.assert_allclose(anim.q[-1], q)
    np.testing.assert_allclose(anim.T_object_hand[-1], T)
    assert anim.start_clearance_m >= MIN_START_CLEARANCE_M and anim.approach_m >= 0.15


def test_every_grasp_synthesize_writes_stays_within_2mm_of_the_spray_bottle(tmp_path):
    from graspmatch.objects import object_from_mesh
    from graspmatch.pipeline import synthesize, write_outputs

    res = synthesize(None, seed=0)
    assert len(res.grasps) >= 2
    write_outputs(res, tmp_path, animation=True)
    data = json.loads((tmp_path / "grasps.json").read_text())
    obj = object_from_mesh(res.mesh)
    for g in data["grasps"]:
        a = g["animation"]
        assert a["start_clearance_m"] >= MIN_START_CLEARANCE_M
        if a["final_penetration_m"] > MAX_PENETRATION_M:  # the grasp itself: not the motion's doing
            assert not a["within_bound"] and "final grasp pose itself" in a["note"]
            assert a["max_penetration_m"] <= a["final_penetration_m"] + 0.25e-3
            continue
        assert a["within_bound"] and "note" not in a, (g["rank"], a)
        assert a["max_penetration_m"] <= MAX_PENETRATION_M
    # the worst grasp's worst key, checked at every skin vertex
    worst = max(data["grasps"], key=lambda g: g["animation"]["max_penetration_m"])
    hand = HandModel(HandParams(worst["hand"]["length_m"], worst["hand"]["breadth_m"], worst["hand"]["side"]))
    q, T = hand.angles_from_dict(worst["joint_angles"]), np.asarray(worst["T_object_hand"])
    anim = reach_and_grasp(hand, q, T, obj)
    k = worst["animation"]["max_penetration_frame"]
    assert _brute_penetration(hand, obj, anim.T_object_hand[k], anim.q[k]) == pytest.approx(
        worst["animation"]["max_penetration_m"], abs=1e-9
    )


@pytest.mark.parametrize("name", sorted(GRASPS))
def test_extraction_path_alone_brings_the_hand_onto_the_failing_spray_grasps(spray, name, monkeypatch):
    """With no planning budget the planner tries only the extraction path (back out of the grasp
    along the object's retreat direction, played in reverse): on these grasps, where the plain plan
    goes 1 cm deep, it must stay within 2 mm at every key by itself, and say so honestly."""
    import graspmatch.export.animation as animation

    hand = HandModel(HAND)
    q, T = (np.asarray(x, dtype=float) for x in GRASPS[name])
    monkeypatch.setattr(animation, "PLAN_BUDGET_CHECKS", 0)
    anim = reach_and_grasp(hand, q, T, spray)
    s = anim.summary()
    assert anim.extracted and anim.paths_tried == 1 and anim.budget_exhausted
    assert s["extraction_path"] and s["paths_tried"] == 1 and s["planning_budget_exhausted"]
    pen = anim.penetration_per_frame_m
    assert len(pen) == 37 and anim.max_penetration_m <= MAX_PENETRATION_M, pen.round(5).tolist()
    assert s["within_bound"] == (anim.max_penetration_m <= MAX_PENETRATION_M)
    # the checker's figures are the skin's, vertex by vertex, where the clip is deepest and in the
    # middle of the reversed extraction
    n0 = 36 - animation.EXTRACT_KEYS
    for key in sorted({int(np.argmax(pen)), n0 + animation.EXTRACT_KEYS // 2}):
        got = _brute_penetration(hand, spray, anim.T_object_hand[key], anim.q[key])
        assert got == pytest.approx(pen[key], abs=1e-9), key
    # the clip: open relaxed hand >= 10 cm away, ending exactly on the grasp; the reversed
    # extraction moves the wrist by at most one step per key and ends farther out than it starts
    np.testing.assert_allclose(anim.q[0], open_pose(hand))
    np.testing.assert_array_equal(anim.q[-1], q)
    np.testing.assert_array_equal(anim.T_object_hand[-1], T)
    assert anim.start_clearance_m >= MIN_START_CLEARANCE_M
    steps = np.linalg.norm(np.diff(anim.T_object_hand[n0:, :3, 3], axis=0), axis=1)
    assert steps.max() <= animation.EXTRACT_STEP_M + 1e-12
    assert np.linalg.norm(anim.T_object_hand[n0, :3, 3] - T[:3, 3]) > 2 * animation.EXTRACT_STEP_M
    # the wrist keeps its final orientation along the way
    np.testing.assert_allclose(anim.T_object_hand[:, :3, :3], np.repeat(T[None, :3, :3], 37, axis=0), atol=1e-12)


# Two ranked grasps of real scans (synthesize(..., seed=0), 2026-12-22) that the planner used to
# take more than 2 mm into the object: the Stanford bunny's rank 1 (the hand round its head,
# wedged: no move along the retreat direction or out of the palm stays clear, it leaves
# sideways) and the YCB skillet lid's rank 2 (the fingers over the rim: every straight way in
# to the extraction path's far end that is not from above passes the rim).
REAL_GRASPS = {
    "grab_objects/stanfordbunny.stl": (
        [0.7272182757660894, -0.3482446271807689, 1.6638613982404395, -0.07937678530593859, 1.1337517289582415,
         0.14906583673985596, 0.5252616606535192, 0.3875112045862248, 0.8959418595812341, -0.1414003817635854,
         0.6482169423936164, 0.41317731010447795, 0.8671218936295828, -0.22296807690059936, 0.29994916994188553,
         0.5018450584762919, 0.8726249883679251, -0.8726646194351683, -0.09894251513414533, -0.15116784708706554,
         1.079715357085483],
        [[0.431244296038099, 0.14557432422479333, 0.8904136528945972, -0.000636566883606123],
         [-0.9003685890817822, 0.005987007867517875, 0.43508684136810605, 0.05056521192131805],
         [0.058006559366035944, -0.9893292029770925, 0.13365241190201324, 0.02747191606416579],
         [0.0, 0.0, 0.0, 1.0]],
    ),
    "ycb/028_skillet_lid.ply": (
        [1.140285422585, 0.0, 1.144313964844, 0.832228338068, 1.257733556368791, -0.16105435634176407,
         1.6933967018793568, 1.0295046938085177, 1.0481729416666312, 0.0584765930991429, 1.5456155628643733,
         1.3962634015954636, 0.65326060213155, 0.15621015889240272, 0.8478864055346305, 1.2156290391558038,
         -0.3010375368548023, 0.5781967297537215, 0.9599310885968813, 0.2617993877991494, 1.3962634015954636],
        [[0.33357916488383743, -0.21006355721457462, -0.9190202623913529, -0.025433377439558265],
         [-0.38409565898365006, -0.920559418208603, 0.07099917110341375, 0.08031476471440549],
         [-0.8609270965101709, 0.3293078490983742, -0.387763942388759, 0.11181188344320629],
         [0.0, 0.0, 0.0, 1.0]],
    ),
}  # fmt: skip


@pytest.mark.skipif(not DATA.is_dir(), reason=f"shared real data absent ({DATA})")
@pytest.mark.parametrize("mesh", sorted(REAL_GRASPS))
def test_extraction_leaves_wedged_and_rim_grasps_within_the_bound(mesh, monkeypatch):
    import graspmatch.export.animation as animation
    from graspmatch.pipeline import resolve_object

    monkeypatch.setattr(animation, "PLAN_BUDGET_CHECKS", 0)  # the extraction path alone

    obj = resolve_object(DATA / mesh, units="m")
    hand = HandModel(HAND)
    q, T = (np.asarray(x, dtype=float) for x in REAL_GRASPS[mesh])
    anim = reach_and_grasp(hand, q, T, obj)
    pen = anim.penetration_per_frame_m
    assert anim.extracted and anim.paths_tried == 1 and len(pen) == 37
    assert anim.max_penetration_m <= MAX_PENETRATION_M, pen.round(5).tolist()
    assert anim.start_clearance_m >= MIN_START_CLEARANCE_M
    np.testing.assert_array_equal(anim.q[-1], q)
    np.testing.assert_array_equal(anim.T_object_hand[-1], T)
    k = int(np.argmax(pen))  # the checker's figure is the skin's, vertex by vertex
    assert _brute_penetration(hand, obj, anim.T_object_hand[k], anim.q[k]) == pytest.approx(pen[k], abs=1e-9)
