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
d; otherwise the support point (the wrench farthest beyond that facet) joins S.  S starts as the
supports along the 12 coordinate half-axes; it ends with 20-40 of the 100-160 wrenches of a
whole-hand grasp, after 10-20 additions.  A value h(u) <= INSIDE_TOL ends the search at once (no
force closure).

Only the starting hull comes from Qhull (scipy ConvexHull, triangulated 'Qt', with its facet
adjacency); each addition updates it in place (:class:`_Hull`, beneath-beyond): the facets that
see the new point are removed and every horizon ridge gets a new simplex through the point.  The
new facet's plane is the member of the pencil of planes through the ridge (spanned by the planes
of its two old facets) that passes through the point, a weighted sum of two known planes with no
linear system to solve; a point on a kept facet's plane (within COPLANAR_TOL, as on symmetric
grasps where a contact's 8 cone wrenches are coplanar) inherits that plane exactly.  Anything the
update does not handle exactly -- an ill-conditioned pencil (PENCIL_TOL), a horizon that is not a
closed cycle of ridges, or, at the end, a point of S more than HOLDS_TOL outside an updated facet
-- hands over to Qhull, which rebuilds the hull of S, and the search goes on; a Qhull precision
error falls back to the full hull.  The value equals the full hull's (:func:`full_hull_epsilon`)
to round-off (tested to 1e-9 on random grasps of 2-16 contacts, also with every hand-over forced).

Measured with ``python benchmarks/bench_quality.py --repeats 100`` (wall-time medians on 2 cores
shared with other work, load average 0.4-2.7; the previous search, which rebuilt the subset hull
with Qhull every round and added the supports of the 4 nearest facets per round, measured
alternately in the same runs): 12-contact example grasp 3.4-4.5 ms (previous 9.8-13.5 ms,
2.6-3.1x), all 20 contacts 3.3-5.0 ms (previous 6.0-8.6 ms, 1.7-1.9x), median over 40 random
grasps of 8-16 contacts 3.2-5.0 ms (previous 8.3-12.3 ms, 2.1-2.6x).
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
#: A point counts as on a facet's plane (the facet is kept, not replaced) within this height.
COPLANAR_TOL = 1e-12
#: The incremental update hands over to Qhull when a new plane's pencil combination loses more
#: than this fraction of its length (the two facets of the ridge nearly opposite).
PENCIL_TOL = 1e-6
#: The updated facets must hold every point of the subset to this height, else Qhull rebuilds.
HOLDS_TOL = 1e-9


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


#: Ridge keys are 4 vertex indices as digits in base len(W) + 1, exact in float64 below 2**53.
_MAX_INCREMENTAL = 9000
# The ridges of a 5-simplex: its vertices but the j-th.
_DROP6 = np.array([[c for c in range(6) if c != j] for j in range(6)])


def _subridge_key_matrix(base: int) -> FloatArray:
    """(5, 5) matrix K: for a sorted ridge r (5 vertex indices < base), ``(r @ K)[i]`` is the key
    of r without r[i] (its 4 remaining indices as digits in ``base``, exact in float64)."""
    K = np.zeros((5, 5))
    for i in range(5):
        rest = [c for c in range(5) if c != i]
        for pos, c in enumerate(rest):
            K[c, i] = float(base) ** (3 - pos)
    return K


class _Unsafe(Exception):
    """The incremental update met a case it does not handle exactly; rebuild with Qhull."""


