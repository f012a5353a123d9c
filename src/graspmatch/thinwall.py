"""Penetration of the hand's link *volumes*, safe on thin walls (ours, issue 13).

Why
---
The paper's collision check, and our refinement, measure penetration at points on the hand's
skin (the 38 contact points; about 1500 skin samples 6 mm apart) by the object's exact signed
distance.  A point inside a wall of thickness ``w`` is never deeper than ``w / 2``, so a finger
pushed right *through* a 2 mm cup wall reads as at most 1 mm of penetration, and a wall between
two samples is not seen at all.  This module measures the links themselves:

* **Link spheres** (:func:`link_spheres`).  Every finger and thumb segment is a tapered capsule
  from its proximal joint to the next (:mod:`graspmatch.hand.geometry`); it is covered by spheres
  centred on its axis (radius interpolated between the two end radii) every ``spacing_m``.  The
  palm, the convex hull of spheres (:func:`graspmatch.hand.geometry.palm_spheres`), is the union
  of the spheres interpolated between them (centre and radius by the same convex weights), and
  its surface is touched by those interpolated over each triple of spheres that spans a face of
  the hull: they are sampled over every such triple.  For a sphere of centre ``c`` and radius
  ``r`` the object's signed distance ``d(c)`` (1-Lipschitz) gives ``r - d(c)``, an upper bound on
  how deep any point of the sphere is inside the object, and, for a flat wall, exactly how far
  the sphere must move to clear it.  So a finger through a thin wall reads as about its radius
  (6-15 mm), not half the wall.  Between two axis spheres ``h`` apart the link can be at most
  ``(1 + |dr/dx|) h / 2`` deeper than the spheres say (:attr:`LinkSpheres.slack_m`).
* **Piercing** (:func:`pierces`).  A straight piece of a link's axis between two points that are
  both outside the object, but which crosses the surface, has material *inside the link* between
  them: the link passes through a part of the object (a wall, a handle, a rim), however thin.  The
  test is certified with the signed distance alone: a piece ``ab`` cannot meet the surface when
  ``|d(a)| + |d(b)| >= |ab|`` (the two balls free of surface cover it) and crosses it when the
  signs differ; other pieces are halved, at most ``levels`` times (down to 0.3 mm for the default
  1 cm pieces: a part thinner than that is not seen).  Along a digit (knuckle to fingertip) an
  inside stretch of the axis with outside axis on both sides counts too.  Pruning rejects
  piercing candidates (fast mode, ``Params.link_collision``), counting only parts thinner than
  the link's diameter behind the pierce point (``Params.pierce_thin_only``: a wall, a rim, a
  handle; an axis that cuts a thick body's edge is left to the 38-point check and the
  refinement); a refined grasp that pierces anything has its penetration reported as at least
  the radius of the link where it pierces.
* **Far point** (:func:`sphere_signed_distance`, fast mode, ``Params.link_sphere_depth``):
  ``r - d(c)`` overstates the depth on convex edges (a 90 deg box edge: by sqrt(2)); the sphere's
  far point and 18 points around it give the skin's own depth there, and ``r - d`` stays where
  the sphere may pass through a wall.

Cost (``benchmarks/bench_thinwall.py``, 200 candidates on the mug, drill and softball records'
own meshes, 2 cores shared with other jobs, load ~10, so upper figures): the piercing test
4.3 ms per candidate against 1.9 ms for the 38-point check it follows (about 100 distance
queries per candidate: 86 axis points, then the halvings); pruning runs it only on the candidates
that passed the other checks (tens to ~150 per synthesis).  The refinement with the 439 link
spheres took 310 ms per grasp against 222 ms without.  Measured again with the far point and
the thin-part piercing test (mug, drill, softball, load 7-11): piercing test 0.83 ms per
candidate, 1.11 ms with ``thin_only`` (the plain test flags 17-38 of the 200 shifted poses on
these thick objects, ``thin_only`` none); refinement 56 ms per grasp with the spheres' ``r - d``,
74 ms with the far point (97 ms without spheres, the first call building the trees).

Pruning's piercing test reads the object's distance grid (``bounds``: sound lower and upper
bounds of the signed distance, :meth:`graspmatch.export.distance_grid.DistanceGrid.bounds`) and
queries the mesh only where they cannot decide a sign or certify a piece.  Its answers are those
of the test with exact distances everywhere wherever the mesh's signed distance is 1-Lipschitz;
on one YCB scan (the racquetball) the exact query flips sign within 0.1 mm at a point 9 mm from
the surface, where the bounds say "outside": 1 to 2 of about 14,000 alignments per pose differ.
Measured on a quiet machine (2 cores, one process): 3,000 random hand poses near each of five YCB
scans, 0.8-1.8 s exact against 0.2-0.3 s with the grid (plus 0.05-0.1 s to build it, once per
object); the human database's 5 candidate poses on the baseball, 10,000-12,000 valid alignments
each: align 24.1 s before, 10.8 s after.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from graspmatch.hand.model import HandModel

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
#: Signed distance of object-frame points (n, 3) -> (n,) [m], negative inside.
Distance = Callable[[FloatArray], FloatArray]

__all__ = [
    "LinkSpheres",
    "PierceCheck",
    "PierceSkeleton",
    "link_spheres",
    "pierce_depth",
    "pierce_skeleton",
    "pierces",
    "sphere_depth",
    "sphere_signed_distance",
]

#: Axis sphere spacing for the refinement's penetration term and its final check [m] (ours): the
#: links can be at most ~1 mm deeper than the spheres say.
REFINE_SPACING_M = 2.0e-3
#: Axis piece length of the piercing test (before halving) [m] (ours): most pieces along a finger
#: that touches a surface are certified at once (the axis is a radius, 5-15 mm, from the surface).
PIERCE_SPACING_M = 1.0e-2
#: Halvings of an uncertain piece: 1 cm / 2^5 = 0.3 mm.
PIERCE_LEVELS = 5
#: Far-point test (:func:`sphere_signed_distance`): rings of cap points around the far point, at
#: these polar angles from it [rad] (ours: 7, 15 and 30 deg; near an edge the sphere's deepest point
#: lies 5-10 deg from the far point), ``CAP_POINTS`` on each.
CAP_ANGLES_RAD = (float(np.radians(7.0)), float(np.radians(15.0)), float(np.radians(30.0)))
CAP_POINTS = 6
#: ... and the far point's depth is used only when its nearest way out of the object points back
#: toward the centre's side: the cosine between that way and ``u`` at most this (ours: -0.5, within
#: 60 deg of ``-u``; a 90 deg box edge gives -0.71, a box corner -0.58, the far side of a wall +1).
EXIT_BACKWARD_COS = -0.5
#: The palm's interpolated spheres are placed at least this far apart [m] (ours): the palm is
#: 1.7-2.8 cm thick, and the skin samples (6 mm) look at its palmar side point by point too.
PALM_SPACING_M = 5.0e-3


@dataclass(frozen=True)
class LinkSpheres:
    """Spheres inside the hand's links, fixed to segments (right-hand segment frames).

    Attributes:
        segment: (k,) segment index of each sphere.
        local: (k, 3) its centre in that segment's frame [m].
        radius: (k,) its radius [m].
        slack_m: how much deeper than ``radius - d(centre)`` a finger link can be between two
            neighbouring axis spheres [m].
    """

    segment: IntArray
    local: FloatArray
    radius: FloatArray
    slack_m: float


def _right(hand: HandModel) -> HandModel:
    from dataclasses import replace

    return type(hand)(replace(hand.params, side="right"))


def _axis_samples(length: float, spacing: float) -> FloatArray:
    n = max(int(np.ceil(length / spacing)), 1)
    return np.linspace(0.0, length, n + 1)


def _palm_face_triples(hand: HandModel) -> tuple[FloatArray, FloatArray, IntArray]:
    """The palm's sphere centres (s, 3), radii (s,) and the triples of spheres (t, 3) whose
    interpolated spheres touch a face of the hull (degenerate triples repeat an index)."""
    from graspmatch.hand.geometry import local_meshes, palm_spheres

    c, r = palm_spheres(hand)
    mesh = local_meshes(hand)[0]
    V = np.asarray(mesh.vertices)
    dev = np.abs(np.linalg.norm(V[:, None] - c[None], axis=2) - r[None])
    owner = dev.argmin(axis=1)  # every hull vertex lies on one of the spheres
    tri = np.unique(np.sort(owner[np.asarray(mesh.faces)], axis=1), axis=0)
    return c, r, tri


@lru_cache(maxsize=8)
def _link_spheres_cached(hand: HandModel, spacing: float) -> LinkSpheres:
    segs: list[IntArray] = []
    locs: list[FloatArray] = []
    rads: list[FloatArray] = []
    slack = 0.0
    for i, seg in enumerate(hand.segments):
        if seg.name == "palm":
            c, r, tri = _palm_face_triples(hand)
            pts, rr = [c], [r]
            sp = max(spacing, PALM_SPACING_M)
            for a, b, d in tri:
                L = max(np.linalg.norm(c[a] - c[b]), np.linalg.norm(c[b] - c[d]), np.linalg.norm(c[a] - c[d]))
                n = max(int(np.ceil(L / sp)), 1)
                # barycentric grid on the triple (edges and vertices included)
                u, v = np.meshgrid(np.arange(n + 1), np.arange(n + 1), indexing="ij")
                keep = u + v <= n
                la, lb = u[keep] / n, v[keep] / n
                ld = 1.0 - la - lb
                pts.append(la[:, None] * c[a] + lb[:, None] * c[b] + ld[:, None] * c[d])
                rr.append(la * r[a] + lb * r[b] + ld * r[d])
            P, R = np.concatenate(pts), np.concatenate(rr)
            # one sphere per sp-sized cell of centres, the largest (every one lies inside the hull)
            key = np.floor(P / sp).astype(np.int64)
            order = np.lexsort((-R, key[:, 2], key[:, 1], key[:, 0]))
            _, first = np.unique(key[order], axis=0, return_index=True)
            P, R = P[order[first]], R[order[first]]
        else:
            r0, r1 = seg.radius
            x = _axis_samples(seg.length, spacing)
            P = np.column_stack([x, np.zeros_like(x), np.zeros_like(x)])
            R = r0 + (r1 - r0) * x / max(seg.length, 1e-12)
            h = seg.length / max(len(x) - 1, 1)
            slack = max(slack, (1.0 + abs(r1 - r0) / max(seg.length, 1e-12)) * h / 2)
        segs.append(np.full(len(P), i, dtype=np.int64))
        locs.append(P)
        rads.append(R)
    return LinkSpheres(np.concatenate(segs), np.concatenate(locs), np.concatenate(rads), float(slack))


def link_spheres(hand: HandModel, spacing_m: float = REFINE_SPACING_M) -> LinkSpheres:
    """Spheres covering the finger links (centres every ``spacing_m`` on each axis) and the
    palm's hull surface (module docstring); a few hundred at the default 2 mm."""
    return _link_spheres_cached(_right(hand), float(spacing_m))


