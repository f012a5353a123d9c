"""A few distinct ranked grasps (ours, issue 9; fast mode only, paper mode unchanged).

A user asks synthesis for a few grasps to choose from.  Two things, each a field of
:class:`~graspmatch.params.Params`, make the first few ranked grasps useful alternatives:

1. **Further down the E^w ranking until a few grasps are ranked** (``Params.min_ranked``, fast
   mode 6; ``Params.min_ranked_poses``, fast mode 10).  The paper aligns a fixed number of
   candidate poses (Table II: the best 5 by E^w).  With a database of a few hundred poses (a
   retargeted human database: 291) five poses are a much smaller share of it than five of the
   built-in 17, and they often leave only one or two sound grasps.  When, after the first poses
   and the coverage fallback (:mod:`graspmatch.fallback`), fewer than ``min_ranked`` *distinct*
   sound grasps (:func:`graspmatch.fallback.is_sound`, :func:`same_placement`) exist, synthesis
   goes on down the E^w ranking, with the paper's tolerances, through at most ``min_ranked_poses``
   more poses not aligned yet, and stops as soon as there are enough.  The poses go in fixed
   batches of :data:`BATCH` (each pose's work depends only on the query and the pose), so the
   result is the same for any number of jobs.  Candidates and grasps found this way carry
   ``fallback: {"step": "more-ranked", "rank": r}``.
2. **Distinct placements first** (``Params.distinct_ranked``, fast mode True).  Different
   clusters of one pose are often refined onto nearly the same placement, so the top 3 can show
   one grasp three times.  The ranking keeps its order (sound first, then by Q) but moves a grasp
   whose placement repeats a better-ranked one's (:func:`same_placement`: wrist within
   :data:`SAME_WRIST_M` and hand orientation within :data:`SAME_ROTATION_RAD`) behind the
   distinct grasps of its group.  No grasp is dropped.
3. **The record's approach kept** (``Params.keep_record_approach``, off in both modes: on 12
   objects it changed which objects reach the human reference by +1, on the whole
   leave-one-object-out run by none: see the README).  Triangle
   matching is blind to gravity: it may turn a grasp the person made from the side into one with
   the hand under the object, palm up.  The gravity task's Q rewards exactly that (the palm
   carries the weight).  Measured on 12 YCB objects, leave-one-object-out with the human
   database (12 candidate poses, before this rule): the rank correlation of Q with the palm's
   elevation was positive on all 9 objects with at least 5 sound grasps (median +0.45); 56 % of
   the top-3 grasps had the palm facing up (more than 30 deg), against 34 % of all ranked grasps
   and 18 % of the people's own grasps of those objects; and such grasps matched the people's
   contact maps less (rank correlation of the score with the palm's elevation: median -0.30,
   negative on 6 of 9).  A grasp is *turned under* (:func:`turned_under`) when its palm normal (the
   hand frame's +y) rises more than :data:`UNDER_ELEVATION_RAD` above the object's horizontal
   and more than :data:`UNDER_MARGIN_RAD` above its record's palm (on the record's object, each
   object's own up axis); the ranking moves turned-under grasps behind the others of their group
   (sound or not), Q order kept.  A record whose person grasped from below keeps such grasps in
   place; none is dropped.
4. **The record's turn against gravity kept** (``Params.rank_record_up``, fast mode True).  The
   gravity task's Q rewards a palm under the object (3. above), and Q is rugged: it changes by
   several times between neighbouring placements, so ranking by it picks among sound grasps
   almost at random as far as a person is concerned.  The person who made a record chose how to
   turn the hand with respect to gravity (a ball from the side, thumb up; a can from above).  The
   ranking puts first the sound grasps that hold the task (Q >= 1: the hand resists the task's
   wrenches at the object's mass), then the other sound grasps, then the rest, and orders each
   group by :func:`record_up_angle`: the angle between the object's up direction seen from the
   hand and the same for the record on its own object (0 when the transfer kept the hand's turn
   against gravity; the turn about the vertical is free, since objects have no common front).
   Measured on the leave-one-object-out run against the people's own grasps (README): with the
   human database the top 3 reach the people's reference on more objects than by Q.  The angles
   go in tiers of ``Params.record_up_tolerance_rad`` (fast mode 10 deg; :func:`angle_tiers`), by
   Q within a tier: a few degrees more or less of turn is no other way of holding the object, and
   ordering such grasps by those degrees let a 1e-7 m vertex jitter swap the first grasp between
   poses whose angles differ by 1-5 deg (the YCB soup can), whatever their Q.
5. **Only grasps that can be shown** (``Params.rank_unsound``, fast mode False, and
   ``Params.ranked_max_penetration_m``, fast mode 2 mm; :func:`split_ranked`).  Ranking every
   grasp with Q > 0 put, behind the sound ones, grasps with the hand 9-16 mm inside the object
   (binoculars, duck, bowl) and sound ones 2-3 mm inside (a mug's thumb base): no
   reach-and-grasp clip can end in such a pose within the animation's 2 mm
   (:data:`graspmatch.export.animation.MAX_PENETRATION_M`).  While sound grasps no deeper than
   the bound exist, only those are ranked; else, while sound ones exist, only those; else every
   grasp with Q > 0 stays ranked (the best effort, as before).  Those left out are listed in the
   result's ``unranked`` (grasps.json), best Q first: nothing is lost.  The search for more
   grasps (1. above) counts sound grasps as before.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any

import numpy as np

from graspmatch.params import Params
from graspmatch.transforms import rotation_angle_between

#: Two grasps have the same placement when their wrists lie within this distance [m] ...
SAME_WRIST_M = 0.02
#: ... and their hand frames are turned by at most this angle [rad] (30 deg).
SAME_ROTATION_RAD = np.pi / 6
#: A grasp is turned under when its palm rises more than this above the horizontal [rad] (30 deg) ...
UNDER_ELEVATION_RAD = np.pi / 6
#: ... and more than this above its record's palm [rad] (30 deg).
UNDER_MARGIN_RAD = np.pi / 6
#: The poses past the plan are aligned in batches of this many (fixed, so that the poses tried do
#: not depend on the number of jobs).
BATCH = 2


def same_placement(a: Any, b: Any) -> bool:
    """Whether two grasps (:class:`graspmatch.grasp.Grasp`) place the hand in nearly the same
    way (module docstring)."""
    Ta, Tb = np.asarray(a.T_object_hand, dtype=float), np.asarray(b.T_object_hand, dtype=float)
    if np.linalg.norm(Ta[:3, 3] - Tb[:3, 3]) > SAME_WRIST_M:
        return False
    return float(rotation_angle_between(Ta[:3, :3], Tb[:3, :3])) <= SAME_ROTATION_RAD


def distinct(grasps: list[Any]) -> list[Any]:
    """The grasps whose placement repeats no earlier one's, in order (greedy)."""
    kept: list[Any] = []
    for g in grasps:
        if not any(same_placement(g, k) for k in kept):
            kept.append(g)
    return kept


