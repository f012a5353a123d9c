"""Pose alignment and pruning (paper Sec. III-C.1, III-C.2 and footnote 2).

A candidate hand pose (a :class:`~graspmatch.database.record.GraspRecord`, given in the frame of
the database object it was recorded on) is moved onto the query object by matching its
*alignment triangle* (three of its contacts, ``record.triangle()``) to triangles of the query's
oriented points, fitting a rigid transform to each match, and pruning the transforms that lose a
contact or collide.

Triangle descriptor (Fig. 9)
----------------------------
For vertices ``p_0, p_1, p_2`` with unit normals ``n_0, n_1, n_2`` (outward object normals at the
contacts): edge lengths ``e_k = |p_(k+1) - p_k|`` (indices mod 3: e_0 = |p1 - p0|, e_1 = |p2 - p1|,
e_2 = |p0 - p2|) [m], the oriented triangle normal ``n_f = (p1 - p0) x (p2 - p0) / |...|`` and the
angles ``gamma_k = angle(n_k, n_f)`` [rad].  An object triangle, with its vertices assigned to
the pose's in a given order, *matches* when every ``|e_k - e'_k| <= triangle_edge_tol_m``
(0.5 cm) and every ``|gamma_k - gamma'_k| <= triangle_angle_tol_rad`` (0.5 rad).  ``n_f`` is
oriented by the vertex order, so a mirror image of the pose triangle (which no rotation can
produce) does not match: its ``gamma`` become ``pi - gamma``.

Search, ``params.mode == "paper"`` (footnote 2)
-----------------------------------------------
As many test triangles as there are object features: each feature's point pair ``(i, j)`` plus a
third point drawn uniformly from the other points (``np.random.default_rng(params.seed)``),
tested in all 6 vertex orders (vectorised in chunks).  Expected cost: 6 x 1000 tests per cm^2 of
surface.

Search, ``params.mode == "fast"`` (ours; same thresholds, same test)
--------------------------------------------------------------------
An indexed search that builds only triangles whose two edges at one vertex already match
(:func:`index_points` builds the grid, the KD-tree and the distance bounds once per query;
:func:`match_fast` searches):

1. *Grid*: one oriented point per cubic voxel of side ``grid_m`` (default half the edge
   tolerance, 2.5 mm; coarsened until at most ``MAX_GRID_POINTS`` = 8000 remain), picked in a
   seeded random order: a uniform, evenly spread subset of ``points`` used as triangle vertices
   (a coarser grid, 5 mm / 2000 points, gave as many valid alignments on average but with a
   large spread from run to run: the valid alignments of a pose are narrow in pose space).
2. *Hubs and shells*: the *hub* is the pose vertex opposite its longest edge (so its two edges
   are the shortest), the vertices relabelled cyclically (which keeps ``n_f``).  Up to
   ``MAX_HUBS`` = 400 grid points (seeded) serve as the hub ``a``; one dense hub-to-grid distance
   matrix gives the two distance shells ``B_a`` (``|b - a|`` within tol of the first hub edge)
   and ``C_a`` (the second).  A lossless angle prefilter drops shell points that cannot reach the
   ``gamma`` of their vertex: ``n_f`` is perpendicular to every edge, so for an edge direction
   ``u`` the angle between a vertex normal ``n`` and ``n_f`` lies in ``[m, pi - m]`` with
   ``m = |pi/2 - angle(n, u)|``; a vertex is kept only if ``m <= min(gamma, pi - gamma) + tol``,
   for the hub and for the shell point.
3. *Third edge and angles*: the pairs ``B_a x C_a`` are tested with the full match test above.
   The tests are capped: when ``sum |B_a| |C_a|`` exceeds ``MAX_TESTS`` = 100 000, each shell is
   thinned by the same seeded Bernoulli fraction, so every hub keeps its share.  Each ordered
   assignment (a -> hub, b -> 2nd, c -> 3rd vertex) is produced at most once, so the matches need
   no deduplication; a near-symmetric triangle matched in two orders gives two different
   transforms, as in paper mode.
4. *Enough candidates*: from the measured match rate ``q`` the search estimates how many
   matches ``E`` paper mode finds on the same points (a uniform ordered triple of grid points
   matches with probability ``p = q x sum_all |B_a||C_a| / N^3``; paper mode tests
   ``6 x n_features`` such triples; the estimate is within ~10 % on the built-in objects).
   The matches are shuffled (seeded) and pruned in rounds: first ``max(MAX_CANDIDATES,
   1.25 E)``, then more until the valid count ``V`` is safely above paper mode's expected valid
   count ``mu = E (V + 0.5) / n`` (n candidates pruned so far, Jeffreys-smoothed rate):
   ``V >= mu + MARGIN_SIGMAS sqrt(mu + V)`` (3 standard deviations of the difference of two
   Poisson counts), or until ``MAX_PAPER_FACTOR x E`` = 8 E candidates (the bound that keeps the
   chance of finding none where paper mode finds one below ~5 % even when valid alignments are
   rare).  Each round jumps to the candidate count the rate seen so far says is needed.  When the
   pool runs out the search thins less (a superset of matches; the new ones are appended): up to
   ``MAX_TESTS_GROWTH`` = 20 times the test budget for the guarantee, twice for the
   ``MAX_CANDIDATES`` floor.  Measured (``benchmarks/bench_align.py``: the best 5 poses by
   E^w on 4 built-in and 3 YCB objects, 35 poses): fast mode was never below paper mode on any
   pose and found 5.1 times its valid alignments in total (1853 vs 360), in 1.5 times its time
   (0.12 vs 0.08 s per pose: 3.5 times less per valid alignment).

Rigid fit
---------
The pose triangle (points and normals, database-object frame) is fitted onto the object triangle
by the oriented least-squares fit of :func:`graspmatch.transforms.rigid_fit_oriented` (normal
length ``params.alpha_m_per_rad`` = 1 cm per rad), evaluated for all matches at once with one
batched 3x3 SVD (same objective, same closed form; checked against it in the tests).  The new
wrist pose is ``T_object_hand = T_fit @ record.T``; the contacts are carried along.

Pruning (Sec. III-C.2), vectorised over all candidates
------------------------------------------------------
(a) *Contacts*: every contact of the pose, moved by ``T_fit``, must be within
    ``contact_distance_tol_m`` (1 cm) of its nearest oriented point of the object and its normal
    within ``contact_normal_tol_rad`` (1 rad) of that point's normal (a ``cKDTree`` over the
    whole object's points, ``surface=``, when the triangles come from a region; the paper tests
    against "the object's oriented point representation", so a contact just outside a highlighted
    region still counts).  Both modes
    use this paper test (ours: fast mode keeps it too, so that a transform found by both modes is
    judged identically; it is also faster than the exact distance).  A voxel field of lower bounds
    on that distance (:class:`DistanceBound`, built once per query) first drops, in one lookup
    for all contacts, the candidates with a contact surely too far (lossless); then contacts are
    tested one at a time with the tree over the surviving candidates (early rejection).
(b) *Collisions*: the 38 potential contact points of the posed hand
    (``hand.contact_positions(record.q)`` mapped by the new ``T_object_hand``) must not be deeper
    than ``max_penetration_m`` (1.5 cm) inside the object, by the exact signed distance
    :meth:`~graspmatch.objects.GraspObject.signed_distance`, one call for all candidates.
"""

