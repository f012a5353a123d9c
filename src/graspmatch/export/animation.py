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
from the object's surface at the palm; blends of the two), and for each the pre-shape openings
of :data:`OPENINGS` in turn, until the hand stays out of the object.  For each direction the
start is moved farther back (up to :data:`MAX_APPROACH_M`) while any of the hand is closer than
:data:`MIN_START_CLEARANCE_M` to the object (a lower bound of the distance: the object's k-DOP).

Penetration is the object's signed distance at every vertex of the skinned hand
(:mod:`graspmatch.export.skinned`), at every key, *exact*: the skin's vertices are grouped, each
group with a sphere that holds it in the key's pose (:class:`_SkinGroups`); a narrow-band
distance grid of the object (:mod:`graspmatch.export.distance_grid`, built once per object) clears
the spheres that cannot reach the object and bounds the rest vertex by vertex from below; the
object is queried exactly only where a bound could undercut the deepest point found (branch and
bound).  Planning costs about a tenth of a second per grasp (README).  The final grasp pose may
itself penetrate (synthesis checks fewer points than the skin has): the summary reports it per
grasp (``final_penetration_m``) and says so in ``note`` when a key goes deeper than
:data:`MAX_PENETRATION_M`.

The final frame is exactly the grasp (``T_object_hand``, ``q``), so a viewer that does not play
the animation shows the grasp.
"""

from __future__ import annotations

from collections.abc import Callable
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

#: Phase boundaries as fractions of the duration (ours).
T_SHAPE_START, T_PREGRASP, T_CLOSE = 0.2, 0.55, 0.75
#: Pre-shape openings tried in this order (fraction of the way from final back to open): the
#: default, one nearer the grasp's shape (fingers that wrap the object clear it better), open.
OPENINGS = (0.4, 0.15, 1.0)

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
        max_penetration_m: deepest penetration of the skinned hand into the object over all keys
            (exact over every vertex of the skin).
        penetration_per_frame_m: (n,) the same per key; the last is the grasp's own.
        start_clearance_m: a lower bound of the distance of the skinned hand to the object at the
            first key.
        approach_direction: (3,) unit direction the hand moves in (object frame).
        approach_m: how far back the start is along it [m].
        opening: the pre-shape's opening (0 = final flexion, 1 = open hand).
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

    @property
    def final_penetration_m(self) -> float:
        """Penetration of the grasp itself (the last key) [m]."""
        return float(self.penetration_per_frame_m[-1])

    def summary(self) -> dict[str, Any]:
        """The plain dict stored per grasp in grasps.json (``animation``).

        ``within_bound`` says whether every key stays within :data:`MAX_PENETRATION_M`; when it
        does not, ``note`` says where the excess is: the final grasp pose itself (from synthesis,
        which the animation must end on) or the motion.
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
        }
        if self.final_penetration_m > MAX_PENETRATION_M:
            out["note"] = (
                f"the final grasp pose itself penetrates the object by {1000 * self.final_penetration_m:.2f} mm "
                f"(> {1000 * MAX_PENETRATION_M:.0f} mm, measured at the skin)"
            )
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

    def spheres(self, S: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Centres (frames, groups, 3) and radii (frames, groups) for skinning matrices
        (frames, 22, 4, 4)."""
        f, nj = S.shape[:2]
        # every joint's skinning matrix applied to every group's centre: one matrix product
        ch = np.append(self.centre, np.ones((self.n_groups, 1)), axis=1)
        Y = (np.ascontiguousarray(S[:, :, :3, :]).reshape(-1, 4) @ ch.T).reshape(f, nj, 3, self.n_groups)
        Y = Y.transpose(0, 3, 1, 2)  # (f, g, joint, 3)
        g = np.arange(self.n_groups)
        C = Y[:, g, self.joint]  # (f, g, 3)
        moved = np.linalg.norm(Y[:, g[:, None], self.others] - C[:, :, None], axis=-1)  # (f, g, m)
        # ||R_k - R_j||_F^2 = 6 - 2 tr(R_k^T R_j) for rotations
        R = S[:, :, :3, :3]
        tr = np.einsum("fkab,fjab->fkj", R, R)
        turn = np.sqrt(np.maximum(6.0 - 2.0 * tr[:, self.others, self.joint[:, None]], 0.0))  # (f, g, m)
        rho = self.radius + (moved + turn * self.radius[None, :, None]).max(axis=-1)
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

    def _S(self, T: FloatArray, q: FloatArray) -> FloatArray:
        from graspmatch.export.skinned import joint_transforms_batch

        return np.asarray(T).reshape(-1, 4, 4)[:, None] @ joint_transforms_batch(self.hand, q) @ self._inv_bind[None]

    def _near(self, S: FloatArray) -> tuple[np.ndarray, np.ndarray]:
        """(frame, group) pairs whose sphere may reach into the object."""
        groups = self.full
        C, rho = groups.spheres(S)
        Cf, r = C.reshape(-1, 3), rho.ravel()
        lb = self.grid.lower_bound(Cf)
        near = np.flatnonzero(lb < r)
        # the k-DOP bound, tighter away from the object, for the spheres the grid does not clear
        lb_far = self.grid.far_lower_bound(Cf[near], coarse=True)
        near = near[np.maximum(lb[near], lb_far) < r[near]]
        return np.divmod(near, rho.shape[1])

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
        groups = self.full
        S = self._S(T, q)
        f, g = self._near(S)
        if len(g) == 0:
            return np.zeros(len(S))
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
        m = self.grid.exact_minimum(P_u[idx], L_u[idx], np.repeat(f, blen), len(S), ids=idx)
        return np.maximum(-m, 0.0)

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

    def closest(P: FloatArray) -> tuple[FloatArray, FloatArray]:
        r = obj.signed_distance(P)
        return r.distance, r.closest

    # directions, most natural first, each with the start pushed back until the whole open hand
    # is far enough from the object; the openings in turn.  The first plan whose keys stay
    # within `accept` is taken, else the one that penetrates least.  A plan is first tried at the
    # key where the last plan penetrated most: when that key alone exceeds `accept` the plan is
    # set aside with that lower bound of its score, and checked in full only if no plan passes.
    qo = open_pose(hand)
    accept: float | None = None
    probe: int | None = None
    tried: list[tuple[float, FloatArray, float, float, tuple[FloatArray, FloatArray, FloatArray], Any]] = []
    chosen = None
    for direction in _directions(hand, Tf, closest):
        approach = APPROACH_M
        clear0 = check.start_clearance(_moved_back(Tf, direction, approach), qo)
        while clear0 < MIN_START_CLEARANCE_M and approach < MAX_APPROACH_M:
            approach = min(approach + (MIN_START_CLEARANCE_M - clear0) + 0.002, MAX_APPROACH_M)
            clear0 = check.start_clearance(_moved_back(Tf, direction, approach), qo)
        for opening in OPENINGS:
            plan = keyframes(hand, qf, Tf, direction, opening, approach, fps, duration_s)
            if accept is not None and probe is not None:
                at = float(check.penetration(plan[1][probe : probe + 1], plan[2][probe : probe + 1])[0])
                if at > accept:
                    tried.append((at, direction, opening, approach, plan, None))
                    continue
            pen = check.penetration(plan[1], plan[2])
            if accept is None:
                # the grasp itself (the last key) may touch a little deeper than zero: the motion
                # must not add much to that
                accept = max(float(pen[-1]), 0.5 * MAX_PENETRATION_M) + 0.25e-3
            probe = int(np.argmax(pen))
            if float(pen.max()) <= accept:
                chosen = (float(pen.max()), direction, opening, approach, plan, pen)
                break
            tried.append((float(pen.max()), direction, opening, approach, plan, pen))
        if chosen is not None:
            break
    if chosen is None:
        # the least penetrating plan: full checks in increasing order of the (lower-bound) scores
        tried.sort(key=lambda c: c[0])
        for c in tried:
            if chosen is not None and chosen[0] <= c[0]:
                break
            if c[5] is None:
                pen = check.penetration(c[4][1], c[4][2])
                c = (float(pen.max()), *c[1:5], pen)
            if chosen is None or c[0] < chosen[0]:
                chosen = c
    assert chosen is not None
    _score, direction, opening, approach, (times, T, q), pen = chosen
    return HandAnimation(
        times=times,
        T_object_hand=T,
        q=q,
        max_penetration_m=float(pen.max()),
        penetration_per_frame_m=pen,
        start_clearance_m=check.start_clearance(T[0], q[0]),
        approach_direction=direction,
        approach_m=approach,
        opening=opening,
        exact=check.grid.exact,
    )


def _moved_back(T_final: FloatArray, direction: FloatArray, back: float) -> FloatArray:
    T = np.array(T_final, dtype=float)
    T[:3, 3] -= back * direction
    return T
