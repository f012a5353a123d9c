"""One grasp as a binary glTF (GLB) file: the object, the posed hand and its animation.

Conventions of the file
-----------------------
* Coordinates are the **object frame, in metres**, exactly as the grasp's ``T_object_hand``
  uses them.  glTF declares +y up; we do not rotate the object to meet that, so a viewer may
  need to turn the scene so the object's own up axis (stored in the scene extras as ``up`` when
  given) points up.
* Nodes:

  - ``object``: the object mesh, a neutral grey-blue PBR material;
  - the hand's skeleton: ``wrist`` (its transform is ``T_object_hand``) and under it one joint
    per degree of freedom, named as the joint angles (``index_mcp_abd`` -> ``index_mcp_flex``
    -> ``index_pip_flex`` -> ``index_dip_flex``, ..., ``thumb_ip_flex``;
    :data:`graspmatch.export.skinned.JOINT_NODE_NAMES`).  Each joint turns about one local axis;
    the static transforms are the final grasp;
  - the hand's geometry, skin-coloured PBR material, either (``hand_geometry="skinned"``, the
    default) ``hand``: one smooth watertight mesh bound by the glTF skin ``hand_skin`` to the 22
    joints (:mod:`graspmatch.export.skinned`), or (``"rigid"``) ``hand_<segment>``: one closed
    mesh per segment (``hand_palm``, ``hand_index_proximal``, ...), each a child of the joint
    that carries it;
  - ``contact_<name>``: optional small red spheres at the contact points (these names do *not*
    start with ``hand``, and the joints' do not either, so ``hand*`` nodes are exactly the
    hand's geometry).

* Animation ``reach_and_grasp`` (unless omitted): linear samplers on the wrist's translation and
  rotation and each joint's rotation, 30 keys per second, ending on the static pose
  (:mod:`graspmatch.export.animation`).
* Scene extras: ``{"units": "m", "frame": "object", ...}`` plus anything passed as ``extras``.
"""

from __future__ import annotations

import weakref
from collections.abc import Mapping, Sequence
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING, Literal, cast

import numpy as np
import trimesh

from graspmatch.errors import InputFileError
from graspmatch.hand.model import SEGMENT_NAMES, FloatArray, HandModel, HandParams

if TYPE_CHECKING:
    from graspmatch.export.animation import HandAnimation
    from graspmatch.export.glb import MeshData

#: Base colours (linear RGBA 0-1) of the materials.
SKIN_RGBA = (0.87, 0.66, 0.53, 1.0)
OBJECT_RGBA = (0.60, 0.65, 0.72, 1.0)
CONTACT_RGBA = (0.90, 0.05, 0.05, 1.0)

#: Radius of a contact marker sphere [m] (4 mm: visible at hand scale, smaller than a finger pad).
CONTACT_MARKER_RADIUS_M = 0.004

HandGeometry = Literal["skinned", "rigid"]
HAND_GEOMETRIES: tuple[str, ...] = ("skinned", "rigid")


def _quat(R: np.ndarray) -> np.ndarray:
    """Unit quaternions (x, y, z, w) of rotations (..., 3, 3), w >= 0."""
    from scipy.spatial.transform import Rotation

    shape = R.shape[:-2]
    q = Rotation.from_matrix(R.reshape(-1, 3, 3)).as_quat()
    q *= np.where(q[:, 3:4] < 0, -1.0, 1.0)
    return q.reshape(*shape, 4)


def _continuous(q: np.ndarray) -> np.ndarray:
    """Flip signs along axis 0 so neighbouring quaternions are in the same hemisphere."""
    q = q.copy()
    for i in range(1, len(q)):
        flip = np.einsum("...k,...k->...", q[i], q[i - 1]) < 0
        q[i, flip] *= -1.0
    return q


# Packed once, written into every grasp's file: the object (while the mesh is unchanged), the
# skinned hand and the rigid parts per hand size and side, the contact marker.
_OBJECT_DATA: weakref.WeakKeyDictionary[trimesh.Trimesh, tuple[int, MeshData]] = weakref.WeakKeyDictionary()


def _object_data(mesh: trimesh.Trimesh) -> MeshData:
    from graspmatch.export.glb import mesh_data

    key = hash(mesh)  # trimesh's hash of the mesh data, recomputed when it changes
    got = _OBJECT_DATA.get(mesh)
    if got is None or got[0] != key:
        md = mesh_data(
            np.asarray(mesh.vertices),
            np.asarray(mesh.faces),
            normals=np.asarray(mesh.vertex_normals, dtype=np.float64),
        )
        got = (key, md)
        _OBJECT_DATA[mesh] = got
    return got[1]


