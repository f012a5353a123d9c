"""Pose alignment and pruning (Sec. III-C.1, III-C.2, footnote 2): triangles, fits, pruning."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from graspmatch.align import (
    DistanceBound,
    align_pose,
    fit_triangles,
    index_points,
    match_fast,
    match_paper,
    pose_triangle,
    triangle_descriptors,
)
from graspmatch.align.pruning import _contact_check
from graspmatch.database.store import load_database
from graspmatch.features import FeatureSet, object_features
from graspmatch.hand.model import HandModel
from graspmatch.objects import object_from_mesh
from graspmatch.params import Params
from graspmatch.sampling import OrientedPoints, sample_oriented_points
from graspmatch.transforms import (
    apply_T,
    make_T,
    random_rotation,
    rigid_fit_oriented,
    rotate,
    rotation_angle_between,
)

FAST = Params(mode="fast")
PAPER = Params(mode="paper")


@pytest.fixture(scope="module")
def db():
    return load_database()


def _moved(db, name: str, seed: int):
    """A record, its object moved by a known random rigid transform T (query <- database)."""
    rec = db.record(name)
    obj = db.object(rec)
    rng = np.random.default_rng(seed)
    T = make_T(random_rotation(rng), rng.uniform(-0.1, 0.1, 3))
    mesh = obj.mesh.copy()
    mesh.apply_transform(T)
    return rec, object_from_mesh(mesh, name=f"{name}_moved"), T


@pytest.fixture(scope="module")
def coke(db):
    """The coke bottle pose, its own object unmoved, points and features at the paper's densities."""
    rec = db.record("coke_bottle")
    obj = db.object(rec)
    pts = sample_oriented_points(obj, seed=0)
    return rec, obj, pts, object_features(pts, seed=1)


# --------------------------------------------------------------------------- triangles
def test_triangle_descriptor_known_values_and_mirror() -> None:
    # right triangle in the z = 0 plane, counter-clockwise seen from +z: n_f = +z
    P = np.array([[0.0, 0.0, 0.0], [0.03, 0.0, 0.0], [0.0, 0.04, 0.0]])
    tilt = math.radians(30.0)
    N = np.array([[0.0, 0.0, 1.0], [math.sin(tilt), 0.0, math.cos(tilt)], [1.0, 0.0, 0.0]])
    e, g = triangle_descriptors(P, N)
    np.testing.assert_allclose(e, [0.03, 0.05, 0.04], atol=1e-12)
    np.testing.assert_allclose(g, [0.0, tilt, math.pi / 2], atol=1e-7)
    # the same triangle after a rotation: same descriptor
    R = random_rotation(3)
    e2, g2 = triangle_descriptors(P @ R.T, N @ R.T)
    np.testing.assert_allclose(e2, e, atol=1e-12)
    np.testing.assert_allclose(g2, g, atol=1e-7)
    # its mirror image (no rotation produces it): gammas become pi - gamma
    M = np.diag([1.0, 1.0, -1.0])
    _, g3 = triangle_descriptors(P @ M, N @ M)
    np.testing.assert_allclose(g3, math.pi - g, atol=1e-7)
    # a degenerate triangle has no normal
    _, g4 = triangle_descriptors(np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0.0]]), N)
    assert np.isnan(g4).all()


def test_pose_triangle_is_the_records_triangle(coke) -> None:
    rec = coke[0]
    tri = pose_triangle(rec)
    assert tuple(tri.ids) == rec.triangle()
    np.testing.assert_allclose(tri.points, rec.contact_positions[tri.index])
    # edges of the built-in coke bottle triangle (about 9, 6, 9.5 cm)
    assert 0.04 < tri.edges.min() and tri.edges.max() < 0.12
    assert np.all((tri.gammas >= 0) & (tri.gammas <= math.pi))


def test_paper_and_fast_matches_pass_the_match_test(coke) -> None:
    rec, _, pts, feats = coke
    tri = pose_triangle(rec)
    p_matches, n_tested = match_paper(pts, feats, tri, PAPER)
    assert n_tested == 6 * len(feats)
    fs = match_fast(index_points(pts, FAST), tri, FAST, n_features=len(feats))
    for M in (p_matches, fs.matches):
        assert len(M) > 20
        e, g = triangle_descriptors(pts.points[M], pts.normals[M])
        assert np.abs(e - tri.edges).max() <= FAST.triangle_edge_tol_m + 1e-12
        assert np.abs(g - tri.gammas).max() <= FAST.triangle_angle_tol_rad + 1e-12
    # fast mode: each (triangle, vertex order) once
    assert len(np.unique(fs.matches, axis=0)) == len(fs.matches)
    # its estimate of paper mode's matches is close to what paper mode found (a factor 2)
    assert 0.5 * len(p_matches) < fs.paper_expected < 2.0 * len(p_matches)


