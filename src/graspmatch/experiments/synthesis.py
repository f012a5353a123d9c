"""Synthesis runs of Sec. VI-C and VI-D: Table II, Fig. 21 clusters, task quality analyses.

Every run goes through :func:`graspmatch.pipeline.synthesize`; this module only chooses the
inputs, times the calls, keeps what a run returns (also when no grasp survives), and re-evaluates
chosen grasps under changed conditions (the object turned so the palm faces up or down, contacts
removed) with the one quality path, :func:`graspmatch.quality.evaluate`.
"""

from __future__ import annotations

import re
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from graspmatch.database.store import Database, PoseFeatures
from graspmatch.errors import NoGraspError
from graspmatch.objects import GraspObject
from graspmatch.params import Params
from graspmatch.pipeline import SynthesisResult, synthesize
from graspmatch.region import Region

FloatArray = NDArray[np.float64]

#: Hand-frame palm normal: the palm faces the hand's +y (``graspmatch.hand.model``).
PALM_NORMAL_HAND = np.array([0.0, 1.0, 0.0])
#: A grasp is "palm up" / "palm down" when its palm normal is within 60 deg of world up / down.
PALM_FACING_COS = 0.5
#: World orientations of the hand (columns: hand x, y, z in the world): palm up is hand +y =
#: world +z, palm down hand +y = world -z, the fingers (hand +x) along world +x in both.
R_WORLD_HAND_PALM_UP = np.column_stack([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]])
R_WORLD_HAND_PALM_DOWN = np.column_stack([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])


class PinnedDatabase(Database):
    """A view of a database holding only some of its poses, with the full database's features
    and weights (so E, E^w and every later stage are those of the full database).

    Used to align one chosen pose (the pose the paper shows in Fig. 21) without writing a new
    feature cache.
    """

    def __init__(self, db: Database, poses: Sequence[str], params: Params | None = None) -> None:
        feats = dict(zip(db.names, db.pose_features(params or Params()), strict=True))
        super().__init__(db.root, [db.record(p) for p in poses], name=f"{db.name} ({', '.join(poses)})")
        self._objects = db._objects
        self._feats = [feats[p] for p in poses]

    def pose_features(
        self, params: Params | None = None, progress: Callable[[str], None] | None = None
    ) -> list[PoseFeatures]:
        """The chosen poses' features and weights, as computed for the full database."""
        return list(self._feats)


@dataclass
class QueryRun:
    """One call of :func:`synthesize` and what it returned.

    Attributes:
        key: (object name, partial?) of the query.
        mode: ``"fast"`` or ``"paper"``.
        tendons: tendon table variant used.
        seconds: wall time of the call [s].
        stage_seconds: the pipeline's own per-stage times (empty when no grasp survived).
        candidates: per candidate pose: pose, E, Ew, triangles_tested, triangle_matches,
            after_contact_check, alignments, clusters, clustered.
        grasps: ranked grasps (Q > 0), as in ``grasps.json``.
        rejected: grasps with Q = 0, with ``quality.reason``.
        unranked: grasps with Q > 0 left out of the ranking (``SynthesisResult.unranked``).
        error: the NoGraspError message when every candidate was pruned, else None.
        result: the SynthesisResult (None when every candidate was pruned).
    """

    key: tuple[str, bool]
    mode: str
    tendons: str
    seconds: float
    stage_seconds: dict[str, float]
    candidates: list[dict[str, Any]]
    grasps: list[dict[str, Any]]
    rejected: list[dict[str, Any]]
    error: str | None = None
    result: SynthesisResult | None = field(default=None, repr=False)
    unranked: list[dict[str, Any]] = field(default_factory=list)

    @property
    def all_grasps(self) -> list[dict[str, Any]]:
        """Ranked, rejected then unranked grasps: every refined cluster representative."""
        return [*self.grasps, *self.rejected, *self.unranked]

    def n_candidates(self) -> int:
        """Grasp candidates sent to the quality metric (clusters, or alignments if unclustered)."""
        return len(self.all_grasps)

    def best_Q(self) -> float:
        return max((g["quality"]["Q"] for g in self.grasps), default=0.0)

    def pose_Q(self) -> dict[str, list[float]]:
        """Q of every candidate, per pose (zeros included)."""
        out: dict[str, list[float]] = {}
        for g in self.all_grasps:
            out.setdefault(g["pose"], []).append(float(g["quality"]["Q"]))
        return out

    def summary(self) -> dict[str, Any]:
        """The run's results, JSON-ready, without its (non-deterministic) timings."""
        return {
            "object": self.key[0],
            "partial": self.key[1],
            "mode": self.mode,
            "tendons": self.tendons,
            "candidates": self.candidates,
            "n_candidates": self.n_candidates(),
            "best_Q": self.best_Q(),
            "error": self.error,
            "grasps": [_grasp_summary(g) for g in self.all_grasps],
        }


def _grasp_summary(g: dict[str, Any]) -> dict[str, Any]:
    return {
        "pose": g["pose"],
        "cluster": g["cluster"],
        "rank": g.get("rank"),
        "Q": g["quality"]["Q"],
        "reason": g["quality"]["reason"],
        "contacts": achieved_contacts(g),
    }


