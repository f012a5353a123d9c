"""Pair features of oriented points (paper Sec. III-A, Fig. 4) and their distance (Eq. 2).

The feature of two oriented points (p1, n1), (p2, n2) is ``(d, theta1, theta2)``:

* ``d = |p2 - p1|`` [m];
* ``theta1`` [rad, 0..pi]: angle between the outward normal n1 and the direction from p1
  *toward* p2; ``theta2``: angle between n2 and the direction from p2 toward p1.

The paper says only "the angles between the surface normals and the line passing through both
points"; we measure against the *directed* line toward the other point, which keeps the
difference between a convex pair and a flat one (an undirected line would fold both angles into
0..pi/2).  Examples (outward normals): two antipodal points of a sphere of radius r give
``(2r, pi, pi)``; two points on one plane give ``(d, pi/2, pi/2)``; the two jaws of a pinch on a
slab of thickness t, normals facing away from each other, give ``(t, pi, pi)``.

**Canonical order.** The paper's feature depends on which point is first.  We sort the two
angles, ``theta1 <= theta2``, and swap the pair's indices with them, so (p1, p2) and (p2, p1) give
the same feature and ``FeatureSet.i`` is always the point whose angle is ``theta1``.

**Dist** (Eq. 2): ``sqrt(dd^2 + alpha^2 dtheta1^2 + alpha^2 dtheta2^2)`` with ``alpha`` in m/rad
(paper: 1 cm/rad); :func:`scaled` maps features to ``(d, alpha theta1, alpha theta2)``, where
Euclidean distance is Dist, so a KD-tree (``scipy.spatial.cKDTree``) answers nearest-feature
queries.  Angles are computed with ``atan2(|n x u|, n . u)``, accurate near 0 and pi; a pair of
coincident points (d = 0) has no direction and gets ``theta = pi/2`` for both.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from graspmatch.params import Params
from graspmatch.sampling import OrientedPoints

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


@dataclass(frozen=True)
class FeatureSet:
    """Pair features: ``values`` (k, 3) [m, rad, rad] with ``theta1 <= theta2``, and the point
    indices ``i`` (k,), ``j`` (k,) of each pair (``i`` carries ``theta1``)."""

    values: FloatArray
    i: IntArray
    j: IntArray

    def __len__(self) -> int:
        return len(self.values)

    def scaled(self, alpha: float = Params().alpha_m_per_rad) -> FloatArray:
        """(k, 3) ``(d, alpha theta1, alpha theta2)`` [m]: Euclidean distance there is Dist."""
        return scaled(self.values, alpha)


def _angles(n: FloatArray, u: FloatArray) -> FloatArray:
    """Angle [rad] between rows of n (k, 3) and u (k, 3), robust near 0 and pi."""
    # the cross product column by column: np.cross's own formula, bit for bit, without its
    # axis moves and temporaries (455k pairs: 26 ms against 36 ms a call)
    cross = np.empty((len(n), 3))
    n0, n1, n2, u0, u1, u2 = n[:, 0], n[:, 1], n[:, 2], u[:, 0], u[:, 1], u[:, 2]
    np.subtract(n1 * u2, n2 * u1, out=cross[:, 0])
    np.subtract(n2 * u0, n0 * u2, out=cross[:, 1])
    np.subtract(n0 * u1, n1 * u0, out=cross[:, 2])
    s = np.sqrt(np.einsum("ij,ij->i", cross, cross))
    c = np.einsum("ij,ij->i", n, u)
    return np.arctan2(s, c)


#: Pairs computed at a time by :func:`pair_features` (the same values; its temporaries then stay
#: small: 12.8M random pairs of 1.28M points, a 60 cm box's counts, took 10.2 s at once and 5.3 s
#: in chunks of 2^20 in one run).
PAIR_CHUNK = 1 << 20


def pair_features(
    points: FloatArray, normals: FloatArray, i: IntArray, j: IntArray
) -> FeatureSet:
    """Canonical features of the pairs (i[k], j[k]) of oriented points (n, 3), (n, 3)."""
    P = np.asarray(points, dtype=np.float64)
    N = np.asarray(normals, dtype=np.float64)
    if P.ndim != 2 or P.shape[1] != 3 or N.shape != P.shape:
        raise ValueError(f"points {P.shape} and normals {N.shape} must both be (n, 3)")
    i = np.asarray(i, dtype=np.int64).ravel()
    j = np.asarray(j, dtype=np.int64).ravel()
    if i.shape != j.shape:
        raise ValueError("i and j must have the same length")
    PN = np.hstack([P, N])  # one gather per point of a pair: half the cache misses of two
    if len(i) <= PAIR_CHUNK:
        return _pair_chunk(PN, i, j)
    parts = [_pair_chunk(PN, i[a : a + PAIR_CHUNK], j[a : a + PAIR_CHUNK]) for a in range(0, len(i), PAIR_CHUNK)]
    return FeatureSet(
        values=np.concatenate([f.values for f in parts]),
        i=np.concatenate([f.i for f in parts]),
        j=np.concatenate([f.j for f in parts]),
    )


def _pair_chunk(PN: FloatArray, i: IntArray, j: IntArray) -> FeatureSet:
    """:func:`pair_features` of one chunk of pairs (``PN``: (n, 6) points and normals)."""
    A, B = PN[i], PN[j]
    u = B[:, :3] - A[:, :3]  # from p_i toward p_j
    d = np.sqrt(np.einsum("ij,ij->i", u, u))
    t1 = _angles(A[:, 3:], u)
    t2 = _angles(B[:, 3:], -u)
    coincident = d == 0.0
    if coincident.any():
        t1[coincident] = np.pi / 2
        t2[coincident] = np.pi / 2
    swap = t1 > t2
    lo = np.where(swap, t2, t1)
    hi = np.where(swap, t1, t2)
    ii = np.where(swap, j, i)
    jj = np.where(swap, i, j)
    return FeatureSet(values=np.stack([d, lo, hi], axis=1), i=ii, j=jj)


def object_features(
    points: OrientedPoints,
    count: int | None = None,
    *,
    density_per_m2: float = Params().features_per_m2,
    seed: int = 0,
) -> FeatureSet:
    """Features of unbiased random pairs (i != j) of an object's oriented points.

    ``count`` pairs, default ``round(density_per_m2 x points.area_m2)`` (the paper: 1000 per
    cm^2).  Each pair is two distinct points drawn uniformly (pairs drawn independently, with
    replacement).  Same ``seed``, same pairs.
    """
    n = len(points)
    if n < 2:
        raise ValueError(f"need at least 2 oriented points for pair features, got {n}")
    if count is None:
        if density_per_m2 <= 0:
            raise ValueError(f"density_per_m2 must be positive, got {density_per_m2}")
        count = max(round(points.area_m2 * density_per_m2), 1)
    if count <= 0:
        raise ValueError(f"count must be positive, got {count}")
    rng = np.random.default_rng(seed)
    i = rng.integers(0, n, size=count, dtype=np.int64)
    j = rng.integers(0, n - 1, size=count, dtype=np.int64)
    j += j >= i  # uniform over the n - 1 points other than i
    return pair_features(points.points, points.normals, i, j)


def hand_features(positions: FloatArray, normals: FloatArray) -> FeatureSet:
    """Features of all pairs of a grasp's contacts: positions (m, 3) [m], normals (m, 3).

    The normals are the object's outward normals at the contacts (the paper takes them from the
    nearest object points).  Gives m (m - 1) / 2 features; none for fewer than two contacts.
    """
    P = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    m = len(P)
    i, j = np.triu_indices(m, k=1)
    return pair_features(P, np.asarray(normals, dtype=np.float64).reshape(-1, 3), i, j)


def scaled(values: FloatArray, alpha: float = Params().alpha_m_per_rad) -> FloatArray:
    """Features (..., 3) as ``(d, alpha theta1, alpha theta2)`` [m]; alpha in m/rad."""
    v = np.asarray(values, dtype=np.float64)
    return v * np.array([1.0, alpha, alpha])


def feature_dist(a: FloatArray, b: FloatArray,
                 alpha: float = Params().alpha_m_per_rad) -> FloatArray:
    """Dist (Eq. 2) between features a and b (..., 3), broadcast; [m] with alpha in m/rad."""
    diff = np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64)
    w = np.array([1.0, alpha * alpha, alpha * alpha])
    return np.sqrt(np.sum(diff * diff * w, axis=-1))
