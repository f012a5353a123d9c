"""The far-point test of a link sphere's depth (graspmatch.thinwall.sphere_signed_distance):
tight on a box's faces, edges and corners (known answers), the safe ``r - d`` kept where the
sphere may pass through a wall, and never below the skin's depth by more than a fraction."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from graspmatch.objects import object_from_mesh
from graspmatch.params import Params
from graspmatch.thinwall import sphere_signed_distance

H = 0.05  # the box's half side [m]


@pytest.fixture(scope="module")
def box():
    return object_from_mesh(trimesh.creation.box(extents=(2 * H, 2 * H, 2 * H)), "box")


def far(obj, c, r):
    c = np.atleast_2d(np.asarray(c, dtype=np.float64))
    r = np.atleast_1d(np.asarray(r, dtype=np.float64))
    d, cl, _ = obj.distance_arrays(c)
    return sphere_signed_distance(c, r, d, cl, obj.distance_arrays), d


@pytest.mark.parametrize("d_m", [0.001, 0.003, 0.006])
def test_box_face_edge_and_corner_known_answers(box, d_m):
    r = 0.009
    face = [H + d_m, 0.0, 0.0]
    edge = [H + d_m / np.sqrt(2), H + d_m / np.sqrt(2), 0.0]
    corner = [H + d_m / np.sqrt(3)] * 3
    s, d = far(box, [face, edge, corner], [r, r, r])
    np.testing.assert_allclose(d, d_m, atol=1e-9)  # each centre d_m from the box
    # face: the sphere's deepest point r - d inside; edge: (r - d) / sqrt(2); corner: / sqrt(3)
    np.testing.assert_allclose(-s, (r - d_m) * np.array([1.0, 1 / np.sqrt(2), 1 / np.sqrt(3)]), atol=1e-7)


def test_spheres_clear_of_the_surface_or_centred_inside_keep_d_minus_r(box):
    s, d = far(box, [[H + 0.012, 0.0, 0.0], [H - 0.002, 0.0, 0.0]], [0.009, 0.009])
    np.testing.assert_allclose(s, d - 0.009, atol=1e-12)


def test_radius_zero_points_are_unchanged(box):
    s, d = far(box, [[H + 0.001, 0.0, 0.0], [H - 0.001, 0.01, 0.0]], [0.0, 0.0])
    np.testing.assert_allclose(s, d, atol=1e-12)


@pytest.mark.parametrize("wall_m", [0.002, 0.006])
def test_a_sphere_through_or_deep_into_a_thin_wall_keeps_r_minus_d(wall_m):
    """A 2 mm wall: the far point is beyond it (outside again); a 6 mm wall: the far point is
    inside, 1 mm from the far side, whose way out is forward.  Both: r - d (how far the sphere
    must move to clear the wall), not the far point's depth (at most half the wall)."""
    wall = object_from_mesh(trimesh.creation.box(extents=(wall_m, 0.2, 0.2)), "wall")
    r, d_m = 0.008, 0.003  # the sphere reaches 5 mm past the near face
    s, _ = far(wall, [[wall_m / 2 + d_m, 0.0, 0.0]], [r])
    np.testing.assert_allclose(-s, r - d_m, atol=1e-9)