class _Hull:
    """Triangulated hull of a subset of W, updated point by point (beneath-beyond).

    Facet i is the 5-simplex ``V[i]`` (indices into W) on the plane ``E[i, :6] . x + E[i, 6] = 0``
    (unit outward normal, inside <= 0, so ``-E[i, 6]`` is the origin's distance); ``NB[i, k]`` is
    the facet across the ridge opposite ``V[i, k]``.  Slots of removed facets are reused; free
    slots have ``E = (0, ..., 0, -inf)`` (never visible, never nearest).  Starts from Qhull's
    triangulated hull ('Qt').
    """

    def __init__(self, W: FloatArray, idx: NDArray[np.intp]) -> None:
        hull = ConvexHull(W[idx])
        m = len(hull.simplices)
        nb = hull.neighbors
        # every facet must be its neighbours' neighbour, or the ridge bookkeeping is void
        if not (nb[nb] == np.arange(m)[:, None, None]).any(axis=2).all():
            raise QhullError("inconsistent facet adjacency")
        cap = max(1024, 4 * m)
        self.V = np.zeros((cap, 6), dtype=np.intp)
        self.NB = np.zeros((cap, 6), dtype=np.intp)
        self.E = np.zeros((cap, 7))
        self.E[:, 6] = -np.inf
        self.V[:m] = idx[hull.simplices]
        self.NB[:m] = nb
        self.E[:m] = hull.equations
        self.m = m  # slots in use (alive or free)
        self.W = W
        self.W1 = np.hstack([W, np.ones((len(W), 1))])
        self.K = _subridge_key_matrix(len(W) + 1)

    def _grow(self, need: int) -> None:
        cap = len(self.E)
        while cap < need:
            cap *= 2
        for name in ("V", "NB", "E"):
            a = getattr(self, name)
            b = np.zeros((cap, a.shape[1]), dtype=a.dtype)
            b[: len(a)] = a
            setattr(self, name, b)
        self.E[self.m :, 6] = -np.inf

    def insert(self, p: int) -> None:
        """Add W[p], which lies beyond at least one facet by more than COPLANAR_TOL.

        The facets that see p are removed; each horizon ridge (between a removed facet g and a
        kept facet f) gets the new facet ridge + p.  Its plane is the one of the pencil through
        the ridge that passes through p: ``s_g (f's plane) - s_f (g's plane)`` with s the heights
        of p over f and g, so no linear system is solved and the orientation comes out outward.
        A facet that p lies on (``|s_f| <= COPLANAR_TOL``) counts as kept and its plane is
        inherited exactly (the new simplex lies in it).
        """
        m = self.m
        V, NB, E = self.V, self.NB, self.E
        s = E[:m] @ self.W1[p]
        vis = s > COPLANAR_TOL
        gi = np.flatnonzero(vis)
        g, j = np.nonzero(~vis[NB[gi]])
        g = gi[g]
        f = NB[g, j]
        h = len(g)
        R = np.sort(V[g[:, None], _DROP6[j]], axis=1)  # (h, 5) horizon ridges
        sg = s[g]
        sf = s[f]
        sf[sf >= -COPLANAR_TOL] = 0.0
        e = sg[:, None] * E[f] - sf[:, None] * E[g]
        nn = np.sqrt(np.einsum("ij,ij->i", e[:, :6], e[:, :6]))
        if not np.all(nn > PENCIL_TOL * (sg - sf)):
            raise _Unsafe("f and g nearly opposite: the pencil plane is ill-conditioned")
        # the new facets' mutual adjacency: the one opposite R[:, i] shares R minus R[:, i], and
        # each such 4-subset (a ridge of the horizon) must occur exactly twice
        keys = (R @ self.K).ravel()
        order = np.argsort(keys, kind="stable")
        ks = keys[order]
        if len(ks) % 2 or not np.array_equal(ks[0::2], ks[1::2]) or not (ks[2::2] > ks[1:-1:2]).all():
            raise _Unsafe("the horizon is not a closed ridge cycle")
        k = len(gi)
        if h <= k:
            new, free = gi[:h], gi[h:]
        else:
            if m + h - k > len(E):
                self._grow(m + h - k)
                V, NB, E = self.V, self.NB, self.E
            new, free = np.concatenate([gi, np.arange(m, m + h - k)]), gi[:0]
            self.m = m + h - k
        a, c = order[0::2], order[1::2]
        qa, qc = a // 5, c // 5
        nbn = np.empty((h, 6), dtype=np.intp)
        flat = nbn.reshape(-1)
        flat[a + qa] = new[qc]  # row a // 5, column a % 5 of the (h, 6) array
        flat[c + qc] = new[qa]
        nbn[:, 5] = f
        NB[f, np.argmax(NB[f] == g[:, None], axis=1)] = new  # f's side of the ridge
        V[new, :5] = R
        V[new, 5] = p
        NB[new] = nbn
        E[new] = e / nn[:, None]
        E[free] = 0.0
        E[free, 6] = -np.inf

    def nearest(self) -> int:
        return int(np.argmax(self.E[: self.m, 6]))  # largest offset = smallest distance

    def holds(self, in_s: NDArray[np.bool_]) -> bool:
        """Every point of the subset lies inside every facet's plane (to HOLDS_TOL)."""
        E = self.E[: self.m]
        E = E[np.isfinite(E[:, 6])]
        return bool((E @ self.W1[in_s].T).max() <= HOLDS_TOL)


