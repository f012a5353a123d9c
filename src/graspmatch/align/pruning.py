"""Pruning of candidate alignments (paper Sec. III-C.2).

Pruning (Sec. III-C.2), vectorised over all candidates
------------------------------------------------------
(a) *Contacts*: every contact of the pose, moved by ``T_fit``, must be within
    ``contact_distance_tol_m`` (1 cm) of its nearest oriented point of the object and its normal
    within ``contact_normal_tol_rad`` (1 rad) of that point's normal (a ``cKDTree`` over the
    whole object's points, ``surface=``, when the triangles come from a region; the paper tests
    against "the object's oriented point representation", so a contact just outside a highlighted
    region still counts).  Both modes
    use this paper test (ours: fast mode keeps it too, so that a transform found by both modes is
    judged identically; it is also faster than the exact distance).  A voxel field of lower bounds
    on that distance (:class:`DistanceBound`, built once per query) drops a contact surely too
    far without a tree query (lossless).  Contacts are tested one at a time over the candidates
    still alive (early rejection), in the order a small sample of the candidates says drops them
    soonest (failure rate against time; ours: the answer does not depend on the order).
(b) *Collisions*: the 38 potential contact points of the posed hand
    (``hand.contact_positions(record.q)`` mapped by the new ``T_object_hand``) must not be deeper
    than ``max_penetration_m`` (1.5 cm) inside the object, by the exact signed distance
    :meth:`~graspmatch.objects.GraspObject.signed_distance`.  Lossless shortcut (ours): a point
    surely within ``max_penetration_m`` of an oriented point of the whole surface (by the contact
    check's voxel field, :func:`too_deep`) is within that distance of the surface, so it cannot be
    that deep, and a point outside the field's box is outside the object; only the other points
    get the generalised winding number (inside or not), and the inside ones the exact signed
    distance (an AABB query each, 10 times the winding number's cost far from the surface).  On
    the YCB baseball (9,000 valid alignments) this took the collision check from 4.9 s to 1.2 s
    (under load).  The exact signed distances of the kept alignments (``max_penetration``,
    ``contact_signed_distance`` of :class:`~graspmatch.align.pose.AlignmentResult`) are computed
    when first read.  With
    ``Params.link_collision`` (fast mode, ours), no link of the hand may pass through a part of
    the object (:class:`graspmatch.thinwall.PierceCheck`): points alone miss a 2 mm wall; with
    ``Params.pierce_thin_only`` (fast mode) only parts thinner than the link's diameter count.

Each candidate is pruned on its own, so a large round can be cut into chunks: in a synthesis's
pose worker, a round of :data:`SPLIT_MIN_CANDIDATES` or more is shared with a helper process
while one of the pool's cores is idle (:class:`graspmatch._parallel.IdleCores`; ours).  On the
YCB baseball, the baseball pose's one round of 9,321 candidates took 1.5-1.8 s alone.
"""

from __future__ import annotations

import math
import time

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from graspmatch._parallel import IdleCores
from graspmatch.align.descriptors import FloatArray, IntArray, PoseTriangle, fit_triangles
from graspmatch.align.index import DistanceBound, PointIndex
from graspmatch.database.record import GraspRecord
from graspmatch.hand.model import HandModel
from graspmatch.objects import GraspObject
from graspmatch.params import Params
from graspmatch.sampling import OrientedPoints
from graspmatch.thinwall import Bounds, PierceCheck

#: The piercing test reads the object's distance grid (:mod:`graspmatch.export.distance_grid`)
#: once it has at least this many axis points to test (ours: about 0.2 s of exact queries, what
#: the grid of a 16k-face scan costs to build); a grid already built is always used.
PIERCE_GRID_MIN_POINTS = 40_000

#: The contact check orders the contacts by their failure rate against their time on the first
#: ``CONTACT_ORDER_SAMPLE`` candidates when more than ``CONTACT_ORDER_MIN_CANDIDATES`` reach the
#: tree (ours; the answer is the same in any order).
CONTACT_ORDER_SAMPLE = 128
CONTACT_ORDER_MIN_CANDIDATES = 1024

#: With idle cores to use (:class:`graspmatch._parallel.IdleCores`), a pruning round of at least
#: ``SPLIT_MIN_CANDIDATES`` candidates is cut into chunks of about ``SPLIT_CHUNK`` (ours: each
#: candidate is pruned on its own, so the kept ones are the same, in the same order).
SPLIT_MIN_CANDIDATES = 4096
SPLIT_CHUNK = 1024


