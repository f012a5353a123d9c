"""Pose clustering: planted clusters, the Krzanowski-Lau choice of k, small sets, determinism."""

from __future__ import annotations

import numpy as np
import pytest

from graspmatch.cluster import (
    choose_k,
    cluster_rotations,
    kmeans,
    krzanowski_lau,
    project_to_so3,
)
from graspmatch.params import Params
from graspmatch.transforms import exp_so3, random_rotations, rotation_angle_between


def _noisy(R_centre: np.ndarray, n: int, sigma: float, rng: np.random.Generator) -> np.ndarray:
    """n rotations scattered about R_centre by rotation vectors with per-axis std sigma [rad]."""
    return np.array([exp_so3(rng.normal(0.0, sigma, 3)) @ R_centre for _ in range(n)])


def _planted(k: int, n_each: int | list[int], sigma: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    while True:  # centres well apart (> 1 rad) so the planted answer is unambiguous
        C = random_rotations(k, rng)
        if all(rotation_angle_between(C[i], C[j]) > 1.0 for i in range(k) for j in range(i)):
            break
    sizes = [n_each] * k if isinstance(n_each, int) else n_each
    R = np.concatenate([_noisy(c, s, sigma, rng) for c, s in zip(C, sizes, strict=True)])
    truth = np.repeat(np.arange(k), sizes)
    return R, truth


def _same_partition(a: np.ndarray, b: np.ndarray) -> bool:
    pairs = set(zip(a.tolist(), b.tolist(), strict=True))
    return len(pairs) == len(set(a.tolist())) == len(set(b.tolist()))


def _agreement(a: np.ndarray, b: np.ndarray) -> float:
    """Fraction of points whose label in ``a`` is the majority label of their ``b`` group."""
    ok = 0
    for g in np.unique(b):
        ok += np.bincount(a[b == g]).max()
    return ok / len(a)


# --------------------------------------------------------------------------- KL arithmetic
def test_krzanowski_lau_by_hand() -> None:
    W = np.array([100.0, 40.0, 10.0, 9.0, 8.5])
    p = 9
    diff = {k: (k - 1) ** (2 / p) * W[k - 2] - k ** (2 / p) * W[k - 1] for k in range(2, 6)}
    expected = [abs(diff[k] / diff[k + 1]) for k in (2, 3, 4)]
    assert np.allclose(krzanowski_lau(W, p), expected)
    # by hand: DIFF(3) = 1.16652 * 40 - 1.27651 * 10 = 33.896,
    #          DIFF(4) = 1.27651 * 10 - 1.36079 * 9 = 0.5181, KL(3) = 65.43
    assert krzanowski_lau(W, p)[1] == pytest.approx(65.43, rel=1e-3)
    assert choose_k(W, p, n=300) == 3


def test_krzanowski_lau_zero_denominator() -> None:
    # the data are exhausted at k = 3 (W_3 = W_4 = 0): KL(3) is +inf
    kl = krzanowski_lau(np.array([5.0, 2.0, 0.0, 0.0]))
    assert kl[1] == np.inf
    assert choose_k(np.array([5.0, 2.0, 0.0, 0.0]), n=30) == 3
    assert choose_k(np.zeros(5)) == 1


def test_among_partitions_follows_the_spreads_not_the_noisy_argmax() -> None:
    """W_k / W_1 of the YCB soup can's 93 coke_bottle alignments (measured): KL's argmax is k = 4,
    just above the one-cluster bound there (0.28 > 0.264), so KL-then-test keeps one cluster; the
    test passes at k = 5 .. 8, and KL among those chooses 7.  Four alignments more (a 1e-7 m
    vertex jitter) moved KL's own argmax to 7: among partitions both give 7."""
    W = 100.0 * np.array([1.0, 0.655, 0.455, 0.28, 0.216, 0.177, 0.132, 0.109, 0.083])
    assert choose_k(W, n=93) == 1
    assert choose_k(W, n=93, among_partitions=True) == 7
    W4 = 100.0 * np.array([1.0, 0.656, 0.456, 0.288, 0.218, 0.177, 0.129, 0.115, 0.092])
    assert choose_k(W4, n=97) == 7 == choose_k(W4, n=97, among_partitions=True)
    # no k passes the test: one cluster either way
    blob = 100.0 * np.arange(1, 10, dtype=float) ** (-2.0 / 3.0)
    assert choose_k(blob, n=200) == 1 == choose_k(blob, n=200, among_partitions=True)


def test_among_partitions_keeps_a_blob_whole_and_cuts_a_ring() -> None:
    assert cluster_rotations(random_rotations(500, seed=5), seed=0, among_partitions=True).k == 1
    rng = np.random.default_rng(6)
    angles = rng.uniform(0, 2 * np.pi, 400)
    ring = np.array([exp_so3([0.0, 0.0, a]) @ exp_so3(rng.normal(0, 0.03, 3)) for a in angles])
    assert 2 <= cluster_rotations(ring, seed=0, among_partitions=True).k <= Params().max_clusters


# --------------------------------------------------------------------------- k-means
def test_kmeans_finds_separated_groups_and_exact_W() -> None:
    rng = np.random.default_rng(0)
    X = np.concatenate([rng.normal(c, 0.1, size=(50, 2)) for c in ((0, 0), (5, 0), (0, 5))])
    C, labels, W = kmeans(X, 3, np.random.default_rng(1))
    assert _same_partition(labels, np.repeat(np.arange(3), 50))
    assert W == pytest.approx(sum(np.sum((X[labels == j] - C[j]) ** 2) for j in range(3)))
    # 2 * 150 points with per-axis variance 0.01, minus 3 fitted means: W ~ 0.01 * 2 * 147
    assert W == pytest.approx(0.01 * 2 * 147, rel=0.2)


# --------------------------------------------------------------------------- the stage
@pytest.mark.parametrize("sigma", [0.05, 0.1, 0.2])
def test_recovers_three_planted_clusters(sigma: float) -> None:
    R, truth = _planted(3, 100, sigma, seed=1)
    c = cluster_rotations(R, seed=0)
    assert c.clustered and c.k == 3
    # KL itself peaks at k = 3 (kl_scores[0] is KL(2))
    assert int(np.argmax(c.kl_scores)) + 2 == 3
    # noisy clusters overlap a little at sigma = 0.2 rad (0.35 rad RMS vs centres > 1 rad apart)
    assert _agreement(c.labels, truth) >= (1.0 if sigma <= 0.1 else 0.97)
    assert _agreement(truth, c.labels) >= (1.0 if sigma <= 0.1 else 0.97)
    # one representative in each planted cluster, the member nearest its cluster mean
    assert sorted(truth[c.representatives].tolist()) == [0, 1, 2]
    X = R.reshape(len(R), 9)
    for j, r in enumerate(c.representatives):
        members = np.flatnonzero(c.labels == j)
        d = np.linalg.norm(X[members] - c.centers[j], axis=1)
        assert np.linalg.norm(X[r] - c.centers[j]) == pytest.approx(d.min())
        assert np.allclose(c.centers[j], X[members].mean(axis=0))


def test_keyed_runs_mapped_in_any_order_give_the_same_clustering() -> None:
    """With keyed draws each k's k-means runs depend on k alone, so a map that computes them in
    another order (or in other processes) gives the very same clustering; the positional
    generator's runs are never mapped."""
    R, _ = _planted(4, [40, 120, 80, 60], 0.1, seed=2)
    keys = (np.arange(len(R)) * 7 + 3,)
    calls = []

    def backwards(f, m):
        calls.append(m)
        return [r for _, r in sorted(((i, f(i)) for i in reversed(range(m))), key=lambda t: t[0])]

    a = cluster_rotations(R, seed=5, keys=keys)
    b = cluster_rotations(R, seed=5, keys=keys, map_runs=backwards)
    assert calls == [Params().max_clusters + 1]
    assert a.k == b.k == 4
    for field in ("labels", "centers", "representatives", "kl_scores", "within_ss"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field), err_msg=field)
    cluster_rotations(R, seed=5, map_runs=backwards)  # positional: computed in order here
    assert calls == [Params().max_clusters + 1]


