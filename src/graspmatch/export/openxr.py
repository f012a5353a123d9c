"""A grasp's hand as the 26 OpenXR hand joints (``XR_EXT_hand_tracking``).

Joint set, order, names and axes follow the OpenXR specification, extension
``XR_EXT_hand_tracking`` (OpenXR 1.0/1.1 specification, chapter "List of Extensions", section
``XR_EXT_hand_tracking``, subsection "Conventions of hand joints", enum ``XrHandJointEXT`` and
struct ``XrHandJointLocationEXT``):

* 26 joints, indexed by ``XrHandJointEXT``: palm, wrist, then the thumb's metacarpal, proximal,
  distal and tip, then metacarpal, proximal, intermediate, distal and tip of the index, middle,
  ring and little fingers (:data:`XR_HAND_JOINTS`).
* A finger joint (except the tips) is named after the bone it starts, at the bone's end away
  from the fingertip: ``..._PROXIMAL_EXT`` is at the knuckle (MCP), ``..._METACARPAL_EXT`` at the
  base of the metacarpal.  Its +Z axis ("backward") is parallel to that bone and points away from
  the fingertip, +Y ("up") points out of the back of the finger, perpendicular to the nail, and
  +X = Y x Z (right-handed).  A tip takes the orientation of the distal bone.
* The wrist joint is at the wrist's pivot; its +Z is parallel to the line from the wrist to the
  middle finger's metacarpal joint, away from the fingertips; +Y out of the back of the hand.
* The palm joint is at the centre of the middle finger's metacarpal bone, +Z along that bone away
  from the fingertips, +Y perpendicular to the palm toward the back of the hand.
* ``radius``: the distance from the joint to the skin [m].
* Poses are ``XrPosef``: position (x, y, z) [m] and orientation as the quaternion
  ``XrQuaternionf`` (x, y, z, w).

Mapping from graspmatch's frames (``graspmatch.hand.model``: segment x distal, y palmar,
z = x cross y): OpenXR Z = -x, Y = -y, X = -z for every segment joint, on either hand.  The
palm and the metacarpals do not move in our model (the palm is one rigid segment); their joints
sit on the rays from the carpometacarpal bases to the knuckles.  Our wrist joint centre (the hand
frame's origin) is the OpenXR wrist.  The tips are the ends of the distal segments' axes, the
forward-kinematics fingertips, so ``position`` of a tip joint is our FK tip exactly; their radius
is the distal capsule's end radius.

Two frames are given for every joint: the object frame (the grasp's, as ``T_object_hand``) and
the OpenXR wrist joint's frame (``wrist``), which is what a runtime's hand joints are relative to
once the wrist pose is factored out.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from graspmatch.hand.model import FINGERS, HAND_PROPORTIONS, RAY_BASE_X, SEGMENT_INDEX, FloatArray, HandModel

#: The ``XrHandJointEXT`` names, in enum order (value = index).
XR_HAND_JOINTS: tuple[str, ...] = (
    "XR_HAND_JOINT_PALM_EXT",
    "XR_HAND_JOINT_WRIST_EXT",
    "XR_HAND_JOINT_THUMB_METACARPAL_EXT",
    "XR_HAND_JOINT_THUMB_PROXIMAL_EXT",
    "XR_HAND_JOINT_THUMB_DISTAL_EXT",
    "XR_HAND_JOINT_THUMB_TIP_EXT",
    *(
        f"XR_HAND_JOINT_{f.upper()}_{b}_EXT"
        for f in FINGERS
        for b in ("METACARPAL", "PROXIMAL", "INTERMEDIATE", "DISTAL", "TIP")
    ),
)
XR_HAND_JOINT_COUNT = 26
assert len(XR_HAND_JOINTS) == XR_HAND_JOINT_COUNT

#: Joints of each digit from the base to the tip (indices into XR_HAND_JOINTS), for bone lengths.
DIGIT_CHAINS: dict[str, tuple[int, ...]] = {
    "thumb": (2, 3, 4, 5),
    **{f: tuple(range(6 + 5 * k, 11 + 5 * k)) for k, f in enumerate(FINGERS)},
}


def _frame(z_back: FloatArray, y_up: FloatArray) -> FloatArray:
    """Rotation with columns X, Y, Z from the backward and (approximately) up directions."""
    z = z_back / np.linalg.norm(z_back)
    y = y_up - z * (z @ y_up)
    y /= np.linalg.norm(y)
    return np.column_stack([np.cross(y, z), y, z])


def _quat_xyzw(R: FloatArray) -> FloatArray:
    """Unit quaternions (x, y, z, w), w >= 0, of rotations (..., 3, 3)."""
    from scipy.spatial.transform import Rotation

    R = np.asarray(R, dtype=float)
    q = Rotation.from_matrix(R.reshape(-1, 3, 3)).as_quat()
    q *= np.where(q[:, 3:4] < 0, -1.0, 1.0)
    return q.reshape(*R.shape[:-2], 4)


def joint_frames_hand(hand: HandModel, q: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The 26 joints in the hand frame: positions (26, 3), rotations (26, 3, 3) (columns X, Y, Z
    of the OpenXR joint axes) and radii (26,) [m]."""
    from graspmatch.export.skinned import combine_sdf, segment_sdfs
    from graspmatch.hand.model import HandParams

    p = hand.params
    right = HandModel(HandParams(p.length_m, p.breadth_m, "right"))
    kin = right.forward(np.asarray(q, dtype=float))
    T = kin.T_hand_segment
    HL, HB = p.length_m, p.breadth_m
    pos = np.zeros((26, 3))
    rot = np.zeros((26, 3, 3))
    dorsal = np.array([0.0, -1.0, 0.0])

    base_mid = np.array([RAY_BASE_X * HL, 0.0, 0.0])
    mcp_mid = np.array([HAND_PROPORTIONS["middle"]["mcp_x"] * HL, 0.0, 0.0])
    pos[0] = 0.5 * (base_mid + mcp_mid)
    rot[0] = _frame(base_mid - mcp_mid, dorsal)
    pos[1] = 0.0
    rot[1] = _frame(-base_mid, dorsal)

    def segment_joint(k: int, seg: str, at_end: bool = False) -> None:
        Ts = T[SEGMENT_INDEX[seg]]
        R = Ts[:3, :3]
        pos[k] = Ts[:3, 3] + (R[:, 0] * right.segments[SEGMENT_INDEX[seg]].length if at_end else 0.0)
        rot[k] = np.column_stack([-R[:, 2], -R[:, 1], -R[:, 0]])

    segment_joint(2, "thumb_metacarpal")
    segment_joint(3, "thumb_proximal")
    segment_joint(4, "thumb_distal")
    segment_joint(5, "thumb_distal", at_end=True)
    for k, f in enumerate(FINGERS):
        j0 = 6 + 5 * k
        pr = HAND_PROPORTIONS[f]
        base = np.array([RAY_BASE_X * HL, 0.0, pr["base_z"] * HB])
        mcp = np.array([pr["mcp_x"] * HL, 0.0, pr["mcp_z"] * HB])
        pos[j0] = base
        rot[j0] = _frame(base - mcp, dorsal)
        segment_joint(j0 + 1, f"{f}_proximal")
        segment_joint(j0 + 2, f"{f}_middle")
        segment_joint(j0 + 3, f"{f}_distal")
        segment_joint(j0 + 4, f"{f}_distal", at_end=True)

    radius = -combine_sdf(segment_sdfs(right, T, pos))
    for k, f in enumerate(("thumb", *FINGERS)):
        tip = 5 if f == "thumb" else 10 + 5 * (k - 1)
        radius[tip] = right.segments[SEGMENT_INDEX[f"{f}_distal"]].radius[1]
    if p.side == "left":
        S = np.diag([1.0, 1.0, -1.0])
        pos = pos @ S
        Y = rot[:, :, 1] @ S
        Z = rot[:, :, 2] @ S
        rot = np.stack([np.cross(Y, Z), Y, Z], axis=-1)
    return pos, rot, radius