from __future__ import annotations

import itertools
import math
import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from graspmatch.database.record import GraspRecord
from graspmatch.errors import DatabaseError, OptionError
from graspmatch.features import FeatureSet, object_features
from graspmatch.hand.model import HandModel
from graspmatch.objects import GraspObject
from graspmatch.params import Params
from graspmatch.sampling import OrientedPoints

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

__all__ = [
    "FIRST_ROUND_FACTOR",
    "GRID_FRACTION",
    "MARGIN_SIGMAS",
    "MAX_CANDIDATES",
    "MAX_GRID_POINTS",
    "MAX_HUBS",
    "MAX_PAPER_FACTOR",
    "MAX_TESTS",
    "MAX_TESTS_GROWTH",
    "AlignmentResult",
    "DistanceBound",
    "FastSearch",
    "PointIndex",
    "PoseTriangle",
    "align_pose",
    "fit_triangles",
    "index_points",
    "match_fast",
    "match_paper",
    "pose_triangle",
    "triangle_descriptors",
]

#: Fast mode: triangle tests of the first pass (pairs of shell points over all hubs) (ours).
MAX_TESTS = 100_000
#: Fast mode: candidates of the first pruning round, at least (when that many match) (ours).
MAX_CANDIDATES = 1000
#: Fast mode: largest number of grid points used as triangle vertices (ours).
MAX_GRID_POINTS = 8000
#: Fast mode: voxel side of the vertex grid as a fraction of the edge tolerance (ours).
GRID_FRACTION = 0.5
#: Fast mode: largest number of grid points used as the hub vertex (ours).
MAX_HUBS = 400
#: Fast mode: the search may grow to this many times ``MAX_TESTS`` tests (ours).
MAX_TESTS_GROWTH = 20
#: Fast mode: at most this many times paper mode's expected matches go to pruning (ours).
MAX_PAPER_FACTOR = 8.0
#: Fast mode: the first round prunes this many times paper mode's expected matches (ours).
FIRST_ROUND_FACTOR = 1.25
#: Fast mode: stop adding candidates when the valid count exceeds paper mode's expected valid
#: count by this many standard deviations of the difference (ours).
MARGIN_SIGMAS = 3.0

#: The 6 vertex orders: object triangle vertex ``perm[k]`` is assigned to pose vertex k.
_PERMUTATIONS = np.array(list(itertools.permutations(range(3))), dtype=np.int64)
#: Chunk sizes of the vectorised tests (memory vs overhead).
_PAPER_CHUNK = 200_000
_FAST_CHUNK = 250_000


# --------------------------------------------------------------------------- data
@dataclass(frozen=True)
class PoseTriangle:
    """The alignment triangle of a pose (database-object frame).

    Attributes:
        ids: (3,) contact ids (0..37) of the vertices.
        index: (3,) positions of those contacts in ``record.contacts``.
        points: (3, 3) vertex positions [m].
        normals: (3, 3) unit outward object normals at the vertices.
        edges: (3,) ``e_k = |p_(k+1) - p_k|`` [m].
        gammas: (3,) angles between each vertex normal and the triangle normal [rad].
    """

    ids: IntArray
    index: IntArray
    points: FloatArray
    normals: FloatArray
    edges: FloatArray
    gammas: FloatArray


@dataclass(frozen=True)
class AlignmentResult:
    """Valid alignments of one pose to one object, and how many candidates each stage kept.

    Attributes:
        pose: record name.
        mode: "paper" or "fast".
        n_triangles_tested: (object triangle, vertex order) pairs checked against the pose
            triangle (paper: 6 per object feature; fast: the shell pairs tested).
        n_triangle_matches: of those, how many matched.
        n_candidates: matches passed to pruning (fast mode may subsample; paper: all).
        n_after_contact_check: candidates that kept every contact (pruning a).
        n_valid: candidates that also passed the collision check (pruning b).
        T_object_hand: (n_valid, 4, 4) wrist poses in the query object frame [m].
        T_fit: (n_valid, 4, 4) the fitted transforms (query object <- database object).
        object_triangles: (n_valid, 3) indices into ``points`` of the matched triangle, in the
            order of the pose triangle's vertices.
        contact_ids: (m,) contact ids of the pose (as in ``record.contacts``).
        contact_positions: (n_valid, m, 3) the pose's contacts moved onto the object [m].
        contact_normals: (n_valid, m, 3) their normals, rotated likewise.
        contact_distance: (n_valid, m) distance to the nearest oriented point of the whole
            surface (``index.surface``) [m] (pruning a).
        contact_normal_angle: (n_valid, m) angle to that point's normal [rad] (pruning a).
        contact_signed_distance: (n_valid, m) exact signed distance to the mesh [m].
        max_penetration: (n_valid,) deepest of the 38 hand points inside the object [m] (>= 0).
        seconds: wall time of :func:`align_pose` [s].
    """

    pose: str
    mode: str
    n_triangles_tested: int
    n_triangle_matches: int
    n_candidates: int
    n_after_contact_check: int
    n_valid: int
    T_object_hand: FloatArray
    T_fit: FloatArray
    object_triangles: IntArray
    contact_ids: IntArray
    contact_positions: FloatArray
    contact_normals: FloatArray
    contact_distance: FloatArray
    contact_normal_angle: FloatArray
    contact_signed_distance: FloatArray
    max_penetration: FloatArray
    seconds: float

    def stage_counts(self) -> dict[str, int]:
        """Candidates left after each stage, in order (for "which stage removed them")."""
        return {
            "triangles tested": self.n_triangles_tested,
            "triangle matches": self.n_triangle_matches,
            "candidates": self.n_candidates,
            "after contact check": self.n_after_contact_check,
            "after collision check": self.n_valid,
        }


