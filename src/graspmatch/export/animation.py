"""The ``reach_and_grasp`` animation of a grasp: reach in with an open hand, pre-shape, close.

Timeline (``DURATION_S`` = 1.2 s sampled at ``FPS`` = 30, 37 keys, linear interpolation):

* 0 - 0.55 of the time: the wrist moves in along the approach direction, from
  :data:`APPROACH_M` (15 cm) back to :data:`PREGRASP_M` (2 cm) back, keeping the final
  orientation; the fingers go from an open, relaxed hand (:data:`OPEN_POSE_DEG`) to the
  *pre-shape* between 0.2 and 0.55.  The pre-shape keeps the final grasp's ab/adduction and
  thumb opposition (the thumb's CMC angles) and opens every other flexion by a fraction
  ``opening`` of the way back to the open hand.
* 0.55 - 0.75: the pre-shaped hand moves the last 2 cm into its final place.
* 0.75 - 1.0: the fingers close to the final joint angles.  All digits start together and turn
  at the same angular speed, so each stops on reaching its final angles, where its contacts are;
  the digit with the longest way to go stops last, at the last frame.

The approach direction is the palm normal (out of the palm, toward the object): the hand comes
from the back of the hand.  When that path meets the object, other directions are tried (away
from the object's surface at the palm; blends of the two), and for each the smallest opening
that keeps the hand out of the object.  Penetration is measured at every frame with the
object's signed distance at every vertex of the skinned hand (:mod:`graspmatch.export.skinned`);
the start is moved farther back (up to :data:`MAX_APPROACH_M`) while any of the hand is closer
than :data:`MIN_START_CLEARANCE_M` to the object.

The final frame is exactly the grasp (``T_object_hand``, ``q``), so a viewer that does not play
the animation shows the grasp.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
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

#: Phase boundaries as fractions of the duration (ours).
T_SHAPE_START, T_PREGRASP, T_CLOSE = 0.2, 0.55, 0.75
#: Pre-shape openings tried, smallest first (fraction of the way from final back to open).
OPENINGS = (0.4, 1.0)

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

#: Joints that open for the pre-shape: the flexions, but for the thumb's base (its CMC turns the
#: thenar eminence, which lies against the object in power grasps); the rest keep their final
#: values.
FLEX_JOINTS = tuple(i for i, n in enumerate(JOINT_NAMES) if n.endswith("_flex") and not n.startswith("thumb_cmc"))
DIGIT_JOINTS: dict[str, tuple[int, ...]] = {
    d: tuple(i for i, n in enumerate(JOINT_NAMES) if n.startswith(d)) for d in DIGITS
}


@dataclass(frozen=True)
class HandAnimation:
    """A sampled hand animation in the object frame.

    Attributes:
        times: (n,) key times [s], 0 .. duration.
        T_object_hand: (n, 4, 4) wrist pose per key.
        q: (n, 21) joint angles per key [rad].
        max_penetration_m: deepest penetration of the skinned hand into the object over all keys.
        penetration_per_frame_m: (n,) the same per key.
        start_clearance_m: smallest distance of the skinned hand to the object at the first key.
        approach_direction: (3,) unit direction the hand moves in (object frame).
        approach_m: how far back the start is along it [m].
        opening: the pre-shape's opening (0 = final flexion, 1 = open hand).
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

    name: str = "reach_and_grasp"

    def summary(self) -> dict[str, Any]:
        """The plain dict stored per grasp in grasps.json (``animation``)."""
        return {
            "name": self.name,
            "fps": FPS,
            "duration_s": float(self.times[-1]),
            "frames": len(self.times),
            "max_penetration_m": float(self.max_penetration_m),
            "start_clearance_m": float(self.start_clearance_m),
            "approach_m": float(self.approach_m),
            "approach_direction_object": [float(x) for x in self.approach_direction],
            "preshape_opening": float(self.opening),
        }


def open_pose(hand: HandModel) -> FloatArray:
    """(21,) the open, relaxed hand [rad], within the joint limits."""
    q = np.zeros(len(JOINT_NAMES))
    for n, v in OPEN_POSE_DEG.items():
        q[JOINT_INDEX[n]] = np.deg2rad(v)
    return hand.clip(q)