def test_fast_search_is_exhaustive_on_a_small_point_set(coke) -> None:
    """Without thinning and with every point a hub, fast mode finds exactly the matching ordered
    triples that brute force over all n^3 finds (the angle prefilter loses nothing)."""
    rec, obj, _, _ = coke
    pts = sample_oriented_points(obj, count=110, seed=4)
    tri = pose_triangle(rec)
    idx = index_points(pts, FAST, grid_m=1e-6)
    assert len(idx.grid) == len(pts)
    fs = match_fast(idx, tri, FAST, n_features=1, min_matches=0, max_tests=10**9, max_hubs=10**6)
    assert fs.fraction == 1.0
    n = len(pts)
    trip = np.indices((n, n, n)).reshape(3, -1).T
    trip = trip[(trip[:, 0] != trip[:, 1]) & (trip[:, 1] != trip[:, 2]) & (trip[:, 0] != trip[:, 2])]
    e, g = triangle_descriptors(pts.points[trip], pts.normals[trip])
    ok = np.all(np.abs(e - tri.edges) <= FAST.triangle_edge_tol_m, axis=1)
    ok &= np.all(np.abs(g - tri.gammas) <= FAST.triangle_angle_tol_rad, axis=1)
    brute = {tuple(t) for t in trip[ok]}
    assert len(brute) > 50
    assert {tuple(t) for t in fs.matches} == brute


# --------------------------------------------------------------------------- rigid fit
def test_batched_fit_equals_rigid_fit_oriented() -> None:
    rng = np.random.default_rng(0)
    src = rng.normal(size=(3, 3)) * 0.05
    nsrc = rng.normal(size=(3, 3))
    nsrc /= np.linalg.norm(nsrc, axis=1, keepdims=True)
    dst = rng.normal(size=(6, 3, 3)) * 0.05
    ndst = rng.normal(size=(6, 3, 3))
    ndst /= np.linalg.norm(ndst, axis=2, keepdims=True)
    T = fit_triangles(src, nsrc, dst, ndst, 0.01)
    for k in range(6):
        ref = rigid_fit_oriented(src, nsrc, dst[k], ndst[k], normal_weight_m=0.01).T
        np.testing.assert_allclose(T[k], ref, atol=1e-10)
        assert abs(np.linalg.det(T[k, :3, :3]) - 1.0) < 1e-10


def test_batched_fit_recovers_a_known_transform() -> None:
    rng = np.random.default_rng(1)
    src = rng.normal(size=(3, 3)) * 0.05
    nsrc = rng.normal(size=(3, 3))
    nsrc /= np.linalg.norm(nsrc, axis=1, keepdims=True)
    Ts = np.stack([make_T(random_rotation(rng), rng.uniform(-0.2, 0.2, 3)) for _ in range(4)])
    dst = np.stack([apply_T(T, src) for T in Ts])
    ndst = np.stack([rotate(T, nsrc) for T in Ts])
    np.testing.assert_allclose(fit_triangles(src, nsrc, dst, ndst, 0.01), Ts, atol=1e-10)


# --------------------------------------------------------------------------- alignment
@pytest.mark.parametrize("mode", ["fast", "paper"])
def test_recovers_the_pose_exactly_when_its_contacts_are_the_points(db, mode) -> None:
    """Points = the moved pose's own contacts: the true triangle is among the candidates, so one
    valid alignment is the known transform (to rounding)."""
    rec, q, T = _moved(db, "mouse", seed=7)
    pts = OrientedPoints(
        apply_T(T, rec.contact_positions),
        rotate(T, rec.contact_normals),
        np.zeros(len(rec.contacts), dtype=np.int64),
        1e-4,
    )
    # paper mode: every ordered contact pair 20 times, each with its own random third point
    m = len(pts)
    i, j = (a.ravel() for a in np.meshgrid(np.arange(m), np.arange(m)))
    keep = i != j
    feats = FeatureSet(np.zeros((20 * keep.sum(), 3)), np.tile(i[keep], 20), np.tile(j[keep], 20))
    params = Params(mode=mode)
    res = align_pose(
        rec, q, pts, feats, params, hand=HandModel(rec.hand.params()), index=index_points(pts, params, grid_m=1e-6)
    )
    truth = T @ rec.T
    ang = rotation_angle_between(res.T_object_hand[:, :3, :3], truth[:3, :3])
    dt = np.linalg.norm(res.T_object_hand[:, :3, 3] - truth[:3, 3], axis=1)
    assert res.n_valid >= 1
    k = int(np.argmin(dt))
    assert dt[k] < 1e-9 and ang[k] < 1e-7
    np.testing.assert_allclose(res.contact_distance[k], 0.0, atol=1e-9)
    assert res.max_penetration[k] < 2e-3  # the built-in grasps touch within ~1 mm