# --------------------------------------------------------------------------- triangles
def triangle_descriptors(P: FloatArray, N: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Edge lengths and normal angles of triangles.

    Args:
        P: (..., 3, 3) vertex positions [m] (vertex index on the second-to-last axis).
        N: (..., 3, 3) unit vertex normals.

    Returns:
        ``edges`` (..., 3) ``e_k = |p_(k+1) - p_k|`` [m] and ``gammas`` (..., 3) angles between
        ``n_k`` and the oriented triangle normal [rad]; ``gammas`` are NaN for a degenerate
        (zero-area) triangle.
    """
    P = np.asarray(P, dtype=np.float64)
    N = np.asarray(N, dtype=np.float64)
    D = np.roll(P, -1, axis=-2) - P
    edges = np.sqrt(np.einsum("...ki,...ki->...k", D, D))
    nf = np.cross(P[..., 1, :] - P[..., 0, :], P[..., 2, :] - P[..., 0, :])
    length = np.linalg.norm(nf, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        nf = np.where(length > 1e-14, nf / length, np.nan)
    c = np.einsum("...ki,...i->...k", N, nf)
    gammas = np.arccos(np.clip(c, -1.0, 1.0))
    return edges, gammas


def pose_triangle(record: GraspRecord) -> PoseTriangle:
    """The alignment triangle of a record (``record.triangle()``) with its descriptor.

    Raises :class:`DatabaseError` when a triangle id is not one of the record's contacts or the
    triangle is degenerate (area below 0.1 cm^2).
    """
    ids = np.asarray(record.triangle(), dtype=np.int64)
    cids = record.contact_ids
    pos = {int(c): k for k, c in enumerate(cids)}
    missing = [int(i) for i in ids if int(i) not in pos]
    if missing:
        raise DatabaseError(f"record {record.name!r}: alignment triangle ids {missing} are not "
                            f"among its contact ids {cids.tolist()}")
    index = np.array([pos[int(i)] for i in ids], dtype=np.int64)
    P = record.contact_positions[index]
    N = record.contact_normals[index]
    area = 0.5 * float(np.linalg.norm(np.cross(P[1] - P[0], P[2] - P[0])))
    if area < 1e-5:
        raise DatabaseError(f"record {record.name!r}: alignment triangle {ids.tolist()} is "
                            f"degenerate (area {area * 1e4:.3g} cm^2); choose three contacts "
                            "spanning a larger triangle")
    edges, gammas = triangle_descriptors(P, N)
    return PoseTriangle(ids, index, P, N, edges, gammas)


def _matches(edges: FloatArray, gammas: FloatArray, tri: PoseTriangle, params: Params,
             ) -> NDArray[np.bool_]:
    """(n,) whether triangles with descriptors (n, 3), (n, 3) match the pose triangle."""
    ok = np.all(np.abs(edges - tri.edges) <= params.triangle_edge_tol_m, axis=1)
    ok &= np.all(np.abs(gammas - tri.gammas) <= params.triangle_angle_tol_rad, axis=1)
    return ok  # NaN gammas compare False


def _third_points(rng: np.random.Generator, n: int, i: IntArray, j: IntArray) -> IntArray:
    """One point index per pair, uniform over the points other than i and j (n >= 3)."""
    lo = np.minimum(i, j)
    hi = np.maximum(i, j)
    k = rng.integers(0, n - 2, size=len(i), dtype=np.int64)
    k += k >= lo
    k += k >= hi
    return k


def match_paper(points: OrientedPoints, features: FeatureSet, tri: PoseTriangle,
                params: Params) -> tuple[IntArray, int]:
    """Footnote 2: one test triangle per feature (its pair plus a random third point), 6 orders.

    Returns:
        ``(matches, n_tested)``: matches (k, 3) indices into ``points`` in the pose triangle's
        vertex order; ``n_tested = 6 x len(features)``.
    """
    n = len(points)
    X, N = points.points, points.normals
    fi = np.asarray(features.i, dtype=np.int64)
    fj = np.asarray(features.j, dtype=np.int64)
    if n < 3 or len(fi) == 0:
        return np.zeros((0, 3), dtype=np.int64), 0
    rng = np.random.default_rng(params.seed)
    fk = _third_points(rng, n, fi, fj)
    T = np.stack([fi, fj, fk], axis=1)  # (f, 3)
    e_tol = params.triangle_edge_tol_m
    out = []
    for s in range(0, len(T), _PAPER_CHUNK):
        Tc = T[s : s + _PAPER_CHUNK]
        Pc = X[Tc]  # (c, 3, 3)
        # the three pairwise distances, d[:, a, b] for vertex slots a, b of the random triple
        d01 = np.linalg.norm(Pc[:, 1] - Pc[:, 0], axis=1)
        d12 = np.linalg.norm(Pc[:, 2] - Pc[:, 1], axis=1)
        d20 = np.linalg.norm(Pc[:, 0] - Pc[:, 2], axis=1)
        dist = {(0, 1): d01, (1, 0): d01, (1, 2): d12, (2, 1): d12, (2, 0): d20, (0, 2): d20}
        for perm in _PERMUTATIONS:
            # pose vertex k <- triple slot perm[k]; edge k joins pose vertices k, k+1
            ok = np.ones(len(Tc), dtype=bool)
            for k in range(3):
                ok &= np.abs(dist[(int(perm[k]), int(perm[(k + 1) % 3]))] - tri.edges[k]) <= e_tol
            if not ok.any():
                continue
            cand = Tc[ok][:, perm]
            edges, gammas = triangle_descriptors(X[cand], N[cand])
            out.append(cand[_matches(edges, gammas, tri, params)])
    matches = np.concatenate(out) if out else np.zeros((0, 3), dtype=np.int64)
    return matches, 6 * len(T)


def _grid_subsample(X: FloatArray, h: float, rng: np.random.Generator, max_points: int,
                    ) -> IntArray:
    """Sorted indices of one point per voxel of side h (coarsened until at most ``max_points``)."""
    order = rng.permutation(len(X))
    Xo = X[order] - X.min(axis=0)
    for _ in range(8):
        k = np.floor(Xo / h).astype(np.int64)
        dims = k.max(axis=0) + 1
        key = k[:, 0] + dims[0] * (k[:, 1] + dims[1] * k[:, 2])
        _, first = np.unique(key, return_index=True)
        if len(first) <= max_points:
            break
        h *= 1.05 * math.sqrt(len(first) / max_points)
    return np.sort(order[first])


@dataclass(frozen=True)
class FastSearch:
    """Result of :func:`match_fast`.

    Attributes:
        matches: (k, 3) indices into ``points`` of matching triangles, in the pose triangle's
            vertex order.
        n_tested: triangle tests made (shell pairs).
        n_grid: grid points (triangle vertices available).
        n_hubs: grid points used as the hub vertex.
        fraction: Bernoulli fraction each shell was thinned to (1 = none).
        paper_expected: estimated number of matches paper mode finds with ``n_features`` test
            triangles on the same points.
    """

    matches: IntArray
    n_tested: int
    n_grid: int
    n_hubs: int
    fraction: float
    paper_expected: float


@dataclass(frozen=True, eq=False)
class PointIndex:
    """Search structures over one set of oriented points, built once and shared by all poses.

    Attributes:
        points: the oriented points triangles are taken from (possibly a region).
        surface: the oriented points of the whole object, for the contact check (pruning a;
            the same object as ``points`` when no whole-object points were given).
        tree: ``cKDTree`` over ``surface.points`` (nearest oriented point, pruning a).
        grid: sorted indices into ``points`` of the fast-mode vertex grid.
        seed: the seed the grid was drawn with.
        bound: lower bound of the distance to the nearest point, by voxel (see
            :class:`DistanceBound`); lets the contact check reject without a tree query.
    """

    points: OrientedPoints
    surface: OrientedPoints
    tree: cKDTree
    grid: IntArray
    seed: int
    bound: DistanceBound


@dataclass(frozen=True, eq=False)
class DistanceBound:
    """A voxel field of lower bounds on the distance from a point to its nearest oriented point.

    Voxels of side ``h`` cover the points' bounding box widened by ``margin`` on every side; each
    holds ``edt * h - sqrt(3) h``, where ``edt`` is the Euclidean distance transform (in voxels)
    to the nearest voxel holding a point: a query and a point each lie within ``sqrt(3) h / 2``
    of their voxel centres, so the bound never exceeds the true distance.  Outside the box the
    bound is ``margin``.  Lossless: a contact is rejected by it only if the tree would reject it.
    """

    lo: FloatArray
    h: float
    margin: float
    field: NDArray[np.float32]

    @staticmethod
    def build(X: FloatArray, h: float = 2.5e-3, margin: float = 0.03,
              max_voxels: int = 4_000_000) -> DistanceBound:
        from scipy.ndimage import distance_transform_edt

        lo = X.min(axis=0) - margin
        span = X.max(axis=0) + margin - lo
        while np.prod(np.ceil(span / h) + 1) > max_voxels:
            h *= 1.25
        dims = (np.ceil(span / h) + 1).astype(np.int64)
        empty = np.ones(tuple(dims), dtype=bool)
        k = np.floor((X - lo) / h).astype(np.int64)
        empty[k[:, 0], k[:, 1], k[:, 2]] = False
        edt = distance_transform_edt(empty)
        field = (edt * h - math.sqrt(3.0) * h).astype(np.float32)
        return DistanceBound(lo, h, margin, field)

    def __call__(self, Y: FloatArray) -> FloatArray:
        """Lower bounds (...) [m] of the distance of points Y (..., 3) to the nearest point."""
        k = np.floor((Y - self.lo) / self.h).astype(np.int64)
        dims = np.array(self.field.shape)
        inside = np.all((k >= 0) & (k < dims), axis=-1)
        kc = np.clip(k, 0, dims - 1)
        out = self.field[kc[..., 0], kc[..., 1], kc[..., 2]].astype(np.float64)
        return np.where(inside, out, self.margin)


def index_points(points: OrientedPoints, params: Params | None = None, *,
                 surface: OrientedPoints | None = None, grid_m: float | None = None,
                 max_grid_points: int = MAX_GRID_POINTS) -> PointIndex:
    """Build the :class:`PointIndex` of a query's oriented points (pass it to every
    :func:`align_pose` call on those points to build it once).

    Args:
        points: the query's oriented points (the triangles' vertices; possibly a region).
        params: ``seed`` and ``triangle_edge_tol_m`` (the default grid voxel side).
        surface: the whole object's oriented points for the contact check (the paper tests each
            contact against "the object's oriented point representation"); default ``points``.
        grid_m: voxel side of the fast-mode grid [m].
        max_grid_points: the grid is coarsened until at most this many points remain.
    """
    params = Params() if params is None else params
    surface = points if surface is None else surface
    h = GRID_FRACTION * params.triangle_edge_tol_m if grid_m is None else float(grid_m)
    if not h > 0:
        raise OptionError(f"grid_m must be positive, got {grid_m}")
    X = np.asarray(points.points, dtype=np.float64)
    S = np.asarray(surface.points, dtype=np.float64)
    rng = np.random.default_rng([params.seed, 3])
    grid = _grid_subsample(X, h, rng, max_grid_points) if len(X) else np.zeros(0, np.int64)
    if len(S):
        bound = DistanceBound.build(S)
    else:
        bound = DistanceBound(np.zeros(3), 1.0, 0.0, np.zeros((1, 1, 1), np.float32))
    return PointIndex(points, surface, cKDTree(S), grid, params.seed, bound)


class _TriangleSearch:
    """The fast-mode search of one pose triangle on one point index (steps 1-3 of the module
    docstring), able to thin less and return more matches on demand.

    Every shell entry gets one uniform number u at construction; a pass at fraction f keeps the
    entries with u < f, so a pass at a larger f returns a superset of the matches.
    """

    def __init__(self, index: PointIndex, tri: PoseTriangle, params: Params, n_features: int,
                 max_tests: int, max_hubs: int) -> None:
        self.tri, self.params, self.n_features = tri, params, n_features
        self.max_tests = max_tests
        self.f = 0.0
        self.matches = np.zeros((0, 3), dtype=np.int64)
        self.n_tested = 0
        self.total = 0.0
        X, N = index.points.points, index.points.normals
        G = self.G = index.grid
        ng = self.ng = len(G)
        rng = np.random.default_rng([params.seed, 4])
        self.hubs = hubs = np.sort(rng.choice(ng, size=min(ng, max_hubs), replace=False))
        if ng < 3:
            return
        tol_e, tol_g = params.triangle_edge_tol_m, params.triangle_angle_tol_rad
        XG = self.XG = X[G]
        self.NG = N[G]

        # hub o0 opposite the longest edge; cyclic relabelling o = (o0, o0+1, o0+2) keeps n_f
        o0 = (int(np.argmax(tri.edges)) + 2) % 3
        self.o = o = np.array([o0, (o0 + 1) % 3, (o0 + 2) % 3])
        r_ab = float(tri.edges[o[0]])  # |p_o1 - p_o0|
        r_ac = float(tri.edges[o[2]])  # |p_o0 - p_o2|
        self.r_bc = float(tri.edges[o[1]])  # |p_o2 - p_o1|, the longest
        g = tri.gammas[o]
        slack = np.minimum(g, np.pi - g) + tol_g  # angle prefilter bound per vertex
        # m = |asin(n . u)| <= slack  <=>  |n . D| <= sin(slack) |D|   (no bound past pi/2)
        self.sin_slack = np.where(slack < np.pi / 2, np.sin(np.minimum(slack, np.pi / 2)), np.inf)

        # one dense hub-to-grid matrix of squared distances (at most MAX_HUBS x
        # MAX_GRID_POINTS), float32 on centred coordinates; the band is 1e-6 m^2 wider and
        # the exact tests run in float64
        Xc = (XG - XG.mean(axis=0)).astype(np.float32)
        sq = np.einsum("ij,ij->i", Xc, Xc)
        D2 = np.matmul(Xc[hubs], np.ascontiguousarray(-2.0 * Xc.T))
        D2 += sq[hubs, None]
        D2 += sq[None, :]
        buf = np.empty_like(D2)
        inband = np.empty(D2.shape, dtype=bool)
        draw = np.random.default_rng([params.seed, 2])
        self.bands = []
        n_band = []
        for r, v in ((r_ab, 1), (r_ac, 2)):
            # (r - tol)^2 <= D2 <= (r + tol)^2  <=>  |D2 - (r^2 + tol^2)| <= 2 r tol
            np.subtract(D2, np.float32(r * r + tol_e * tol_e), out=buf)
            np.abs(buf, out=buf)
            np.less_equal(buf, np.float32(2.0 * r * tol_e + 1e-6), out=inband)
            fl = np.flatnonzero(inband)  # hub-major
            hi = fl // ng  # row in hubs
            oi = fl - hi * ng  # grid point
            self.bands.append((r, float(self.sin_slack[v]), hi, oi,
                               draw.random(len(fl), dtype=np.float32)))
            n_band.append(np.bincount(hi, minlength=len(hubs)))
        band_total = float(np.dot(n_band[0], n_band[1]))
        if band_total == 0:
            return
        # a first look at f_look (4x the band-based fraction) estimates the shell sizes after
        # the exact tests: E[tests at f] = f^2 x total, total being the tests without thinning
        self.f_look = min(1.0, 4.0 * math.sqrt(max_tests / band_total))
        self.look = self._shells(self.f_look)
        self.total = float(np.dot(np.bincount(self.look[0][0], minlength=ng),
                                  np.bincount(self.look[1][0], minlength=ng))) / self.f_look**2
        # all ordered grid triples in the shells, over every grid point as the hub
        self.total_all = self.total * ng / len(hubs)
        self.triples = float(ng) * (ng - 1) * (ng - 2)

    def _shells(self, f: float) -> list[tuple[IntArray, IntArray, FloatArray]]:
        """(hub, point, u) of the band entries with u < f that pass the exact shell tests."""
        tol_e = self.params.triangle_edge_tol_m
        out = []
        for r, s_other, hi, oi, u in self.bands:
            sel = u < f
            hub, oi, us = self.hubs[hi[sel]], oi[sel], u[sel]
            D = self.XG[oi] - self.XG[hub]
            d = np.sqrt(np.einsum("ij,ij->i", D, D))
            ok = (np.abs(d - r) <= tol_e) & (d > 0.0)
            ok &= np.abs(np.einsum("ij,ij->i", self.NG[hub], D)) <= self.sin_slack[0] * d
            ok &= np.abs(np.einsum("ij,ij->i", self.NG[oi], D)) <= s_other * d
            out.append((hub[ok], oi[ok], us[ok]))
        return out

    @property
    def paper_expected(self) -> float:
        """Estimated matches of paper mode (6 x n_features uniform ordered triples)."""
        if self.n_tested == 0 or self.total == 0:
            return 0.0
        q = len(self.matches) / self.n_tested
        return 6.0 * self.n_features * q * self.total_all / self.triples

    def run(self, f: float) -> IntArray:
        """All matches of the pass at fraction f (0 < f <= 1); a larger f than the last pass
        tests only the new pairs (a shell entry with f_last <= u < f on either side)."""
        if self.total == 0:
            return self.matches
        f = min(1.0, f)
        sh = self.look if f <= self.f_look else self._shells(f)
        (bh, bp, bu), (ch, cp, cu) = sh
        args = (self.XG, self.NG, self.G, self.tri, self.params, self.o, self.r_bc)
        f0 = self.f
        if 0.0 < f0 < f:
            kb, kc = bu < f, cu < f
            nb, nc = kb & (bu >= f0), kc & (cu >= f0)
            ob = bu < f0
            m1, t1 = _shell_pairs(*args, bh[nb], bp[nb], ch[kc], cp[kc], self.ng)
            m2, t2 = _shell_pairs(*args, bh[ob], bp[ob], ch[nc], cp[nc], self.ng)
            self.matches = np.concatenate([self.matches, m1, m2])
            self.n_tested += t1 + t2
        else:
            kb, kc = bu < f, cu < f
            self.matches, self.n_tested = _shell_pairs(*args, bh[kb], bp[kb], ch[kc], cp[kc],
                                                       self.ng)
        self.f = f
        return self.matches

    def first(self) -> IntArray:
        """The first pass, thinned to about ``max_tests`` tests; while it found almost nothing
        but paper mode could still find a match (by the upper estimate with ``len + 3``
        matches), the thinning halves (within ``MAX_TESTS_GROWTH x max_tests``)."""
        if self.total == 0:
            return self.matches
        self.run(math.sqrt(self.max_tests / self.total))
        f_max = min(1.0, math.sqrt(MAX_TESTS_GROWTH * self.max_tests / self.total))
        while len(self.matches) < 10 and self.f < f_max:
            q_up = (len(self.matches) + 3.0) / max(self.n_tested, 1)
            if 6.0 * self.n_features * q_up * self.total_all / self.triples < 1.0:
                break
            self.run(min(2.0 * self.f, f_max))
        return self.matches

    def ensure(self, n_wanted: float, max_tests: float) -> IntArray:
        """At least about ``n_wanted`` matches (1.2x aimed), thinning less, within ``max_tests``."""
        n = len(self.matches)
        if n >= n_wanted or self.f >= 1.0 or n == 0:
            return self.matches
        f = self.f * math.sqrt(1.2 * n_wanted / n)
        f = min(f, math.sqrt(max_tests / self.total), 1.0)
        return self.run(f) if f > self.f else self.matches


def match_fast(index: PointIndex, tri: PoseTriangle, params: Params, *,
               n_features: int, min_matches: int = MAX_CANDIDATES, max_tests: int = MAX_TESTS,
               max_hubs: int = MAX_HUBS) -> FastSearch:
    """Indexed search for matching triangles (module docstring, fast mode steps 1-3).

    A first pass of about ``max_tests`` tests; a second pass thins less when it gave fewer than
    ``max(min_matches, 2 x paper_expected)`` matches (within ``MAX_TESTS_GROWTH x max_tests``).

    Args:
        index: the query's points and their vertex grid (:func:`index_points`).
        tri: the pose's alignment triangle.
        params: thresholds and seed.
        n_features: the number of test triangles paper mode would use.
        min_matches: matches wanted at least (when that many exist).
        max_tests: budget of triangle tests of the first pass.
        max_hubs: largest number of hub points (a seeded subsample of the grid).
    """
    s = _TriangleSearch(index, tri, params, n_features, max_tests, max_hubs)
    s.first()
    s.ensure(max(float(min_matches), 2.0 * s.paper_expected), MAX_TESTS_GROWTH * max_tests)
    return FastSearch(s.matches, s.n_tested, s.ng, len(s.hubs), s.f, s.paper_expected)


def _shell_pairs(XG: FloatArray, NG: FloatArray, G: IntArray, tri: PoseTriangle,
                 params: Params, o: IntArray, r_bc: float, b_hub: IntArray, b_pt: IntArray,
                 c_hub: IntArray, c_pt: IntArray, ng: int) -> tuple[IntArray, int]:
    """Test every (b, c) of each hub's two shells (both hub-major); matches as point indices."""
    nc = np.bincount(c_hub, minlength=ng)
    c_start = np.cumsum(nc) - nc
    runs = nc[b_hub]  # partners of each b entry: the c shell of its hub
    n_tests = int(runs.sum())
    cum = np.cumsum(runs)
    tol = params.triangle_edge_tol_m
    lo2, hi2 = max(r_bc - tol, 0.0) ** 2, (r_bc + tol) ** 2
    Xb, Xc = XG[b_pt], XG[c_pt]
    out = []
    start = 0
    while start < len(b_pt):
        base = cum[start - 1] if start else 0
        stop = max(int(np.searchsorted(cum, base + _FAST_CHUNK, side="right")), start + 1)
        rn = runs[start:stop]
        ib = np.repeat(np.arange(start, stop), rn)
        ic = np.repeat(c_start[b_hub[start:stop]] - (np.cumsum(rn) - rn), rn)
        ic += np.arange(len(ib))
        D = Xc[ic] - Xb[ib]
        d2 = np.einsum("ij,ij->i", D, D)
        ok = (d2 >= lo2) & (d2 <= hi2)
        ib, ic = ib[ok], ic[ok]
        cand = np.empty((len(ib), 3), dtype=np.int64)
        cand[:, o[0]], cand[:, o[1]], cand[:, o[2]] = b_hub[ib], b_pt[ib], c_pt[ic]
        edges, gammas = triangle_descriptors(XG[cand], NG[cand])
        out.append(G[cand[_matches(edges, gammas, tri, params)]])
        start = stop
    matches = np.concatenate(out) if out else np.zeros((0, 3), dtype=np.int64)
    return matches, n_tests