def sphere_depth(d_centre: FloatArray, radius: FloatArray) -> FloatArray:
    """How deep each sphere reaches into the object: ``radius - d(centre)`` clipped at 0 [m]."""
    return np.maximum(np.asarray(radius) - np.asarray(d_centre), 0.0)


@dataclass
class CapMemo:
    """The cap points' last exact distances over the calls of one refinement
    (:func:`sphere_signed_distance`): per sphere row, ``X`` (n, k, 3) where each cap point was
    last queried, ``d`` (n, k) its distance there, ``have`` (n, k) whether it has been."""

    X: FloatArray
    d: FloatArray
    have: NDArray[np.bool_]

    @classmethod
    def empty(cls, n: int) -> CapMemo:
        k = CAP_POINTS * len(CAP_ANGLES_RAD)
        return cls(np.zeros((n, k, 3)), np.zeros((n, k)), np.zeros((n, k), dtype=bool))


def _cross(a: FloatArray, b: FloatArray) -> FloatArray:
    """Row-wise cross product of (n, 3) arrays: ``np.cross``'s arithmetic, without its overhead."""
    out = np.empty_like(a)
    out[:, 0] = a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]
    out[:, 1] = a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]
    out[:, 2] = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return out


def _cap_directions(u: FloatArray, angles: tuple[float, ...], k: int) -> FloatArray:
    """(n, 1 + k len(angles), 3) unit directions: each ``u`` (n, 3), then ``k`` around it at each
    polar angle (staggered from ring to ring)."""
    a = np.where(np.abs(u[:, :1]) < 0.9, np.array([[1.0, 0.0, 0.0]]), np.array([[0.0, 1.0, 0.0]]))
    e1 = _cross(u, a)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = _cross(u, e1)
    out = [u[:, None, :]]
    for j, angle in enumerate(angles):
        phi = 2.0 * np.pi * (np.arange(k) + 0.5 * j) / k
        side = np.cos(phi)[None, :, None] * e1[:, None, :] + np.sin(phi)[None, :, None] * e2[:, None, :]
        out.append(np.cos(angle) * u[:, None, :] + np.sin(angle) * side)
    return np.concatenate(out, axis=1)


