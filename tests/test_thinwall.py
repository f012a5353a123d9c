"""Thin-wall-safe penetration (graspmatch.thinwall): a hand closed through a 2 mm cup wall is
flagged (points alone read at most half the wall), a clear grasp is not."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from graspmatch.hand.geometry import surface_samples
from graspmatch.hand.model import HandModel
from graspmatch.objects import object_from_mesh
from graspmatch.params import Params
from graspmatch.refine import refine_grasp
from graspmatch.thinwall import (
    PierceCheck,
    link_spheres,
    pierce_depth,
    pierce_skeleton,
    pierces,
    sphere_depth,
)
from graspmatch.transforms import apply_T, make_T
from helpers import curl

HAND = HandModel()
SKIN = surface_samples(HAND)
#: The grasped cylinder's axis in the hand frame (along the hand's z, inside the fingers' curl).
AXIS_POINT_HAND = np.array([0.073, 0.038, 0.0])
PADS = np.array([HAND.contact_id(f"{f}_distal_pad") for f in ("index", "middle", "ring")])
#: Object frame: the cylinder's axis (the object's z) through the origin.
T_OH = make_T(np.eye(3), -AXIS_POINT_HAND)


def solid_cylinder():
    return object_from_mesh(trimesh.creation.cylinder(radius=0.024, height=0.2, sections=128), "solid")


def cup(inner_m: float, wall_m: float = 0.002):
    """A closed tube with a ``wall_m`` wall, axis z through the origin."""
    mesh = trimesh.creation.annulus(r_min=inner_m, r_max=inner_m + wall_m, height=0.2, sections=128)
    return object_from_mesh(mesh, "cup")


@pytest.fixture(scope="module")
def closed_grasp():
    """The hand closed on a solid 24 mm cylinder by the refinement with the link spheres."""
    obj = solid_cylinder()
    r = refine_grasp(HAND, curl(0.8, 1.0, 0.45), T_OH, PADS, obj.distance_arrays, link_collision=True)
    return obj, r


def point_penetration(obj, q: np.ndarray, T: np.ndarray) -> float:
    """The old measure: deepest skin sample or contact point [m]."""
    kin = HAND.forward(q)
    P = np.concatenate([HAND.points_on_segments(kin, SKIN.segment, SKIN.local), HAND.contact_positions(q)])
    return float(max(0.0, -obj.signed_distance(apply_T(T, P)).distance.min()))


def sd_of(obj):
    return lambda P: obj.signed_distance(P).distance


def test_clear_grasp_is_not_flagged(closed_grasp):
    obj, r = closed_grasp
    assert r.max_penetration_m <= 2e-3
    assert pierce_depth(HAND, r.q, r.T_object_hand, sd_of(obj)) == 0.0
    # the grasp touches the cylinder (the index and ring pads within 2 mm): not trivially clear
    assert np.sort(np.abs(r.contact_distance_after))[1] <= 2e-3


def test_hand_through_a_2mm_cup_wall_is_flagged(closed_grasp):
    _, r = closed_grasp
    thin = cup(0.030)  # the wall (30-32 mm from the axis) runs through the closed fingers
    old = point_penetration(thin, r.q, r.T_object_hand)
    assert old <= 1.05e-3  # a point inside a 2 mm wall is at most 1 mm deep: the old check missed it
    depth = pierce_depth(HAND, r.q, r.T_object_hand, sd_of(thin))
    assert depth >= 5e-3  # a finger link's radius (5.4-10 mm)
    # the refinement with link spheres cannot clear it and says so; without, it reports ~1 mm
    with_links = refine_grasp(HAND, r.q, r.T_object_hand, PADS, thin.distance_arrays, link_collision=True)
    points_only = refine_grasp(HAND, r.q, r.T_object_hand, PADS, thin.distance_arrays)
    assert points_only.max_penetration_m <= 1.05e-3
    assert with_links.max_penetration_m >= 5e-3


def test_sphere_depth_is_an_upper_bound_of_the_skin_points():
    """r - d(centre) bounds every skin point's depth (1-Lipschitz), on a thick object too."""
    obj = solid_cylinder()
    q = curl(1.0, 1.2, 0.6)  # curled too far: the fingers dig into the cylinder
    kin = HAND.forward(q)
    ls = link_spheres(HAND)
    dep = sphere_depth(
        obj.signed_distance(apply_T(T_OH, HAND.points_on_segments(kin, ls.segment, ls.local))).distance, ls.radius
    )
    old = point_penetration(obj, q, T_OH)
    assert old > 2e-3
    assert dep.max() >= old - 1e-9
    # on a thick object the two agree within the sphere spacing's slack and the skin's 6 mm
    assert dep.max() <= old + ls.slack_m + 3e-3


def test_pierce_check_vectorised_matches_one_by_one(closed_grasp):
    _, r = closed_grasp
    rng = np.random.default_rng(3)
    thin = cup(0.030)
    Ts = []
    for _ in range(12):
        Ts.append(make_T(np.eye(3), rng.normal(0.0, 0.008, 3)) @ r.T_object_hand)
    Ts = np.array(Ts)
    check = PierceCheck(HAND, r.q)
    many = check(Ts, sd_of(thin))
    one = np.array([pierce_depth(HAND, r.q, T, sd_of(thin)) > 0 for T in Ts])
    np.testing.assert_array_equal(many, one)
    assert check(np.zeros((0, 4, 4)), sd_of(thin)).shape == (0,)


