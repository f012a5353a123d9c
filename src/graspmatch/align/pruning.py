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
    on that distance (:class:`DistanceBound`, built once per query) first drops, in one lookup
    for all contacts, the candidates with a contact surely too far (lossless); then contacts are
    tested one at a time with the tree over the surviving candidates (early rejection).
(b) *Collisions*: the 38 potential contact points of the posed hand
    (``hand.contact_positions(record.q)`` mapped by the new ``T_object_hand``) must not be deeper
    than ``max_penetration_m`` (1.5 cm) inside the object, by the exact signed distance
    :meth:`~graspmatch.objects.GraspObject.signed_distance`, one call for all candidates.  With
    ``Params.link_collision`` (fast mode, ours), no link of the hand may pass through a part of
    the object (:class:`graspmatch.thinwall.PierceCheck`): points alone miss a 2 mm wall.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from graspmatch.align.descriptors import FloatArray, IntArray, PoseTriangle, fit_triangles
from graspmatch.align.index import DistanceBound, PointIndex
from graspmatch.database.record import GraspRecord
from graspmatch.hand.model import HandModel
from graspmatch.objects import GraspObject
from graspmatch.params import Params
from graspmatch.sampling import OrientedPoints
from graspmatch.thinwall import PierceCheck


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
    then contacts are tested in ``order`` with the tree over the candidates still alive.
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
    for c in order:
        if len(alive) == 0:
            break
        Ra = R[alive]
        y = Ra @ C[c] + t[alive]
        dist, nn = tree.query(y, distance_upper_bound=tol)
        ok = np.isfinite(dist)
        ok[ok] = np.einsum("ij,ij->i", Ra[ok] @ Cn[c], points.normals[nn[ok]]) >= cos_tol
        alive = alive[ok]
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
    if len(alive) == 0:
        return out
    T, Y = T[alive], Y[alive]
    n = len(alive)
    Yn = np.einsum("nij,kj->nki", T[:, :3, :3], Cn)
    dist, nn = tree.query(Y.reshape(-1, 3), distance_upper_bound=params.contact_distance_tol_m)
    ok = np.isfinite(dist)
    nn = np.where(ok, nn, 0)
    cos_tol = math.cos(params.contact_normal_tol_rad)
    ok &= np.einsum("ij,ij->i", Yn.reshape(-1, 3), points.normals[nn]) >= cos_tol
    ok = ok.reshape(n, m)
    out[alive] = ok[:, order[-3:]].all(axis=1) & (ok.sum(axis=1) >= need)
    return out


_Kept = tuple[FloatArray, IntArray, FloatArray, FloatArray, int]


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
    ) -> None:
        self.record, self.obj, self.index, self.tri, self.params = record, obj, index, tri, params
        self.C, self.Cn = record.contact_positions, record.contact_normals
        m = len(self.C)
        # the triangle's own contacts nearly always pass: test the others first
        rest = np.setdiff1d(np.arange(m), tri.index)
        self.order = np.concatenate([rest, tri.index])
        self.H38 = hand.contact_positions(record.q)  # (38, 3) hand frame
        self.pierce = PierceCheck(hand, record.q) if params.link_collision else None  # issue 13
        self.T_rec = record.T

    def __call__(self, cand: IntArray) -> _Kept:
        """(T_fit, cand, max penetration, signed distances (n, 38), n after the contact check)
        of the candidates (k, 3) that pass both checks."""
        z = np.zeros
        none: _Kept = (z((0, 4, 4)), z((0, 3), dtype=np.int64), z(0), z((0, 38)), 0)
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
        # (b) the 38 potential contact points: exact signed distance, one call
        T_new = T_fit @ self.T_rec
        P38 = np.einsum("nij,kj->nki", T_new[:, :3, :3], self.H38) + T_new[:, None, :3, 3]
        sd = self.obj.signed_distance(P38.reshape(-1, 3)).distance.reshape(len(T_new), -1)
        pen = np.maximum(-sd.min(axis=1), 0.0)
        ok = pen <= p.max_penetration_m
        if self.pierce is not None and ok.any():  # no link through a part of the object (thin walls)
            ok[ok] = ~self.pierce(T_new[ok], lambda P: self.obj.signed_distance(P).distance)
        return T_fit[ok], cand[ok], pen[ok], sd[ok], n_contact