def openxr_joints(hand: HandModel, q: FloatArray, T_object_hand: FloatArray) -> dict[str, Any]:
    """The 26 OpenXR hand joints of a grasp, as a plain JSON-ready dict.

    Args:
        hand: the hand model (size and side).
        q: (21,) joint angles [rad].
        T_object_hand: (4, 4) wrist pose in the object frame.

    Returns:
        ``{"extension", "hand", "units", "quaternion_order", "joints": [26 x {"index", "name",
        "radius_m", "object": {"position", "orientation"}, "wrist": {"position",
        "orientation"}}]}``.
    """
    T = np.asarray(T_object_hand, dtype=float)
    pos, rot, radius = joint_frames_hand(hand, q)
    P_obj = pos @ T[:3, :3].T + T[:3, 3]
    R_obj = T[:3, :3][None] @ rot
    Rw, pw = rot[1], pos[1]
    P_wr = (pos - pw) @ Rw
    R_wr = Rw.T[None] @ rot
    Q_obj, Q_wr = _quat_xyzw(R_obj), _quat_xyzw(R_wr)
    joints = []
    for i, name in enumerate(XR_HAND_JOINTS):
        joints.append(
            {
                "index": i,
                "name": name,
                "radius_m": float(radius[i]),
                "object": {"position": P_obj[i].tolist(), "orientation": Q_obj[i].tolist()},
                "wrist": {"position": P_wr[i].tolist(), "orientation": Q_wr[i].tolist()},
            }
        )
    return {
        "extension": "XR_EXT_hand_tracking",
        "hand": "XR_HAND_LEFT_EXT" if hand.params.side == "left" else "XR_HAND_RIGHT_EXT",
        "units": "m",
        "quaternion_order": "xyzw",
        "frames": {
            "object": "the grasp's object frame (as T_object_hand)",
            "wrist": "the XR_HAND_JOINT_WRIST_EXT joint's own frame",
        },
        "joints": joints,
    }


def fk_tips(hand: HandModel, q: FloatArray) -> dict[str, FloatArray]:
    """Our forward-kinematics fingertips (hand frame): the end of each distal segment's axis."""
    kin = hand.forward(np.asarray(q, dtype=float))
    out = {}
    for f in ("thumb", *FINGERS):
        i = SEGMENT_INDEX[f"{f}_distal"]
        Ts = kin.T_hand_segment[i]
        out[f] = Ts[:3, 3] + Ts[:3, 0] * hand.segments[i].length
    return out
