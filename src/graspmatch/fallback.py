"""The coverage fallback (ours, issue 13): what synthesis does when the stages leave no sound grasp.

The paper's pipeline (Sec. III-C) keeps an alignment only when *every* contact of the database
pose lies within 1 cm of the object with a normal within 1 rad.  On objects unlike any database
object (bowls, cups, markers, cutlery) that leaves nothing.  Rather than fail, fast mode goes on in
documented steps, each reported in ``grasps.json`` (a grasp's ``relaxed`` field, and the
candidate's in ``candidates``) and on stderr, never silently:

1. *further down the E^w ranking*, with the paper's tolerances: the remaining poses of the best
   :data:`RANKING_POSES` (every pose of the built-in database; a retargeted human database holds
   hundreds, and walking all of them took 10-16 min on a small fruit), best E^w first, and for
   each of the best :data:`RELAX_POSES` ``Params.compact_triangles`` (fast mode: 2) smaller
   alignment triangles of its contacts
   (:func:`compact_triangles`): the paper picks "one of the largest possible triangles" for early
   rejection only, and on an object thinner than that triangle it rejects every alignment
   before the contact check can look at one.  Reported as ``fallback: {...}``, not relaxed;
2. *scaled poses* (``Params.scaled_poses``, fast mode: 0.75, 0.55, then 1.3), with the paper's
   tolerances: the best :data:`SCALED_POSES` poses again (as many as the relaxation steps try),
   their contacts scaled about their centroid by each factor (:func:`scaled_record`): below 1, a
   grasp recorded on a larger object, closed on this smaller one; above 1, one recorded on a
   smaller object, opened on this larger one.  The scaled contacts are aligned and must all pass
   the paper's contact check; the hand is not scaled: it is placed by that fit, its contacts off
   the surface by at most the scaling's shift (plus 1 cm), and the refinement closes it (it moves
   contacts that far) or pushes it out (the collision check's 1.5 cm still applies).  The grasp
   must then be sound like any other.  Reported as ``fallback: {step: "scaled", ...}``;
3. the relaxation steps of ``Params.relax_steps`` (fast mode: :data:`~graspmatch.params.FAST_RELAX_STEPS`), in
   order, each over the best :data:`RELAX_POSES` poses by E^w: a wider contact distance and
   normal tolerance, a fraction of the pose's contacts that may miss (the alignment
   triangle's never), and more smaller alignment triangles.  Reported as ``relaxed: {...}``.

Everything else stays: the collision check (1.5 cm), the refinement, the quality Q > 0.  The
steps stop at the first that gives a *sound* grasp (:func:`is_sound`: Q > 0, at least
:data:`SOUND_MIN_CONTACTS` contacts achieved, one on the thumb, the hand at most
:data:`SOUND_MAX_PENETRATION_M` inside); when the last step gives none either, synthesis ends with
the usual :class:`~graspmatch.errors.NoGraspError`.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from graspmatch.database.record import GraspRecord
from graspmatch.params import Params, RelaxStep

#: The relaxation steps try the best this many poses by E^w (ours: bounds the fallback's time).
RELAX_POSES = 10
#: A sound grasp has at least this many contacts achieved (within ``CONTACT_ACHIEVED_M``) ...
SOUND_MIN_CONTACTS = 3
#: ... one of them on the thumb, and its hand at most this deep inside the object [m].
SOUND_MAX_PENETRATION_M = 5e-3
#: Step 1 goes down the E^w ranking to this rank at most (ours: bounds the fallback's time on large
#: databases; the built-in database has 17 poses).
RANKING_POSES = 20
#: The scaled poses (``Params.scaled_poses``) try the best this many poses by E^w (ours).
SCALED_POSES = 10
#: Smallest area of a compact alignment triangle [m^2] (2 cm^2: a well-conditioned fit).
COMPACT_MIN_AREA_M2 = 2e-4


def n_compact(params: Params) -> int:
    """Smaller alignment triangles per pose with the paper's tolerances (``Params.compact_triangles``;
    its mode's preset: paper 0, fast 2)."""
    return int(params.compact_triangles or 0)


def relax_steps(params: Params) -> tuple[RelaxStep, ...]:
    """The relaxation steps of a parameter set (``Params.relax_steps``; its mode's preset: paper
    none, fast :data:`~graspmatch.params.FAST_RELAX_STEPS`)."""
    return tuple(params.relax_steps or ())


def _Q(grasp: Any) -> float:
    return 0.0 if grasp.quality is None else float(grasp.quality.Q)


