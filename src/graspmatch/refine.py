"""Pose refinement (paper Sec. III-C.4): damped least-squares Jacobian IK on the finger joints.

What the paper fixes, and how it is done here
---------------------------------------------
* **Targets chosen once.**  Each desired contact point is moved toward its nearest point on the
  object surface; the nearest points are found once, at the start, and kept fixed ("keeping these
  points fixed resulted in more natural looking results").  This holds for contacts outside the
  surface (they are pulled in) and for penetrating contacts (they are pushed out to the surface
  point nearest to where they started).
* **Contacts too far outside are not moved.**  A contact farther than
  ``Params().refine_max_gap_m`` (1 cm, ours) outside the surface at the start gets no target.  Its
  finger still moves if another contact on the same chain pulls it, or if its skin penetrates.
* **Joint limits.**  Every step is a bounded damped least-squares solve: joints that would leave
  their range are fixed at the limit and the rest re-solved (an active-set clamp), so ``q`` never
  leaves :attr:`HandModel.joint_limits`.  A start pose outside the limits is clipped first.
* **Collisions removed, other finger geometry kept out (ours, as the paper's aim "to remove
  collisions").**  A set of skin sample points, each fixed to a segment
  (:func:`graspmatch.hand.geometry.surface_samples`, about 1500 points 6 mm apart), is checked
  every iteration; each sample inside the object (negative signed distance) adds a one-sided row
  that pushes it out along the signed distance's gradient there (the surface normal in a face's
  interior; :func:`graspmatch.objects.outward_directions`) to ``skin_margin_m`` outside.  These rows
  weigh ``skin_weight`` = 3 times a contact row (ours): when a fixed target and the finger's own
  skin disagree, staying out of the object wins (on a test cylinder about 3 mm of penetration was
  left with weight 1, about 1.4 mm with weight 3, contacts ending 1-3 mm from their targets).
  With ``skin_hinge=True`` (fast mode, ``Params.refine_skin_hinge``) every sample closer than the
  margin gets the row, not only those inside: a sample's term, ``w^2 (margin - d)^2`` while ``d <
  margin`` (``w`` = ``skin_weight``), then falls to 0 at the margin instead of jumping from
  ``(w margin)^2`` to 0 at the surface, and a finger resting on the surface no longer swings
  through it from one iteration to the next (fast mode's margin is 0.2 mm,
  ``Params.refine_skin_margin_m``).
* **Joints only.**  As in the paper the wrist pose ``T_object_hand`` is kept as aligned.  With
  ``optimise_wrist=True`` (ours, off by default) a small rigid correction of the wrist (3
  translations, 3 rotations about the wrist origin, both heavily damped so that the fingers do the
  work, the translation kept within ``max_wrist_shift_m`` = 3 cm of the alignment) joins the
  unknowns; it is the only way to clear a penetrating palm.

Each iteration solves, for the joint step ``dq`` (and the wrist twist when enabled),

    min  sum_contacts |J_c dq - (target_c - p_c)|^2 + w_skin^2 sum_pen (n^T J_s dq - (m - d))^2
         + lambda^2 |dq|^2,      lower - q <= dq <= upper - q,

with ``lambda = Params().ik_damping`` (m; Nakamura-Hanafusa / Wampler damped least squares) and
Jacobians from :meth:`HandModel.point_jacobian` rotated into the object frame.  The step is scaled
so no joint turns more than ``max_step_rad``.  Iterations stop at ``Params().ik_iterations``, when
every moved contact is within ``contact_tol_m`` of its target and nothing penetrates deeper than
``penetration_tol_m``, or when progress stalls; the pose with the lowest least-squares cost seen
is returned.  With ``fixed_iterations`` (``Params.refine_fixed_iterations``, off by default)
there is no stall rule: a refinement whose skin samples enter and leave the rows has a cost that
swings, and ending at the first swing made the result depend on last-bit differences.

Speed: the signed distance is evaluated only for skin samples that could be near the surface.
A 1-Lipschitz signed distance changes by at most the distance a point has moved, so a sample last
seen at distance ``d_ref`` and moved by ``s`` since cannot be closer than ``d_ref - s``; samples
with ``d_ref - s`` above the margin are skipped.  (Signed distances that are not exact distances,
e.g. scaled, should be exact enough for this bound; all distances the pipeline uses are.)  The
skin is looked at in full once, at the start (with ``distance_bounds``, a closed object's
distance grid, only the samples whose grid bound is below the margin are queried there; the
others start from that bound); later calls carry only the tens to a few hundred samples near the
surface.  With the link spheres' far-point test (fast mode), each cap point's last exact
distance, less how far it has moved since, is kept the same way (:class:`graspmatch.thinwall.
CapMemo`): a cap point that cannot be its sphere's deepest is not queried again (on four YCB scans
10-17 % fewer distance queries per synthesis, the sphere test 1.62 s -> 1.20 s on the soup can;
the grasps bit for bit the same).  The callable should hold a prebuilt spatial index (e.g. an
``igl.AABB``), as it is called once per iteration.  About 0.6 ms per iteration and 5-10 ms per
grasp with an analytic distance (10-20 iterations).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from graspmatch.hand.model import N_DOF, HandModel, Kinematics
from graspmatch.params import Params
from graspmatch.transforms import apply_T, exp_so3

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: A signed distance query in the object frame: points (n, 3) [m] ->
#: (signed distance (n,) [m], negative inside; closest surface points (n, 3) [m];
#: outward unit surface normals at those points (n, 3)).
SignedDistance = Callable[[FloatArray], tuple[FloatArray, FloatArray, FloatArray]]

__all__ = ["Refinement", "SignedDistance", "refine_grasp", "settle"]


@dataclass(frozen=True)
class Refinement:
    """Result of :func:`refine_grasp`; all positions in the object frame [m].

    Attributes:
        q: (21,) refined joint angles [rad], inside the joint limits.
        T_object_hand: (4, 4) wrist pose; the input pose unless ``optimise_wrist`` was set.
        targets: (m, 3) the fixed target of each contact (its nearest surface point at the start).
        contact_distance_before: (m,) signed distance of each contact at the start [m].
        contact_distance_after: (m,) signed distance of each contact after refinement [m].
        moved: (m,) True for the contacts that were given a target (not too far outside).
        iterations: IK iterations run.
        converged: True if the tolerances were met before the iteration cap.
        max_penetration_before_m: deepest penetration of skin samples and contacts at the start [m]
            (0 if none).
        max_penetration_m: the same after refinement [m].
    """

    q: FloatArray
    T_object_hand: FloatArray
    targets: FloatArray
    contact_distance_before: FloatArray
    contact_distance_after: FloatArray
    moved: NDArray[np.bool_]
    iterations: int
    converged: bool
    max_penetration_before_m: float
    max_penetration_m: float


def _with_link_spheres(hand: HandModel, seg: IntArray, loc: FloatArray) -> tuple[IntArray, FloatArray, FloatArray]:
    """The skin samples followed by the links' spheres, with radii (0 for the samples)."""
    from graspmatch.thinwall import link_spheres

    ls = link_spheres(hand)
    return (
        np.concatenate([seg, ls.segment]),
        np.concatenate([loc, ls.local]),
        np.concatenate([np.zeros(len(seg)), ls.radius]),
    )


