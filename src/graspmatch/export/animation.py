"""The ``reach_and_grasp`` animation of a grasp: reach in with an open hand, pre-shape, close.

Timeline (``DURATION_S`` = 1.2 s sampled at ``FPS`` = 30, 37 keys, linear interpolation):

* 0 - 0.55 of the time: the wrist moves in along the approach direction, from
  :data:`APPROACH_M` (15 cm) back to :data:`PREGRASP_M` (2 cm) back, keeping the final
  orientation; the fingers go from an open, relaxed hand (:data:`OPEN_POSE_DEG`) to the
  *pre-shape* between 0.2 and 0.55.  Each digit pre-shapes after its own :class:`DigitMotion`:
  by default it keeps the final grasp's ab/adduction and thumb opposition (the thumb's CMC
  angles) and opens its other flexions by 0.4 of the way back to the open hand; a digit that
  would reach into the object that way opens less, fully, or *wide* (:data:`WIDE_POSE_DEG`:
  fingers straight, the thumb out of opposition, beside the index).
* 0.55 - 0.75: the pre-shaped hand moves the last 2 cm into its final place.
* 0.75 - 1.0: the fingers close to the final joint angles.  All digits start together and turn
  at the same angular speed, so each stops on reaching its final angles, where its contacts are;
  the digit with the longest way to go stops last, at the last frame.  A digit closes with all
  its joints together, or the outer joints first (``distal``: the curled digit swings onto the
  object) or the knuckle first (``proximal``).
* Last resort (``close_moving``): the fingers close while the wrist makes its last 2 cm (0.55 -
  1.0), the reverse of opening the hand while backing it off along the approach.

The approach direction is the palm normal (out of the palm, toward the object): the hand comes
from the back of the hand.  When that path meets the object, the *extraction path* is tried
(:func:`_extract`): from the grasp the wrist backs out in small steps along the object's retreat
direction (the negative gradient of the skin's penetration into the distance grid's band with
respect to the wrist position; when no such step stays clear, a hand wedged round a part leaves
sideways or along it: the 26 cube-neighbour directions of the hand frame, nearest the retreat
direction first), each digit opening toward the open hand only as far as it stays clear (each
step within :data:`EXTRACT_ACCEPT_M`), and the clip plays it in reverse for its last
:data:`EXTRACT_KEYS` keys, after a straight move in to its far end (:func:`extraction_keyframes`)
along the first of several ways in (:func:`_ways_in`) that adds no depth.  Then other straight directions are tried
(toward the object's surface nearest the palm, a blend of the two, the palm normal tilted by
:data:`TILT_DEG` toward the fingers, the wrist and either side), then the first three with
``close_moving``.  The search stops at the first plan within the acceptance bound (below) or once
it has checked :data:`PLAN_BUDGET_CHECKS` (key, skin part) pairs for the grasp (about 1.5 s of
CPU here; a count, so that every machine makes the same plan; the extraction path is tried before
it stops, if it was not yet), keeping the least penetrating plan; the summary says how many paths
were tried and whether the budget ran out.
For each direction the start is moved farther back (up to :data:`MAX_APPROACH_M`) while any of
the hand is closer than :data:`MIN_START_CLEARANCE_M` to the object (a lower bound of the
distance: the object's k-DOP).

The search is per digit: the skin splits into parts (:data:`PARTS`) that each follow the wrist
and at most one digit's joints, so a digit's penetration along a wrist path depends on its own
motion only.  On a path the planner checks every digit's default motion; each digit that goes
deeper than the acceptance bound tries :data:`DIGIT_OPTIONS` in turn (checking its own part
only) and keeps the least penetrating; the palm depends on the path alone (a path whose palm
enters the object is dropped).  The combined plan is then checked in full.  The acceptance
bound is the grasp's own penetration (the last key), at least 1 mm, plus 0.25 mm, capped at
:data:`MAX_PENETRATION_M`.  Parts in poses already checked (the same wrist pose and joint
angles: the keys after a digit has closed, the final grasp) are not checked again.

Penetration is the object's signed distance at every vertex of the skinned hand
(:mod:`graspmatch.export.skinned`), at every key, *exact*: the skin's vertices are grouped, each
group with a sphere that holds it in the key's pose (:class:`_SkinGroups`); a narrow-band
distance grid of the object (:mod:`graspmatch.export.distance_grid`, built once per object) clears
the spheres that cannot reach the object and bounds the rest vertex by vertex from below; the
object is queried exactly only where a bound could undercut the deepest point found (branch and
bound).  Planning costs a few tenths of a second per grasp, at most about the budget's
:data:`PLAN_BUDGET_CHECKS` plus the path in progress and the extraction path (README).  The final grasp pose may
itself penetrate (synthesis checks fewer points than the skin has): the summary reports it per
grasp (``final_penetration_m``) and says so in ``note`` when a key goes deeper than
:data:`MAX_PENETRATION_M`.

The final frame is exactly the grasp (``T_object_hand``, ``q``), so a viewer that does not play
the animation shows the grasp.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np

from graspmatch.hand.model import DIGITS, JOINT_INDEX, JOINT_NAMES, FloatArray, HandModel

#: Frames per second and length of the animation (the issue: about 1.2 s at 30 fps).
FPS = 30
DURATION_S = 1.2
#: The start: this far back along the approach direction [m].
APPROACH_M = 0.15
#: The pre-shaped hand stops this far back before its last move in [m] (ours).
PREGRASP_M = 0.02
#: The start is pushed back (to at most MAX_APPROACH_M) until all of the hand is this far from
#: the object [m].
MIN_START_CLEARANCE_M = 0.10
MAX_APPROACH_M = 0.40
#: Penetration the planner accepts [m] (the issue's bound: 2 mm at any frame).
MAX_PENETRATION_M = 2e-3

#: Approach directions tilted this far from the palm normal are tried after the others [deg]
#: (ours), and the fingers close while moving in on the first this many directions only.
TILT_DEG = 30.0
N_CLOSE_MOVING_PATHS = 3

#: The extraction path (:func:`_extract`, ours): the wrist backs out of the grasp in steps of
#: EXTRACT_STEP_M, this many keys (the clip's last EXTRACT_KEYS / 36 of the time, played in
#: reverse); each digit opens toward the open hand by up to 1 / (steps left) of its remaining way
#: per step, as far as it stays within the acceptance bound.
EXTRACT_STEP_M = 0.003
EXTRACT_KEYS = 14
#: The extraction path's steps may go this deep [m] even when the plan's acceptance bound is
#: tighter (ours): a hand wedged in a grasp (a bunny's ear, an elephant's trunk) often cannot
#: back out 3 mm without touching 1.25 mm deep; the path still stays within the issue's 2 mm.
EXTRACT_ACCEPT_M = MAX_PENETRATION_M - 0.25e-3
#: Planning budget per grasp (ours): the path search stops once it has checked this many (key,
#: skin part) pairs not checked before (the extraction path is tried before stopping if it was
#: not yet), keeping the least penetrating plan found.  A count of the work, not a time, so that
#: the plan is the same on every machine and under any load; on the 2026-12-22 machine a pair
#: costs 0.45-0.95 ms of CPU (median 0.74 ms over 26 grasps of 5 real meshes), so the budget is
#: about 1.5 s of CPU there.
PLAN_BUDGET_CHECKS = 2000
#: The straight paths tried before the extraction path.
N_STRAIGHT_BEFORE_EXTRACTION = 1
#: ... and when the grasp itself is deeper than MAX_PENETRATION_M (the bound is then its own depth
#: + 0.25 mm): the straight paths, which leave such a pose as they found it, are tried first.
N_STRAIGHT_BEFORE_EXTRACTION_DEEP = 3

#: Phase boundaries as fractions of the duration (ours).
T_SHAPE_START, T_PREGRASP, T_CLOSE = 0.2, 0.55, 0.75

#: An open, relaxed hand (degrees, ours): fingers slightly flexed and spread, thumb out of the
#: palm plane.
OPEN_POSE_DEG: dict[str, float] = {
    **{f"{f}_mcp_flex": 8.0 for f in DIGITS[:4]},
    **{f"{f}_pip_flex": 12.0 for f in DIGITS[:4]},
    **{f"{f}_dip_flex": 6.0 for f in DIGITS[:4]},
    "index_mcp_abd": -6.0,
    "ring_mcp_abd": -4.0,
    "little_mcp_abd": -10.0,
    "thumb_cmc_abd": -40.0,
    "thumb_cmc_flex": 0.0,
    "thumb_mcp_flex": 5.0,
    "thumb_ip_flex": 5.0,
}

#: A flat, wide-open digit (degrees, ours): fingers straight, the thumb spread beside the index
#: out of the way of the palm (its CMC turned back from opposition).  A digit whose grasp-like
#: pre-shape would sweep through the object reaches in like this.
WIDE_POSE_DEG: dict[str, float] = {
    **{f"{f}_mcp_flex": -10.0 for f in DIGITS[:4]},
    **{f"{f}_pip_flex": 0.0 for f in DIGITS[:4]},
    **{f"{f}_dip_flex": 0.0 for f in DIGITS[:4]},
    "thumb_cmc_abd": 10.0,
    "thumb_cmc_flex": -20.0,
    "thumb_mcp_flex": 0.0,
    "thumb_ip_flex": 0.0,
}

#: Joints that open for the pre-shape: the flexions, but for the thumb's base (its CMC turns the
#: thenar eminence, which lies against the object in power grasps); the rest keep their final
#: values.
FLEX_JOINTS = tuple(i for i, n in enumerate(JOINT_NAMES) if n.endswith("_flex") and not n.startswith("thumb_cmc"))
DIGIT_JOINTS: dict[str, tuple[int, ...]] = {
    d: tuple(i for i, n in enumerate(JOINT_NAMES) if n.startswith(d)) for d in DIGITS
}
#: Proximal (0) to distal (2) level of each joint, for the closing orders.
JOINT_LEVEL = np.array(
    [
        0
        if ("_mcp_" in n and not n.startswith("thumb")) or n.startswith("thumb_cmc")
        else 1
        if n.endswith("_pip_flex") or n.startswith("thumb_mcp")
        else 2
        for n in JOINT_NAMES
    ]
)


@dataclass(frozen=True)
class DigitMotion:
    """How one digit pre-shapes and closes.

    Attributes:
        reference: ``relaxed``: the pre-shape opens the digit's flexions (not the thumb's CMC)
            toward :data:`OPEN_POSE_DEG`; ``wide``: every joint of the digit but the fingers'
            ab/adduction opens toward :data:`WIDE_POSE_DEG` (the thumb leaves opposition).
        opening: fraction of the way from the final angles to the reference.
        order: the closing: ``together`` (every joint at once, in proportion), ``distal`` (the
            outer joints curl first, the knuckle last: the curled digit swings onto the object)
            or ``proximal`` (knuckle first).
    """

    reference: str = "relaxed"
    opening: float = 0.4
    order: str = "together"

    def as_dict(self) -> dict[str, Any]:
        return {"reference": self.reference, "opening": float(self.opening), "order": self.order}


#: The digit motions the planner tries, in this order, for each digit whose default motion
#: (the first) reaches into the object: nearer the grasp's shape, open, wide open, wide open
#: with the outer joints curling first.
DIGIT_OPTIONS: tuple[DigitMotion, ...] = (
    DigitMotion("relaxed", 0.4, "together"),
    DigitMotion("relaxed", 0.15, "together"),
    DigitMotion("relaxed", 1.0, "together"),
    DigitMotion("wide", 1.0, "together"),
    DigitMotion("wide", 1.0, "distal"),
    DigitMotion("relaxed", 1.0, "distal"),
    DigitMotion("wide", 1.0, "proximal"),
)


@dataclass(frozen=True)
class HandAnimation:
    """A sampled hand animation in the object frame.

    Attributes:
        times: (n,) key times [s], 0 .. duration.
        T_object_hand: (n, 4, 4) wrist pose per key.
        q: (n, 21) joint angles per key [rad].
        max_penetration_m: deepest penetration of the skinned hand into the object over all keys
            (exact over every vertex of the skin).
        penetration_per_frame_m: (n,) the same per key; the last is the grasp's own.
        start_clearance_m: a lower bound of the distance of the skinned hand to the object at the
            first key.
        approach_direction: (3,) unit direction the hand moves in (object frame).
        approach_m: how far back the start is along it [m].
        opening: the largest of the digits' pre-shape openings (0 = final angles, 1 = the
            reference open hand; each digit's in ``digit_motions``); on the extraction path the
            largest fraction of a joint's way to the open hand at the path's far end.
        exact: the object's mesh is closed, so the penetrations are exact (on an open mesh the
            grid's bounds may miss points near its holes).
    """

    times: FloatArray
    T_object_hand: FloatArray
    q: FloatArray
    max_penetration_m: float
    penetration_per_frame_m: FloatArray
    start_clearance_m: float
    approach_direction: FloatArray
    approach_m: float
    opening: float
    exact: bool = True

    name: str = "reach_and_grasp"
    #: (digit, DigitMotion) pairs: each digit's pre-shape and closing order (none on the
    #: extraction path, whose digits open as far as they stay clear).
    digit_motions: tuple[tuple[str, DigitMotion], ...] = ()
    #: The fingers close while the wrist makes its last move in (else after it arrived).
    close_moving: bool = False
    #: The clip's end is the extraction path (:func:`_extract`) played in reverse.
    extracted: bool = False
    #: Candidate paths checked, and whether the search stopped on :data:`PLAN_BUDGET_CHECKS`.
    paths_tried: int = 0
    budget_exhausted: bool = False

    @property
    def final_penetration_m(self) -> float:
        """Penetration of the grasp itself (the last key) [m]."""
        return float(self.penetration_per_frame_m[-1])

    def summary(self) -> dict[str, Any]:
        """The plain dict stored per grasp in grasps.json (``animation``).

        ``within_bound`` says whether every key stays within :data:`MAX_PENETRATION_M`; when it
        does not, ``note`` says where the excess is: the final grasp pose itself (from synthesis,
        which the animation must end on; and the motion too when it goes more than 0.25 mm deeper)
        or the motion.
        """
        pen = np.asarray(self.penetration_per_frame_m, dtype=float)
        worst = int(np.argmax(pen))
        out: dict[str, Any] = {
            "name": self.name,
            "fps": FPS,
            "duration_s": float(self.times[-1]),
            "frames": len(self.times),
            "max_penetration_m": float(self.max_penetration_m),
            "max_penetration_frame": worst,
            "final_penetration_m": self.final_penetration_m,
            "penetration_bound_m": MAX_PENETRATION_M,
            "within_bound": bool(self.max_penetration_m <= MAX_PENETRATION_M),
            "penetration_exact": bool(self.exact),
            "start_clearance_m": float(self.start_clearance_m),
            "approach_m": float(self.approach_m),
            "approach_direction_object": [float(x) for x in self.approach_direction],
            "preshape_opening": float(self.opening),
            "digit_motions": {d: m.as_dict() for d, m in self.digit_motions},
            "close_while_moving_in": bool(self.close_moving),
            "extraction_path": bool(self.extracted),
            "paths_tried": int(self.paths_tried),
            "planning_budget_exhausted": bool(self.budget_exhausted),
        }
        if self.final_penetration_m > MAX_PENETRATION_M:
            out["note"] = (
                f"the final grasp pose itself penetrates the object by {1000 * self.final_penetration_m:.2f} mm "
                f"(> {1000 * MAX_PENETRATION_M:.0f} mm, measured at the skin)"
            )
            if self.max_penetration_m > self.final_penetration_m + 0.25e-3:
                out["note"] += f"; the motion goes deeper, {1000 * self.max_penetration_m:.2f} mm at frame {worst}"
        elif self.max_penetration_m > MAX_PENETRATION_M:
            out["note"] = (
                f"the motion penetrates the object by {1000 * self.max_penetration_m:.2f} mm at frame {worst} "
                f"(> {1000 * MAX_PENETRATION_M:.0f} mm)"
            )
        return out


def open_pose(hand: HandModel) -> FloatArray:
    """(21,) the open, relaxed hand [rad], within the joint limits."""
    q = np.zeros(len(JOINT_NAMES))
    for n, v in OPEN_POSE_DEG.items():
        q[JOINT_INDEX[n]] = np.deg2rad(v)
    return hand.clip(q)


def _ease(x: FloatArray) -> FloatArray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def preshape(
    hand: HandModel, q_final: FloatArray, opening: float, digits: dict[str, DigitMotion] | None = None
) -> FloatArray:
    """The pre-shape: per digit its :class:`DigitMotion`'s opening toward its reference (default:
    final ab/adductions, flexions opened by ``opening`` of the way to the open hand)."""
    q = np.array(q_final, dtype=float)
    qo, qw = open_pose(hand), wide_pose(hand)
    flex = set(FLEX_JOINTS)
    for d, jj in DIGIT_JOINTS.items():
        m = (digits or {}).get(d) or DigitMotion("relaxed", opening)
        if m.reference == "wide":
            idx = [j for j in jj if not (JOINT_NAMES[j].endswith("_mcp_abd") and d != "thumb")]
            idx = [j for j in idx if JOINT_NAMES[j] != "thumb_mcp_abd"]
            ref = qw
        else:
            idx, ref = [j for j in jj if j in flex], qo
        q[idx] = q_final[idx] + m.opening * (ref[idx] - q_final[idx])
    return q


def wide_pose(hand: HandModel) -> FloatArray:
    """(21,) the flat, wide-open hand of :data:`WIDE_POSE_DEG` [rad] (other joints 0), within the
    joint limits."""
    q = np.zeros(len(JOINT_NAMES))
    for n, v in WIDE_POSE_DEG.items():
        q[JOINT_INDEX[n]] = np.deg2rad(v)
    return hand.clip(q)


def _staged(s: FloatArray, order: str) -> FloatArray:
    """(n, 21) progress of each joint for the digit progress ``s`` (n,) in a closing order."""
    s = np.asarray(s, dtype=float)[:, None]
    if order == "together":
        return np.repeat(s, len(JOINT_NAMES), axis=1)
    level = JOINT_LEVEL if order == "proximal" else 2 - JOINT_LEVEL
    return np.clip((s - 0.25 * level[None]) / 0.5, 0.0, 1.0)


def keyframes(
    hand: HandModel,
    q_final: FloatArray,
    T_final: FloatArray,
    direction: FloatArray,
    opening: float = 0.4,
    approach_m: float = APPROACH_M,
    fps: int = FPS,
    duration_s: float = DURATION_S,
    *,
    digits: dict[str, DigitMotion] | None = None,
    close_moving: bool = False,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Key times (n,), wrist poses (n, 4, 4) and joint angles (n, 21) of one plan.

    ``digits`` gives each digit's pre-shape and closing (:class:`DigitMotion`; default: the
    relaxed pre-shape at ``opening``, closing together).  ``close_moving``: the fingers close
    while the wrist makes its last :data:`PREGRASP_M` move in (the reverse of opening the hand
    while backing it away), instead of after it.
    """
    n = round(duration_s * fps) + 1
    times = np.arange(n) / fps
    u = times / times[-1]
    qf = np.asarray(q_final, dtype=float)
    qo, qp = open_pose(hand), preshape(hand, qf, opening, digits)
    t_close, t_last = (T_PREGRASP, 1.0) if close_moving else (T_CLOSE, T_CLOSE)
    # distance back along the approach direction
    back = np.where(
        u < T_PREGRASP,
        approach_m + (PREGRASP_M - approach_m) * _ease(u / T_PREGRASP),
        PREGRASP_M * (1.0 - _ease((u - T_PREGRASP) / (max(t_last, T_CLOSE) - T_PREGRASP))),
    )
    back[-1] = 0.0
    T = np.repeat(np.asarray(T_final, dtype=float)[None], n, axis=0)
    T[:, :3, 3] -= back[:, None] * direction[None, :]
    # fingers: open -> pre-shape, then close digit by digit at a common angular speed
    s_shape = _ease((u - T_SHAPE_START) / (T_PREGRASP - T_SHAPE_START))
    q = qo[None] + s_shape[:, None] * (qp - qo)[None]
    travel = {d: float(np.abs(qf[list(j)] - qp[list(j)]).max()) for d, j in DIGIT_JOINTS.items()}
    longest = max(max(travel.values()), 1e-9)
    closing = u >= t_close
    for d, j in DIGIT_JOINTS.items():
        jj = list(j)
        m = (digits or {}).get(d) or DigitMotion("relaxed", opening)
        if close_moving:  # every digit closes as the wrist moves in, all arriving together
            s = _ease((u - t_close) / (1.0 - t_close))
        else:
            finish = t_close + (1.0 - t_close) * travel[d] / longest  # this digit stops here
            s = np.clip((u - t_close) / max(finish - t_close, 1e-9), 0.0, 1.0)
        prog = _staged(s[closing], m.order)[:, jj]
        q[np.ix_(closing, jj)] = qp[jj][None] + prog * (qf[jj] - qp[jj])[None]
    q[-1] = qf
    return times, T, q