def is_sound(grasp: Any, contact_names: list[str]) -> bool:
    """Whether a grasp (:class:`graspmatch.grasp.Grasp`) is sound (module docstring)."""
    achieved = [c for c in grasp.contacts if c.achieved]
    thumb = any(c.name.startswith("thumb") for c in achieved)
    return (
        _Q(grasp) > 0
        and len(achieved) >= SOUND_MIN_CONTACTS
        and thumb
        and (grasp.max_penetration_m or 0.0) <= SOUND_MAX_PENETRATION_M
    )


def compact_triangles(record: GraspRecord, k: int, contact_names: list[str]) -> list[tuple[int, int, int]]:
    """Up to k alignment triangles of a record's contacts smaller than its own (by longest edge),
    each with a thumb contact and an area of at least :data:`COMPACT_MIN_AREA_M2`, sharing at
    most one vertex with each other (spread over the hand)."""
    if k <= 0:
        return []
    ids = [int(i) for i in record.contact_ids]
    P = record.contact_positions
    own = set(record.triangle())
    thumb = {a for a, i in enumerate(ids) if contact_names[i].startswith("thumb")}
    cands = []
    for a, b, c in itertools.combinations(range(len(ids)), 3):
        if not ({a, b, c} & thumb) or {ids[a], ids[b], ids[c]} == own:
            continue
        area = 0.5 * float(np.linalg.norm(np.cross(P[b] - P[a], P[c] - P[a])))
        if area < COMPACT_MIN_AREA_M2:
            continue
        longest = max(np.linalg.norm(P[b] - P[a]), np.linalg.norm(P[c] - P[b]), np.linalg.norm(P[a] - P[c]))
        cands.append((float(longest), -area, (a, b, c)))
    cands.sort()
    out: list[tuple[int, int, int]] = []
    for _, _, t in cands:
        if all(len(set(t) & set(u)) <= 1 for u in out):
            out.append(t)
        if len(out) == k:
            break
    return [(ids[a], ids[b], ids[c]) for a, b, c in out]


def scaled_record(record: GraspRecord, k: float) -> tuple[GraspRecord, float]:
    """The record with its contacts' positions scaled about their centroid by ``k`` (below 1
    shrunk, above 1 spread; normals, joint angles and wrist pose unchanged), and the largest
    distance a contact moved [m].

    Aligned and checked with the paper's tolerances, the shrunk contact set stands for the same
    grasp closed on an object ``k`` times the size; the hand itself is not scaled: it is placed by
    the shrunk set's fit, its contacts up to that distance (plus the paper's 1 cm) outside the
    object, and the refinement closes it (its ``refine_max_gap_m`` is widened by as much).
    """
    P = record.contact_positions
    c0 = P.mean(axis=0)
    Pk = c0 + k * (P - c0)
    gap = float(np.linalg.norm(P - Pk, axis=1).max())
    contacts = [
        c.model_copy(update={"position": tuple(float(x) for x in Pk[i])}) for i, c in enumerate(record.contacts)
    ]
    return record.model_copy(update={"contacts": contacts}), gap


@dataclass(frozen=True)
class Attempt:
    """One pose to align: the score, the record (perhaps with another alignment triangle), the
    parameters, whether it is past the first ``poses``, the relaxation step it uses (None: the
    paper's tolerances) and the fallback step without relaxation (further down the ranking or a
    smaller alignment triangle; None: neither)."""

    score: Any
    record: GraspRecord
    params: Params
    extra: bool
    relaxed: dict[str, Any] | None
    fallback: dict[str, Any] | None


