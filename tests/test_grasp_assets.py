"""What synthesize writes for animators and VR, on a real scan: every GLB valid (Khronos
validator), Blender imports it with one 22-joint armature, one skinned hand and the
reach_and_grasp action; the animation stays out of the object and starts far from it; the OpenXR
joints of every grasp are consistent.

Blender runs from PyPI ``bpy`` in its own virtual environment (bpy pins numpy < 2): point
``GRASPMATCH_BPY_PYTHON`` at its python, or create ``.venv-bpy`` in the repository root with
``python -m venv .venv-bpy && .venv-bpy/bin/pip install -r tools/blender/requirements.txt``.
"""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest
import trimesh

from graspmatch.export.animation import MAX_PENETRATION_M, MIN_START_CLEARANCE_M, reach_and_grasp
from graspmatch.export.openxr import DIGIT_CHAINS, fk_tips
from graspmatch.export.skinned import JOINT_NODE_NAMES, segment_sdfs
from graspmatch.hand.model import HandModel, HandParams
from helpers import DATA
from test_skinned_hand import assert_valid_gltf

ROOT = Path(__file__).resolve().parents[1]
SCAN = DATA / "ycb" / "006_mustard_bottle.ply"


def _bpy_python() -> Path | None:
    env = os.environ.get("GRASPMATCH_BPY_PYTHON")
    for cand in ([Path(env)] if env else []) + [ROOT / ".venv-bpy" / "bin" / "python"]:
        if cand.is_file():
            return cand
    return None


@pytest.fixture(scope="module")
def scan_out(tmp_path_factory):
    if not SCAN.is_file():
        pytest.skip(f"real data absent: {SCAN}")
    from graspmatch.pipeline import synthesize, write_outputs

    res = synthesize(str(SCAN), units="m", poses=2, top=2, seed=0)
    out = tmp_path_factory.mktemp("scan")
    write_outputs(res, out, animation=True)
    return out, json.loads((out / "grasps.json").read_text()), res


def _hand(g: dict) -> HandModel:
    h = g["hand"]
    return HandModel(HandParams(h["length_m"], h["breadth_m"], h["side"]))


def test_every_glb_passes_the_khronos_validator(scan_out):
    out, data, _ = scan_out
    assert data["grasps"]
    assert_valid_gltf([out / g["glb"] for g in data["grasps"]])


def test_animation_clears_the_object_and_starts_far_from_it(scan_out):
    _, data, res = scan_out
    from graspmatch.export.skinned import skinned_hand
    from graspmatch.objects import object_from_mesh

    obj = object_from_mesh(res.mesh)
    rng = np.random.default_rng(0)
    for g in data["grasps"]:
        a = g["animation"]
        assert a["name"] == "reach_and_grasp" and a["frames"] == 37 and a["duration_s"] == pytest.approx(1.2)
        assert a["start_clearance_m"] >= MIN_START_CLEARANCE_M
        assert a["approach_m"] >= 0.15
        hand = _hand(g)
        q, T = hand.angles_from_dict(g["joint_angles"]), np.asarray(g["T_object_hand"])
        anim = reach_and_grasp(hand, q, T, obj)  # deterministic: the same plan as written
        assert json.loads(json.dumps(anim.summary())) == a
        pen = anim.penetration_per_frame_m
        # independent check at every skin vertex, exact signed distance: the first, the worst and
        # the last key and two others
        sk = skinned_hand(hand)
        keys = {0, int(np.argmax(pen)), len(pen) - 1, *rng.choice(len(pen), 2, replace=False).tolist()}
        for k in sorted(keys):
            V, _ = sk.posed(hand, anim.q[k], anim.T_object_hand[k])
            d = obj.signed_distance(V).distance
            assert pen[k] == pytest.approx(max(0.0, -float(d.min())), abs=1e-9), k
            if k == 0:
                assert float(d.min()) >= a["start_clearance_m"] - 1e-9  # a lower bound of the true clearance
        # the figures are honest: over 2 mm is said, per grasp; the motion adds little to the
        # grasp's own penetration
        assert a["max_penetration_m"] == pytest.approx(pen.max()) and a["final_penetration_m"] == pytest.approx(pen[-1])
        assert a["within_bound"] == (pen.max() <= MAX_PENETRATION_M) and ("note" in a) == (not a["within_bound"])
        assert pen.max() <= max(MAX_PENETRATION_M, pen[-1]) + 0.5e-3, (g["rank"], pen.round(4).tolist())
        print(
            f"\ngrasp {g['rank']}: animation max penetration {1000 * pen.max():.2f} mm "
            f"(final pose {1000 * pen[-1]:.2f} mm), start {100 * a['start_clearance_m']:.1f} cm from the object"
        )


