"""Ferrari-Canny epsilon quality (L1 grasp wrench space), as GraspIt! and Dex-Net define it.

For users from robotics, beside the paper's anatomical Q.  Hand strength plays no part: every
contact may push with a unit normal force.

* Each contact's friction cone (Coulomb, coefficient mu) is approximated by ``n_edges`` edges
  (GraspIt! uses 8): ``f_e = n_in + mu (cos(phi_e) t1 + sin(phi_e) t2)``, with ``n_in = -n_out``
  the inward normal and phi_e = 2 pi e / n_edges, i.e. unit *normal* force on every edge.
* The primitive wrench of an edge is ``(f_e, (p - c) x f_e / rho)`` with ``c`` the centre of mass
  and ``rho`` the **torque-scaling length**; GraspIt! takes the largest distance from the centre of
  mass to the object's surface (vertices) so that forces and torques are commensurate
  (:func:`torque_scale_from_vertices`).
* The L1 grasp wrench space is the convex hull of the union of all primitive wrenches (the sum of
  the contact normal forces is at most 1).  epsilon is the distance from the origin to the nearest
  facet of that hull: the largest wrench norm the grasp can resist in every direction.  It is 0
  when the origin is not strictly inside (no force closure) or the hull is degenerate (fewer than
  7 affinely independent wrenches, e.g. too few contacts).

Computation (ours): the hull of all ``m x n_edges`` wrenches in 6-D has thousands of facets (about
9000 for 14 contacts, 0.1-0.3 s with Qhull) although only the facet nearest the origin matters.
:func:`ferrari_canny_epsilon` finds that facet on the hull of a growing *subset* S of the wrenches
(the expanding-polytope idea of collision detection, EPA): conv(S) lies inside conv(W), so its
nearest facet (distance d, outward unit normal u) gives a lower bound d; the support value
``h(u) = max_w u . w`` over *all* wrenches gives an upper bound (the half-space ``u . x <= h(u)``
holds all of W, so epsilon <= h(u)).  When ``h(u) <= d + SUPPORT_TOL`` the two agree and epsilon =
d; otherwise the wrenches that lie beyond the nearest facets are added to S and the hull is
rebuilt.  S starts as the supports along the 12 coordinate half-axes; it ends with 20-70
of the 100-160 wrenches of a whole-hand grasp.  The value equals the full hull's
(:func:`full_hull_epsilon`) to round-off (tested to 1e-9 on random grasps).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import ConvexHull, QhullError

from graspmatch import params
from graspmatch.quality.anatomical import tangent_basis

FloatArray = NDArray[np.float64]

#: Friction-cone edges (GraspIt!'s default).
DEFAULT_CONE_EDGES = 8
#: The origin counts as inside when it is farther than this from every facet (wrench units).
INSIDE_TOL = 1e-10
#: A wrench counts as beyond a facet of the subset's hull when farther than this (wrench units).
SUPPORT_TOL = 1e-12
#: Facets (nearest first) whose support points are added to the subset per round.
FACETS_PER_ROUND = 4


@dataclass(frozen=True)
class EpsilonResult:
    """Result of :func:`ferrari_canny_epsilon`.

    Attributes:
        epsilon: distance from the origin to the L1 grasp-wrench-space boundary (force units of a
            unit normal force; torques divided by ``torque_scale_m``); 0 without force closure.
        torque_scale_m: the torque-scaling length rho used [m].
        n_edges: friction-cone edges per contact.
        reason: why epsilon is 0, or None.
    """

    epsilon: float
    torque_scale_m: float
    n_edges: int
    reason: str | None = None


def torque_scale_from_vertices(vertices: FloatArray, center_of_mass: FloatArray) -> float:
    """GraspIt!'s torque scaling: the largest distance [m] from the centre of mass to a vertex."""
    v = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    return float(np.max(np.linalg.norm(v - np.asarray(center_of_mass, dtype=np.float64), axis=1)))


def primitive_wrenches(
    positions: FloatArray,
    normals_out: FloatArray,
    center_of_mass: FloatArray,
    *,
    mu: float,
    n_edges: int,
    torque_scale_m: float,
) -> FloatArray:
    """(m * n_edges, 6) primitive wrenches of the friction-cone edges (see module docstring)."""
    p = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    n = np.asarray(normals_out, dtype=np.float64).reshape(-1, 3)
    n = n / np.linalg.norm(n, axis=1, keepdims=True)
    t1, t2 = tangent_basis(n)
    phi = 2.0 * np.pi * np.arange(n_edges) / n_edges
    f = -n[:, None, :] + mu * (
        np.cos(phi)[None, :, None] * t1[:, None, :] + np.sin(phi)[None, :, None] * t2[:, None, :]
    )  # (m, e, 3)
    r = p - np.asarray(center_of_mass, dtype=np.float64).reshape(1, 3)
    tau = np.cross(r[:, None, :], f) / torque_scale_m
    return np.concatenate([f, tau], axis=2).reshape(-1, 6)