def distinct_first(ranked: list[Any], group: Any = None) -> list[Any]:
    """``ranked`` with, within each run of equal ``group(g)`` (None: one group), the grasps whose
    placement repeats an earlier one's of the group moved behind the others (orders kept)."""
    out: list[Any] = []
    i = 0
    while i < len(ranked):
        j = i
        key = group(ranked[i]) if group is not None else None
        while j < len(ranked) and (group(ranked[j]) if group is not None else None) == key:
            j += 1
        run = ranked[i:j]
        first = distinct(run)
        ids = {id(g) for g in first}
        out.extend(first + [g for g in run if id(g) not in ids])
        i = j
    return out


def n_distinct_sound(grasps: list[Any], contact_names: list[str]) -> int:
    """How many sound grasps (:func:`graspmatch.fallback.is_sound`) with distinct placements."""
    from graspmatch.fallback import is_sound

    return len(distinct([g for g in grasps if is_sound(g, contact_names)]))


def split_ranked(
    ranked: list[Any],
    sound: Callable[[Any], bool],
    max_penetration_m: float | None,
    *,
    sound_only: bool = True,
) -> tuple[list[Any], list[Any]]:
    """The ranked grasps that stay ranked, in their order, and those left out, best Q first
    (module docstring, 5): the first rule that some grasp meets of (sound and no deeper than
    ``max_penetration_m`` [m], when given), (sound, when ``sound_only``), decides; when none
    does, every grasp stays ranked."""
    rules: list[Callable[[Any], bool]] = []
    if max_penetration_m is not None:
        rules.append(lambda g: sound(g) and float(g.max_penetration_m or 0.0) <= max_penetration_m)
    if sound_only:
        rules.append(sound)
    for rule in rules:
        keep = [bool(rule(g)) for g in ranked]
        if any(keep):
            out = [g for g, k in zip(ranked, keep, strict=True) if not k]
            out.sort(key=lambda g: -(float(g.quality.Q) if g.quality is not None else 0.0))
            return [g for g, k in zip(ranked, keep, strict=True) if k], out
    return list(ranked), []


