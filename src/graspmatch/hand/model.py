"""The kinematic hand: frames, joints, limits, forward kinematics and contact Jacobians.

Conventions (fixed; other modules and outside checks rely on them)
-------------------------------------------------------------------
* **Hand frame** (right hand): origin at the wrist joint centre, taken on the axis of the 3rd
  metacarpal at the level of the distal wrist crease (where Buchholz et al. 1992 measure the joint
  locations from).  +x is distal along the 3rd metacarpal, +y palmar (out of the palm), +z radial
  (toward the thumb).  A grasp's pose is ``T_object_hand`` (4x4): it maps hand-frame points into
  the object frame, in metres.
* **Left hand**: the mirror image of the right hand through the hand frame's x-y plane.  The
  frame is still right-handed (x distal, y palmar, z = x cross y), so for a left hand +z points
  ulnar.  Joint angles mean the same motions on both hands.
* **Segment frames**: origin at the segment's proximal joint centre; x along the segment
  (distal), y toward the segment's pulp (palmar) side, z = x cross y.  For the fingers at zero
  angles these are parallel to the hand frame; the thumb's frame is turned so that its pulp faces
  the fingers.
* **Joints** (21 DOF, radians).  Each finger has ``mcp_abd`` (about the segment's y axis, first),
  ``mcp_flex`` (about the rotated z axis), ``pip_flex`` and ``dip_flex`` (about z).  The thumb has
  ``cmc_abd``/``cmc_flex`` and ``mcp_abd``/``mcp_flex`` (abduction axis first) and ``ip_flex``;
  the thumb's CMC flexion axis is oblique (:data:`THUMB_CMC_FLEX_AXIS`), so flexion pronates.
  Positive senses follow Table III of the paper (footnote b: flexors and adductors have positive
  moment arms):

  - ``*_flex > 0`` is flexion: the distal segment turns toward its pulp (palmar) side.
  - ``*_abd > 0`` is *adduction as Table III means it*:

    ===========  ====================================================================
    index        toward the middle finger (ulnar)
    middle       ulnar, the same sense as the index (Table III copies the index values;
                 its DI II and DI III both read "add", see ``tendons_notes.md``)
    ring         toward the middle finger (radial)
    little       toward the middle finger (radial)
    thumb        toward the palm plane and the index metacarpal (CMC and MCP)
    ===========  ====================================================================

Segment lengths come from hand length and breadth with Buchholz et al. (1992) proportions
(``HAND_PROPORTIONS``); joint limits are in :data:`JOINT_LIMITS_DEG` with their sources.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property, lru_cache

import numpy as np
from numpy.typing import NDArray

# re-exported: the names every module imports from graspmatch.hand.model
from graspmatch.hand.anatomy import (  # noqa: F401
    ABD_SIGN,
    DIGITS,
    FINGERS,
    HAND_PROPORTIONS,
    JOINT_INDEX,
    JOINT_LIMITS_DEG,
    JOINT_NAMES,
    N_DOF,
    RAY_BASE_X,
    REST_SPLAY,
    SEGMENT_INDEX,
    SEGMENT_NAMES,
    SEGMENT_THICKNESS,
    THUMB_CMC_FLEX_AXIS,
    THUMB_REST_AXIS,
    THUMB_REST_PULP,
    ContactPoint,
    FloatArray,
    HandParams,
    Kinematics,
    Segment,
    Side,
    _orthonormal_frame,
    _rot_axis,
    _rot_y,
    _rot_z,
)


@lru_cache(maxsize=16)
def _contact_points_for(params: HandParams) -> tuple[ContactPoint, ...]:
    """The 38 contact points of a hand size, built once (they need convex hulls and ray casts
    on the palm: ~0.3 s) and cached on disk by the size and the hand modules' source
    (:mod:`graspmatch.diskcache`)."""
    from graspmatch import diskcache
    from graspmatch.hand.contacts import build_contact_points

    def build() -> dict[str, np.ndarray]:
        cps = build_contact_points(HandModel(params))
        return {
            "id": np.array([c.id for c in cps], dtype=np.int64),
            "name": np.array([c.name for c in cps], dtype=str),
            "segment": np.array([c.segment for c in cps], dtype=np.int64),
            "local": np.array([c.local for c in cps], dtype=np.float64).reshape(-1, 3),
            "outward": np.array([c.outward for c in cps], dtype=np.float64).reshape(-1, 3),
        }

    code = diskcache.source_key(
        "graspmatch.hand.anatomy", "graspmatch.hand.model", "graspmatch.hand.geometry", "graspmatch.hand.contacts"
    )
    a = diskcache.cached("hand-contacts", diskcache.key_of(params, code), build, names=("id", "name", "local"))
    return tuple(
        ContactPoint(int(i), str(n), int(sg), loc.copy(), out.copy())
        for i, n, sg, loc, out in zip(a["id"], a["name"], a["segment"], a["local"], a["outward"], strict=True)
    )


@dataclass(frozen=True)
class HandModel:
    """The kinematic hand model: segments, joints, limits and the 38 potential contact points."""

    params: HandParams = field(default_factory=HandParams)

    # ------------------------------------------------------------------ structure
    @cached_property
    def segments(self) -> tuple[Segment, ...]:
        HL, HB = self.params.length_m, self.params.breadth_m
        segs: list[Segment] = [Segment("palm", -1, np.zeros(3), np.eye(3), (), (), (), 0.0, (0.0, 0.0))]
        for f in FINGERS:
            p = HAND_PROPORTIONS[f]
            th = SEGMENT_THICKNESS[f]
            base = SEGMENT_INDEX[f"{f}_proximal"]
            i0 = JOINT_INDEX[f"{f}_mcp_flex"]
            lens = (p["pp"] * HL, p["mp"] * HL, p["dp"] * HL)
            rad = tuple(t * HB / 2 for t in th)
            segs.append(
                Segment(
                    f"{f}_proximal",
                    0,
                    np.array([p["mcp_x"] * HL, 0.0, p["mcp_z"] * HB]),
                    _rot_y(-REST_SPLAY[f]),
                    (i0 + 1, i0),
                    ("y", "z"),
                    (ABD_SIGN[f], 1.0),
                    lens[0],
                    (rad[0], 0.5 * (rad[0] + rad[1])),
                )
            )
            segs.append(
                Segment(
                    f"{f}_middle",
                    base,
                    np.array([lens[0], 0.0, 0.0]),
                    np.eye(3),
                    (i0 + 2,),
                    ("z",),
                    (1.0,),
                    lens[1],
                    (0.5 * (rad[0] + rad[1]), 0.5 * (rad[1] + rad[2])),
                )
            )
            segs.append(
                Segment(
                    f"{f}_distal",
                    base + 1,
                    np.array([lens[1], 0.0, 0.0]),
                    np.eye(3),
                    (i0 + 3,),
                    ("z",),
                    (1.0,),
                    lens[2],
                    (0.5 * (rad[1] + rad[2]), rad[2] * 0.85),
                )
            )
        p = HAND_PROPORTIONS["thumb"]
        th = SEGMENT_THICKNESS["thumb"]
        rad = tuple(t * HB / 2 for t in th)
        t0 = JOINT_INDEX["thumb_cmc_flex"]
        lens = (p["mc"] * HL, p["pp"] * HL, p["dp"] * HL)
        segs.append(
            Segment(
                "thumb_metacarpal",
                0,
                np.array([p["cmc_x"] * HL, p["cmc_y"] * HB, p["cmc_z"] * HB]),
                _orthonormal_frame(THUMB_REST_AXIS, THUMB_REST_PULP),
                (t0 + 1, t0),
                ("y", "cmc"),
                (ABD_SIGN["thumb"], 1.0),
                lens[0],
                (rad[0], 0.5 * (rad[0] + rad[1])),
            )
        )
        segs.append(
            Segment(
                "thumb_proximal",
                len(segs) - 1,
                np.array([lens[0], 0.0, 0.0]),
                np.eye(3),
                (t0 + 3, t0 + 2),
                ("y", "z"),
                (ABD_SIGN["thumb"], 1.0),
                lens[1],
                (0.5 * (rad[0] + rad[1]) * 0.8, 0.5 * (rad[1] + rad[2])),
            )
        )
        segs.append(
            Segment(
                "thumb_distal",
                len(segs) - 1,
                np.array([lens[1], 0.0, 0.0]),
                np.eye(3),
                (t0 + 4,),
                ("z",),
                (1.0,),
                lens[2],
                (0.5 * (rad[1] + rad[2]), rad[2] * 0.85),
            )
        )
        assert tuple(s.name for s in segs) == SEGMENT_NAMES
        return tuple(segs)

    @cached_property
    def joint_limits(self) -> FloatArray:
        """(21, 2) lower and upper joint limits [rad]."""
        return np.deg2rad(np.array([JOINT_LIMITS_DEG[n] for n in JOINT_NAMES], dtype=float))

    @cached_property
    def ancestors(self) -> NDArray[np.bool_]:
        """(16, 21) True where a DOF moves a segment."""
        out = np.zeros((len(SEGMENT_NAMES), N_DOF), dtype=bool)
        for i, _seg in enumerate(self.segments):
            j = i
            while j > 0:
                for d in self.segments[j].dofs:
                    out[i, d] = True
                j = self.segments[j].parent
        return out

    @cached_property
    def mirror(self) -> FloatArray:
        """(3, 3) reflection applied to right-hand geometry for a left hand (identity if right)."""
        return np.diag([1.0, 1.0, -1.0]) if self.params.side == "left" else np.eye(3)

    # ------------------------------------------------------------------ kinematics
    def zero_pose(self) -> FloatArray:
        """(21,) all-zero joint angles (flat hand) [rad]."""
        return np.zeros(N_DOF)

    def clip(self, q: FloatArray) -> FloatArray:
        """Clip joint angles (21,) [rad] into the joint limits."""
        lim = self.joint_limits
        return np.clip(q, lim[:, 0], lim[:, 1])

    def forward(self, q: FloatArray) -> Kinematics:
        """Forward kinematics of the right-hand chain, mirrored for a left hand.

        Args:
            q: (21,) joint angles [rad] in :data:`JOINT_NAMES` order.

        Returns:
            Segment poses, joint origins and joint axes in the hand frame.
        """
        q = np.asarray(q, dtype=np.float64)
        if q.shape != (N_DOF,):
            raise ValueError(f"joint angles must have shape ({N_DOF},), got {q.shape}")
        n = len(SEGMENT_NAMES)
        R = np.zeros((n, 3, 3))
        t = np.zeros((n, 3))
        origin = np.zeros((N_DOF, 3))
        axis = np.zeros((N_DOF, 3))
        R[0] = np.eye(3)
        unit = {"y": np.array([0.0, 1.0, 0.0]), "z": np.array([0.0, 0.0, 1.0]), "cmc": THUMB_CMC_FLEX_AXIS}
        for i in range(1, n):
            seg = self.segments[i]
            Rp, tp = R[seg.parent], t[seg.parent]
            Ri = Rp @ seg.rest
            ti = tp + Rp @ seg.offset
            for d, ax, sg in zip(seg.dofs, seg.axes, seg.signs, strict=True):
                axis[d] = sg * (Ri @ unit[ax])
                origin[d] = ti
                if ax == "y":
                    Ri = Ri @ _rot_y(sg * q[d])
                elif ax == "z":
                    Ri = Ri @ _rot_z(sg * q[d])
                else:
                    Ri = Ri @ _rot_axis(unit[ax], sg * q[d])
            R[i], t[i] = Ri, ti
        S = self.mirror
        if self.params.side == "left":
            # Reflect positions; a reflected rotation axis flips sign (axes are pseudovectors).
            t = t @ S.T
            origin = origin @ S.T
            axis = -(axis @ S.T)
            R = S @ R @ S
        T = np.zeros((n, 4, 4))
        T[:, :3, :3] = R
        T[:, :3, 3] = t
        T[:, 3, 3] = 1.0
        return Kinematics(T, origin, axis)

    # ------------------------------------------------------------------ contact points
    @cached_property
    def contact_points(self) -> tuple[ContactPoint, ...]:
        """The 38 potential contact points (see :mod:`graspmatch.hand.contacts`)."""
        return _contact_points_for(self.params)

    @cached_property
    def contact_names(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.contact_points)

    def contact_id(self, name: str) -> int:
        """Id of a contact point by name; raises KeyError listing valid names."""
        try:
            return self.contact_names.index(name)
        except ValueError:
            raise KeyError(f"unknown contact point {name!r}; valid: {', '.join(self.contact_names)}") from None

    @cached_property
    def _contact_arrays(self) -> tuple[NDArray[np.int64], FloatArray, FloatArray]:
        seg = np.array([c.segment for c in self.contact_points], dtype=np.int64)
        loc = np.array([c.local for c in self.contact_points])
        out = np.array([c.outward for c in self.contact_points])
        return seg, loc, out

    def points_on_segments(self, kin: Kinematics, segment: NDArray[np.int64], local: FloatArray) -> FloatArray:
        """Hand-frame positions (n, 3) of points given in segment frames.

        Args:
            kin: forward kinematics.
            segment: (n,) segment index per point.
            local: (n, 3) right-hand segment-frame coordinates [m].
        """
        S = self.mirror
        loc = local @ S.T  # mirrored local geometry (S R S (S p) = S R p)
        T = kin.T_hand_segment[segment]
        return np.einsum("nij,nj->ni", T[:, :3, :3], loc) + T[:, :3, 3]

    def contact_positions(self, q: FloatArray, ids: NDArray[np.int64] | None = None) -> FloatArray:
        """Hand-frame positions (n, 3) [m] of potential contact points (all 38 if ids is None)."""
        kin = self.forward(q)
        seg, loc, _ = self._contact_arrays
        if ids is not None:
            ids = np.asarray(ids, dtype=np.int64)
            seg, loc = seg[ids], loc[ids]
        return self.points_on_segments(kin, seg, loc)

    def contact_outward(self, q: FloatArray, ids: NDArray[np.int64] | None = None) -> FloatArray:
        """Hand-frame unit outward skin normals (n, 3) at the contact points."""
        kin = self.forward(q)
        seg, _, out = self._contact_arrays
        if ids is not None:
            ids = np.asarray(ids, dtype=np.int64)
            seg, out = seg[ids], out[ids]
        S = self.mirror
        return np.einsum("nij,nj->ni", kin.T_hand_segment[seg][:, :3, :3], out @ S.T)

    def point_jacobian(self, kin: Kinematics, segment: NDArray[np.int64], p_hand: FloatArray) -> FloatArray:
        """Jacobians (n, 3, 21) of hand-frame points fixed to segments.

        Column j is d p / d q_j = axis_j x (p - origin_j) for the DOFs proximal to the segment and
        zero otherwise [m/rad].
        """
        seg = np.asarray(segment, dtype=np.int64)
        mask = self.ancestors[seg]  # (n, 21)
        r = p_hand[:, None, :] - kin.joint_origin[None, :, :]  # (n, 21, 3)
        cols = np.cross(kin.joint_axis[None, :, :], r)  # (n, 21, 3)
        cols *= mask[:, :, None]
        return np.transpose(cols, (0, 2, 1))

    def contact_jacobian(self, q: FloatArray, ids: NDArray[np.int64] | None = None) -> FloatArray:
        """Contact Jacobians (n, 3, 21) in the hand frame [m/rad] (all 38 points if ids is None).

        For a pose ``T_object_hand`` the object-frame Jacobian is ``R_object_hand @ J``.
        """
        kin = self.forward(q)
        seg, loc, _ = self._contact_arrays
        if ids is not None:
            ids = np.asarray(ids, dtype=np.int64)
            seg, loc = seg[ids], loc[ids]
        p = self.points_on_segments(kin, seg, loc)
        return self.point_jacobian(kin, seg, p)

    # ------------------------------------------------------------------ conversions
    def angles_from_dict(self, angles: dict[str, float]) -> FloatArray:
        """(21,) vector from a name -> radians mapping; missing names are 0; unknown names raise."""
        bad = sorted(set(angles) - set(JOINT_NAMES))
        if bad:
            raise KeyError(f"unknown joint names {bad}; valid: {', '.join(JOINT_NAMES)}")
        return np.array([float(angles.get(n, 0.0)) for n in JOINT_NAMES])

    @staticmethod
    def angles_to_dict(q: FloatArray) -> dict[str, float]:
        """Name -> radians mapping from a (21,) vector."""
        return {n: float(v) for n, v in zip(JOINT_NAMES, np.asarray(q, dtype=float), strict=True)}