def sphere_signed_distance(
    centre: FloatArray,
    radius: FloatArray,
    d_centre: FloatArray,
    closest: FloatArray,
    query: Callable[[FloatArray], tuple[FloatArray, FloatArray, FloatArray]],
    bounds: Bounds | None = None,
    memo: CapMemo | None = None,
    ids: IntArray | None = None,
) -> FloatArray:
    """How far each sphere is outside the object, negative: how deep it reaches in [m]
    (``Params.link_sphere_depth == "far"``, fast mode, ours).

    ``d(c) - r`` (:func:`sphere_depth`) is the safe bound, exact on a flat wall, but on a convex
    edge or corner it overstates how deep the skin goes: for a sphere over a 90 deg box edge the
    deepest point of the sphere is ``(r - d) / sqrt(2)`` inside, not ``r - d``.  The far point
    ``f = c + r u`` (``u`` toward the centre's closest surface point) is tested, with six points
    around it on the sphere (rings at :data:`CAP_ANGLES_RAD`):

    * ``f`` outside: the sphere passes through material (a wall thinner than ``r - d``):
      ``d(c) - r`` stays;
    * ``f`` inside, its nearest way out forward (not within 60 deg of ``-u``, e.g. the far side
      of a wall, or a wall seen edge-on): ``d(c) - r`` stays;
    * ``f`` inside, its way out back toward the centre (a face, an edge, a corner): the deepest of
      the cap points, which is the skin's own penetration there (exact on a face, where it equals
      ``r - d``; on the box edge ``(r - d) / sqrt(2)``), and never more than ``r - d``.

    Spheres whose centre is inside, or that do not reach the surface, keep ``d(c) - r``.

    Args:
        centre: (n, 3) sphere centres, object frame [m]; radius: (n,) [m] (0: a point, unchanged).
        d_centre: (n,) the centres' signed distances; closest: (n, 3) their closest surface points.
        query: the object's signed distance query, points (k, 3) -> (distance, closest, normal).
        bounds: sound bounds of the signed distance (a closed mesh's distance grid): a cap point
            whose lower bound is not below its far point's distance cannot be the deepest and is
            not queried (the result is the same).
        memo, ids: a :class:`CapMemo` kept over the calls of one refinement, and each sphere's
            row in it (n,): a cap point's last exact distance, less or plus how far the point has
            moved since, bounds its distance now (1-Lipschitz); only the cap points that can be
            the deepest are queried, one of them the one with the lowest upper bound (the result
            is the same, to :data:`BOUND_SLACK_M`).
    """
    c = np.asarray(centre, dtype=np.float64).reshape(-1, 3)
    r = np.asarray(radius, dtype=np.float64).reshape(-1)
    d = np.asarray(d_centre, dtype=np.float64).reshape(-1)
    out = d - r
    todo = np.flatnonzero((r > 0.0) & (d > 1e-9) & (d < r))
    if len(todo) == 0:
        return out
    u = (np.asarray(closest, dtype=np.float64).reshape(-1, 3)[todo] - c[todo]) / d[todo, None]
    dirs = _cap_directions(u, CAP_ANGLES_RAD, CAP_POINTS)  # (t, 19, 3)
    X = c[todo, None, :] + r[todo, None, None] * dirs
    # the far point first: the cap around it matters only where the far point is tight
    d0, c0, _ = query(X[:, 0])
    d0 = np.asarray(d0, dtype=np.float64).reshape(-1)
    way = np.asarray(c0, dtype=np.float64).reshape(-1, 3) - X[:, 0]  # the far point's nearest way out
    norm = np.linalg.norm(way, axis=1)
    back = np.einsum("ij,ij->i", way, u) <= EXIT_BACKWARD_COS * np.maximum(norm, 1e-12)
    tight = np.flatnonzero((d0 < 0.0) & back)
    if len(tight) == 0:
        return out
    k = X.shape[1] - 1
    Y = X[tight, 1:]  # (t, k, 3)
    dx = np.repeat(d0[tight], k).reshape(len(tight), k)  # a cap point that cannot go deeper: the far point's
    top = d0[tight].copy()  # an upper bound of the deepest point's distance
    force = np.zeros(dx.shape, dtype=bool)
    ask = np.ones(dx.shape, dtype=bool)
    rows = None
    if memo is not None and ids is not None:
        rows = np.asarray(ids, dtype=np.int64)[todo[tight]]
        have = memo.have[rows]
        if have.any():
            step = np.linalg.norm(Y - memo.X[rows], axis=2)
            ub = np.where(have, memo.d[rows] + step, np.inf)
            j = np.argmin(ub, axis=1)
            ubj = ub[np.arange(len(tight)), j]
            low = ubj < top
            force[np.flatnonzero(low), j[low]] = True  # its exact value is at most the new bound
            top = np.minimum(top, ubj)
            ask = force | ~(have & (memo.d[rows] - step >= top[:, None] - BOUND_SLACK_M))
    if bounds is not None:  # the grid's lower bounds, where the memo has not already decided
        grid = ask & ~force
        if grid.any():
            ask[grid] = bounds(Y[grid])[0] < top[np.nonzero(grid)[0]] - BOUND_SLACK_M
    if ask.any():
        dx[ask] = np.asarray(query(Y[ask])[0], dtype=np.float64).reshape(-1)
        if rows is not None:  # a memo was given
            r_ask, c_ask = np.nonzero(ask)
            memo.X[rows[r_ask], c_ask] = Y[ask]
            memo.d[rows[r_ask], c_ask] = dx[ask]
            memo.have[rows[r_ask], c_ask] = True
    depth = np.maximum(-np.minimum(dx.min(axis=1), d0[tight]), 0.0)
    out[todo[tight]] = np.maximum(-depth, out[todo[tight]])
    return out


