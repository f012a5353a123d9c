"""The hand's anatomy as data: joint and segment names, limits, proportions, hand size, and the
plain records (segments, kinematics, contact points) the model, contact points and geometry share.

Split from :mod:`graspmatch.hand.model` so that :mod:`~graspmatch.hand.contacts` and
:mod:`~graspmatch.hand.geometry` (which the model uses to build its contact points) do not
import the model back.
"""

from __future__ import annotations

from dataclasses import dataclass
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