def _contact_check(
    tree: cKDTree,
    points: OrientedPoints,
    C: FloatArray,
    Cn: FloatArray,
    T: FloatArray,
    params: Params,
    order: IntArray,
    bound: DistanceBound | None = None,
) -> NDArray[np.bool_]:
    """(n,) whether every contact of each candidate is near the surface with a close normal.

    C, Cn: (m, 3) contacts and normals (database frame); T: (n, 4, 4) fits.  With ``bound``,
    candidates with a contact surely too far are dropped first (one lookup for all contacts);
    then contacts are tested with the tree over the candidates still alive, in ``order`` or, for
    many candidates, in the order a sample says drops them soonest.
    """
    R, t = T[:, :3, :3], T[:, :3, 3]
    tol = params.contact_distance_tol_m
    if params.contact_min_fraction < 1.0:
        return _contact_count_check(tree, points, C, Cn, T, params, order, bound)
    alive = np.arange(len(T))
    if bound is not None and len(T):
        Y = np.matmul(R, C.T) + t[:, :, None]  # (n, 3, m)
        lb = bound(np.swapaxes(Y, 1, 2))  # (n, m)
        alive = np.flatnonzero(np.all(lb <= tol, axis=1))
    cos_tol = math.cos(params.contact_normal_tol_rad)

    def passes(idx: IntArray, c: int) -> NDArray[np.bool_]:
        """Whether contact ``c`` of the candidates ``idx`` is near the surface with a close normal."""
        Ra = R[idx]
        y = Ra @ C[c] + t[idx]
        dist, nn = tree.query(y, distance_upper_bound=tol)
        ok = np.isfinite(dist)
        ok[ok] = np.einsum("ij,ij->i", Ra[ok] @ Cn[c], points.normals[nn[ok]]) >= cos_tol
        return ok

    if len(alive) > CONTACT_ORDER_MIN_CANDIDATES:
        # every contact must pass, so the order changes only how soon a candidate is dropped,
        # never the answer: on a sample, each contact's failure rate p and its time per
        # candidate c (tree queries differ 8x in cost from one part of the object to another),
        # then the contacts by c / p, the order that minimises the expected time of independent
        # tests (a pose whose fits pass all but one contact: 0.79 s -> 0.2 s on the YCB
        # baseball's light-bulb pose)
        sample = alive[:CONTACT_ORDER_SAMPLE]
        rank = []
        for c in order:
            t0 = time.perf_counter()
            ok = passes(sample, int(c))
            cost = time.perf_counter() - t0
            p = np.count_nonzero(~ok) / len(sample)
            rank.append(cost / p if p > 0 else np.inf)
        order = np.asarray(order)[np.argsort(rank, kind="stable")]
    for c in order:
        if len(alive) == 0:
            break
        alive = alive[passes(alive, int(c))]
    out = np.zeros(len(T), dtype=bool)
    out[alive] = True
    return out


def _contact_count_check(
    tree: cKDTree,
    points: OrientedPoints,
    C: FloatArray,
    Cn: FloatArray,
    T: FloatArray,
    params: Params,
    order: IntArray,
    bound: DistanceBound | None = None,
) -> NDArray[np.bool_]:
    """(n,) the relaxed test (``params.contact_min_fraction < 1``, ours, the fallback of
    :mod:`graspmatch.fallback`): the alignment triangle's contacts (the last three of ``order``)
    and at least ``ceil(fraction x m)`` of all m contacts pass the distance and normal test."""
    n, m = len(T), len(C)
    out = np.zeros(n, dtype=bool)
    need = math.ceil(params.contact_min_fraction * m - 1e-9)
    Y = np.einsum("nij,kj->nki", T[:, :3, :3], C) + T[:, None, :3, 3]
    alive = np.arange(n)
    if bound is not None and n:  # lossless: drop candidates with too many contacts surely too far
        near = bound(Y) <= params.contact_distance_tol_m
        alive = np.flatnonzero(near[:, order[-3:]].all(axis=1) & (near.sum(axis=1) >= need))
    # contact by contact over the candidates still alive (early rejection, the same answer): the
    # triangle's three must pass, then a candidate leaves once more than m - need have failed
    R = T[:, :3, :3]
    cos_tol = math.cos(params.contact_normal_tol_rad)
    fails = np.zeros(n, dtype=np.int64)
    for k, c in enumerate(np.concatenate([order[-3:], order[:-3]])):
        if len(alive) == 0:
            break
        dist, nn = tree.query(Y[alive, c], distance_upper_bound=params.contact_distance_tol_m)
        ok = np.isfinite(dist)
        ok[ok] = np.einsum("ij,ij->i", R[alive[ok]] @ Cn[c], points.normals[nn[ok]]) >= cos_tol
        if k < 3:
            alive = alive[ok]
            continue
        fails[alive[~ok]] += 1
        alive = alive[fails[alive] <= m - need]
    out[alive] = True
    return out


_Kept = tuple[FloatArray, IntArray, int]


