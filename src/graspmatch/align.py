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
(:func:`index_points` builds the grid and the KD-tree once per query; :func:`match_fast` searches):

1. *Grid*: one oriented point per cubic voxel of side ``grid_m`` (default the edge tolerance,
   0.5 cm; coarsened until at most ``MAX_GRID_POINTS`` = 2000 remain), picked in a seeded random
   order: a uniform, evenly spread subset of ``points`` used as triangle vertices.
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
   The tests are capped: when ``sum |B_a| |C_a|`` exceeds ``MAX_TESTS`` = 200 000, each shell is
   thinned by the same seeded Bernoulli fraction, so every hub keeps its share.  Each ordered
   assignment (a -> hub, b -> 2nd, c -> 3rd vertex) is produced at most once, so the matches need
   no deduplication; a near-symmetric triangle matched in two orders gives two different
   transforms, as in paper mode.
4. *Enough matches*: from the measured match rate ``q`` the search estimates how many matches
   paper mode finds on the same points (a uniform ordered triple of grid points matches with
   probability ``p = q x sum_all |B_a||C_a| / N^3``; paper mode tests ``6 x n_features`` such
   triples).  When fewer than ``max(MAX_CANDIDATES, 2 x that estimate)`` matches came out of the
   thinned shells, a second pass thins less.  The matches are then subsampled (seeded, without
   replacement) to that same number and passed to pruning.  Both keep fast mode at or above
   paper mode's valid alignments per pose (measured in ``tests/test_align.py`` and
   ``benchmarks/bench_align.py``).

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
    ``contact_distance_tol_m`` (1 cm) of its nearest oriented point (``cKDTree`` over ``points``)
    and its normal within ``contact_normal_tol_rad`` (1 rad) of that point's normal.  Both modes
    use this paper test (ours: fast mode keeps it too, so that a transform found by both modes is
    judged identically; it is also faster than the exact distance).  Contacts are tested one at a
    time over the surviving candidates (early rejection).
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
from scipy.spatial.distance import cdist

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
    "MAX_CANDIDATES",
    "MAX_GRID_POINTS",
    "MAX_HUBS",
    "MAX_TESTS",
    "AlignmentResult",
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
MAX_TESTS = 200_000
#: Fast mode: matches passed to pruning (raised to twice paper mode's expected matches) (ours).
MAX_CANDIDATES = 1000
#: Fast mode: largest number of grid points used as triangle vertices (ours).
MAX_GRID_POINTS = 2000
#: Fast mode: largest number of grid points used as the hub vertex (ours).
MAX_HUBS = 400

#: The 6 vertex orders: object triangle vertex ``perm[k]`` is assigned to pose vertex k.
_PERMUTATIONS = np.array(list(itertools.permutations(range(3))), dtype=np.int64)
#: Chunk sizes of the vectorised tests (memory vs overhead).
_PAPER_CHUNK = 200_000
_FAST_CHUNK = 1_000_000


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
        contact_distance: (n_valid, m) distance to the nearest oriented point [m] (pruning a).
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