def test_fast_mode_recovers_a_pose_on_its_moved_object(db) -> None:
    """Dense paper-density points on the grasped part of the moved object: a valid alignment
    lies within a few mm and degrees of the truth."""
    rec, q, T = _moved(db, "coke_bottle", seed=5)
    allpts = sample_oriented_points(q, seed=0)
    d, _ = cKDTree(apply_T(T, rec.contact_positions)).query(allpts.points)
    pts = allpts.subset(d < 0.015)  # the grasped region: within 1.5 cm of a contact
    res = align_pose(rec, q, pts, None, FAST, hand=HandModel(rec.hand.params()), max_candidates=4000)
    truth = T @ rec.T
    ang = np.degrees(rotation_angle_between(res.T_object_hand[:, :3, :3], truth[:3, :3]))
    dt = np.linalg.norm(res.T_object_hand[:, :3, 3] - truth[:3, 3], axis=1)
    k = int(np.argmin(ang + 1e3 * dt))  # 1 degree ~ 1 mm
    assert res.n_valid > 100
    assert ang[k] < 5.0 and dt[k] < 0.008, (ang[k], dt[k])  # measured: 1.5-2.3 deg, 3-4 mm


@pytest.mark.parametrize("mode", ["fast", "paper"])
def test_rejects_a_pose_on_an_object_far_too_small(db, mode) -> None:
    rec = db.record("softball")  # triangle edges 8-10 cm
    tiny = object_from_mesh(trimesh.creation.icosphere(subdivisions=3, radius=0.015))
    pts = sample_oriented_points(tiny, seed=0)
    res = align_pose(rec, tiny, pts, object_features(pts, seed=1), Params(mode=mode), hand=HandModel())
    assert res.n_triangles_tested > 0 or mode == "fast"
    assert res.n_triangle_matches == 0
    assert res.n_valid == 0 and res.T_object_hand.shape == (0, 4, 4)
    assert res.contact_distance.shape == (0, len(rec.contacts))


def test_valid_alignments_meet_every_threshold(coke) -> None:
    rec, obj, pts, feats = coke
    hand = HandModel(rec.hand.params())
    res = align_pose(rec, obj, pts, feats, PAPER, hand=hand)
    assert res.n_candidates == res.n_triangle_matches > res.n_after_contact_check >= res.n_valid > 10
    assert res.contact_distance.max() <= PAPER.contact_distance_tol_m
    assert res.contact_normal_angle.max() <= PAPER.contact_normal_tol_rad + 1e-9
    # max penetration recomputed from the 38 points and the exact signed distance
    P = np.einsum("nij,kj->nki", res.T_object_hand[:, :3, :3], hand.contact_positions(rec.q))
    P += res.T_object_hand[:, None, :3, 3]
    sd = obj.signed_distance(P.reshape(-1, 3)).distance.reshape(res.n_valid, 38)
    np.testing.assert_allclose(res.max_penetration, np.maximum(-sd.min(axis=1), 0.0), atol=1e-12)
    assert res.max_penetration.max() <= PAPER.max_penetration_m
    # the carried contacts are the record's contacts moved by T_fit
    np.testing.assert_allclose(res.contact_positions[0], apply_T(res.T_fit[0], rec.contact_positions), atol=1e-12)
    np.testing.assert_allclose(res.T_object_hand, res.T_fit @ rec.T, atol=1e-12)
    # exact signed distances of the contacts, reused from the collision query
    np.testing.assert_allclose(
        res.contact_signed_distance.ravel(),
        obj.signed_distance(res.contact_positions.reshape(-1, 3)).distance,
        atol=1e-12,
    )


