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
from typing import Literal

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
Side = Literal["right", "left"]

FINGERS: tuple[str, ...] = ("index", "middle", "ring", "little")
DIGITS: tuple[str, ...] = (*FINGERS, "thumb")

JOINT_NAMES: tuple[str, ...] = tuple(
    [f"{f}_{d}" for f in FINGERS for d in ("mcp_flex", "mcp_abd", "pip_flex", "dip_flex")]
    + ["thumb_cmc_flex", "thumb_cmc_abd", "thumb_mcp_flex", "thumb_mcp_abd", "thumb_ip_flex"]
)
N_DOF = len(JOINT_NAMES)
JOINT_INDEX: dict[str, int] = {n: i for i, n in enumerate(JOINT_NAMES)}

SEGMENT_NAMES: tuple[str, ...] = tuple(
    ["palm"]
    + [f"{f}_{s}" for f in FINGERS for s in ("proximal", "middle", "distal")]
    + ["thumb_metacarpal", "thumb_proximal", "thumb_distal"]
)
SEGMENT_INDEX: dict[str, int] = {n: i for i, n in enumerate(SEGMENT_NAMES)}

#: Active joint limits in degrees, (lower, upper), positive = flexion / adduction.  Flexion
#: ranges are the "stringent" functional ranges the paper asks for (Sec. VII): AAOS active ROM
#: cut toward the functional ranges of Hume et al. 1990 and Bain et al. 2015 (anthropometry.md,
#: section b).  Ab/adduction +-20 deg (AAOS "0-20"), the little finger 30 deg outward.  The thumb's
#: rest pose is about 35 deg out of the palm plane, so its CMC adducts up to 35 deg (into the
#: palm plane, beside the index) and abducts 50 deg (AAOS palmar abduction 45-70 deg).
JOINT_LIMITS_DEG: dict[str, tuple[float, float]] = {
    **{f"{f}_mcp_flex": (-10.0, 90.0) for f in FINGERS},
    "index_mcp_abd": (-20.0, 20.0),
    "middle_mcp_abd": (-20.0, 20.0),
    "ring_mcp_abd": (-20.0, 20.0),
    "little_mcp_abd": (-30.0, 20.0),
    **{f"{f}_pip_flex": (0.0, 105.0) for f in FINGERS},
    **{f"{f}_dip_flex": (-5.0, 80.0) for f in FINGERS},
    "thumb_cmc_flex": (-20.0, 50.0),
    "thumb_cmc_abd": (-50.0, 35.0),
    "thumb_mcp_flex": (-10.0, 55.0),
    "thumb_mcp_abd": (-15.0, 15.0),
    "thumb_ip_flex": (-15.0, 80.0),
}

#: Buchholz et al. (1992) proportions.  Lengths are fractions of hand length HL (wrist crease to
#: middle fingertip); radio-ulnar offsets are fractions of hand breadth HB (anthropometry.md (a)).
HAND_PROPORTIONS: dict[str, dict[str, float]] = {
    # mcp_x: axial MCP location (x HL); mcp_z: radio-ulnar MCP location (x HB);
    # base_z: radio-ulnar CMC (ray base) location (x HB); lengths of the three phalanges (x HL).
    "index": {"mcp_x": 0.447, "mcp_z": 0.251, "base_z": 0.126, "pp": 0.245, "mp": 0.143, "dp": 0.097},
    "middle": {"mcp_x": 0.446, "mcp_z": 0.0, "base_z": 0.0, "pp": 0.266, "mp": 0.170, "dp": 0.108},
    "ring": {"mcp_x": 0.409, "mcp_z": -0.206, "base_z": -0.129, "pp": 0.244, "mp": 0.165, "dp": 0.107},
    "little": {"mcp_x": 0.368, "mcp_z": -0.402, "base_z": -0.223, "pp": 0.204, "mp": 0.117, "dp": 0.093},
    # thumb: CMC at (cmc_x HL, cmc_y HB, cmc_z HB); metacarpal, proximal, distal lengths (x HL).
    "thumb": {"cmc_x": 0.073, "cmc_y": 0.10, "cmc_z": 0.196, "mc": 0.251, "pp": 0.196, "dp": 0.158},
}
#: Axial location of the ray bases (CMC joints) for the palm points, x HL.
RAY_BASE_X = 0.073

#: Segment thickness (diameter) as a fraction of HB, after Sancho-Bru's measurements quoted in
#: anthropometry.md (index 0.229/0.198/0.176; thumb metacarpal 0.438 with the thenar bulk); the
#: other fingers taper in the same ratios (ours).
SEGMENT_THICKNESS: dict[str, tuple[float, float, float]] = {
    "index": (0.229, 0.198, 0.176),
    "middle": (0.226, 0.198, 0.178),
    "ring": (0.210, 0.182, 0.166),
    "little": (0.186, 0.164, 0.150),
    "thumb": (0.360, 0.236, 0.214),
}

#: Rest splay of the fingers about the palm normal, rad (ours): fingers fan out slightly when
#: straight.  Positive is radial.
REST_SPLAY: dict[str, float] = {"index": 0.06, "middle": 0.0, "ring": -0.06, "little": -0.14}

