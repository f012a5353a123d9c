"""Oriented points (area-unbiased sampling) and pair features (Fig. 4, Eq. 2)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh
from scipy import stats
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from graspmatch.features import (
    FeatureSet,
    feature_dist,
    hand_features,
    object_features,
    pair_features,
    scaled,
)
from graspmatch.objects import load_object, object_from_mesh
from graspmatch.params import CM, CM2, Params
from graspmatch.sampling import MIN_POINTS, OrientedPoints, sample_oriented_points
from helpers import DATA


@pytest.fixture(scope="module")
def ball():
    return object_from_mesh(trimesh.creation.icosphere(subdivisions=3, radius=0.04), name="ball")


# ---------------------------------------------------------------------------------------------
# sampling
# ---------------------------------------------------------------------------------------------


def unequal_triangles() -> trimesh.Trimesh:
    """Four separate right triangles with areas in the ratio 1 : 4 : 25 : 100."""
    verts, faces = [], []
    for k, leg in enumerate([0.01, 0.02, 0.05, 0.1]):
        o = np.array([0.3 * k, 0, 0])
        verts += [o, o + np.array([leg, 0, 0]), o + np.array([0, leg, 0])]
        faces.append([3 * k, 3 * k + 1, 3 * k + 2])
    return trimesh.Trimesh(np.array(verts), np.array(faces), process=False)


def test_sampling_is_area_unbiased() -> None:
    mesh = unequal_triangles()
    pts = sample_oriented_points(mesh, count=20000, seed=5)
    counts = np.bincount(pts.face, minlength=4)
    expected = len(pts) * mesh.area_faces / mesh.area
    chi2 = stats.chisquare(counts, expected)
    assert chi2.pvalue > 1e-3, (counts, expected)
    assert counts[0] > 0  # the smallest face (0.8 % of the area) is still sampled
    # uniform inside a triangle: the corner sub-triangle x + y < leg/2 holds a quarter of the area
    big = pts.points[pts.face == 3] - [0.9, 0, 0]
    frac = np.mean(big[:, 0] + big[:, 1] < 0.05)
    assert frac == pytest.approx(0.25, abs=0.02)
    # and all samples are inside their triangle (z = 0, x, y >= 0, x + y <= leg)
    assert np.allclose(big[:, 2], 0) and (big[:, :2] >= -1e-15).all()
    assert (big[:, 0] + big[:, 1] <= 0.1 + 1e-12).all()


def test_sampling_on_sphere(ball) -> None:
    pts = sample_oriented_points(ball, seed=0)
    # count = round(area x density): paper's 100 per cm^2
    assert len(pts) == round(ball.area_m2 * 100 / CM2)
    assert pts.area_m2 == pytest.approx(ball.area_m2)
    # on the surface, normals unit and outward
    assert np.abs(ball.signed_distance(pts.points).distance).max() < 1e-12
    np.testing.assert_allclose(np.linalg.norm(pts.normals, axis=1), 1.0, atol=1e-12)
    radial = pts.points / np.linalg.norm(pts.points, axis=1, keepdims=True)
    assert (np.einsum("ij,ij->i", pts.normals, radial) > 0.98).all()
    np.testing.assert_array_equal(pts.normals, ball.mesh.face_normals[pts.face])
    # smooth normals are closer to the true (radial) normal
    sm = sample_oriented_points(ball, seed=0, normals="smooth")
    np.testing.assert_array_equal(sm.points, pts.points)
    ang_face = np.arccos(np.clip(np.einsum("ij,ij->i", pts.normals, radial), -1, 1)).mean()
    ang_smooth = np.arccos(np.clip(np.einsum("ij,ij->i", sm.normals, radial), -1, 1)).mean()
    assert ang_smooth < 0.5 * ang_face


def test_sampling_seeded(ball) -> None:
    a = sample_oriented_points(ball, seed=7)
    b = sample_oriented_points(ball, seed=7)
    c = sample_oriented_points(ball, seed=8)
    np.testing.assert_array_equal(a.points, b.points)
    np.testing.assert_array_equal(a.face, b.face)
    assert not np.array_equal(a.points, c.points)


def test_sampling_face_mask_and_minimum(ball) -> None:
    mask = ball.mesh.triangles_center[:, 2] > 0.03
    pts = sample_oriented_points(ball, seed=1, face_mask=mask)
    assert mask[pts.face].all()
    assert pts.area_m2 == pytest.approx(ball.mesh.area_faces[mask].sum())
    assert len(pts) == max(round(pts.area_m2 / CM2 * 100), MIN_POINTS)
    tiny = sample_oriented_points(ball, density_per_m2=1.0, seed=1)
    assert len(tiny) == MIN_POINTS
    with pytest.raises(ValueError, match="face_mask"):
        sample_oriented_points(ball, face_mask=mask[:-1])


# ---------------------------------------------------------------------------------------------
# pair features: hand-computed cases
# ---------------------------------------------------------------------------------------------


def test_antipodal_points_on_sphere() -> None:
    r = 0.04
    f = hand_features([[0, 0, r], [0, 0, -r]], [[0, 0, 1], [0, 0, -1]])
    # outward normals point away from the other point: theta = pi for both
    np.testing.assert_allclose(f.values, [[2 * r, math.pi, math.pi]], atol=1e-15)


def test_points_on_a_plane_and_a_convex_pair() -> None:
    f = hand_features([[0, 0, 0], [0.03, 0.04, 0]], [[0, 0, 1], [0, 0, 1]])
    np.testing.assert_allclose(f.values, [[0.05, math.pi / 2, math.pi / 2]], atol=1e-15)
    # two points 90 deg apart on a circle of radius r: chord sqrt(2) r, each normal 135 deg from
    # the chord direction toward the other point
    r = 0.05
    f = hand_features([[r, 0, 0], [0, r, 0]], [[1, 0, 0], [0, 1, 0]])
    np.testing.assert_allclose(f.values, [[math.sqrt(2) * r, 3 * math.pi / 4, 3 * math.pi / 4]],
                               atol=1e-15)


def test_asymmetric_pair_canonical_order() -> None:
    # p0 at origin with normal toward p1 (theta = 0); p1 with normal along +z (theta = pi/2)
    P = np.array([[0.0, 0, 0], [0.02, 0, 0]])
    N = np.array([[1.0, 0, 0], [0, 0, 1]])
    f = pair_features(P, N, [0], [1])
    g = pair_features(P, N, [1], [0])
    np.testing.assert_allclose(f.values, [[0.02, 0.0, math.pi / 2]], atol=1e-15)
    np.testing.assert_array_equal(f.values, g.values)
    assert f.i.tolist() == g.i.tolist() == [0]  # i carries theta1 (the smaller angle)
    assert f.j.tolist() == g.j.tolist() == [1]
    # normals need not be unit; a tilted normal gives the exact angle
    f = pair_features(P, np.array([[3.0, 3.0, 0], [0, 0, 5]]), [0], [1])
    np.testing.assert_allclose(f.values, [[0.02, math.pi / 4, math.pi / 2]], atol=1e-15)


def test_angles_accurate_near_zero() -> None:
    t = 1e-9
    f = pair_features(np.array([[0.0, 0, 0], [0.01, 0, 0]]),
                      np.array([[math.cos(t), math.sin(t), 0], [-1.0, 0, 0]]), [0], [1])
    assert f.values[0, 1] == pytest.approx(0.0, abs=1e-15)
    assert f.values[0, 2] == pytest.approx(t, rel=1e-6)  # arccos would lose this entirely


def test_coincident_points() -> None:
    f = pair_features(np.zeros((2, 3)), np.array([[0, 0, 1.0], [1.0, 0, 0]]), [0], [1])
    np.testing.assert_allclose(f.values, [[0.0, math.pi / 2, math.pi / 2]])


def test_symmetry_and_rigid_invariance() -> None:
    rng = np.random.default_rng(2)
    P = rng.normal(size=(50, 3)) * 0.05
    N = rng.normal(size=(50, 3))
    N /= np.linalg.norm(N, axis=1, keepdims=True)
    i, j = np.triu_indices(50, 1)
    a = pair_features(P, N, i, j)
    b = pair_features(P, N, j, i)
    np.testing.assert_array_equal(a.values, b.values)
    np.testing.assert_array_equal(a.i, b.i)
    assert (a.values[:, 1] <= a.values[:, 2]).all()
    # i is the point whose normal makes theta1 with the direction toward j
    u = P[a.j] - P[a.i]
    cos1 = np.einsum("ij,ij->i", N[a.i], u) / np.linalg.norm(u, axis=1)
    np.testing.assert_allclose(np.cos(a.values[:, 1]), cos1, atol=1e-12)
    # invariant under rotation and translation
    R = Rotation.from_rotvec([0.3, -1.1, 0.7]).as_matrix()
    c = pair_features(P @ R.T + [0.1, 0.2, -0.3], N @ R.T, i, j)
    np.testing.assert_allclose(c.values, a.values, atol=1e-12)


def test_hand_features_all_pairs() -> None:
    P = np.random.default_rng(0).normal(size=(7, 3))
    f = hand_features(P, P)
    assert len(f) == 21
    assert {tuple(sorted(p)) for p in zip(f.i, f.j, strict=True)} == {
        (a, b) for a in range(7) for b in range(a + 1, 7)}
    assert len(hand_features(P[:1], P[:1])) == 0
    assert hand_features(P[:1], P[:1]).values.shape == (0, 3)


# ---------------------------------------------------------------------------------------------
# Dist (Eq. 2)
# ---------------------------------------------------------------------------------------------


def test_feature_dist_formula() -> None:
    a = np.array([0.03, 0.2, 0.5])
    b = np.array([0.01, 0.1, 0.9])
    alpha = 0.01
    expected = math.sqrt(0.02**2 + alpha**2 * 0.1**2 + alpha**2 * 0.4**2)
    assert feature_dist(a, b, alpha) == pytest.approx(expected, rel=1e-14)
    assert float(np.linalg.norm(scaled(a, alpha) - scaled(b, alpha))) == pytest.approx(expected)
    # default alpha is the paper's 1 cm/rad
    assert Params().alpha_m_per_rad == pytest.approx(CM)
    assert feature_dist(a, b) == pytest.approx(expected)
    # 1 rad of angle difference costs as much as 1 cm of distance
    assert feature_dist([0, 1.0, 0], [0, 0, 0]) == pytest.approx(feature_dist([0.01, 0, 0],
                                                                              [0, 0, 0]))
    # broadcasting: (k, 3) against (3,) and (k, 1, 3) against (m, 3)
    A = np.random.default_rng(0).random((4, 3))
    assert feature_dist(A, b).shape == (4,)
    assert feature_dist(A[:, None, :], A[None, :2, :]).shape == (4, 2)


def test_kdtree_on_scaled_features_finds_dist_nearest() -> None:
    rng = np.random.default_rng(1)
    Q = np.column_stack([rng.random(2000) * 0.1, rng.random((2000, 2)) * math.pi])
    Pk = np.column_stack([rng.random(30) * 0.1, rng.random((30, 2)) * math.pi])
    fs = FeatureSet(Q, np.zeros(2000, np.int64), np.ones(2000, np.int64))
    dist, idx = cKDTree(fs.scaled()).query(scaled(Pk))
    brute = feature_dist(Pk[:, None, :], Q[None, :, :])
    np.testing.assert_array_equal(idx, brute.argmin(axis=1))
    np.testing.assert_allclose(dist, brute.min(axis=1), rtol=1e-12)


# ---------------------------------------------------------------------------------------------
# object features
# ---------------------------------------------------------------------------------------------


def test_object_features_count_unbiased_and_seeded(ball) -> None:
    pts = sample_oriented_points(ball, seed=0)
    f = object_features(pts, seed=3)
    assert len(f) == round(pts.area_m2 * 1000 / CM2)  # paper: 1000 per cm^2
    assert (f.i != f.j).all()
    assert f.i.min() >= 0 and max(f.i.max(), f.j.max()) < len(pts)
    # every point equally likely to take part (each pair uses two distinct points)
    use = np.bincount(np.concatenate([f.i, f.j]), minlength=len(pts))
    assert stats.chisquare(use).pvalue > 1e-3
    # the features are those of their pairs
    np.testing.assert_array_equal(f.values, pair_features(pts.points, pts.normals, f.i, f.j).values)
    g = object_features(pts, seed=3)
    np.testing.assert_array_equal(f.values, g.values)
    assert not np.array_equal(f.i, object_features(pts, seed=4).i)
    assert len(object_features(pts, 100)) == 100


def test_object_features_of_exact_sphere() -> None:
    # points exactly on a sphere of radius r with radial normals: cos(theta1) = cos(theta2) =
    # -d / 2r for every pair (theta = pi/2 + asin(d / 2r))
    r = 0.04
    u = np.random.default_rng(4).normal(size=(3000, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    pts = OrientedPoints(r * u, u, np.zeros(3000, np.int64), 4 * math.pi * r * r)
    f = object_features(pts, 20000, seed=0)
    d = f.values[:, 0]
    np.testing.assert_allclose(np.cos(f.values[:, 1]), -d / (2 * r), atol=1e-12)
    np.testing.assert_allclose(np.cos(f.values[:, 2]), -d / (2 * r), atol=1e-12)
    # chord lengths of uniform points on a sphere have density d / 2r^2 on [0, 2r] (Osada's D2
    # of a sphere), so (d / 2r)^2 is uniform on [0, 1]
    assert stats.kstest((d / (2 * r)) ** 2, "uniform").pvalue > 1e-3


def test_object_features_errors() -> None:
    one = OrientedPoints(np.zeros((1, 3)), np.ones((1, 3)), np.zeros(1, np.int64), 1e-4)
    with pytest.raises(ValueError, match="at least 2"):
        object_features(one)


def test_mustard_bottle_paper_densities() -> None:
    p = DATA / "ycb" / "006_mustard_bottle.ply"
    if not p.exists():
        pytest.skip(f"{p} is absent (the shared real-data folder is not part of a fresh clone)")
    obj = load_object(p, units="m")
    pts = sample_oriented_points(obj, seed=0)
    f = object_features(pts, seed=0)
    assert obj.area_m2 * 1e4 == pytest.approx(455, rel=0.01)  # cm^2
    assert len(pts) == round(obj.area_m2 * 1e6) and len(f) == round(obj.area_m2 * 1e7)
    # normals outward: points pushed along them leave the bottle
    out = obj.signed_distance(pts.points[:2000] + 1e-4 * pts.normals[:2000]).distance
    assert (out > 0).mean() > 0.999
    assert f.values[:, 0].max() < np.linalg.norm(obj.extents_m) + 1e-9