# --------------------------------------------------------------------------- rigid fit
def fit_triangles(p_src: FloatArray, n_src: FloatArray, p_dst: FloatArray, n_dst: FloatArray,
                  normal_weight_m: float) -> FloatArray:
    """Batched oriented rigid fit of one source triangle onto many destination triangles.

    The objective and closed form of :func:`graspmatch.transforms.rigid_fit_oriented` (points
    and normals, normal length L = ``normal_weight_m``), for all destinations at once.

    Args:
        p_src, n_src: (3, 3) source points [m] and unit normals.
        p_dst, n_dst: (n, 3, 3) destination points [m] and unit normals.
        normal_weight_m: L [m].

    Returns:
        (n, 4, 4) proper rigid transforms ``T_dst_src``.
    """
    p_dst = np.asarray(p_dst, dtype=np.float64)
    n_dst = np.asarray(n_dst, dtype=np.float64)
    n_src = n_src / np.linalg.norm(n_src, axis=1, keepdims=True)
    n_dst = n_dst / np.linalg.norm(n_dst, axis=2, keepdims=True)
    cs = p_src.mean(axis=0)
    cd = p_dst.mean(axis=1)  # (n, 3)
    H = np.einsum("ki,nkj->nij", p_src - cs, p_dst - cd[:, None, :])
    H += normal_weight_m**2 * np.einsum("ki,nkj->nij", n_src, n_dst)
    U, _, Vt = np.linalg.svd(H)
    V = np.swapaxes(Vt, 1, 2)
    Ut = np.swapaxes(U, 1, 2)
    d = np.sign(np.linalg.det(V @ Ut))
    d[d == 0] = 1.0
    V[:, :, 2] *= d[:, None]
    R = V @ Ut
    T = np.zeros((len(p_dst), 4, 4))
    T[:, :3, :3] = R
    T[:, :3, 3] = cd - np.einsum("nij,j->ni", R, cs)
    T[:, 3, 3] = 1.0
    return T