@dataclass(frozen=True)
class PierceSkeleton:
    """Axis points of the links and the straight pieces between them (right-hand frames).

    Attributes:
        segment, local: (k,) segment and (k, 3) segment-frame position of each axis point.
        radius: (k,) the link's radius there [m].
        edges: (e, 2) pieces of axis (pairs of points) that lie inside the hand.
        chains: one (j,) array per digit: its axis points from the knuckle to the fingertip.
    """

    segment: IntArray
    local: FloatArray
    radius: FloatArray
    edges: IntArray
    chains: tuple[IntArray, ...]


@lru_cache(maxsize=8)
def _pierce_skeleton_cached(hand: HandModel, spacing: float) -> PierceSkeleton:
    from graspmatch.hand.geometry import palm_spheres

    seg_l: list[int] = []
    loc_l: list[FloatArray] = []
    rad_l: list[float] = []
    edges: list[tuple[int, int]] = []
    # the palm: sphere centres, each joined to its 4 nearest (the segment between two centres
    # lies inside the hull, as does the sphere interpolated along it)
    c, r = palm_spheres(hand)
    for k in range(len(c)):
        seg_l.append(0)
        loc_l.append(c[k])
        rad_l.append(float(r[k]))
    D = np.linalg.norm(c[:, None] - c[None], axis=2)
    for k in range(len(c)):
        for j in np.argsort(D[k], kind="stable")[1:5]:  # ties in index order, on any CPU
            edges.append((min(k, int(j)), max(k, int(j))))
    # the digits: consecutive axis points of each segment; a child's first point is its
    # parent's last (the joint), so each digit's chain runs knuckle to fingertip
    chains: list[list[int]] = []
    chain_of: dict[int, int] = {}
    for i, seg in enumerate(hand.segments):
        if seg.name == "palm":
            continue
        x = _axis_samples(seg.length, spacing)
        r0, r1 = seg.radius
        ids = []
        for xx in x:
            ids.append(len(seg_l))
            seg_l.append(i)
            loc_l.append(np.array([xx, 0.0, 0.0]))
            rad_l.append(float(r0 + (r1 - r0) * xx / max(seg.length, 1e-12)))
        edges += list(itertools.pairwise(ids))
        if seg.parent in chain_of:
            ch = chain_of[seg.parent]
            chains[ch] += ids[1:]  # the first point is the joint, already the parent's last
        else:
            ch = len(chains)
            chains.append(list(ids))
        chain_of[i] = ch
    return PierceSkeleton(
        np.array(seg_l, dtype=np.int64),
        np.array(loc_l, dtype=np.float64),
        np.array(rad_l, dtype=np.float64),
        np.unique(np.array(edges, dtype=np.int64), axis=0),
        tuple(np.array(ch, dtype=np.int64) for ch in chains),
    )


