"""The distance grid on shapes that used to cost minutes: long thin triangles lying diagonally
(a CAD cylinder's sides) and bounding boxes beyond the node budget."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

import graspmatch.export.distance_grid as dg
from graspmatch.export.distance_grid import DistanceGrid, _pieces, distance_grid
from graspmatch.objects import object_from_mesh


def rod(length: float, radius: float = 0.015, diagonal: bool = False) -> trimesh.Trimesh:
    """A closed cylinder of 40 sides: each side a pair of triangles as long as the rod."""
    m = trimesh.creation.cylinder(radius=radius, height=length, sections=40)
    if diagonal:
        m.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 4, [1.0, 1.0, 0.0]))
    return m


def check_bounds(obj, grid, n_nodes: int = 150_000, seed: int = 0) -> None:
    """Nodes within the band hold the exact distance, every node a lower bound, and the
    interpolated bound never exceeds the truth near and away from the surface."""
    rng = np.random.default_rng(seed)
    flat = rng.choice(int(np.prod(grid.shape)), size=n_nodes, replace=False)
    nodes = grid.lo + grid.h * np.column_stack(np.unravel_index(flat, tuple(grid.shape)))
    # and nodes near the surface, where the band is
    P, fi = trimesh.sample.sample_surface(obj.mesh, 20_000, seed=seed)
    near = np.clip(np.rint((P - grid.lo) / grid.h).astype(np.int64), 0, grid.shape - 1)
    flat = np.concatenate([flat, np.ravel_multi_index(tuple(near.T), tuple(grid.shape))])
    nodes = grid.lo + grid.h * np.column_stack(np.unravel_index(flat, tuple(grid.shape)))
    d = obj.signed_distance(nodes).distance
    vals = grid.values.ravel()[flat]
    band = np.abs(d) < grid.band
    assert band.sum() > 5000
    np.testing.assert_allclose(vals[band], d[band], atol=1e-12)
    assert np.all(vals <= d + 1e-12)
    Q = P + obj.mesh.face_normals[fi] * rng.uniform(-0.01, 0.01, (len(P), 1))
    assert np.all(grid.lower_bound(Q) <= obj.signed_distance(Q).distance + 1e-12)


def test_pieces_cover_the_same_surface():
    rng = np.random.default_rng(3)
    tri = rng.normal(size=(200, 3, 3)) * np.array([0.3, 0.01, 0.002])  # long, thin, tilted
    tri[:50] *= 0.01  # and some short enough already
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    pieces, normals = _pieces(tri, n, 0.016)
    edges = np.linalg.norm(pieces[:, [1, 2, 0]] - pieces, axis=2)
    assert edges.max() <= 0.016
    np.testing.assert_array_equal(pieces[:50], tri[:50])  # short ones kept as they are, first

    def area(t):
        return 0.5 * np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1).sum()

    assert area(pieces) == pytest.approx(area(tri), rel=1e-9)
    # every piece lies in a plane of the input with that plane's normal
    off = np.abs(np.einsum("kij,kj->ki", pieces - pieces[:, :1], normals))
    assert off.max() < 1e-12
    # about as many pieces per triangle as its longest edge holds the bound (not a quadtree's square)
    longest = np.linalg.norm(tri[:, [1, 2, 0]] - tri, axis=2).max(axis=1)
    assert len(pieces) <= 8 * np.maximum(1.0, longest / 0.016).sum()


def test_diagonal_rod_grid_hugs_its_surface():
    straight = object_from_mesh(rod(0.5), name="rod")
    tilted = object_from_mesh(rod(0.5, diagonal=True), name="tilted rod")
    g0, g1 = DistanceGrid(straight), DistanceGrid(tilted)
    # the same surface: about as many exactly queried nodes, not the millions of nodes near the
    # side triangles' planes within their bounding boxes (9,580 regions and 27 s before)
    assert g1.exact_queries < 2 * g0.exact_queries
    check_bounds(tilted, g1)


def test_a_box_beyond_the_node_budget_gets_a_coarser_grid(monkeypatch):
    obj = object_from_mesh(rod(0.5, diagonal=True), name="tilted rod")
    monkeypatch.setattr(dg, "MAX_GRID_NODES", 400_000)
    g = distance_grid(obj)
    assert np.prod(g.shape) <= 400_000
    assert g.h > dg.GRID_SPACING_M and g.spacing == dg.GRID_SPACING_M
    assert distance_grid(obj) is g  # the cache asks for the spacing asked, not the one used
    check_bounds(obj, g, n_nodes=50_000)