class _SkinGroups:
    """Skin vertices in small groups, each with a sphere that holds it in any pose.

    A group's vertices share the joint of their largest weight, ``j``, and lie within ``r`` of
    their centre ``c`` in the bind pose.  A skinned vertex is a convex combination of
    ``S_k v`` over its joints (skinning matrices ``S_k``, rigid), so it lies within
    ``r + max_k (|(S_k - S_j) c| + ||R_k - R_j||_F r)`` of ``S_j c``: a sphere, per pose, that
    needs only the group's centre and joints.
    """

    def __init__(self, skin: Any, vertices: np.ndarray) -> None:
        sel = np.asarray(vertices, dtype=np.int64)
        W, J, V = skin.weights[sel], skin.joints[sel], skin.vertices[sel]
        n = len(sel)
        primary = J[np.arange(n), np.argmax(W, axis=1)]
        cell = np.floor((V - V.min(axis=0)) / GROUP_CELL_M).astype(np.int64)
        key = ((primary * 1000 + cell[:, 0]) * 1000 + cell[:, 1]) * 1000 + cell[:, 2]
        _u, group = np.unique(key, return_inverse=True)
        n_groups = int(group.max()) + 1
        counts = np.bincount(group, minlength=n_groups)
        centre = np.stack([np.bincount(group, V[:, a], n_groups) for a in range(3)], axis=1) / counts[:, None]
        radius = np.zeros(n_groups)
        np.maximum.at(radius, group, np.linalg.norm(V - centre[group], axis=1))
        joint = np.zeros(n_groups, dtype=np.int64)
        joint[group] = primary
        # each group's other joints (weights > 0), padded with its own joint
        pairs = np.unique(np.column_stack([np.repeat(group, J.shape[1]), J.ravel()])[W.ravel() > 0], axis=0)
        pairs = pairs[pairs[:, 1] != joint[pairs[:, 0]]]
        m = max(1, int(np.bincount(pairs[:, 0], minlength=n_groups).max()) if len(pairs) else 1)
        others = np.repeat(joint[:, None], m, axis=1)
        slot = np.arange(len(pairs)) - np.searchsorted(pairs[:, 0], pairs[:, 0])
        others[pairs[:, 0], slot] = pairs[:, 1]
        self.vertices, self.group, self.n_groups = sel, group, n_groups
        self.centre, self.radius, self.joint, self.others = centre, radius, joint, others
        self.W, self.J, self.V = W, J, V
        order = np.argsort(group, kind="stable")
        self.order = order
        self.starts = np.concatenate([[0], np.cumsum(counts)])

    def spheres(self, S: FloatArray, sel: np.ndarray | None = None) -> tuple[FloatArray, FloatArray]:
        """Centres (frames, groups, 3) and radii (frames, groups) for skinning matrices
        (frames, 22, 4, 4), of every group or of the groups ``sel``."""
        sel = np.arange(self.n_groups) if sel is None else np.asarray(sel, dtype=np.int64)
        f, nj = S.shape[:2]
        centre, joint, others, radius = self.centre[sel], self.joint[sel], self.others[sel], self.radius[sel]
        # every joint's skinning matrix applied to every group's centre: one matrix product
        ch = np.append(centre, np.ones((len(sel), 1)), axis=1)
        Y = (np.ascontiguousarray(S[:, :, :3, :]).reshape(-1, 4) @ ch.T).reshape(f, nj, 3, len(sel))
        Y = Y.transpose(0, 3, 1, 2)  # (f, g, joint, 3)
        g = np.arange(len(sel))
        C = Y[:, g, joint]  # (f, g, 3)
        moved = np.linalg.norm(Y[:, g[:, None], others] - C[:, :, None], axis=-1)  # (f, g, m)
        # ||R_k - R_j||_F^2 = 6 - 2 tr(R_k^T R_j) for rotations
        R = S[:, :, :3, :3]
        tr = np.einsum("fkab,fjab->fkj", R, R)
        turn = np.sqrt(np.maximum(6.0 - 2.0 * tr[:, others, joint[:, None]], 0.0))  # (f, g, m)
        rho = radius + (moved + turn * radius[None, :, None]).max(axis=-1)
        return C, rho + SPHERE_MARGIN_M

    def members(self, groups: np.ndarray) -> np.ndarray:
        """Local indices of the vertices of the given groups."""
        if len(groups) == 0:
            return np.zeros(0, dtype=np.int64)
        lens = self.starts[groups + 1] - self.starts[groups]
        k = np.arange(int(lens.sum())) - np.repeat(np.cumsum(lens) - lens, lens)
        return self.order[np.repeat(self.starts[groups], lens) + k]

    def pose_pairs(self, S: FloatArray, frames: np.ndarray, local: np.ndarray) -> FloatArray:
        """Skinned positions (n, 3) of vertices ``local`` at frames ``frames`` (pairs)."""
        n_j = S.shape[1]
        S12 = np.ascontiguousarray(S[:, :, :3, :]).reshape(-1, 12)
        flat = frames[:, None] * n_j + self.J[local]
        W = self.W[local]
        B = S12[flat[:, 0]] * W[:, :1]
        for k in range(1, flat.shape[1]):
            m = np.flatnonzero(W[:, k] > 0.0)  # most vertices follow one joint
            B[m] += S12[flat[m, k]] * W[m, k : k + 1]
        V = self.V[local]
        return np.stack(
            [
                B[:, 4 * a] * V[:, 0] + B[:, 4 * a + 1] * V[:, 1] + B[:, 4 * a + 2] * V[:, 2] + B[:, 4 * a + 3]
                for a in range(3)
            ],
            axis=1,
        )