# --------------------------------------------------------------------------- pruning
def _contact_check(tree: cKDTree, points: OrientedPoints, C: FloatArray, Cn: FloatArray,
                   T: FloatArray, params: Params, order: IntArray,
                   bound: DistanceBound | None = None) -> NDArray[np.bool_]:
    """(n,) whether every contact of each candidate is near the surface with a close normal.

    C, Cn: (m, 3) contacts and normals (database frame); T: (n, 4, 4) fits.  With ``bound``,
    candidates with a contact surely too far are dropped first (one lookup for all contacts);
    then contacts are tested in ``order`` with the tree over the candidates still alive.
    """
    R, t = T[:, :3, :3], T[:, :3, 3]
    tol = params.contact_distance_tol_m
    alive = np.arange(len(T))
    if bound is not None and len(T):
        Y = np.matmul(R, C.T) + t[:, :, None]  # (n, 3, m)
        lb = bound(np.swapaxes(Y, 1, 2))  # (n, m)
        alive = np.flatnonzero(np.all(lb <= tol, axis=1))
    cos_tol = math.cos(params.contact_normal_tol_rad)
    for c in order:
        if len(alive) == 0:
            break
        Ra = R[alive]
        y = Ra @ C[c] + t[alive]
        dist, nn = tree.query(y, distance_upper_bound=tol)
        ok = np.isfinite(dist)
        ok[ok] = np.einsum("ij,ij->i", Ra[ok] @ Cn[c], points.normals[nn[ok]]) >= cos_tol
        alive = alive[ok]
    out = np.zeros(len(T), dtype=bool)
    out[alive] = True
    return out