def pierce_skeleton(hand: HandModel, spacing_m: float = PIERCE_SPACING_M) -> PierceSkeleton:
    """The links' axis points (every ``spacing_m`` along each finger segment, the palm's sphere
    centres) and the pieces of axis between them."""
    return _pierce_skeleton_cached(_right(hand), float(spacing_m))


#: Closest surface points of object-frame points (n, 3) -> (n, 3) [m] (the thin-part probe).
Closest = Callable[[FloatArray], FloatArray]


def _thin_at(X: FloatArray, r: FloatArray, closest: Closest, distance: Distance) -> NDArray[np.bool_]:
    """(n,) whether the part of the object around each inside axis point X (n, 3) is thinner
    than the link's diameter behind it: the point ``2 r`` from X away from X's nearest way out
    is outside again (a wall, a rim, a handle), not inside (a thick body whose edge or corner
    the link cuts: the refinement pushes the link out of that, as it does for the points)."""
    if len(X) == 0:
        return np.zeros(0, dtype=bool)
    way = np.asarray(closest(X), dtype=np.float64).reshape(-1, 3) - X
    n = way / np.maximum(np.linalg.norm(way, axis=1, keepdims=True), 1e-12)
    return np.asarray(distance(X - 2.0 * r[:, None] * n), dtype=np.float64).reshape(-1) >= 0.0