#: Bind-pose cell size of a skin vertex group [m] (ours).
GROUP_CELL_M = 0.010
#: Added to every group sphere's radius against rounding (the trace form of ||R_k - R_j|| loses
#: about 1e-8 of it) [m].
SPHERE_MARGIN_M = 1e-6


class _Checker:
    """Penetration and clearance of the posed skin against one object, every frame at once.

    Each key's skin is tested group by group (:class:`_SkinGroups`) against the object's
    narrow-band distance grid (:mod:`graspmatch.export.distance_grid`, built once per object):
    only the groups whose sphere may reach the object are skinned vertex by vertex.  Planning
    ranks candidate plans by the interpolated distance at every :data:`PLAN_STRIDE`-th skin
    vertex; the chosen plan's penetration is exact at every skin vertex of every key (branch and
    bound on the grid's lower bounds); the start's clearance is a lower bound (the object's
    k-DOP) over every skin vertex.
    """

    def __init__(self, hand: HandModel, obj: Any) -> None:
        from graspmatch.export.distance_grid import distance_grid

        self.hand = hand
        self.grid = distance_grid(obj)
        self.skin, self.full = _skin_groups(hand.params.length_m, hand.params.breadth_m, hand.params.side)
        self._inv_bind = self.skin.inverse_bind
        self.part = _group_parts(self.full)
        self._cache: dict[bytes, float] = {}
        #: (key, part) pairs checked so far (cache misses): the planner's budget counts these
        self.checked = 0

    def _S(self, T: FloatArray, q: FloatArray) -> FloatArray:
        from graspmatch.export.skinned import joint_transforms_batch

        return np.asarray(T).reshape(-1, 4, 4)[:, None] @ joint_transforms_batch(self.hand, q) @ self._inv_bind[None]

    def _near(self, S: FloatArray, want: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(frame, group) pairs whose sphere may reach into the object, among the (frame, part)
        pairs that ``want`` (frames, len(PARTS)) marks."""
        frames = np.flatnonzero(want.any(axis=1))
        sel = np.flatnonzero(np.isin(self.part, np.flatnonzero(want.any(axis=0))))
        if len(frames) == 0 or len(sel) == 0:
            return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
        C, rho = self.full.spheres(S[frames], sel)
        Cf, r = C.reshape(-1, 3), rho.ravel()
        lb = self.grid.lower_bound(Cf)
        near = np.flatnonzero(lb < r)
        # the k-DOP bound, tighter away from the object, for the spheres the grid does not clear
        lb_far = self.grid.far_lower_bound(Cf[near], coarse=True)
        near = near[np.maximum(lb[near], lb_far) < r[near]]
        f, g = np.divmod(near, len(sel))
        f, g = frames[f], sel[g]
        keep = want[f, self.part[g]]
        return f[keep], g[keep]

    def _first_same(self, S: FloatArray) -> np.ndarray:
        """(frames, groups) the earliest frame from which a group's skinning matrices are
        unchanged (its vertices are where they were then)."""
        groups = self.full
        same_joint = np.all(S[1:] == S[:-1], axis=(-1, -2))  # (frames - 1, 22)
        cols = np.concatenate([groups.joint[:, None], groups.others], axis=1)
        same = same_joint[:, cols].all(axis=-1)  # (frames - 1, groups)
        first = np.zeros((len(S), groups.n_groups), dtype=np.int64)
        for k in range(1, len(S)):
            first[k] = np.where(same[k - 1], first[k - 1], k)
        return first

    def penetration(self, T: FloatArray, q: FloatArray) -> FloatArray:
        """(n,) exact deepest penetration per frame over every skin vertex [m]."""
        return self.penetration_parts(T, q).max(axis=1)

    def _key(self, T: FloatArray, q: FloatArray, part: int) -> bytes:
        """What a part's skin in one key depends on: the wrist pose and the part's joints."""
        return part.to_bytes(1, "little") + T.tobytes() + q[_PART_JOINTS[part]].tobytes()

    def penetration_parts(self, T: FloatArray, q: FloatArray, parts: Sequence[int] | None = None) -> FloatArray:
        """(n, len(PARTS)) exact deepest penetration per frame and part of the skin [m] (only
        ``parts`` when given; the others are 0).  A part in a pose seen before (this checker, any
        plan) is not checked again: it is the same skin."""
        T, q = np.asarray(T, dtype=float).reshape(-1, 4, 4), np.asarray(q, dtype=float).reshape(-1, len(JOINT_NAMES))
        n_parts = len(PARTS)
        out = np.zeros((len(T), n_parts))
        want = np.zeros((len(T), n_parts), dtype=bool)
        keys = {}
        for fr in range(len(T)):
            for pt in range(n_parts) if parts is None else parts:
                key = self._key(T[fr], q[fr], pt)
                hit = self._cache.get(key)
                if hit is None:
                    want[fr, pt] = True
                    keys[fr, pt] = key
                else:
                    out[fr, pt] = hit
        if want.any():
            self.checked += int(want.sum())
            out[want] = self._penetration(T, q, want)[want]
            for (fr, pt), key in keys.items():
                self._cache[key] = float(out[fr, pt])
        return out

    def _penetration(self, T: FloatArray, q: FloatArray, want: np.ndarray) -> FloatArray:
        groups = self.full
        S = self._S(T, q)
        n_parts = len(PARTS)
        f, g = self._near(S, want)
        if len(g) == 0:
            return np.zeros((len(S), n_parts))
        # a group whose joints did not move since an earlier key is skinned once
        cf = self._first_same(S)[f, g]
        inst, which = np.unique(cf * groups.n_groups + g, return_inverse=True)
        uf, ug = np.divmod(inst, groups.n_groups)
        lens = groups.starts[ug + 1] - groups.starts[ug]
        v = groups.members(ug)
        P_u = groups.pose_pairs(S, np.repeat(uf, lens), v)
        L_u = self.grid.lower_bound(P_u)
        # every (key, group) pair takes its instance's block
        offs = np.cumsum(lens) - lens
        blen = lens[which]
        k = np.arange(int(blen.sum())) - np.repeat(np.cumsum(blen) - blen, blen)
        idx = np.repeat(offs[which], blen) + k
        sets = np.repeat(f * n_parts + self.part[g], blen)
        m = self.grid.exact_minimum(P_u[idx], L_u[idx], sets, len(S) * n_parts, ids=idx)
        return np.maximum(-m, 0.0).reshape(len(S), n_parts)

    def retreat_direction(self, T: FloatArray, q: FloatArray) -> FloatArray | None:
        """(3,) unit wrist translation that moves the skin near the object out of it fastest, or
        None when no skin vertex is within the grid's band of the surface: the sum of the
        object's distance gradients at those vertices, each weighted by how deep it is (``band``
        less its distance), i.e. the negative gradient of the skin's total penetration into the
        band with respect to the wrist's position."""
        S = self._S(T[None], q[None])
        C, rho = self.full.spheres(S)
        band = self.grid.band
        g = np.flatnonzero(self.grid.lower_bound(C[0]) < rho[0] + band)
        if len(g) == 0:
            return None
        v = self.full.members(g)
        P = self.full.pose_pairs(S, np.zeros(len(v), dtype=np.int64), v)
        d = self.grid.estimate(P)
        near = d < 0.9 * band
        if not near.any():
            return None
        P, w = P[near], band - d[near]
        h = 0.5 * self.grid.h
        grad = np.stack(
            [(self.grid.estimate(P + h * e) - self.grid.estimate(P - h * e)) / (2.0 * h) for e in np.eye(3)], axis=1
        )
        out = (w[:, None] * grad).sum(axis=0)
        norm = float(np.linalg.norm(out))
        return out / norm if norm > 1e-9 else None

    def start_clearance(self, T: FloatArray, q: FloatArray) -> float:
        """A lower bound of the distance of the whole skin to the object in one pose [m]."""
        S = self._S(T[None], q[None])
        C, rho = self.full.spheres(S)
        F = self.grid.far_lower_bound(C[0])
        # only the groups whose sphere could hold the nearest vertex
        g = np.flatnonzero(F - rho[0] < (F + rho[0]).min())
        v = self.full.members(g)
        P = self.full.pose_pairs(S, np.zeros(len(v), dtype=np.int64), v)
        return float(self.grid.far_lower_bound(P).min())


