"""Make a grasp by placing the hand and closing the fingers until they touch (GraspIt!-style).

This is how the built-in database is authored (we have no motion capture): an animator gives a
wrist placement (where the palm faces, where the thumb points, which part of the palm meets the
object) and a preshape; :func:`auto_grasp` then

1. moves the hand along its palmar direction (+y) until the first skin point touches the
   surface (bisection to 0.1 mm), optionally stopping ``standoff_m`` short;
2. closes every digit's joints with fixed velocities.  When a segment touches, the joints that
   move it (the segment's own and all proximal joints of that digit) stop, and the distal joints go
   on closing, as GraspIt!'s auto-grasp does.  Each touch is found by bisection, so no skin point
   goes deeper than ``touch_tol_m`` (default 1 mm; the database asks for <= 2 mm);
3. reads the contacts: the potential contact points within ``contact_tol_m`` (5 mm) of the
   surface, with the closest surface point and the object's outward normal there (the paper takes
   normals from the closest object point; records store that surface point as the position).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import numpy as np

from graspmatch.hand.geometry import surface_samples
from graspmatch.hand.model import DIGITS, JOINT_INDEX, SEGMENT_NAMES, FloatArray, HandModel
from graspmatch.transforms import apply_T

#: (n,3) object-frame points -> (signed distance (n,) positive outside, closest (n,3), normal (n,3))
SignedDistanceFn = Callable[[FloatArray], tuple[FloatArray, FloatArray, FloatArray]]

#: Default closing velocities (relative rates) of each digit's joints, GraspIt!-like: the
#: fingers curl with the PIP a little faster than the MCP; the thumb flexes and adducts.
DEFAULT_CLOSING: dict[str, float] = {
    **{f"{f}_mcp_flex": 1.0 for f in ("index", "middle", "ring", "little")},
    **{f"{f}_pip_flex": 1.1 for f in ("index", "middle", "ring", "little")},
    **{f"{f}_dip_flex": 0.8 for f in ("index", "middle", "ring", "little")},
    "thumb_cmc_flex": 0.6,
    "thumb_mcp_flex": 0.6,
    "thumb_ip_flex": 0.6,
}


#: Thumb preshapes (cmc_abd, cmc_flex) [rad] tried when the authored one does not touch.
THUMB_PRESHAPES: tuple[tuple[float, float], ...] = tuple(
    (abd, flex) for abd in (-0.9, -0.6, -0.3, 0.0) for flex in (-0.2, 0.2, 0.5)
)


def frame_from_axes(palm_direction: FloatArray, thumb_direction: FloatArray) -> FloatArray:
    """Rotation ``R_object_hand`` whose hand +y (palmar) is ``palm_direction`` and +z (radial)
    is ``thumb_direction`` made orthogonal to it."""
    y = np.asarray(palm_direction, float)
    y = y / np.linalg.norm(y)
    z = np.asarray(thumb_direction, float)
    z = z - y * (y @ z)
    z = z / np.linalg.norm(z)
    return np.column_stack([np.cross(y, z), y, z])


@dataclass(frozen=True)
class GraspSpec:
    """An authored wrist placement and preshape.

    Attributes:
        target: (3,) object point inside the object that the palm line aims at (e.g. on its
            axis) [m].
        palm_direction: (3,) object-frame direction the palm faces (hand +y), toward the object.
        thumb_direction: (3,) object-frame direction of the hand's radial axis (hand +z).
        palm_point: (3,) hand-frame point placed on the approach line through ``target`` [m].
        preshape: joint angles [rad] by name before closing (others 0).
        closing: closing velocity per joint name (relative); joints not named do not move.
        standoff_m: stop the approach this far before the first touch [m].
        thumb_reach: if the closed thumb does not touch, move its pad toward the nearest
            surface point (damped least squares on the thumb joints, within limits).
        thumb_search: if the thumb still does not touch, try :data:`THUMB_PRESHAPES`.
        thumb_target: (3,) object point the thumb pad is steered to before the thumb closes
            (for grasps where the nearest surface point is the wrong one, e.g. the top face of a
            flat object held on the fingers) [m].
        roll_deg: turn the hand about its palm normal by this angle (a power grasp holds a
            cylinder obliquely across the palm) [deg].
    """

    target: tuple[float, float, float]
    palm_direction: tuple[float, float, float]
    thumb_direction: tuple[float, float, float]
    palm_point: tuple[float, float, float] = (0.062, 0.0, 0.0)
    preshape: Mapping[str, float] = field(default_factory=dict)
    closing: Mapping[str, float] = field(default_factory=lambda: dict(DEFAULT_CLOSING))
    standoff_m: float = 0.0
    roll_deg: float = 0.0
    thumb_reach: bool = True
    thumb_search: bool = True
    thumb_target: tuple[float, float, float] | None = None


@dataclass(frozen=True)
class AutoGrasp:
    """Result of :func:`auto_grasp`.

    Attributes:
        T_object_hand: (4, 4) wrist pose [m].
        q: (21,) joint angles [rad].
        contact_ids: (m,) potential contact points that touch.
        contact_positions: (m, 3) their object-frame positions [m] (points on the hand).
        contact_surface_points: (m, 3) the nearest object surface points [m].
        contact_normals: (m, 3) outward object normals at the closest surface points.
        contact_distances: (m,) signed distances of the contact points [m].
        max_penetration_m: deepest skin point inside the object (>= 0) [m].
    """

    T_object_hand: FloatArray
    q: FloatArray
    contact_ids: np.ndarray
    contact_positions: FloatArray
    contact_surface_points: FloatArray
    contact_normals: FloatArray
    contact_distances: FloatArray
    max_penetration_m: float


def _chain_segments(hand: HandModel) -> dict[str, list[int]]:
    out: dict[str, list[int]] = {d: [] for d in DIGITS}
    for i, name in enumerate(SEGMENT_NAMES):
        for d in DIGITS:
            if name.startswith(d + "_"):
                out[d].append(i)
    return out


def auto_grasp(
    hand: HandModel,
    sdf: SignedDistanceFn,
    spec: GraspSpec,
    *,
    touch_tol_m: float = 1e-3,
    contact_tol_m: float = 5e-3,
    step_rad: float = 0.03,
    max_steps: int = 200,
) -> AutoGrasp:
    """Place the hand by ``spec`` and close it on the object (see the module docstring)."""
    skin = surface_samples(hand)
    q = hand.clip(hand.angles_from_dict(dict(spec.preshape)))
    R = frame_from_axes(np.asarray(spec.palm_direction), np.asarray(spec.thumb_direction))
    a = np.deg2rad(spec.roll_deg)
    R = R @ np.array([[np.cos(a), 0.0, np.sin(a)], [0.0, 1.0, 0.0], [-np.sin(a), 0.0, np.cos(a)]])
    y = R[:, 1]
    target = np.asarray(spec.target, float)
    palm_pt = np.asarray(spec.palm_point, float)

    def T_at(s: float) -> FloatArray:
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = target - y * s - R @ palm_pt
        return T

    def skin_sd(q_: FloatArray, T: FloatArray, mask: np.ndarray | None = None) -> FloatArray:
        kin = hand.forward(q_)
        seg, loc = skin.segment, skin.local
        if mask is not None:
            seg, loc = seg[mask], loc[mask]
        p = hand.points_on_segments(kin, seg, loc)
        p = apply_T(T, p)
        return sdf(p)[0]

    # 1. approach along +y with the palm and fingers (the thumb is opened out of the way after)
    thumb_segs = np.array([i for i, n in enumerate(SEGMENT_NAMES) if n.startswith("thumb")])
    no_thumb = ~np.isin(skin.segment, thumb_segs)
    s_far = 0.25
    while skin_sd(q, T_at(s_far), no_thumb).min() < 0.0:
        s_far *= 1.5
        if s_far > 2.0:
            raise RuntimeError("auto_grasp: the preshaped hand overlaps the object at any approach distance")
    lo, hi = 0.0, s_far  # the palm point at the target (inside the object) overlaps; hi is clear
    if skin_sd(q, T_at(lo), no_thumb).min() >= 0.0:
        raise RuntimeError("auto_grasp: the palm point at the target does not touch the object")
    hi = _first_clear(lambda s_: skin_sd(q, T_at(s_), no_thumb).min() >= 0.0, lo, hi)
    T = T_at(hi + spec.standoff_m)
    # open the thumb (against its closing direction) until it is clear of the object
    thumb_dofs = np.array([JOINT_INDEX[n] for n in JOINT_INDEX if n.startswith("thumb")])
    open_dir = np.zeros(len(q))
    for name, v in spec.closing.items():
        if name.startswith("thumb"):
            open_dir[JOINT_INDEX[name]] = -v
    lim0 = hand.joint_limits
    q_start = q.copy()
    i_abd = JOINT_INDEX["thumb_cmc_abd"]
    for abd in (0.0, -1.0, 1.0):  # open as authored; else abducting; else adducting
        q = q_start.copy()
        d = open_dir.copy()
        d[i_abd] += abd
        for _ in range(60):
            if skin_sd(q, T, ~no_thumb).min() >= 0.0:
                break
            q[thumb_dofs] = np.clip(q + 0.03 * d, lim0[:, 0], lim0[:, 1])[thumb_dofs]
        if skin_sd(q, T, ~no_thumb).min() >= 0.0:
            break
    else:
        # try the thumb preshapes of the thumb search for one that is clear
        for abd, flex in THUMB_PRESHAPES:
            q = _thumb_preshape(hand, q_start, abd, flex)
            if skin_sd(q, T, ~no_thumb).min() >= 0.0:
                break
        else:
            q = q_start
    if skin_sd(q, T, ~no_thumb).min() < 0.0:
        # the thumb cannot be opened clear: back the whole hand off until nothing touches
        lo, hi = hi, s_far
        while skin_sd(q, T_at(hi)).min() < 0.0:
            hi *= 1.5
        hi = _first_clear(lambda s_: skin_sd(q, T_at(s_)).min() >= 0.0, lo, hi)
        T = T_at(hi + spec.standoff_m)

    # 2. close the digits
    vel = np.zeros(len(q))
    for name, v in spec.closing.items():
        vel[JOINT_INDEX[name]] = v
    if spec.thumb_target is not None:
        vel_f = vel.copy()
        vel_f[[JOINT_INDEX[n] for n in JOINT_INDEX if n.startswith("thumb")]] = 0.0
        q = _close(hand, q, T, vel_f, skin, skin_sd, touch_tol_m, step_rad, max_steps)
        q = _thumb_to_target(hand, q, T, np.asarray(spec.thumb_target, float), sdf, skin_sd, skin)
    q = _close(hand, q, T, vel, skin, skin_sd, touch_tol_m, step_rad, max_steps)

    # 2b. a thumb that closed without touching reaches for the surface with its pad; if it still
    # does not touch, try other thumb preshapes (fingers fixed) and keep the one that touches most
    if spec.thumb_reach:
        thumb_dofs = np.array([JOINT_INDEX[n] for n in JOINT_INDEX if n.startswith("thumb")])
        thumb_pts = np.array([c.id for c in hand.contact_points if c.name.startswith("thumb")])
        thumb_skin = np.isin(skin.segment, thumb_segs)
        vel_t = np.where(np.isin(np.arange(len(q)), thumb_dofs), vel, 0.0)

        def score(q_: FloatArray) -> tuple[int, float]:
            P = apply_T(T, hand.contact_positions(q_, thumb_pts))
            d = sdf(P)[0]
            if skin_sd(q_, T, thumb_skin).min() < -2.0 * touch_tol_m:
                return (-1, 0.0)
            return (int((np.abs(d) <= contact_tol_m).sum()), -float(np.abs(d).min()))

        best_q, best = q, score(q)
        q_reach = _thumb_reach(hand, q, T, sdf, skin, touch_tol_m)
        if score(q_reach) > best:
            best_q, best = q_reach, score(q_reach)
        if best[0] <= 0 and spec.thumb_search:
            for abd, flex in THUMB_PRESHAPES:
                qt = _thumb_preshape(hand, q, abd, flex)
                if skin_sd(qt, T, thumb_skin).min() < 0.0:
                    continue
                qt = _close(hand, qt, T, vel_t, skin, skin_sd, touch_tol_m, step_rad, max_steps)
                qt = _thumb_reach(hand, qt, T, sdf, skin, touch_tol_m)
                sc = score(qt)
                if sc > best:
                    best_q, best = qt, sc
        q = best_q

    # 3. contacts
    P_hand = hand.contact_positions(q)
    P = apply_T(T, P_hand)
    d, closest, normal = sdf(P)
    ids = np.flatnonzero(np.abs(d) <= contact_tol_m)
    sd_all = skin_sd(q, T)
    return AutoGrasp(
        T_object_hand=T,
        q=q,
        contact_ids=ids,
        contact_positions=P[ids],
        contact_surface_points=closest[ids],
        contact_normals=normal[ids],
        contact_distances=d[ids],
        max_penetration_m=float(max(0.0, -sd_all.min(), -d.min())),
    )


def _thumb_reach(
    hand: HandModel,
    q: FloatArray,
    T: FloatArray,
    sdf: SignedDistanceFn,
    skin,
    touch_tol_m: float,
    max_gap_m: float = 0.05,
) -> FloatArray:
    """Bring the thumb pad onto the surface with the pipeline's refinement IK (targets fixed,
    joint limits, skin kept out of the object), if it is not touching yet."""
    from graspmatch.params import Params
    from graspmatch.refine import refine_grasp

    pad = np.array([hand.contact_id("thumb_distal_pad")])
    P = apply_T(T, hand.contact_positions(q, pad))
    if sdf(P)[0][0] <= 2.0 * touch_tol_m:
        return q
    ref = refine_grasp(
        hand,
        q,
        T,
        pad,
        sdf,
        skin_segment=skin.segment,
        skin_local=skin.local,
        params=Params(refine_max_gap_m=max_gap_m, ik_iterations=120),
    )
    return ref.q


def _close(
    hand: HandModel,
    q: FloatArray,
    T: FloatArray,
    vel: FloatArray,
    skin,
    skin_sd,
    touch_tol_m: float,
    step_rad: float,
    max_steps: int,
) -> FloatArray:
    """GraspIt!-style closing: joints move with ``vel``; a touching segment stops its own and all
    proximal joints of its digit; every touch is found by bisection."""
    q = q.copy()
    lim = hand.joint_limits
    chains = _chain_segments(hand)
    seg_of_skin = skin.segment
    active = vel != 0.0
    anc = hand.ancestors
    vmax = np.abs(vel).max() if active.any() else 1.0
    for _ in range(max_steps):
        if not active.any():
            break
        dq = np.where(active, vel / vmax * step_rad, 0.0)
        q_try = np.clip(q + dq, lim[:, 0], lim[:, 1])
        moving = active & (np.abs(q_try - q) > 1e-9)
        if not moving.any():
            break
        sd = skin_sd(q_try, T)
        for segs in chains.values():
            dofs = np.zeros(len(q), bool)
            for s in segs:
                dofs |= anc[s]
            dofs &= moving
            if not dofs.any():
                continue
            mask = np.isin(seg_of_skin, segs)
            if sd[mask].min() >= -touch_tol_m:
                q[dofs] = q_try[dofs]
                continue
            a, b = 0.0, 1.0
            base = q.copy()
            for _ in range(12):
                m = 0.5 * (a + b)
                qm = base.copy()
                qm[dofs] = base[dofs] + m * (q_try[dofs] - base[dofs])
                if skin_sd(qm, T, mask).min() >= -touch_tol_m:
                    a = m
                else:
                    b = m
            q[dofs] = base[dofs] + a * (q_try[dofs] - base[dofs])
            qb = base.copy()
            qb[dofs] = base[dofs] + b * (q_try[dofs] - base[dofs])
            sdb = skin_sd(qb, T, mask)
            for s in np.unique(seg_of_skin[mask][sdb < -touch_tol_m]):
                active &= ~(anc[s] & dofs)
        at_lim = ((q <= lim[:, 0] + 1e-9) & (vel < 0)) | ((q >= lim[:, 1] - 1e-9) & (vel > 0))
        active &= ~at_lim
    return q


def _thumb_to_target(
    hand: HandModel,
    q: FloatArray,
    T: FloatArray,
    target: FloatArray,
    sdf: SignedDistanceFn,
    skin_sd,
    skin,
    iterations: int = 150,
    clearance_m: float = 0.004,
) -> FloatArray:
    """Steer the thumb pad (thumb joints only, within limits) to ``clearance_m`` outside the surface
    above ``target`` while no thumb skin enters the object; the thumb then closes onto it."""
    pad = hand.contact_id("thumb_distal_pad")
    seg = np.array([hand.contact_points[pad].segment])
    loc = hand.contact_points[pad].local[None]
    thumb = np.array([JOINT_INDEX[n] for n in JOINT_INDEX if n.startswith("thumb")])
    thumb_skin = np.isin(skin.segment, [i for i, n in enumerate(SEGMENT_NAMES) if n.startswith("thumb")])
    R, t = T[:3, :3], T[:3, 3]
    _, c, n = sdf(target[None])
    goal = c[0] + clearance_m * n[0]
    lim = hand.joint_limits
    for _ in range(iterations):
        kin = hand.forward(q)
        p_h = hand.points_on_segments(kin, seg, loc)
        err = goal - (p_h[0] @ R.T + t)
        if np.linalg.norm(err) < 1e-3:
            break
        J = (R @ hand.point_jacobian(kin, seg, p_h)[0])[:, thumb]
        dq = J.T @ np.linalg.solve(J @ J.T + 1e-4 * np.eye(3), err)
        m = np.abs(dq).max()
        if m > 0.05:
            dq *= 0.05 / m
        q_try = q.copy()
        q_try[thumb] = np.clip(q[thumb] + dq, lim[thumb, 0], lim[thumb, 1])
        if np.abs(q_try - q).max() < 1e-7 or skin_sd(q_try, T, thumb_skin).min() < 0.0:
            break
        q = q_try
    return q


def _first_clear(clear: Callable[[float], bool], lo: float, hi: float, tol: float = 1e-4) -> float:
    """Smallest approach distance within ``tol`` that is clear, by bisection (``clear(hi)``
    holds, ``clear(lo)`` does not) [m]."""
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        if clear(mid):
            hi = mid
        else:
            lo = mid
    return hi


def _thumb_preshape(hand: HandModel, q: FloatArray, cmc_abd: float, cmc_flex: float) -> FloatArray:
    """``q`` with the thumb straightened and set to a CMC preshape (within limits)."""
    out = q.copy()
    out[[JOINT_INDEX[n] for n in JOINT_INDEX if n.startswith("thumb")]] = 0.0
    out[JOINT_INDEX["thumb_cmc_abd"]] = cmc_abd
    out[JOINT_INDEX["thumb_cmc_flex"]] = cmc_flex
    return hand.clip(out)