#: Sign that turns a positive ``mcp_abd`` (adduction, Table III) into a rotation about the
#: segment's +y axis (which moves the finger ulnar, toward -z).
ABD_SIGN: dict[str, float] = {"index": 1.0, "middle": 1.0, "ring": -1.0, "little": -1.0, "thumb": 1.0}

#: Rest direction of the thumb metacarpal and of its pulp normal in the hand frame (ours): the
#: metacarpal points distally, radially and somewhat palmar; the pulp faces the fingers.
THUMB_REST_AXIS = (0.80, 0.32, 0.55)
THUMB_REST_PULP = (0.0, 0.55, -0.85)


#: Local axis of thumb CMC flexion (ours): the segment's z axis tilted 30 deg toward -x, so that
#: flexing the thumb across the palm also pronates it (turns its pulp toward the fingers), as the
#: oblique CMC axes of the real thumb do (Hollister et al. 1992); with orthogonal axes a 5-DOF
#: thumb cannot put its pad on a flat object held on the fingers.
THUMB_CMC_FLEX_AXIS = np.array([-np.sin(np.deg2rad(30.0)), 0.0, np.cos(np.deg2rad(30.0))])


def _rot_axis(u: FloatArray, a: float) -> FloatArray:
    """Rotation by ``a`` [rad] about the unit axis ``u`` (Rodrigues)."""
    K = np.array([[0.0, -u[2], u[1]], [u[2], 0.0, -u[0]], [-u[1], u[0], 0.0]])
    return np.eye(3) + np.sin(a) * K + (1.0 - np.cos(a)) * (K @ K)


def _rot_y(a: float) -> FloatArray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _rot_z(a: float) -> FloatArray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _orthonormal_frame(axis: tuple[float, ...], pulp: tuple[float, ...]) -> FloatArray:
    x = np.asarray(axis, dtype=float)
    x /= np.linalg.norm(x)
    y = np.asarray(pulp, dtype=float)
    y = y - x * (x @ y)
    y /= np.linalg.norm(y)
    z = np.cross(x, y)
    return np.column_stack([x, y, z])


@dataclass(frozen=True)
class HandParams:
    """Size and side of the hand.

    Attributes:
        length_m: hand length HL, distal wrist crease to middle fingertip [m] (default 185 mm).
        breadth_m: hand breadth HB across the metacarpal heads [m] (default 85 mm).
        side: ``"right"`` or ``"left"`` (the left hand is the mirror image).
    """

    length_m: float = 0.185
    breadth_m: float = 0.085
    side: Side = "right"

    def __post_init__(self) -> None:
        if not (0.10 <= self.length_m <= 0.30):
            raise ValueError(f"hand length {self.length_m} m is outside 0.10-0.30 m")
        if not (0.05 <= self.breadth_m <= 0.15):
            raise ValueError(f"hand breadth {self.breadth_m} m is outside 0.05-0.15 m")
        if self.side not in ("right", "left"):
            raise ValueError(f"hand side must be 'right' or 'left', not {self.side!r}")


@dataclass(frozen=True)
class Segment:
    """A rigid hand segment.

    Attributes:
        name: segment name, e.g. ``"index_middle"``.
        parent: index of the parent segment (-1 for the palm).
        offset: (3,) position of this segment's proximal joint in the parent frame [m].
        rest: (3, 3) rest rotation of this segment's frame in the parent frame.
        dofs: joint indices acting at the proximal joint, in application order
            (abduction first, then flexion).
        axes: local axis of each DOF: "y", "z", or "cmc" (:data:`THUMB_CMC_FLEX_AXIS`).
        signs: multiplier turning the joint angle into a right-handed rotation angle.
        length: segment length along its x axis [m] (0 for the palm).
        radius: (r_proximal, r_distal) of the segment's tapered capsule [m].
    """

    name: str
    parent: int
    offset: FloatArray
    rest: FloatArray
    dofs: tuple[int, ...]
    axes: tuple[str, ...]
    signs: tuple[float, ...]
    length: float
    radius: tuple[float, float]


@dataclass(frozen=True)
class Kinematics:
    """Result of forward kinematics, all in the hand frame [m].

    Attributes:
        T_hand_segment: (16, 4, 4) pose of each segment frame.
        joint_origin: (21, 3) position of each DOF's axis.
        joint_axis: (21, 3) unit axis of each DOF (positive rotation = positive angle).
    """

    T_hand_segment: FloatArray
    joint_origin: FloatArray
    joint_axis: FloatArray


@dataclass(frozen=True)
class ContactPoint:
    """A potential contact point on the hand surface.

    Attributes:
        id: 0..37.
        name: e.g. ``"index_distal_pad"``.
        segment: index into :data:`SEGMENT_NAMES`.
        local: (3,) position in the segment frame [m].
        outward: (3,) unit outward skin normal in the segment frame.
    """

    id: int
    name: str
    segment: int
    local: FloatArray
    outward: FloatArray


@lru_cache(maxsize=16)
def _contact_points_for(params: HandParams) -> tuple[ContactPoint, ...]:
    """The 38 contact points of a hand size, built once (they need ray casts on the palm)."""
    from graspmatch.hand.contacts import build_contact_points

    return build_contact_points(HandModel(params))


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
