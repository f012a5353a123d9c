"""A smooth, watertight, skinned hand mesh made procedurally from the hand model.

Shape
-----
The mesh is the zero level set of a signed distance field (SDF) built from the same link shapes
that alignment, pruning and the collision check use (:mod:`graspmatch.hand.geometry`): every
finger and thumb segment is a tapered capsule (the hull of two spheres; its exact SDF is the
"round cone" of the two radii) and the palm is the convex hull of spheres (the exact signed
distance to that closed mesh, libigl).  The links are
joined by a polynomial *smooth union* (``smin(a, b, k) = min(a, b) - h^2 k / 4`` with
``h = max(k - |a - b|, 0) / k``): each finger chain is smoothed along itself and into the palm,
but the fingers are joined to each other by a hard union, so that no web grows between them.
The smooth union only ever adds material, at most ``k / 4`` and only where two links come
within ``k`` of each other, which bounds how far the skin may stray from the collision geometry
(:data:`BLEND_PALM_M` / 4 = 1 mm at most; test: the 38 contact points lie within 2 mm of the
skinned surface in any pose).

The field is sampled on a regular grid (:data:`GRID_SPACING_M`) in a *bind pose* with the
fingers a little spread (:data:`BIND_POSE_DEG`), and meshed with marching cubes from
scikit-image.  Vertex normals come from the field's gradient.

Skeleton and weights
--------------------
The skeleton is the wrist plus one joint per degree of freedom, named as the joint angles
(``wrist``, ``index_mcp_abd``, ``index_mcp_flex``, ..., ``thumb_ip_flex``; see
:data:`JOINT_NODE_NAMES`).  A two-DOF joint is two joints at the same place, abduction first,
so each joint turns about one local axis and an animation key is one angle.  Each segment is
carried by the last joint of its proximal articulation (the palm by the wrist).

Skin weights blend along each chain across planes through the joint centres, perpendicular to
the distal segment (a smoothstep over a band of :data:`BAND_FRACTION` x the segment radius at the
finger joints, :data:`BAND_MCP_M` at the knuckles and :data:`BAND_CMC_M` at the thumb's base), and
between the palm and the chains by how close a vertex lies to each (compact kernel of width
:data:`MEMBERSHIP_BAND_M`).  Away from the joints a vertex is carried rigidly by one segment, as
the contact points are.  At most four joints influence a vertex (glTF ``JOINTS_0``).

The right-hand mesh is built once per hand size (about a second) and cached on disk
(:func:`right_mesh`; a left hand is its mirror image) and in memory.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
import zipfile
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from graspmatch.hand.model import (
    DIGITS,
    JOINT_INDEX,
    JOINT_NAMES,
    SEGMENT_INDEX,
    SEGMENT_NAMES,
    THUMB_CMC_FLEX_AXIS,
    FloatArray,
    HandModel,
    HandParams,
)

#: Marching-cubes grid spacing [m] (ours): 2 mm keeps the chord error of the thinnest capsule
#: (6 mm radius) below 0.1 mm and the mesh near 15,000 vertices.
GRID_SPACING_M = 2.0e-3

#: Smooth-union widths [m] (ours): along a finger (its capsules already share a sphere at each
#: joint), finger into palm, thumb into palm (the thenar web).  k / 4 is the most material added.
BLEND_CHAIN_M = 2.0e-3
BLEND_PALM_M = 4.0e-3
BLEND_THUMB_PALM_M = 2.0e-3

#: Bind pose (degrees, ours): flat, fingers spread a little so marching cubes keeps them apart,
#: the thumb out of the palm plane as in most grasps (the built-in records: -20 to -50 deg), so
#: that its thenar pad lies clear of the palm heel's contact points.
BIND_POSE_DEG: dict[str, float] = {
    "index_mcp_abd": -8.0,
    "ring_mcp_abd": -6.0,
    "little_mcp_abd": -12.0,
    "thumb_cmc_abd": -40.0,
}

#: Skin-weight blend half-widths (ours): finger PIP/DIP joints as a fraction of the segment's
#: proximal radius; the knuckles and the thumb's base in metres.
BAND_FRACTION = 0.5
BAND_MCP_M = 4.0e-3
BAND_CMC_M = 8.0e-3
#: A vertex belongs to the palm and to each chain by how much farther than the nearest it lies
#: from them, with a compact kernel of this width [m].
MEMBERSHIP_BAND_M = 4.0e-3

#: Within this distance of the palm's bounding box its exact signed distance is computed [m].
PALM_EXACT_M = 12e-3

#: Skeleton joint (glTF node) names: the wrist, then the 21 degrees of freedom in kinematic order.
WRIST = "wrist"

CHAINS: tuple[tuple[str, tuple[str, ...]], ...] = tuple(
    [(f, (f"{f}_proximal", f"{f}_middle", f"{f}_distal")) for f in DIGITS[:4]]
    + [("thumb", ("thumb_metacarpal", "thumb_proximal", "thumb_distal"))]
)


def _node_order(hand: HandModel) -> tuple[list[str], list[int], list[tuple[int, int]]]:
    """Joint names in kinematic order, each joint's parent (index into the list, -1 for the wrist),
    and for each DOF node its (segment index, position within the segment's DOFs)."""
    return _node_order_cached(hand.params.length_m, hand.params.breadth_m)


@lru_cache(maxsize=8)
def _node_order_cached(length: float, breadth: float) -> tuple[list[str], list[int], list[tuple[int, int]]]:
    hand = HandModel(HandParams(length, breadth, "right"))
    names, parents, which = [WRIST], [-1], [(0, -1)]
    last_of_segment = {0: 0}
    for i, seg in enumerate(hand.segments):
        if i == 0:
            continue
        parent = last_of_segment[seg.parent]
        for k, d in enumerate(seg.dofs):
            names.append(JOINT_NAMES[d])
            parents.append(parent)
            which.append((i, k))
            parent = len(names) - 1
        last_of_segment[i] = parent
    return names, parents, which


def joint_node_names() -> tuple[str, ...]:
    """``wrist`` and the 21 DOF joint names in kinematic (parent-first) order."""
    return tuple(_node_order(HandModel())[0])


JOINT_NODE_NAMES: tuple[str, ...] = joint_node_names()
N_JOINTS = len(JOINT_NODE_NAMES)  # 22


def local_joint_transforms(hand: HandModel, q: FloatArray) -> FloatArray:
    """Local transform of each skeleton joint in its parent joint (the wrist's is the identity),
    mirrored for a left hand (``S L S``, a proper rotation): (22, 4, 4) for q (21,), or
    (n, 22, 4, 4) for q (n, 21)."""
    q = np.asarray(q, dtype=float)
    Q = np.atleast_2d(q)
    names, _parents, which = _node_order(hand)
    n = len(Q)
    L = np.tile(np.eye(4), (n, len(names), 1, 1))
    unit = {"y": np.array([0.0, 1.0, 0.0]), "z": np.array([0.0, 0.0, 1.0]), "cmc": THUMB_CMC_FLEX_AXIS}
    for j in range(1, len(names)):
        seg_i, k = which[j]
        seg = hand.segments[seg_i]
        u = unit[seg.axes[k]]
        a = seg.signs[k] * Q[:, seg.dofs[k]]
        K = np.array([[0.0, -u[2], u[1]], [u[2], 0.0, -u[0]], [-u[1], u[0], 0.0]])
        R = np.eye(3)[None] + np.sin(a)[:, None, None] * K + (1.0 - np.cos(a))[:, None, None] * (K @ K)
        if k == 0:
            R = seg.rest[None] @ R
            L[:, j, :3, 3] = seg.offset
        L[:, j, :3, :3] = R
    if hand.params.side == "left":
        S = np.diag([1.0, 1.0, -1.0, 1.0])
        L = S @ L @ S
    return L[0] if q.ndim == 1 else L


def joint_transforms(hand: HandModel, q: FloatArray) -> FloatArray:
    """(22, 4, 4) pose of each skeleton joint in the hand frame (forward kinematics)."""
    _names, parents, _which = _node_order(hand)
    L = local_joint_transforms(hand, q)
    W = np.empty_like(L)
    for j, p in enumerate(parents):
        W[j] = L[j] if p < 0 else W[p] @ L[j]
    return W


def joint_transforms_batch(hand: HandModel, Q: FloatArray) -> FloatArray:
    """(n, 22, 4, 4) pose of each skeleton joint in the hand frame for joint angles Q (n, 21)."""
    _names, parents, _which = _node_order(hand)
    L = local_joint_transforms(hand, np.atleast_2d(np.asarray(Q, dtype=float)))
    W = np.empty_like(L)
    for j, p in enumerate(parents):
        W[:, j] = L[:, j] if p < 0 else W[:, p] @ L[:, j]
    return W


def segment_joint(hand: HandModel) -> NDArray[np.int64]:
    """(16,) index of the skeleton joint that carries each segment."""
    _names, _parents, which = _node_order(hand)
    out = np.zeros(len(SEGMENT_NAMES), dtype=np.int64)
    for j, (seg_i, _k) in enumerate(which):
        if j > 0:
            out[seg_i] = j  # the last DOF node of the segment wins
    return out


# --------------------------------------------------------------------------------------------
# signed distance fields
# --------------------------------------------------------------------------------------------


def round_cone_sdf(p_local: FloatArray, length: float, r0: float, r1: float) -> FloatArray:
    """Exact signed distance [m] of points (n, 3) in a segment frame to the hull of a sphere of
    radius r0 at the origin and one of radius r1 at (length, 0, 0)."""
    x = p_local[:, 0]
    rho = np.hypot(p_local[:, 1], p_local[:, 2])
    b = (r0 - r1) / length
    a = np.sqrt(max(1.0 - b * b, 0.0))
    k = -b * rho + a * x  # position along the side's tangent direction
    d_side = a * rho + b * x - r0
    d0 = np.hypot(x, rho) - r0
    d1 = np.hypot(x - length, rho) - r1
    return np.where(k < 0.0, d0, np.where(k > a * length, d1, d_side))


def smin(a: FloatArray, b: FloatArray, k: float) -> FloatArray:
    """Polynomial smooth minimum (smooth union of two SDFs); adds at most k / 4 of material."""
    h = np.maximum(k - np.abs(a - b), 0.0) / k
    return np.minimum(a, b) - h * h * k * 0.25


@dataclass(frozen=True)
class _Shapes:
    """The link shapes of a right hand, in segment frames."""

    palm_vertices: FloatArray  # (v, 3) the palm hull (segment frame = hand frame)
    palm_faces: NDArray[np.int64]
    radii: FloatArray  # (16, 2)
    lengths: FloatArray  # (16,)


@lru_cache(maxsize=8)
def _shapes(length: float, breadth: float) -> _Shapes:
    from graspmatch.hand.geometry import local_meshes

    hand = HandModel(HandParams(length, breadth, "right"))
    palm = local_meshes(hand)[0]
    radii = np.array([s.radius for s in hand.segments], dtype=float)
    lengths = np.array([s.length for s in hand.segments], dtype=float)
    V = np.ascontiguousarray(palm.vertices, dtype=np.float64)
    F = np.ascontiguousarray(palm.faces, dtype=np.int64)
    return _Shapes(V, F, radii, lengths)


def segment_sdfs(hand: HandModel, T_hand_segment: FloatArray, p_hand: FloatArray) -> FloatArray:
    """(n, 16) signed distance of hand-frame points (right-hand geometry, ``T_hand_segment`` of the
    right-hand chain) to each link shape [m]."""
    sh = _shapes(hand.params.length_m, hand.params.breadth_m)
    P = np.asarray(p_hand, dtype=float)
    out = np.empty((len(P), len(SEGMENT_NAMES)))
    for i in range(len(SEGMENT_NAMES)):
        R, t = T_hand_segment[i, :3, :3], T_hand_segment[i, :3, 3]
        loc = (P - t) @ R  # R^T (p - t)
        if i == 0:
            import igl

            # exact near the palm; farther than PALM_EXACT_M from its box, the distance to the box
            # (a lower bound that no smooth union nor zero crossing can feel there)
            lo, hi = sh.palm_vertices.min(axis=0), sh.palm_vertices.max(axis=0)
            box = np.linalg.norm(np.maximum(np.maximum(lo - loc, loc - hi), 0.0), axis=1)
            near = box < PALM_EXACT_M
            out[:, 0] = box
            if near.any():
                out[near, 0] = igl.signed_distance(
                    np.ascontiguousarray(loc[near]),
                    sh.palm_vertices,
                    sh.palm_faces,
                    igl.SIGNED_DISTANCE_TYPE_PSEUDONORMAL,
                )[0]
        else:
            out[:, i] = round_cone_sdf(loc, sh.lengths[i], sh.radii[i, 0], sh.radii[i, 1])
    return out


def combine_sdf(d: FloatArray) -> FloatArray:
    """The hand's SDF from the per-link distances (n, 16): each chain smooth along itself and
    into the palm, chains joined by a hard union."""
    palm = d[:, 0]
    total = None
    for _name, segs in CHAINS:
        i0, i1, i2 = (SEGMENT_INDEX[s] for s in segs)
        chain = smin(d[:, i0], smin(d[:, i1], d[:, i2], BLEND_CHAIN_M), BLEND_CHAIN_M)
        c = smin(palm, chain, BLEND_THUMB_PALM_M if _name == "thumb" else BLEND_PALM_M)
        total = c if total is None else np.minimum(total, c)
    assert total is not None
    return total


# --------------------------------------------------------------------------------------------
# the skinned mesh
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SkinnedHand:
    """A skinned hand mesh in its bind pose (hand frame, metres, mirrored for a left hand).

    Attributes:
        vertices: (n, 3) bind-pose positions.
        normals: (n, 3) unit outward normals at the bind pose.
        faces: (m, 3) triangles, counter-clockwise seen from outside.
        joints: (n, 4) skeleton joint indices (into :data:`JOINT_NODE_NAMES`).
        weights: (n, 4) skin weights, each row summing to 1 (unused slots 0).
        bind_q: (21,) bind-pose joint angles [rad].
        bind_joints: (22, 4, 4) joint poses in the hand frame at the bind pose.
    """

    vertices: FloatArray
    normals: FloatArray
    faces: NDArray[np.int64]
    joints: NDArray[np.int64]
    weights: FloatArray
    bind_q: FloatArray
    bind_joints: FloatArray

    @property
    def inverse_bind(self) -> FloatArray:
        """(22, 4, 4) inverse bind matrices (hand frame to joint frame at the bind pose)."""
        return np.linalg.inv(self.bind_joints)

    def skinning_matrices(self, hand: HandModel, q: FloatArray, T_object_hand: FloatArray | None = None) -> FloatArray:
        """(22, 4, 4) ``T_object_hand @ joint(q) @ inverse_bind`` per joint."""
        T = np.eye(4) if T_object_hand is None else np.asarray(T_object_hand, dtype=float)
        return T @ joint_transforms(hand, q) @ self.inverse_bind

    def posed(
        self,
        hand: HandModel,
        q: FloatArray,
        T_object_hand: FloatArray | None = None,
        vertices: slice | NDArray[np.int64] | None = None,
    ) -> tuple[FloatArray, FloatArray]:
        """Linear-blend-skinned vertices (n, 3) and normals (n, 3) for joint angles q, moved by
        ``T_object_hand`` (object frame) or left in the hand frame; ``vertices`` selects a subset."""
        M = self.skinning_matrices(hand, q, T_object_hand)
        sel = slice(None) if vertices is None else vertices
        W, J = self.weights[sel], self.joints[sel]
        P, Nb = self.vertices[sel], self.normals[sel]
        # every vertex moved by every joint (22 small matrix products), then blended
        VJ = np.einsum("jab,nb->jna", M[:, :3, :3], P) + M[:, None, :3, 3]
        NJ = np.einsum("jab,nb->jna", M[:, :3, :3], Nb)
        rows = np.arange(len(P))
        V = np.zeros((len(P), 3))
        N = np.zeros((len(P), 3))
        for k in range(J.shape[1]):
            V += W[:, k : k + 1] * VJ[J[:, k], rows]
            N += W[:, k : k + 1] * NJ[J[:, k], rows]
        N /= np.linalg.norm(N, axis=1, keepdims=True)
        return V, N

    def posed_mesh(self, hand: HandModel, q: FloatArray, T_object_hand: FloatArray | None = None):
        """The posed skin as a trimesh (object frame if ``T_object_hand`` is given)."""
        import trimesh

        V, N = self.posed(hand, q, T_object_hand)
        return trimesh.Trimesh(V, self.faces, vertex_normals=N, process=False)


class SkinPoser:
    """Linear-blend skinning of many frames at once, positions only: the skinned positions of
    every frame are one matrix product, ``Phi (n, 22 x 4) @ M (22 x 4, frames x 3)``, where
    ``Phi[v, 4 j + b] = w_vj (v_bind, 1)_b`` and ``M`` stacks each frame's skinning matrices.

    Args:
        skin: the skinned hand.
        vertices: indices of the vertices to pose (default all).
    """

    def __init__(self, skin: SkinnedHand, vertices: NDArray[np.int64] | None = None) -> None:
        self.skin = skin
        sel = np.arange(len(skin.vertices)) if vertices is None else np.asarray(vertices, dtype=np.int64)
        self.vertices = sel
        n = len(sel)
        W = np.zeros((n, N_JOINTS))
        rows = np.arange(n)
        for k in range(skin.joints.shape[1]):
            np.add.at(W, (rows, skin.joints[sel, k]), skin.weights[sel, k])
        vh = np.column_stack([skin.vertices[sel], np.ones(n)])
        self.phi = (W[:, :, None] * vh[:, None, :]).reshape(n, 4 * N_JOINTS)
        self.inverse_bind = skin.inverse_bind

    def positions(self, hand: HandModel, T_object_hand: FloatArray, Q: FloatArray) -> FloatArray:
        """(frames, n, 3) skinned positions for wrist poses (frames, 4, 4) and joint angles
        (frames, 21), in the object frame."""
        T = np.asarray(T_object_hand, dtype=float).reshape(-1, 4, 4)
        M = T[:, None] @ joint_transforms_batch(hand, Q) @ self.inverse_bind[None]
        k = len(T)
        Ms = M[:, :, :3, :].transpose(1, 3, 0, 2).reshape(4 * N_JOINTS, 3 * k)
        return (self.phi @ Ms).reshape(len(self.vertices), k, 3).transpose(1, 0, 2)


def bind_pose(hand: HandModel) -> FloatArray:
    """(21,) bind-pose joint angles [rad] (:data:`BIND_POSE_DEG`, the rest zero)."""
    q = np.zeros(len(JOINT_NAMES))
    for n, v in BIND_POSE_DEG.items():
        q[JOINT_INDEX[n]] = np.deg2rad(v)
    return q


def _smoothstep(t: FloatArray, a: float | FloatArray) -> FloatArray:
    """0 below -a, 1 above +a, C1 in between."""
    x = np.clip((t + a) / (2.0 * a), 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def _skin_weights(hand: HandModel, V: FloatArray, kin_T: FloatArray) -> tuple[NDArray[np.int64], FloatArray]:
    """Joints (n, 4) and weights (n, 4) of right-hand bind-pose vertices V (hand frame)."""
    d = segment_sdfs(hand, kin_T, V)
    seg_joint = segment_joint(hand)
    n = len(V)
    full = np.zeros((n, N_JOINTS))
    # membership of each vertex in the palm and in each chain
    chain_d = np.column_stack([d[:, 0]] + [d[:, [SEGMENT_INDEX[s] for s in segs]].min(axis=1) for _, segs in CHAINS])
    dmin = chain_d.min(axis=1, keepdims=True)
    m = np.maximum(0.0, 1.0 - (chain_d - dmin) / MEMBERSHIP_BAND_M) ** 2
    m /= m.sum(axis=1, keepdims=True)
    full[:, seg_joint[0]] += m[:, 0]
    for c, (name, segs) in enumerate(CHAINS, start=1):
        s_prev = None
        steps = []
        for k, s in enumerate(segs):
            i = SEGMENT_INDEX[s]
            T = kin_T[i]
            t = (V - T[:3, 3]) @ T[:3, 0]  # along the segment from its proximal joint
            if k == 0:
                band = BAND_CMC_M if name == "thumb" else BAND_MCP_M
            else:
                band = BAND_FRACTION * hand.segments[i].radius[0]
            steps.append(_smoothstep(t, band))
        s1, s2, s3 = steps
        s2 = np.minimum(s2, s1)
        s3 = np.minimum(s3, s2)
        i0, i1, i2 = (SEGMENT_INDEX[s] for s in segs)
        full[:, seg_joint[0]] += m[:, c] * (1.0 - s1)
        full[:, seg_joint[i0]] += m[:, c] * (s1 - s2)
        full[:, seg_joint[i1]] += m[:, c] * (s2 - s3)
        full[:, seg_joint[i2]] += m[:, c] * s3
        del s_prev
    order = np.argsort(-full, axis=1, kind="stable")[:, :4]
    w = np.take_along_axis(full, order, axis=1)
    w /= w.sum(axis=1, keepdims=True)
    # unused slots: joint 0 with weight 0 (glTF: no duplicate joint with a non-zero weight)
    order = np.where(w > 0.0, order, 0)
    return order.astype(np.int64), w


@lru_cache(maxsize=8)
def _right_mesh(
    length: float, breadth: float, spacing: float
) -> tuple[FloatArray, FloatArray, NDArray[np.int64], NDArray[np.int64], FloatArray]:
    """Right-hand bind-pose vertices, normals, faces, joints and weights (hand frame)."""
    from skimage.measure import marching_cubes

    right = HandModel(HandParams(length, breadth, "right"))
    q0 = bind_pose(right)
    kin = right.forward(q0)
    sh = _shapes(length, breadth)
    # grid over the bind-pose link shapes
    ends = []
    for i in range(1, len(SEGMENT_NAMES)):
        T = kin.T_hand_segment[i]
        r = sh.radii[i].max()
        for x in (0.0, sh.lengths[i]):
            c = T[:3, 3] + T[:3, 0] * x
            ends.append(c - r)
            ends.append(c + r)
    from graspmatch.hand.geometry import local_meshes

    palm_v = np.asarray(local_meshes(right)[0].vertices)
    pts = np.concatenate([np.array(ends), palm_v])
    pad = 3.0 * spacing + BLEND_PALM_M
    lo, hi = pts.min(axis=0) - pad, pts.max(axis=0) + pad

    def field_at(P: FloatArray) -> FloatArray:
        out = np.empty(len(P))
        for s in range(0, len(P), 100_000):
            out[s : s + 100_000] = combine_sdf(segment_sdfs(right, kin.T_hand_segment, P[s : s + 100_000]))
        return out

    # narrow band: the exact field on a coarse grid, then on the fine grid only where the coarse
    # field, interpolated, could be within reach of zero (the SDF is 1-Lipschitz)
    from scipy.ndimage import map_coordinates

    shape = np.ceil((hi - lo) / spacing).astype(int) + 1
    ratio = 4
    cshape = (shape - 1) // ratio + 2
    caxes = [lo[k] + ratio * spacing * np.arange(cshape[k]) for k in range(3)]
    C = np.stack(np.meshgrid(*caxes, indexing="ij"), axis=-1).reshape(-1, 3)
    coarse = field_at(C).reshape(tuple(cshape))
    idx = np.stack(np.meshgrid(*[np.arange(n) / ratio for n in shape], indexing="ij"), axis=0)
    approx = map_coordinates(coarse, idx.reshape(3, -1), order=1).reshape(tuple(shape))
    band = np.abs(approx) < ratio * spacing * np.sqrt(3.0)
    vol = approx.copy()
    nz = np.nonzero(band)
    G = lo + spacing * np.column_stack(nz)
    vol[nz] = field_at(G)
    verts, faces, normals, _ = marching_cubes(vol, level=0.0, spacing=(spacing,) * 3)
    V = verts.astype(np.float64) + lo
    N = normals.astype(np.float64)
    N /= np.linalg.norm(N, axis=1, keepdims=True)
    F = faces.astype(np.int64)
    # counter-clockwise seen from outside (positive enclosed volume), normals pointing out
    tri = V[F]
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    if np.einsum("ij,ij->", fn, tri.mean(axis=1)) < 0:  # 6 x signed volume
        F = F[:, ::-1]
        fn = -fn
    if np.einsum("ij,ij->", fn, N[F].mean(axis=1)) < 0:
        N = -N
    joints, weights = _skin_weights(right, V, kin.T_hand_segment)
    return V, N, np.ascontiguousarray(F), joints, weights


#: Bump when the cached arrays change meaning (the key also hashes this module's source).
CACHE_VERSION = 1
_CACHE_KEYS = ("vertices", "normals", "faces", "joints", "weights")


def cache_dir() -> Path:
    """Folder of the skinned-hand cache (``$GRASPMATCH_CACHE/skinned_hand`` if set, else the user
    cache folder of platformdirs)."""
    env = os.environ.get("GRASPMATCH_CACHE")
    if env:
        return Path(env) / "skinned_hand"
    import platformdirs

    return Path(platformdirs.user_cache_dir("graspmatch")) / "skinned_hand"


def cache_key(length: float, breadth: float, spacing: float) -> str:
    """SHA-256 of everything the right-hand mesh is built from: the hand model's link shapes (the
    palm's spheres, each segment's radii, length, joint offset and rest rotation, the bind-pose
    kinematics), the build parameters, the source of this module and of
    :mod:`graspmatch.hand.geometry`, and the versions of scikit-image (marching cubes) and trimesh
    (the palm's hull).  Cheap: nothing is meshed."""
    import skimage
    import trimesh

    from graspmatch.hand import geometry

    right = HandModel(HandParams(length, breadth, "right"))
    centres, radii = geometry.palm_spheres(right)
    h = hashlib.sha256()
    for a in (
        centres,
        radii,
        np.array([s.radius for s in right.segments], dtype=float),
        np.array([s.length for s in right.segments], dtype=float),
        np.array([s.offset for s in right.segments], dtype=float),
        np.array([s.rest for s in right.segments], dtype=float),
        right.forward(bind_pose(right)).T_hand_segment,
        segment_joint(right),
    ):
        h.update(np.ascontiguousarray(a).tobytes())
    params = {
        "v": CACHE_VERSION,
        "length": length,
        "breadth": breadth,
        "spacing": spacing,
        "blend": [BLEND_CHAIN_M, BLEND_PALM_M, BLEND_THUMB_PALM_M],
        "bind": BIND_POSE_DEG,
        "bands": [BAND_FRACTION, BAND_MCP_M, BAND_CMC_M, MEMBERSHIP_BAND_M, PALM_EXACT_M],
        "nodes": list(_node_order(right)[0]),
        "skimage": skimage.__version__,
        "trimesh": trimesh.__version__,
    }
    h.update(json.dumps(params, sort_keys=True).encode())
    h.update(Path(__file__).read_bytes())
    h.update(Path(geometry.__file__).read_bytes())
    return h.hexdigest()


def _load_cached(path: Path) -> tuple[FloatArray, FloatArray, NDArray[np.int64], NDArray[np.int64], FloatArray] | None:
    """The cached arrays, or None when the file is missing, unreadable or inconsistent."""
    try:
        with np.load(path, allow_pickle=False) as z:
            V, N, F, J, W = (np.asarray(z[k]) for k in _CACHE_KEYS)
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):
        return None
    n = len(V)
    ok = (
        V.ndim == 2
        and V.shape[1] == 3
        and N.shape == V.shape
        and F.ndim == 2
        and F.shape[1] == 3
        and J.shape == (n, 4)
        and W.shape == (n, 4)
        and n > 0
        and len(F) > 0
        and V.dtype == np.float64
        and N.dtype == np.float64
        and W.dtype == np.float64
        and F.dtype == np.int64
        and J.dtype == np.int64
    )
    if not ok:
        return None
    if not (np.isfinite(V).all() and np.isfinite(N).all() and np.isfinite(W).all()):
        return None
    if F.min() < 0 or F.max() >= n or J.min() < 0 or J.max() >= N_JOINTS:
        return None
    if (W < 0).any() or not np.allclose(W.sum(axis=1), 1.0, atol=1e-9):
        return None
    return V, N, F, J, W


def _store_cached(path: Path, arrays: tuple[np.ndarray, ...]) -> None:
    """Write the arrays atomically (a temporary file in the same folder, then a rename); a cache
    that cannot be written is skipped."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.stem, suffix=".tmp")
        try:
            with os.fdopen(fd, "wb") as fh:
                np.savez(fh, **dict(zip(_CACHE_KEYS, arrays, strict=True)))
            os.replace(tmp, path)
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)
    except OSError:
        pass


def right_mesh(
    length: float, breadth: float, spacing: float
) -> tuple[FloatArray, FloatArray, NDArray[np.int64], NDArray[np.int64], FloatArray]:
    """Right-hand bind-pose vertices, normals, faces, joints and weights: read from the disk cache
    (:func:`cache_dir`, keyed by :func:`cache_key`), else built (about a second) and stored."""
    path = cache_dir() / f"{cache_key(length, breadth, spacing)}.npz"
    got = _load_cached(path)
    if got is None:
        got = _right_mesh(length, breadth, spacing)
        _store_cached(path, got)
    return got


@lru_cache(maxsize=8)
def _skinned_cached(length: float, breadth: float, side: str, spacing: float) -> SkinnedHand:
    V, N, F, joints, weights = right_mesh(length, breadth, spacing)
    hand = HandModel(HandParams(length, breadth, side))  # type: ignore[arg-type]
    q0 = bind_pose(hand)
    bind = joint_transforms(hand, q0)
    if side == "left":
        S = np.array([1.0, 1.0, -1.0])
        V, N, F = V * S, N * S, F[:, ::-1].copy()
    return SkinnedHand(V, N, np.ascontiguousarray(F), joints, weights, q0, bind)


def skinned_hand(hand: HandModel, spacing_m: float = GRID_SPACING_M) -> SkinnedHand:
    """The skinned hand mesh for a hand's size and side (from the disk cache, else built: ~1 s)."""
    p = hand.params
    return _skinned_cached(p.length_m, p.breadth_m, p.side, spacing_m)