def _nearest_facet_distance(W: FloatArray) -> float:
    """:func:`full_hull_epsilon` by the expanding subset hull (module docstring), when it is
    positive; a value <= INSIDE_TOL otherwise.

    Raises QhullError when even the full set is degenerate for Qhull.
    """
    if len(W) >= _MAX_INCREMENTAL:  # ridge keys would not be exact in float64
        return _rebuilt_nearest_facet_distance(W)
    dirs = np.vstack([np.eye(6), -np.eye(6)])
    start = np.unique(np.argmax(dirs @ W.T, axis=1))
    in_s = np.zeros(len(W), dtype=bool)
    in_s[start] = True
    try:
        hull = _Hull(W, start)
    except QhullError:  # the axis supports span less than 6-D: start from every wrench
        return full_hull_epsilon(W)
    rebuilt = True  # the current facets are Qhull's, not updated
    for _ in range(len(W) + 1):
        i = hull.nearest()
        d = -hull.E[i, 6]
        heights = W @ hull.E[i, :6]
        j = int(np.argmax(heights))
        if heights[j] <= INSIDE_TOL:  # a half-space through (nearly) the origin holds all W
            return float(heights[j])
        if heights[j] <= d + SUPPORT_TOL or in_s[j]:
            # certified: the nearest facet is a facet of conv(W) (or beyond only by round-off
            # of a point already in S), provided the updated facets still hold S
            if rebuilt or hull.holds(in_s):
                return float(d)
        else:
            in_s[j] = True
            try:
                hull.insert(j)
                rebuilt = False
                continue
            except _Unsafe:
                pass
        try:  # hand over to Qhull: the hull of S rebuilt, then updated again
            hull = _Hull(W, np.flatnonzero(in_s))
        except QhullError:
            return full_hull_epsilon(W)
        rebuilt = True
    return full_hull_epsilon(W)


def _rebuilt_nearest_facet_distance(W: FloatArray) -> float:
    """The previous method, kept for comparison (benchmarks/bench_quality.py): the same
    expanding subset, but the supports of the 4 nearest facets are added per round and the hull
    is rebuilt by Qhull every round."""
    dirs = np.vstack([np.eye(6), -np.eye(6)])
    start = np.unique(np.argmax(dirs @ W.T, axis=1))
    in_s = np.zeros(len(W), dtype=bool)
    in_s[start] = True
    try:
        hull = ConvexHull(W[start])
    except QhullError:
        return full_hull_epsilon(W)
    for _ in range(len(W) + 1):
        eq = hull.equations
        dist = -eq[:, -1]
        near = np.argsort(dist, kind="stable")[:4]
        h = eq[near, :6] @ W.T
        beyond = h.max(axis=1) > dist[near] + SUPPORT_TOL
        if not beyond[0]:
            return float(dist[near[0]])
        add = np.unique(np.argmax(h[beyond], axis=1))
        add = add[~in_s[add]]
        if len(add) == 0:
            return float(dist[near[0]])
        in_s[add] = True
        hull = ConvexHull(W[in_s])
    return full_hull_epsilon(W)