def test_never_deeper_than_r_minus_d_and_close_to_the_skins_depth(box):
    """Random spheres near the box and a cylinder against 3000 points on each sphere: the test
    is at most r - d, and at least 80 % of the sphere's deepest point (measured: 83 % worst, the
    deepest point of a sphere near an edge lies a few degrees off the far point)."""
    rng = np.random.default_rng(7)
    cyl = object_from_mesh(trimesh.creation.cylinder(radius=0.03, height=0.1, sections=64), "cyl")
    v = rng.normal(size=(3000, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    for obj in (box, cyl):
        c = rng.uniform(-0.062, 0.062, (1500, 3))
        r = rng.uniform(0.005, 0.012, len(c))
        d, cl, _ = obj.distance_arrays(c)
        keep = (d > 0) & (d < r)
        c, r, d, cl = c[keep], r[keep], d[keep], cl[keep]
        assert len(c) > 100
        est = -sphere_signed_distance(c, r, d, cl, obj.distance_arrays)
        X = c[:, None, :] + r[:, None, None] * v[None]
        deepest = np.maximum(-obj.signed_distance(X.reshape(-1, 3)).distance.reshape(len(c), -1).min(axis=1), 0.0)
        assert np.all(est <= r - d + 1e-12)
        t = deepest > 1e-3
        assert np.all(est[t] >= 0.8 * deepest[t])
        assert np.all(est >= deepest - 5e-4)


def test_modes_far_point():
    assert Params(mode="fast").link_sphere_depth == "far"
    assert Params(mode="paper").link_sphere_depth == "centre"


def _line_skeleton(a, b, radius: float, n: int = 11):
    """A straight digit-like chain of ``n`` axis points from a to b (one segment, constant radius)."""
    from graspmatch.thinwall import PierceSkeleton

    P = np.linspace(np.asarray(a, float), np.asarray(b, float), n)
    ids = np.arange(n, dtype=np.int64)
    sk = PierceSkeleton(np.ones(n, dtype=np.int64), P, np.full(n, radius), np.column_stack([ids[:-1], ids[1:]]), (ids,))
    return P, sk


@pytest.mark.parametrize("axis_depth_m", [0.0005, 0.003])
def test_pierce_thin_only_ignores_a_cut_through_a_thick_edge(box, axis_depth_m):
    """An axis cutting a 10 cm box's edge (its deepest point ``axis_depth_m`` inside): material
    between two outside points, so the plain test says "pierces"; the part is not thinner than
    the link (16 mm behind the cut is still inside), so ``thin_only`` leaves it to the points."""
    from graspmatch.thinwall import pierces

    e = H - axis_depth_m  # the axis crosses the edge's bisector at (e, e, 0), axis_depth_m deep
    P, sk = _line_skeleton([e + 0.03, e - 0.03, 0.0], [e - 0.03, e + 0.03, 0.0], 0.008)
    sd = box.distance_arrays
    plain, depth = pierces(P[None], sk, lambda X: sd(X)[0])
    thin, _ = pierces(P[None], sk, lambda X: sd(X)[0], thin_only=lambda X: sd(X)[1])
    assert plain[0] and depth[0] == pytest.approx(0.008)
    assert not thin[0]


@pytest.mark.parametrize("wall_m", [0.002, 0.006])
def test_pierce_thin_only_still_finds_a_link_through_a_wall(wall_m):
    from graspmatch.thinwall import pierces

    wall = object_from_mesh(trimesh.creation.box(extents=(wall_m, 0.2, 0.2)), "wall")
    sd = wall.distance_arrays
    P, sk = _line_skeleton([-0.03, 0.0, 0.0], [0.03, 0.0, 0.0], 0.008)
    for kw in ({}, {"thin_only": lambda X: sd(X)[1]}):
        hit, depth = pierces(P[None], sk, lambda X: sd(X)[0], **kw)
        assert hit[0] and depth[0] == pytest.approx(0.008)


@pytest.mark.parametrize(
    "mesh",
    [trimesh.creation.box((0.06, 0.04, 0.1)), trimesh.creation.cylinder(radius=0.03, height=0.12, sections=64)],
    ids=["box", "cylinder"],
)
def test_distance_grid_bounds_spare_cap_queries_and_change_nothing(mesh):
    """With the object's distance-grid bounds, cap points that cannot be the deepest are not
    queried; every sphere's value is the same as with every cap point queried."""
    from graspmatch.export.distance_grid import DistanceGrid

    obj = object_from_mesh(mesh, "solid")
    grid = DistanceGrid(obj)
    rng = np.random.default_rng(11)
    S, _ = trimesh.sample.sample_surface(obj.mesh, 400, seed=12)
    r = rng.uniform(0.004, 0.012, len(S))
    c = S + rng.normal(0.0, 0.006, S.shape)  # centres near the surface: most spheres reach in
    sd = obj.signed_distance(c)
    asked = []

    def query(X):
        asked.append(len(X))
        q = obj.signed_distance(X)
        return q.distance, q.closest, q.normal

    plain = sphere_signed_distance(c, r, sd.distance, sd.closest, query)
    n_plain = sum(asked)
    asked.clear()
    bounded = sphere_signed_distance(c, r, sd.distance, sd.closest, query, bounds=grid.bounds)
    np.testing.assert_array_equal(bounded, plain)
    assert n_plain >= 50 * 19  # the caps of at least 50 spheres were queried: a real comparison
    assert sum(asked) < n_plain


@pytest.mark.parametrize(
    "mesh",
    [trimesh.creation.box((0.06, 0.04, 0.1)), trimesh.creation.cylinder(radius=0.03, height=0.12, sections=64)],
    ids=["box", "cylinder"],
)
def test_cap_memo_spares_queries_of_spheres_that_moved_little_and_changes_nothing(mesh):
    """Over the steps of a refinement (spheres moving 0 to 2 mm a step, some rows leaving and
    coming back), the cap points' last exact distances bound the new ones: fewer cap queries,
    and every sphere's value the same as with every cap point queried, grid bounds or not."""
    from graspmatch.export.distance_grid import DistanceGrid
    from graspmatch.thinwall import CapMemo

    obj = object_from_mesh(mesh, "solid")
    grid = DistanceGrid(obj)
    rng = np.random.default_rng(5)
    S, _ = trimesh.sample.sample_surface(obj.mesh, 200, seed=6)
    corners = obj.mesh.vertices[rng.integers(0, len(obj.mesh.vertices), 100)]  # where caps go deepest
    S = np.vstack([S, corners])
    r = rng.uniform(0.004, 0.012, len(S))
    c = S + rng.normal(0.0, 0.006, S.shape)
    drift = rng.normal(size=S.shape)
    drift /= np.linalg.norm(drift, axis=1, keepdims=True)
    speed = rng.choice([0.0, 1e-5, 3e-4, 2e-3], len(S))  # metres a step: still, creeping, moving
    counts = {"plain": 0, "memo": 0}

    def query_for(key):
        def query(X):
            counts[key] += len(X)
            q = obj.signed_distance(X)
            return q.distance, q.closest, q.normal

        return query

    for bounds in (None, grid.bounds):
        memo = CapMemo.empty(len(S))
        for step in range(6):
            rows = np.flatnonzero(rng.random(len(S)) < 0.8)  # the rows a call carries
            cs = c[rows] + step * speed[rows, None] * drift[rows]
            sd = obj.signed_distance(cs)
            plain = sphere_signed_distance(cs, r[rows], sd.distance, sd.closest, query_for("plain"), bounds=bounds)
            kept = sphere_signed_distance(
                cs, r[rows], sd.distance, sd.closest, query_for("memo"), bounds=bounds, memo=memo, ids=rows
            )
            np.testing.assert_array_equal(kept, plain)
    assert counts["plain"] >= 2 * 6 * 50 * 19  # the caps of at least 50 spheres a call were queried
    assert counts["memo"] < 0.9 * counts["plain"]