def test_contact_check_equals_brute_force(coke) -> None:
    rec, _, allpts, _ = coke
    pts = allpts.subset(np.arange(0, len(allpts), 8))  # 5000 points keep brute force quick
    rng = np.random.default_rng(2)
    # transforms near the identity (many pass) and farther off (many fail)
    Ts = np.stack(
        [make_T(random_rotation(rng) if k % 3 == 0 else np.eye(3), rng.normal(scale=0.006, size=3)) for k in range(60)]
    )
    C, Cn = rec.contact_positions, rec.contact_normals
    tree = cKDTree(pts.points)
    order = np.arange(len(C))[::-1]
    got = _contact_check(tree, pts, C, Cn, Ts, FAST, order)
    got_bounded = _contact_check(tree, pts, C, Cn, Ts, FAST, order, DistanceBound.build(pts.points))
    want = []
    for T in Ts:
        y, yn = apply_T(T, C), rotate(T, Cn)
        D = np.linalg.norm(y[:, None, :] - pts.points[None, :, :], axis=2)
        nn = D.argmin(axis=1)
        ok = D.min(axis=1) <= FAST.contact_distance_tol_m
        ok &= np.einsum("ij,ij->i", yn, pts.normals[nn]) >= math.cos(FAST.contact_normal_tol_rad)
        want.append(ok.all())
    assert 5 < sum(want) < 55
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(got_bounded, want)
    # many candidates: the contacts are reordered by a sample's failures and times; any order
    # and any sample give the same answer
    import graspmatch.align.pruning as pruning

    bound = DistanceBound.build(pts.points)
    for sample, at_least in ((16, 10), (pruning.CONTACT_ORDER_SAMPLE, 0)):
        with pytest.MonkeyPatch.context() as mp:
            mp.setattr(pruning, "CONTACT_ORDER_SAMPLE", sample)
            mp.setattr(pruning, "CONTACT_ORDER_MIN_CANDIDATES", at_least)
            for o in (order, np.arange(len(C)), rng.permutation(len(C))):
                np.testing.assert_array_equal(_contact_check(tree, pts, C, Cn, Ts, FAST, o), want)
                np.testing.assert_array_equal(_contact_check(tree, pts, C, Cn, Ts, FAST, o, bound), want)


def test_distance_bound_is_a_lower_bound(coke) -> None:
    pts = coke[2]
    bound = DistanceBound.build(pts.points)
    rng = np.random.default_rng(8)
    lo, hi = pts.points.min(axis=0) - 0.05, pts.points.max(axis=0) + 0.05
    Y = rng.uniform(lo, hi, size=(20000, 3))
    Y[:5000] = pts.points[rng.integers(0, len(pts), 5000)] + rng.normal(scale=0.01, size=(5000, 3))
    true, _ = cKDTree(pts.points).query(Y)
    lb = bound(Y)
    assert np.all(lb <= true + 1e-9)
    # and it is useful: tight to within a few voxel diagonals, rejecting most far points
    assert np.median(true - lb) < 4 * bound.h
    far = true > 0.02
    assert np.mean(lb[far] > 0.01) > 0.9


def test_collision_threshold_prunes(coke) -> None:
    rec, obj, pts, feats = coke
    strict = PAPER.with_(max_penetration_m=1e-4)  # the built-in grasp itself sinks ~0.7 mm
    res = align_pose(rec, obj, pts, feats, strict, hand=HandModel(rec.hand.params()))
    assert res.n_after_contact_check > 10 and res.n_valid < res.n_after_contact_check
    assert np.all(res.max_penetration <= 1e-4)


@pytest.mark.parametrize("name", ["coke_bottle", "phone"])
def test_fast_finds_at_least_as_many_valid_alignments_as_paper(db, name) -> None:
    rec = db.record(name)
    obj = db.object(rec)
    pts = sample_oriented_points(obj, seed=0)
    feats = object_features(pts, seed=1)
    hand = HandModel(rec.hand.params())
    idx = index_points(pts, FAST)
    fast = align_pose(rec, obj, pts, feats, FAST, hand=hand, index=idx)
    paper = align_pose(rec, obj, pts, feats, PAPER, hand=hand, index=idx)
    assert paper.n_valid > 0
    assert fast.n_valid >= paper.n_valid, (fast.stage_counts(), paper.stage_counts())


