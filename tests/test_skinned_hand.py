"""The skinned hand, its skeleton, the GLB skin and animation, and the OpenXR joints (no real data)."""

from __future__ import annotations

import itertools
import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
import trimesh

from graspmatch.database.store import load_database
from graspmatch.export.animation import HandAnimation, keyframes, open_pose
from graspmatch.export.gltf import read_glb_nodes, write_grasp_glb
from graspmatch.export.openxr import DIGIT_CHAINS, XR_HAND_JOINTS, fk_tips, openxr_joints
from graspmatch.export.skinned import (
    JOINT_NODE_NAMES,
    joint_transforms,
    segment_joint,
    segment_sdfs,
    skinned_hand,
)
from graspmatch.hand.model import JOINT_NAMES, HandModel, HandParams

ROOT = Path(__file__).resolve().parents[1]
VALIDATOR = ROOT / "tools" / "gltf-validator"


def _record_poses() -> list[tuple[str, np.ndarray]]:
    db = load_database()
    return [(n, db.record(n).q) for n in db.names]


@pytest.fixture(scope="module", params=["right", "left"])
def hand(request) -> HandModel:
    return HandModel(HandParams(side=request.param))


def _skin_error_at_contacts(hand: HandModel, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distance [m] of each of the 38 contact points to the posed skin, and whether the point is
    exposed (not buried more than 1 mm inside another link of the rigid geometry)."""
    sk = skinned_hand(hand)
    V, _ = sk.posed(hand, q)
    mesh = trimesh.Trimesh(V, sk.faces, process=False)
    P = hand.contact_positions(q)
    _, dist, _ = trimesh.proximity.closest_point(mesh, P)
    right = HandModel(HandParams(hand.params.length_m, hand.params.breadth_m, "right"))
    d = segment_sdfs(right, right.forward(q).T_hand_segment, right.contact_positions(q))
    own = np.array([c.segment for c in hand.contact_points])
    d[np.arange(len(own)), own] = np.inf
    return dist, d.min(axis=1) > -1e-3


def test_skinned_mesh_is_one_watertight_hand(hand):
    sk = skinned_hand(hand)
    mesh = trimesh.Trimesh(sk.vertices, sk.faces, process=False)
    assert mesh.is_watertight
    assert len(mesh.split(only_watertight=False)) == 1
    assert 2.0e-4 < mesh.volume < 4.0e-4  # an adult hand: 250-400 ml
    assert 5_000 < len(sk.vertices) < 40_000
    # normals point out of the surface, weights are a partition of unity over at most 4 joints
    c = mesh.centroid
    assert np.mean(np.einsum("ij,ij->i", sk.normals, sk.vertices - c) > 0) > 0.7
    np.testing.assert_allclose(sk.weights.sum(axis=1), 1.0, atol=1e-9)
    assert sk.joints.shape[1] == 4 and sk.joints.max() < len(JOINT_NODE_NAMES)
    # every segment's joint carries some vertex rigidly (weight > 0.99)
    carried = set(sk.joints[sk.weights[:, 0] > 0.99, 0].tolist())
    assert set(segment_joint(hand).tolist()) <= carried


def test_skeleton_is_wrist_plus_21_joints_and_matches_forward_kinematics(hand):
    assert JOINT_NODE_NAMES[0] == "wrist" and sorted(JOINT_NODE_NAMES[1:]) == sorted(JOINT_NAMES)
    rng = np.random.default_rng(3)
    for _ in range(5):
        q = rng.uniform(*hand.joint_limits.T)
        W = joint_transforms(hand, q)
        np.testing.assert_allclose(W[segment_joint(hand)], hand.forward(q).T_hand_segment, atol=1e-12)
        assert np.allclose(np.linalg.det(W[:, :3, :3]), 1.0)  # proper rotations, left hand too


def test_skin_agrees_with_collision_geometry_at_contact_points(hand):
    poses = [("open", open_pose(hand)), ("zero", np.zeros(21)), *_record_poses()]
    rng = np.random.default_rng(0)
    lo, hi = hand.joint_limits.T
    poses += [(f"random{k}", rng.uniform(0.6 * lo, 0.6 * hi)) for k in range(4)]
    worst = 0.0
    for name, q in poses:
        dist, exposed = _skin_error_at_contacts(hand, q)
        assert exposed.sum() >= 34, name
        assert dist[exposed].max() <= 2e-3, (name, hand.contact_names[int(np.argmax(np.where(exposed, dist, 0)))])
        worst = max(worst, float(dist[exposed].max()))
    print(f"\nskin to contact points, {hand.params.side} hand, {len(poses)} poses: max {1000 * worst:.2f} mm")


def _grasp(hand: HandModel) -> tuple[np.ndarray, np.ndarray]:
    q = dict(_record_poses())["mug"]
    T = np.eye(4)
    T[:3, :3] = trimesh.transformations.rotation_matrix(0.6, [0.2, 0.3, 1.0])[:3, :3]
    T[:3, 3] = [0.02, -0.08, 0.05]
    return q, T


def _animation(hand: HandModel, q: np.ndarray, T: np.ndarray) -> HandAnimation:
    times, Ts, qs = keyframes(hand, q, T, T[:3, 1], 0.5)
    n = len(times)
    return HandAnimation(times, Ts, qs, 0.0, np.zeros(n), 0.1, T[:3, 1], 0.15, 0.5)


def test_keyframes_start_open_and_back_and_end_on_the_grasp(hand):
    q, T = _grasp(hand)
    times, Ts, qs = keyframes(hand, q, T, T[:3, 1], 0.5)
    assert len(times) == 37 and times[-1] == pytest.approx(1.2)
    np.testing.assert_allclose(np.diff(times), 1 / 30)
    np.testing.assert_allclose(qs[0], open_pose(hand))
    np.testing.assert_allclose(qs[-1], q)
    np.testing.assert_allclose(Ts[-1], T)
    # 15 cm back against the palm normal, same orientation throughout
    np.testing.assert_allclose(T[:3, 3] - Ts[0, :3, 3], 0.15 * T[:3, 1], atol=1e-12)
    np.testing.assert_allclose(Ts[:, :3, :3], np.repeat(T[None, :3, :3], 37, axis=0))
    # within the joint limits at every key; each digit reaches its final angles and stays there
    lo, hi = hand.joint_limits.T
    assert np.all(qs >= np.minimum(lo, q) - 1e-9) and np.all(qs <= np.maximum(hi, q) + 1e-9)
    for digit in ("index", "middle", "ring", "little", "thumb"):
        j = [i for i, n in enumerate(JOINT_NAMES) if n.startswith(digit)]
        done = np.nonzero(np.all(np.abs(qs[:, j] - q[j]) < 1e-12, axis=1))[0]
        assert done.size and np.all(np.diff(done) == 1) and done[-1] == 36, digit


def test_glb_skin_and_animation_round_trip(hand, tmp_path):
    q, T = _grasp(hand)
    box = trimesh.creation.box(extents=(0.06, 0.08, 0.2))
    path = write_grasp_glb(tmp_path / "g.glb", box, hand, q, T, np.zeros((1, 3)), animation=_animation(hand, q, T))
    nodes = read_glb_nodes(path)
    assert sorted(n for n in nodes if n.startswith("hand")) == ["hand"]
    V, _ = skinned_hand(hand).posed(hand, q, T)
    np.testing.assert_allclose(nodes["hand"].vertices, V, atol=2e-6)  # the static pose is the grasp
    from graspmatch.export.glb import read_glb

    doc, _ = read_glb(path)
    names = [n["name"] for n in doc["nodes"]]
    assert [names[j] for j in doc["skins"][0]["joints"]] == list(JOINT_NODE_NAMES)
    (anim,) = doc["animations"]
    assert anim["name"] == "reach_and_grasp" and len(anim["channels"]) == 23  # wrist T + 22 R
    assert {s["interpolation"] for s in anim["samplers"]} == {"LINEAR"}
    t_acc = doc["accessors"][anim["samplers"][0]["input"]]
    assert t_acc["count"] == 37 and t_acc["max"][0] == pytest.approx(1.2)


def _validate(paths: list[Path]) -> list[dict]:
    if shutil.which("node") is None:
        pytest.skip("node is not installed: the Khronos glTF validator (npm gltf-validator) needs Node.js")
    if not (VALIDATOR / "node_modules" / "gltf-validator").is_dir():
        subprocess.run(
            ["npm", "ci", "--prefix", str(VALIDATOR), "--no-audit", "--no-fund"], check=True, capture_output=True
        )
    out = subprocess.run(
        ["node", str(VALIDATOR / "validate.mjs"), *map(str, paths)], check=True, capture_output=True, text=True
    )
    return json.loads(out.stdout)


def assert_valid_gltf(paths: list[Path]) -> None:
    """0 errors and 0 warnings from the Khronos validator (any warning about skins or animations
    would be one)."""
    for rep in _validate(paths):
        msgs = [f"{m['severity']} {m['code']} {m.get('pointer')}: {m['message']}" for m in rep["issues"]["messages"]]
        assert rep["issues"]["numErrors"] == 0, (rep["uri"], msgs)
        assert rep["issues"]["numWarnings"] == 0, (rep["uri"], msgs)


def test_glb_passes_the_khronos_validator(hand, tmp_path):
    q, T = _grasp(hand)
    box = trimesh.creation.box(extents=(0.06, 0.08, 0.2))
    anim = _animation(hand, q, T)
    paths = [
        write_grasp_glb(tmp_path / "skinned.glb", box, hand, q, T, np.zeros((2, 3)), animation=anim),
        write_grasp_glb(tmp_path / "rigid.glb", box, hand, q, T, hand_geometry="rigid", animation=anim),
        write_grasp_glb(tmp_path / "static.glb", box, hand, q, T),
    ]
    assert_valid_gltf(paths)


def test_openxr_joints_follow_the_specification(hand):
    q, T = _grasp(hand)
    xr = openxr_joints(hand, q, T)
    joints = xr["joints"]
    assert len(joints) == 26 and [j["name"] for j in joints] == list(XR_HAND_JOINTS)
    assert joints[0]["name"] == "XR_HAND_JOINT_PALM_EXT" and joints[25]["name"] == "XR_HAND_JOINT_LITTLE_TIP_EXT"
    assert xr["hand"] == ("XR_HAND_LEFT_EXT" if hand.params.side == "left" else "XR_HAND_RIGHT_EXT")
    for frame in ("object", "wrist"):
        quats = np.array([j[frame]["orientation"] for j in joints])
        np.testing.assert_allclose(np.linalg.norm(quats, axis=1), 1.0, atol=1e-9)
    assert all(0.003 < j["radius_m"] < 0.03 for j in joints)
    # tips are our forward-kinematics fingertips (object frame)
    tips = fk_tips(hand, q)
    for digit, chain in DIGIT_CHAINS.items():
        p = np.array(joints[chain[-1]]["object"]["position"])
        assert np.linalg.norm(p - (T[:3, :3] @ tips[digit] + T[:3, 3])) < 1e-3
    # axes: +Z runs back along the bone (from the next joint toward this one), +Y is dorsal
    from scipy.spatial.transform import Rotation

    P = np.array([j["object"]["position"] for j in joints])
    R = Rotation.from_quat([j["object"]["orientation"] for j in joints]).as_matrix()
    for chain in DIGIT_CHAINS.values():
        for a, b in itertools.pairwise(chain):
            bone = (P[a] - P[b]) / np.linalg.norm(P[a] - P[b])
            assert bone @ R[a][:, 2] > 0.999, XR_HAND_JOINTS[a]
    palm_dorsal = -(T[:3, :3] @ np.array([0.0, 1.0, 0.0]))
    assert R[0][:, 1] @ palm_dorsal > 0.999 and R[1][:, 1] @ palm_dorsal > 0.999
    # the wrist-relative pose of the wrist is the identity
    np.testing.assert_allclose(joints[1]["wrist"]["position"], 0.0, atol=1e-12)
    np.testing.assert_allclose(np.abs(joints[1]["wrist"]["orientation"]), [0, 0, 0, 1], atol=1e-9)


def test_openxr_bone_lengths_do_not_depend_on_the_grasp(hand):
    def lengths(q, T):
        P = np.array([j["object"]["position"] for j in openxr_joints(hand, q, T)["joints"]])
        return np.concatenate([np.linalg.norm(np.diff(P[list(c)], axis=0), axis=1) for c in DIGIT_CHAINS.values()])

    ref = None
    for _name, q in _record_poses():
        _, T = _grasp(hand)
        L = lengths(q, T)
        ref = L if ref is None else ref
        np.testing.assert_allclose(L, ref, atol=1e-9)
    big = HandModel(HandParams(0.2, 0.09, hand.params.side))
    P = np.array([j["object"]["position"] for j in openxr_joints(big, np.zeros(21), np.eye(4))["joints"]])
    L_big = np.concatenate([np.linalg.norm(np.diff(P[list(c)], axis=0), axis=1) for c in DIGIT_CHAINS.values()])
    assert np.all(L_big > ref)  # a larger hand has longer bones


def test_export_openxr_command(tmp_path):
    from graspmatch.commands import export_openxr
    from helpers import invoke

    hand = HandModel()
    q, T = _grasp(hand)
    grasps = {
        "format": "graspmatch.grasps",
        "grasps": [
            {
                "rank": r,
                "pose": "mug",
                "T_object_hand": T.tolist(),
                "joint_angles": hand.angles_to_dict(q),
                "hand": {"length_m": 0.185, "breadth_m": 0.085, "side": "right"},
            }
            for r in (1, 2)
        ],
    }
    path = tmp_path / "grasps.json"
    path.write_text(json.dumps(grasps))
    code, res = invoke([export_openxr], "export-openxr", path, "--out", tmp_path / "xr")
    assert code == 0, res.output
    files = sorted((tmp_path / "xr").glob("grasp_*.openxr.json"))
    assert [f.name for f in files] == ["grasp_01.openxr.json", "grasp_02.openxr.json"]
    doc = json.loads(files[0].read_text())
    assert doc["extension"] == "XR_EXT_hand_tracking" and len(doc["joints"]) == 26
    assert doc["joints"] == openxr_joints(hand, q, T)["joints"]
    bad = tmp_path / "bad.json"
    bad.write_text('{"grasps": [{"joint_angles": {}}]}')
    code, res = invoke([export_openxr], "export-openxr", bad)
    assert code == 2 and "bad.json" in str(res.exception) and "T_object_hand" in str(res.exception)
