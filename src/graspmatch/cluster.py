"""Pose clustering (paper Sec. III-C.3): k-means on rotations, k by Krzanowski-Lau.

Each valid alignment of a hand pose to the object is a rigid transform ``T_object_hand``.  As in
the paper, only its rotation is clustered: the 3x3 matrix is flattened into a 9-vector (row-major)
and k-means runs in that 9-D space with the Euclidean metric (the Frobenius distance between
rotations, ``2 sqrt(2) sin(angle / 2)``).  Translation is ignored.

Choosing k (Krzanowski & Lau 1988)
----------------------------------
With ``W_k`` the within-cluster sum of squares of the best k-means solution and ``p = 9``::

    DIFF(k) = (k - 1)^(2/p) W_(k-1) - k^(2/p) W_k
    KL(k)   = | DIFF(k) / DIFF(k + 1) |

``W_k`` is computed for k = 1 .. max_k + 1 and k is the argmax of KL over 2 .. max_k (KL needs
``W_(k-1)`` and ``W_(k+1)``, so, as in the standard definition, it is defined only for k >= 2).

One cluster or several (ours).  KL cannot choose k = 1, so the chosen clustering is accepted only
if it explains much more spread than cutting a single homogeneous cloud would.  Alignments of a
rigid hand pose vary in 3 rotational degrees of freedom, and k-means on a homogeneous cloud of
intrinsic dimension d = 3 reduces the spread like ``W_k / W_1 ~ k^(-2/d)`` (quantisation theory);
with few points it falls faster (``W_n = 0``), which the factor ``((n - k) / (n - 1))^(3/2)``
follows (fitted to k-means on Gaussian clouds of rotations, n = 9 .. 300, within about 30 %).
The clustering with k >= 2 is accepted when

    W_k / W_1 < one_cluster_margin * k^(-2/3) * ((n - k) / (n - 1))^(3/2),

default margin 0.7 (a real partition must leave clearly less spread than a cut through a blob);
otherwise all alignments form one cluster.  Rotations spread along a continuous ring (a hand
sliding around a bottle) reduce like ``k^-2`` and are split into representatives, as the paper's
Table II does; a tight blob of near-identical alignments stays one cluster.

Also (ours): ``W_k`` is made non-increasing (a worse local optimum of k-means never counts as the
optimum), and only k whose step ``DIFF(k)`` is at least 10 % of the largest step are eligible
(see :func:`choose_k`).  Paper mode tests KL's choice against the one-cluster bound; fast mode
(``Params.kl_among_partitions``) lets KL choose only among the k that pass it, so that whether
the alignments form one cluster follows the stable ``W_k``, not KL's noisy argmax.

Few alignments (paper, Table II: "hand poses with 8 or fewer alignments were not clustered").
With fewer than ``min_to_cluster`` alignments (default ``Params().min_alignments_to_cluster`` = 9)
nothing is merged: every alignment is its own group and its own representative, so all of them go
on to refinement.

k-means: k-means++ seeding and Lloyd iterations, ``n_init`` restarts, the lowest ``W_k`` kept, all
drawn from ``np.random.default_rng(seed)``, or with ``Params.keyed_draws`` (fast mode) from
numbers keyed to the alignments (:class:`KeyedDraw`), so that an alignment more or less does not
reseed the rest.  Clusters are numbered by decreasing size (ties by the smallest member index) so
the labels do not depend on the seeding order.  About 20 ms for 1000 alignments on one core.

Known limit: with very few alignments (9-12) a single blob is still split in about a third of
random cases; the split only sends a few extra representatives to refinement.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from graspmatch._parallel import in_order
from graspmatch.params import Params

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

__all__ = [
    "Clustering",
    "choose_k",
    "cluster_rotations",
    "kmeans",
    "krzanowski_lau",
    "project_to_so3",
]

_P = Params()
#: Dimension of the clustered space (the 9 entries of a rotation matrix).
P_DIM = 9
#: Intrinsic dimension of rotations, used by the one-cluster test.
ROTATION_DIM = 3


@dataclass(frozen=True)
class Clustering:
    """Result of :func:`cluster_rotations`.

    Attributes:
        k: number of clusters (equal to n when the alignments were not clustered).
        labels: (n,) cluster of each alignment, 0 .. k-1, cluster 0 the largest.
        centers: (k, 9) cluster means of the flattened rotations (not themselves rotations; see
            :func:`project_to_so3`).
        representatives: (k,) index of the alignment closest to each cluster mean (the grasp the
            paper refines).
        kl_scores: KL(k) for k = 2 .. K, K = min(max_k, n - 1) (empty when not clustered).
        within_ss: W_k for k = 1 .. K + 1, made non-increasing (empty when not clustered).
        clustered: False when there were too few alignments to cluster.
    """

    k: int
    labels: IntArray
    centers: FloatArray
    representatives: IntArray
    kl_scores: FloatArray
    within_ss: FloatArray
    clustered: bool

    @property
    def sizes(self) -> IntArray:
        """(k,) number of alignments in each cluster."""
        return np.bincount(self.labels, minlength=self.k).astype(np.int64)


# --------------------------------------------------------------------------- k-means
def _kmeanspp(
    X: FloatArray, x2: FloatArray, k: int, rng: np.random.Generator, draw: KeyedDraw | None = None, restart: int = 0
) -> FloatArray:
    """k-means++ seeding (Arthur & Vassilvitskii 2007): centres (k, d); each choice from ``rng``,
    or with ``draw`` from its keyed numbers (:class:`KeyedDraw`)."""
    n = len(X)
    C = np.empty((k, X.shape[1]))
    C[0] = X[draw.pick(k, restart, 0, None) if draw is not None else rng.integers(n)]
    d = np.maximum(x2 - 2.0 * (X @ C[0]) + C[0] @ C[0], 0.0)
    for j in range(1, k):
        if draw is not None:
            i = draw.pick(k, restart, j, d)
        else:
            cum = np.cumsum(d)
            if cum[-1] > 0:
                i = min(int(np.searchsorted(cum, rng.random() * cum[-1], side="right")), n - 1)
            else:  # every point coincides with a chosen centre: any point will do
                i = int(rng.integers(n))
        C[j] = X[i]
        d = np.minimum(d, np.maximum(x2 - 2.0 * (X @ C[j]) + C[j] @ C[j], 0.0))
    return C


class KeyedDraw:
    """k-means++ choices that depend on the items, not on their positions (ours,
    ``Params.keyed_draws``).

    The positional draw (``rng.integers(n)``, then a point at ``u`` of the cumulative ``D^2``
    weights) makes every choice depend on how many alignments came before: one alignment more or
    less (a triangle match that flips on the last bit on another CPU, or a vertex moved by
    1e-7 m) moves every later choice onto another alignment, and with it the clusters and their
    representatives.  Here each alignment has its own number per choice,
    :func:`graspmatch.align.keyed.keyed_uniform` of the seed, the choice (k, restart, centre) and
    the alignment's key (its matched object triangle), and a choice is an exponential race: the
    item minimising ``-log(1 - u) / w`` wins with probability ``w / sum(w)``, the k-means++ law
    (the first centre: the smallest ``u``, uniform).  An alignment that appears or disappears
    changes a choice only when it is the one chosen.

    Args:
        seed: the query's seed.
        keys: integer arrays (n,) each, together one key per alignment.
    """

    def __init__(self, seed: int, keys: tuple[NDArray[np.integer], ...]) -> None:
        self.seed = int(seed)
        self.keys = tuple(np.asarray(k, dtype=np.int64).reshape(-1) for k in keys)

    def pick(self, k: int, restart: int, j: int, weights: FloatArray | None) -> int:
        """The item chosen as centre ``j`` of restart ``restart`` of k-means with ``k`` clusters,
        uniformly (``weights`` None or all 0) or with probability proportional to ``weights``."""
        from graspmatch.align.keyed import keyed_uniform

        stream = KEYED_STREAM + (int(k) << 16) + (int(restart) << 8) + int(j)
        u = keyed_uniform(self.seed, stream, *self.keys)
        if weights is None or not np.any(weights > 0.0):
            return int(np.argmin(u))
        w = np.asarray(weights, dtype=np.float64)
        pos = w > 0.0
        race = np.full(len(w), np.inf)
        race[pos] = -np.log1p(-u[pos]) / w[pos]
        return int(np.argmin(race))


#: Stream ids of :class:`KeyedDraw` start here (apart from the fast search's streams).
KEYED_STREAM = 0x6B6D000000


def _means(X: FloatArray, labels: IntArray, k: int) -> tuple[FloatArray, FloatArray]:
    """Cluster means (k, d) and sizes (k,); an empty cluster gets a zero mean."""
    onehot = np.zeros((k, len(X)))
    onehot[labels, np.arange(len(X))] = 1.0
    counts = onehot.sum(axis=1)
    return (onehot @ X) / np.maximum(counts, 1.0)[:, None], counts


def _lloyd(
    X: FloatArray, x2: FloatArray, C: FloatArray, max_iter: int, tol: float
) -> tuple[FloatArray, IntArray, float]:
    """Lloyd iterations until the labels repeat or W improves by less than ``tol`` (relative)."""
    n, k = len(X), len(C)
    rows = np.arange(n)
    labels = np.full(n, -1, dtype=np.int64)
    W_prev = np.inf
    for _ in range(max_iter):
        D = -2.0 * (X @ C.T)
        D += np.einsum("ij,ij->i", C, C)[None, :]
        new = np.argmin(D, axis=1)
        dmin = np.maximum(D[rows, new] + x2, 0.0)
        counts = np.bincount(new, minlength=k)
        if np.any(counts == 0):
            # re-seed an empty cluster at the point farthest from its centre
            for j in np.flatnonzero(counts == 0):
                i = int(np.argmax(dmin))
                new[i] = j
                dmin[i] = -1.0
        W = float(np.maximum(dmin, 0.0).sum())
        converged = np.array_equal(new, labels) or W >= W_prev * (1.0 - tol)
        labels, W_prev = new, W
        C, _ = _means(X, labels, k)
        if converged:
            break
    diff = X - C[labels]
    return C, labels, float(np.einsum("ij,ij->", diff, diff))


def kmeans(
    X: FloatArray,
    k: int,
    rng: np.random.Generator,
    n_init: int = 3,
    max_iter: int = 100,
    tol: float = 1e-3,
    draw: KeyedDraw | None = None,
) -> tuple[FloatArray, IntArray, float]:
    """Best of ``n_init`` k-means++ / Lloyd runs.

    Args:
        X: (n, d) data.
        k: number of clusters, 1 <= k <= n.
        rng: random generator (consumed; unused with ``draw``).
        n_init: restarts; the run with the lowest within-cluster sum of squares is kept.
        max_iter: Lloyd iterations per run.
        tol: a run stops when W improves by less than this fraction in one iteration.
        draw: seeding from keyed numbers instead of ``rng`` (:class:`KeyedDraw`).

    Returns:
        centres (k, d), labels (n,), within-cluster sum of squares W_k.
    """
    X = np.asarray(X, dtype=np.float64)
    n = len(X)
    if not 1 <= k <= n:
        raise ValueError(f"k must be in 1..{n}, got {k}")
    if k == 1:
        c = X.mean(axis=0, keepdims=True)
        diff = X - c
        return c, np.zeros(n, dtype=np.int64), float(np.einsum("ij,ij->", diff, diff))
    x2 = np.einsum("ij,ij->i", X, X)
    best: tuple[FloatArray, IntArray, float] | None = None
    for restart in range(max(1, n_init)):
        run = _lloyd(X, x2, _kmeanspp(X, x2, k, rng, draw, restart), max_iter, tol)
        if best is None or run[2] < best[2]:
            best = run
    assert best is not None
    return best


def krzanowski_lau(within_ss: FloatArray, p: int = P_DIM) -> FloatArray:
    """KL(k) for k = 2 .. K-1 from ``within_ss`` = (W_1, ..., W_K).

    ``DIFF(k) = (k-1)^(2/p) W_(k-1) - k^(2/p) W_k`` and ``KL(k) = |DIFF(k) / DIFF(k+1)|``.  A zero
    denominator gives +inf when the numerator is non-zero (the data are exhausted at k) and 0 when
    both are zero.
    """
    W = np.asarray(within_ss, dtype=np.float64)
    K = len(W)
    if K < 3:
        return np.zeros(0)
    ks = np.arange(1, K + 1, dtype=np.float64)
    a = ks ** (2.0 / p) * W  # a[k-1] = k^(2/p) W_k
    diff = a[:-1] - a[1:]  # diff[j] = DIFF(j + 2), j = 0 .. K-2
    num, den = np.abs(diff[:-1]), np.abs(diff[1:])
    with np.errstate(divide="ignore", invalid="ignore"):
        kl = np.where(den > 0, num / np.where(den > 0, den, 1.0), np.where(num > 0, np.inf, 0.0))
    return kl


def project_to_so3(M: FloatArray) -> FloatArray:
    """Nearest rotations (..., 3, 3) in the Frobenius norm to matrices (..., 9) or (..., 3, 3)."""
    M = np.asarray(M, dtype=np.float64)
    M = M.reshape(*M.shape[:-1], 3, 3) if M.shape[-1] == 9 else M
    U, _, Vt = np.linalg.svd(M)
    d = np.sign(np.linalg.det(U @ Vt))
    d = np.where(d == 0, 1.0, d)
    U = U.copy()
    U[..., :, 2] *= d[..., None]
    return U @ Vt


def choose_k(
    within_ss: FloatArray,
    p: int = P_DIM,
    n: int | None = None,
    *,
    one_cluster_margin: float = 0.7,
    min_diff_fraction: float = 0.1,
    among_partitions: bool = False,
) -> int:
    """Number of clusters from ``within_ss`` = (W_1, ..., W_(K+1)) by Krzanowski-Lau.

    Returns the k in 2 .. K maximising KL(k) among the eligible k, or 1:

    * eligible k have ``DIFF(k) >= min_diff_fraction * max DIFF`` (ours).  KL is a ratio of two
      differences; past the true number of clusters both are at the level of k-means' sampling
      and local-optimum noise, and their ratio can be anything.  Requiring the step to k to be a
      real improvement (10 % of the best step) keeps those ratios out.
    * the one-cluster test of the module docstring: the chosen k is kept only if
      ``W_k / W_1 < one_cluster_margin * k^(-2/3) * ((n - k) / (n - 1))^(3/2)``.

    With ``among_partitions`` (``Params.kl_among_partitions``, fast mode) the one-cluster test
    comes first: KL chooses among the eligible k that pass it, and 1 only when none does.  Without
    it, whether the alignments stay one cluster hangs on KL's own argmax, which is noisy where it
    matters (KL is a ratio of two small differences): measured on the YCB soup can, four
    alignments more out of 97 (a 1e-7 m vertex jitter) kept ``W_k / W_1`` within 0.01 at every k
    and moved KL's argmax from 4, which fails the test (1 cluster), to 7, which passes (7
    clusters).  ``W_k`` is the stable quantity; both draws pass the test at k = 5 .. 8.

    Args:
        within_ss: (K + 1,) W_k for k = 1 .. K + 1 (non-increasing).
        p: dimension of the data (9 for rotation matrices).
        n: number of data points (``None``: no finite-sample factor).
        one_cluster_margin, min_diff_fraction: the two thresholds above.
        among_partitions: the one-cluster test before KL's argmax (above).
    """
    W = np.asarray(within_ss, dtype=np.float64)
    K = len(W) - 1
    if K < 2 or W[0] <= 0:
        return 1
    kl = krzanowski_lau(W, p)  # k = 2 .. K
    ks = np.arange(1, K + 2, dtype=np.float64)
    a = ks ** (2.0 / p) * W
    diff = (a[:-1] - a[1:])[: K - 1]  # DIFF(k), k = 2 .. K
    eligible = diff >= min_diff_fraction * max(float(diff.max()), 0.0)
    eligible &= diff > 0
    kk = np.arange(2, K + 1, dtype=np.float64)
    finite = 1.0 if n is None else ((n - kk) / (n - 1)) ** 1.5
    partition = W[1:K] / W[0] < one_cluster_margin * kk ** (-2.0 / ROTATION_DIM) * finite
    if among_partitions:
        eligible &= partition
    if not eligible.any():
        return 1
    score = np.where(eligible & ~np.isnan(kl), kl, -np.inf)
    k = int(np.argmax(score)) + 2
    return k if partition[k - 2] else 1


# --------------------------------------------------------------------------- the stage
def _canonical(labels: IntArray, k: int) -> IntArray:
    """Relabel clusters by decreasing size, ties by the smallest member index."""
    sizes = np.bincount(labels, minlength=k)
    first = np.full(k, len(labels), dtype=np.int64)
    np.minimum.at(first, labels, np.arange(len(labels)))
    order = np.lexsort((first, -sizes))
    remap = np.empty(k, dtype=np.int64)
    remap[order] = np.arange(k)
    return remap[labels]


def _finish(X: FloatArray, labels: IntArray, k: int) -> tuple[FloatArray, IntArray]:
    counts = np.bincount(labels, minlength=k)
    centers = np.zeros((k, X.shape[1]))
    np.add.at(centers, labels, X)
    centers /= counts[:, None]
    d = np.einsum("ij,ij->i", X - centers[labels], X - centers[labels])
    reps = np.empty(k, dtype=np.int64)
    for j in range(k):
        members = np.flatnonzero(labels == j)
        reps[j] = members[np.argmin(d[members])]
    return centers, reps


def cluster_rotations(
    R: FloatArray,
    seed: int = 0,
    max_k: int = _P.max_clusters,
    min_to_cluster: int = _P.min_alignments_to_cluster,
    *,
    n_init: int = 3,
    one_cluster_margin: float = 0.7,
    keys: tuple[NDArray[np.integer], ...] | None = None,
    among_partitions: bool = False,
    map_runs: Callable[[Callable[[int], Any], int], list[Any]] | None = None,
) -> Clustering:
    """Cluster alignment rotations and pick one representative per cluster.

    Args:
        R: (n, 3, 3) rotations of the alignments (``T_object_hand[:3, :3]``).
        seed: seed of ``np.random.default_rng``; the same seed gives the same result.
        max_k: largest number of clusters considered (capped at n - 1).
        min_to_cluster: below this many alignments nothing is clustered (paper: 8 or fewer).
        n_init: k-means++ restarts per k.
        one_cluster_margin: acceptance margin of the one-cluster test (module docstring).
        keys: one key per alignment (integer arrays (n,), e.g. the matched object triangle's
            point indices): k-means++ then draws from keyed numbers (:class:`KeyedDraw`), so an
            alignment more or less changes a choice only when it is the one chosen.  None: from
            ``np.random.default_rng(seed)`` (paper mode).
        among_partitions: Krzanowski-Lau chooses among the k that pass the one-cluster test
            (:func:`choose_k`; ``Params.kl_among_partitions``, fast mode).
        map_runs: ``map_runs(f, m)`` computes ``[f(0), ..., f(m - 1)]``, e.g. in other processes
            (:meth:`graspmatch._parallel.IdleCores.map`), for the k-means runs of every k; used
            only with ``keys``, where each run's draws depend on its own k alone (with the
            positional generator they follow one another).

    Returns:
        The :class:`Clustering`.
    """
    R = np.asarray(R, dtype=np.float64)
    if R.ndim != 3 or R.shape[1:] != (3, 3):
        raise ValueError(f"rotations must have shape (n, 3, 3), got {R.shape}")
    n = len(R)
    X = R.reshape(n, 9)
    if n < max(min_to_cluster, 1):
        return Clustering(
            k=n,
            labels=np.arange(n, dtype=np.int64),
            centers=X.copy(),
            representatives=np.arange(n, dtype=np.int64),
            kl_scores=np.zeros(0),
            within_ss=np.zeros(0),
            clustered=False,
        )
    if keys is not None and any(np.shape(k) != (n,) for k in keys):
        raise ValueError(f"keys must be integer arrays of shape ({n},), got {[np.shape(k) for k in keys]}")
    rng = np.random.default_rng(seed)
    kmax = min(max_k, n - 1)
    draw = KeyedDraw(seed, keys) if keys is not None else None
    # k = i + 1 for i in 0..kmax; the positional generator's runs only in order, in this process
    spread = map_runs if draw is not None and map_runs is not None else in_order
    runs = spread(lambda i: kmeans(X, i + 1, rng, n_init=n_init, draw=draw), kmax + 1)
    W = np.minimum.accumulate(np.array([r[2] for r in runs]))
    kl = krzanowski_lau(W)
    k = choose_k(W, P_DIM, n, one_cluster_margin=one_cluster_margin, among_partitions=among_partitions)
    labels = runs[k - 1][1]
    labels = _canonical(labels, k)
    centers, reps = _finish(X, labels, k)
    return Clustering(k, labels, centers, reps, kl, W, True)
