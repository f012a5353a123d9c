"""Corresponding keypoints on a source hand (a GraspIt! hand) and on our hand.

Keypoints, per digit (``index``, ``middle``, ``ring``, ``little``, ``thumb``):

* the joint centres: for a finger ``mcp``, ``pip``, ``dip``; for the thumb ``cmc``, ``mcp``,
  ``ip``.  On a GraspIt! chain these are the distinct origins of its DH frames (the base frame,
  then every joint frame that moves away from the previous one); on our hand the origins of the
  segments' proximal joints (:meth:`HandModel.forward`);
* ``tip``: the fingertip.  GraspIt!: the vertex of the chain's last link farthest from that
  link's origin (the distal joint); ours: the end of the distal capsule (its length plus its tip
  radius along the segment axis);
* ``pad``: the distal pulp.  GraspIt!: the vertex of the last link, between 40 % and 70 % of
  the way from the distal joint to the tip, farthest along the direction the tip moves when the
  last joint flexes (the palmar side); ours: the ``*_distal_pad`` contact point.

Keypoints are points fixed to a link (GraspIt!) or a segment (ours), so the whole set follows
forward kinematics.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from graspmatch.hand.model import DIGITS, FINGERS, SEGMENT_INDEX, HandModel, Kinematics
from graspmatch.retarget.graspit import GraspItHand

FloatArray = NDArray[np.float64]

FINGER_JOINTS = ("mcp", "pip", "dip")
THUMB_JOINTS = ("cmc", "mcp", "ip")


def keypoint_names(pads: bool = True) -> tuple[str, ...]:
    """Keypoint names in a fixed order (digits in :data:`DIGITS` order)."""
    out = []
    for d in DIGITS:
        joints = THUMB_JOINTS if d == "thumb" else FINGER_JOINTS
        out += [f"{d}_{j}" for j in joints] + [f"{d}_tip"] + ([f"{d}_pad"] if pads else [])
    return tuple(out)


@dataclass(frozen=True)
class SourceKeypoints:
    """Keypoints of a GraspIt! hand as (chain, frame index, local point): the point ``local`` in
    the chain frame ``frame`` (0 = base, k = after joint k)."""

    hand: GraspItHand
    names: tuple[str, ...]
    chain: NDArray[np.int64]
    frame: NDArray[np.int64]
    local: FloatArray

    def positions(self, dofs: FloatArray, T_object_palm: FloatArray | None = None) -> FloatArray:
        """(k, 3) keypoints in the object frame [m] (palm frame if ``T_object_palm`` is None)."""
        q = np.asarray(dofs, dtype=np.float64)
        frames = [c.frames(q) for c in self.hand.chains]
        out = np.empty((len(self.names), 3))
        for i, (c, f, p) in enumerate(zip(self.chain, self.frame, self.local, strict=True)):
            T = frames[c][f]
            out[i] = T[:3, :3] @ p + T[:3, 3]
        if T_object_palm is not None:
            T0 = np.asarray(T_object_palm, dtype=np.float64)
            out = out @ T0[:3, :3].T + T0[:3, 3]
        return out


def source_keypoints(hand: GraspItHand, pads: bool = True) -> SourceKeypoints:
    """The keypoints of a GraspIt! hand whose chains are the five digits (see the module docstring)."""
    by_digit = {c.digit: i for i, c in enumerate(hand.chains)}
    missing = [d for d in DIGITS if d not in by_digit]
    if missing:
        from graspmatch.retarget.graspit import HandFolderError

        raise HandFolderError(
            hand.source,
            f"has no chain for {', '.join(missing)} (link names {', '.join(c.links[0].name for c in hand.chains)})",
        )
    rest = np.zeros(hand.n_dofs)
    names, chains, frames, locals_ = [], [], [], []
    for d in DIGITS:
        ci = by_digit[d]
        c = hand.chains[ci]
        F = c.frames(rest)
        distinct = [0]
        for k in range(1, len(F)):
            if np.linalg.norm(F[k][:3, 3] - F[distinct[-1]][:3, 3]) > 1e-6:
                distinct.append(k)
        joints = THUMB_JOINTS if d == "thumb" else FINGER_JOINTS
        if len(distinct) < len(joints):
            from graspmatch.retarget.graspit import HandFolderError

            raise HandFolderError(
                hand.source, f"the {d} chain has {len(distinct)} distinct joint centres, not {len(joints)}"
            )
        for j, k in zip(joints, distinct[: len(joints)], strict=True):
            names.append(f"{d}_{j}")
            chains.append(ci)
            frames.append(k)
            locals_.append(np.zeros(3))
        last = c.links[-1]
        fk = last.last_joint + 1
        V = last.vertices
        r = np.linalg.norm(V, axis=1)
        tip = V[int(np.argmax(r))]
        names.append(f"{d}_tip")
        chains.append(ci)
        frames.append(fk)
        locals_.append(tip.copy())
        if pads:
            # palmar direction: how the tip moves (in the link frame) when the last joint flexes
            j = c.joints[last.last_joint]
            dq = np.zeros(hand.n_dofs)
            dq[j.dof] = 1e-3
            F1 = c.frames(rest + dq)
            T0, T1 = F[fk], F1[fk]
            tip1 = np.linalg.solve(T0, np.append(T1[:3, :3] @ tip + T1[:3, 3], 1.0))[:3]
            palmar = tip1 - tip
            palmar /= np.linalg.norm(palmar)
            axis = tip / np.linalg.norm(tip)
            frac = (V @ axis) / np.linalg.norm(tip)
            band = np.flatnonzero((frac >= 0.4) & (frac <= 0.7))
            pick = band[int(np.argmax(V[band] @ palmar))] if len(band) else int(np.argmax(V @ palmar))
            names.append(f"{d}_pad")
            chains.append(ci)
            frames.append(fk)
            locals_.append(V[pick].copy())
    return SourceKeypoints(hand, tuple(names), np.array(chains), np.array(frames), np.array(locals_))


@dataclass(frozen=True)
class HandKeypoints:
    """Keypoints of our hand as (segment index, right-hand segment-frame point [m])."""

    names: tuple[str, ...]
    segment: NDArray[np.int64]
    local: FloatArray

    def positions(self, hand: HandModel, kin: Kinematics) -> FloatArray:
        """(k, 3) keypoints in the hand frame [m]."""
        return hand.points_on_segments(kin, self.segment, self.local)


def hand_keypoints(hand: HandModel, pads: bool = True, extra: dict[str, FloatArray] | None = None) -> HandKeypoints:
    """Our hand's keypoints (see the module docstring); ``extra`` adds palm-fixed points
    (name -> hand-frame point [m]) at the end."""
    segs = hand.segments
    names, seg, loc = [], [], []
    for d in DIGITS:
        if d == "thumb":
            chain = ("thumb_metacarpal", "thumb_proximal", "thumb_distal")
            joints = THUMB_JOINTS
        else:
            chain = (f"{d}_proximal", f"{d}_middle", f"{d}_distal")
            joints = FINGER_JOINTS
        for j, s in zip(joints, chain, strict=True):
            names.append(f"{d}_{j}")
            seg.append(SEGMENT_INDEX[s])
            loc.append(np.zeros(3))
        distal = segs[SEGMENT_INDEX[chain[-1]]]
        names.append(f"{d}_tip")
        seg.append(SEGMENT_INDEX[chain[-1]])
        loc.append(np.array([distal.length + distal.radius[1], 0.0, 0.0]))
        if pads:
            cp = hand.contact_points[hand.contact_id(f"{d}_distal_pad")]
            names.append(f"{d}_pad")
            seg.append(cp.segment)
            loc.append(np.asarray(cp.local, dtype=float))
    for n, p in (extra or {}).items():
        names.append(n)
        seg.append(0)
        loc.append(np.asarray(p, dtype=float))
    return HandKeypoints(tuple(names), np.array(seg, dtype=np.int64), np.array(loc))


__all__ = [
    "FINGERS",
    "HandKeypoints",
    "SourceKeypoints",
    "hand_keypoints",
    "keypoint_names",
    "source_keypoints",
]