@pytest.mark.parametrize(("k", "sizes"), [(2, [150, 60]), (4, [40, 120, 80, 60]), (6, 50)])
def test_krzanowski_lau_picks_the_planted_number(k: int, sizes: int | list[int]) -> None:
    R, truth = _planted(k, sizes, 0.1, seed=k)
    c = cluster_rotations(R, seed=3)
    assert c.k == k
    assert _same_partition(c.labels, truth)
    # labels are ordered by decreasing size
    assert np.all(np.diff(c.sizes) <= 0)


def test_one_tight_blob_is_one_cluster() -> None:
    rng = np.random.default_rng(4)
    R = _noisy(random_rotations(1, rng)[0], 300, 0.1, rng)
    c = cluster_rotations(R, seed=0)
    assert c.clustered and c.k == 1
    assert np.all(c.labels == 0)
    # the single representative is the alignment nearest the mean rotation
    X = R.reshape(-1, 9)
    assert c.representatives[0] == int(np.argmin(np.linalg.norm(X - X.mean(axis=0), axis=1)))


def test_uniform_rotations_are_not_split_but_a_ring_is() -> None:
    # no structure at all: one cluster
    assert cluster_rotations(random_rotations(500, seed=5), seed=0).k == 1
    # a hand sliding around a bottle axis: a 1-D family, cut into a few representatives
    rng = np.random.default_rng(6)
    angles = rng.uniform(0, 2 * np.pi, 400)
    ring = np.array([exp_so3([0.0, 0.0, a]) @ exp_so3(rng.normal(0, 0.03, 3)) for a in angles])
    c = cluster_rotations(ring, seed=0)
    assert 2 <= c.k <= Params().max_clusters
    # every cluster covers an arc: its members are within ~pi/k * 1.5 of its representative
    for j, r in enumerate(c.representatives):
        ang = rotation_angle_between(ring[r], ring[c.labels == j])
        assert ang.max() < 1.5 * np.pi / c.k + 0.2