#: Parts of the skin for the planner: the palm (follows the wrist only), each digit (follows the
#: wrist and that digit's joints), the webs between two fingers.
PARTS: tuple[str, ...] = ("palm", *DIGITS, "web")


#: The joints (indices into JOINT_NAMES) each part of :data:`PARTS` follows besides the wrist.
_PART_JOINTS: tuple[list[int], ...] = (
    [],
    *(list(DIGIT_JOINTS[d]) for d in DIGITS),
    list(range(len(JOINT_NAMES))),
)


def _group_parts(groups: _SkinGroups) -> np.ndarray:
    """(groups,) the index into :data:`PARTS` of each skin group, from the joints it follows."""
    from graspmatch.export.skinned import JOINT_NODE_NAMES

    node_part = np.array([0 if n == "wrist" else 1 + DIGITS.index(n.split("_")[0]) for n in JOINT_NODE_NAMES])
    cols = node_part[np.concatenate([groups.joint[:, None], groups.others], axis=1)]
    out = np.zeros(groups.n_groups, dtype=np.int64)
    for i, row in enumerate(cols):
        digits = set(row.tolist()) - {0}
        out[i] = 0 if not digits else (digits.pop() if len(digits) == 1 else len(PARTS) - 1)
    return out


@lru_cache(maxsize=8)
def _skin_groups(length: float, breadth: float, side: str) -> tuple[Any, _SkinGroups]:
    from graspmatch.export.skinned import skinned_hand
    from graspmatch.hand.model import HandParams

    sk = skinned_hand(HandModel(HandParams(length, breadth, side)))  # type: ignore[arg-type]
    return sk, _SkinGroups(sk, np.arange(len(sk.vertices)))