def _sphere_d(
    sdf: SignedDistance,
    p: FloatArray,
    rad: FloatArray,
    d: FloatArray,
    closest: FloatArray,
    far: bool,
    bounds: Any = None,
    memo: Any = None,
    ids: IntArray | None = None,
) -> FloatArray:
    """Signed distances of samples (radius 0) and link spheres: ``d - r``, or with ``far`` the
    far-point test of :func:`graspmatch.thinwall.sphere_signed_distance` (``bounds``: the
    object's distance-grid bounds; ``memo``, ``ids``: the refinement's
    :class:`~graspmatch.thinwall.CapMemo` and the samples' rows in it; both spare queries and
    change no value)."""
    if not far or len(p) == 0:
        return d - rad
    from graspmatch.thinwall import sphere_signed_distance

    # with the memo, the grid's bounds cost more than the few cap queries they still spare (the
    # soup can: the sphere test 1.55 s with them, 1.20 s without, the same values)
    grid = bounds if memo is None else None
    return sphere_signed_distance(p, rad, d, closest, lambda X: _query(sdf, X), bounds=grid, memo=memo, ids=ids)


def _pierce_depth(hand: HandModel, q: FloatArray, T: FloatArray, sdf: SignedDistance) -> float:
    from graspmatch.thinwall import pierce_depth

    return pierce_depth(hand, q, T, lambda P: _query(sdf, P)[0])