#: Lower and upper bounds of the signed distance at object-frame points (n, 3) -> (n,), (n,) [m]
#: (:meth:`graspmatch.export.distance_grid.DistanceGrid.bounds`).
Bounds = Callable[[FloatArray], tuple[FloatArray, FloatArray]]
#: A bound decides a sign or a certificate only with this much to spare [m]; closer calls are
#: queried exactly, so the test's answers are the exact test's.
BOUND_SLACK_M = 1e-9


def _lazy_distance(X: FloatArray, distance: Distance, bounds: Bounds | None) -> tuple[FloatArray, NDArray[np.bool_]]:
    """Signed distances at X (n, 3) where bounds cannot tell the sign, else the lower bound (its
    sign is the distance's), and which are exact."""
    if bounds is None or len(X) == 0:
        return np.asarray(distance(X), dtype=np.float64).reshape(-1), np.ones(len(X), dtype=bool)
    lo, hi = bounds(X)
    d = np.array(lo, dtype=np.float64)
    q = (lo <= BOUND_SLACK_M) & (hi >= -BOUND_SLACK_M)
    if q.any():
        d[q] = np.asarray(distance(X[q]), dtype=np.float64).reshape(-1)
    return d, q


#: A piece of axis with both ends outside that the ends' bounds cannot certify is cut into this
#: many sub-pieces, and certified when the bounds at their ends can (ours, :func:`_bound_certified`).
CERTIFY_SPLITS = 2


def _bound_certified(
    A: FloatArray, B: FloatArray, lo_a: FloatArray, lo_b: FloatArray, bounds: Bounds, splits: int = CERTIFY_SPLITS
) -> NDArray[np.bool_]:
    """(m,) True where the segment from A (m, 3) to B (m, 3), whose ends are outside with lower
    bounds (or exact distances) ``lo_a``, ``lo_b`` (m,), is certified to lie outside the object by
    lower bounds alone: cut into ``splits`` equal sub-pieces, every cut point's lower bound is
    positive and each sub-piece is shorter than its ends' lower bounds together (the balls of
    those radii hold no surface, so they cover the sub-piece with no material; both with
    :data:`BOUND_SLACK_M` to spare).  A certified segment holds no point inside, so the exact
    test (which looks for one at midpoints) answers "clear" on it too."""
    t = np.arange(1, splits) / splits
    S = A[:, None, :] + t[None, :, None] * (B - A)[:, None, :]  # (m, splits - 1, 3): the cut points
    inner = np.asarray(bounds(S.reshape(-1, 3))[0], dtype=np.float64).reshape(len(A), splits - 1)
    lo = np.concatenate([lo_a[:, None], inner, lo_b[:, None]], axis=1)
    sub = np.linalg.norm(B - A, axis=1) / splits
    return (inner > BOUND_SLACK_M).all(axis=1) & (lo[:, :-1] + lo[:, 1:] >= sub[:, None] + BOUND_SLACK_M).all(axis=1)


