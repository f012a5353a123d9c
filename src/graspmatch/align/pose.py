"""Align one database pose to a query object: search, prune, report (:func:`align_pose`)."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from graspmatch._parallel import IdleCores
from graspmatch.align.descriptors import FloatArray, IntArray, pose_triangle
from graspmatch.align.fast_search import _fast_rounds, _shuffled, _TriangleSearch
from graspmatch.align.index import PointIndex, index_points
from graspmatch.align.paper_search import match_paper
from graspmatch.align.pruning import _Pruner
from graspmatch.database.record import GraspRecord
from graspmatch.features import FeatureSet, object_features
from graspmatch.hand.model import HandModel
from graspmatch.objects import GraspObject
from graspmatch.params import Params
from graspmatch.sampling import OrientedPoints
from graspmatch.transforms import apply_T


@dataclass(frozen=True)
class AlignmentResult:
    """Valid alignments of one pose to one object, and how many candidates each stage kept.

    Attributes:
        pose: record name.
        mode: "paper" or "fast".
        n_triangles_tested: (object triangle, vertex order) pairs checked against the pose
            triangle (paper: 6 per object feature; fast: the shell pairs tested).
        n_triangle_matches: of those, how many matched.
        n_candidates: matches passed to pruning (fast mode may subsample; paper: all).
        n_after_contact_check: candidates that kept every contact (pruning a).
        n_valid: candidates that also passed the collision check (pruning b).
        T_object_hand: (n_valid, 4, 4) wrist poses in the query object frame [m].
        T_fit: (n_valid, 4, 4) the fitted transforms (query object <- database object).
        object_triangles: (n_valid, 3) indices into ``points`` of the matched triangle, in the
            order of the pose triangle's vertices.
        contact_ids: (m,) contact ids of the pose (as in ``record.contacts``).
        contact_positions: (n_valid, m, 3) the pose's contacts moved onto the object [m].
        contact_normals: (n_valid, m, 3) their normals, rotated likewise.
        contact_distance: (n_valid, m) distance to the nearest oriented point of the whole
            surface (``index.surface``) [m] (pruning a).
        contact_normal_angle: (n_valid, m) angle to that point's normal [rad] (pruning a).
        contact_signed_distance: (n_valid, m) exact signed distance to the mesh [m] (computed
            when first read).
        max_penetration: (n_valid,) deepest of the 38 hand points inside the object [m] (>= 0;
            computed when first read).
        seconds: wall time of :func:`align_pose` [s].
    """

    pose: str
    mode: str
    n_triangles_tested: int
    n_triangle_matches: int
    n_candidates: int
    n_after_contact_check: int
    n_valid: int
    T_object_hand: FloatArray
    T_fit: FloatArray
    object_triangles: IntArray
    contact_ids: IntArray
    contact_positions: FloatArray
    contact_normals: FloatArray
    contact_distance: FloatArray
    contact_normal_angle: FloatArray
    seconds: float
    #: the object and the pose's 38 potential contact points (hand frame), for the properties
    obj: GraspObject | None = field(default=None, repr=False, compare=False)
    hand_points: FloatArray | None = field(default=None, repr=False, compare=False)

    @cached_property
    def _signed_distances(self) -> FloatArray:
        """(n_valid, 38) exact signed distances of the 38 hand points of each alignment."""
        if self.n_valid == 0 or self.obj is None or self.hand_points is None:
            return np.zeros((self.n_valid, 38))
        T = self.T_object_hand
        P = np.einsum("nij,kj->nki", T[:, :3, :3], self.hand_points) + T[:, None, :3, 3]
        return self.obj.signed_distance(P.reshape(-1, 3)).distance.reshape(self.n_valid, -1)

    @cached_property
    def max_penetration(self) -> FloatArray:
        """(n_valid,) deepest of the 38 hand points inside the object [m] (>= 0)."""
        if self.n_valid == 0:
            return np.zeros(0)
        return np.maximum(-self._signed_distances.min(axis=1), 0.0)

    @cached_property
    def contact_signed_distance(self) -> FloatArray:
        """(n_valid, m) exact signed distance of the pose's contacts to the mesh [m]."""
        m = len(self.contact_ids)
        if self.n_valid == 0 or self.obj is None:
            return np.zeros((self.n_valid, m))
        if self.hand_points is not None and self._contacts_are_hand_points:
            return self._signed_distances[:, self.contact_ids]
        P = self.contact_positions.reshape(-1, 3)
        return self.obj.signed_distance(P).distance.reshape(self.n_valid, m)

    #: whether the record's contacts are its hand points' forward kinematics (as records are written)
    _contacts_are_hand_points: bool = field(default=False, repr=False, compare=False)

    def stage_counts(self) -> dict[str, int]:
        """Candidates left after each stage, in order (for "which stage removed them")."""
        return {
            "triangles tested": self.n_triangles_tested,
            "triangle matches": self.n_triangle_matches,
            "candidates": self.n_candidates,
            "after contact check": self.n_after_contact_check,
            "after collision check": self.n_valid,
        }


def _empty_result(
    record: GraspRecord,
    mode: str,
    m: int,
    t0: float,
    **counts: int,
) -> AlignmentResult:
    z = np.zeros
    base = dict(n_triangles_tested=0, n_triangle_matches=0, n_candidates=0, n_after_contact_check=0)
    base.update(counts)
    return AlignmentResult(
        pose=record.name,
        mode=mode,
        n_valid=0,
        T_object_hand=z((0, 4, 4)),
        T_fit=z((0, 4, 4)),
        object_triangles=z((0, 3), dtype=np.int64),
        contact_ids=record.contact_ids,
        contact_positions=z((0, m, 3)),
        contact_normals=z((0, m, 3)),
        contact_distance=z((0, m)),
        contact_normal_angle=z((0, m)),
        seconds=time.perf_counter() - t0,
        **base,
    )


