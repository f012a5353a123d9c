"""Representatives chosen by predicted quality (fast mode; ours, issue 11 item 4).

The paper refines one alignment per cluster: the one closest to the cluster mean (Sec. III-C.3,
:func:`graspmatch.cluster.cluster_rotations`, ``representatives == "centroid"``, paper mode).
The best grasp found is then the best of a handful of near-random draws from each pose's valid
alignments, and its Q is a lottery: on the YCB baseball the 9,000 valid alignments of one pose
refine to Q from 60 to 280 (median 140), so the best of eight representatives spread 67-250 over
five seeds.

``representatives == "quality"`` (fast mode) predicts each alignment's Q before refinement and
sends the best predicted member of each cluster to refinement instead:

* the *prediction* is the paper's own quality LP (:func:`graspmatch.quality.anatomical.
  grasp_quality`) at the unrefined alignment, over the contacts already within pruning's distance
  tolerance (``contact_distance_tol_m``), placed at their closest surface points with the
  surface normals there.  Measured on the baseball (100 random valid alignments, seed 0): Spearman
  0.92 between this prediction and the Q after refinement; the 5 best predicted refined to Q 166-236
  against a median of 140;
* each pose pre-scores at most ``prescreen_budget`` alignments (one LP per task wrench each):
  every cluster's centroid-nearest member (the paper's representative, so the choice can only
  improve on it), then the rest of the budget shared among the clusters by size, drawn with the
  query's seed from each cluster's members;
* each cluster's ``prescreen_refine`` (3) best predicted members are refined (the second and third
  only when predicted at least half the first's Q) and the best refined one is the cluster's grasp;
  equal predictions keep the centroid-nearest member first, and when every prediction is 0 the
  centroid-nearest member alone is refined.  On the mustard bottle's drill pose (109 alignments)
  the prediction's Spearman correlation with the refined Q is 0.73 and the median refined Q is
  0.1: the 5 best predicted refined to 2.2, 18.1, 16.9, 0 and 3.7, so refining the best two of
  each cluster instead of one makes the outcome much less a matter of the draw.

The budget is 72 and three members are refined (session 19; 24 and 2 before): on the YCB
baseball (one pose, one cluster of 9,000 alignments) the best of 24 predictions refined to Q
176-286 over seeds 0-9 (worst/best 0.62), the best of 72 to 222-311 (0.71); on the apple a third
refinement kept seed 9 at Q 164 where two gave 82.5.  Over 8 YCB scans, seeds 0 and 1, it cost
10 % more CPU (jobs 1).

A cluster costs up to three refinements instead of one, plus the LPs, a few ms each.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from graspmatch._parallel import in_order
from graspmatch.objects import outward_directions
from graspmatch.transforms import apply_T

IntArray = NDArray[np.int64]
FloatArray = NDArray[np.float64]


#: Stream id of the keyed draw of extra members (apart from the fast search's and k-means').
PRESCREEN_STREAM = 0x7073000000


def predicted_quality(
    hand: Any,
    q: FloatArray,
    contact_ids: IntArray,
    T_object_hand: FloatArray,
    sdf: Any,
    *,
    task: Any,
    tendons: Any,
    center_of_mass: FloatArray,
    mu: float,
    distance_tol_m: float,
    p_hand: FloatArray | None = None,
) -> float:
    """Q of the alignment as it stands (module docstring): the contacts within ``distance_tol_m``
    of the surface, moved onto it, with the surface normals there.  ``p_hand``: the contacts in the
    hand frame when known (``hand.contact_positions(q, contact_ids)``, the same for every
    alignment of a pose)."""
    from graspmatch.quality.anatomical import grasp_quality

    ids = np.asarray(contact_ids, dtype=np.int64)
    P = apply_T(T_object_hand, hand.contact_positions(q, ids) if p_hand is None else p_hand)
    d, closest, normal = sdf(P)
    ok = np.abs(d) <= distance_tol_m
    if not ok.any():
        return 0.0
    normal = outward_directions(P, d, closest, normal)  # as the refined grasp's contacts
    res = grasp_quality(
        hand,
        q,
        T_object_hand,
        ids[ok],
        normal[ok],
        task,
        center_of_mass_object=center_of_mass,
        mu=mu,
        contact_positions_object=closest[ok],
        tendons=tendons,
    )
    return float(res.Q) if np.isfinite(res.Q) else 0.0


def quality_representatives(
    T_object_hand: FloatArray,
    labels: IntArray,
    centroid_reps: IntArray,
    predict: Any,
    *,
    budget: int,
    seed: int,
    refine: int = 1,
    second_fraction: float = 0.5,
    keys: tuple[NDArray[np.integer], ...] | None = None,
    map_predict: Any = None,
) -> list[list[int]]:
    """Each cluster's members with the best predicted Q (module docstring), to refine.

    Args:
        T_object_hand: (n, 4, 4) the pose's valid alignments.
        labels: (n,) cluster of each alignment (0 .. k-1).
        centroid_reps: (k,) the paper's representatives (closest to each cluster mean).
        predict: callable(T) -> predicted Q of one alignment.
        budget: alignments pre-scored in all (at least one per cluster).
        seed: seed of the draw of the extra members.
        refine: at most this many members per cluster, best predicted first; the ones after the
            first only when predicted at least ``second_fraction`` of the first's Q.
        keys: one key per alignment (integer arrays (n,)): the extra members are then each
            cluster's members with the smallest keyed numbers
            (:func:`graspmatch.align.keyed.keyed_uniform`), so an alignment more or less changes
            the draw only by itself (``Params.keyed_draws``).  None: drawn with
            ``np.random.default_rng`` (positional).
        map_predict: ``map_predict(f, m)`` computes ``[f(0), ..., f(m - 1)]``, e.g. in other
            processes (:meth:`graspmatch._parallel.IdleCores.map`), for the predictions of every
            cluster's members at once (each depends on its alignment alone).

    Returns:
        For each cluster, the alignments to refine (the best predicted first; the paper's
        centroid-nearest member alone when every prediction is 0).
    """
    labels = np.asarray(labels, dtype=np.int64)
    reps0 = np.asarray(centroid_reps, dtype=np.int64)
    k = len(reps0)
    sizes = np.bincount(labels, minlength=k)
    extra_total = max(0, int(budget) - k)
    # the extra draws shared by cluster size (largest remainders), at most size - 1 per cluster
    share = extra_total * sizes / max(int(sizes.sum()), 1)
    take = np.minimum(np.floor(share).astype(np.int64), sizes - 1)
    left = extra_total - int(take.sum())
    order = np.lexsort((np.arange(k), -(share - np.floor(share))))
    for j in order:
        if left <= 0:
            break
        if take[j] < sizes[j] - 1:
            take[j] += 1
            left -= 1
    rng = np.random.default_rng([int(seed), 0x9E3779B9])
    if keys is not None:
        from graspmatch.align.keyed import keyed_uniform

        u = keyed_uniform(seed, PRESCREEN_STREAM, *(np.asarray(c, dtype=np.int64) for c in keys))
    cands = []
    for j in range(k):
        members = np.flatnonzero(labels == j)
        others = members[members != reps0[j]]
        if take[j] <= 0:
            pick = others[:0]
        elif keys is not None:
            pick = others[np.argsort(u[others], kind="stable")[: int(take[j])]]  # in keyed order
        else:
            pick = np.sort(rng.choice(others, size=int(take[j]), replace=False))
        cands.append(np.concatenate([[reps0[j]], pick]).astype(np.int64))
    flat = np.concatenate(cands)
    spread = in_order if map_predict is None else map_predict
    predicted = np.array(spread(lambda i: predict(T_object_hand[flat[i]]), len(flat)), dtype=np.float64)
    chosen: list[list[int]] = []
    per_cluster = np.split(predicted, np.cumsum([len(c) for c in cands])[:-1])
    for j, (cand, scores) in enumerate(zip(cands, per_cluster, strict=True)):
        top = float(scores.max())
        if top <= 0.0:
            chosen.append([int(reps0[j])])
            continue
        # best first; predictions within a relative 1e-9 count as equal (last-bit differences of
        # the LPs cannot reorder them) and keep the draw's order, the centroid-nearest first
        key = np.where(scores >= top * (1.0 - 1e-9), top, scores)
        order = np.argsort(-key, kind="stable")
        keep = [int(cand[i]) for i in order[: max(1, int(refine))] if scores[i] >= second_fraction * top]
        chosen.append(keep or [int(cand[order[0]])])
    return chosen