def _directions(hand: HandModel, T_final: FloatArray, sdf_full: Callable[..., Any]) -> list[FloatArray]:
    R = T_final[:3, :3]
    palm_normal = R[:, 1]  # hand +y is palmar: the hand moves that way, into the object
    # toward the object's surface nearest the palm centre (a quarter hand length from the wrist)
    c_hand = np.array([0.25 * hand.params.length_m, 0.0, 0.0])
    c = R @ c_hand + T_final[:3, 3]
    _d, closest = sdf_full(c[None])
    out = [palm_normal]
    toward = closest[0] - c
    if np.linalg.norm(toward) > 1e-6:
        toward = toward / np.linalg.norm(toward)
        for w in (0.5, 1.0):
            v = (1.0 - w) * palm_normal + w * toward
            if np.linalg.norm(v) > 1e-6:
                out.append(v / np.linalg.norm(v))
    # the palm normal tilted toward the fingers, the wrist, the thumb side and the little finger side
    t = np.deg2rad(TILT_DEG)
    for axis in (R[:, 0], -R[:, 0], R[:, 2], -R[:, 2]):
        out.append(np.cos(t) * palm_normal + np.sin(t) * axis)
    return out


def reach_and_grasp(
    hand: HandModel,
    q_final: FloatArray,
    T_object_hand: FloatArray,
    obj: Any,
    *,
    fps: int = FPS,
    duration_s: float = DURATION_S,
) -> HandAnimation:
    """Plan and check the reach-and-grasp animation of one grasp.

    Args:
        hand: the hand model (size and side).
        q_final: (21,) final joint angles [rad].
        T_object_hand: (4, 4) final wrist pose in the object frame.
        obj: the object (:class:`graspmatch.objects.GraspObject`: its ``signed_distance`` and
            ``mesh.bounds`` are used).
        fps, duration_s: sampling.

    Returns:
        The animation, every key checked against the object at every skin vertex.
    """
    qf = np.asarray(q_final, dtype=float)
    Tf = np.asarray(T_object_hand, dtype=float)
    check = _Checker(hand, obj)

    def spent() -> bool:  # the budget (PLAN_BUDGET_CHECKS), counted from here on
        return check.checked > PLAN_BUDGET_CHECKS

    def closest(P: FloatArray) -> tuple[FloatArray, FloatArray]:
        r = obj.signed_distance(P)
        return r.distance, r.closest

    # Wrist paths, most natural first: each direction (_directions) with the start pushed back
    # until the whole open hand is far enough from the object, the fingers closing after the wrist
    # has arrived; then the first N_CLOSE_MOVING_PATHS directions with the fingers closing as the
    # wrist makes its last move in.
    qo = open_pose(hand)
    paths: list[tuple[FloatArray, float, bool]] = []
    for direction in _directions(hand, Tf, closest):
        paths.append((direction, _clear_approach(check, Tf, direction, qo), False))
    paths += [(d, a, True) for d, a, _ in paths[:N_CLOSE_MOVING_PATHS]]

    def plan(path: tuple[FloatArray, float, bool], motions: dict[str, DigitMotion]) -> Any:
        direction, approach, moving = path
        return keyframes(
            hand,
            qf,
            Tf,
            direction,
            DIGIT_OPTIONS[0].opening,
            approach,
            fps,
            duration_s,
            digits=motions,
            close_moving=moving,
        )

    # Per path: the default motion of every digit; each digit that reaches into the object tries
    # the other DIGIT_OPTIONS in turn (only its own part of the skin is checked: a digit's skin
    # follows the wrist and its own joints), keeping the least penetrating; the palm depends on
    # the path alone.  The combination is then checked in full, exactly.  The first plan within
    # `accept` is taken, else the one that penetrates least.
    final = float(check.penetration_parts(Tf, qf).max())  # the grasp itself: the last key of every plan
    accept = (
        final + 0.25e-3
        if final > MAX_PENETRATION_M
        else min(max(final, 0.5 * MAX_PENETRATION_M) + 0.25e-3, MAX_PENETRATION_M)
    )
    digit_parts = {d: 1 + i for i, d in enumerate(DIGITS)}
    default = {d: DIGIT_OPTIONS[0] for d in DIGITS}
    # The candidates in order: the first N_STRAIGHT_BEFORE_EXTRACTION straight paths, the
    # extraction path (None), the rest.  The search stops at the first plan within `accept`, or
    # once it has spent PLAN_BUDGET_CHECKS (trying the extraction path first if it has not
    # yet), keeping the least penetrating plan.
    n_first = N_STRAIGHT_BEFORE_EXTRACTION if final <= MAX_PENETRATION_M else N_STRAIGHT_BEFORE_EXTRACTION_DEEP
    candidates: list[tuple[FloatArray, float, bool] | None] = [*paths[:n_first], None, *paths[n_first:]]
    # (score, direction, approach, close_moving, motions, keys, per-key penetration, extracted)
    best: tuple[float, FloatArray, float, bool, dict[str, DigitMotion], Any, FloatArray, bool] | None = None
    extracted, tried, exhausted = False, 0, False
    extract_opening = 0.0
    while candidates:
        if spent():
            exhausted = True
            if extracted:
                break
            candidates = [None]
        path = candidates.pop(0)
        tried += 1
        if path is None:
            extracted = True
            T_path, q_path = _extract(check, hand, Tf, qf, max(accept, EXTRACT_ACCEPT_M))
            # the way in to the path's far end (_ways_in): the first that stays within `accept`,
            # else the one that penetrates least
            ways = _ways_in(check, Tf, T_path, q_path)
            way_in = None
            n0 = round(duration_s * fps) - (len(T_path) - 1)  # the key where the reversed path starts
            pen_path = check.penetration(T_path[::-1], q_path[::-1])  # the same for every way in
            for direction in ways:
                approach = _clear_approach(check, T_path[-1], direction, qo)
                keys = extraction_keyframes(hand, T_path, q_path, direction, approach, fps, duration_s)
                pen = np.concatenate([check.penetration(keys[1][:n0], keys[2][:n0]), pen_path])
                if way_in is None or float(pen.max()) < float(way_in[3].max()):
                    way_in = (direction, approach, keys, pen)
                if float(pen.max()) <= max(accept, float(pen_path.max())):  # the way in adds nothing
                    break
            assert way_in is not None
            direction, approach, keys, pen = way_in
            if best is None or float(pen.max()) < best[0]:
                best = (float(pen.max()), direction, approach, False, {}, keys, pen, True)
                # how far the digits opened along the way: of each joint's way to the open hand
                way = qo - qf
                moved = np.abs(way) > 1e-6
                extract_opening = float(np.clip(((q_path[-1] - qf)[moved] / way[moved]).max(initial=0.0), 0.0, 1.0))
        else:
            motions = dict(default)
            keys = plan(path, motions)
            P = check.penetration_parts(keys[1], keys[2])
            score = P.max(axis=0)
            pen = P.max(axis=1)
            if score[0] <= accept:  # else no finger motion can help: the palm follows the wrist
                for option in DIGIT_OPTIONS[1:]:
                    failing = [d for d in DIGITS if score[digit_parts[d]] > accept]
                    if not failing or spent():
                        break
                    trial = {**motions, **{d: option for d in failing}}
                    Pd = check.penetration_parts(*plan(path, trial)[1:], parts=[digit_parts[d] for d in failing])
                    for d in failing:
                        k = digit_parts[d]
                        if Pd[:, k].max() < score[k]:
                            motions[d], score[k] = option, float(Pd[:, k].max())
                if any(m != DIGIT_OPTIONS[0] for m in motions.values()):
                    keys = plan(path, motions)
                    pen = check.penetration(keys[1], keys[2])
            if best is None or float(pen.max()) < best[0]:
                best = (float(pen.max()), path[0], path[1], path[2], motions, keys, pen, False)
        if best[0] <= accept:
            break
    assert best is not None
    _score, direction, approach, moving, motions, (times, T, q), pen, was_extracted = best
    return HandAnimation(
        times=times,
        T_object_hand=T,
        q=q,
        max_penetration_m=float(pen.max()),
        penetration_per_frame_m=pen,
        start_clearance_m=check.start_clearance(T[0], q[0]),
        approach_direction=direction,
        approach_m=approach,
        opening=extract_opening if was_extracted else max(m.opening for m in motions.values()),
        exact=check.grid.exact,
        digit_motions=tuple((d, motions[d]) for d in DIGITS if d in motions),
        close_moving=moving,
        extracted=was_extracted,
        paths_tried=tried,
        budget_exhausted=exhausted,
    )