def more_ranked(
    scores: list[Any],
    db: Any,
    params: Params,
    candidates: list[dict[str, Any]],
    grasps: list[Any],
    contact_names: list[str],
) -> Iterator[list[Any]]:
    """Batches of :class:`graspmatch.fallback.Attempt` further down the E^w ranking (module
    docstring, 1), while fewer than ``params.min_ranked`` distinct sound grasps exist; looks at
    ``grasps`` (filled by the caller between batches) to decide whether to go on."""
    from graspmatch.fallback import Attempt

    need = int(params.min_ranked or 0)
    budget = int(params.min_ranked_poses or 0)
    if need <= 0 or budget <= 0:
        return
    tried = {c["pose"] for c in candidates}  # each was aligned with its own triangle and the paper's tolerances
    todo = [(r, s) for r, s in enumerate(scores, 1) if s.pose not in tried][:budget]
    for k in range(0, len(todo), BATCH):
        if n_distinct_sound(grasps, contact_names) >= need:
            return
        yield [
            Attempt(s, db.record(s.pose), params, True, None, {"step": "more-ranked", "rank": r})
            for r, s in todo[k : k + BATCH]
        ]


def palm_elevation(T_object_hand: Any, up: str) -> float:
    """Angle [rad] of the palm normal (hand +y) above the horizontal plane of an object whose up
    axis is ``up`` (+pi/2: palm facing up, the hand under the object)."""
    from graspmatch.transforms import rotation_world_object

    palm = rotation_world_object(up) @ np.asarray(T_object_hand, dtype=float)[:3, 1]
    return float(np.arcsin(np.clip(palm[2] / np.linalg.norm(palm), -1.0, 1.0)))


def turned_under(grasp: Any, record: Any, up: str) -> bool:
    """Whether a grasp on an object with up axis ``up`` has its palm turned up under the object
    against its record's (module docstring, 3)."""
    e = palm_elevation(grasp.T_object_hand, up)
    return e > UNDER_ELEVATION_RAD and e - palm_elevation(record.T_object_hand, record.object.up) > UNDER_MARGIN_RAD


def up_in_hand(T_object_hand: Any, up: str) -> np.ndarray:
    """The object's up direction in the hand frame (unit (..., 3)): how the hand is turned with
    respect to gravity, whatever its turn about the vertical."""
    from graspmatch.transforms import rotation_world_object

    u = rotation_world_object(up).T @ np.array([0.0, 0.0, 1.0])  # up, in the object frame
    R = np.asarray(T_object_hand, dtype=float)[..., :3, :3]
    return np.einsum("...ji,j->...i", R, u)


