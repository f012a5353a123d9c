"""Our indexed triangle search (fast mode) and its pruning rounds.

Search, ``params.search == "indexed"`` (fast mode) (ours; same thresholds, same test)
--------------------------------------------------------------------
An indexed search that builds only triangles whose two edges at one vertex already match
(:func:`index_points` builds the grid, the KD-tree and the distance bounds once per query;
:func:`match_fast` searches):

1. *Grid*: one oriented point per cubic voxel of side ``grid_m`` (default half the edge
   tolerance, 2.5 mm; coarsened until at most ``align_max_grid_points`` = 8000 remain), picked in a
   seeded random order: a uniform, evenly spread subset of ``points`` used as triangle vertices
   (a coarser grid, 5 mm / 2000 points, gave as many valid alignments on average but with a
   large spread from run to run: the valid alignments of a pose are narrow in pose space).
2. *Hubs and shells*: the *hub* is the pose vertex opposite its longest edge (so its two edges
   are the shortest), the vertices relabelled cyclically (which keeps ``n_f``).  Up to
   ``align_max_hubs`` = 400 grid points (seeded) serve as the hub ``a``; one dense hub-to-grid distance
   matrix gives the two distance shells ``B_a`` (``|b - a|`` within tol of the first hub edge)
   and ``C_a`` (the second).  A lossless angle prefilter drops shell points that cannot reach the
   ``gamma`` of their vertex: ``n_f`` is perpendicular to every edge, so for an edge direction
   ``u`` the angle between a vertex normal ``n`` and ``n_f`` lies in ``[m, pi - m]`` with
   ``m = |pi/2 - angle(n, u)|``; a vertex is kept only if ``m <= min(gamma, pi - gamma) + tol``,
   for the hub and for the shell point.
3. *Third edge and angles*: the pairs ``B_a x C_a`` are tested with the full match test above.
   The tests are capped: when ``sum |B_a| |C_a|`` exceeds ``align_max_tests`` = 100 000, each shell is
   thinned by the same seeded Bernoulli fraction, so every hub keeps its share.  Each ordered
   assignment (a -> hub, b -> 2nd, c -> 3rd vertex) is produced at most once, so the matches need
   no deduplication; a near-symmetric triangle matched in two orders gives two different
   transforms, as in paper mode.
4. *Enough candidates*: from the measured match rate ``q`` the search estimates how many
   matches ``E`` paper mode finds on the same points (a uniform ordered triple of grid points
   matches with probability ``p = q x sum_all |B_a||C_a| / N^3``; paper mode tests
   ``6 x n_features`` such triples; the estimate is within ~10 % on the built-in objects).
   The matches are shuffled (seeded) and pruned in rounds: first ``max(align_max_candidates,
   1.25 E)``, then more until the valid count ``V`` is safely above paper mode's expected valid
   count ``mu = E (V + 0.5) / n`` (n candidates pruned so far, Jeffreys-smoothed rate):
   ``V >= mu + MARGIN_SIGMAS sqrt(mu + V)`` (3 standard deviations of the difference of two
   Poisson counts), or until ``align_max_paper_factor x E`` = 8 E candidates (the bound that keeps the
   chance of finding none where paper mode finds one below ~5 % even when valid alignments are
   rare).  Each round jumps to the candidate count the rate seen so far says is needed.  When the
   pool runs out the search thins less (a superset of matches; the new ones are appended): up to
   ``align_max_tests_growth`` = 20 times the test budget for the guarantee, twice for the
   ``align_max_candidates`` floor.  Measured (``benchmarks/bench_align.py``: the best 5 poses by
   E^w on 4 built-in and 3 YCB objects, 35 poses): fast mode was never below paper mode on any
   pose and found 5.1 times its valid alignments in total (1853 vs 360), in 1.5 times its time
   (0.12 vs 0.08 s per pose: 3.5 times less per valid alignment).

Every random choice of the search (the grid's order, the hubs, each shell entry's thinning number,
the order in which matches are pruned) is *keyed by item* (:mod:`graspmatch.align.keyed`): a
number per point, pair or triangle, a hash of the seed and its indices.  A point that moves across
a voxel boundary or a pair that enters the float32 distance band by the last bit (other CPUs, BLAS
builds, a 1e-7 m change of the mesh) then changes its own membership only; with positional draws
it shifted every later item onto another number and changed the counts as much as a new seed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from graspmatch.align.descriptors import FloatArray, IntArray, PoseTriangle, _matches, triangle_descriptors
from graspmatch.align.index import PointIndex
from graspmatch.align.keyed import keyed_order, keyed_uniform
from graspmatch.align.pruning import _Kept, _Pruner
from graspmatch.params import Params

# The search budgets named above (align_*) are fields of graspmatch.params.Params.
_FAST_CHUNK = 250_000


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


class _TriangleSearch:
    """The fast-mode search of one pose triangle on one point index (steps 1-3 of the module
    docstring), able to thin less and return more matches on demand.

    Every shell entry gets one uniform number u at construction; a pass at fraction f keeps the
    entries with u < f, so a pass at a larger f returns a superset of the matches.
    """

    def __init__(
        self, index: PointIndex, tri: PoseTriangle, params: Params, n_features: int, max_tests: int, max_hubs: int
    ) -> None:
        self.tri, self.params, self.n_features = tri, params, n_features
        self.max_tests = max_tests
        self.f = 0.0
        self.matches = np.zeros((0, 3), dtype=np.int64)
        self.n_tested = 0
        self.total = 0.0
        X, N = index.points.points, index.points.normals
        G = self.G = index.grid
        ng = self.ng = len(G)
        # hubs: the grid points with the smallest keyed numbers (a uniform subset that a point
        # entering or leaving the grid changes by that point only), with their sorted squared
        # distances to the grid, shared by the query's poses (PointIndex.hub_rows)
        hubs, D2s, order = index.hub_rows(params.seed, max_hubs)
        self.hubs = hubs
        if ng < 3:
            return
        tol_e, tol_g = params.triangle_edge_tol_m, params.triangle_angle_tol_rad
        self.XG = X[G]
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

        # the two distance bands: (r - tol)^2 - 1e-6 <= D2 <= (r + tol)^2 + 1e-6, by a binary
        # search in each hub's sorted row; entries hub-major (the order within a hub, by distance,
        # only orders the matches, which are shuffled by key before use)
        self.bands = []
        n_band = []
        nh = len(hubs)
        for r, v in ((r_ab, 1), (r_ac, 2)):
            lo_v = np.float32((r - tol_e) ** 2 - 1e-6)
            hi_v = np.float32((r + tol_e) ** 2 + 1e-6)
            lo = np.array([np.searchsorted(D2s[h], lo_v, side="left") for h in range(nh)], dtype=np.int64)
            hi_ = np.array([np.searchsorted(D2s[h], hi_v, side="right") for h in range(nh)], dtype=np.int64)
            cnt = hi_ - lo
            hi = np.repeat(np.arange(nh, dtype=np.int64), cnt)  # row in hubs
            start = np.repeat(lo + np.arange(nh, dtype=np.int64) * ng - (np.cumsum(cnt) - cnt), cnt)
            oi = order.ravel()[start + np.arange(len(hi), dtype=np.int64)].astype(np.int64)  # grid point
            # each (hub, point) pair's thinning number depends on the two points only
            u = keyed_uniform(params.seed, 2 * v, G[hubs[hi]], G[oi]).astype(np.float32)
            self.bands.append((r, float(self.sin_slack[v]), hi, oi, u))
            n_band.append(np.bincount(hi, minlength=nh))
        band_total = float(np.dot(n_band[0], n_band[1]))
        if band_total == 0:
            return
        # a first look at f_look (4x the band-based fraction) estimates the shell sizes after
        # the exact tests: E[tests at f] = f^2 x total, total being the tests without thinning
        self.f_look = min(1.0, 4.0 * math.sqrt(max_tests / band_total))
        self.look = self._shells(self.f_look)
        self.total = (
            float(np.dot(np.bincount(self.look[0][0], minlength=ng), np.bincount(self.look[1][0], minlength=ng)))
            / self.f_look**2
        )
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
            self.matches, self.n_tested = _shell_pairs(*args, bh[kb], bp[kb], ch[kc], cp[kc], self.ng)
        self.f = f
        return self.matches

    def first(self) -> IntArray:
        """The first pass, thinned to about ``max_tests`` tests; while it found almost nothing
        but paper mode could still find a match (by the upper estimate with ``len + 3``
        matches), the thinning halves (within ``align_max_tests_growth x max_tests``)."""
        if self.total == 0:
            return self.matches
        self.run(math.sqrt(self.max_tests / self.total))
        f_max = min(1.0, math.sqrt(self.params.align_max_tests_growth * self.max_tests / self.total))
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


def match_fast(
    index: PointIndex,
    tri: PoseTriangle,
    params: Params,
    *,
    n_features: int,
    min_matches: int | None = None,
    max_tests: int | None = None,
    max_hubs: int | None = None,
) -> FastSearch:
    """Indexed search for matching triangles (module docstring, fast mode steps 1-3).

    A first pass of about ``max_tests`` tests; a second pass thins less when it gave fewer than
    ``max(min_matches, 2 x paper_expected)`` matches (within ``align_max_tests_growth x max_tests``).

    Args:
        index: the query's points and their vertex grid (:func:`index_points`).
        tri: the pose's alignment triangle.
        params: thresholds and seed.
        n_features: the number of test triangles paper mode would use.
        min_matches: matches wanted at least (when that many exist; default
            ``params.align_max_candidates``).
        max_tests: budget of triangle tests of the first pass (default ``params.align_max_tests``).
        max_hubs: largest number of hub points, a seeded subsample of the grid (default
            ``params.align_max_hubs``).
    """
    min_matches = params.align_max_candidates if min_matches is None else min_matches
    max_tests = params.align_max_tests if max_tests is None else max_tests
    max_hubs = params.align_max_hubs if max_hubs is None else max_hubs
    s = _TriangleSearch(index, tri, params, n_features, max_tests, max_hubs)
    s.first()
    s.ensure(max(float(min_matches), 2.0 * s.paper_expected), params.align_max_tests_growth * max_tests)
    return FastSearch(s.matches, s.n_tested, s.ng, len(s.hubs), s.f, s.paper_expected)


def _shell_pairs(
    XG: FloatArray,
    NG: FloatArray,
    G: IntArray,
    tri: PoseTriangle,
    params: Params,
    o: IntArray,
    r_bc: float,
    b_hub: IntArray,
    b_pt: IntArray,
    c_hub: IntArray,
    c_pt: IntArray,
    ng: int,
) -> tuple[IntArray, int]:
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


def _shuffled(a: IntArray, seed: list[int]) -> IntArray:
    """Matches (k, 3) in a random order keyed by each triangle's point indices (module
    :mod:`graspmatch.align.keyed`): the first n of them are the same whatever other matches
    the pool holds."""
    stream = 1 if len(seed) < 3 else 100 + seed[2]
    return a[keyed_order(seed[0], stream, a[:, 0], a[:, 1], a[:, 2])]


def _fast_rounds(
    search: _TriangleSearch, pool: IntArray, prune: _Pruner, max_candidates: int, max_tests: int, seed: list[int]
) -> tuple[_Kept, int]:
    """Fast mode step 4: prune candidates from the (shuffled) match pool in rounds, until the
    valid count is safely above paper mode's expected one; returns the kept and the number of
    candidates pruned."""
    E = search.paper_expected
    p = search.params
    guard = p.align_first_round_factor * E  # candidates the guarantee asks for (grows by rounds)
    parts: list[_Kept] = []
    used = 0
    grow = 0
    while True:
        want = math.ceil(max(float(max_candidates), guard))
        if want > len(pool):  # more matches: a less thinned pass (a superset), new ones appended
            # the guarantee may grow the search to MAX_TESTS_GROWTH x the budget, the floor
            # max_candidates only to twice the budget
            search.ensure(guard, p.align_max_tests_growth * max_tests)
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
        cap = p.align_max_paper_factor * E
        mu = E * (V + 0.5) / used  # paper mode's expected valid count (Jeffreys-smoothed rate)
        z = p.align_margin_sigmas
        if V >= mu + z * math.sqrt(mu + V) or used >= cap:
            break
        # the valid count V' that would suffice: V' - mu = z sqrt(mu + V'), and the candidates
        # it takes at the rate seen so far (10 % more; at least 25 % more than so far)
        y = 0.5 * (z * z + math.sqrt(z**4 + 8.0 * z * z * mu))
        guard = min(cap, max(1.1 * (mu + y) * used / (V + 0.5), 1.25 * used))
    if not parts:
        zeros = np.zeros
        return (zeros((0, 4, 4)), zeros((0, 3), dtype=np.int64), 0), 0
    kept: _Kept = (
        np.concatenate([k[0] for k in parts]),
        np.concatenate([k[1] for k in parts]),
        sum(k[2] for k in parts),
    )
    return kept, used