def ferrari_canny_epsilon(
    positions: FloatArray,
    normals_out: FloatArray,
    center_of_mass: FloatArray,
    *,
    torque_scale_m: float,
    mu: float = params.Params().mu,
    n_edges: int = DEFAULT_CONE_EDGES,
) -> EpsilonResult:
    """Ferrari-Canny epsilon (L1) of point contacts with Coulomb friction.

    Args:
        positions: (m, 3) contact points on the object [m] (any frame, the same as the others).
        normals_out: (m, 3) the object's outward surface normals there.
        center_of_mass: (3,) torque reference point [m].
        torque_scale_m: torque-scaling length rho [m] (GraspIt!: max distance from the centre of
            mass to the surface, :func:`torque_scale_from_vertices`).
        mu: friction coefficient (default 0.5).
        n_edges: friction-cone edges (default 8, GraspIt!).
    """
    if not (torque_scale_m > 0 and np.isfinite(torque_scale_m)):
        raise ValueError(f"torque scale must be a positive length, got {torque_scale_m}")
    if n_edges < 3:
        raise ValueError(f"a friction cone needs at least 3 edges, got {n_edges}")
    p = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    if len(p) == 0:
        return EpsilonResult(0.0, torque_scale_m, n_edges, "no contacts")
    W = primitive_wrenches(p, normals_out, center_of_mass, mu=mu, n_edges=n_edges, torque_scale_m=torque_scale_m)
    if np.linalg.matrix_rank(W - W.mean(axis=0), tol=1e-9) < 6:
        return EpsilonResult(0.0, torque_scale_m, n_edges, "the wrench space is degenerate (rank < 6)")
    try:
        dist = _nearest_facet_distance(W)
    except QhullError:
        try:
            dist = full_hull_epsilon(W)
        except QhullError:
            return EpsilonResult(0.0, torque_scale_m, n_edges, "the wrench space is degenerate (Qhull)")
    if dist <= INSIDE_TOL:
        return EpsilonResult(0.0, torque_scale_m, n_edges, "no force closure (origin not inside)")
    return EpsilonResult(float(dist), torque_scale_m, n_edges)


def full_hull_epsilon(W: FloatArray) -> float:
    """Signed distance from the origin to the nearest facet of the hull of all wrenches W (k, 6)
    (negative when the origin is outside); the reference for :func:`ferrari_canny_epsilon`."""
    hull = ConvexHull(W)
    # facets: normal . x + offset <= 0 inside, unit normals; distance of the origin = -offset
    return float((-hull.equations[:, -1]).min())


def _nearest_facet_distance(W: FloatArray) -> float:
    """:func:`full_hull_epsilon` by the expanding subset hull (module docstring).

    Raises QhullError when even the full set is degenerate for Qhull.
    """
    dirs = np.vstack([np.eye(6), -np.eye(6)])
    start = np.unique(np.argmax(dirs @ W.T, axis=1))
    in_s = np.zeros(len(W), dtype=bool)
    in_s[start] = True
    try:
        hull = ConvexHull(W[start])
    except QhullError:  # the axis supports span less than 6-D: start from every wrench
        return full_hull_epsilon(W)
    for _ in range(len(W) + 1):
        eq = hull.equations
        dist = -eq[:, -1]
        # nearest facets first; ties by facet order (Qhull's facet list is deterministic)
        near = np.argsort(dist, kind="stable")[:FACETS_PER_ROUND]
        h = eq[near, :6] @ W.T  # (f, k) heights of every wrench over each facet's plane
        beyond = h.max(axis=1) > dist[near] + SUPPORT_TOL
        if not beyond[0]:
            return float(dist[near[0]])  # certified: the nearest facet is a facet of conv(W)
        add = np.unique(np.argmax(h[beyond], axis=1))
        add = add[~in_s[add]]
        if len(add) == 0:  # beyond only by round-off of points already in S
            return float(dist[near[0]])
        in_s[add] = True
        # rebuilt, not updated: Qhull's incremental mode exits the process on some precision
        # errors of nearly symmetric grasps (scipy 1.17)
        hull = ConvexHull(W[in_s])
    return full_hull_epsilon(W)