def _extract(
    check: _Checker, hand: HandModel, T_final: FloatArray, q_final: FloatArray, accept: float
) -> tuple[FloatArray, FloatArray]:
    """The extraction path: (EXTRACT_KEYS + 1, 4, 4) wrist poses and (EXTRACT_KEYS + 1, 21) joint
    angles from the grasp (the first) backing out of it, every pose within ``accept``.

    Each step moves the wrist :data:`EXTRACT_STEP_M` along the first of: the object's retreat
    direction at the current pose (:meth:`_Checker.retreat_direction`) plus the last step's
    direction (momentum: between two surfaces the retreat direction alone zig-zags), the retreat
    direction alone, the back of the hand, the last step's direction (once the skin is clear of
    the grid's band: the last step's direction, the back of the hand), no move.  With it each digit
    opens toward the open hand by the whole, half or none of its step (1 / steps left of its
    remaining way), the most that keeps that digit within ``accept`` (a digit's skin follows the
    wrist and its own joints only); the move is taken when the whole skin stays within
    ``accept``.  When no move and no opening does, the path rests there for its remaining keys.
    Played in reverse it brings the hand onto the grasp along the way the grasp lets it out."""
    qo = open_pose(hand)
    R_final = T_final[:3, :3]
    back_of_hand = -T_final[:3, 1]
    T, q = np.array(T_final, dtype=float), np.array(q_final, dtype=float)
    Ts, qs = [T], [q]
    last = back_of_hand
    openings = (1.0, 0.5, 0.0)
    digit_parts = [(1 + i, list(DIGIT_JOINTS[d])) for i, d in enumerate(DIGITS)]
    for k in range(EXTRACT_KEYS):
        d = check.retreat_direction(T, q)
        cands = [last, back_of_hand] if d is None else [d + last, d, back_of_hand, last]
        cands = [c / np.linalg.norm(c) for c in cands if np.linalg.norm(c) > 1e-9]
        ref = last if d is None else d  # then sideways and along: the neighbours not against it
        sideways = sorted((R_final @ v for v in _NEIGHBOURS), key=lambda v: -float(v @ ref))
        cands += [v for v in sideways if float(v @ ref) > -0.2] + [np.zeros(3)]
        dq = (qo - q) / (EXTRACT_KEYS - k)
        qb = np.stack([q + o * dq for o in openings])
        step = None
        for c in cands:  # the first candidate usually does: the others are checked only if not
            Tb = np.repeat(T[None], len(openings), axis=0)
            Tb[:, :3, 3] += EXTRACT_STEP_M * c
            P = check.penetration_parts(Tb, qb, parts=range(1 + len(DIGITS)))
            if P[0, 0] > accept:  # the palm follows the wrist alone
                continue
            qn = q.copy()
            for part, jj in digit_parts:
                ok = np.flatnonzero(P[:, part] <= accept)
                if len(ok) == 0:
                    break
                qn[jj] = q[jj] + openings[ok[0]] * dq[jj]
            else:
                if check.penetration_parts(Tb[0], qn).max() <= accept:
                    step = (Tb[0], qn, c)
                    break
        if step is None or (np.array_equal(step[0], T) and np.array_equal(step[1], q)):
            # stuck: no move and no opening keeps the skin within `accept`; the path rests here
            Ts += [T] * (EXTRACT_KEYS - k)
            qs += [q] * (EXTRACT_KEYS - k)
            break
        T, q = step[0], step[1]
        if np.linalg.norm(step[2]) > 0:
            last = step[2]
        Ts.append(T)
        qs.append(q)
    return np.stack(Ts), np.stack(qs)


