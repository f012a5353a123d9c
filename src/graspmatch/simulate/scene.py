"""The simulated scene as MJCF: our hand with its wrist fixed, the object as a free body.

The hand (:func:`hand_mjcf`)
----------------------------
* One body per segment of :class:`~graspmatch.hand.HandModel`, nested as the kinematic chain,
  each placed in its parent by the segment's ``offset`` and ``rest`` rotation; the segment's
  DOFs are hinge joints at the body origin, in the model's application order (abduction, then
  flexion), with the model's axes and signs and :data:`~graspmatch.hand.model.JOINT_LIMITS_DEG`
  as ranges.  So MuJoCo's forward kinematics is exactly ``HandModel.forward`` (tested).
* Collision geometry: the closed meshes of :mod:`graspmatch.hand.geometry` (tapered capsules,
  the palm's sphere hull), the same the GLB export and the collision check use; they are convex,
  so MuJoCo's hull of each is the mesh itself.  Density 1100 kg/m^3 (soft tissue and bone).
* The palm body is fixed in the world at ``T_world_hand = T_world_object @ T_object_hand``.
* One position actuator per joint.  Force limits are the tendon model's joint torque capacity,
  :meth:`~graspmatch.hand.tendons.TendonModel.torque_range` (the torque each DOF gets with every
  tendon crossing it at full activation toward that side: ``[tau_min, tau_max]``, flexors
  stronger than extensors).  Gain ``kp = max(|tau_min|, tau_max) / SATURATION_RAD``: a joint held
  :data:`SATURATION_RAD` (45 deg) short of its target applies its whole capacity, one held the
  10 deg squeeze short of it about 22 % (a firm, not a maximal, grip).
* Hand-hand contacts are off (contype/conaffinity), only hand-object contacts are simulated.

The object
----------
A free body in the object frame (placed at ``R_world_object``, origin at the world origin),
mass from the run and inertia from the closed mesh (trimesh's solid inertia scaled to the mass;
a sphere-like estimate from the bounding box when the mesh is open), collision by the convex
pieces of :mod:`graspmatch.simulate.decompose`.  Friction ``mu`` on every geom (MuJoCo combines
a pair's coefficients by their maximum, so the pair gets ``mu``), elliptic friction cones with
``impratio`` 10 (less creep under static friction), condim 3.  A weld of the object to the world
holds it in place while the fingers settle; the protocol releases it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np
import trimesh
from numpy.typing import NDArray

from graspmatch.hand.geometry import local_meshes
from graspmatch.hand.model import JOINT_LIMITS_DEG, JOINT_NAMES, THUMB_CMC_FLEX_AXIS, HandModel
from graspmatch.hand.tendons import TendonModel

FloatArray = NDArray[np.float64]

#: Angle short of its target at which a joint's actuator reaches its torque capacity [rad] (ours).
SATURATION_RAD = float(np.deg2rad(45.0))
#: Density of the hand segments [kg/m^3] (soft tissue and bone).
HAND_DENSITY_KG_M3 = 1100.0
#: Joint damping [N m s/rad] and armature [kg m^2] of the finger joints (ours: damp the position
#: servo of a 10-40 g phalanx to about critical and keep a 2 ms step stable).
JOINT_DAMPING = 0.02
JOINT_ARMATURE = 2e-4
#: Integration step [s].
TIMESTEP_S = 0.002
#: Weld of the object during settling: MuJoCo solref (time constant, damping ratio).
WELD_SOLREF = (0.005, 1.0)

_UNIT = {"y": np.array([0.0, 1.0, 0.0]), "z": np.array([0.0, 0.0, 1.0]), "cmc": THUMB_CMC_FLEX_AXIS}


def _fmt(v: Sequence[float] | FloatArray) -> str:
    return " ".join(f"{float(x):.9g}" for x in np.asarray(v, dtype=float).reshape(-1))


def mat_to_quat(R: FloatArray) -> FloatArray:
    """Unit quaternion (w, x, y, z) of a rotation matrix (3, 3)."""
    import mujoco

    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=np.float64).reshape(9))
    return q


def quat_to_mat(q: FloatArray) -> FloatArray:
    """Rotation matrix (3, 3) of a quaternion (w, x, y, z)."""
    import mujoco

    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, np.asarray(q, dtype=np.float64) / np.linalg.norm(q))
    return R.reshape(3, 3)


def actuator_gains(tendons: TendonModel) -> tuple[FloatArray, FloatArray]:
    """Position gains (21,) [N m/rad] and force ranges (21, 2) [N m] of the joint actuators."""
    tr = tendons.torque_range()
    cap = np.maximum(-tr[:, 0], tr[:, 1])
    return cap / SATURATION_RAD, tr


def _stl(v: FloatArray, f: NDArray[np.int64]) -> bytes:
    m = trimesh.Trimesh(vertices=v, faces=f, process=False)
    return bytes(m.export(file_type="stl"))


@dataclass
class SceneSpec:
    """An MJCF scene: the XML text and the mesh files it references (name -> binary STL)."""

    xml: str
    assets: dict[str, bytes] = field(default_factory=dict)

    def write(self, path: str | Path) -> Path:
        """Write the XML to ``path`` and the meshes beside it (``<stem>_meshes/``)."""
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        mesh_dir = p.parent / f"{p.stem}_meshes"
        mesh_dir.mkdir(exist_ok=True)
        for name, data in self.assets.items():
            (mesh_dir / name).write_bytes(data)
        p.write_text(self.xml.replace('meshdir="."', f"meshdir={quoteattr(mesh_dir.name)}"), encoding="utf-8")
        return p


def build_scene(
    hand: HandModel,
    tendons: TendonModel,
    pieces: Sequence[tuple[FloatArray, NDArray[np.int64]]],
    *,
    mass_kg: float,
    com_object: FloatArray,
    inertia_object: FloatArray,
    R_world_object: FloatArray,
    T_object_hand: FloatArray,
    mu: float,
    q: FloatArray | None = None,
    name: str = "object",
) -> SceneSpec:
    """The MJCF scene of one grasp (see the module docstring).

    Args:
        hand: the hand model (size and side).
        tendons: the tendon model whose joint torque capacity sets the actuators.
        pieces: convex collision pieces (vertices, faces) of the object, object frame [m].
        mass_kg: object mass [kg].
        com_object: (3,) centre of mass, object frame [m].
        inertia_object: (3, 3) inertia tensor about the centre of mass, object axes [kg m^2].
        R_world_object: (3, 3) orientation of the object in the world.
        T_object_hand: (4, 4) hand pose in the object frame [m].
        mu: friction coefficient.
        q: (21,) joint angles stored as the model's key frame ``grasp`` (optional).
        name: object name (a comment in the XML).
    """
    S = hand.mirror
    left = hand.params.side == "left"
    kp, frange = actuator_gains(tendons)
    T_wo = np.eye(4)
    T_wo[:3, :3] = R_world_object
    T_wh = T_wo @ np.asarray(T_object_hand, dtype=np.float64)
    assets: dict[str, bytes] = {}
    meshes = local_meshes(hand)
    mesh_xml: list[str] = []
    for seg, m in zip(hand.segments, meshes, strict=True):
        v = np.asarray(m.vertices) @ S.T
        f = np.asarray(m.faces)[:, ::-1] if left else np.asarray(m.faces)
        fname = f"hand_{seg.name}.stl"
        assets[fname] = _stl(v, f)
        mesh_xml.append(f'    <mesh name="hand_{seg.name}" file="{fname}"/>')
    for i, (v, f) in enumerate(pieces):
        fname = f"object_{i:03d}.stl"
        assets[fname] = _stl(np.asarray(v), np.asarray(f))
        mesh_xml.append(f'    <mesh name="object_{i:03d}" file="{fname}"/>')

    children: dict[int, list[int]] = {}
    for i, seg in enumerate(hand.segments):
        children.setdefault(seg.parent, []).append(i)
    lim = {n: np.deg2rad(JOINT_LIMITS_DEG[n]) for n in JOINT_NAMES}
    joint_order: list[int] = []  # joints in declaration order (= qpos order)
    geom_attr = (
        f'contype="1" conaffinity="2" condim="3" friction="{mu:.6g} 0.005 0.0001" density="{HAND_DENSITY_KG_M3:g}"'
    )

    def body(i: int, indent: str) -> list[str]:
        seg = hand.segments[i]
        lines: list[str] = []
        if i == 0:
            pos, quat = T_wh[:3, 3], mat_to_quat(T_wh[:3, :3])
            lines.append(f'{indent}<body name="hand_palm" pos="{_fmt(pos)}" quat="{_fmt(quat)}">')
        else:
            pos = S @ seg.offset
            quat = mat_to_quat(S @ seg.rest @ S)
            lines.append(f'{indent}<body name="hand_{seg.name}" pos="{_fmt(pos)}" quat="{_fmt(quat)}">')
            for d, ax, sg in zip(seg.dofs, seg.axes, seg.signs, strict=True):
                axis = sg * _UNIT[ax]
                if left:
                    axis = -(S @ axis)  # a mirrored rotation axis flips sign (pseudovector)
                jn = JOINT_NAMES[d]
                joint_order.append(d)
                lo, hi = lim[jn]
                lines.append(
                    f'{indent}  <joint name="{jn}" type="hinge" axis="{_fmt(axis)}" range="{lo:.9g} {hi:.9g}" '
                    f'limited="true" damping="{JOINT_DAMPING:g}" armature="{JOINT_ARMATURE:g}"/>'
                )
        lines.append(
            f'{indent}  <geom name="hand_{seg.name}" type="mesh" mesh="hand_{seg.name}" {geom_attr} '
            'rgba="0.87 0.66 0.53 1"/>'
        )
        for c in children.get(i, []):
            lines += body(c, indent + "  ")
        lines.append(f"{indent}</body>")
        return lines

    I = 0.5 * (np.asarray(inertia_object, dtype=float) + np.asarray(inertia_object, dtype=float).T)
    full = (I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2])
    obj_lines = [
        f'    <body name="object" pos="{_fmt(T_wo[:3, 3])}" quat="{_fmt(mat_to_quat(T_wo[:3, :3]))}">',
        '      <freejoint name="object"/>',
        f'      <inertial pos="{_fmt(com_object)}" mass="{mass_kg:.9g}" fullinertia="{_fmt(full)}"/>',
    ]
    for i in range(len(pieces)):
        obj_lines.append(
            f'      <geom name="object_{i:03d}" type="mesh" mesh="object_{i:03d}" contype="2" conaffinity="1" '
            f'condim="3" friction="{mu:.6g} 0.005 0.0001" rgba="0.6 0.65 0.72 1"/>'
        )
    obj_lines.append("    </body>")
    act = [
        f'    <position name="{n}" joint="{n}" kp="{kp[j]:.9g}" forcelimited="true" '
        f'forcerange="{frange[j, 0]:.9g} {frange[j, 1]:.9g}" ctrlrange="{lim[n][0]:.9g} {lim[n][1]:.9g}" '
        'ctrllimited="true"/>'
        for j, n in enumerate(JOINT_NAMES)
    ]
    hand_xml = body(0, "    ")
    key = ""
    if q is not None:
        qk = np.asarray(q, dtype=float)
        qpos = np.concatenate([qk[joint_order], T_wo[:3, 3], mat_to_quat(T_wo[:3, :3])])
        key = f'  <keyframe>\n    <key name="grasp" qpos="{_fmt(qpos)}" ctrl="{_fmt(qk)}"/>\n  </keyframe>\n'
    xml = (
        f"<mujoco model={quoteattr('graspmatch: ' + name)}>\n"
        '  <compiler angle="radian" meshdir="." autolimits="true"/>\n'
        f'  <option timestep="{TIMESTEP_S:g}" gravity="0 0 -9.81" integrator="implicitfast" cone="elliptic" '
        'impratio="10"/>\n'
        '  <visual><global offwidth="800" offheight="600"/></visual>\n'
        "  <asset>\n" + "\n".join(mesh_xml) + "\n  </asset>\n"
        "  <worldbody>\n"
        '    <light pos="0 0 1" dir="0 0 -1" directional="true"/>\n'
        + "\n".join(hand_xml)
        + "\n"
        + "\n".join(obj_lines)
        + "\n  </worldbody>\n"
        f'  <equality>\n    <weld name="hold" body1="object" solref="{_fmt(WELD_SOLREF)}"/>\n  </equality>\n'
        "  <actuator>\n" + "\n".join(act) + "\n  </actuator>\n" + key + "</mujoco>\n"
    )
    return SceneSpec(xml, assets)


def compile_scene(spec: SceneSpec):  # -> mujoco.MjModel
    """Compile a scene into a MuJoCo model (meshes from memory)."""
    import mujoco

    from graspmatch.errors import SimulationError

    try:
        return mujoco.MjModel.from_xml_string(spec.xml, spec.assets)
    except ValueError as e:  # MuJoCo's compiler errors (bad mesh, ...)
        raise SimulationError(f"MuJoCo cannot compile the scene: {e}") from e
