"""Small SE(3) / SO(3) helpers and least-squares rigid fits.

Conventions
-----------
* A transform ``T_a_b`` is a (4, 4) homogeneous matrix that maps points given in frame ``b`` into
  frame ``a``: ``p_a = R_a_b @ p_b + t_a_b``.  Units are metres.
* Point sets are (n, 3) arrays, one point per row; :func:`apply_T` and :func:`rotate` take and
  return that layout.
* Rotations are proper (det = +1).  Every fit here is reflection-safe: it never returns a
  reflection, even for planar, collinear or mirror-image inputs.

The rigid fits minimise squared distances (Kabsch 1976; Umeyama 1991 without the scale), solved
in closed form with one 3x3 SVD.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from graspmatch.errors import OptionError

FloatArray = NDArray[np.float64]

#: The object up axes (``--up``); :func:`rotation_world_object` turns one to world +z.
UP_AXES = ("+x", "-x", "+y", "-y", "+z", "-z")

__all__ = [
    "UP_AXES",
    "OrientedFit",
    "RigidFit",
    "apply_T",
    "exp_so3",
    "invert_T",
    "is_rigid",
    "make_T",
    "parse_up",
    "random_rotation",
    "random_rotations",
    "rigid_fit",
    "rigid_fit_oriented",
    "rotate",
    "rotation_angle_between",
    "rotation_world_object",
]


# --------------------------------------------------------------------------- basic SE(3)
def make_T(R: FloatArray, t: FloatArray | None = None) -> FloatArray:
    """Homogeneous transform (4, 4) from a rotation (3, 3) and a translation (3,) [m]."""
    R = np.asarray(R, dtype=np.float64)
    if R.shape != (3, 3):
        raise ValueError(f"rotation must have shape (3, 3), got {R.shape}")
    T = np.eye(4)
    T[:3, :3] = R
    if t is not None:
        t = np.asarray(t, dtype=np.float64)
        if t.shape != (3,):
            raise ValueError(f"translation must have shape (3,), got {t.shape}")
        T[:3, 3] = t
    return T


def invert_T(T: FloatArray) -> FloatArray:
    """Inverse (4, 4) of a rigid transform: ``invert_T(T_a_b) == T_b_a`` (uses R^T, not inv)."""
    T = np.asarray(T, dtype=np.float64)
    R, t = T[:3, :3], T[:3, 3]
    out = np.eye(4)
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ t
    return out


def apply_T(T: FloatArray, p: FloatArray) -> FloatArray:
    """Transform points: (n, 3) in frame b -> (n, 3) in frame a for ``T = T_a_b``.

    A single point (3,) is accepted and returned as (3,).
    """
    T = np.asarray(T, dtype=np.float64)
    p = np.asarray(p, dtype=np.float64)
    return p @ T[:3, :3].T + T[:3, 3]


def rotate(T: FloatArray, v: FloatArray) -> FloatArray:
    """Rotate directions (n, 3) (normals, axes) by the rotation part of ``T`` (4, 4) or (3, 3)."""
    M = np.asarray(T, dtype=np.float64)
    return np.asarray(v, dtype=np.float64) @ M[:3, :3].T


def is_rigid(T: FloatArray, tol: float = 1e-6) -> bool:
    """True if ``T`` is a (4, 4) proper rigid transform to within ``tol``.

    Checks the shape, finiteness, the bottom row (0, 0, 0, 1), ``R^T R = I`` (max abs entry error)
    and ``det R = +1``.
    """
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        return False
    if np.max(np.abs(T[3] - np.array([0.0, 0.0, 0.0, 1.0]))) > tol:
        return False
    R = T[:3, :3]
    if np.max(np.abs(R.T @ R - np.eye(3))) > tol:
        return False
    return bool(abs(np.linalg.det(R) - 1.0) <= tol)


# --------------------------------------------------------------------------- up axis
def parse_up(up: str) -> str:
    """Normalise an up-axis string ("z", "+Z", "-y"...) to one of :data:`UP_AXES`."""
    u = str(up).strip().lower()
    if len(u) == 1:
        u = "+" + u
    if u not in UP_AXES:
        raise OptionError(f"up axis {up!r} is not one of {', '.join(UP_AXES)}")
    return u


def rotation_world_object(up: str) -> FloatArray:
    """R_world_object (3, 3): the proper rotation taking the object's ``up`` axis to world +z.

    +z: identity; +y: +90 deg about x (glTF/Blender convention: y->z, z->-y); -y: -90 deg about
    x; -z: 180 deg about x; +x: -90 deg about y; -x: +90 deg about y.
    """
    u = parse_up(up)

    def rx(a: float) -> FloatArray:
        c, s = math.cos(a), math.sin(a)
        return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])

    def ry(a: float) -> FloatArray:
        c, s = math.cos(a), math.sin(a)
        return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])

    R = {
        "+z": np.eye(3),
        "-z": rx(math.pi),
        "+y": rx(math.pi / 2),
        "-y": rx(-math.pi / 2),
        "+x": ry(-math.pi / 2),
        "-x": ry(math.pi / 2),
    }[u]
    R = np.where(np.abs(R) < 1e-12, 0.0, R)  # exact zeros for axis-aligned rotations
    return R



# --------------------------------------------------------------------------- SO(3)
def random_rotations(n: int, seed: int | np.random.Generator | None = 0) -> FloatArray:
    """``n`` rotations (n, 3, 3) drawn uniformly (Haar measure) from SO(3).

    Uses unit quaternions from a 4-D standard normal, which are uniform on S^3.

    Args:
        n: number of rotations.
        seed: an integer seed or a ``numpy.random.Generator``.
    """
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    qv = rng.standard_normal((n, 4))
    qv /= np.linalg.norm(qv, axis=1, keepdims=True)
    w, x, y, z = qv.T
    R = np.empty((n, 3, 3))
    R[:, 0, 0] = 1 - 2 * (y * y + z * z)
    R[:, 0, 1] = 2 * (x * y - z * w)
    R[:, 0, 2] = 2 * (x * z + y * w)
    R[:, 1, 0] = 2 * (x * y + z * w)
    R[:, 1, 1] = 1 - 2 * (x * x + z * z)
    R[:, 1, 2] = 2 * (y * z - x * w)
    R[:, 2, 0] = 2 * (x * z - y * w)
    R[:, 2, 1] = 2 * (y * z + x * w)
    R[:, 2, 2] = 1 - 2 * (x * x + y * y)
    return R


def random_rotation(seed: int | np.random.Generator | None = 0) -> FloatArray:
    """One rotation (3, 3) drawn uniformly from SO(3) (see :func:`random_rotations`)."""
    return random_rotations(1, seed)[0]


def exp_so3(rotvec: FloatArray) -> FloatArray:
    """Rotation (3, 3) from a rotation vector (3,) [rad] (axis times angle; Rodrigues' formula)."""
    w = np.asarray(rotvec, dtype=np.float64)
    th = float(np.linalg.norm(w))
    K = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    if th < 1e-8:
        # second-order Taylor expansion; exact to rounding for such small angles
        return np.eye(3) + K + 0.5 * K @ K
    return np.eye(3) + (np.sin(th) / th) * K + ((1.0 - np.cos(th)) / th**2) * K @ K


def rotation_angle_between(R1: FloatArray, R2: FloatArray) -> FloatArray | float:
    """Geodesic angle [rad] in [0, pi] between rotations (..., 3, 3), broadcasting.

    The angle of ``R1^T R2``; computed with ``atan2`` of the skew and symmetric parts, so it is
    accurate near 0 and near pi.  Returns a float for single rotations.
    """
    R1 = np.asarray(R1, dtype=np.float64)
    R2 = np.asarray(R2, dtype=np.float64)
    M = np.swapaxes(R1, -1, -2) @ R2
    tr = np.trace(M, axis1=-2, axis2=-1)
    s = np.stack(
        [M[..., 2, 1] - M[..., 1, 2], M[..., 0, 2] - M[..., 2, 0], M[..., 1, 0] - M[..., 0, 1]],
        axis=-1,
    )
    ang = np.arctan2(0.5 * np.linalg.norm(s, axis=-1), 0.5 * (tr - 1.0))
    return float(ang) if np.ndim(ang) == 0 else ang


# --------------------------------------------------------------------------- rigid fits
@dataclass(frozen=True)
class RigidFit:
    """Result of a least-squares rigid fit.

    Attributes:
        T: (4, 4) proper rigid transform mapping source points onto destination points
            (``T_dst_src``).
        rms: weighted root-mean-square residual distance of the points after the fit [m]
            (``sqrt(sum w_i |T p_i - q_i|^2 / sum w_i)``).
    """

    T: FloatArray
    rms: float


@dataclass(frozen=True)
class OrientedFit:
    """Result of :func:`rigid_fit_oriented`.

    Attributes:
        T: (4, 4) proper rigid transform mapping the source onto the destination.
        rms: root-mean-square residual distance of the points [m].
        normal_rms_rad: root-mean-square angle between the rotated source normals and the
            destination normals [rad].
    """

    T: FloatArray
    rms: float
    normal_rms_rad: float


def _check_pairs(src: FloatArray, dst: FloatArray, what: str) -> tuple[FloatArray, FloatArray]:
    src = np.asarray(src, dtype=np.float64)
    dst = np.asarray(dst, dtype=np.float64)
    if src.ndim != 2 or src.shape[1] != 3 or src.shape != dst.shape:
        raise ValueError(
            f"{what} must be two (n, 3) arrays of equal shape, got {src.shape} and {dst.shape}"
        )
    if src.shape[0] == 0:
        raise ValueError(f"{what}: at least one pair is needed")
    if not (np.all(np.isfinite(src)) and np.all(np.isfinite(dst))):
        raise ValueError(f"{what} contain non-finite values")
    return src, dst


def _check_weights(weights: FloatArray | None, n: int) -> FloatArray:
    if weights is None:
        return np.ones(n)
    w = np.asarray(weights, dtype=np.float64)
    if w.shape != (n,) or np.any(w < 0) or not np.all(np.isfinite(w)) or w.sum() <= 0:
        raise ValueError(f"weights must be {n} finite non-negative numbers with a positive sum")
    return w


def _proper_rotation(H: FloatArray) -> FloatArray:
    """The rotation R maximising trace(R H) over SO(3), for a cross-covariance H = sum a_i b_i^T.

    Kabsch with the sign correction: R = V diag(1, 1, d) U^T, d = sign det(V U^T).  The
    correction flips the direction of least singular value, which is the optimal proper rotation
    when the unconstrained optimum would be a reflection.
    """
    U, _, Vt = np.linalg.svd(H)
    d = 1.0 if np.linalg.det(Vt.T @ U.T) >= 0 else -1.0
    return Vt.T @ np.diag([1.0, 1.0, d]) @ U.T


def rigid_fit(src: FloatArray, dst: FloatArray, weights: FloatArray | None = None) -> RigidFit:
    """Least-squares rigid transform mapping ``src`` onto ``dst`` (Kabsch / Umeyama, no scale).

    Minimises ``sum_i w_i |R src_i + t - dst_i|^2`` over proper rotations R and translations t.

    Args:
        src: (n, 3) source points [m].
        dst: (n, 3) corresponding destination points [m].
        weights: optional (n,) non-negative weights (default all 1).

    Returns:
        The transform ``T_dst_src`` and the weighted RMS residual.  With fewer than three
        non-collinear points the rotation about the degenerate axis is not determined; a valid
        proper rotation is still returned.
    """
    src, dst = _check_pairs(src, dst, "rigid_fit points")
    w = _check_weights(weights, len(src))
    W = w.sum()
    cs = (w @ src) / W
    cd = (w @ dst) / W
    H = (src - cs).T @ ((dst - cd) * w[:, None])
    R = _proper_rotation(H)
    t = cd - R @ cs
    res = src @ R.T + t - dst
    rms = float(np.sqrt(np.sum(w * np.einsum("ij,ij->i", res, res)) / W))
    return RigidFit(make_T(R, t), rms)


def rigid_fit_oriented(
    p_src: FloatArray,
    n_src: FloatArray,
    p_dst: FloatArray,
    n_dst: FloatArray,
    normal_weight_m: float = 0.01,
    weights: FloatArray | None = None,
) -> OrientedFit:
    """Least-squares rigid fit of oriented points (points with unit normals).

    Used to align a hand pose's alignment triangle (three contact points and their normals) to
    three object points and normals.  Minimises

        sum_i w_i ( |R p_i + t - q_i|^2 + L^2 |R n_i - m_i|^2 ),   L = ``normal_weight_m``.

    This is the fit one gets by adding, for every pair, the normal tips ``p_i + L n_i`` and
    ``q_i + L m_i`` as extra point pairs, except that the translation is decided by the points
    alone (the normal terms do not depend on t), so a normal mismatch never shifts the hand.
    A normal misaligned by an angle a costs like a point displaced by ``2 L sin(a / 2)``: with the
    default L = 1 cm, 1 rad of normal error weighs as much as about 1 cm of position error,
    matching the paper's ``alpha = 1 cm/rad`` trade-off in its feature distance (Eq. 2).
    Closed form: t = c_q - R c_p, and R is the Kabsch rotation of the cross-covariance
    ``sum w_i (p_i - c_p)(q_i - c_q)^T + L^2 sum w_i n_i m_i^T``.

    Args:
        p_src, n_src: (n, 3) source points [m] and unit normals.
        p_dst, n_dst: (n, 3) destination points [m] and unit normals.
        normal_weight_m: the length L [m] that turns a normal difference into a distance; 0 gives
            :func:`rigid_fit`.
        weights: optional (n,) non-negative weights per oriented point.

    Returns:
        ``T_dst_src``, the point RMS [m] and the normal RMS angle [rad].  Unlike the points-only
        fit, two oriented points already determine the rotation.
    """
    p_src, p_dst = _check_pairs(p_src, p_dst, "rigid_fit_oriented points")
    n_src, n_dst = _check_pairs(n_src, n_dst, "rigid_fit_oriented normals")
    if n_src.shape != p_src.shape:
        raise ValueError(f"normals {n_src.shape} do not match points {p_src.shape}")
    if not normal_weight_m >= 0:
        raise ValueError(f"normal_weight_m must be >= 0, got {normal_weight_m}")
    n_src = n_src / np.linalg.norm(n_src, axis=1, keepdims=True)
    n_dst = n_dst / np.linalg.norm(n_dst, axis=1, keepdims=True)
    w = _check_weights(weights, len(p_src))
    W = w.sum()
    cs = (w @ p_src) / W
    cd = (w @ p_dst) / W
    H = (p_src - cs).T @ ((p_dst - cd) * w[:, None])
    H += normal_weight_m**2 * (n_src.T @ (n_dst * w[:, None]))
    R = _proper_rotation(H)
    t = cd - R @ cs
    res = p_src @ R.T + t - p_dst
    rms = float(np.sqrt(np.sum(w * np.einsum("ij,ij->i", res, res)) / W))
    cosang = np.clip(np.einsum("ij,ij->i", n_src @ R.T, n_dst), -1.0, 1.0)
    nrms = float(np.sqrt(np.sum(w * np.arccos(cosang) ** 2) / W))
    return OrientedFit(make_T(R, t), rms, nrms)