def record_up_angle(T_object_hand: Any, up: str, record: Any) -> float:
    """Angle [rad] between the object's up seen from the hand posed by ``T_object_hand`` on an
    object whose up axis is ``up`` and the record's own (its object's up, seen from its hand)."""
    a = up_in_hand(T_object_hand, up)
    b = up_in_hand(record.T_object_hand, record.object.up)
    return float(np.arccos(np.clip(float(a @ b), -1.0, 1.0)))


#: Q at or above this: the grasp holds the task at the object's mass (the task's wrenches scaled by Q).
HOLDS_Q = 1.0
#: Within a tier of the record's turn (``Params.record_up_tolerance_rad`` > 0), grasps whose Q lie
#: within this relative margin of the tier's strongest are a tie, broken by the angle: two grasps
#: whose Q the same limit sets (measured: 75.58 and 75.59 on the YCB soup can, placements 12 cm
#: apart) would otherwise swap on a last-bit difference.
Q_TIE_RELATIVE = 0.01


def angle_tiers(angles: list[float], tolerance_rad: float) -> list[int]:
    """Tier of each angle: in increasing order, a tier takes every angle within
    ``tolerance_rad`` of its first (smallest) one; the next angle starts the next tier.  0: every
    distinct angle its own tier (ties shared)."""
    tiers = [0] * len(angles)
    tier, start = -1, -np.inf
    for i in sorted(range(len(angles)), key=lambda i: angles[i]):
        if angles[i] > start + tolerance_rad:
            tier, start = tier + 1, angles[i]
        tiers[i] = tier
    return tiers


def record_up_order(
    ranked: list[Any], sound: Any, record: Any, up: str, tolerance_rad: float = 0.0
) -> tuple[list[Any], Any]:
    """``ranked`` reordered by module docstring 4: (sound and holding the task, sound, the rest),
    each by :func:`record_up_angle` in tiers of ``tolerance_rad`` (:func:`angle_tiers`;
    ``Params.record_up_tolerance_rad``), by Q within a tier (Q within :data:`Q_TIE_RELATIVE` of
    each other by the angle); and the group function.  ``tolerance_rad`` 0: by the angle, Q
    breaking exact ties."""

    def q(g: Any) -> float:
        return g.quality.Q if g.quality is not None else 0.0

    def group(g: Any) -> tuple[bool, bool]:
        return (bool(sound(g)), q(g) >= HOLDS_Q)

    angle = {id(g): record_up_angle(g.T_object_hand, up, record(g)) for g in ranked}
    tier: dict[int, tuple[int, int]] = {}
    for key in {group(g) for g in ranked}:
        members = [g for g in ranked if group(g) == key]
        tiers = angle_tiers([angle[id(g)] for g in members], tolerance_rad)
        for t in set(tiers):  # within a tier, Q within Q_TIE_RELATIVE of each other is a tie
            same = [g for g, u in zip(members, tiers, strict=True) if u == t]
            strength = [-np.log(max(q(g), 1e-300)) for g in same]
            qt = angle_tiers(strength, np.log1p(Q_TIE_RELATIVE) if tolerance_rad > 0 else 0.0)
            tier.update({id(g): (t, v) for g, v in zip(same, qt, strict=True)})

    def order(g: Any) -> tuple[bool, bool, tuple[int, int], float, float]:
        s, h = group(g)
        return (not s, not h, tier[id(g)], angle[id(g)], -q(g))

    return sorted(ranked, key=order), group


def record_approach_first(ranked: list[Any], under: Any, group: Any = None) -> list[Any]:
    """``ranked`` with, within each group (``group(g)``, None: one), the grasps for which
    ``under(g)`` is true moved behind the others (a stable sort: orders otherwise kept)."""
    keys = {id(g): (group(g) if group is not None else 0) for g in ranked}
    order = {}
    for g in ranked:  # groups in their first appearance's order
        order.setdefault(keys[id(g)], len(order))
    return sorted(ranked, key=lambda g: (order[keys[id(g)]], bool(under(g))))