def _angle_margin(n: FloatArray, u: FloatArray) -> FloatArray:
    """m = |pi/2 - angle(n, u)| for unit normals n (k, 3) and unit edge directions u (k, 3)."""
    c = np.clip(np.einsum("ij,ij->i", n, u), -1.0, 1.0)
    return np.abs(np.arcsin(c))  # pi/2 - arccos(c) = arcsin(c)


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
        points: the oriented points indexed.
        tree: ``cKDTree`` over ``points.points`` (nearest oriented point, pruning a).
        grid: sorted indices into ``points`` of the fast-mode vertex grid.
        seed: the seed the grid was drawn with.
    """

    points: OrientedPoints
    tree: cKDTree
    grid: IntArray
    seed: int


def index_points(points: OrientedPoints, params: Params | None = None, *,
                 grid_m: float | None = None, max_grid_points: int = MAX_GRID_POINTS,
                 ) -> PointIndex:
    """Build the :class:`PointIndex` of a query's oriented points (pass it to every
    :func:`align_pose` call on those points to build it once).

    Args:
        points: the query's oriented points.
        params: ``seed`` and ``triangle_edge_tol_m`` (the default grid voxel side).
        grid_m: voxel side of the fast-mode grid [m].
        max_grid_points: the grid is coarsened until at most this many points remain.
    """
    params = Params() if params is None else params
    h = params.triangle_edge_tol_m if grid_m is None else float(grid_m)
    if not h > 0:
        raise OptionError(f"grid_m must be positive, got {grid_m}")
    X = np.asarray(points.points, dtype=np.float64)
    rng = np.random.default_rng([params.seed, 3])
    grid = _grid_subsample(X, h, rng, max_grid_points) if len(X) else np.zeros(0, np.int64)
    return PointIndex(points, cKDTree(X), grid, params.seed)


def match_fast(index: PointIndex, tri: PoseTriangle, params: Params, *,
               n_features: int, min_matches: int = MAX_CANDIDATES, max_tests: int = MAX_TESTS,
               max_hubs: int = MAX_HUBS) -> FastSearch:
    """Indexed search for matching triangles (module docstring, fast mode steps 1-4).

    Args:
        index: the query's points and their vertex grid (:func:`index_points`).
        tri: the pose's alignment triangle.
        params: thresholds and seed.
        n_features: the number of test triangles paper mode would use.
        min_matches: matches wanted at least (when that many exist); the search also aims at
            twice the number paper mode is expected to find.
        max_tests: budget of triangle tests of the first pass.
        max_hubs: largest number of hub points (a seeded subsample of the grid).
    """
    X, N = index.points.points, index.points.normals
    rng = np.random.default_rng([params.seed, 4])
    tol_e, tol_g = params.triangle_edge_tol_m, params.triangle_angle_tol_rad
    none = np.zeros((0, 3), dtype=np.int64)
    G = index.grid
    ng = len(G)
    if ng < 3:
        return FastSearch(none, 0, ng, 0, 1.0, 0.0)
    XG, NG = X[G], N[G]
    hubs = np.sort(rng.choice(ng, size=min(ng, max_hubs), replace=False))

    # hub o0 opposite the longest edge; cyclic relabelling o = (o0, o0+1, o0+2) keeps n_f
    o0 = (int(np.argmax(tri.edges)) + 2) % 3
    o = np.array([o0, (o0 + 1) % 3, (o0 + 2) % 3])
    r_ab = float(tri.edges[o[0]])  # |p_o1 - p_o0|
    r_ac = float(tri.edges[o[2]])  # |p_o0 - p_o2|
    r_bc = float(tri.edges[o[1]])  # |p_o2 - p_o1|, the longest
    g = tri.gammas[o]
    slack = np.minimum(g, np.pi - g) + tol_g  # angle prefilter bound per vertex

    Dm = cdist(XG[hubs], XG)  # (hubs, grid) [m]; at most MAX_HUBS x MAX_GRID_POINTS

    def shell(r: float, slack_other: float) -> tuple[IntArray, IntArray]:
        hi, oi = np.nonzero((np.abs(Dm - r) <= tol_e) & (Dm > 0.0))  # hub-major order
        hub = hubs[hi]
        U = (XG[oi] - XG[hub]) / Dm[hi, oi][:, None]
        ok = (_angle_margin(NG[hub], U) <= slack[0]) & (_angle_margin(NG[oi], U) <= slack_other)
        return hub[ok], oi[ok]

    b_hub, b_pt = shell(r_ab, slack[1])
    c_hub, c_pt = shell(r_ac, slack[2])
    total = float(np.dot(np.bincount(b_hub, minlength=ng), np.bincount(c_hub, minlength=ng)))
    if total == 0:
        return FastSearch(none, 0, ng, len(hubs), 1.0, 0.0)
    # all ordered grid triples the hubs' shells hold, over every grid point as the hub
    total_all = total * ng / len(hubs)
    triples = float(ng) * (ng - 1) * (ng - 2)

    def run(f: float) -> tuple[IntArray, int]:
        r = np.random.default_rng([params.seed, 2])  # same draws for every f: nested subsets
        keep_b = r.random(len(b_pt)) < f
        keep_c = r.random(len(c_pt)) < f
        return _shell_pairs(XG, NG, G, tri, params, o, r_bc, b_hub[keep_b], b_pt[keep_b],
                            c_hub[keep_c], c_pt[keep_c], ng)

    f = min(1.0, math.sqrt(max_tests / total))
    matches, n_tested = run(f)
    q = len(matches) / max(n_tested, 1)
    paper_expected = 6.0 * n_features * q * total_all / triples
    want = max(float(min_matches), 2.0 * paper_expected)
    if len(matches) < want and f < 1.0 and q > 0:
        # second pass: thin less, aiming at 1.2 x the wanted matches (the tests grow as f^2)
        f = min(1.0, f * math.sqrt(1.2 * want / max(len(matches), 1.0)))
        matches, n_tested = run(f)
        q = len(matches) / max(n_tested, 1)
        paper_expected = 6.0 * n_features * q * total_all / triples
    return FastSearch(matches, n_tested, ng, len(hubs), f, paper_expected)


def _shell_pairs(XG: FloatArray, NG: FloatArray, G: IntArray, tri: PoseTriangle,
                 params: Params, o: IntArray, r_bc: float, b_hub: IntArray, b_pt: IntArray,
                 c_hub: IntArray, c_pt: IntArray, ng: int) -> tuple[IntArray, int]:
    """Test every (b, c) of each hub's two shells; matches as indices into the points."""
    nb = np.bincount(b_hub, minlength=ng)
    nc = np.bincount(c_hub, minlength=ng)
    b_start = np.cumsum(nb) - nb
    c_start = np.cumsum(nc) - nc
    per_hub = nb * nc
    hubs = np.flatnonzero(per_hub)
    cum = np.cumsum(per_hub[hubs])
    out = []
    start = 0
    while start < len(hubs):
        base = cum[start - 1] if start else 0
        stop = max(int(np.searchsorted(cum, base + _FAST_CHUNK, side="right")), start + 1)
        hs = hubs[start:stop]
        cnt = per_hub[hs]
        rep = np.repeat(hs, cnt)
        k = np.arange(int(cnt.sum()), dtype=np.int64) - np.repeat(np.cumsum(cnt) - cnt, cnt)
        ncr = nc[rep]
        b_idx = b_pt[b_start[rep] + k // ncr]
        c_idx = c_pt[c_start[rep] + k % ncr]
        dbc = np.linalg.norm(XG[c_idx] - XG[b_idx], axis=1)
        ok = np.abs(dbc - r_bc) <= params.triangle_edge_tol_m
        cand = np.empty((int(ok.sum()), 3), dtype=np.int64)
        cand[:, o[0]], cand[:, o[1]], cand[:, o[2]] = rep[ok], b_idx[ok], c_idx[ok]
        edges, gammas = triangle_descriptors(XG[cand], NG[cand])
        out.append(G[cand[_matches(edges, gammas, tri, params)]])
        start = stop
    matches = np.concatenate(out) if out else np.zeros((0, 3), dtype=np.int64)
    return matches, int(per_hub.sum())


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
                   T: FloatArray, params: Params, order: IntArray) -> NDArray[np.bool_]:
    """(n,) whether every contact of each candidate is near the surface with a close normal.

    C, Cn: (m, 3) contacts and normals (database frame); T: (n, 4, 4) fits.  Contacts are
    tested in ``order`` over the candidates still alive.
    """
    alive = np.ones(len(T), dtype=bool)
    cos_tol = math.cos(params.contact_normal_tol_rad)
    for c in order:
        idx = np.flatnonzero(alive)
        if len(idx) == 0:
            break
        R = T[idx, :3, :3]
        y = np.einsum("nij,j->ni", R, C[c]) + T[idx, :3, 3]
        dist, nn = tree.query(y, distance_upper_bound=params.contact_distance_tol_m)
        ok = np.isfinite(dist)
        yn = np.einsum("nij,j->ni", R[ok], Cn[c])
        okn = np.einsum("ij,ij->i", yn, points.normals[nn[ok]]) >= cos_tol
        ok[np.flatnonzero(ok)[~okn]] = False
        alive[idx[~ok]] = False
    return alive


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
        max_candidates: fast mode: matches passed to pruning, at least (module docstring).
        max_tests: fast mode: budget of triangle tests.
        index: :func:`index_points` of ``points`` (built here when None; pass it to share
            the KD-tree and the grid between the poses of one query).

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
        index = index_points(points, params)
    elif index.points is not points:
        raise ValueError("align_pose: index was built for other points (use index_points(points))")
    if features is None:
        if params.mode == "paper":
            features = object_features(points, density_per_m2=params.features_per_m2,
                                       seed=params.seed + 1)
        n_features = max(round(points.area_m2 * params.features_per_m2), 1)
    else:
        n_features = len(features)

    # --- Sec. III-C.1: matching triangles
    if params.mode == "paper":
        assert features is not None
        matches, n_tested = match_paper(points, features, tri, params)
        cand = matches
    else:
        fs = match_fast(index, tri, params, n_features=n_features, min_matches=max_candidates,
                        max_tests=max_tests)
        matches, n_tested = fs.matches, fs.n_tested
        cap = max(int(max_candidates), math.ceil(2.0 * fs.paper_expected))
        cand = matches
        if len(matches) > cap:
            rng = np.random.default_rng([params.seed, 1])
            cand = matches[np.sort(rng.choice(len(matches), size=cap, replace=False))]
    counts = dict(n_triangles_tested=int(n_tested), n_triangle_matches=len(matches),
                  n_candidates=len(cand))
    if len(cand) == 0:
        return _empty_result(record, params.mode, m, t0, **counts)

    # --- rigid fits: database object -> query object
    X, N = points.points, points.normals
    T_fit = fit_triangles(tri.points, tri.normals, X[cand], N[cand], params.alpha_m_per_rad)

    # --- Sec. III-C.2 (a): every contact near the surface with a close normal
    tree = index.tree
    rest = np.setdiff1d(np.arange(m), tri.index)
    order = np.concatenate([rest, tri.index])  # the triangle's own contacts nearly always pass
    ok = _contact_check(tree, points, C, Cn, T_fit, params, order)
    counts["n_after_contact_check"] = int(ok.sum())
    if not ok.any():
        return _empty_result(record, params.mode, m, t0, **counts)
    T_fit, cand = T_fit[ok], cand[ok]

    # --- Sec. III-C.2 (b): collisions of the 38 potential contact points (exact signed distance)
    T_new = T_fit @ record.T
    H38 = hand.contact_positions(record.q)  # (38, 3) hand frame
    P38 = np.einsum("nij,kj->nki", T_new[:, :3, :3], H38) + T_new[:, None, :3, 3]
    sd = obj.signed_distance(P38.reshape(-1, 3)).distance.reshape(len(T_new), -1)
    pen = np.maximum(-sd.min(axis=1), 0.0)
    ok = pen <= params.max_penetration_m
    T_fit, T_new, cand, pen, sd = T_fit[ok], T_new[ok], cand[ok], pen[ok], sd[ok]
    n_valid = len(T_fit)
    if n_valid == 0:
        return _empty_result(record, params.mode, m, t0, **counts)

    # --- report the contacts of the valid alignments
    R = T_fit[:, :3, :3]
    Cp = np.einsum("nij,kj->nki", R, C) + T_fit[:, None, :3, 3]
    Cq = np.einsum("nij,kj->nki", R, Cn)
    dist, nn = tree.query(Cp.reshape(-1, 3))
    cosang = np.einsum("ij,ij->i", Cq.reshape(-1, 3), N[nn])
    ang = np.arccos(np.clip(cosang, -1.0, 1.0))
    # the contacts are potential contact points of the hand: reuse their signed distances when
    # the record's contact positions are the forward kinematics' (as records are written)
    ids = record.contact_ids
    if np.abs(H38[ids] @ record.T[:3, :3].T + record.T[:3, 3] - C).max() <= 1e-6:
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