def pierces(
    P: FloatArray,
    skeleton: PierceSkeleton,
    distance: Distance,
    *,
    levels: int = PIERCE_LEVELS,
    d: FloatArray | None = None,
    thin_only: Closest | None = None,
    bounds: Bounds | None = None,
) -> tuple[NDArray[np.bool_], FloatArray]:
    """Whether each posed hand's links pass through a part of the object (module docstring).

    Args:
        P: (n, k, 3) the skeleton's axis points of n posed hands, object frame [m].
        skeleton: the :class:`PierceSkeleton` the points come from.
        distance: the object's signed distance (1-Lipschitz, negative inside).
        levels: halvings of an uncertain piece of axis.
        d: (n, k) the signed distances at ``P`` when already known.
        thin_only: the object's closest-point query: then only parts thinner than the link's
            diameter count (:func:`_thin_at`; pruning's form, ``Params.pierce_thin_only``); an
            axis cutting a thick body's edge is left to the collision check and the refinement.
        bounds: sound bounds of ``distance`` (a closed mesh's distance grid): a point's sign and
            a piece's certificate come from them where they decide with :data:`BOUND_SLACK_M`
            to spare (a piece the ends' bounds cannot certify is tried again cut at its
            midpoint, :func:`_bound_certified`, before its ends are queried), and from
            ``distance`` elsewhere, so the answers are those of the test with exact distances
            everywhere, for far fewer queries.

    Returns:
        (n,) True where some link pierces, and (n,) the largest link radius at a piercing [m]
        (0 where none): the least the hand must move to clear it.
    """
    n, k = P.shape[:2]
    if d is None:
        dd, kn = _lazy_distance(P.reshape(-1, 3), distance, bounds)
        d, known = dd.reshape(n, k), kn.reshape(n, k)
    else:
        known = np.ones((n, k), dtype=bool)
    out = np.zeros(n, dtype=bool)
    depth = np.zeros(n)
    rad = skeleton.radius
    # along each digit: an inside stretch with outside axis before and after it
    for ch in skeleton.chains:
        inside = d[:, ch] < 0.0
        outside = ~inside
        before = np.maximum.accumulate(outside, axis=1)
        after = np.maximum.accumulate(outside[:, ::-1], axis=1)[:, ::-1]
        hit = inside & before & after
        if thin_only is not None and hit.any():
            ii, jj = np.nonzero(hit)
            hit[ii, jj] = _thin_at(P[ii, ch[jj]], rad[ch[jj]], thin_only, distance)
        rows = hit.any(axis=1)
        out |= rows
        depth = np.maximum(depth, np.where(hit, rad[ch][None, :], 0.0).max(axis=1, initial=0.0))
    # pieces with both ends outside: certify, halve the uncertain ones
    e = skeleton.edges
    cleared = np.zeros((n, len(e)), dtype=bool)  # pieces the bounds certify between their ends
    if not known.all():  # the ends of pieces the bounds cannot certify: exact, each point once
        L0 = np.linalg.norm(P[:, e[:, 1]] - P[:, e[:, 0]], axis=2)
        da, db = d[:, e[:, 0]], d[:, e[:, 1]]
        lazy = (da > 0.0) & (db > 0.0) & (da + db < L0 + BOUND_SLACK_M) & ~out[:, None]
        if bounds is not None and lazy.any():  # first the bounds at points between the ends
            ii, jj = np.nonzero(lazy)
            ok = _bound_certified(P[ii, e[jj, 0]], P[ii, e[jj, 1]], da[ii, jj], db[ii, jj], bounds)
            cleared[ii[ok], jj[ok]] = True
            lazy &= ~cleared
        need = np.zeros((n, k), dtype=bool)
        ii, jj = np.nonzero(lazy)
        need[ii, e[jj, 0]] = True
        need[ii, e[jj, 1]] = True
        need &= ~known
        if need.any():
            d[need] = np.asarray(distance(P[need]), dtype=np.float64).reshape(-1)
            known[need] = True
    pose = np.repeat(np.arange(n), len(e))
    A = P[:, e[:, 0]].reshape(-1, 3)
    B = P[:, e[:, 1]].reshape(-1, 3)
    dA, dB = d[:, e[:, 0]].ravel(), d[:, e[:, 1]].ravel()
    kA, kB = known[:, e[:, 0]].ravel(), known[:, e[:, 1]].ravel()
    r_e = np.tile(np.minimum(rad[e[:, 0]], rad[e[:, 1]]), n)
    if cleared.any():  # certified clear: no point inside, nothing to look for
        keep = ~cleared.ravel()
        pose, A, B, dA, dB = pose[keep], A[keep], B[keep], dA[keep], dB[keep]
        kA, kB, r_e = kA[keep], kB[keep], r_e[keep]
    for _ in range(levels):
        L = np.linalg.norm(B - A, axis=1)
        unsure = (dA > 0.0) & (dB > 0.0) & (dA + dB < L) & ~out[pose]
        lazy = (dA > 0.0) & (dB > 0.0) & (dA + dB < L + BOUND_SLACK_M) & ~out[pose] & ~(kA & kB)
        if lazy.any():  # bounds too loose to certify: exact ends, then the exact test
            ia, ib = np.flatnonzero(lazy & ~kA), np.flatnonzero(lazy & ~kB)
            dA[ia] = np.asarray(distance(A[ia]), dtype=np.float64).reshape(-1)
            dB[ib] = np.asarray(distance(B[ib]), dtype=np.float64).reshape(-1)
            kA[ia], kB[ib] = True, True
            unsure = (dA > 0.0) & (dB > 0.0) & (dA + dB < L) & ~out[pose]
        if not unsure.any():
            break
        A, B, dA, dB, pose, r_e = A[unsure], B[unsure], dA[unsure], dB[unsure], pose[unsure], r_e[unsure]
        kA, kB = kA[unsure], kB[unsure]
        M = 0.5 * (A + B)
        dM, kM = _lazy_distance(M, distance, bounds)
        inside = dM < 0.0
        if thin_only is not None and inside.any():
            ii = np.flatnonzero(inside)
            inside[ii] = _thin_at(M[ii], r_e[ii], thin_only, distance)
        if inside.any():  # material between two outside points: a piercing
            out[pose[inside]] = True
            np.maximum.at(depth, pose[inside], r_e[inside])
        # both halves of the others go on
        A, B = np.concatenate([A, M]), np.concatenate([M, B])
        dA, dB = np.concatenate([dA, dM]), np.concatenate([dM, dB])
        kA, kB = np.concatenate([kA, kM]), np.concatenate([kM, kB])
        pose, r_e = np.concatenate([pose, pose]), np.concatenate([r_e, r_e])
    return out, depth