_Kept = tuple[FloatArray, IntArray, FloatArray, FloatArray, int]


class _Pruner:
    """Rigid fits and pruning (a) and (b) of candidate triangles of one pose on one object."""

    def __init__(self, record: GraspRecord, obj: GraspObject, index: PointIndex,
                 tri: PoseTriangle, hand: HandModel, params: Params) -> None:
        self.record, self.obj, self.index, self.tri, self.params = record, obj, index, tri, params
        self.C, self.Cn = record.contact_positions, record.contact_normals
        m = len(self.C)
        # the triangle's own contacts nearly always pass: test the others first
        rest = np.setdiff1d(np.arange(m), tri.index)
        self.order = np.concatenate([rest, tri.index])
        self.H38 = hand.contact_positions(record.q)  # (38, 3) hand frame
        self.T_rec = record.T

    def __call__(self, cand: IntArray) -> _Kept:
        """(T_fit, cand, max penetration, signed distances (n, 38), n after the contact check)
        of the candidates (k, 3) that pass both checks."""
        z = np.zeros
        none: _Kept = (z((0, 4, 4)), z((0, 3), dtype=np.int64), z(0), z((0, 38)), 0)
        if len(cand) == 0:
            return none
        pts, p = self.index.points, self.params
        T_fit = fit_triangles(self.tri.points, self.tri.normals, pts.points[cand],
                              pts.normals[cand], p.alpha_m_per_rad)
        # (a) every contact near the surface with a close normal
        ok = _contact_check(self.index.tree, self.index.surface, self.C, self.Cn, T_fit, p,
                            self.order, self.index.bound)
        n_contact = int(ok.sum())
        if n_contact == 0:
            return none
        T_fit, cand = T_fit[ok], cand[ok]
        # (b) the 38 potential contact points: exact signed distance, one call
        T_new = T_fit @ self.T_rec
        P38 = np.einsum("nij,kj->nki", T_new[:, :3, :3], self.H38) + T_new[:, None, :3, 3]
        sd = self.obj.signed_distance(P38.reshape(-1, 3)).distance.reshape(len(T_new), -1)
        pen = np.maximum(-sd.min(axis=1), 0.0)
        ok = pen <= p.max_penetration_m
        return T_fit[ok], cand[ok], pen[ok], sd[ok], n_contact


