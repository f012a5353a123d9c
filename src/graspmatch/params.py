"""Every number of the method in one place, in SI units (m, rad, N).

The paper (Li, Fu & Pollard 2007) states its figures in centimetres; each field below gives the
paper's value, the section it comes from, and the conversion.  Choices the paper leaves open are
marked "(ours)" and explained.

Modes
-----
``--mode`` picks one of two presets, :data:`PAPER` and :data:`FAST` (``Params.preset(mode)``).
They share every threshold of the paper and differ in exactly these fields (:data:`MODE_PRESETS`;
this table is the only place in graspmatch that branches on the mode's name):

=====================  =======================  ==============================================
field                  ``paper``                ``fast``
=====================  =======================  ==============================================
``search``             ``"paper"``: footnote 2, ``"indexed"``: our indexed search with the
                       one random test triangle  same test (:mod:`graspmatch.align`), tuned by
                       per object feature        the ``align_*`` budgets below
``tendons``            ``"paper"``: Table III   ``"anatomical"``: our corrections
                       exactly as printed       (``graspmatch/data/tendons_notes.md``)
``refine_wrist``       False: refinement moves  True: it may also nudge the wrist (up to 3 cm)
                       the joints only          to clear penetration
``extra_poses``        0                        5: when the first ``candidate_poses`` give no
                                                grasp with Q > 0, go on down the E^w ranking
``compact_triangles``  0                        2: when no grasp is sound (issue 13,
                                                :mod:`graspmatch.fallback`), the rest of the
                                                ranking, and the best poses again with this
                                                many smaller alignment triangles (the paper's
                                                tolerances)
``relax_steps``        ``()``                   :data:`FAST_RELAX_STEPS`: then these documented
                                                contact-tolerance relaxations, each reported
``rank_sound_first``   False: rank by Q         True: sound grasps first, then by Q
``representatives``    ``"centroid"``: the      ``"quality"``: each cluster's member with the
                       alignment closest to     best Q predicted before refinement, among
                       each cluster mean        ``prescreen_budget`` pre-scored per pose
                                                (:mod:`graspmatch.prescreen`)
``match_neighbours``   1: E and E^w use the     8: the mean of the 8 nearest, scaled to the
                       nearest object feature   nearest's expectation (:mod:`graspmatch.match`)
``scaled_poses``       ``()``                   :data:`FAST_SCALED_POSES`: before relaxing, the
                                                best poses' contacts scaled about their centre
                                                (objects smaller or larger than the record's),
                                                the paper's tolerances
``link_collision``     False: penetration at    True: the links' volumes too, thin-wall safe
                       skin points               (:mod:`graspmatch.thinwall`)
``link_sphere_depth``  ``"centre"`` (unused:    ``"far"``: a link sphere's depth by its far
                       no link spheres)         point where that is tight (convex edges)
``min_ranked``         0                        6: while fewer distinct sound grasps exist, go
                                                on down the E^w ranking (at most
                                                ``min_ranked_poses`` = 10 more poses;
                                                :mod:`graspmatch.ranking`)
``distinct_ranked``    False                    True: a grasp repeating a better one's
                                                placement ranks behind the distinct ones
``rank_record_up``     False                    True: sound grasps that hold the task first,
                                                each group by how closely it keeps its
                                                record's turn against gravity
                                                (:mod:`graspmatch.ranking`)
(``record_up_          0 (unused)               10 deg: in tiers of this angle, each by Q
tolerance_rad``)
``settle_rounds``      0: one refinement, as    2: a cluster's grasp still deeper than
                       the paper                ``settle_above_m`` (1 mm) is refined again
                                                from where it ended, up to 2 more rounds
                                                (:func:`graspmatch.refine.settle`)
``rank_unsound``       True: every grasp with   False: grasps that are not sound leave the
                       Q > 0 is ranked          ranking for ``unranked`` while sound ones exist
                                                (:func:`graspmatch.ranking.split_ranked`)
(``ranked_max_         None: no bound           2 mm: so do sound grasps deeper than this,
penetration_m``)                                while shallower sound ones exist
``keyed_draws``        False: k-means++ seeds   True: drawn from numbers keyed to each
                       and prescreen members    alignment's matched object triangle, so an
                       drawn in list order      alignment more or less changes a draw only
                                                by itself (:class:`graspmatch.cluster.KeyedDraw`)
``kl_among_            False: Krzanowski-Lau's  True: KL chooses among the k that pass the
partitions``           argmax k, then the one-  one-cluster test, 1 only when none does
                       cluster test             (:func:`graspmatch.cluster.choose_k`)
``refine_skin_         False: a skin sample     True: every sample closer than the margin
hinge``                gets a row while inside  gets one, pushing it out to the margin: a
                       the object               cost without jumps
``refine_skin_         0.5 mm: the skin is      0.2 mm (less than the contacts' 0.5 mm
margin_m``             pushed this far out      tolerance: the rows of skin beside a contact
                                                must not hold it off the surface)
                                                (both: :func:`graspmatch.refine.refine_grasp`)
``skip_dropped_        False: every record      True: records that drop their own object in
records``              is a candidate pose      simulation (the database's ``held.json``,
                                                :mod:`graspmatch.database.held`) are not
                                                candidate poses
=====================  =======================  ==============================================

A field given explicitly (``Params(mode="paper", tendons="anatomical")``) overrides the preset.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any, Literal

CM = 0.01  # metres per centimetre
CM2 = CM * CM  # square metres per square centimetre

Mode = Literal["paper", "fast"]
Search = Literal["paper", "indexed"]
Tendons = Literal["paper", "anatomical"]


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


#: Fast mode's relaxation steps, in order (ours; the paper's tolerances are 1 cm and 1 rad, all
#: contacts).  Each widens one notch; the last lets half of a pose's contacts miss, so that a
#: pose recorded on a larger object can still close on a smaller or thinner one.
FAST_RELAX_STEPS: tuple[RelaxStep, ...] = (
    RelaxStep("contacts-2cm-75%", 0.02, 1.4, 0.75, compact_triangles=2),
    RelaxStep("contacts-3cm-50%", 0.03, 1.57, 0.5, compact_triangles=4),
)


#: Fast mode's contact-set scales for objects smaller (0.75, 0.55) or larger (1.3) than the
#: record's (ours, issue 13; :mod:`graspmatch.fallback`): each pose's contacts are scaled about
#: their centroid by these factors and aligned and checked with the paper's tolerances; the
#: refinement then closes the (unscaled) hand onto the object, or pushes it out.
FAST_SCALED_POSES: tuple[float, ...] = (0.75, 0.55, 1.3)


#: Fast mode's tiers of the record's turn against gravity (``Params.record_up_tolerance_rad``):
#: 10 deg.
RECORD_UP_TOLERANCE_RAD = 0.17453292519943295

#: Every difference between the modes (module docstring).  A preset field left at None in
#: :class:`Params` takes its mode's value here.
MODE_PRESETS: dict[str, dict[str, Any]] = {
    "paper": {
        "search": "paper",
        "tendons": "paper",
        "refine_wrist": False,
        "extra_poses": 0,
        "compact_triangles": 0,
        "relax_steps": (),
        "rank_sound_first": False,
        "representatives": "centroid",
        "match_neighbours": 1,
        "link_collision": False,
        "scaled_poses": (),
        "link_sphere_depth": "centre",
        "pierce_thin_only": False,
        "min_ranked": 0,
        "min_ranked_poses": 0,
        "distinct_ranked": False,
        "rank_record_up": False,
        "settle_rounds": 0,
        "rank_unsound": True,
        "ranked_max_penetration_m": None,
        "keyed_draws": False,
        "kl_among_partitions": False,
        "record_up_tolerance_rad": 0.0,
        "refine_skin_hinge": False,
        "refine_skin_margin_m": 5e-4,
        "skip_dropped_records": False,
    },
    "fast": {
        "search": "indexed",
        "tendons": "anatomical",
        "refine_wrist": True,
        "extra_poses": 5,
        "compact_triangles": 2,
        "relax_steps": FAST_RELAX_STEPS,
        "rank_sound_first": True,
        "representatives": "quality",
        "match_neighbours": 8,
        "link_collision": True,
        "scaled_poses": FAST_SCALED_POSES,
        "link_sphere_depth": "far",
        "pierce_thin_only": False,
        "min_ranked": 6,
        "min_ranked_poses": 10,
        "distinct_ranked": True,
        "rank_record_up": True,
        "settle_rounds": 2,
        "rank_unsound": False,
        "ranked_max_penetration_m": 2e-3,
        "keyed_draws": True,
        "kl_among_partitions": True,
        "record_up_tolerance_rad": RECORD_UP_TOLERANCE_RAD,
        "refine_skin_hinge": True,
        "refine_skin_margin_m": 2e-4,
        "skip_dropped_records": True,
    },
}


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
    #: (ours) Object features per hand feature in E and E^w: 1 is Eq. 1 (the nearest); k > 1
    #: averages the k nearest distances and rescales the mean to the nearest's expected value,
    #: a lower-variance estimate of the same quantity (:mod:`graspmatch.match`).  None: the
    #: mode's (paper: 1, fast: 8).
    match_neighbours: int | None = None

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

    #: (ours) Smallest area of a record's alignment triangle; a smaller one is degenerate (its
    #: normal and angles are ill-defined), for alignment and ``db validate`` alike: 0.1 cm^2.
    min_triangle_area_m2: float = 1e-5  # 0.1 cm^2

    # --- Sec. III-C.1: the indexed search (search == "indexed"; ours, graspmatch.align.fast_search)
    #: Triangle tests of the first pass (pairs of shell points over all hubs).
    align_max_tests: int = 100_000
    #: Candidates of the first pruning round, at least (when that many match).
    align_max_candidates: int = 1000
    #: Largest number of grid points used as triangle vertices.
    align_max_grid_points: int = 8000
    #: Voxel side of the vertex grid as a fraction of ``triangle_edge_tol_m``.
    align_grid_fraction: float = 0.5
    #: Largest number of grid points used as the hub vertex.
    align_max_hubs: int = 400
    #: The search may grow to this many times ``align_max_tests`` tests.
    align_max_tests_growth: int = 20
    #: At most this many times paper mode's expected matches go to pruning.
    align_max_paper_factor: float = 8.0
    #: The first round prunes this many times paper mode's expected matches.
    align_first_round_factor: float = 1.25
    #: Stop adding candidates when the valid count exceeds paper mode's expected valid count by
    #: this many standard deviations of the difference.
    align_margin_sigmas: float = 3.0

    # --- Sec. III-C.3: clustering ------------------------------------------------------------------
    #: Alignments up to this count are not clustered (Table II: "8 or fewer").
    min_alignments_to_cluster: int = 9
    #: Largest k tried by the Krzanowski-Lau criterion (ours).
    max_clusters: int = 8
    #: (ours) Krzanowski-Lau chooses k only among the k whose clustering passes the one-cluster
    #: test (:func:`graspmatch.cluster.choose_k`), so that one cluster or several follows the
    #: stable within-cluster spreads, not KL's noisy argmax.  Paper mode: KL's argmax, then the
    #: test; fast mode: the test first.
    kl_among_partitions: bool | None = None
    #: Which alignment of a cluster is refined: ``"centroid"`` (the paper: closest to the cluster
    #: mean) or ``"quality"`` (the best predicted Q, :mod:`graspmatch.prescreen`).  None: the
    #: mode's (paper: centroid, fast: quality).
    representatives: Literal["centroid", "quality"] | None = None
    #: (ours) ``representatives == "quality"``: alignments pre-scored per pose, in all.
    prescreen_budget: int = 72
    #: (ours) ... and the best predicted members refined per cluster (its grasp: the best one).
    prescreen_refine: int = 3
    #: (ours) The clustering's k-means++ seeding and the prescreen's extra members drawn from
    #: numbers keyed to each alignment's matched object triangle (:class:`graspmatch.cluster.
    #: KeyedDraw`), not from positions in the list, so that an alignment more or less (a vertex
    #: moved by 1e-7 m, another CPU) changes a draw only by itself.  Paper mode: positional
    #: draws (``np.random.default_rng(seed)`` in list order); fast mode: keyed.
    keyed_draws: bool | None = None

    # --- Sec. III-C.4: refinement ----------------------------------------------------------------------
    #: (ours) A contact farther than this outside the surface at the start is not moved.
    refine_max_gap_m: float = 1.0 * CM
    #: (ours) Damped least-squares damping (m) and iteration cap.
    ik_damping: float = 5e-3
    ik_iterations: int = 60
    #: (ours, off by default) > 0: the synthesis's refinements run this many iterations (unless
    #: they converge), with no stall rule, and end on the best pose seen; 0: up to
    #: ``ik_iterations``, stopping when the cost has not fallen 2 % in 5 iterations.  A refinement
    #: whose skin samples enter and leave the rows has a cost that goes up and down, and the stall
    #: rule ends it at the first swing, where a start 1e-6 m away ends elsewhere.  Measured with
    #: 30 in fast mode (README; session 13, before ``refine_skin_hinge``, which now gives the
    #: same 8/8 without it): under a 1e-7 m vertex jitter (a stand-in for another CPU's last
    #: bits) all 8 YCB scans of the stability benchmark meet the three targets (6 with the stall
    #: rule; the mustard bottle's Q ratio 0.70 -> 0.93), but on the leave-one-object-out run the
    #: human database reached the people's reference on 19 objects instead of 21 and took 1.39x
    #: the time (6.97 s against 5.02 s a synthesis), so it stays off.  Only the synthesis pipeline
    #: reads it (the database tools' refinements keep the stall rule).
    refine_fixed_iterations: int = 0
    #: (ours) The refinement's rows for the skin (:func:`graspmatch.refine.refine_grasp`'s
    #: ``skin_hinge``).  Paper mode (False): a sample gets a row while it is inside the object,
    #: asking it out to ``refine_skin_margin_m``, so its term in the cost jumps from
    #: (3 x margin)^2 to 0 as it crosses the surface, and a finger resting on the surface swings
    #: through it from one iteration to the next until the stall rule ends the refinement
    #: wherever the swing is.  Fast mode (True): every sample closer than the margin gets one,
    #: and its term falls to 0 at the margin (a squared hinge, no jump).  Measured (README, with
    #: fast mode's 0.2 mm margin): under a 1e-7 m vertex jitter (a stand-in for another CPU's
    #: last bits) all 8 YCB scans of the stability benchmark meet the three targets (6 without).
    #: Only the synthesis pipeline reads it and the margin (the database tools' refinements do not).
    refine_skin_hinge: bool | None = None
    #: (ours) The refinement pushes skin samples out to this distance outside [m]: paper mode
    #: 0.5 mm (:func:`graspmatch.refine.refine_grasp`'s default), fast mode 0.2 mm.  With the
    #: hinge a sample beside a contact is pushed while within the margin; a margin as wide as the
    #: contacts' own tolerance (0.5 mm) held pads off flat faces (measured on the GRAB large cube:
    #: no sound grasp at all with 0.5 mm, one at the first relaxation step with 0.2 mm, as without
    #: the hinge).
    refine_skin_margin_m: float | None = None
    #: (ours) Leave out of the candidate poses the records that drop their own object in
    #: simulation (the database's ``held.json``, written by ``graspmatch db simulate`` and ``db
    #: import``; :mod:`graspmatch.database.held`): a grasp that does not hold the object it was
    #: made on transfers badly (87 % against 31 % of the synthesised grasps held, measured on the
    #: imported human database).  Databases without the file (the built-in one) are unchanged.
    #: None: the mode's (paper: False, fast: True).
    skip_dropped_records: bool | None = None
    #: (ours) After refinement a contact counts as achieved (and enters the quality LPs) within
    #: this distance of the surface: 5 mm.
    contact_achieved_m: float = 0.5 * CM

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
    #: :mod:`graspmatch.fallback`); None: the mode's (paper: none, fast: :data:`FAST_RELAX_STEPS`).
    relax_steps: tuple[RelaxStep, ...] | None = None
    #: Smaller alignment triangles of a pose's contacts tried (with the paper's tolerances) after
    #: the record's own gives no sound grasp; the paper's triangle serves "early rejection of
    #: unlikely matches" (Sec. III-C.1), and its size alone rejects objects thinner than it.
    #: None: the mode's (paper: 0, fast: 2).
    compact_triangles: int | None = None
    #: Rank the sound grasps (:func:`graspmatch.fallback.is_sound`) before the others, each group
    #: by Q; the paper ranks by Q alone.  None: the mode's (paper: False, fast: True).
    rank_sound_first: bool | None = None
    #: Judge penetration by the links' volumes as well as skin points (:mod:`graspmatch.thinwall`):
    #: pruning rejects a hand whose link passes through a part of the object, the refinement
    #: pushes spheres inside the links out, and the reported penetration includes them.  A point
    #: inside a 2 mm wall is never deeper than 1 mm, so a finger through it went unseen.  None:
    #: the mode's (paper: False, fast: True).
    link_collision: bool | None = None
    #: Scales of a pose's contact set tried before the relaxation steps (:mod:`graspmatch.fallback`,
    #: "scaled"): the record's object was larger than this one.  None: the mode's (paper: none,
    #: fast: :data:`FAST_SCALED_POSES`).
    scaled_poses: tuple[float, ...] | None = None
    #: How deep a link sphere reaches (``link_collision``): ``"centre"``, ``r - d(centre)``, the
    #: safe bound that overstates on convex edges (a 90 deg box edge: by sqrt(2)); ``"far"``, the
    #: far-point test of :func:`graspmatch.thinwall.sphere_signed_distance` (the skin's depth at
    #: faces, edges and corners; ``r - d`` kept where the sphere may pass through a wall).  None:
    #: the mode's (paper: centre, unused there; fast: far).
    link_sphere_depth: Literal["centre", "far"] | None = None
    #: Pruning's piercing test (``link_collision``) counts only parts thinner than the link's
    #: diameter behind the pierce point (a wall, a rim, a handle:
    #: :func:`graspmatch.thinwall.pierces`); a link axis cutting a thick body's edge or corner is
    #: left to the 38-point check and the refinement, as the paper leaves every point penetration
    #: under 1.5 cm.  The refined grasp's check still counts every piercing.  None: the mode's
    #: (False in both: measured on, coverage had 11 relaxed meshes, 12 without it; but the extra
    #: alignments change the clustering, and the spray bottle's best Q fell from 27.7 to 5.6).
    pierce_thin_only: bool | None = None

    # --- issue 9: a few distinct ranked grasps (ours; graspmatch.ranking) -----------------------
    #: When fewer than this many sound grasps with distinct placements are left after the first
    #: poses and the fallback, go on down the E^w ranking (the paper's tolerances) until there are
    #: that many.  None: the mode's (paper: 0, off; fast: 6).
    min_ranked: int | None = None
    #: ... through at most this many more poses.  None: the mode's (paper: 0, fast: 10).
    min_ranked_poses: int | None = None
    #: Rank a grasp whose placement repeats a better-ranked one's (wrist within 2 cm, turned by at
    #: most 30 deg) behind the distinct grasps of its group.  None: the mode's (paper: False,
    #: fast: True).
    distinct_ranked: bool | None = None
    #: Rank the sound grasps that hold the task (Q >= 1) first, then the other sound ones, then
    #: the rest, each group by the angle between the object's up direction seen from the hand
    #: and its record's (:func:`graspmatch.ranking.record_up_angle`), instead of by Q.  None: the
    #: mode's (paper: False, by Q; fast: True).
    rank_record_up: bool | None = None
    #: ... in tiers of this angle [rad] (:func:`graspmatch.ranking.angle_tiers`), by Q within a
    #: tier: grasps whose turn against gravity differs by less than this from the tier's best are
    #: held alike, and the stronger goes first.  None: the mode's (paper: 0, unused; fast: 10 deg).
    record_up_tolerance_rad: float | None = None
    #: Rank a grasp whose palm faces up under the object (more than 30 deg above the horizontal)
    #: and more than 30 deg above its record's palm behind the others of its group
    #: (:func:`graspmatch.ranking.turned_under`).  Off in both modes: on the whole
    #: leave-one-object-out run it changed neither database's count of objects reaching the human
    #: reference (README); ``Params(keep_record_approach=True)`` turns it on.
    keep_record_approach: bool | None = False

    # --- issue 16: grasps that the skinned hand's animation can end in (ours; refine.settle) ----
    #: A cluster's refined grasp deeper than ``settle_above_m`` (refinement's own measure) is
    #: refined again from where it ended (new targets: the contacts' nearest surface points there;
    #: the wrist's 3 cm allowance counted from there), up to this many more rounds, while each
    #: round leaves it shallower; kept only when it stays as sound (:func:`graspmatch.refine.settle`).
    #: None: the mode's (paper: 0, one refinement as in the paper; fast: 2).
    settle_rounds: int | None = None
    #: ... deeper than this [m] (ours: half the animation's 2 mm bound, since the skinned hand lies
    #: up to about 1 mm either side of the rigid hand's measure).
    settle_above_m: float = 1e-3
    #: Rank grasps that are not sound (:func:`graspmatch.fallback.is_sound`: fewer than 3
    #: contacts, none on the thumb, or the hand more than 5 mm inside the object) when sound ones
    #: exist.  False: they leave the ranking for the result's ``unranked`` list (grasps.json's
    #: ``unranked``), best Q first (:func:`graspmatch.ranking.split_ranked`).  None: the mode's
    #: (paper: True, every grasp with Q > 0 ranked, as in the paper; fast: False).
    rank_unsound: bool | None = None
    #: Sound grasps whose hand is deeper than this inside the object [m] leave the ranking too
    #: while shallower sound ones exist: the skinned hand's reach-and-grasp clip ends in the
    #: grasp and must stay within 2 mm (:data:`graspmatch.export.animation.MAX_PENETRATION_M`),
    #: which it cannot when the grasp itself is deeper.  None: the mode's (paper: no bound; fast:
    #: 2 mm; a large value, e.g. 1.0, turns it off in fast mode).
    ranked_max_penetration_m: float | None = None

    # --- Sec. V: recording a grasp (graspmatch.database.add) ---------------------------------------
    #: (ours) A potential contact point of a posed hand within this distance of the surface is a
    #: contact of the record (the paper: points "close to" the object): 5 mm.
    record_contact_distance_m: float = 0.5 * CM

    # --- the mode and what it sets (module docstring; None: the mode's preset) --------------------
    mode: Mode = "fast"
    search: Search | None = None
    tendons: Tendons | None = None
    refine_wrist: bool | None = None
    extra_poses: int | None = None
    seed: int = 0
    extra: dict[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.mode not in MODE_PRESETS:
            from graspmatch.errors import OptionError

            raise OptionError(f"mode {self.mode!r} is not one of {', '.join(MODE_PRESETS)}")
        for name, value in MODE_PRESETS[self.mode].items():
            if getattr(self, name) is None:
                object.__setattr__(self, name, value)

    @classmethod
    def preset(cls, mode: str, **changes: Any) -> Params:
        """The ``paper`` or ``fast`` preset (module docstring), with some fields changed."""
        return cls(mode=mode, **changes)  # type: ignore[arg-type]

    def with_(self, **changes: object) -> Params:
        """Return a copy with some fields changed (a new ``mode`` brings its preset's values for
        the preset fields not given)."""
        if "mode" in changes and changes["mode"] != self.mode:
            for name in MODE_PRESETS[str(changes["mode"])]:
                changes.setdefault(name, None)
        return replace(self, **changes)  # type: ignore[arg-type]

    def as_dict(self) -> dict[str, Any]:
        """Every field but ``extra``, JSON-ready (the ``parameters`` of ``grasps.json``)."""
        out = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "extra"}
        out["relax_steps"] = [asdict(st) for st in out["relax_steps"] or ()]
        return out


#: The paper's method as written.
PAPER = Params(mode="paper")
#: Our accelerated equivalent (same thresholds).
FAST = Params(mode="fast")

#: Standard gravity, m/s^2.
GRAVITY = 9.80665
#: Default density for mass from volume, kg/m^3 (ours: 500, between filled plastic bottles,
#: cardboard boxes and wood; an empty bottle is lighter, a full one near 1000).
DEFAULT_DENSITY_KG_M3 = 500.0