def _ease(x: FloatArray) -> FloatArray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def preshape(hand: HandModel, q_final: FloatArray, opening: float) -> FloatArray:
    """Final ab/adductions, flexions opened by ``opening`` of the way to the open hand."""
    q = np.array(q_final, dtype=float)
    qo = open_pose(hand)
    idx = np.array(FLEX_JOINTS)
    q[idx] = q_final[idx] + opening * (qo[idx] - q_final[idx])
    return q


def keyframes(
    hand: HandModel,
    q_final: FloatArray,
    T_final: FloatArray,
    direction: FloatArray,
    opening: float,
    approach_m: float = APPROACH_M,
    fps: int = FPS,
    duration_s: float = DURATION_S,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Key times (n,), wrist poses (n, 4, 4) and joint angles (n, 21) of one plan."""
    n = round(duration_s * fps) + 1
    times = np.arange(n) / fps
    u = times / times[-1]
    qf = np.asarray(q_final, dtype=float)
    qo, qp = open_pose(hand), preshape(hand, qf, opening)
    # distance back along the approach direction
    back = np.where(
        u < T_PREGRASP,
        approach_m + (PREGRASP_M - approach_m) * _ease(u / T_PREGRASP),
        PREGRASP_M * (1.0 - _ease((u - T_PREGRASP) / (T_CLOSE - T_PREGRASP))),
    )
    back[-1] = 0.0
    T = np.repeat(np.asarray(T_final, dtype=float)[None], n, axis=0)
    T[:, :3, 3] -= back[:, None] * direction[None, :]
    # fingers: open -> pre-shape, then close digit by digit at a common angular speed
    s_shape = _ease((u - T_SHAPE_START) / (T_PREGRASP - T_SHAPE_START))
    q = qo[None] + s_shape[:, None] * (qp - qo)[None]
    travel = {d: float(np.abs(qf[list(j)] - qp[list(j)]).max()) for d, j in DIGIT_JOINTS.items()}
    longest = max(max(travel.values()), 1e-9)
    for d, j in DIGIT_JOINTS.items():
        jj = list(j)
        finish = T_CLOSE + (1.0 - T_CLOSE) * travel[d] / longest  # this digit stops here
        span = max(finish - T_CLOSE, 1e-9)
        s = np.clip((u - T_CLOSE) / span, 0.0, 1.0)
        closing = u >= T_CLOSE
        q[np.ix_(closing, jj)] = qp[jj][None] + s[closing][:, None] * (qf[jj] - qp[jj])[None]
    q[-1] = qf
    return times, T, q


class _Probe:
    """Fast penetration and clearance of the posed skin against an object.

    The skin's vertices are grouped around :data:`N_PROBE_CENTRES` centres; since the signed
    distance is 1-Lipschitz, a group whose centre lies farther from the object (or from its
    bounding box) than the group's radius cannot touch it, and only the groups that might are
    queried vertex by vertex.
    """

    def __init__(self, hand: HandModel, obj: Any, stride: int = 1) -> None:
        from graspmatch.export.skinned import skinned_hand

        self.hand = hand
        self.skin = skinned_hand(hand)
        self.obj = obj
        self.lo, self.hi = np.asarray(obj.mesh.bounds[0]), np.asarray(obj.mesh.bounds[1])
        self.subset = np.arange(0, len(self.skin.vertices), stride)
        V = self.skin.vertices[self.subset]
        rng = np.random.default_rng(0)
        centres = rng.choice(len(V), size=min(N_PROBE_CENTRES, len(V)), replace=False)
        # nearest centre of each vertex (bind pose)
        d2 = ((V[:, None, :] - V[centres][None, :, :]) ** 2).sum(-1)
        self.group = np.argmin(d2, axis=1)
        self.order = np.argsort(self.group, kind="stable")
        self.starts = np.searchsorted(self.group[self.order], np.arange(len(centres)))
        self.centres = self.subset[centres]
        self.centre_local = centres
        # group radius at the bind pose, with room for the skin's stretch in any pose (ours)
        dist = np.linalg.norm(V - V[self.centre_local][self.group], axis=1)
        self.radius = 1.5 * np.maximum.reduceat(dist[self.order], self.starts) + 3e-3
        # a k-d tree of the object's face centres bounds the distance from below cheaply
        from scipy.spatial import cKDTree

        tri = np.asarray(obj.mesh.triangles, dtype=float)
        self.face_centre = tri.mean(axis=1)
        self.face_normal = np.asarray(obj.mesh.face_normals, dtype=float)
        self.face_radius = float(np.linalg.norm(tri - self.face_centre[:, None, :], axis=2).max())
        self.tree = cKDTree(self.face_centre)

    def _sdf(self, P: FloatArray) -> FloatArray:
        """Signed distance of P (n, 3): exact wherever it may be below PROBE_MARGIN_M, else a
        lower bound (the distance to the nearest face centre less the largest face radius, on the
        outer side of that face)."""
        if len(P) == 0:
            return np.zeros(0)
        dc, i = self.tree.query(P)
        lower = dc - self.face_radius
        outside = np.einsum("ij,ij->i", P - self.face_centre[i], self.face_normal[i]) > 0.0
        exact = ~(outside & (lower > PROBE_MARGIN_M))
        out = lower
        if exact.any():
            out[exact] = self.obj.signed_distance(P[exact]).distance
        return out

    def frames(self, T: FloatArray, q: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Deepest penetration (n,) [m] and a lower bound of the clearance (n,) [m] per key."""
        pens, clears = [], []
        for Ti, qi in zip(T, q, strict=True):
            C = self.skin.posed(self.hand, qi, Ti, vertices=self.centres)[0]
            box = np.linalg.norm(np.maximum(np.maximum(self.lo - C, C - self.hi), 0.0), axis=1)
            lower = box - self.radius
            near = np.nonzero(lower < PROBE_MARGIN_M)[0]
            dc = self._sdf(C[near])
            lower[near] = np.maximum(lower[near], dc - self.radius[near])
            full = near[dc - self.radius[near] < PROBE_MARGIN_M]
            pen = 0.0
            if len(full):
                members = self.subset[np.isin(self.group, full)]
                d = self._sdf(self.skin.posed(self.hand, qi, Ti, vertices=members)[0])
                pen = max(0.0, float(-d.min()))
                lower[full] = np.inf
                clear = min(float(d.min()), float(lower.min()))
            else:
                clear = float(lower.min())
            pens.append(pen)
            clears.append(clear)
        return np.array(pens), np.array(clears)


#: Skin vertex groups of the penetration probe, and the margin below which a group is checked
#: vertex by vertex [m] (ours).
N_PROBE_CENTRES = 160
#: Planning looks at every PLAN_STRIDE-th skin vertex; the chosen plan is checked at all of them.
PLAN_STRIDE = 8
PROBE_MARGIN_M = 1e-3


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
    probe = _Probe(hand, obj, stride=PLAN_STRIDE)

    def closest(P: FloatArray) -> tuple[FloatArray, FloatArray]:
        r = obj.signed_distance(P)
        return r.distance, r.closest

    # the grasp itself may touch a little deeper than zero: the plan must not add to that
    final_pen = float(probe.frames(Tf[None], qf[None])[0][0])
    accept = max(final_pen, 0.5 * MAX_PENETRATION_M) + 0.25e-3
    best: tuple[float, FloatArray, float, Any] | None = None
    for direction in _directions(hand, Tf, closest):
        for opening in OPENINGS:
            plan = keyframes(hand, qf, Tf, direction, opening, APPROACH_M, fps, duration_s)
            pen, clear = probe.frames(plan[1], plan[2])
            score = float(pen.max())
            if best is None or score < best[0] - 1e-4:
                best = (score, direction, opening, (plan, pen, clear))
            if score <= accept:
                break
        assert best is not None
        if best[0] <= accept:
            break
    assert best is not None
    _score, direction, opening, (plan, pen, clear) = best
    approach = APPROACH_M
    while clear[0] < MIN_START_CLEARANCE_M and approach < MAX_APPROACH_M:
        approach = min(approach + (MIN_START_CLEARANCE_M - clear[0]) + 0.005, MAX_APPROACH_M)
        plan = keyframes(hand, qf, Tf, direction, opening, approach, fps, duration_s)
        pen, clear = probe.frames(plan[1], plan[2])
    # the chosen plan, checked at every vertex of the skin
    times, T, q = plan
    pen, clear = _Probe(hand, obj).frames(T, q)
    return HandAnimation(
        times=times,
        T_object_hand=T,
        q=q,
        max_penetration_m=float(pen.max()),
        penetration_per_frame_m=pen,
        start_clearance_m=float(clear[0]),
        approach_direction=direction,
        approach_m=approach,
        opening=opening,
    )
