"""A few distinct ranked grasps (ours, issue 9; fast mode only, paper mode unchanged).

A user asks synthesis for a few grasps to choose from.  Two things, each a field of
:class:`~graspmatch.params.Params`, make the first few ranked grasps useful alternatives:

1. **Further down the E^w ranking until a few grasps are ranked** (``Params.min_ranked``, fast
   mode 3; ``Params.min_ranked_poses``, fast mode 10).  The paper aligns a fixed number of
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
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np

from graspmatch.params import Params
from graspmatch.transforms import rotation_angle_between

#: Two grasps have the same placement when their wrists lie within this distance [m] ...
SAME_WRIST_M = 0.02
#: ... and their hand frames are turned by at most this angle [rad] (30 deg).
SAME_ROTATION_RAD = np.pi / 6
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