#: Unit directions toward the 26 neighbours of a cube's centre (faces, edges, corners): the
#: further moves the extraction path tries, in the hand frame, when none of its first ones does
#: (ours: a hand round an ear or a handle leaves it sideways or along it, not along the gradient).
_NEIGHBOURS = tuple(
    np.array(c, dtype=float) / np.linalg.norm(c) for c in itertools.product((-1, 0, 1), repeat=3) if any(c)
)


def _ways_in(check: _Checker, T_final: FloatArray, T_path: FloatArray, q_path: FloatArray) -> list[FloatArray]:
    """Directions to move in along to the extraction path's far end, in order: against the
    whole path's displacement, against its last step (where the hand left the object), against
    the object's retreat direction there, from the back of the hand, then :data:`_NEIGHBOURS`
    (hand frame), nearest the first first (the far end is clear of the object, but the straight
    way to it may pass an edge: a lid's rim)."""
    R = T_final[:3, :3]
    out = T_path[-1, :3, 3] - T_final[:3, 3]
    ways = [out, T_path[-1, :3, 3] - T_path[-2, :3, 3]]
    r = check.retreat_direction(T_path[-1], q_path[-1])
    ways += ([] if r is None else [r]) + [-R[:, 1]]
    ways = [-w / np.linalg.norm(w) for w in ways if np.linalg.norm(w) > 1e-9]
    ref = ways[0] if ways else R[:, 1]
    return ways + sorted((R @ v for v in _NEIGHBOURS), key=lambda v: -float(v @ ref))


