"""Triangle descriptors and the batched rigid fit of alignment (paper Sec. III-C.1, Fig. 9).

Triangle descriptor (Fig. 9)
----------------------------
For vertices ``p_0, p_1, p_2`` with unit normals ``n_0, n_1, n_2`` (outward object normals at the
contacts): edge lengths ``e_k = |p_(k+1) - p_k|`` (indices mod 3: e_0 = |p1 - p0|, e_1 = |p2 - p1|,
e_2 = |p0 - p2|) [m], the oriented triangle normal ``n_f = (p1 - p0) x (p2 - p0) / |...|`` and the
angles ``gamma_k = angle(n_k, n_f)`` [rad].  An object triangle, with its vertices assigned to
the pose's in a given order, *matches* when every ``|e_k - e'_k| <= triangle_edge_tol_m``
(0.5 cm) and every ``|gamma_k - gamma'_k| <= triangle_angle_tol_rad`` (0.5 rad).  ``n_f`` is
oriented by the vertex order, so a mirror image of the pose triangle (which no rotation can
produce) does not match: its ``gamma`` become ``pi - gamma``.

Rigid fit
---------
The pose triangle (points and normals, database-object frame) is fitted onto the object triangle
by the oriented least-squares fit of :func:`graspmatch.transforms.rigid_fit_oriented` (normal
length ``params.alpha_m_per_rad`` = 1 cm per rad), evaluated for all matches at once with one
batched 3x3 SVD (same objective, same closed form; checked against it in the tests).  The new
wrist pose is ``T_object_hand = T_fit @ record.T``; the contacts are carried along.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from graspmatch.database.record import GraspRecord
from graspmatch.errors import DatabaseError
from graspmatch.params import Params

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


@dataclass(frozen=True)
class PoseTriangle:
    """The alignment triangle of a pose (database-object frame).

    Attributes:
        ids: (3,) contact ids (0..37) of the vertices.
        index: (3,) positions of those contacts in ``record.contacts``.
        points: (3, 3) vertex positions [m].
        normals: (3, 3) unit outward object normals at the vertices.
        edges: (3,) ``e_k = |p_(k+1) - p_k|`` [m].
        gammas: (3,) angles between each vertex normal and the triangle normal [rad].
    """

    ids: IntArray
    index: IntArray
    points: FloatArray
    normals: FloatArray
    edges: FloatArray
    gammas: FloatArray


def triangle_descriptors(P: FloatArray, N: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Edge lengths and normal angles of triangles.

    Args:
        P: (..., 3, 3) vertex positions [m] (vertex index on the second-to-last axis).
        N: (..., 3, 3) unit vertex normals.

    Returns:
        ``edges`` (..., 3) ``e_k = |p_(k+1) - p_k|`` [m] and ``gammas`` (..., 3) angles between
        ``n_k`` and the oriented triangle normal [rad]; ``gammas`` are NaN for a degenerate
        (zero-area) triangle.
    """
    P = np.asarray(P, dtype=np.float64)
    N = np.asarray(N, dtype=np.float64)
    D = np.roll(P, -1, axis=-2) - P
    edges = np.sqrt(np.einsum("...ki,...ki->...k", D, D))
    nf = np.cross(P[..., 1, :] - P[..., 0, :], P[..., 2, :] - P[..., 0, :])
    length = np.linalg.norm(nf, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        nf = np.where(length > 1e-14, nf / length, np.nan)
    c = np.einsum("...ki,...i->...k", N, nf)
    gammas = np.arccos(np.clip(c, -1.0, 1.0))
    return edges, gammas


def pose_triangle(record: GraspRecord, params: Params | None = None) -> PoseTriangle:
    """The alignment triangle of a record (``record.triangle()``) with its descriptor.

    Raises :class:`DatabaseError` when a triangle id is not one of the record's contacts or the
    triangle is degenerate (area below ``params.min_triangle_area_m2``, 0.1 cm^2).
    """
    ids = np.asarray(record.triangle(), dtype=np.int64)
    cids = record.contact_ids
    pos = {int(c): k for k, c in enumerate(cids)}
    missing = [int(i) for i in ids if int(i) not in pos]
    if missing:
        raise DatabaseError(
            f"record {record.name!r}: alignment triangle ids {missing} are not among its contact ids {cids.tolist()}"
        )
    index = np.array([pos[int(i)] for i in ids], dtype=np.int64)
    P = record.contact_positions[index]
    N = record.contact_normals[index]
    area = 0.5 * float(np.linalg.norm(np.cross(P[1] - P[0], P[2] - P[0])))
    if area < (params or Params()).min_triangle_area_m2:
        raise DatabaseError(
            f"record {record.name!r}: alignment triangle {ids.tolist()} is "
            f"degenerate (area {area * 1e4:.3g} cm^2); choose three contacts "
            "spanning a larger triangle"
        )
    edges, gammas = triangle_descriptors(P, N)
    return PoseTriangle(ids, index, P, N, edges, gammas)


def _matches(
    edges: FloatArray,
    gammas: FloatArray,
    tri: PoseTriangle,
    params: Params,
) -> NDArray[np.bool_]:
    """(n,) whether triangles with descriptors (n, 3), (n, 3) match the pose triangle."""
    ok = np.all(np.abs(edges - tri.edges) <= params.triangle_edge_tol_m, axis=1)
    ok &= np.all(np.abs(gammas - tri.gammas) <= params.triangle_angle_tol_rad, axis=1)
    return ok  # NaN gammas compare False


def fit_triangles(
    p_src: FloatArray, n_src: FloatArray, p_dst: FloatArray, n_dst: FloatArray, normal_weight_m: float
) -> FloatArray:
    """Batched oriented rigid fit of one source triangle onto many destination triangles.

    The objective and closed form of :func:`graspmatch.transforms.rigid_fit_oriented` (points
    and normals, normal length L = ``normal_weight_m``), for all destinations at once.

    Args:
        p_src, n_src: (3, 3) source points [m] and unit normals.
        p_dst, n_dst: (n, 3, 3) destination points [m] and unit normals.
        normal_weight_m: L [m].

    Returns:
        (n, 4, 4) proper rigid transforms ``T_dst_src``.
    """
    p_dst = np.asarray(p_dst, dtype=np.float64)
    n_dst = np.asarray(n_dst, dtype=np.float64)
    n_src = n_src / np.linalg.norm(n_src, axis=1, keepdims=True)
    n_dst = n_dst / np.linalg.norm(n_dst, axis=2, keepdims=True)
    cs = p_src.mean(axis=0)
    cd = p_dst.mean(axis=1)  # (n, 3)
    H = np.einsum("ki,nkj->nij", p_src - cs, p_dst - cd[:, None, :])
    H += normal_weight_m**2 * np.einsum("ki,nkj->nij", n_src, n_dst)
    U, _, Vt = np.linalg.svd(H)
    V = np.swapaxes(Vt, 1, 2)
    Ut = np.swapaxes(U, 1, 2)
    d = np.sign(np.linalg.det(V @ Ut))
    d[d == 0] = 1.0
    V[:, :, 2] *= d[:, None]
    R = V @ Ut
    T = np.zeros((len(p_dst), 4, 4))
    T[:, :3, :3] = R
    T[:, :3, 3] = cd - np.einsum("nij,j->ni", R, cs)
    T[:, 3, 3] = 1.0
    return T
