"""The animation's fast checks (issue 16): the object's narrow-band distance grid gives sound
bounds and exact minima, the skin groups' spheres hold the posed skin, the penetration per key
equals a brute-force check, the skinned hand's disk cache; no real data."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from graspmatch.export import skinned
from graspmatch.export.animation import MAX_PENETRATION_M, HandAnimation, _Checker, keyframes
from graspmatch.export.distance_grid import DistanceGrid
from graspmatch.export.skinned import skinned_hand
from graspmatch.hand.model import HandModel, HandParams
from graspmatch.objects import object_from_mesh


@pytest.fixture(scope="module")
def blob():
    """A closed, non-convex object: a box with a sphere sticking out of one face."""
    box = trimesh.creation.box(extents=(0.08, 0.05, 0.12))
    ball = trimesh.creation.icosphere(subdivisions=3, radius=0.03)
    ball.apply_translation((0.04, 0.0, 0.02))
    mesh = box.union(ball)
    obj = object_from_mesh(mesh, name="blob")
    assert obj.watertight
    return obj


@pytest.fixture(scope="module")
def grid(blob):
    return DistanceGrid(blob)


def _points(obj, n, spread, seed):
    rng = np.random.default_rng(seed)
    P, fi = trimesh.sample.sample_surface(obj.mesh, n, seed=seed)
    return P + obj.mesh.face_normals[fi] * rng.uniform(-spread, spread, (n, 1)) + rng.normal(0, spread / 3, (n, 3))


def test_band_nodes_are_exact_and_bounds_hold(blob, grid):
    # every node within the band holds the exact signed distance
    nodes = grid.lo + grid.h * np.stack(np.meshgrid(*[np.arange(k) for k in grid.shape], indexing="ij"), -1)
    nodes = nodes.reshape(-1, 3)
    d = blob.signed_distance(nodes).distance
    vals = grid.values.ravel()
    band = np.abs(d) < grid.band
    assert band.sum() > 1000
    np.testing.assert_allclose(vals[band], d[band], atol=1e-12)
    assert np.all(vals <= d + 1e-12)  # lower bounds everywhere
    # near the surface and far from it: the lower bounds never exceed the truth
    for spread, seed in ((0.004, 1), (0.03, 2), (0.2, 3)):
        P = _points(blob, 4000, spread, seed)
        exact = blob.signed_distance(P).distance
        assert np.all(grid.lower_bound(P) <= exact + 1e-12)
        assert np.all(grid.far_lower_bound(P) <= exact + 1e-12)
        assert np.all(grid.far_lower_bound(P, coarse=True) <= exact + 1e-12)
    # where a cell's eight nodes are exact the interpolation is within eps (on smooth parts much
    # closer)
    P = _points(blob, 4000, 0.0015, 4)
    exact = blob.signed_distance(P).distance
    i = np.floor((P - grid.lo) / grid.h).astype(int)
    corners = np.stack(
        [grid.values[i[:, 0] + a, i[:, 1] + b, i[:, 2] + c] for a in (0, 1) for b in (0, 1) for c in (0, 1)]
    )
    in_band = np.all(np.abs(corners) < grid.band, axis=0)
    assert in_band.mean() > 0.3
    err = np.abs(grid.estimate(P) - exact)[in_band]
    assert err.max() <= grid.eps + 1e-12 and np.median(err) < 0.2e-3


def test_exact_minimum_equals_brute_force(blob, grid):
    rng = np.random.default_rng(5)
    P = _points(blob, 6000, 0.006, 6)
    sets = rng.integers(0, 12, len(P))
    got = grid.exact_minimum(P, grid.lower_bound(P), sets, 12)
    d = blob.signed_distance(P).distance
    want = np.array([min(0.0, d[sets == s].min()) for s in range(12)])
    np.testing.assert_allclose(got, want, atol=1e-12)
    assert (want < -1e-3).sum() >= 6  # the sets do penetrate
    assert grid.last_queries < 0.5 * len(P)  # and only a part was queried


@pytest.mark.parametrize("side", ["right", "left"])
def test_skin_group_spheres_hold_the_posed_skin(side):
    hand = HandModel(HandParams(side=side))
    sk = skinned_hand(hand)
    obj = object_from_mesh(trimesh.creation.box(extents=(0.05, 0.05, 0.05)))
    check = _Checker(hand, obj)
    rng = np.random.default_rng(7)
    lo, hi = hand.joint_limits[:, 0], hand.joint_limits[:, 1]
    Q = lo + rng.uniform(0, 1, (6, len(lo))) * (hi - lo)
    T = np.tile(np.eye(4), (6, 1, 1))
    T[:, :3, 3] = rng.normal(0, 0.05, (6, 3))
    S = check._S(T, Q)
    C, rho = check.full.spheres(S)
    g = check.full.group
    for k in range(6):
        V, _ = sk.posed(hand, Q[k], T[k])
        dist = np.linalg.norm(V[check.full.vertices] - C[k, g], axis=1)
        assert np.all(dist <= rho[k, g] + 1e-12)
        # and the batched skinning agrees with the reference
        np.testing.assert_allclose(check.full.pose_pairs(S, np.full(len(V), k), np.arange(len(V))), V, atol=1e-12)


def test_penetration_per_key_equals_brute_force(blob):
    hand = HandModel()
    sk = skinned_hand(hand)
    check = _Checker(hand, blob)
    # a pose pushed into the box: fingers up (+z), palm (hand +y) facing the -y face, the palm's
    # surface (about 14 mm out of the wrist axis) some 5 mm inside it
    T = np.eye(4)
    T[:3, :3] = np.column_stack([(0.0, 0.0, 1.0), (0.0, 1.0, 0.0), (-1.0, 0.0, 0.0)])
    T[:3, 3] = (0.0, -0.025 + 0.005 - 0.014, -0.08)
    q = np.deg2rad(np.full(21, 10.0))
    q = hand.clip(q)
    _times, Ts, Qs = keyframes(hand, q, T, T[:3, 1], 0.4, 0.15)
    pen = check.penetration(Ts, Qs)
    # brute force at every skin vertex, exact signed distance, at every 4th key, the worst and the last
    keys = sorted({*range(0, len(Ts), 4), int(np.argmax(pen)), len(Ts) - 1})
    want = []
    for k in keys:
        V, _ = sk.posed(hand, Qs[k], Ts[k])
        want.append(max(0.0, -float(blob.signed_distance(V).distance.min())))
    np.testing.assert_allclose(pen[keys], want, atol=1e-12)
    assert max(want) > 1e-3 and want[0] == 0.0
    # the start's clearance is a lower bound of the true distance
    V0, _ = sk.posed(hand, Qs[0], Ts[0])
    true0 = float(blob.signed_distance(V0).distance.min())
    assert 0.0 < check.start_clearance(Ts[0], Qs[0]) <= true0 + 1e-12


def test_summary_says_when_the_final_pose_penetrates():
    n = 5
    base = dict(
        times=np.arange(n) / 30,
        T_object_hand=np.tile(np.eye(4), (n, 1, 1)),
        q=np.zeros((n, 21)),
        start_clearance_m=0.1,
        approach_direction=np.array([0.0, 1.0, 0.0]),
        approach_m=0.15,
        opening=0.4,
    )
    ok = HandAnimation(max_penetration_m=1e-3, penetration_per_frame_m=np.array([0, 0, 0, 1e-3, 1e-3]), **base)
    s = ok.summary()
    assert s["within_bound"] and "note" not in s and s["final_penetration_m"] == pytest.approx(1e-3)
    deep = np.array([0, 0, 0, 2e-3, 2.15e-3])
    bad = HandAnimation(max_penetration_m=2.15e-3, penetration_per_frame_m=deep, **base)
    s = bad.summary()
    assert not s["within_bound"] and s["max_penetration_frame"] == 4
    assert "final grasp pose" in s["note"] and "2.15 mm" in s["note"]
    assert s["penetration_bound_m"] == MAX_PENETRATION_M
    motion = HandAnimation(max_penetration_m=2.5e-3, penetration_per_frame_m=np.array([0, 2.5e-3, 0, 0, 1e-3]), **base)
    assert "motion" in motion.summary()["note"] and motion.summary()["max_penetration_frame"] == 1
    assert "motion" not in s["note"]
    # the final pose too deep, and the motion deeper still: the note says both
    both = HandAnimation(max_penetration_m=4e-3, penetration_per_frame_m=np.array([0, 4e-3, 0, 0, 3e-3]), **base)
    note = both.summary()["note"]
    assert "final grasp pose itself" in note and "3.00 mm" in note and "motion goes deeper, 4.00 mm at frame 1" in note


def test_skinned_hand_disk_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("GRASPMATCH_CACHE", str(tmp_path))
    L, B, h = 0.185, 0.085, skinned.GRID_SPACING_M  # the default hand (built in memory already)
    key = skinned.cache_key(L, B, h)
    assert key != skinned.cache_key(L, B, 2.5e-3) and key != skinned.cache_key(0.19, B, h)
    path = skinned.cache_dir() / f"{key}.npz"
    assert not path.exists()
    built = skinned.right_mesh(L, B, h)
    assert path.is_file() and not list(path.parent.glob("*.tmp"))
    # a second process only reads the file: building is not called
    calls = []
    monkeypatch.setattr(skinned, "_right_mesh", lambda *a: calls.append(a) or built)
    read = skinned.right_mesh(L, B, h)
    assert calls == []
    for a, b in zip(built, read, strict=True):
        np.testing.assert_array_equal(a, b)
    # a corrupt or inconsistent file is rebuilt and replaced
    for bad in (b"not a zip file", None):
        if bad is None:
            V, N, F, J, W = built
            np.savez(path, vertices=V, normals=N, faces=F + len(V), joints=J, weights=W)
        else:
            path.write_bytes(bad)
        calls.clear()
        again = skinned.right_mesh(L, B, h)
        assert len(calls) == 1
        np.testing.assert_array_equal(again[2], built[2])
        assert skinned._load_cached(path) is not None