def test_a_wall_between_axis_points_is_found():
    """A 1 mm plate across a straight finger between two axis points (1 cm apart) pierces it."""
    q = np.zeros(21)
    sk = pierce_skeleton(HAND)
    kin = HAND.forward(q)
    P = HAND.points_on_segments(kin, sk.segment, sk.local)
    # a straight finger's axis: the middle finger's proximal segment, its first two axis points
    seg = HAND.segments.index(next(s for s in HAND.segments if s.name == "middle_proximal"))
    ids = np.flatnonzero(sk.segment == seg)[:2]
    a, b = P[ids[0]], P[ids[1]]
    u = (b - a) / np.linalg.norm(b - a)
    mid = 0.5 * (a + b) + 0.0013 * u  # not at a halving point
    plate = trimesh.creation.box(extents=(0.001, 0.3, 0.3))
    R = np.column_stack([u, np.cross(u, [0, 0, 1.0]) / np.linalg.norm(np.cross(u, [0, 0, 1.0])), [0, 0, 1.0]])
    R[:, 2] = np.cross(R[:, 0], R[:, 1])
    T_hand_object = make_T(R, mid)
    obj = object_from_mesh(plate, "plate")
    T = np.linalg.inv(T_hand_object)
    d = obj.signed_distance(apply_T(T, P)).distance
    assert (d > 0).all()  # every axis point is outside: the wall lies between them
    hit, depth = pierces(apply_T(T, P)[None], sk, sd_of(obj))
    assert hit[0] and depth[0] >= 5e-3


def test_modes():
    assert Params(mode="fast").link_collision is True
    assert Params(mode="paper").link_collision is False


@pytest.mark.parametrize("make", [solid_cylinder, lambda: cup(0.030)], ids=["cylinder", "cup-2mm-wall"])
def test_distance_grid_bounds_are_sound(make):
    """The grid's lower and upper bounds hold at random points and near the surface."""
    from graspmatch.export.distance_grid import DistanceGrid

    obj = make()
    grid = DistanceGrid(obj)
    rng = np.random.default_rng(5)
    lo, hi = obj.mesh.bounds
    S, _ = trimesh.sample.sample_surface(obj.mesh, 5000, seed=6)
    P = np.concatenate([rng.uniform(lo - 0.05, hi + 0.05, (20000, 3)), S + rng.normal(0.0, 0.003, S.shape)])
    d = obj.signed_distance(P).distance
    lower, upper = grid.bounds(P)
    assert (lower <= d + 1e-12).all() and (d <= upper + 1e-12).all()
    # and they decide most signs (else the piercing test gains nothing)
    assert np.mean((lower > 0) | (upper < 0)) >= 0.6


@pytest.mark.parametrize("make", [solid_cylinder, lambda: cup(0.030)], ids=["cylinder", "cup-2mm-wall"])
def test_pierce_check_with_grid_bounds_gives_the_exact_answers(closed_grasp, make):
    """Pruning's piercing test reads the distance grid's bounds where they decide and the exact
    distance elsewhere: the same answers as with exact distances everywhere, for fewer queries."""
    from graspmatch.export.distance_grid import DistanceGrid

    _, r = closed_grasp
    obj = make()
    grid = DistanceGrid(obj)
    rng = np.random.default_rng(7)
    Ts = np.array([make_T(np.eye(3), rng.normal(0.0, 0.006, 3)) @ r.T_object_hand for _ in range(300)])
    check = PierceCheck(HAND, r.q)
    calls = []

    def counted(P):
        calls.append(len(P))
        return obj.signed_distance(P).distance

    exact = check(Ts, counted)
    n_exact = sum(calls)
    calls.clear()
    bounded = check(Ts, counted, None, grid.bounds)
    np.testing.assert_array_equal(bounded, exact)
    assert 0 < exact.sum() < len(Ts)  # some poses pierce, some do not: the comparison means something
    assert sum(calls) < 0.8 * n_exact


@pytest.mark.parametrize("make", [solid_cylinder, lambda: cup(0.030)], ids=["cylinder", "cup-2mm-wall"])
def test_bound_certified_segments_hold_no_point_inside(make):
    """A piece of axis that the grid's lower bounds certify (ends and cut points outside, each
    sub-piece covered by its ends' balls) has no point inside the object: checked at 64 points
    along each; and the certificate fires where the ends' bounds alone cannot certify."""
    from graspmatch.export.distance_grid import DistanceGrid
    from graspmatch.thinwall import _bound_certified

    obj = make()
    grid = DistanceGrid(obj)
    rng = np.random.default_rng(11)
    S, N = trimesh.sample.sample_surface(obj.mesh, 4000, seed=12)
    face_n = obj.mesh.face_normals[N]
    A = S + face_n * rng.uniform(0.002, 0.012, (len(S), 1)) + rng.normal(0.0, 0.002, S.shape)
    B = A + rng.normal(0.0, 1.0, S.shape) * (0.01 / np.sqrt(3.0))  # pieces of about 1 cm
    lo_a, lo_b = grid.bounds(A)[0], grid.bounds(B)[0]
    out = (lo_a > 0) & (lo_b > 0)
    A, B, lo_a, lo_b = A[out], B[out], lo_a[out], lo_b[out]
    ok = _bound_certified(A, B, lo_a, lo_b, grid.bounds)
    ends_alone = lo_a + lo_b >= np.linalg.norm(B - A, axis=1)
    assert (ok & ~ends_alone).sum() > 20  # the cut point certifies what the ends could not
    t = np.linspace(0.0, 1.0, 64)
    X = (A[ok, None, :] + t[None, :, None] * (B - A)[ok, None, :]).reshape(-1, 3)
    assert (obj.signed_distance(X).distance > 0.0).all()