@lru_cache(maxsize=8)
def _skin_data(length: float, breadth: float, side: str) -> MeshData:
    from graspmatch.export.glb import mesh_data
    from graspmatch.export.skinned import skinned_hand

    sk = skinned_hand(HandModel(HandParams(length, breadth, side)))  # type: ignore[arg-type]
    return mesh_data(sk.vertices, sk.faces, normals=sk.normals, joints=sk.joints, weights=sk.weights)


@lru_cache(maxsize=8)
def _rigid_data(length: float, breadth: float, side: str) -> tuple[MeshData, ...]:
    from graspmatch.export.glb import mesh_data
    from graspmatch.hand.geometry import local_meshes

    hand = HandModel(HandParams(length, breadth, side))  # type: ignore[arg-type]
    S = hand.mirror
    out = []
    for mesh in local_meshes(hand):
        F = np.asarray(mesh.faces)
        if side == "left":
            F = F[:, ::-1]
        out.append(mesh_data(np.asarray(mesh.vertices) @ S.T, F, normals=np.asarray(mesh.vertex_normals) @ S.T))
    return tuple(out)


@lru_cache(maxsize=1)
def _ball_data() -> MeshData:
    from graspmatch.export.glb import mesh_data

    ball = trimesh.creation.icosphere(subdivisions=2, radius=CONTACT_MARKER_RADIUS_M)
    return mesh_data(np.asarray(ball.vertices), np.asarray(ball.faces), normals=np.asarray(ball.vertex_normals))


