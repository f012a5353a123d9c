"""A narrow-band signed-distance grid of an object: sound lower bounds of its signed distance in
a few array operations, for the animation's penetration and clearance checks.

Grid
----
A regular grid of spacing ``h`` (:data:`GRID_SPACING_M`; coarser where the bounding box would
need more than :data:`MAX_GRID_NODES` nodes) over the object's bounding box, padded by the band
and two cells.  Every node within :attr:`DistanceGrid.band` of the surface holds the
object's exact signed distance (:meth:`graspmatch.objects.GraspObject.signed_distance`); those
nodes are found from the triangles themselves (a node that close lies in some triangle's bounding
box grown by the band and within the band of its plane), so only the narrow band is ever queried.
Every other node holds a *lower bound*: ``+band`` outside; inside, the value of the nearest node
off that region less the distance to it (the signed distance is 1-Lipschitz).  The nodes off the band fall
into connected regions that the band separates (it is more than a cell thick); a region touching
the grid's border is outside, any other takes the sign of exact queries at its nodes.

Bounds
------
The trilinear interpolation ``I(p)`` of a 1-Lipschitz field whose node values are lower bounds is
within ``h sqrt(3) / 2`` (:attr:`DistanceGrid.eps`) of the field, from below: the weights are a
convex combination and the weighted mean distance from ``p`` to the cell's corners is at most
``sqrt(sum w_i |p - c_i|^2) = h sqrt(sum_k t_k (1 - t_k)) <= h sqrt(3) / 2``.  So
``I(p) - eps <= d(p)`` everywhere in the grid (:meth:`DistanceGrid.lower_bound`; the pruning and
refinement bounds of :meth:`DistanceGrid.bounds` subtract the point's own
``h sqrt(sum_k t_k (1 - t_k))``), and outside the grid ``d(p) >= pad``.
:meth:`DistanceGrid.exact_minimum` turns the bounds into the *exact* smallest signed distance of a
point set, querying the object only at the points whose bound could undercut the smallest value
found (branch and bound).

Far from the object the grid says nothing useful; :meth:`DistanceGrid.far_lower_bound` bounds the
distance from below by the object's k-DOP (:data:`N_KDOP_DIRECTIONS` support planes): the object
lies inside every support half-space, so the largest plane distance is a lower bound of the
signed distance everywhere, tight for a convex object.

The bounds assume a closed mesh (a continuous signed distance); on an open mesh the sign comes
from the winding number, which jumps across holes, and the bounds may miss a point near a hole
(:attr:`DistanceGrid.exact` is then False).

Building the grid of a 16,000-triangle scan takes a fraction of a second (README); it is built
once per object (:func:`distance_grid`).
"""

from __future__ import annotations

import weakref
from typing import Any

import numpy as np

from graspmatch.hand.model import FloatArray

#: Grid spacing [m] (ours): eps = h sqrt(3) / 2 = 1.7 mm, about 30,000 exact queries for a
#: 20 cm bottle.
GRID_SPACING_M = 2.0e-3
#: The exactly queried band reaches this far beyond eps [m] (ours): a point more than the band
#: from the surface gets a lower bound of at least this much, so it is cleared without a query.
BAND_MARGIN_M = 0.25e-3
#: Most nodes of a grid (ours): a larger bounding box gets a coarser spacing, so that the grid's
#: arrays stay within a few hundred MB (16M nodes: 2 mm over 50 x 50 x 64 cm; a 1 m rod lying
#: diagonally in its file, 72 x 72 x 50 cm, gets 2.6 mm).
MAX_GRID_NODES = 16_000_000
#: Triangles with a longer edge are cut into pieces no longer than this many grid spacings before
#: their band nodes are enumerated (ours): a long thin triangle lying diagonally (a CAD cylinder's
#: side) has a bounding box of millions of nodes, nearly all far from it.
BAND_PIECE_SPACINGS = 8.0
#: Support directions of the far-field k-DOP bound, and of its coarse form (ours).
N_KDOP_DIRECTIONS = 128
N_KDOP_DIRECTIONS_COARSE = 32


