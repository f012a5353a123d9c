"""Search structures built once per query and shared by every pose: the fast-mode vertex grid, the
KD-tree over the whole surface (contact check) and the voxel field of distance lower bounds.

See :mod:`graspmatch.align.fast_search` (step 1, the grid) and :mod:`graspmatch.align.pruning`
(the contact check that uses the tree and :class:`DistanceBound`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from graspmatch.align.descriptors import FloatArray, IntArray
from graspmatch.align.keyed import keyed_order
from graspmatch.errors import OptionError
from graspmatch.params import Params
from graspmatch.sampling import OrientedPoints

# The grid budgets are Params.align_max_grid_points and Params.align_grid_fraction.


def _grid_subsample(
    X: FloatArray,
    h: float,
    max_points: int,
    seed: int = 0,
) -> IntArray:
    """Sorted indices of one point per voxel of side h (coarsened until at most ``max_points``)."""
    # a random order keyed by point index (graspmatch.align.keyed), not drawn by position
    order = keyed_order(seed, 3, np.arange(len(X)))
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
    _hub_rows: dict[tuple[int, int], tuple[IntArray, NDArray[np.float32], NDArray[np.int32]]] = field(
        default_factory=dict, repr=False
    )

    def hub_rows(self, seed: int, max_hubs: int) -> tuple[IntArray, NDArray[np.float32], NDArray[np.int32]]:
        """The fast search's hubs and each hub's squared distances to every grid point, sorted
        (built once per query and shared by its poses; :mod:`graspmatch.align.fast_search`).

        Returns ``hubs`` (h,) rows into ``grid``: the grid points with the smallest keyed numbers;
        ``D2`` (h, ng) float32, each row sorted; ``order`` (h, ng) the grid point of each entry.
        The squared distances are float32 on centred coordinates (the bands that read them are
        1e-6 m^2 wider than the shells, whose exact tests run in float64).
        """
        key = (int(seed), int(max_hubs))
        if key not in self._hub_rows:
            from graspmatch.align.keyed import keyed_order

            G = self.grid
            ng = len(G)
            hubs = np.sort(keyed_order(seed, 4, G)[: min(ng, max_hubs)])
            if ng < 3:  # no triangle: nothing to search
                empty = np.zeros((len(hubs), ng))
                self._hub_rows[key] = (hubs, empty.astype(np.float32), empty.astype(np.int32))
                return self._hub_rows[key]
            XG = self.points.points[G]
            Xc = (XG - XG.mean(axis=0)).astype(np.float32)
            sq = np.einsum("ij,ij->i", Xc, Xc)
            D2 = np.matmul(Xc[hubs], np.ascontiguousarray(-2.0 * Xc.T))
            D2 += sq[hubs, None]
            D2 += sq[None, :]
            order = _sorted_rows(D2)
            self._hub_rows[key] = (hubs, np.take_along_axis(D2, order, axis=1), order)
        return self._hub_rows[key]


def _sorted_rows(D: NDArray[np.float32]) -> NDArray[np.int32]:
    """Each row's argsort of a float32 matrix (h, n < 2^32), equal values in column order (-0.0
    before +0.0).

    ``np.argsort``'s default sort breaks ties by the SIMD kernel the CPU has (measured on 400 x
    8000 hub distances: three orders with AVX-512, with AVX2 and on the x86-64-v2 baseline), and
    its stable sort is 3.5x slower here.  Each entry's float bits, made monotonic (IEEE 754:
    flip the sign bit of positives, every bit of negatives), above its column index give one
    uint64 key per entry: sorting the keys is sorting by (value, column), on any CPU, and a
    fifth faster than the default argsort (0.069 s against 0.087 s)."""
    bits = np.ascontiguousarray(D, dtype=np.float32).view(np.uint32)
    mono = np.where(bits >> np.uint32(31), ~bits, bits | np.uint32(0x80000000))
    keys = (mono.astype(np.uint64) << np.uint64(32)) | np.arange(D.shape[1], dtype=np.uint64)
    keys.sort(axis=1)
    return (keys & np.uint64(0xFFFFFFFF)).astype(np.int32)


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
    def build(X: FloatArray, h: float = 2.5e-3, margin: float = 0.03, max_voxels: int = 4_000_000) -> DistanceBound:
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


def index_points(
    points: OrientedPoints,
    params: Params | None = None,
    *,
    surface: OrientedPoints | None = None,
    grid_m: float | None = None,
    max_grid_points: int | None = None,
) -> PointIndex:
    """Build the :class:`PointIndex` of a query's oriented points (pass it to every
    :func:`align_pose` call on those points to build it once).

    Args:
        points: the query's oriented points (the triangles' vertices; possibly a region).
        params: ``seed`` and ``triangle_edge_tol_m`` (the default grid voxel side).
        surface: the whole object's oriented points for the contact check (the paper tests each
            contact against "the object's oriented point representation"); default ``points``.
        grid_m: voxel side of the fast-mode grid [m].
        max_grid_points: the grid is coarsened until at most this many points remain (default
            ``params.align_max_grid_points``).
    """
    params = Params() if params is None else params
    surface = points if surface is None else surface
    h = params.align_grid_fraction * params.triangle_edge_tol_m if grid_m is None else float(grid_m)
    max_grid_points = params.align_max_grid_points if max_grid_points is None else max_grid_points
    if not h > 0:
        raise OptionError(f"grid_m must be positive, got {grid_m}")
    X = np.asarray(points.points, dtype=np.float64)
    S = np.asarray(surface.points, dtype=np.float64)
    grid = _grid_subsample(X, h, max_grid_points, params.seed) if len(X) else np.zeros(0, np.int64)
    if len(S):
        bound = DistanceBound.build(S)
    else:
        bound = DistanceBound(np.zeros(3), 1.0, 0.0, np.zeros((1, 1, 1), np.float32))
    return PointIndex(points, surface, cKDTree(S), grid, params.seed, bound)