def write_grasp_glb(
    path: str | Path,
    object_mesh: trimesh.Trimesh,
    hand: HandModel,
    q: FloatArray,
    T_object_hand: FloatArray,
    contact_points_object: FloatArray | None = None,
    *,
    contact_names: Sequence[str] | None = None,
    extras: Mapping[str, object] | None = None,
    hand_geometry: HandGeometry = "skinned",
    animation: HandAnimation | None = None,
) -> Path:
    """Write one grasp as a GLB file.

    Args:
        path: output file (``.glb``); parent folders are created.
        object_mesh: the object, in its own frame [m].
        hand: the hand model.
        q: (21,) joint angles [rad].
        T_object_hand: (4, 4) pose of the hand frame in the object frame [m].
        contact_points_object: optional (m, 3) contact positions in the object frame [m], drawn as
            4 mm red spheres named ``contact_<name>``.
        contact_names: optional m names for the contact nodes (default ``00``, ``01``, ...).
        extras: JSON-serialisable values stored in the scene extras (e.g. ``{"up": "+z"}``).
        hand_geometry: ``"skinned"`` (one smooth skinned mesh) or ``"rigid"`` (16 segment meshes).
        animation: a :class:`~graspmatch.export.animation.HandAnimation` stored as the animation
            ``reach_and_grasp`` (its last key must be this grasp); None: no animation.

    Returns:
        The path written.
    """
    from graspmatch.export.glb import GLBWriter
    from graspmatch.export.skinned import JOINT_NODE_NAMES, local_joint_transforms, segment_joint, skinned_hand

    path = Path(path)
    T = np.asarray(T_object_hand, dtype=np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise ValueError(f"T_object_hand must be a finite (4, 4) matrix, got shape {T.shape}")
    if hand_geometry not in HAND_GEOMETRIES:
        raise ValueError(f"hand_geometry must be one of {', '.join(HAND_GEOMETRIES)}, not {hand_geometry!r}")
    q = np.asarray(q, dtype=np.float64)
    g = GLBWriter()
    obj_mat = g.material("object", OBJECT_RGBA, 0.6)
    skin_mat = g.material("skin", SKIN_RGBA, 0.75)
    om = g.mesh("object", _object_data(object_mesh), material=obj_mat)
    g.node("object", mesh=om)

    # skeleton: static transforms are the final grasp
    L = local_joint_transforms(hand, q)
    L[0] = T
    quats = _quat(L[:, :3, :3])
    joint_nodes: list[int] = []
    parents = _joint_parents()
    for j, name in enumerate(JOINT_NODE_NAMES):
        parent = None if parents[j] < 0 else joint_nodes[parents[j]]
        joint_nodes.append(g.node(name, parent=parent, translation=L[j, :3, 3], rotation=quats[j]))

    if hand_geometry == "skinned":
        sk = skinned_hand(hand)
        hp = hand.params
        hm = g.mesh("hand", _skin_data(hp.length_m, hp.breadth_m, hp.side), material=skin_mat)
        skin = g.skin("hand_skin", joint_nodes, sk.inverse_bind, skeleton=joint_nodes[0])
        g.node("hand", mesh=hm, skin=skin)
    else:
        carrier = segment_joint(hand)
        for i, md in enumerate(_rigid_data(hand.params.length_m, hand.params.breadth_m, hand.params.side)):
            name = f"hand_{SEGMENT_NAMES[i]}"
            g.node(name, parent=joint_nodes[carrier[i]], mesh=g.mesh(name, md, material=skin_mat))

    if contact_points_object is not None:
        pts = np.asarray(contact_points_object, dtype=np.float64).reshape(-1, 3)
        names = [f"{i:02d}" for i in range(len(pts))] if contact_names is None else list(contact_names)
        if len(names) != len(pts):
            raise ValueError(f"{len(names)} contact names for {len(pts)} contact points")
        red = g.material("contact", CONTACT_RGBA, 0.5)
        bm = g.mesh("contact", _ball_data(), material=red)
        for name, p in zip(names, pts, strict=True):
            g.node(f"contact_{name}", mesh=bm, translation=p)

    if animation is not None:
        _add_animation(g, hand, animation, joint_nodes)
    g.gltf["scenes"][0]["extras"] = {"units": "m", "frame": "object", **dict(extras or {})}
    return g.write(path)


def _joint_parents() -> list[int]:
    from graspmatch.export.skinned import _node_order

    return _node_order(HandModel())[1]


def _add_animation(g: object, hand: HandModel, anim: HandAnimation, joint_nodes: list[int]) -> None:
    from graspmatch.export.glb import GLBWriter
    from graspmatch.export.skinned import local_joint_transforms

    assert isinstance(g, GLBWriter)
    L = local_joint_transforms(hand, anim.q)  # (n, 22, 4, 4)
    L[:, 0] = anim.T_object_hand
    Q = _continuous(_quat(L[:, :, :3, :3]))
    channels = [(joint_nodes[0], "translation", L[:, 0, :3, 3])]
    for j, node in enumerate(joint_nodes):
        channels.append((node, "rotation", Q[:, j]))
    g.animation(anim.name, anim.times, channels)


def read_glb_nodes(path: str | Path) -> dict[str, trimesh.Trimesh]:
    """Read a GLB file back: node name -> mesh with the node's transform applied [file units].

    Vertices are not merged or reordered, so vertex counts match what was written.  A skinned
    mesh is posed by its skin at the joints' static transforms (linear blend skinning), so the
    skinned hand comes back in the grasp pose.
    """
    path = Path(path)
    if not path.is_file():
        raise InputFileError(path, "no such GLB file")
    try:
        scene = cast(trimesh.Scene, trimesh.load(str(path), file_type="glb", force="scene", process=False))
    except Exception as e:  # trimesh raises many types for a corrupt file
        raise InputFileError(path, f"not a readable GLB file ({e})") from e
    out: dict[str, trimesh.Trimesh] = {}
    for node in scene.graph.nodes_geometry:
        T, geom = scene.graph[node]
        mesh = scene.geometry[geom].copy()
        mesh.apply_transform(T)
        out[str(node)] = mesh
    try:
        out.update(_skinned_nodes(path))
    except (ValueError, KeyError, IndexError) as e:
        raise InputFileError(path, f"unreadable skin ({e})") from e
    return out


def _skinned_nodes(path: Path) -> dict[str, trimesh.Trimesh]:
    """Skinned mesh nodes posed by their skins at the static joint transforms."""
    from graspmatch.export.glb import accessor_array, node_world_matrices, read_glb

    doc, blob = read_glb(path)
    if not doc.get("skins"):
        return {}
    world = node_world_matrices(doc)
    out: dict[str, trimesh.Trimesh] = {}
    for node in doc["nodes"]:
        if "skin" not in node or "mesh" not in node:
            continue
        skin = doc["skins"][node["skin"]]
        ibm = accessor_array(doc, blob, skin["inverseBindMatrices"]).reshape(-1, 4, 4).transpose(0, 2, 1)
        M = world[skin["joints"]] @ ibm
        prim = doc["meshes"][node["mesh"]]["primitives"][0]
        a = prim["attributes"]
        V = accessor_array(doc, blob, a["POSITION"]).astype(np.float64)
        J = accessor_array(doc, blob, a["JOINTS_0"]).astype(np.int64)
        W = accessor_array(doc, blob, a["WEIGHTS_0"]).astype(np.float64)
        F = accessor_array(doc, blob, prim["indices"]).astype(np.int64).reshape(-1, 3)
        B = np.einsum("nk,nkij->nij", W, M[J][:, :, :3, :])
        P = np.einsum("nij,nj->ni", B[:, :, :3], V) + B[:, :, 3]
        out[node["name"]] = trimesh.Trimesh(P, F, process=False)
    return out