def attempts(
    scores: list[Any],
    db: Any,
    params: Params,
    poses: int,
    extra_poses: int,
    grasps: list[Any],
    contact_names: list[str],
    warn: Any = None,
) -> Iterator[Attempt]:
    """The poses synthesis aligns, in order; looks at ``grasps`` (filled by the caller between
    items) to decide whether to go on.  First the best ``poses`` by E^w, then up to
    ``extra_poses`` more while no grasp has Q > 0 (the existing extra poses); then, in fast mode
    and while no grasp is sound, every remaining pose and the relaxation steps."""
    first = scores[: poses + extra_poses]
    for pi, s in enumerate(first):
        if pi >= poses and any(_Q(g) > 0 for g in grasps):
            return
        yield Attempt(s, db.record(s.pose), params, pi >= poses, None, None)
    steps = relax_steps(params)
    k_tri = n_compact(params)
    if (not steps and not k_tri) or any(is_sound(g, contact_names) for g in grasps):
        return
    say = warn if warn is not None else (lambda msg: None)
    tried = len(first)
    ranked = scores[: max(RANKING_POSES, tried)]
    say(
        f"no sound grasp from the best {tried} poses; going on down the E^w ranking ({len(ranked) - tried} "
        f"more poses)" + (f" and {k_tri} smaller alignment triangles per pose" if k_tri else "")
    )
    for r, s in enumerate(ranked, 1):
        rec = db.record(s.pose)
        if r > RELAX_POSES and r <= tried:
            continue
        if r > tried:
            yield Attempt(s, rec, params, True, None, {"step": "ranking", "rank": r})
            if any(is_sound(g, contact_names) for g in grasps):
                return
        for tri in compact_triangles(rec, k_tri if r <= RELAX_POSES else 0, contact_names):
            yield Attempt(
                s,
                rec.model_copy(update={"alignment_triangle": tri}),
                params,
                True,
                None,
                {"step": "triangle", "rank": r, "alignment_triangle": [contact_names[i] for i in tri]},
            )
            if any(is_sound(g, contact_names) for g in grasps):
                return
    scales = tuple(params.scaled_poses or ())
    if scales:
        say(
            f"no sound grasp yet; the best {SCALED_POSES} poses with their contacts shrunk or spread to "
            + ", ".join(f"{k:.0%}" for k in scales)
            + " (the paper's tolerances)"
        )
    for k in scales:
        for r, s in enumerate(scores[:SCALED_POSES], 1):
            rec = db.record(s.pose)
            rec_k, gap = scaled_record(rec, k)
            p = params.with_(refine_max_gap_m=max(params.refine_max_gap_m, params.contact_distance_tol_m + gap))
            yield Attempt(s, rec_k, p, True, None, {"step": "scaled", "rank": r, "scale": k})
            if any(is_sound(g, contact_names) for g in grasps):
                return
    for k, st in enumerate(steps, 1):
        say(
            f"no sound grasp yet; relaxation step {k}/{len(steps)} {st.name!r}: contacts within "
            f"{st.contact_distance_tol_m * 100:.3g} cm and {st.contact_normal_tol_rad:.3g} rad, "
            f"{st.contact_min_fraction:.0%} of a pose's contacts"
            + (f", {st.compact_triangles} smaller alignment triangles per pose" if st.compact_triangles else "")
        )
        p = params.with_(
            contact_distance_tol_m=st.contact_distance_tol_m,
            contact_normal_tol_rad=st.contact_normal_tol_rad,
            contact_min_fraction=st.contact_min_fraction,
            refine_max_gap_m=max(params.refine_max_gap_m, st.contact_distance_tol_m),
        )
        info = {
            "step": st.name,
            "index": k,
            "contact_distance_tol_m": st.contact_distance_tol_m,
            "contact_normal_tol_rad": st.contact_normal_tol_rad,
            "contact_min_fraction": st.contact_min_fraction,
        }
        for s in scores[:RELAX_POSES]:
            rec = db.record(s.pose)
            yield Attempt(s, rec, p, True, dict(info), None)
            for tri in compact_triangles(rec, st.compact_triangles, contact_names):
                if any(is_sound(g, contact_names) for g in grasps):
                    return
                yield Attempt(
                    s,
                    rec.model_copy(update={"alignment_triangle": tri}),
                    p,
                    True,
                    {**info, "alignment_triangle": [contact_names[i] for i in tri]},
                    None,
                )
            if any(is_sound(g, contact_names) for g in grasps):
                return
    say(f"no sound grasp after {len(steps)} relaxation steps")


def stops_before(att: Attempt, grasps: list[Any], contact_names: list[str]) -> bool:
    """Whether :func:`attempts`, drawn one attempt at a time with ``grasps`` the grasps found so
    far, would have stopped before ``att``: an extra pose once some grasp has Q > 0, a fallback
    step once some grasp is sound (its checks, for callers that draw attempts ahead of their
    results)."""
    if att.relaxed is not None or att.fallback is not None:
        return any(is_sound(g, contact_names) for g in grasps)
    if att.extra:
        return any(_Q(g) > 0 for g in grasps)
    return False


class RelaxationWarning(UserWarning):
    """Emitted (on stderr by the CLI) for each fallback step synthesis takes."""


def warn(message: str) -> None:
    """Report a fallback step (a :class:`RelaxationWarning`)."""
    import warnings

    warnings.warn(message, RelaxationWarning, stacklevel=2)
