"""Fit our hand to keypoints: wrist pose and 21 joint angles by bounded least squares, and the
hand size (length and breadth) once per source hand.

:func:`fit_pose` minimises ``sum_i w_i^2 |T_object_hand p_i(q) - target_i|^2`` over the wrist pose
(a rotation and a translation, unbounded) and the joint angles ``q`` (inside
:attr:`HandModel.joint_limits`) with a Levenberg-Marquardt loop: each step linearises the
keypoints (:meth:`HandModel.point_jacobian` for the joints, ``dp = dt + dw x (p - t)`` for the
wrist) and solves the damped linear least-squares problem with the joint steps bounded by the
limits (an active-set solve of the normal equations, Marquardt's diagonal scaling); a step that
lowers the cost is taken and the damping lowered, otherwise the damping is raised.

:func:`fit_hand_size` finds the hand length and breadth whose best-fitting pose matches the
source hand's keypoints at its rest pose (all DOFs zero) with the smallest residual, by a bounded
scalar search over each in turn (breadth, then length, then breadth again).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import minimize_scalar

from graspmatch.hand.model import N_DOF, HandModel, HandParams
from graspmatch.refine import bounded_solve
from graspmatch.retarget.keypoints import HandKeypoints, SourceKeypoints, hand_keypoints
from graspmatch.transforms import exp_so3

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class PoseFit:
    """Result of :func:`fit_pose`.

    Attributes:
        T_object_hand: (4, 4) fitted wrist pose [m].
        q: (21,) fitted joint angles [rad], inside the joint limits.
        errors: (k,) distance of each keypoint from its target [m].
        rms_m: root mean square of ``errors`` [m] (unweighted).
        iterations: steps taken.
    """

    T_object_hand: FloatArray
    q: FloatArray
    errors: FloatArray
    rms_m: float
    iterations: int


def _skew_rows(v: FloatArray) -> FloatArray:
    """(n, 3, 3) matrices ``-[v]_x`` (d (w x v) / d w = -[v]_x)."""
    out = np.zeros((len(v), 3, 3))
    out[:, 0, 1], out[:, 0, 2] = v[:, 2], -v[:, 1]
    out[:, 1, 0], out[:, 1, 2] = -v[:, 2], v[:, 0]
    out[:, 2, 0], out[:, 2, 1] = v[:, 1], -v[:, 0]
    return out


def fit_pose(
    hand: HandModel,
    keypoints: HandKeypoints,
    targets: FloatArray,
    T0: FloatArray,
    q0: FloatArray,
    weights: FloatArray | None = None,
    *,
    max_iterations: int = 60,
    tol_m: float = 1e-6,
    fix_wrist: bool = False,
) -> PoseFit:
    """Fit the wrist pose and joint angles so our keypoints reach ``targets`` (k, 3) [m].

    Args:
        hand: our hand model.
        keypoints: our keypoints, in the order of ``targets``.
        targets: (k, 3) target positions in the object frame [m].
        T0, q0: start pose (4, 4) and joint angles (21,) (clipped into the limits).
        weights: (k,) per-keypoint weights (default 1).
        max_iterations: iteration cap.
        tol_m: stop when a step moves no keypoint by more than this [m].
        fix_wrist: keep ``T0`` and fit the joints only.
    """
    tg = np.asarray(targets, dtype=np.float64)
    k = len(tg)
    w = np.ones(k) if weights is None else np.asarray(weights, dtype=np.float64)
    lim = hand.joint_limits
    q = np.clip(np.asarray(q0, dtype=np.float64), lim[:, 0], lim[:, 1])
    T = np.array(T0, dtype=np.float64)
    nw = 0 if fix_wrist else 6

    def evaluate(T: FloatArray, q: FloatArray):
        kin = hand.forward(q)
        ph = keypoints.positions(hand, kin)
        po = ph @ T[:3, :3].T + T[:3, 3]
        r = (po - tg) * w[:, None]
        return kin, ph, po, r, float(np.sum(r * r))

    kin, ph, po, r, cost = evaluate(T, q)
    lam = 1e-3
    it = 0
    for it in range(1, max_iterations + 1):  # noqa: B007 (it is returned)
        R = T[:3, :3]
        Jq = np.einsum("ij,njk->nik", R, hand.point_jacobian(kin, keypoints.segment, ph))  # (k, 3, 21)
        blocks = [Jq]
        if nw:
            blocks = [np.broadcast_to(np.eye(3), (k, 3, 3)), _skew_rows(po - T[:3, 3]), Jq]
        A = (np.concatenate(blocks, axis=2) * w[:, None, None]).reshape(3 * k, nw + N_DOF)
        b = -r.ravel()
        lo = np.full(nw + N_DOF, -np.inf)
        hi = np.full(nw + N_DOF, np.inf)
        lo[nw:], hi[nw:] = lim[:, 0] - q, lim[:, 1] - q
        hi = np.maximum(hi, lo + 1e-12)
        improved = False
        H0, g = A.T @ A, A.T @ b
        scale = np.maximum(np.diag(H0), 1e-12)
        for _ in range(12):
            dx = bounded_solve(H0 + lam * np.diag(scale), g, lo, hi)
            Tn = T.copy()
            if nw:
                Tn[:3, :3] = exp_so3(dx[3:6]) @ R
                Tn[:3, 3] = T[:3, 3] + dx[:3]  # the rotation turns about the wrist origin
            qn = np.clip(q + dx[nw:], lim[:, 0], lim[:, 1])
            kin_n, ph_n, po_n, r_n, cost_n = evaluate(Tn, qn)
            if cost_n < cost:
                moved = float(np.abs(po_n - po).max())
                T, q, kin, ph, po, r, cost = Tn, qn, kin_n, ph_n, po_n, r_n, cost_n
                lam = max(lam / 3.0, 1e-9)
                improved = True
                break
            lam *= 6.0
        if not improved or moved < tol_m:
            break
    err = np.linalg.norm(po - tg, axis=1)
    return PoseFit(T, q, err, float(np.sqrt(np.mean(err**2))), it)


@dataclass(frozen=True)
class SizeFit:
    """Our hand's size fitted to a source hand at rest (see :func:`fit_hand_size`).

    Attributes:
        params: hand length and breadth [m] (right hand).
        T_palm_hand: (4, 4) our hand frame in the source hand's palm frame at rest [m].
        q_rest: (21,) our joint angles that best match the source's rest pose [rad].
        rms_m: keypoint RMS of that fit [m].
    """

    params: HandParams
    T_palm_hand: FloatArray
    q_rest: FloatArray
    rms_m: float


def _initial_palm_pose(hand: HandModel, kp: HandKeypoints, targets: FloatArray) -> FloatArray:
    """Rigid fit of our rest-pose MCP/CMC centres and middle tip to the targets (a start pose)."""
    from graspmatch.transforms import rigid_fit

    names = [n for n in kp.names if n.endswith(("_mcp", "_cmc")) or n == "middle_tip"]
    idx = [kp.names.index(n) for n in names]
    src = kp.positions(hand, hand.forward(np.zeros(N_DOF)))[idx]
    return rigid_fit(src, targets[idx]).T


def fit_hand_size(source: SourceKeypoints) -> SizeFit:
    """Hand length and breadth (and the rest correspondence) from the source hand's rest pose.

    The residual of :func:`fit_pose` (joint centres and tips, no pads, the wrist free) is
    minimised over the breadth, then the length, then the breadth again (bounded scalar searches
    inside :class:`HandParams`' ranges).
    """
    names = [n for n in source.names if not n.endswith("_pad")]
    idx = [source.names.index(n) for n in names]
    targets = source.positions(np.zeros(source.hand.n_dofs))[idx]

    def fit_for(L: float, B: float) -> tuple[PoseFit, HandModel]:
        hand = HandModel(HandParams(L, B))
        kp = hand_keypoints(hand, pads=False)
        assert kp.names == tuple(names)
        T0 = _initial_palm_pose(hand, kp, targets)
        return fit_pose(hand, kp, targets, T0, np.zeros(N_DOF)), hand

    def best(f, lo: float, hi: float) -> float:
        return float(minimize_scalar(f, bounds=(lo, hi), method="bounded", options={"xatol": 2e-4}).x)

    L, B = 0.185, 0.085
    B = best(lambda b, L=L: fit_for(L, b)[0].rms_m, 0.06, 0.14)
    L = best(lambda l_, B=B: fit_for(l_, B)[0].rms_m, 0.12, 0.26)
    B = best(lambda b, L=L: fit_for(L, b)[0].rms_m, 0.06, 0.14)
    fit, hand = fit_for(L, B)
    return SizeFit(hand.params, fit.T_object_hand, fit.q, fit.rms_m)
