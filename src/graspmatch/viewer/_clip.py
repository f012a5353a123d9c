"""The reach-and-grasp clip of a GLB, posable at any time: what the viewer's play/pause and scrub drive.

A GLB that ``synthesize --animation`` writes holds the skinned hand (one mesh bound by a glTF
skin to the wrist and the 21 joints) and the animation ``reach_and_grasp`` (wrist translation
and rotation, each joint's rotation; linear samplers).  viser's client would play such an
animation only as a loop it controls; here the clip is sampled in Python instead: at time ``t``
each animated node's local transform is interpolated from its keyframes (translation and scale
linearly, rotation by spherical linear interpolation, as glTF's ``LINEAR`` says), the node
hierarchy gives every joint's transform in the object frame, and the viewer sends those as the
bone poses of a viser skinned mesh (:meth:`viser.SceneApi.add_mesh_skinned`: the client blends the
vertices, linear blend skinning, so a frame costs 22 bone poses, not a mesh).

glTF skinning: a vertex ``v`` (in the skin's bind space) goes to ``sum_j w_j G_j(t) IBM_j v``
with ``G_j`` the joint's world transform and ``IBM_j`` its inverse bind matrix.  viser computes
its inverse bind matrices from the bones' first poses, so the bones are created at
``IBM_j^-1`` (rigid: the bind pose of the skin) and then moved to ``G_j(t)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

#: The animation the viewer plays when a GLB holds several (else the first).
CLIP_NAME = "reach_and_grasp"
#: Frames per second the viewer poses the clip at (served playback, the export's recording, the
#: slider's step): the rate the GLBs' keyframes are written at.
PLAYBACK_FPS = 30.0


def _quat_slerp(q0: np.ndarray, q1: np.ndarray, u: float) -> np.ndarray:
    """Spherical linear interpolation of unit quaternions (x, y, z, w), the shorter way."""
    d = float(np.dot(q0, q1))
    if d < 0.0:
        q1, d = -q1, -d
    if d > 0.9995:  # nearly equal: linear, renormalised
        q = q0 + u * (q1 - q0)
        return q / np.linalg.norm(q)
    th = np.arccos(min(d, 1.0))
    s = np.sin(th)
    return (np.sin((1.0 - u) * th) * q0 + np.sin(u * th) * q1) / s


def _quat_matrix(q: np.ndarray) -> np.ndarray:
    x, y, z, w = q / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def matrix_wxyz(R: np.ndarray) -> np.ndarray:
    """Unit quaternions (w, x, y, z) of rotation matrices: (4,) for (3, 3), (n, 4) for (n, 3, 3)."""
    from scipy.spatial.transform import Rotation

    return np.roll(Rotation.from_matrix(R).as_quat(), 1, axis=-1)


@dataclass
class _Channel:
    node: int
    path: str  # translation | rotation | scale
    times: np.ndarray
    values: np.ndarray

    def sample(self, t: float) -> np.ndarray:
        ts = self.times
        if t <= ts[0]:
            return self.values[0]
        if t >= ts[-1]:
            return self.values[-1]
        k = int(np.searchsorted(ts, t, side="right")) - 1
        u = float((t - ts[k]) / (ts[k + 1] - ts[k]))
        if self.path == "rotation":
            return _quat_slerp(self.values[k], self.values[k + 1], u)
        return self.values[k] + u * (self.values[k + 1] - self.values[k])


@dataclass
class HandClip:
    """A GLB's skinned hand and its animation (see the module docstring).

    Attributes:
        name: the animation's name.
        duration: its length [s] (the last keyframe time).
        vertices: (V, 3) the skinned mesh in its bind space [m].
        faces: (F, 3) triangles.
        weights: (V, J) skin weights (rows sum to 1).
        bind: (J, 4, 4) bind pose of each joint, the inverse of its inverse bind matrix.
        joint_names: names of the J joints (the wrist and the 21 joints).
    """

    name: str
    duration: float
    vertices: np.ndarray
    faces: np.ndarray
    weights: np.ndarray
    bind: np.ndarray
    joint_names: list[str]
    _joints: list[int] = field(repr=False, default_factory=list)
    _nodes: list[dict[str, Any]] = field(repr=False, default_factory=list)
    _roots: list[int] = field(repr=False, default_factory=list)
    _channels: list[_Channel] = field(repr=False, default_factory=list)

    def _world(self, t: float | None) -> np.ndarray:
        """(n_nodes, 4, 4) world transforms at clip time ``t`` (None: the static pose)."""
        trs: list[dict[str, np.ndarray]] = []
        for n in self._nodes:
            trs.append(
                {
                    "translation": np.asarray(n.get("translation", (0.0, 0.0, 0.0)), float),
                    "rotation": np.asarray(n.get("rotation", (0.0, 0.0, 0.0, 1.0)), float),
                    "scale": np.asarray(n.get("scale", (1.0, 1.0, 1.0)), float),
                }
            )
        if t is not None:
            for c in self._channels:
                trs[c.node][c.path] = c.sample(t)
        local = np.tile(np.eye(4), (len(self._nodes), 1, 1))
        for i, n in enumerate(self._nodes):
            if "matrix" in n and i not in {c.node for c in self._channels}:
                local[i] = np.asarray(n["matrix"], float).reshape(4, 4).T
                continue
            local[i, :3, :3] = _quat_matrix(trs[i]["rotation"]) * trs[i]["scale"]
            local[i, :3, 3] = trs[i]["translation"]
        world = local.copy()
        stack = [(r, np.eye(4)) for r in self._roots]
        while stack:
            i, parent = stack.pop()
            world[i] = parent @ local[i]
            stack.extend((c, world[i]) for c in self._nodes[i].get("children", []))
        return world

    def joint_transforms(self, t: float | None) -> np.ndarray:
        """(J, 4, 4) each joint's transform in the object frame at clip time ``t`` [s] (clamped to
        the clip; None: the static pose, i.e. the final grasp)."""
        return self._world(t)[self._joints]

    def vertices_at(self, t: float | None) -> np.ndarray:
        """(V, 3) the skinned hand at clip time ``t`` (the blend the viewer's client computes)."""
        M = self.joint_transforms(t) @ np.linalg.inv(self.bind)
        B = np.einsum("vj,jab->vab", self.weights, M[:, :3, :])
        return np.einsum("vab,vb->va", B[:, :, :3], self.vertices) + B[:, :, 3]


def read_clip(path: str | Path) -> HandClip | None:
    """The skinned hand and animation of a GLB, or None when it has no skin or no animation.

    Raises:
        ValueError: the skin or the animation cannot be read (bad indices, a non-rigid bind pose).
    """
    from graspmatch.export.glb import accessor_array, read_glb

    doc, blob = read_glb(path)
    anims = doc.get("animations") or []
    skins = doc.get("skins") or []
    if not anims or not skins:
        return None
    anim = next((a for a in anims if a.get("name") == CLIP_NAME), anims[0])
    nodes = doc["nodes"]
    skinned = next((n for n in nodes if "skin" in n and "mesh" in n), None)
    if skinned is None:
        return None
    skin = skins[skinned["skin"]]
    joints = [int(j) for j in skin["joints"]]
    ibm = accessor_array(doc, blob, skin["inverseBindMatrices"]).reshape(-1, 4, 4).transpose(0, 2, 1)
    bind = np.linalg.inv(ibm.astype(np.float64))
    R = bind[:, :3, :3]
    if not np.allclose(R @ R.transpose(0, 2, 1), np.eye(3), atol=1e-4):
        raise ValueError("the skin's bind pose is not rigid (scaled joints are not supported)")
    prim = doc["meshes"][skinned["mesh"]]["primitives"][0]
    a = prim["attributes"]
    V = accessor_array(doc, blob, a["POSITION"]).astype(np.float64)
    J = accessor_array(doc, blob, a["JOINTS_0"]).astype(np.int64)
    W = accessor_array(doc, blob, a["WEIGHTS_0"]).astype(np.float64)
    F = accessor_array(doc, blob, prim["indices"]).astype(np.int64).reshape(-1, 3)
    dense = np.zeros((len(V), len(joints)))
    np.add.at(dense, (np.repeat(np.arange(len(V)), J.shape[1]), J.ravel()), W.ravel())
    dense /= np.maximum(dense.sum(axis=1, keepdims=True), 1e-12)
    channels = []
    for ch in anim.get("channels", []):
        tgt = ch.get("target", {})
        if "node" not in tgt or tgt.get("path") not in ("translation", "rotation", "scale"):
            continue  # morph weights: not used by our GLBs
        smp = anim["samplers"][ch["sampler"]]
        times = accessor_array(doc, blob, smp["input"]).astype(np.float64).ravel()
        values = accessor_array(doc, blob, smp["output"]).astype(np.float64)
        if smp.get("interpolation", "LINEAR") == "CUBICSPLINE":  # (in-tangent, value, out-tangent) triples
            values = values.reshape(len(times), 3, -1)[:, 1]
        channels.append(_Channel(int(tgt["node"]), str(tgt["path"]), times, values.reshape(len(times), -1)))
    if not channels:
        return None
    scene = doc["scenes"][doc.get("scene", 0)]
    return HandClip(
        name=str(anim.get("name") or "animation 0"),
        duration=float(max(c.times[-1] for c in channels)),
        vertices=V,
        faces=F,
        weights=dense,
        bind=bind,
        joint_names=[str(nodes[j].get("name", j)) for j in joints],
        _joints=joints,
        _nodes=nodes,
        _roots=[int(r) for r in scene["nodes"]],
        _channels=channels,
    )