def _shuffled(a: IntArray, seed: list[int]) -> IntArray:
    return a[np.random.default_rng(seed).permutation(len(a))]


def _fast_rounds(search: _TriangleSearch, pool: IntArray, prune: _Pruner, max_candidates: int,
                 max_tests: int, seed: list[int]) -> tuple[_Kept, int]:
    """Fast mode step 4: prune candidates from the (shuffled) match pool in rounds, until the
    valid count is safely above paper mode's expected one; returns the kept and the number of
    candidates pruned."""
    E = search.paper_expected
    guard = FIRST_ROUND_FACTOR * E  # candidates the guarantee asks for (grows by rounds)
    parts: list[_Kept] = []
    used = 0
    grow = 0
    while True:
        want = math.ceil(max(float(max_candidates), guard))
        if want > len(pool):  # more matches: a less thinned pass (a superset), new ones appended
            # the guarantee may grow the search to MAX_TESTS_GROWTH x the budget, the floor
            # max_candidates only to twice the budget
            search.ensure(guard, MAX_TESTS_GROWTH * max_tests)
            allm = search.ensure(want, 2.0 * max_tests)
            n_pts = len(prune.index.points)
            key = (allm[:, 0] * n_pts + allm[:, 1]) * n_pts + allm[:, 2]
            old = (pool[:, 0] * n_pts + pool[:, 1]) * n_pts + pool[:, 2]
            grow += 1
            pool = np.concatenate([pool, _shuffled(allm[~np.isin(key, old)], [*seed, grow])])
        take = pool[used:want]
        if len(take) == 0:
            break
        parts.append(prune(take))
        used += len(take)
        V = sum(len(k[0]) for k in parts)
        E = search.paper_expected
        cap = MAX_PAPER_FACTOR * E
        mu = E * (V + 0.5) / used  # paper mode's expected valid count (Jeffreys-smoothed rate)
        z = MARGIN_SIGMAS
        if V >= mu + z * math.sqrt(mu + V) or used >= cap:
            break
        # the valid count V' that would suffice: V' - mu = z sqrt(mu + V'), and the candidates
        # it takes at the rate seen so far (10 % more; at least 25 % more than so far)
        y = 0.5 * (z * z + math.sqrt(z**4 + 8.0 * z * z * mu))
        guard = min(cap, max(1.1 * (mu + y) * used / (V + 0.5), 1.25 * used))
    if not parts:
        zeros = np.zeros
        return (zeros((0, 4, 4)), zeros((0, 3), dtype=np.int64), zeros(0), zeros((0, 38)), 0), 0
    kept: _Kept = (np.concatenate([k[0] for k in parts]), np.concatenate([k[1] for k in parts]),
                   np.concatenate([k[2] for k in parts]), np.concatenate([k[3] for k in parts]),
                   sum(k[4] for k in parts))
    return kept, used