def run_query(
    key: tuple[str, bool],
    obj: GraspObject | str,
    region: Region | None,
    *,
    db: Database,
    mode: str = "fast",
    poses: int = 5,
    seed: int = 0,
    tendons: str | None = None,
    mass_kg: float | None = None,
    jobs: int | None = None,
) -> QueryRun:
    """Synthesise grasps for one query and keep everything it reports, timed.

    ``jobs``: the synthesis's worker processes (None: every core; the result does not depend on it).

    When every candidate is pruned (:class:`NoGraspError`) the run still lists the candidate
    poses: the error's ``candidates`` when it carries them, else their scores (from the same,
    seeded matching step) with zero alignments.
    """
    variant = tendons or str(Params.preset(mode).tendons)
    t0 = time.perf_counter()
    try:
        res = synthesize(
            obj,
            region=region,
            database=db,
            poses=poses,
            seed=seed,
            mode=mode,
            tendons=tendons,
            mass_kg=mass_kg,
            jobs=jobs,
        )
    except NoGraspError as e:
        seconds = time.perf_counter() - t0
        cands = getattr(e, "candidates", None) or _candidates_without_alignments(
            obj, region, db, poses, seed, mode, str(e)
        )
        return QueryRun(key, mode, variant, seconds, {}, cands, [], [], error=str(e))
    seconds = time.perf_counter() - t0
    return QueryRun(
        key,
        mode,
        variant,
        seconds,
        dict(res.seconds),
        res.candidates,
        [g.to_json() for g in res.grasps],
        [g.to_json() for g in res.rejected],
        result=res,
        unranked=[g.to_json() for g in res.unranked],
    )


#: The per-pose stage counts in the pipeline's NoGraspError message.
_STAGES = re.compile(r"(\w+): (\d+) triangle matches, (\d+) after the contact check, (\d+) after the collision check")


def _candidates_without_alignments(
    obj: Any, region: Region | None, db: Database, poses: int, seed: int, mode: str, message: str = ""
) -> list[dict[str, Any]]:
    """Candidate poses of a run whose every alignment was pruned: scores from the (seeded)
    matching step, stage counts read from the pipeline's message when it states them."""
    from graspmatch.match import match_scores, query_features
    from graspmatch.pipeline import resolve_object

    params = Params(mode=mode, seed=seed)  # type: ignore[arg-type]
    q = query_features(resolve_object(obj), region, params)
    stages = {m[0]: (int(m[1]), int(m[2])) for m in _STAGES.findall(message)}
    out = []
    for s in match_scores(db, q, params)[:poses]:
        c: dict[str, Any] = {"pose": s.pose, "E": s.E, "Ew": s.Ew, "alignments": 0, "clusters": 0, "clustered": False}
        if s.pose in stages:
            c["triangle_matches"], c["after_contact_check"] = stages[s.pose]
        out.append(c)
    return out


# ----------------------------------------------------------------------------- grasp analysis
def achieved_contacts(g: dict[str, Any]) -> list[str]:
    """Names of the contacts the refined grasp achieved (touching the surface)."""
    return [c["name"] for c in g["contacts"] if c["achieved"]]


def digit_of(contact_name: str) -> str:
    """``"thumb"``, ``"index"``, ``"middle"``, ``"ring"``, ``"little"`` or ``"palm"``."""
    head = contact_name.split("_", 1)[0]
    return head if head in ("thumb", "index", "middle", "ring", "little") else "palm"


def digits_touching(g: dict[str, Any]) -> list[str]:
    """Digits (and the palm) with at least one achieved contact, in hand order."""
    have = {digit_of(n) for n in achieved_contacts(g)}
    return [d for d in ("thumb", "index", "middle", "ring", "little", "palm") if d in have]


def palm_normal_world(g: dict[str, Any], R_world_object: FloatArray) -> FloatArray:
    """(3,) the palm's outward normal in the world for a grasp of an object at R_world_object."""
    T = np.asarray(g["T_object_hand"])
    return R_world_object @ T[:3, :3] @ PALM_NORMAL_HAND


@dataclass(frozen=True)
class Reevaluation:
    """Q of one grasp under changed conditions (same hand posture and contacts)."""

    Q: float
    reason: str | None
    contacts: tuple[str, ...]


def reevaluate(
    result: SynthesisResult,
    g: dict[str, Any],
    *,
    R_world_object: FloatArray | None = None,
    drop: Callable[[str], bool] | None = None,
    tendons: str | None = None,
    obj: GraspObject | None = None,
) -> Reevaluation:
    """Q of grasp ``g`` of ``result`` with the object turned to ``R_world_object`` and/or the
    achieved contacts for which ``drop(name)`` is true removed.  Defaults reproduce the
    pipeline's own Q (:func:`graspmatch.quality.evaluate` with what the grasp carries)."""
    from graspmatch.grasp import Grasp
    from graspmatch.pipeline import resolve_object
    from graspmatch.quality import evaluate

    ref = result.object
    o = (
        obj
        if obj is not None
        else resolve_object(ref["path"] or f"builtin:{ref['name']}", units=ref["units"], up=ref["up"])
    )
    grasp = Grasp.model_validate(g)
    contacts = [c.model_copy(update={"achieved": c.achieved and not (drop and drop(c.name))}) for c in grasp.contacts]
    grasp = grasp.model_copy(update={"contacts": contacts})
    names = tuple(c.name for c in grasp.touching())
    if not names:
        return Reevaluation(0.0, "no contact left", names)
    r = evaluate(grasp, o, tendons=tendons, R_world_object=R_world_object, hand=result.hand, epsilon=False).quality
    return Reevaluation(float(r.Q), r.reason, names)


def R_world_object_for_palm(g: dict[str, Any], palm_up: bool) -> FloatArray:
    """(3, 3) object orientation that puts the grasping hand palm up (or palm down)."""
    T = np.asarray(g["T_object_hand"])
    R_wh = R_WORLD_HAND_PALM_UP if palm_up else R_WORLD_HAND_PALM_DOWN
    return R_wh @ T[:3, :3].T