def test_openxr_joints_of_every_grasp(scan_out):
    _, data, _ = scan_out
    lengths = []
    for g in data["grasps"]:
        xr = g["openxr"]
        assert len(xr["joints"]) == 26
        q = np.array([j["object"]["orientation"] for j in xr["joints"]])
        np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-9)
        P = np.array([j["object"]["position"] for j in xr["joints"]])
        hand = _hand(g)
        T = np.asarray(g["T_object_hand"])
        tips = fk_tips(hand, hand.angles_from_dict(g["joint_angles"]))
        for digit, chain in DIGIT_CHAINS.items():
            assert np.linalg.norm(P[chain[-1]] - (T[:3, :3] @ tips[digit] + T[:3, 3])) < 1e-3
        lengths.append(
            np.concatenate([np.linalg.norm(np.diff(P[list(c)], axis=0), axis=1) for c in DIGIT_CHAINS.values()])
        )
    for L in lengths[1:]:
        np.testing.assert_allclose(L, lengths[0], atol=1e-6)


def test_blender_imports_each_glb(scan_out, tmp_path):
    py = _bpy_python()
    if py is None:
        pytest.skip("no Python with bpy: set GRASPMATCH_BPY_PYTHON or create .venv-bpy (see this module's docstring)")
    out, data, _ = scan_out
    script = ROOT / "tools" / "blender" / "check_glb.py"
    for g in data["grasps"]:
        npz = tmp_path / f"{g['rank']}.npz"
        subprocess.run([str(py), str(script), str(out / g["glb"]), str(npz)], check=True, capture_output=True)
        r = np.load(npz)
        assert int(r["armatures"]) == 1
        assert sorted(r["bones"].tolist()) == sorted(JOINT_NODE_NAMES)
        assert r["skinned"].tolist() == ["hand"]
        assert "reach_and_grasp" in r["actions"].tolist()
        assert float(r["action_seconds"][list(r["actions"]).index("reach_and_grasp")]) >= 1.0
        # at the last frame Blender's skinned mesh lies on the rigid final pose's contact points
        hand = _hand(g)
        q, T = hand.angles_from_dict(g["joint_angles"]), np.asarray(g["T_object_hand"])
        mesh = trimesh.Trimesh(r["last_vertices"], r["faces"], process=False)
        P = hand.contact_positions(q) @ T[:3, :3].T + T[:3, 3]
        _, dist, _ = trimesh.proximity.closest_point(mesh, P)
        right = HandModel(HandParams(hand.params.length_m, hand.params.breadth_m, "right"))
        d = segment_sdfs(right, right.forward(q).T_hand_segment, right.contact_positions(q))
        own = np.array([c.segment for c in hand.contact_points])
        d[np.arange(38), own] = np.inf
        exposed = d.min(axis=1) > -1e-3  # not buried inside another link of the rigid hand
        assert exposed.sum() >= 30  # a few lie inside a neighbouring link in a tightly closed grasp
        assert dist[exposed].max() <= 2e-3, hand.contact_names[int(np.argmax(np.where(exposed, dist, 0)))]
        worst = 1000 * dist[exposed].max()
        n = int(exposed.sum())
        print(f"\nBlender, grasp {g['rank']}: contact points to skinned mesh max {worst:.2f} mm ({n}/38 exposed)")