@pytest.mark.parametrize("n", [0, 1, 5, 8])
def test_eight_or_fewer_alignments_are_not_clustered(n: int) -> None:
    R = random_rotations(n, seed=7) if n else np.zeros((0, 3, 3))
    c = cluster_rotations(R, seed=0)
    assert not c.clustered
    assert c.k == n
    assert np.array_equal(c.labels, np.arange(n))
    assert np.array_equal(c.representatives, np.arange(n))
    assert np.allclose(c.centers, R.reshape(n, 9))


def test_nine_alignments_are_clustered() -> None:
    assert Params().min_alignments_to_cluster == 9
    R, truth = _planted(3, 3, 0.05, seed=8)
    c = cluster_rotations(R, seed=0)
    assert c.clustered and c.k == 3
    assert _same_partition(c.labels, truth)


def test_identical_alignments() -> None:
    R = np.repeat(random_rotations(2, seed=9), [7, 5], axis=0)
    c = cluster_rotations(R, seed=0)
    assert c.k == 2
    assert c.sizes.tolist() == [7, 5]


def test_seeded_determinism() -> None:
    R, _ = _planted(4, 60, 0.2, seed=10)
    a = cluster_rotations(R, seed=42)
    b = cluster_rotations(R, seed=42)
    assert a.k == b.k
    assert np.array_equal(a.labels, b.labels)
    assert np.array_equal(a.representatives, b.representatives)
    assert np.array_equal(a.within_ss, b.within_ss)
    # another seed may take other k-means paths but finds the same clusters
    c = cluster_rotations(R, seed=43)
    assert c.k == a.k and _same_partition(c.labels, a.labels)


def test_project_to_so3() -> None:
    R, _ = _planted(2, 40, 0.2, seed=11)
    c = cluster_rotations(R, seed=0)
    M = project_to_so3(c.centers)
    assert M.shape == (c.k, 3, 3)
    assert np.allclose(np.einsum("kji,kjl->kil", M, M), np.eye(3), atol=1e-12)
    assert np.allclose(np.linalg.det(M), 1.0)
    # the projected mean sits inside its cluster: closer to every member than pi/2
    for j in range(c.k):
        assert rotation_angle_between(M[j], R[c.labels == j]).max() < np.pi / 2