def _empty_result(record: GraspRecord, mode: str, m: int, t0: float, **counts: int,
                  ) -> AlignmentResult:
    z = np.zeros
    base = dict(n_triangles_tested=0, n_triangle_matches=0, n_candidates=0,
                n_after_contact_check=0)
    base.update(counts)
    return AlignmentResult(
        pose=record.name, mode=mode, n_valid=0, T_object_hand=z((0, 4, 4)), T_fit=z((0, 4, 4)),
        object_triangles=z((0, 3), dtype=np.int64), contact_ids=record.contact_ids,
        contact_positions=z((0, m, 3)), contact_normals=z((0, m, 3)),
        contact_distance=z((0, m)), contact_normal_angle=z((0, m)),
        contact_signed_distance=z((0, m)), max_penetration=z(0),
        seconds=time.perf_counter() - t0, **base)


# --------------------------------------------------------------------------- main entry
def align_pose(
    record: GraspRecord,
    obj: GraspObject,
    points: OrientedPoints,
    features: FeatureSet | None,
    params: Params,
    *,
    hand: HandModel,
    max_candidates: int = MAX_CANDIDATES,
    max_tests: int = MAX_TESTS,
    max_hubs: int = MAX_HUBS,
    surface: OrientedPoints | None = None,
    index: PointIndex | None = None,
) -> AlignmentResult:
    """Align a database pose to a query object and prune the poor alignments (Sec. III-C.1-2).

    Args:
        record: the candidate pose (contacts and wrist pose in its database object's frame).
        obj: the query object (object frame, metres).
        points: the query's oriented points (object frame; may be restricted to a region).
        features: the query's pair features (indices into ``points``); paper mode uses one test
            triangle per feature, and builds ``object_features(points, seed=params.seed + 1)``
            when None.  Fast mode uses only their number.
        params: thresholds, ``mode`` and ``seed``.
        hand: the hand model the pose was recorded with (for the 38 collision points).
        max_candidates: fast mode: candidates of the first pruning round, at least (when that
            many triangles match; module docstring, step 4).
        max_tests: fast mode: budget of triangle tests (first pass).
        max_hubs: fast mode: largest number of grid points used as the hub vertex.
        surface: the whole object's oriented points for the contact check, when ``points`` is
            a region (default ``points``); ignored when ``index`` is given (it holds its own).
        index: :func:`index_points` of ``points`` (built here when None; pass it to share
            the KD-tree, the grid and the bounds between the poses of one query).

    Returns:
        The valid alignments and the number of candidates after each stage.
    """
    t0 = time.perf_counter()
    if params.mode not in ("paper", "fast"):
        raise OptionError(f"mode {params.mode!r} is not one of paper, fast")
    tri = pose_triangle(record)
    C = record.contact_positions
    Cn = record.contact_normals
    m = len(C)
    if len(points) < 3:
        return _empty_result(record, params.mode, m, t0)
    if index is None:
        index = index_points(points, params, surface=surface)
    elif index.points is not points:
        raise ValueError("align_pose: index was built for other points (use index_points(points))")
    if features is None:
        if params.mode == "paper":
            features = object_features(points, density_per_m2=params.features_per_m2,
                                       seed=params.seed + 1)
        n_features = max(round(points.area_m2 * params.features_per_m2), 1)
    else:
        n_features = len(features)

    # --- Sec. III-C.1: matching triangles, then Sec. III-C.2: pruning
    prune = _Pruner(record, obj, index, tri, hand, params)
    if params.mode == "paper":
        assert features is not None
        matches, n_tested = match_paper(points, features, tri, params)
        kept = prune(matches)
        n_matches, n_cand = len(matches), len(matches)
    else:
        search = _TriangleSearch(index, tri, params, n_features, max_tests, max_hubs)
        pool = _shuffled(search.first(), [params.seed, 1])
        kept, n_cand = _fast_rounds(search, pool, prune, max_candidates, max_tests,
                                    [params.seed, 1])
        n_tested, n_matches = search.n_tested, len(search.matches)
    T_fit, cand, pen, sd, n_contact = kept
    counts = dict(n_triangles_tested=int(n_tested), n_triangle_matches=int(n_matches),
                  n_candidates=int(n_cand), n_after_contact_check=int(n_contact))
    n_valid = len(T_fit)
    if n_valid == 0:
        return _empty_result(record, params.mode, m, t0, **counts)

    # --- report the contacts of the valid alignments
    T_new = T_fit @ record.T
    R = T_fit[:, :3, :3]
    Cp = np.einsum("nij,kj->nki", R, C) + T_fit[:, None, :3, 3]
    Cq = np.einsum("nij,kj->nki", R, Cn)
    dist, nn = index.tree.query(Cp.reshape(-1, 3))
    cosang = np.einsum("ij,ij->i", Cq.reshape(-1, 3), index.surface.normals[nn])
    ang = np.arccos(np.clip(cosang, -1.0, 1.0))
    # the contacts are potential contact points of the hand: reuse their signed distances when
    # the record's contact positions are the forward kinematics' (as records are written)
    ids = record.contact_ids
    if np.abs(prune.H38[ids] @ record.T[:3, :3].T + record.T[:3, 3] - C).max() <= 1e-6:
        csd = sd[:, ids]
    else:
        csd = obj.signed_distance(Cp.reshape(-1, 3)).distance
    return AlignmentResult(
        pose=record.name,
        mode=params.mode,
        n_valid=n_valid,
        T_object_hand=T_new,
        T_fit=T_fit,
        object_triangles=cand,
        contact_ids=record.contact_ids,
        contact_positions=Cp,
        contact_normals=Cq,
        contact_distance=dist.reshape(n_valid, m),
        contact_normal_angle=ang.reshape(n_valid, m),
        contact_signed_distance=csd.reshape(n_valid, m),
        max_penetration=pen,
        seconds=time.perf_counter() - t0,
        **counts,
    )