def _query(sdf: SignedDistance, p: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    if len(p) == 0:
        return np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3))
    d, c, n = sdf(p)
    d = np.asarray(d, dtype=np.float64).reshape(-1)
    c = np.asarray(c, dtype=np.float64)
    n = np.asarray(n, dtype=np.float64)
    if d.shape != (len(p),) or c.shape != p.shape or n.shape != p.shape:
        raise ValueError(
            f"signed_distance must return ((n,), (n, 3), (n, 3)) for n = {len(p)} points, "
            f"got {d.shape}, {c.shape}, {n.shape}"
        )
    return d, c, n


def _wrist_columns(p_o: FloatArray, origin: FloatArray) -> FloatArray:
    """(n, 3, 6) d p / d (translation, rotation vector) of object-frame points (n, 3) under a wrist
    twist about ``origin`` (3,): ``dp = dt + dw x (p - origin)``."""
    r = p_o - origin
    out = np.zeros((len(p_o), 3, 6))
    out[:, :, :3] = np.eye(3)
    out[:, 0, 4], out[:, 0, 5] = r[:, 2], -r[:, 1]
    out[:, 1, 3], out[:, 1, 5] = -r[:, 2], r[:, 0]
    out[:, 2, 3], out[:, 2, 4] = r[:, 1], -r[:, 0]
    return out


def _bounded_dls(A: FloatArray, b: FloatArray, damping2: FloatArray, lo: FloatArray, hi: FloatArray) -> FloatArray:
    """argmin |A x - b|^2 + sum damping2_i x_i^2 with lo <= x <= hi (active-set clamp).

    Variables that leave their bounds are fixed at the bound and the others re-solved, until no
    free variable is out of bounds.  ``lo <= 0 <= hi`` must hold (it does: the current pose is
    feasible).
    """
    return bounded_solve(A.T @ A + np.diag(damping2), A.T @ b, lo, hi)


def bounded_solve(H: FloatArray, g: FloatArray, lo: FloatArray, hi: FloatArray) -> FloatArray:
    """argmin 1/2 x^T H x - g^T x with lo <= x <= hi (H positive definite, lo <= 0 <= hi): an
    active-set loop that fixes variables leaving their bounds at the bound and re-solves the rest
    (also the retargeting fit's step, :mod:`graspmatch.retarget.fit`)."""
    nv = len(g)
    x = np.zeros(nv)
    fixed = np.zeros(nv, dtype=bool)
    for _ in range(nv):
        free = ~fixed
        rhs = g[free] - H[np.ix_(free, fixed)] @ x[fixed]
        x[free] = np.linalg.solve(H[np.ix_(free, free)], rhs)
        out = free & ((x < lo - 1e-12) | (x > hi + 1e-12))
        if not out.any():
            break
        x[out] = np.clip(x[out], lo[out], hi[out])
        fixed |= out
    return np.clip(x, lo, hi)


