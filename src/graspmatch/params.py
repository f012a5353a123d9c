"""Every number of the method in one place, in SI units (m, rad, N).

The paper (Li, Fu & Pollard 2007) states its figures in centimetres; each field below gives the
paper's value, the section it comes from, and the conversion.  :data:`PAPER` is the paper's method
exactly as written; :data:`FAST` keeps every threshold and changes only how the search is done.
Choices the paper leaves open are marked "(ours)" and explained.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Literal

CM = 0.01  # metres per centimetre
CM2 = CM * CM  # square metres per square centimetre

Mode = Literal["paper", "fast"]


@dataclass(frozen=True)
class RelaxStep:
    """One documented relaxation step of the coverage fallback (ours, :mod:`graspmatch.fallback`).

    Attributes:
        name: short name reported in ``grasps.json`` (``relaxed.step``) and on stderr.
        contact_distance_tol_m: contact distance tolerance of pruning (a) [m] (paper: 1 cm);
            the refinement also moves contacts up to this far outside (``refine_max_gap_m``).
        contact_normal_tol_rad: contact normal tolerance of pruning (a) [rad] (paper: 1 rad).
        contact_min_fraction: fraction of the pose's contacts that must pass (paper: all).
        compact_triangles: besides the record's alignment triangle, this many smaller
            triangles of its contacts (each with a thumb contact) are tried, for objects
            thinner than the record's triangle.
    """

    name: str
    contact_distance_tol_m: float
    contact_normal_tol_rad: float
    contact_min_fraction: float
    compact_triangles: int = 0


@dataclass(frozen=True)
class Params:
    """Parameters of the synthesis pipeline (SI units)."""

    # --- Sec. III-A: oriented points and features ---------------------------------------------
    #: Surface samples per square metre (paper: 100 per cm^2, area-unbiased, Osada et al.).
    points_per_m2: float = 100.0 / CM2
    #: Object features (random point pairs) per square metre (paper: 1000 per cm^2).
    features_per_m2: float = 1000.0 / CM2
    #: Weight of the angle terms in Dist, m/rad (paper Eq. 2: alpha = 1 cm/rad).
    alpha_m_per_rad: float = 1.0 * CM

    # --- Sec. III-B: matching ------------------------------------------------------------------
    #: isMatch threshold as a fraction of the pose's largest feature distance (Eq. 8: 10 %).
    #: (ours) "maximum distance between features in the hand pose" is read as the largest Dist
    #: between two features of that pose's own feature set.
    match_epsilon_fraction: float = 0.10
    #: (ours) Added to the denominator of Eq. 5 so that a feature found in no other pose gets a
    #: finite weight (Laplace-style smoothing, one pseudo-match).
    weight_smoothing: float = 1.0
    #: Candidate poses passed to alignment (Table II uses the best 5).
    candidate_poses: int = 5

    # --- Sec. III-C.1: alignment triangles ---------------------------------------------------------
    #: Edge-length tolerance of a matching triangle (paper: 0.5 cm).
    triangle_edge_tol_m: float = 0.5 * CM
    #: Tolerance on the angles between contact normals and the triangle normal (paper: 0.5 rad).
    triangle_angle_tol_rad: float = 0.5

    # --- Sec. III-C.2: pruning -------------------------------------------------------------------
    #: Every contact must lie within this distance of the surface (paper: 1 cm).
    contact_distance_tol_m: float = 1.0 * CM
    #: ... and its normal within this angle of the surface normal (paper: 1 rad).
    contact_normal_tol_rad: float = 1.0
    #: Reject an alignment whose 38 potential contact points penetrate deeper (paper: 1.5 cm).
    max_penetration_m: float = 1.5 * CM

    # --- Sec. III-C.3: clustering --------------------------------------------------------------------
    #: Alignments up to this count are not clustered (Table II: "8 or fewer").
    min_alignments_to_cluster: int = 9
    #: Largest k tried by the Krzanowski-Lau criterion (ours).
    max_clusters: int = 8

    # --- Sec. III-C.4: refinement ----------------------------------------------------------------------
    #: (ours) A contact farther than this outside the surface at the start is not moved.
    refine_max_gap_m: float = 1.0 * CM
    #: (ours) Damped least-squares damping (m) and iteration cap.
    ik_damping: float = 5e-3
    ik_iterations: int = 60

    # --- Sec. IV: quality ------------------------------------------------------------------------------
    #: Coulomb friction coefficient (ours: 0.5, anthropometry.md (d), skin on common materials).
    mu: float = 0.5
    #: Half-angle of the near-vertical task wrenches (ours, Fig. 10 shows a narrow cone): 20 deg.
    task_tilt_rad: float = 0.3490658503988659
    #: Number of tilted wrenches around the vertical one (ours).
    task_tilt_count: int = 4

    # --- issue 13: coverage fallback (ours; graspmatch.fallback) --------------------------------
    #: Fraction of a pose's contacts that must pass pruning (a) (the alignment triangle's always
    #: must).  The paper: all (1.0); only the fallback's relaxation steps lower it.
    contact_min_fraction: float = 1.0
    #: Relaxation steps of the fallback, tried in order when no sound grasp is left (see
    #: :mod:`graspmatch.fallback`); None: the mode's (paper: none, fast:
    #: :data:`graspmatch.fallback.FAST_RELAX_STEPS`).
    relax_steps: tuple[RelaxStep, ...] | None = None
    #: Smaller alignment triangles of a pose's contacts tried (with the paper's tolerances) after
    #: the record's own gives no sound grasp; the paper's triangle serves "early rejection of
    #: unlikely matches" (Sec. III-C.1), and its size alone rejects objects thinner than it.
    #: None: the mode's (paper: 0, fast: :data:`graspmatch.fallback.FAST_COMPACT_TRIANGLES`).
    compact_triangles: int | None = None

    # --- search strategy (the only thing fast mode changes) ------------------------------------------
    mode: Mode = "fast"
    seed: int = 0
    extra: dict[str, float] = field(default_factory=dict)

    def with_(self, **changes: object) -> Params:
        """Return a copy with some fields changed."""
        return replace(self, **changes)  # type: ignore[arg-type]


#: The paper's method as written.
PAPER = Params(mode="paper")
#: Our accelerated equivalent (same thresholds).
FAST = Params(mode="fast")

#: Standard gravity, m/s^2.
GRAVITY = 9.80665
#: Default density for mass from volume, kg/m^3 (ours: 500, between filled plastic bottles,
#: cardboard boxes and wood; an empty bottle is lighter, a full one near 1000).
DEFAULT_DENSITY_KG_M3 = 500.0