def align_pose(
    record: GraspRecord,
    obj: GraspObject,
    points: OrientedPoints,
    features: FeatureSet | None,
    params: Params,
    *,
    hand: HandModel,
    max_candidates: int | None = None,
    max_tests: int | None = None,
    max_hubs: int | None = None,
    surface: OrientedPoints | None = None,
    index: PointIndex | None = None,
    cores: IdleCores | None = None,
) -> AlignmentResult:
    """Align a database pose to a query object and prune the poor alignments (Sec. III-C.1-2).

    Args:
        record: the candidate pose (contacts and wrist pose in its database object's frame).
        obj: the query object (object frame, metres).
        points: the query's oriented points (object frame; may be restricted to a region).
        features: the query's pair features (indices into ``points``); paper mode uses one test
            triangle per feature, and builds ``object_features(points, seed=params.seed + 1)``
            when None.  Fast mode uses only their number.
        params: thresholds, ``search`` (``"paper"`` or ``"indexed"``), the ``align_*`` budgets
            and ``seed``.
        hand: the hand model the pose was recorded with (for the 38 collision points).
        max_candidates: indexed search: candidates of the first pruning round, at least (when that
            many triangles match; module docstring, step 4).
        max_tests: indexed search: budget of triangle tests (first pass).
        max_hubs: indexed search: largest number of grid points used as the hub vertex
            (each default: the ``params.align_*`` field).
        surface: the whole object's oriented points for the contact check, when ``points`` is
            a region (default ``points``); ignored when ``index`` is given (it holds its own).
        index: :func:`index_points` of ``points`` (built here when None; pass it to share
            the KD-tree, the grid and the bounds between the poses of one query).
        cores: a forked pool's idle-core count, in one of its workers: a large pruning round
            is then shared with a helper process while a core is idle (the same result).

    Returns:
        The valid alignments and the number of candidates after each stage.
    """
    t0 = time.perf_counter()
    max_candidates = params.align_max_candidates if max_candidates is None else max_candidates
    max_tests = params.align_max_tests if max_tests is None else max_tests
    max_hubs = params.align_max_hubs if max_hubs is None else max_hubs
    tri = pose_triangle(record, params)
    C = record.contact_positions
    Cn = record.contact_normals
    m = len(C)
    if len(points) < 3:
        return _empty_result(record, params.mode, m, t0)
    if index is None:
        index = index_points(points, params, surface=surface)
    elif index.points is not points:
        raise ValueError("align_pose: index was built for other points (use index_points(points))")
    if features is None:
        if params.search == "paper":
            features = object_features(points, density_per_m2=params.features_per_m2, seed=params.seed + 1)
        n_features = max(round(points.area_m2 * params.features_per_m2), 1)
    else:
        n_features = len(features)

    # --- Sec. III-C.1: matching triangles, then Sec. III-C.2: pruning
    prune = _Pruner(record, obj, index, tri, hand, params, cores)
    if params.search == "paper":
        assert features is not None
        matches, n_tested = match_paper(points, features, tri, params)
        kept = prune(matches)
        n_matches, n_cand = len(matches), len(matches)
    else:
        search = _TriangleSearch(index, tri, params, n_features, max_tests, max_hubs)
        pool = _shuffled(search.first(), [params.seed, 1])
        kept, n_cand = _fast_rounds(search, pool, prune, max_candidates, max_tests, [params.seed, 1])
        n_tested, n_matches = search.n_tested, len(search.matches)
    T_fit, cand, n_contact = kept
    counts = dict(
        n_triangles_tested=int(n_tested),
        n_triangle_matches=int(n_matches),
        n_candidates=int(n_cand),
        n_after_contact_check=int(n_contact),
    )
    n_valid = len(T_fit)
    if n_valid == 0:
        return _empty_result(record, params.mode, m, t0, **counts)

    # --- report the contacts of the valid alignments
    T_new = T_fit @ record.T
    R = T_fit[:, :3, :3]
    Cp = np.einsum("nij,kj->nki", R, C) + T_fit[:, None, :3, 3]
    Cq = np.einsum("nij,kj->nki", R, Cn)
    dist, nn = index.tree.query(Cp.reshape(-1, 3))
    cosang = np.einsum("ij,ij->i", Cq.reshape(-1, 3), index.surface.normals[nn])
    ang = np.arccos(np.clip(cosang, -1.0, 1.0))
    # the contacts are potential contact points of the hand: their signed distances are the hand
    # points' when the record's contact positions are the forward kinematics' (as records are written)
    fk = bool(np.abs(apply_T(record.T, prune.H38[record.contact_ids]) - C).max() <= 1e-6)
    return AlignmentResult(
        pose=record.name,
        mode=params.mode,
        n_valid=n_valid,
        T_object_hand=T_new,
        T_fit=T_fit,
        object_triangles=cand,
        contact_ids=record.contact_ids,
        contact_positions=Cp,
        contact_normals=Cq,
        contact_distance=dist.reshape(n_valid, m),
        contact_normal_angle=ang.reshape(n_valid, m),
        seconds=time.perf_counter() - t0,
        obj=obj,
        hand_points=prune.H38,
        _contacts_are_hand_points=fk,
        **counts,
    )