def refine_grasp(
    hand: HandModel,
    q0: FloatArray,
    T_object_hand: FloatArray,
    contact_ids: IntArray,
    signed_distance: SignedDistance,
    *,
    skin_segment: IntArray | None = None,
    skin_local: FloatArray | None = None,
    params: Params | None = None,
    optimise_wrist: bool = False,
    skin_weight: float = 3.0,
    skin_margin_m: float = 5e-4,
    contact_tol_m: float = 5e-4,
    penetration_tol_m: float = 1e-3,
    max_step_rad: float = 0.1,
    wrist_translation_damping: float = 0.25,
    wrist_rotation_damping_m: float = 0.025,
    max_wrist_step_m: float = 0.003,
    max_wrist_shift_m: float = 0.03,
    stall_window: int = 5,
    stall_fraction: float = 0.02,
    link_collision: bool = False,
    distance_bounds: Any = None,
    fixed_iterations: int = 0,
    skin_hinge: bool = False,
) -> Refinement:
    """Refine one grasp by damped least-squares IK (see the module docstring).

    Args:
        hand: the hand model.
        q0: (21,) start joint angles [rad].
        T_object_hand: (4, 4) wrist pose mapping hand-frame points into the object frame [m].
        contact_ids: (m,) ids of the desired contact points (0..37).
        signed_distance: object-frame signed distance query (:data:`SignedDistance`), exact
            (1-Lipschitz) distance, negative inside.
        skin_segment: (s,) segment index of each skin sample; with ``skin_local`` (s, 3)
            right-hand segment-frame coordinates [m].  Default: ``surface_samples(hand)``.
        params: pipeline parameters (``refine_max_gap_m``, ``ik_damping``, ``ik_iterations``).
        optimise_wrist: also correct the wrist pose (ours; the paper moves joints only).
        skin_weight: weight of a penetrating skin sample's row relative to a contact's.
        skin_margin_m: penetrating samples are pushed to this distance outside [m].
        contact_tol_m: a moved contact within this distance of its target is done [m].
        penetration_tol_m: penetration below this is tolerated for convergence [m].
        max_step_rad: largest joint change per iteration [rad].
        wrist_translation_damping: damping of the wrist translation (residual metres per metre).
        wrist_rotation_damping_m: damping of the wrist rotation [m/rad].
        max_wrist_step_m: largest wrist translation per iteration [m].
        max_wrist_shift_m: largest total wrist translation from the aligned pose [m] (twice the
            1.5 cm penetration the pruning stage lets through).
        stall_window, stall_fraction: stop when the least-squares cost has fallen by less than
            ``stall_fraction`` over the last ``stall_window`` iterations (no further progress).
        link_collision: also push out spheres inside the links (centre distance minus radius,
            or the far-point test when ``params.link_sphere_depth == "far"``) and report a link
            through a part of the object (:mod:`graspmatch.thinwall`, ours).
        distance_bounds: sound (lower, upper) bounds of the signed distance at points (a closed
            object's :meth:`graspmatch.export.distance_grid.DistanceGrid.bounds`), or None; they
            spare exact queries and change no result.
        fixed_iterations: > 0: run this many iterations (fewer only when converged or the step
            vanishes) with no stall rule, and return the best pose seen (``Params.
            refine_fixed_iterations``, off by default); 0: up to ``params.ik_iterations`` with
            the stall rule.
        skin_hinge: False (the paper mode's rows): a skin sample gets a row while inside the
            object (its signed distance below 0), asking it out to ``skin_margin_m``; its term
            in the cost then jumps by ``(skin_weight * skin_margin_m)^2`` as it crosses the
            surface.  True (``Params.refine_skin_hinge``, fast mode): every sample closer than
            ``skin_margin_m`` gets one, and its term falls to 0 at the margin (a squared hinge:
            no jump, a continuous gradient).  The convergence test and the reported depth are
            the same either way.

    Returns:
        The :class:`Refinement`.
    """
    from graspmatch.objects import outward_directions

    P = params if params is not None else Params()
    q = np.asarray(q0, dtype=np.float64)
    if q.shape != (N_DOF,):
        raise ValueError(f"joint angles must have shape ({N_DOF},), got {q.shape}")
    T = np.array(T_object_hand, dtype=np.float64)
    if T.shape != (4, 4):
        raise ValueError(f"T_object_hand must have shape (4, 4), got {T.shape}")
    ids = np.asarray(contact_ids, dtype=np.int64).reshape(-1)
    n_pts = len(hand.contact_points)
    if np.any((ids < 0) | (ids >= n_pts)):
        raise ValueError(f"contact ids must be in 0..{n_pts - 1}, got {ids.tolist()}")
    if skin_segment is None or skin_local is None:
        from graspmatch.hand.geometry import surface_samples

        ss = surface_samples(hand)
        seg_s = np.asarray(ss.segment, dtype=np.int64)
        loc_s = np.asarray(ss.local, dtype=np.float64)
    else:
        seg_s = np.asarray(skin_segment, dtype=np.int64).reshape(-1)
        loc_s = np.asarray(skin_local, dtype=np.float64)
        if loc_s.shape != (len(seg_s), 3):
            raise ValueError(f"skin_local must have shape ({len(seg_s)}, 3), got {loc_s.shape}")
    rad_s = np.zeros(len(seg_s))  # skin samples are points; link spheres have a radius
    far = link_collision and P.link_sphere_depth == "far"  # thinwall.sphere_signed_distance
    if link_collision:
        seg_s, loc_s, rad_s = _with_link_spheres(hand, seg_s, loc_s)
    caps = None
    if far:  # the cap points' last exact distances (thinwall.CapMemo): Lipschitz bounds spare queries
        from graspmatch.thinwall import CapMemo

        caps = CapMemo.empty(len(seg_s))
    seg_c = np.array([hand.contact_points[i].segment for i in ids], dtype=np.int64)
    loc_c = np.array([hand.contact_points[i].local for i in ids], dtype=np.float64).reshape(-1, 3)

    T0 = T.copy()
    lim = hand.joint_limits
    q = np.clip(q, lim[:, 0], lim[:, 1])
    nv = N_DOF + (6 if optimise_wrist else 0)
    lam2 = np.full(nv, P.ik_damping**2)
    if optimise_wrist:
        lam2[N_DOF : N_DOF + 3] = wrist_translation_damping**2
        lam2[N_DOF + 3 :] = wrist_rotation_damping_m**2

    m = len(ids)
    seg_all = np.concatenate([seg_c, seg_s])
    loc_all = np.concatenate([loc_c, loc_s])

    def pose(q: FloatArray, T: FloatArray) -> tuple[Kinematics, FloatArray, FloatArray, FloatArray]:
        """FK; contacts in the hand and object frames, skin samples in the object frame."""
        kin = hand.forward(q)
        p_h = hand.points_on_segments(kin, seg_all, loc_all)
        p_o = apply_T(T, p_h)
        return kin, p_h[:m], p_o[:m], p_o[m:]

    kin, pc_h, pc_o, ps_o = pose(q, T)
    d_c0, targets, _ = _query(signed_distance, pc_o)
    moved = d_c0 <= P.refine_max_gap_m
    # last look at each skin sample: ref_d <= its signed distance less its radius (a Lipschitz
    # bound from ref_p); exact where the distance grid's bound cannot clear the sample
    ref_p = ps_o.copy()
    if distance_bounds is not None:
        ref_d = distance_bounds(ps_o)[0] - rad_s
        look = np.flatnonzero(ref_d < skin_margin_m)
    else:
        ref_d = np.zeros(len(ps_o))
        look = np.arange(len(ps_o))
    d_s, cl_s, _ = _query(signed_distance, ps_o[look])
    ref_d[look] = d_s - rad_s[look]
    d_s = _sphere_d(signed_distance, ps_o[look], rad_s[look], d_s, cl_s, far, distance_bounds, caps, look)
    pen_before = float(max(0.0, -min(d_s.min(initial=np.inf), d_c0.min(initial=np.inf))))

    mv = np.flatnonzero(moved)
    iterations = 0
    converged = False
    costs: list[float] = []
    best: tuple[float, FloatArray, FloatArray] = (np.inf, q.copy(), T.copy())
    n_iter = int(fixed_iterations) if fixed_iterations > 0 else P.ik_iterations
    stall = fixed_iterations <= 0
    for it in range(n_iter + 1):
        R = T[:3, :3]
        e_c = targets[mv] - pc_o[mv]  # (k, 3)
        # skin samples that could be inside (Lipschitz bound), then exact distances for those
        reach = ref_d - np.linalg.norm(ps_o - ref_p, axis=1)
        cand = np.flatnonzero(reach < skin_margin_m)
        d, cl, nrm = _query(signed_distance, ps_o[cand])
        # rows along the distance's gradient, not the closest face's normal (a tie at edges and
        # vertices): a start 1e-6 m away then ends 1e-4 rad away, not 0.1 rad (YCB mustard)
        nrm = outward_directions(ps_o[cand], d, cl, nrm)
        ref_p[cand], ref_d[cand] = ps_o[cand], d - rad_s[cand]
        d = _sphere_d(signed_distance, ps_o[cand], rad_s[cand], d, cl, far, distance_bounds, caps, cand)
        rows_of = d < skin_margin_m if skin_hinge else d < 0.0
        pen_idx, pen_d, pen_n = cand[rows_of], d[rows_of], nrm[rows_of]
        err_c = float(np.sqrt(np.einsum("ij,ij->i", e_c, e_c)).max(initial=0.0))
        depth = float(-pen_d.min(initial=0.0))
        if err_c <= contact_tol_m and depth <= penetration_tol_m:
            converged = True
            break
        cost = float(np.sum(e_c * e_c) + skin_weight**2 * np.sum((skin_margin_m - pen_d) ** 2))
        costs.append(cost)
        if cost < best[0]:
            best = (cost, q.copy(), T.copy())
        if it == n_iter or (
            stall and len(costs) > stall_window and cost > (1.0 - stall_fraction) * costs[-1 - stall_window]
        ):
            break
        iterations += 1

        # rows: contacts (3 per moved contact) and penetrating skin samples (1 each)
        ps_h = (ps_o[pen_idx] - T[:3, 3]) @ R  # back to the hand frame
        J = R @ hand.point_jacobian(
            kin, np.concatenate([seg_c[mv], seg_s[pen_idx]]), np.concatenate([pc_h[mv], ps_h])
        )  # (k + np, 3, 21), object frame
        Jc, Js = J[: len(mv)], J[len(mv) :]
        Js_n = np.einsum("ni,nij->nj", pen_n, Js)  # (np, 21)
        rows = [Jc.reshape(-1, N_DOF), skin_weight * Js_n]
        if optimise_wrist:
            Wc = _wrist_columns(pc_o[mv], T[:3, 3]).reshape(-1, 6)
            Ws = np.einsum("ni,nij->nj", pen_n, _wrist_columns(ps_o[pen_idx], T[:3, 3]))
            Ws *= skin_weight
            rows = [np.hstack([rows[0], Wc]), np.hstack([rows[1], Ws])]
        A = np.vstack(rows)
        b = np.concatenate([e_c.ravel(), skin_weight * (skin_margin_m - pen_d)])
        lo = np.full(nv, -np.inf)
        hi = np.full(nv, np.inf)
        lo[:N_DOF], hi[:N_DOF] = lim[:, 0] - q, lim[:, 1] - q
        dx = _bounded_dls(A, b, lam2, lo, hi)
        dq = dx[:N_DOF]
        scale = min(1.0, max_step_rad / max(float(np.abs(dq).max()), 1e-12))
        if optimise_wrist:
            dt_norm = float(np.linalg.norm(dx[N_DOF : N_DOF + 3]))
            dw_norm = float(np.linalg.norm(dx[N_DOF + 3 :]))
            scale = min(scale, max_wrist_step_m / max(dt_norm, 1e-12))
            scale = min(scale, max_step_rad / max(dw_norm, 1e-12))
        dx = dx * scale  # 0 is feasible and the box is convex, so scaling keeps the limits
        if float(np.abs(dx).max()) < 1e-6:
            break
        q = np.clip(q + dx[:N_DOF], lim[:, 0], lim[:, 1])
        if optimise_wrist:
            Tn = np.eye(4)
            Tn[:3, :3] = exp_so3(dx[N_DOF + 3 :]) @ T[:3, :3]
            Tn[:3, 3] = T[:3, 3] + dx[N_DOF : N_DOF + 3]
            shift = Tn[:3, 3] - T0[:3, 3]
            if np.linalg.norm(shift) > max_wrist_shift_m:  # stay near the alignment
                Tn[:3, 3] = T0[:3, 3] + shift * (max_wrist_shift_m / np.linalg.norm(shift))
            T = Tn
        kin, pc_h, pc_o, ps_o = pose(q, T)

    if not converged and best[0] < costs[-1]:
        # the iterations ended on a worse pose than one already seen: return the best one
        q, T = best[1], best[2]
        kin, pc_h, pc_o, ps_o = pose(q, T)
    d_c1, _, _ = _query(signed_distance, pc_o)
    # exact deepest penetration; samples whose Lipschitz bound is >= 0 cannot be inside
    maybe_inside = np.flatnonzero(ref_d - np.linalg.norm(ps_o - ref_p, axis=1) < 0.0)
    d_s1, cl_s1, _ = _query(signed_distance, ps_o[maybe_inside])
    d_s1 = _sphere_d(
        signed_distance, ps_o[maybe_inside], rad_s[maybe_inside], d_s1, cl_s1, far, distance_bounds, caps, maybe_inside
    )
    pen_after = float(max(0.0, -min(d_s1.min(initial=np.inf), d_c1.min(initial=np.inf))))
    if link_collision:  # a link through a wall is at least its radius deep, whatever the points say
        pen_after = max(pen_after, _pierce_depth(hand, q, T, signed_distance))
    return Refinement(
        q=q,
        T_object_hand=T,
        targets=targets,
        contact_distance_before=d_c0,
        contact_distance_after=d_c1,
        moved=moved,
        iterations=iterations,
        converged=converged,
        max_penetration_before_m=pen_before,
        max_penetration_m=pen_after,
    )