@pytest.mark.parametrize("mode", ["fast", "paper"])
def test_seeded_determinism(coke, mode) -> None:
    rec, obj, pts, feats = coke
    hand = HandModel(rec.hand.params())
    a = align_pose(rec, obj, pts, feats, Params(mode=mode, seed=3), hand=hand)
    b = align_pose(rec, obj, pts, feats, Params(mode=mode, seed=3), hand=hand)
    c = align_pose(rec, obj, pts, feats, Params(mode=mode, seed=4), hand=hand)
    assert a.n_valid == b.n_valid > 0
    np.testing.assert_array_equal(a.T_object_hand, b.T_object_hand)
    np.testing.assert_array_equal(a.object_triangles, b.object_triangles)
    assert a.stage_counts() == b.stage_counts()
    assert a.stage_counts() != c.stage_counts() or not np.array_equal(a.object_triangles, c.object_triangles)


def test_contact_check_uses_the_whole_surface_for_a_region(coke) -> None:
    """Triangles from a region around the alignment triangle only; the other contacts are judged
    against the whole object's points (``surface=``), as in the paper."""
    rec, obj, pts, _ = coke
    tri = pose_triangle(rec)
    d, _ = cKDTree(tri.points).query(pts.points)
    region = pts.subset(d < 0.015)
    hand = HandModel(rec.hand.params())
    alone = align_pose(rec, obj, region, None, FAST, hand=hand)
    whole = align_pose(rec, obj, region, None, FAST, hand=hand, surface=pts)
    assert alone.n_triangle_matches > 100 and alone.n_after_contact_check == 0
    assert whole.n_valid > 10
    assert np.all(whole.object_triangles < len(region))  # vertices index the region's points
    assert whole.contact_distance.max() <= FAST.contact_distance_tol_m


def test_index_must_belong_to_the_points(coke) -> None:
    rec, obj, pts, feats = coke
    other = pts.subset(np.arange(100))
    with pytest.raises(ValueError, match="index was built for other points"):
        align_pose(rec, obj, pts, feats, FAST, hand=HandModel(), index=index_points(other))


def test_relaxed_contact_check_matches_its_definition():
    """The fallback's relaxed contact test rejects early, contact by contact; it must keep exactly
    the candidates whose triangle contacts all pass and at least ceil(fraction x m) of all m do
    (every contact tested on every candidate, the definition)."""
    import math

    from scipy.spatial import cKDTree

    from graspmatch.align.pruning import _contact_count_check
    from graspmatch.params import Params
    from graspmatch.pipeline import resolve_object
    from graspmatch.sampling import sample_oriented_points
    from graspmatch.transforms import random_rotation

    pts = sample_oriented_points(resolve_object("builtin:mug"), 1e6, seed=0)
    tree = cKDTree(pts.points)
    rng = np.random.default_rng(1)
    kept = 0
    for _ in range(6):
        m = int(rng.integers(5, 16))
        idx = rng.choice(len(pts.points), m)
        C = pts.points[idx] + rng.normal(scale=0.004, size=(m, 3))
        Cn = pts.normals[idx] + rng.normal(scale=0.5, size=(m, 3))
        Cn /= np.linalg.norm(Cn, axis=1, keepdims=True)
        T = np.tile(np.eye(4), (2000, 1, 1))
        turn = rng.random(2000) < 0.3
        T[turn, :3, :3] = [random_rotation(int(s)) for s in rng.integers(0, 2**31, int(turn.sum()))]
        T[:, :3, 3] = rng.normal(scale=0.01, size=(2000, 3))
        order = rng.permutation(m)
        for frac in (0.5, 0.75):
            p = Params(contact_min_fraction=frac)
            Y = np.einsum("nij,kj->nki", T[:, :3, :3], C) + T[:, None, :3, 3]
            Yn = np.einsum("nij,kj->nki", T[:, :3, :3], Cn)
            dist, nn = tree.query(Y, distance_upper_bound=p.contact_distance_tol_m)
            ok = np.isfinite(dist)
            ok[ok] = np.einsum("ij,ij->i", Yn[ok], pts.normals[nn[ok]]) >= math.cos(p.contact_normal_tol_rad)
            want = ok[:, order[-3:]].all(axis=1) & (ok.sum(axis=1) >= math.ceil(frac * m - 1e-9))
            got = _contact_count_check(tree, pts, C, Cn, T, p, order, None)
            np.testing.assert_array_equal(got, want)
            kept += int(want.sum())
    assert 0 < kept < 6 * 2 * 2000  # both outcomes occur