def extraction_keyframes(
    hand: HandModel,
    T_path: FloatArray,
    q_path: FloatArray,
    direction: FloatArray,
    approach_m: float,
    fps: int = FPS,
    duration_s: float = DURATION_S,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Key times, wrist poses and joint angles of a clip that ends on an extraction path
    (:func:`_extract`, from the grasp out) played in reverse: the open hand starts ``approach_m``
    back along ``direction`` from the path's far end, moves in along it while the fingers shape
    toward the path's far end, then follows the path key by key onto the grasp."""
    n = round(duration_s * fps) + 1
    times = np.arange(n) / fps
    m = len(T_path) - 1
    n0 = n - 1 - m  # the key where the reversed path starts
    u = np.arange(n0 + 1) / n0
    T0, q0 = T_path[-1], q_path[-1]
    T = np.repeat(T0[None], n, axis=0)
    T[: n0 + 1, :3, 3] -= (approach_m * (1.0 - _ease(u)))[:, None] * direction[None]
    qo = open_pose(hand)
    s = _ease((u - T_SHAPE_START) / (1.0 - T_SHAPE_START))
    q = np.repeat(q0[None], n, axis=0)
    q[: n0 + 1] = qo[None] + s[:, None] * (q0 - qo)[None]
    T[n0:] = T_path[::-1]
    q[n0:] = q_path[::-1]
    return times, T, q


def _clear_approach(check: Any, T_end: FloatArray, direction: FloatArray, q_open: FloatArray) -> float:
    """How far back [m] along ``direction`` from wrist pose ``T_end`` the clip starts: APPROACH_M,
    pushed back until the open hand ``q_open`` is MIN_START_CLEARANCE_M clear (at most MAX_APPROACH_M)."""
    approach = APPROACH_M
    clear0 = check.start_clearance(_moved_back(T_end, direction, approach), q_open)
    while clear0 < MIN_START_CLEARANCE_M and approach < MAX_APPROACH_M:
        approach = min(approach + (MIN_START_CLEARANCE_M - clear0) + 0.002, MAX_APPROACH_M)
        clear0 = check.start_clearance(_moved_back(T_end, direction, approach), q_open)
    return approach


def _moved_back(T_final: FloatArray, direction: FloatArray, back: float) -> FloatArray:
    T = np.array(T_final, dtype=float)
    T[:3, 3] -= back * direction
    return T