class PierceCheck:
    """The piercing test of one hand posture under many wrist poses (pruning's form).

    ``PierceCheck(hand, q)(T_object_hand, distance)``: (n,) True where the hand, posed by the
    joint angles ``q`` (21,) and each of the wrist poses (n, 4, 4), has a link through a part of
    the object.
    """

    def __init__(self, hand: HandModel, q: FloatArray, spacing_m: float = PIERCE_SPACING_M) -> None:
        self.skeleton = pierce_skeleton(hand, spacing_m)
        sk = self.skeleton
        self.H = hand.points_on_segments(hand.forward(np.asarray(q, dtype=np.float64)), sk.segment, sk.local)

    def __call__(
        self,
        T_object_hand: FloatArray,
        distance: Distance,
        thin_only: Closest | None = None,
        bounds: Bounds | None = None,
    ) -> NDArray[np.bool_]:
        T = np.asarray(T_object_hand, dtype=np.float64).reshape(-1, 4, 4)
        if len(T) == 0:
            return np.zeros(0, dtype=bool)
        P = np.einsum("nij,kj->nki", T[:, :3, :3], self.H) + T[:, None, :3, 3]
        return pierces(P, self.skeleton, distance, thin_only=thin_only, bounds=bounds)[0]


def pierce_depth(hand: HandModel, q: FloatArray, T_object_hand: FloatArray, distance: Distance) -> float:
    """The largest link radius where the posed hand pierces the object, 0 if it does not [m]
    (the refined grasp's final check)."""
    sk = pierce_skeleton(hand)
    P = hand.points_on_segments(hand.forward(np.asarray(q, dtype=np.float64)), sk.segment, sk.local)
    T = np.asarray(T_object_hand, dtype=np.float64)
    P = P @ T[:3, :3].T + T[:3, 3]
    return float(pierces(P[None], sk, distance)[1][0])