def _fibonacci_sphere(n: int) -> FloatArray:
    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    r = np.sqrt(1.0 - z * z)
    phi = np.pi * (3.0 - np.sqrt(5.0)) * i
    return np.column_stack([r * np.cos(phi), r * np.sin(phi), z])


class DistanceGrid:
    """Narrow-band signed-distance grid of one object (see the module docstring).

    Attributes:
        h: grid spacing [m].
        eps: the largest error of the trilinear interpolation, ``h sqrt(3) / 2`` [m].
        band: nodes closer than this to the surface hold the exact signed distance [m].
        lo: (3,) the grid's first node [m, object frame].
        shape: (3,) nodes per axis.
        values: the node values (``shape``), exact in the band, lower bounds elsewhere [m].
        exact_queries: how many nodes were queried exactly when building.
        exact: the mesh is closed, so the bounds hold everywhere.
    """

    def __init__(self, obj: Any, spacing: float = GRID_SPACING_M) -> None:
        from scipy import ndimage

        self.obj = obj
        mesh = obj.mesh
        lo_b, hi_b = np.asarray(mesh.bounds[0], dtype=float), np.asarray(mesh.bounds[1], dtype=float)
        #: the spacing asked for (``h`` is coarser when the box would need more than MAX_GRID_NODES)
        self.spacing = float(spacing)
        h = self.spacing
        while True:
            self.h = h
            self.eps = h * np.sqrt(3.0) / 2.0
            self.band = self.eps + BAND_MARGIN_M
            self.pad = self.band + 2.0 * h
            self.lo = lo_b - self.pad
            self.shape = (np.ceil((hi_b + self.pad - self.lo) / h).astype(np.int64) + 1).astype(np.int64)
            n = float(np.prod(self.shape.astype(float)))
            if n <= MAX_GRID_NODES:
                break
            h *= max(1.01, (n / MAX_GRID_NODES) ** (1.0 / 3.0))
        self.hi = self.lo + h * (self.shape - 1)
        self.exact = bool(getattr(obj, "watertight", False))
        n_nodes = int(np.prod(self.shape))
        near = self._band_candidates(
            np.asarray(mesh.triangles, dtype=float), np.asarray(mesh.face_normals, dtype=float)
        )
        G = self.lo + h * np.column_stack(np.unravel_index(near, tuple(self.shape)))
        d = obj.signed_distance(G).distance
        self.exact_queries = len(near)
        values = np.full(n_nodes, self.band)
        values[near] = d
        far = np.ones(n_nodes, dtype=bool)
        far[near] = False
        far3 = far.reshape(tuple(self.shape))
        labels, n_regions = ndimage.label(far3)
        faces = (labels[0], labels[-1], labels[:, 0], labels[:, -1], labels[:, :, 0], labels[:, :, -1])
        border = set(np.unique(np.concatenate([f.ravel() for f in faces])).tolist())
        inside = np.zeros(n_nodes, dtype=bool)
        flat_labels = labels.ravel()
        # each region's nodes in increasing order, from one sort (not a scan of the grid per region)
        by_region = np.argsort(flat_labels, kind="stable")
        region_start = np.searchsorted(flat_labels[by_region], np.arange(n_regions + 2))
        rng = np.random.default_rng(0)
        for r in range(1, n_regions + 1):
            if r in border:
                continue
            members = by_region[region_start[r] : region_start[r + 1]]
            probe = members if len(members) <= 16 else rng.choice(members, 16, replace=False)
            P = self.lo + h * np.column_stack(np.unravel_index(probe, tuple(self.shape)))
            s = obj.signed_distance(P).distance
            if (s < 0).all() and self.exact:
                inside[members] = True
            elif (s > 0).all() and self.exact:
                continue
            else:  # an open mesh (or a mixed region): query every node of the region
                P = self.lo + h * np.column_stack(np.unravel_index(members, tuple(self.shape)))
                dm = obj.signed_distance(P).distance
                self.exact_queries += len(members)
                values[members] = dm
                far[members] = False
        if inside.any():
            # inside and off the band: the nearest other node's value less the distance to it (the
            # signed distance is 1-Lipschitz)
            dist, idx = ndimage.distance_transform_edt(inside.reshape(tuple(self.shape)), return_indices=True)
            nearest = np.ravel_multi_index(tuple(i.ravel() for i in idx), tuple(self.shape))
            values[inside] = values[nearest[inside]] - h * dist.ravel()[inside]
        self.values = values.reshape(tuple(self.shape))
        self._flat = values
        #: nodes holding the exact signed distance (the band, and regions queried node by node)
        self._exact_flat = ~far
        self._strides = np.array([self.shape[1] * self.shape[2], self.shape[2], 1], dtype=np.int64)
        # far field: the object's k-DOP
        V = np.asarray(mesh.vertices, dtype=float)
        self._kdop = []
        for n_dir in (N_KDOP_DIRECTIONS, N_KDOP_DIRECTIONS_COARSE):
            N = _fibonacci_sphere(n_dir)
            self._kdop.append((N.T.copy(), (V @ N.T).max(axis=0)))

    def _band_candidates(self, tri: FloatArray, normals: FloatArray) -> np.ndarray:
        """Flat indices (sorted) of the nodes within ``band`` of some triangle's plane and of the
        box, grown by ``band``, of one of its pieces (:func:`_pieces`, edges of at most
        :data:`BAND_PIECE_SPACINGS` spacings): a superset of the nodes within ``band`` of the
        surface."""
        h, b = self.h, self.band
        tri, normals = _pieces(tri, normals, BAND_PIECE_SPACINGS * h)
        i0 = np.clip(np.ceil((tri.min(axis=1) - b - self.lo) / h).astype(np.int64), 0, self.shape - 1)
        i1 = np.clip(np.floor((tri.max(axis=1) + b - self.lo) / h).astype(np.int64), 0, self.shape - 1)
        n = np.maximum(i1 - i0 + 1, 0)
        counts = n.prod(axis=1)
        # plane distance of node (i0 + k): c_t + h (k . normal_t), c_t for the box's first node
        c = np.einsum("ij,ij->i", self.lo + h * i0 - tri[:, 0], normals)
        mask = np.zeros(int(np.prod(self.shape)), dtype=bool)
        s0, s1 = int(self.shape[1] * self.shape[2]), int(self.shape[2])
        starts = np.concatenate([[0], np.cumsum(counts)])
        chunk = 2_000_000  # pairs per pass, to bound memory
        t_lo = 0
        while t_lo < len(tri):
            t_hi = int(np.searchsorted(starts, starts[t_lo] + chunk, side="right")) - 1
            t_hi = min(max(t_hi, t_lo + 1), len(tri))
            cnt = counts[t_lo:t_hi]
            t = np.repeat(np.arange(t_lo, t_hi), cnt)
            k = np.arange(int(cnt.sum())) - np.repeat(starts[t_lo:t_hi] - starts[t_lo], cnt)
            nyz = n[t, 1] * n[t, 2]
            kx, rem = np.divmod(k, nyz)
            ky, kz = np.divmod(rem, n[t, 2])
            nt = normals[t]
            plane = np.abs(c[t] + h * (kx * nt[:, 0] + ky * nt[:, 1] + kz * nt[:, 2]))
            keep = plane <= b
            tk = t[keep]
            mask[(kx[keep] + i0[tk, 0]) * s0 + (ky[keep] + i0[tk, 1]) * s1 + (kz[keep] + i0[tk, 2])] = True
            t_lo = t_hi
        return np.flatnonzero(mask)

    def interpolate(self, P: FloatArray) -> tuple[FloatArray, np.ndarray]:
        """Trilinear interpolation of the node values at points (n, 3), and whether each point
        lies in the grid (points outside get ``pad``)."""
        P = np.asarray(P, dtype=float).reshape(-1, 3)
        inside, base, t = self._cells(P)
        out = np.full(len(P), self.pad)
        if len(base):
            out[inside] = self._trilinear(self._flat, base, t)
        return out, inside

    def _cells(self, P: FloatArray) -> tuple[np.ndarray, np.ndarray, FloatArray]:
        """For points (n, 3): whether each lies in the grid (n,), and for those, the flat index
        of their cell's first node (k,) and their coordinates in the cell (k, 3)."""
        u = (P - self.lo) * (1.0 / self.h)
        inside = np.all((u >= 0.0) & (u <= self.shape - 1), axis=1)
        ui = u[inside]
        i = np.minimum(ui.astype(np.int64), self.shape - 2)
        return inside, i @ self._strides, ui - i

    def estimate(self, P: FloatArray) -> FloatArray:
        """The interpolated signed distance at points (n, 3) [m] (``pad`` outside the grid):
        within ``eps`` of the truth where the cell's eight nodes lie in the band."""
        return self.interpolate(P)[0]

    def lower_bound(self, P: FloatArray) -> FloatArray:
        """A lower bound of the signed distance at points (n, 3) [m]: the grid's in the grid,
        else the distance to the grid's box plus ``pad``."""
        P = np.asarray(P, dtype=float).reshape(-1, 3)
        I, inside = self.interpolate(P)
        out = I - self.eps
        if not inside.all():
            Q = P[~inside]
            box = np.linalg.norm(np.maximum(np.maximum(self.lo - Q, Q - self.hi), 0.0), axis=1)
            out[~inside] = box + self.pad
        return out

    def _bound_nodes(self) -> tuple[FloatArray, FloatArray]:
        """Node values (flat) of sound lower and upper bounds for :meth:`bounds`, built on first
        use: exact in the band; off it, the unsigned distance is at least the distance to the
        nearest band node less ``eps`` (every surface point has a band node within ``eps``: the
        nearest corner of its cell), so an outside node holds at least that (lower) and an inside
        one at most minus that (upper); the other side is unbounded."""
        if getattr(self, "_bnodes", None) is None:
            from scipy import ndimage

            ex = self._exact_flat.reshape(tuple(self.shape))
            far = self.h * ndimage.distance_transform_edt(~ex).ravel() - self.eps
            off = ~self._exact_flat
            inside = off & (self._flat < 0.0)
            outside = off & ~inside
            lo, hi = self._flat.copy(), self._flat.copy()
            lo[outside] = np.maximum(lo[outside], far[outside])
            hi[outside] = np.inf
            hi[inside] = -np.maximum(self.band, far[inside])
            self._bnodes = (lo, hi)
        return self._bnodes

    def bounds(self, P: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Lower and upper bounds (n,), (n,) of the signed distance at points (n, 3) [m].

        The trilinear interpolation of :meth:`_bound_nodes` less / plus its error bound at the
        point, ``h sqrt(sum_k t_k (1 - t_k))`` (at most ``eps``; the lower bound's convexity
        argument, from either side); +inf above where a cell has an outside
        node off the band, and where the lower bound exceeds ``eps`` (the point is outside: an
        upper bound serves only to tell the sign near the surface).  Outside the grid: the
        distance to its box plus ``pad`` from below, +inf above.  Sound only on a closed mesh
        (:attr:`exact`).
        """
        P = np.asarray(P, dtype=float).reshape(-1, 3)
        lo_n, hi_n = self._bound_nodes()
        inside, base, t = self._cells(P)
        lower = np.empty(len(P))
        upper = np.full(len(P), np.inf)
        if not inside.all():
            Q = P[~inside]
            box = np.linalg.norm(np.maximum(np.maximum(self.lo - Q, Q - self.hi), 0.0), axis=1)
            lower[~inside] = box + self.pad
        if len(base):
            rows = np.flatnonzero(inside)
            # the interpolation's error at p: at most h sqrt(sum_k t_k (1 - t_k)) (module
            # docstring), eps at a cell's centre and less elsewhere
            err = self.h * np.sqrt(np.einsum("ij,ij->i", t, 1.0 - t))
            low = self._trilinear(lo_n, base, t) - err
            lower[rows] = low
            near = np.flatnonzero(low <= self.eps)
            if len(near):
                b, tn = base[near], t[near]
                H = [hi_n[b + o] for o in self._corner_offsets]
                fin = np.flatnonzero(np.isfinite(np.stack(H, axis=1)).all(axis=1))
                upper[rows[near[fin]]] = self._lerp8([h[fin] for h in H], tn[fin]) + err[near[fin]]
        return lower, upper

    @property
    def _corner_offsets(self) -> tuple[int, ...]:
        """Flat offsets of a cell's eight corners from its first, in the order (x, y, z) bits."""
        sx, sy, sz = (int(v) for v in self._strides)
        return (0, sz, sy, sy + sz, sx, sx + sz, sx + sy, sx + sy + sz)

    def _trilinear(self, values: FloatArray, base: np.ndarray, t: FloatArray) -> FloatArray:
        """Trilinear interpolation of flat node ``values`` in the cells starting at ``base``
        (n,), at the cell coordinates ``t`` (n, 3)."""
        return self._lerp8([values[base + o] for o in self._corner_offsets], t)

    @staticmethod
    def _lerp8(v: list[FloatArray], t: FloatArray) -> FloatArray:
        """Trilinear interpolation of eight corner value arrays (n,) each (the order of
        :attr:`_corner_offsets`) at cell coordinates ``t`` (n, 3): along z, then y, then x."""
        tx, ty, tz = t[:, 0], t[:, 1], t[:, 2]
        c00 = v[0] * (1 - tz) + v[1] * tz
        c01 = v[2] * (1 - tz) + v[3] * tz
        c10 = v[4] * (1 - tz) + v[5] * tz
        c11 = v[6] * (1 - tz) + v[7] * tz
        return (c00 * (1 - ty) + c01 * ty) * (1 - tx) + (c10 * (1 - ty) + c11 * ty) * tx

    def far_lower_bound(self, P: FloatArray, coarse: bool = False) -> FloatArray:
        """A lower bound of the signed distance at points (n, 3) from the object's k-DOP [m]:
        the largest distance past one of its support planes (``coarse``: fewer planes, faster,
        looser)."""
        P = np.asarray(P, dtype=float).reshape(-1, 3)
        N, d = self._kdop[1 if coarse else 0]
        return (P @ N - d).max(axis=1)

    def exact_minimum(
        self,
        P: FloatArray,
        lower: FloatArray,
        sets: np.ndarray,
        n_sets: int,
        below: float = 0.0,
        chunk: int = 32,
        ids: np.ndarray | None = None,
    ) -> FloatArray:
        """Exact ``min(below, smallest signed distance)`` of each of ``n_sets`` point sets.

        Args:
            P: (n, 3) points [m, object frame].
            lower: (n,) lower bounds of their signed distances (e.g. :meth:`lower_bound`).
            sets: (n,) the set of each point, in 0 .. n_sets - 1.
            below: the result is clipped to at most this (0: only penetrations are resolved).
            chunk: points queried per set and round, in increasing order of their bound.
            ids: (n,) optional: points with the same id are the same point (queried once).

        Returns:
            (n_sets,) per set ``min(below, min_i d(P_i))``; the object is queried only at points
            whose bound lies below the smallest value found so far in their set.
        """
        best = np.full(n_sets, float(below))
        cand = np.flatnonzero(lower < below)
        self.last_queries = 0
        if len(cand) == 0:
            return best
        # candidates grouped by set, each set in increasing order of the bound
        cand = cand[np.lexsort((lower[cand], sets[cand]))]
        cs = sets[cand]
        starts = np.searchsorted(cs, np.arange(n_sets))
        ends = np.searchsorted(cs, np.arange(n_sets), side="right")
        pos = starts.copy()
        # distances found so far, by id (NaN: not queried yet)
        known_d = np.full(int(ids.max()) + 1 if ids is not None and len(ids) else 0, np.nan)
        while True:
            # the next `chunk` candidates of every set that has any left, those whose bound lies
            # below the set's smallest value so far; a set whose window holds one that does not is
            # done (its later candidates have larger bounds)
            active = np.flatnonzero(pos < ends)
            cnt = np.minimum(chunk, ends[active] - pos[active])
            which = np.repeat(np.arange(len(active)), cnt)
            t = cand[np.repeat(pos[active], cnt) + np.arange(int(cnt.sum())) - np.repeat(np.cumsum(cnt) - cnt, cnt)]
            ok = lower[t] < best[active[which]]
            n_ok = np.bincount(which[ok], minlength=len(active))
            pos[active] = np.where(n_ok < cnt, ends[active], pos[active] + chunk)
            idx = t[ok]
            if len(idx) == 0:
                return best
            if ids is None:
                d = self.obj.signed_distance(P[idx]).distance
                self.last_queries += len(d)
            else:
                key = ids[idx]
                fresh = np.isnan(known_d[key])
                new, first = np.unique(key[fresh], return_index=True)
                if len(new):
                    dn = self.obj.signed_distance(P[idx[fresh][first]]).distance
                    self.last_queries += len(dn)
                    known_d[new] = dn
                d = known_d[key]
            np.minimum.at(best, sets[idx], d)


def _pieces(tri: FloatArray, normals: FloatArray, longest: float) -> tuple[FloatArray, FloatArray]:
    """Triangles (n, 3, 3) cut at the middle of their longest edge until no edge is longer than
    ``longest``, each piece with its triangle's normal (the same surface and planes; the triangles
    short enough already first, in their order)."""
    done_t, done_n = [], []
    while len(tri):
        L = np.linalg.norm(tri[:, [1, 2, 0]] - tri, axis=2)  # edge k: vertex k to vertex k + 1
        k = L.argmax(axis=1)
        cut = L[np.arange(len(tri)), k] > longest
        done_t.append(tri[~cut])
        done_n.append(normals[~cut])
        t, k = tri[cut], k[cut]
        i = np.arange(len(t))
        a, b, c = t[i, k], t[i, (k + 1) % 3], t[i, (k + 2) % 3]
        m = 0.5 * (a + b)
        tri = np.concatenate([np.stack([a, m, c], axis=1), np.stack([m, b, c], axis=1)])
        normals = np.concatenate([normals[cut], normals[cut]])
    return np.concatenate(done_t), np.concatenate(done_n)


_GRIDS: weakref.WeakKeyDictionary[Any, DistanceGrid] = weakref.WeakKeyDictionary()


def grid_arrays(obj: Any, spacing: float = GRID_SPACING_M) -> dict[str, Any]:
    """The object's grid built anew, with its bound nodes, as a picklable state (no object: its
    distance tree cannot be pickled), for :func:`install_grid` in another process."""
    g = DistanceGrid(obj, spacing)
    g._bound_nodes()
    return {k: v for k, v in g.__dict__.items() if k not in ("obj", "values")}


def install_grid(obj: Any, state: dict[str, Any]) -> DistanceGrid:
    """The grid of :func:`grid_arrays` (built elsewhere for this object), kept as the object's
    grid (:func:`distance_grid` returns it from now on)."""
    g = DistanceGrid.__new__(DistanceGrid)
    g.__dict__.update(state)
    g.obj = obj
    g.values = g._flat.reshape(tuple(g.shape))
    _GRIDS[obj] = g
    return g


def cached_distance_grid(obj: Any, spacing: float = GRID_SPACING_M) -> DistanceGrid | None:
    """The object's grid if it is built already, else None."""
    g = _GRIDS.get(obj)
    return g if g is not None and g.spacing == spacing else None


def distance_grid(obj: Any, spacing: float = GRID_SPACING_M) -> DistanceGrid:
    """The object's grid, built on first use and kept while the object lives."""
    g = _GRIDS.get(obj)
    if g is None or g.spacing != spacing:
        g = DistanceGrid(obj, spacing)
        _GRIDS[obj] = g
    return g
