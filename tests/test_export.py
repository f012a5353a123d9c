"""GLB export of a grasp: node names, geometry, frames and materials survive a round trip."""

from __future__ import annotations

import json
import struct

import numpy as np
import pytest
import trimesh

from graspmatch.errors import InputFileError
from graspmatch.export import read_glb_nodes, write_grasp_glb
from graspmatch.export.gltf import OBJECT_RGBA, SKIN_RGBA
from graspmatch.hand.geometry import posed_meshes
from graspmatch.hand.model import SEGMENT_NAMES, HandModel


def _pose() -> np.ndarray:
    """A rotated, translated hand pose (object frame, metres)."""
    a = np.deg2rad(35.0)
    T = np.eye(4)
    T[:3, :3] = trimesh.transformations.rotation_matrix(a, [0.3, 1.0, 0.2])[:3, :3]
    T[:3, 3] = [0.04, -0.11, 0.07]
    return T


def _q(hand: HandModel) -> np.ndarray:
    lo, hi = hand.joint_limits.T
    return np.clip(0.35 * (lo + hi) + 0.1, lo, hi)  # a bent, in-limits posture


def _gltf_json(path) -> dict:
    data = path.read_bytes()
    assert data[:4] == b"glTF"
    length = struct.unpack("<I", data[12:16])[0]
    return json.loads(data[20 : 20 + length])


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    hand = HandModel()
    q, T = _q(hand), _pose()
    box = trimesh.creation.box(extents=(0.06, 0.08, 0.20))
    contacts = np.array([[0.03, 0.0, 0.0], [-0.03, 0.01, 0.05]])
    path = tmp_path_factory.mktemp("glb") / "sub" / "grasp_01.glb"
    out = write_grasp_glb(
        path,
        box,
        hand,
        q,
        T,
        contacts,
        contact_names=["thumb_pad", "index_pad"],
        extras={"up": "+z"},
        hand_geometry="rigid",
    )
    return out, hand, q, T, box, contacts


def test_node_names(written):
    path, *_ = written
    assert path.is_file() and path.stat().st_size > 10_000
    nodes = read_glb_nodes(path)
    hand_nodes = sorted(n for n in nodes if n.startswith("hand"))
    assert "object" in nodes
    assert hand_nodes == sorted(f"hand_{s}" for s in SEGMENT_NAMES)
    assert {n for n in nodes if n.startswith("contact_")} == {
        "contact_thumb_pad",
        "contact_index_pad",
    }
    assert len(nodes) == 1 + len(SEGMENT_NAMES) + 2
    # glTF node names are stored verbatim in the file
    names = {n["name"] for n in _gltf_json(path)["nodes"]}
    assert {"object", "hand_palm", "hand_thumb_distal"} <= names


def test_geometry_round_trip(written):
    path, hand, q, T, box, contacts = written
    nodes = read_glb_nodes(path)
    obj = nodes["object"]
    assert len(obj.vertices) == len(box.vertices)
    np.testing.assert_allclose(obj.bounds, box.bounds, atol=1e-7)  # metres, object frame
    np.testing.assert_allclose(obj.extents, [0.06, 0.08, 0.20], atol=1e-7)
    expect = posed_meshes(hand, q, T)
    for name, mesh in expect.items():
        got = nodes[name]
        assert len(got.vertices) == len(mesh.vertices)
        assert len(got.faces) == len(mesh.faces)
        np.testing.assert_allclose(got.vertices, mesh.vertices, atol=1e-6)  # float32 in GLB
    for name, p in (("contact_thumb_pad", contacts[0]), ("contact_index_pad", contacts[1])):
        c = nodes[name]
        np.testing.assert_allclose(c.vertices.mean(axis=0), p, atol=1e-4)
        assert 0.007 < c.extents.max() < 0.0085  # 4 mm radius marker


def test_hand_sits_where_forward_kinematics_says(written):
    path, hand, q, T, *_ = written
    nodes = read_glb_nodes(path)
    kin = hand.forward(q)
    for i, seg in enumerate(hand.segments):
        if seg.name == "palm":
            continue
        # the segment's proximal joint centre (FK, moved into the object frame) is the centre of
        # the capsule's proximal sphere: its distance to the exported surface is that radius
        joint_object = T[:3, :3] @ kin.T_hand_segment[i][:3, 3] + T[:3, 3]
        mesh = nodes[f"hand_{seg.name}"]
        d = trimesh.proximity.signed_distance(mesh, joint_object[None])[0]
        assert d == pytest.approx(seg.radius[0], rel=0.06), seg.name
    # fingertip contact (FK contact position) lies on the exported distal segment's skin
    tip = hand.contact_positions(q)
    checked = 0
    for k, c in enumerate(hand.contact_points):
        if c.name in ("index_distal_pad", "thumb_distal_pad", "middle_distal_pad"):
            p = T[:3, :3] @ tip[k] + T[:3, 3]
            mesh = nodes[f"hand_{SEGMENT_NAMES[c.segment]}"]
            assert abs(trimesh.proximity.signed_distance(mesh, p[None])[0]) < 1.5e-3, c.name
            checked += 1
    assert checked == 3


def test_materials_and_extras(written):
    path, *_ = written
    js = _gltf_json(path)
    by_name = {m["name"]: m for m in js["materials"]}
    np.testing.assert_allclose(
        by_name["skin"]["pbrMetallicRoughness"]["baseColorFactor"][:3], SKIN_RGBA[:3], atol=0.01
    )
    np.testing.assert_allclose(
        by_name["object"]["pbrMetallicRoughness"]["baseColorFactor"][:3], OBJECT_RGBA[:3], atol=0.01
    )
    scene = trimesh.load(str(path), force="scene")
    assert scene.metadata.get("units") == "m"
    assert scene.metadata.get("up") == "+z"


def test_no_contacts_and_bad_input(tmp_path):
    hand = HandModel()
    path = write_grasp_glb(
        tmp_path / "g.glb", trimesh.creation.icosphere(), hand, np.zeros(21), np.eye(4), hand_geometry="rigid"
    )
    nodes = read_glb_nodes(path)
    assert not any(n.startswith("contact_") for n in nodes)
    with pytest.raises(ValueError, match="4, 4"):
        write_grasp_glb(
            tmp_path / "h.glb", trimesh.creation.icosphere(), hand, np.zeros(21), np.eye(3)
        )
    with pytest.raises(InputFileError, match=r"missing\.glb"):
        read_glb_nodes(tmp_path / "missing.glb")
    bad = tmp_path / "bad.glb"
    bad.write_bytes(b"not a glb at all")
    with pytest.raises(InputFileError, match=r"bad\.glb"):
        read_glb_nodes(bad)