def test_bad_shape() -> None:
    with pytest.raises(ValueError, match=r"\(n, 3, 3\)"):
        cluster_rotations(np.zeros((10, 9)))


def test_a_thousand_alignments_same_answer_for_every_seed() -> None:
    # speed is measured by benchmarks, not asserted here (CI machines differ)
    R, _ = _planted(3, [400, 350, 250], 0.1, seed=12)
    ks = {cluster_rotations(R, seed=s).k for s in range(3)}
    assert ks == {3}


# --------------------------------------------------------------------------- keyed draws (Params.keyed_draws)
def _keys(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Distinct (i, j, k) triangle keys, as the matched object triangles give."""
    T = np.random.default_rng(seed).choice(100_000, size=(n, 3), replace=False)
    return T[:, 0], T[:, 1], T[:, 2]


def test_keyed_draw_follows_the_kmeanspp_law() -> None:
    """The exponential race picks item i with probability w_i / sum(w): over 4,000 seeds the
    frequencies of 4 items weighted 1:2:3:4 are within 0.03 of 0.1, 0.2, 0.3, 0.4 (about 4 sigma)."""
    from graspmatch.cluster import KeyedDraw

    keys = (np.array([11, 22, 33, 44, 55]),)
    w = np.array([1.0, 2.0, 3.0, 4.0, 0.0])  # the last is a chosen centre already: never picked
    counts = np.bincount([KeyedDraw(s, keys).pick(3, 0, 1, w) for s in range(4000)], minlength=5)
    assert counts[4] == 0
    np.testing.assert_allclose(counts[:4] / 4000, [0.1, 0.2, 0.3, 0.4], atol=0.03)
    first = np.bincount([KeyedDraw(s, keys).pick(3, 0, 0, None) for s in range(4000)], minlength=5)
    np.testing.assert_allclose(first / 4000, 0.2, atol=0.03)  # the first centre: uniform


def test_keyed_draw_does_not_depend_on_positions_or_on_other_items() -> None:
    """An item's number depends on its key, not its position: shuffling the items or removing
    one that was not chosen keeps the choice, for every seed and choice tried."""
    from graspmatch.cluster import KeyedDraw

    n = 40
    keys = _keys(n)
    w = np.random.default_rng(1).random(n)
    perm = np.random.default_rng(2).permutation(n)
    for seed in range(30):
        for j in range(3):
            i = KeyedDraw(seed, keys).pick(5, 1, j, w)
            i_perm = KeyedDraw(seed, tuple(k[perm] for k in keys)).pick(5, 1, j, w[perm])
            assert perm[i_perm] == i
            drop = (i + 7) % n
            rest = np.delete(np.arange(n), drop)
            i_rest = KeyedDraw(seed, tuple(k[rest] for k in keys)).pick(5, 1, j, w[rest])
            assert rest[i_rest] == i


def test_keyed_clustering_same_partition_in_any_order_and_one_alignment_less() -> None:
    """With keys, the clustering of three planted clusters is the same partition whatever the
    order of the alignments, and with one alignment removed (the issue-11 flip: an alignment more
    or less on another CPU); the representatives stay the same alignments."""
    R, truth = _planted(3, 30, 0.08, seed=4)
    keys = _keys(len(R), seed=5)
    a = cluster_rotations(R, seed=0, keys=keys)
    assert a.k == 3 and _same_partition(a.labels, truth)
    perm = np.random.default_rng(6).permutation(len(R))
    b = cluster_rotations(R[perm], seed=0, keys=tuple(k[perm] for k in keys))
    assert _same_partition(a.labels[perm], b.labels)
    assert sorted(perm[b.representatives].tolist()) == sorted(a.representatives.tolist())
    rest = np.delete(np.arange(len(R)), 17)
    c = cluster_rotations(R[rest], seed=0, keys=tuple(k[rest] for k in keys))
    assert _same_partition(a.labels[rest], c.labels)
    assert set(rest[c.representatives].tolist()) == set(a.representatives.tolist())


def test_keys_must_match_the_alignments() -> None:
    R = random_rotations(12, seed=3)
    with pytest.raises(ValueError, match="keys must be integer arrays of shape"):
        cluster_rotations(R, keys=(np.arange(11),))
