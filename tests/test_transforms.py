"""SE(3) helpers and rigid fits: round trips, known answers, optimality, no reflections."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from graspmatch.transforms import (
    apply_T,
    exp_so3,
    invert_T,
    is_rigid,
    make_T,
    random_rotation,
    random_rotations,
    rigid_fit,
    rigid_fit_oriented,
    rotate,
    rotation_angle_between,
)


def _random_T(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return make_T(random_rotation(rng), rng.uniform(-0.5, 0.5, 3))


# --------------------------------------------------------------------------- basic SE(3)
def test_make_invert_apply_round_trip() -> None:
    T = _random_T(1)
    p = np.random.default_rng(2).normal(size=(20, 3))
    assert np.allclose(invert_T(T) @ T, np.eye(4), atol=1e-12)
    assert np.allclose(apply_T(invert_T(T), apply_T(T, p)), p, atol=1e-12)
    # a single point keeps its shape and agrees with the homogeneous product
    assert apply_T(T, p[0]).shape == (3,)
    assert np.allclose(apply_T(T, p[0]), (T @ np.append(p[0], 1.0))[:3])
    # directions ignore the translation
    assert np.allclose(rotate(T, p), p @ T[:3, :3].T)
    assert np.allclose(rotate(T[:3, :3], p), rotate(T, p))


def test_make_T_checks_shapes() -> None:
    with pytest.raises(ValueError, match=r"\(3, 3\)"):
        make_T(np.eye(4))
    with pytest.raises(ValueError, match=r"\(3,\)"):
        make_T(np.eye(3), np.zeros(4))


def test_is_rigid() -> None:
    T = _random_T(3)
    assert is_rigid(T)
    M = T.copy()
    M[:3, :3] = M[:3, :3] @ np.diag([1.0, 1.0, -1.0])  # a reflection
    assert not is_rigid(M)
    S = T.copy()
    S[:3, :3] *= 1.01  # a scale
    assert not is_rigid(S)
    B = T.copy()
    B[3, 0] = 0.1  # not affine
    assert not is_rigid(B)
    assert not is_rigid(np.eye(3))
    N = T.copy()
    N[0, 3] = np.nan
    assert not is_rigid(N)
    # tolerance is honoured
    P = T.copy()
    P[:3, :3] = exp_so3([1e-3, 0, 0]) @ P[:3, :3] + 1e-7
    assert is_rigid(P, tol=1e-5) and not is_rigid(P, tol=1e-9)


# --------------------------------------------------------------------------- SO(3)
def test_random_rotations_are_proper_seeded_and_uniform() -> None:
    R = random_rotations(20000, seed=5)
    assert np.allclose(np.einsum("nji,njk->nik", R, R), np.eye(3), atol=1e-12)
    assert np.allclose(np.linalg.det(R), 1.0, atol=1e-12)
    assert np.array_equal(R[:10], random_rotations(10, seed=5))
    assert not np.allclose(random_rotation(5), random_rotation(6))
    # Haar measure: E[R] = 0, and the angle has density (1 - cos a) / pi, mean pi/2 + 2/pi
    assert np.abs(R.mean(axis=0)).max() < 0.02
    ang = rotation_angle_between(np.eye(3), R)
    assert abs(ang.mean() - (np.pi / 2 + 2 / np.pi)) < 0.02


def test_exp_so3_matches_scipy() -> None:
    rng = np.random.default_rng(7)
    for w in [*rng.normal(size=(5, 3)), np.array([1e-10, -2e-10, 0.0]), np.zeros(3)]:
        assert np.allclose(exp_so3(w), Rotation.from_rotvec(w).as_matrix(), atol=1e-12)


@pytest.mark.parametrize("angle", [0.0, 1e-7, 0.3, 2.0, np.pi - 1e-7, np.pi])
def test_rotation_angle_between_known_angles(angle: float) -> None:
    rng = np.random.default_rng(8)
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    R1 = random_rotation(9)
    R2 = R1 @ exp_so3(angle * axis)
    assert rotation_angle_between(R1, R2) == pytest.approx(angle, abs=1e-9)
    assert rotation_angle_between(R2, R1) == pytest.approx(angle, abs=1e-9)


def test_rotation_angle_between_broadcasts() -> None:
    R = random_rotations(6, seed=1)
    a = rotation_angle_between(R, R[::-1])
    assert a.shape == (6,)
    assert a[0] == pytest.approx(rotation_angle_between(R[0], R[-1]))


# --------------------------------------------------------------------------- rigid fit
@pytest.mark.parametrize("seed", range(5))
def test_rigid_fit_recovers_known_transform_exactly(seed: int) -> None:
    rng = np.random.default_rng(seed)
    T = _random_T(seed + 100)
    src = rng.uniform(-0.1, 0.1, size=(int(rng.integers(3, 40)), 3))
    fit = rigid_fit(src, apply_T(T, src))
    assert np.allclose(fit.T, T, atol=1e-10)
    assert fit.rms < 1e-12
    assert is_rigid(fit.T, 1e-12)


def test_rigid_fit_with_noise_is_close() -> None:
    rng = np.random.default_rng(11)
    T = _random_T(12)
    src = rng.uniform(-0.1, 0.1, size=(200, 3))
    sigma = 1e-3
    dst = apply_T(T, src) + rng.normal(scale=sigma, size=src.shape)
    fit = rigid_fit(src, dst)
    assert rotation_angle_between(fit.T[:3, :3], T[:3, :3]) < 5e-3
    assert np.linalg.norm(fit.T[:3, 3] - T[:3, 3]) < 5e-4
    # RMS of 3-D isotropic noise is sqrt(3) sigma (slightly less after fitting 6 parameters)
    assert fit.rms == pytest.approx(np.sqrt(3) * sigma, rel=0.1)


def test_rigid_fit_is_a_least_squares_minimum() -> None:
    rng = np.random.default_rng(13)
    src = rng.normal(size=(15, 3)) * 0.05
    dst = rng.normal(size=(15, 3)) * 0.05  # no exact answer
    w = rng.uniform(0.1, 2.0, 15)
    fit = rigid_fit(src, dst, w)

    def cost(T: np.ndarray) -> float:
        r = apply_T(T, src) - dst
        return float(np.sum(w * np.sum(r * r, axis=1)))

    c0 = cost(fit.T)
    assert fit.rms == pytest.approx(np.sqrt(c0 / w.sum()))
    for _ in range(200):
        d = make_T(exp_so3(rng.normal(scale=0.05, size=3)), rng.normal(scale=0.005, size=3))
        assert cost(d @ fit.T) >= c0 - 1e-12


def test_rigid_fit_never_returns_a_reflection() -> None:
    rng = np.random.default_rng(14)
    src = rng.normal(size=(10, 3))
    mirrored = src * np.array([1.0, 1.0, -1.0])  # best orthogonal map is a reflection
    fit = rigid_fit(src, mirrored)
    assert np.linalg.det(fit.T[:3, :3]) == pytest.approx(1.0)
    assert is_rigid(fit.T)
    # planar input (a degenerate cross-covariance) also stays proper
    planar = src.copy()
    planar[:, 2] = 0.0
    T = _random_T(15)
    fit2 = rigid_fit(planar, apply_T(T, planar))
    assert np.allclose(fit2.T, T, atol=1e-9)


def test_rigid_fit_weights() -> None:
    rng = np.random.default_rng(16)
    T = _random_T(17)
    src = rng.normal(size=(8, 3)) * 0.05
    dst = apply_T(T, src)
    dst[0] += 1.0  # a gross outlier with zero weight is ignored
    w = np.ones(8)
    w[0] = 0.0
    assert np.allclose(rigid_fit(src, dst, w).T, T, atol=1e-10)
    assert not np.allclose(rigid_fit(src, dst).T, T, atol=1e-3)
    with pytest.raises(ValueError, match="weights"):
        rigid_fit(src, dst, -w)
    with pytest.raises(ValueError, match="equal shape"):
        rigid_fit(src, dst[:5])


# --------------------------------------------------------------------------- oriented fit
def test_rigid_fit_oriented_recovers_triangle_transform() -> None:
    rng = np.random.default_rng(18)
    T = _random_T(19)
    p = rng.normal(size=(3, 3)) * 0.04  # an alignment triangle
    n = rng.normal(size=(3, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    fit = rigid_fit_oriented(p, n, apply_T(T, p), rotate(T, n), normal_weight_m=0.01)
    assert np.allclose(fit.T, T, atol=1e-10)
    assert fit.rms < 1e-12 and fit.normal_rms_rad < 1e-6


def test_rigid_fit_oriented_two_points_fix_the_rotation() -> None:
    # two points alone leave the spin about their line free; their normals pin it
    T = _random_T(21)
    p = np.array([[0.0, 0.0, 0.0], [0.05, 0.0, 0.0]])
    n = np.array([[0.0, 1.0, 0.0], [0.0, 0.6, 0.8]])
    fit = rigid_fit_oriented(p, n, apply_T(T, p), rotate(T, n), normal_weight_m=0.01)
    assert np.allclose(fit.T, T, atol=1e-10)


def test_rigid_fit_oriented_minimises_the_stated_objective() -> None:
    rng = np.random.default_rng(22)
    p, q = rng.normal(size=(2, 5, 3)) * 0.03
    n, m = rng.normal(size=(2, 5, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    m /= np.linalg.norm(m, axis=1, keepdims=True)
    L = 0.02
    fit = rigid_fit_oriented(p, n, q, m, normal_weight_m=L)

    def cost(T: np.ndarray) -> float:
        return float(np.sum((apply_T(T, p) - q) ** 2) + L**2 * np.sum((rotate(T, n) - m) ** 2))

    c0 = cost(fit.T)
    for _ in range(200):
        d = make_T(exp_so3(rng.normal(scale=0.05, size=3)), rng.normal(scale=0.003, size=3))
        assert cost(d @ fit.T) >= c0 - 1e-12
    # translation is decided by the points: centroids coincide after the fit
    assert np.allclose(apply_T(fit.T, p).mean(axis=0), q.mean(axis=0), atol=1e-12)
    # L = 0 is the points-only fit
    assert np.allclose(rigid_fit_oriented(p, n, q, m, 0.0).T, rigid_fit(p, q).T, atol=1e-12)