def settle(
    refine_from: Callable[[FloatArray, FloatArray], Refinement],
    q: FloatArray,
    T_object_hand: FloatArray,
    depth_m: float,
    rounds: int,
    above_m: float,
) -> Iterator[Refinement]:
    """Refine a grasp again from where a refinement ended, while it is deeper than ``above_m``
    (ours, ``Params.settle_rounds``; issue 16: the skinned hand's animation must end within 2 mm).

    One refinement stops at its iteration cap or when it stalls, with its targets (the contacts'
    nearest surface points at its start) and its wrist allowance (``max_wrist_shift_m`` from its
    start) fixed; deep grasps are often left where the contacts' old targets hold the fingers
    in.  Another round starts from the pose reached, with new targets and a new allowance.

    Args:
        refine_from: ``(q, T_object_hand) -> Refinement``, the refinement to repeat (the same
            contacts, distance and settings).
        q, T_object_hand: the pose the last refinement ended in.
        depth_m: its deepest penetration [m] (``Refinement.max_penetration_m``).
        rounds: at most this many more refinements.
        above_m: stop once the grasp is no deeper than this [m].

    Yields:
        Each further refinement that is shallower than the one before; stops at the first that
        is not (which is not yielded), at ``above_m`` or after ``rounds``.  The caller may stop
        early (e.g. when a round loses a contact it needs).
    """
    for _ in range(rounds):
        if depth_m <= above_m:
            return
        ref = refine_from(q, T_object_hand)
        if not ref.max_penetration_m < depth_m:
            return
        yield ref
        q, T_object_hand, depth_m = ref.q, ref.T_object_hand, ref.max_penetration_m