def too_deep(obj: GraspObject, bound: DistanceBound, P: FloatArray, depth_m: float) -> NDArray[np.bool_]:
    """(n,) whether each point (n, 3) lies more than ``depth_m`` inside the object.

    Exact signed distances only where the voxel field cannot decide (module docstring, (b)):
    a point outside the field's box (the surface samples' box widened by its margin) is outside
    the object; a point whose voxel lies within ``edt h + sqrt(3) h`` of a surface sample (an
    upper bound: the field holds ``edt h - sqrt(3) h``) is at most that far from the surface.
    """
    out = np.zeros(len(P), dtype=bool)
    if len(P) == 0:
        return out
    k = np.floor((P - bound.lo) / bound.h).astype(np.int64)
    dims = np.array(bound.field.shape)
    inside = np.all((k >= 0) & (k < dims), axis=1)
    kc = np.clip(k, 0, dims - 1)
    upper = bound.field[kc[:, 0], kc[:, 1], kc[:, 2]].astype(np.float64) + 2.0 * math.sqrt(3.0) * bound.h
    unsure = np.flatnonzero(inside & (upper > depth_m))
    if len(unsure):  # the winding number first (10x cheaper far from the surface): outside passes
        unsure = unsure[obj.winding_inside(P[unsure])]
    if len(unsure):
        out[unsure] = obj.signed_distance(P[unsure]).distance < -depth_m
    return out


class _Pruner:
    """Rigid fits and pruning (a) and (b) of candidate triangles of one pose on one object."""

    def __init__(
        self,
        record: GraspRecord,
        obj: GraspObject,
        index: PointIndex,
        tri: PoseTriangle,
        hand: HandModel,
        params: Params,
        cores: IdleCores | None = None,
    ) -> None:
        self.record, self.obj, self.index, self.tri, self.params = record, obj, index, tri, params
        self.cores = cores
        self.C, self.Cn = record.contact_positions, record.contact_normals
        m = len(self.C)
        # the triangle's own contacts nearly always pass: test the others first
        rest = np.setdiff1d(np.arange(m), tri.index)
        self.order = np.concatenate([rest, tri.index])
        self.H38 = hand.contact_positions(record.q)  # (38, 3) hand frame
        self.pierce = PierceCheck(hand, record.q) if params.link_collision else None  # issue 13
        self.T_rec = record.T

    def _bounds(self, n_poses: int) -> Bounds | None:
        """The object's distance-grid bounds for the piercing test of ``n_poses`` wrist poses, when
        they pay for the grid (it is built once per object and kept) and the mesh is closed (the
        test's answers are the same either way: :func:`graspmatch.thinwall.pierces`)."""
        from graspmatch.export.distance_grid import cached_distance_grid, distance_grid

        if not getattr(self.obj, "watertight", False):
            return None
        grid = cached_distance_grid(self.obj)
        if grid is None and n_poses * len(self.pierce.H) >= PIERCE_GRID_MIN_POINTS:  # type: ignore[union-attr]
            grid = distance_grid(self.obj)
        return None if grid is None else grid.bounds

    def __call__(self, cand: IntArray) -> _Kept:
        """(T_fit, cand, n after the contact check) of the candidates (k, 3) that pass both
        checks; in chunks shared with a helper process while a core is idle (``cores``)."""
        if self.cores is None or len(cand) < SPLIT_MIN_CANDIDATES:
            return self._prune(cand)
        cuts = np.linspace(0, len(cand), len(cand) // SPLIT_CHUNK + 1).round().astype(np.int64)
        parts = self.cores.map(lambda k: self._prune(cand[cuts[k] : cuts[k + 1]]), len(cuts) - 1)
        return (
            np.concatenate([k[0] for k in parts]),
            np.concatenate([k[1] for k in parts]),
            sum(k[2] for k in parts),
        )

    def _prune(self, cand: IntArray) -> _Kept:
        z = np.zeros
        none: _Kept = (z((0, 4, 4)), z((0, 3), dtype=np.int64), 0)
        if len(cand) == 0:
            return none
        pts, p = self.index.points, self.params
        T_fit = fit_triangles(self.tri.points, self.tri.normals, pts.points[cand], pts.normals[cand], p.alpha_m_per_rad)
        # (a) every contact near the surface with a close normal
        ok = _contact_check(
            self.index.tree, self.index.surface, self.C, self.Cn, T_fit, p, self.order, self.index.bound
        )
        n_contact = int(ok.sum())
        if n_contact == 0:
            return none
        T_fit, cand = T_fit[ok], cand[ok]
        # (b) the 38 potential contact points no deeper than max_penetration_m
        T_new = T_fit @ self.T_rec
        P38 = np.einsum("nij,kj->nki", T_new[:, :3, :3], self.H38) + T_new[:, None, :3, 3]
        deep = too_deep(self.obj, self.index.bound, P38.reshape(-1, 3), p.max_penetration_m)
        ok = ~deep.reshape(len(T_new), -1).any(axis=1)
        if self.pierce is not None and ok.any():  # no link through a part of the object (thin walls)
            thin = (lambda P: self.obj.signed_distance(P).closest) if p.pierce_thin_only else None
            ok[ok] = ~self.pierce(
                T_new[ok], lambda P: self.obj.signed_distance(P).distance, thin, self._bounds(int(ok.sum()))
            )
        return T_fit[ok], cand[ok], n_contact
