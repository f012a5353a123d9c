"""The synthesis pipeline end to end (paper Sec. III-B, III-C, IV).

object -> oriented points and features -> candidate poses (lowest E^w) -> alignment by triangle
matching -> pruning (missing contacts, collisions) -> clustering of rotations (Krzanowski-Lau)
-> refinement of each cluster representative (Jacobian IK) -> task quality Q -> ranked grasps.

Each stage is a function of the previous stage's plain data; :func:`synthesize` only wires them
and times them.
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Callable
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

import numpy as np
import trimesh

from graspmatch._parallel import Forked, IdleCores, forkable, forked_pool, resolve_jobs
from graspmatch._version import __version__
from graspmatch.database.store import Database, load_database
from graspmatch.errors import NoGraspError, OptionError
from graspmatch.grasp import GRASPS_FORMAT, VERSION, Contact, Grasp, HandRef, Match, ObjectRef, Quality
from graspmatch.hand.geometry import surface_samples
from graspmatch.hand.model import HandModel
from graspmatch.match import match_scores, query_features
from graspmatch.objects import GraspObject, load_object, object_from_mesh, outward_directions
from graspmatch.params import MODE_PRESETS, Params
from graspmatch.query import BUILTIN_PREFIX, builtin_object
from graspmatch.transforms import apply_T

Progress = Callable[[str, float], None]


@dataclass
class SynthesisResult:
    """Everything ``grasps.json`` holds (see :meth:`to_json`); ``grasps`` (ranked, Q > 0),
    ``rejected`` (Q = 0) and ``unranked`` (Q > 0, left out of the ranking) are
    :class:`~graspmatch.grasp.Grasp` models."""

    object: dict[str, Any]
    grasps: list[Grasp]
    rejected: list[Grasp]
    candidates: list[dict[str, Any]]
    parameters: dict[str, Any]
    seconds: dict[str, float]
    mesh: trimesh.Trimesh = field(repr=False)
    hand: HandModel = field(repr=False)
    #: legal but meaningless inputs or results (graspmatch._checks.synthesis_warnings)
    warnings: list[str] = field(default_factory=list)
    #: grasps with Q > 0 left out of the ranking while better ones exist (not sound, or deeper
    #: than ``Params.ranked_max_penetration_m``; fast mode), best Q first
    unranked: list[Grasp] = field(default_factory=list)
    #: the object synthesis ran on (its ``mesh`` is ``mesh``), so that :func:`write_outputs`
    #: reuses its distance tree and grid; None: rebuilt from ``mesh``
    graspable: GraspObject | None = field(default=None, repr=False, compare=False)

    def __getstate__(self) -> dict[str, Any]:
        # a result crosses process boundaries (batch, experiments) without its object: the
        # distance tree cannot be pickled, and the receiver rebuilds it from ``mesh`` if needed
        return {**self.__dict__, "graspable": None}

    def to_json(self) -> dict[str, Any]:
        return {
            "format": GRASPS_FORMAT,
            "version": VERSION,
            "graspmatch_version": __version__,
            "object": self.object,
            "parameters": self.parameters,
            "candidates": self.candidates,
            "seconds": self.seconds,
            "grasps": [g.to_json() for g in self.grasps],
            "rejected": [g.to_json() for g in self.rejected],
            "unranked": [g.to_json() for g in self.unranked],
            "warnings": self.warnings,
        }


def resolve_object(mesh_or_path: Any, units: str = "auto", up: str = "auto") -> GraspObject:
    """A GraspObject from a path, ``builtin:NAME``, a trimesh or a GraspObject (None: spray bottle)."""
    if mesh_or_path is None:
        mesh_or_path = "builtin:spray_bottle"
    if isinstance(mesh_or_path, GraspObject):
        return mesh_or_path
    if isinstance(mesh_or_path, trimesh.Trimesh):
        return object_from_mesh(mesh_or_path, units="m" if units == "auto" else units, up="+z" if up == "auto" else up)
    s = str(mesh_or_path)
    if s.startswith(BUILTIN_PREFIX):
        return builtin_object(s[len(BUILTIN_PREFIX) :], up="+z" if up == "auto" else up)
    return load_object(s, units=units, up=up)


def synthesize(
    mesh_or_path: Any = None,
    *,
    units: str = "auto",
    up: str = "auto",
    region: Any = None,
    task: str | Path = "gravity",
    mass_kg: float | None = None,
    database: str | Path | Database | None = "builtin",
    poses: int = 5,
    top: int | None = None,
    seed: int = 0,
    mode: str = "fast",
    mu: float | None = None,
    tendons: str | None = None,
    extra_poses: int | None = None,
    settle_rounds: int | None = None,
    jobs: int | None = None,
    fallback: bool = True,
    progress: Progress | None = None,
    simulate: bool = False,
    rank: str = "q",
) -> SynthesisResult:
    """Synthesise ranked grasps for an object (see the module docstring).

    Args:
        mesh_or_path: mesh file, ``builtin:NAME``, trimesh, GraspObject; None for the spray bottle.
        units, up: how to read the mesh file.
        region: a :class:`graspmatch.region.Region`, a path or JSON string of one, or None.
        task: ``"gravity"`` or a task JSON file.
        mass_kg: object mass; default volume x the default density.
        database: ``"builtin"``, a folder or a loaded Database.
        poses: candidate poses to align (lowest E^w first; the paper's Table II: 5).
        top: keep at most this many ranked grasps.
        seed: seed of every random step.
        mode: ``"paper"`` (the paper's method as written) or ``"fast"``: the preset
            ``Params.preset(mode)``; every difference is listed in :mod:`graspmatch.params`.
        mu: friction coefficient (default ``Params().mu``).
        tendons: tendon table variant, ``"paper"`` (Table III exactly as printed) or
            ``"anatomical"`` (our corrections, ``graspmatch/data/tendons_notes.md`` A2, A7, A8,
            A12).  Default: the mode's (paper mode: ``"paper"``, fast mode: ``"anatomical"``; as
            printed, the FDP's 6 mm MCP adduction arm leaves the middle, ring and little fingers
            unable to push along their pad normals, so most power grasps cannot be held).
        extra_poses: when the first ``poses`` candidates give no grasp with Q > 0, go on down the
            E^w ranking for up to this many more poses, stopping at the first that gives one
            (ours; default: the mode's, 5 in fast mode, 0 in paper mode).  Candidates tried this
            way are marked ``"extra": true``.
        settle_rounds: refine each cluster's grasp still deeper than ``Params.settle_above_m``
            (1 mm) again from where it ended, up to this many more rounds, keeping it while
            shallower and as sound (ours, :func:`graspmatch.refine.settle`; default: the mode's,
            2 in fast mode, 0 in paper mode).
        jobs: worker processes for the candidate poses (None or 0: every core; 1: none), forked
            with one BLAS thread each (:func:`graspmatch._parallel.forked_pool`): each pose's
            alignment, clustering and choice of representatives, then each of its clusters'
            refinement and quality, depend only on the query, the pose and the cluster, so the
            result is the same for any number of jobs; the stage seconds (align, cluster, refine,
            quality) are then each stage's share of the parallel wall time.  A worker whose pose
            has a large pruning round shares it, in chunks, with a helper process while a core is
            idle (:class:`graspmatch._parallel.IdleCores`; the same alignments in the same order),
            and the k-means runs of a pose with many alignments likewise (the same clusters).
        fallback: False turns off the coverage fallback of :mod:`graspmatch.fallback` (smaller
            alignment triangles and relaxation steps when no grasp is sound; fast mode only) and
            the further poses of :mod:`graspmatch.ranking` (``Params.min_ranked``).
        progress: callback(stage, fraction) for progress display.
        simulate: also simulate every ranked grasp in MuJoCo (:mod:`graspmatch.simulate`); each
            grasp gets a ``simulation`` object (held, held_directions, per direction results).
        rank: ``"q"`` (the synthesis's order: by Q in paper mode, :mod:`graspmatch.ranking` in
            fast mode) or ``"sim"`` (implies ``simulate``: by held directions, then held under
            gravity, then Q).

    Raises:
        NoGraspError: when a stage removes every candidate (the message says which).
    """
    from graspmatch._checks import check_seed, synthesis_warnings
    from graspmatch.align import index_points
    from graspmatch.hand.tendons import load_tendon_model
    from graspmatch.objects import UNIT_SCALES, UP_AXES
    from graspmatch.quality import ObjectProperties, grasp_epsilon
    from graspmatch.quality.epsilon import torque_scale_from_vertices
    from graspmatch.quality.task import MASS_FROM_SHEET, object_mass, resolve_task, sheet_mass_warning
    from graspmatch.region import Region, load_region

    if units != "auto" and units not in UNIT_SCALES:
        raise OptionError(f"--units must be auto, {', '.join(UNIT_SCALES)}; not {units!r}")
    if up != "auto" and up not in UP_AXES:
        raise OptionError(f"--up must be auto or one of {', '.join(UP_AXES)}; not {up!r}")
    if mode not in MODE_PRESETS:
        raise OptionError(f"--mode must be 'paper' or 'fast', not {mode!r}")
    if poses < 1:
        raise OptionError(f"--poses must be at least 1, got {poses}")
    if top is not None and top < 1:
        raise OptionError(f"--top must be at least 1, got {top}")
    check_seed(seed)
    if rank not in ("q", "sim"):
        raise OptionError(f"--rank must be 'q' or 'sim', not {rank!r}")
    if tendons not in (None, "paper", "anatomical"):
        raise OptionError(f"--tendons must be 'paper' or 'anatomical', not {tendons!r}")
    changes: dict[str, Any] = {"seed": seed, "candidate_poses": poses}
    if settle_rounds is not None and settle_rounds < 0:
        raise OptionError(f"settle_rounds must be at least 0, got {settle_rounds}")
    for name, value in (
        ("mu", mu),
        ("tendons", tendons),
        ("extra_poses", extra_poses),
        ("settle_rounds", settle_rounds),
    ):
        if value is not None:
            changes[name] = value
    if not fallback:  # graspmatch.fallback off: no smaller triangles, no relaxation steps
        changes.update(compact_triangles=0, relax_steps=(), scaled_poses=(), min_ranked=0)  # nor graspmatch.ranking's
    params = Params.preset(mode, **changes)
    tendon_model = load_tendon_model(cast(Any, params.tendons))
    seconds: dict[str, float] = {}
    note = progress or (lambda stage, frac: None)
    t0 = time.perf_counter()

    obj = resolve_object(mesh_or_path, units, up)
    n_jobs = resolve_jobs(jobs)
    grid_job = _grid_in_background(obj, params, n_jobs)
    reg = None
    if region is not None:
        reg = region if isinstance(region, Region) else load_region(region)
    db = (
        database
        if isinstance(database, Database)
        else load_database(None if database in (None, "builtin") else database)
    )
    hand = HandModel(db.hand_params())  # the records' own hand (issue 9: retargeted databases)
    mass, mass_source = (float(mass_kg), "option") if mass_kg is not None else object_mass(obj)
    task_obj = resolve_task(task, mass)
    task_name = str(task) if str(task) == "gravity" else str(Path(task).resolve())
    seconds["load"] = time.perf_counter() - t0

    # --- features and candidate poses
    note("features", 0.0)
    t = time.perf_counter()
    query = query_features(obj, reg, params)
    seconds["features"] = time.perf_counter() - t
    t = time.perf_counter()
    scores = match_scores(db, query, params)
    scores, n_dropped = _without_dropped_records(db, scores, params)
    seconds["match"] = time.perf_counter() - t
    from graspmatch.fallback import attempts, warn

    # --- align, prune, cluster, refine, evaluate
    skin = surface_samples(hand)
    t = time.perf_counter()
    # contacts are checked against the whole object's oriented points, triangles come from the region
    surface = query.surface
    index = index_points(query.points, params, surface=surface)
    seconds["index"] = time.perf_counter() - t
    com = obj.center_mass
    rho = torque_scale_from_vertices(np.asarray(obj.mesh.vertices), com)
    props = ObjectProperties(mass, mass_source, com, "mesh", rho, "mesh")
    obj_ref = ObjectRef(
        path=obj.path,
        name=obj.name,
        units=cast(Any, obj.units),
        up=cast(Any, obj.up),
        mass_kg=mass,
        center_of_mass=[float(x) for x in com],
        torque_scale_m=rho,
        region=None if reg is None else reg.model_dump(exclude_none=True),
    )
    ctx = _PoseContext(
        db=db,
        obj=obj,
        query=query,
        params=params,
        hand=hand,
        index=index,
        skin=skin,
        seed=seed,
        obj_ref=obj_ref,
        hand_ref=HandRef.of(hand.params),
        task_name=task_name,
        task_obj=task_obj,
        tendon_model=tendon_model,
        props=props,
        poses=poses,
        grid_job=grid_job,
    )
    candidates: list[dict[str, Any]] = []
    grasps: list[Grasp] = []
    stage_s = {"align": 0.0, "cluster": 0.0, "refine": 0.0, "quality": 0.0}

    def collect(work: tuple[dict[str, Any], list[Grasp], dict[str, float]]) -> None:
        candidates.append(work[0])
        grasps.extend(work[1])
        for k, v in work[2].items():
            stage_s[k] += v

    # graspmatch.fallback plans the attempts: the first `poses` candidates, then the extra poses
    # and the fallback steps, each decided by looking at the grasps found so far.  The first
    # `poses` are independent: in parallel (results in E^w order, the same for any number of
    # jobs); the rest `n_jobs` at a time, speculatively (_speculate: an attempt that one at a
    # time would not have been made is dropped, so the result is the same).
    later = _Later(warn)
    plan = later.counted(
        attempts(scores, db, params, poses, int(params.extra_poses or 0), grasps, hand.contact_names, later.say)
    )
    first = list(itertools.islice(plan, min(poses, len(scores))))
    with _PoseRunner(ctx, n_jobs) as runner:
        t_par = time.perf_counter()
        for k, work in enumerate(runner.run(first)):
            note(f"align {first[k].score.pose}", min((k + 1) / max(poses, 1), 1.0))
            collect(work)
        _as_wall_shares(stage_s, {}, t_par, min(n_jobs, len(first)))
        before, t_par = dict(stage_s), time.perf_counter()
        _speculate(runner, plan, later, grasps, hand.contact_names, n_jobs, collect, note)
        _as_wall_shares(stage_s, before, t_par, n_jobs)
        if params.min_ranked:  # graspmatch.ranking: on down the E^w ranking for a few ranked grasps
            from graspmatch.ranking import more_ranked

            for batch in more_ranked(scores, db, params, candidates, grasps, hand.contact_names):
                before, t_par = dict(stage_s), time.perf_counter()
                for work in runner.run(batch):
                    note(f"align {work[0]['pose']}", 1.0)
                    collect(work)
                _as_wall_shares(stage_s, before, t_par, min(n_jobs, len(batch)))
    seconds.update(stage_s)
    seconds["total"] = time.perf_counter() - t0
    note("done", 1.0)

    if not grasps:
        stages = _stage_summary(candidates)
        raise NoGraspError(f"no grasp survived alignment and pruning for {obj.name} ({stages})", candidates)
    if params.rank_sound_first:  # graspmatch.fallback.is_sound: sound grasps first, each by Q
        from graspmatch.fallback import is_sound

        ranked = sorted([g for g in grasps if _Q(g) > 0], key=lambda g: (not is_sound(g, hand.contact_names), -_Q(g)))
    else:
        ranked = sorted([g for g in grasps if _Q(g) > 0], key=lambda g: -_Q(g))
    if params.keep_record_approach or params.distinct_ranked or params.rank_record_up:  # graspmatch.ranking
        from graspmatch.fallback import is_sound
        from graspmatch.ranking import distinct_first, record_approach_first, record_up_order, turned_under

        sound_group = (lambda g: is_sound(g, hand.contact_names)) if params.rank_sound_first else None
        if params.rank_record_up:  # sound and holding first, each group by the record's turn against gravity
            ranked, sound_group = record_up_order(
                ranked, lambda g: is_sound(g, hand.contact_names), lambda g: db.record(g.pose), obj.up,
                float(params.record_up_tolerance_rad or 0.0),
            )  # fmt: skip
        if params.keep_record_approach:  # palm turned up under the object against the record's: behind
            ranked = record_approach_first(ranked, lambda g: turned_under(g, db.record(g.pose), obj.up), sound_group)
        if params.distinct_ranked:  # repeated placements behind the distinct ones
            ranked = distinct_first(ranked, sound_group)
    unranked: list[Grasp] = []
    if not params.rank_unsound or params.ranked_max_penetration_m is not None:  # graspmatch.ranking
        from graspmatch.fallback import is_sound
        from graspmatch.ranking import split_ranked

        ranked, unranked = split_ranked(
            ranked, lambda g: is_sound(g, hand.contact_names), params.ranked_max_penetration_m,
            sound_only=not params.rank_unsound,
        )  # fmt: skip
    rejected = [g for g in grasps if _Q(g) <= 0]
    if top is not None:
        ranked = ranked[:top]
    t = time.perf_counter()
    for g in ranked:
        assert g.quality is not None
        g.quality.epsilon = float(grasp_epsilon(g, props).epsilon)
    seconds["quality"] += time.perf_counter() - t
    seconds["total"] = time.perf_counter() - t0
    for r, g in enumerate(ranked, 1):
        g.rank = r
    parameters = params.as_dict()
    parameters.update(poses=poses, task=task_name, database=str(db.root), dropped_records_skipped=n_dropped)
    notes = synthesis_warnings(task_obj.wrenches, params.mu, [_Q(g) for g in ranked])
    if mass_source == MASS_FROM_SHEET:
        notes.insert(0, sheet_mass_warning(obj, mass))
    result = SynthesisResult(
        obj_ref.model_dump(mode="json"), ranked, rejected, candidates, parameters, seconds, obj.mesh, hand, notes,
        unranked=unranked, graspable=obj,
    )  # fmt: skip
    if simulate or rank == "sim":
        from graspmatch.simulate import simulate_result

        t = time.perf_counter()
        simulate_result(result, mass_kg=mass, mu=params.mu, rank=rank, progress=progress)
        seconds["simulate"] = time.perf_counter() - t
        seconds["total"] = time.perf_counter() - t0
    return result


def _stage_summary(candidates: list[dict[str, Any]], most: int = 10) -> str:
    """Each pose's best counts over its attempts (first tries, smaller triangles, relaxation
    steps), the first ``most`` poses, for the no-grasp error."""
    best: dict[str, tuple[int, int, int, int]] = {}
    for c in candidates:
        v0, a0, m0, n0 = best.get(c["pose"], (0, 0, 0, 0))
        best[c["pose"]] = (
            max(v0, int(c["alignments"])),
            max(a0, int(c["after_contact_check"])),
            max(m0, int(c["triangle_matches"])),
            n0 + 1,
        )
    parts = [
        f"{pose}: {m} triangle matches, {a} after the contact check, {v} after the collision check"
        + (f" (best of {n} attempts)" if n > 1 else "")
        for pose, (v, a, m, n) in list(best.items())[:most]
    ]
    if len(best) > most:
        parts.append(f"and {len(best) - most} more poses")
    return "; ".join(parts)


class _Later:
    """The fallback plan's messages, held until the attempt they come before is made: the plan
    (:func:`graspmatch.fallback.attempts`) says them as it goes, and :func:`_speculate` draws
    attempts before it knows they will be made."""

    def __init__(self, warn: Callable[[str], None]) -> None:
        self.warn = warn
        self.drawn = 0  # attempts drawn from the plan so far
        self.held: list[tuple[int, str]] = []  # (attempts drawn before it, message)

    def say(self, message: str) -> None:
        self.held.append((self.drawn, message))

    def counted(self, plan: Any) -> Any:
        for att in plan:
            self.drawn += 1
            yield att

    def release(self, upto: int) -> None:
        """Say the messages that come before attempt ``upto`` (0-based, all attempts drawn)."""
        while self.held and self.held[0][0] <= upto:
            self.warn(self.held.pop(0)[1])


def _speculate(
    runner: _PoseRunner,
    plan: Any,
    later: _Later,
    grasps: list[Grasp],
    contact_names: list[str],
    n_jobs: int,
    collect: Callable[[Any], None],
    note: Progress,
) -> None:
    """The attempts after the first poses, ``n_jobs`` at a time: each batch is drawn before its
    results are known, then taken in order while the plan would have gone on; the first attempt
    it would not have made ends the plan (it and the rest of its batch are dropped)."""
    from graspmatch.fallback import is_sound, stops_before

    index = later.drawn  # attempts drawn before this one
    while True:
        batch = list(itertools.islice(plan, max(1, n_jobs)))
        if not batch:
            break
        works = runner.run(batch)
        for att, work in zip(batch, works, strict=True):
            if stops_before(att, grasps, contact_names):
                return
            later.release(index)
            note(f"align {att.score.pose}", 1.0)
            collect(work)
            index += 1
    if not any(is_sound(g, contact_names) for g in grasps):
        later.release(index)  # the plan's closing message, when it ran to its end


def _as_wall_shares(stage_s: dict[str, float], before: dict[str, float], t0: float, n_jobs: int) -> None:
    """With workers, the stage seconds added since ``before`` become shares of the section's wall
    time (by worker time)."""
    if n_jobs <= 1:
        return
    added = {k: v - before.get(k, 0.0) for k, v in stage_s.items()}
    wall, busy = time.perf_counter() - t0, sum(added.values())
    for k in stage_s:
        stage_s[k] = before.get(k, 0.0) + (added[k] * wall / busy if busy > 0 else 0.0)


def _without_dropped_records(db: Database, scores: list[Any], params: Params) -> tuple[list[Any], int]:
    """The E^w ranking without the records that drop their own object in simulation
    (``Params.skip_dropped_records``, :mod:`graspmatch.database.held`), and how many were left out;
    unchanged when the database has no verdicts, or when every record drops its object."""
    if not params.skip_dropped_records:
        return scores, 0
    from graspmatch.database.held import load_held

    dropped = load_held(db).dropped()
    kept = [s for s in scores if s.pose not in dropped]
    if not dropped or not kept:
        return scores, 0
    return kept, len(scores) - len(kept)


@dataclass(eq=False)
class _PoseContext:
    """What every candidate pose's work reads (built once per query, shared by the workers)."""

    db: Database
    obj: GraspObject
    query: Any
    params: Params
    hand: HandModel
    index: Any
    skin: Any
    seed: int
    obj_ref: ObjectRef
    hand_ref: HandRef
    task_name: str
    task_obj: Any
    tendon_model: Any
    props: Any
    poses: int
    #: the distance grid being built in a child process (:func:`_grid_in_background`), or None
    grid_job: Any = None


def _grid_in_background(obj: GraspObject, params: Params, n_jobs: int) -> Any:
    """The distance grid the pose workers will share, built in a forked child while this process
    computes the features (ours; about 0.09 s for a 16k-face scan): a
    :class:`graspmatch._parallel.Forked`, or None where the grid is not needed or already built
    (only with workers, fast mode's link collisions and a closed mesh, as :class:`_PoseRunner`
    builds it)."""
    from graspmatch.export.distance_grid import cached_distance_grid, grid_arrays

    if n_jobs <= 1 or not forkable() or not _workers_share_grid(params, obj) or cached_distance_grid(obj) is not None:
        return None
    return Forked(lambda: grid_arrays(obj))


def _workers_share_grid(params: Params, obj: GraspObject) -> bool:
    """Whether the pose workers read the object's distance grid (fast mode's link collisions on a
    closed mesh), so that it is built once before they fork."""
    return bool(params.link_collision) and bool(getattr(obj, "watertight", False))


def _take_grid(ctx: _PoseContext) -> None:
    """The background grid (if any) kept as the object's grid, unless one was built meanwhile."""
    from graspmatch.export.distance_grid import cached_distance_grid, install_grid

    job, ctx.grid_job = ctx.grid_job, None
    if job is None:
        return
    if cached_distance_grid(ctx.obj) is None:
        install_grid(ctx.obj, job.result())
    else:
        job.discard()


#: A pose worker shares the k-means runs of a pose with at least this many alignments with a
#: helper process while a core is idle (ours: 9,000 alignments take 0.2-0.3 s to cluster).
SPLIT_CLUSTERING_MIN = 2000
#: ... and its prescreen's predictions when it has at least this many alignments (ours: up to
#: ``Params.prescreen_budget`` = 72 LPs of about 3 ms each).
SPLIT_PRESCREEN_MIN = 48

_CTX: _PoseContext | None = None  # the context the forked workers inherit
_CORES: IdleCores | None = None  # and the pool's busy count (long rounds and clusterings share idle cores)


@dataclass(eq=False)
class _PosePlan:
    """One attempt after alignment, clustering and the choice of representatives: what each of
    its clusters' refinements needs (picklable: the workers refine the clusters of every pose of
    a round, so that one pose with many clusters does not keep one process busy alone)."""

    att: Any
    entry: dict[str, Any]
    seconds: dict[str, float]
    #: per cluster: (j, 4, 4) the alignments to refine, the best predicted first
    starts: list[np.ndarray]
    #: per cluster: its size (1 when the pose was not clustered)
    sizes: list[int]


def _pose_work(att: Any) -> _PosePlan:
    assert _CTX is not None and _CORES is not None
    with _CORES.working():
        return _plan_pose(_CTX, att, _CORES)


def _indexed_pose_work(item: tuple[int, Any]) -> tuple[int, _PosePlan]:
    return item[0], _pose_work(item[1])


def _cluster_work(task: tuple[_PosePlan, int]) -> tuple[Grasp, float, float]:
    assert _CTX is not None and _CORES is not None
    with _CORES.working():
        return _cluster_grasp(_CTX, *task)


class _PoseRunner:
    """Runs attempts (:func:`_pose_grasps`) in order, in ``n_jobs`` forked processes kept for
    the whole synthesis (in this process when 1, or where fork is unavailable): for a batch,
    every attempt's plan (:func:`_plan_pose`), and each attempt's clusters
    (:func:`_cluster_grasp`) as soon as its plan is back; the same results as one process."""

    def __init__(self, ctx: _PoseContext, n_jobs: int) -> None:
        self.ctx = ctx
        self.n_jobs = n_jobs if forkable() else 1
        self._stack: ExitStack | None = None
        self._pool: Any = None

    def __enter__(self) -> _PoseRunner:
        return self

    def __exit__(self, *exc: object) -> None:
        global _CTX, _CORES
        if self.ctx.grid_job is not None:  # never forked: the grid still serves the GLB writer
            if exc[0] is None:
                _take_grid(self.ctx)
            else:
                self.ctx.grid_job.discard()
                self.ctx.grid_job = None
        if self._stack is not None:
            self._stack.close()
            self._stack = None
            self._pool = None
            _CTX, _CORES = None, None

    def _forked(self) -> Any:
        """The pool, forked on first use (after the shared structures are built)."""
        global _CTX, _CORES
        if self._pool is None:
            ctx = self.ctx
            ctx.obj.signed_distance(np.zeros((1, 3)))  # build the distance tree once, before forking
            if ctx.params.search == "indexed":  # and the fast search's sorted hub rows
                ctx.index.hub_rows(ctx.params.seed, ctx.params.align_max_hubs)
            if _workers_share_grid(ctx.params, ctx.obj):  # and the grid
                from graspmatch.export.distance_grid import distance_grid

                _take_grid(ctx)  # built meanwhile in a child process, when it was
                distance_grid(ctx.obj)
            _CTX, _CORES = ctx, IdleCores(self.n_jobs)
            self._stack = ExitStack()
            self._pool = self._stack.enter_context(forked_pool(self.n_jobs))
        return self._pool

    def run(self, items: list[Any]) -> list[tuple[dict[str, Any], list[Grasp], dict[str, float]]]:
        if self.n_jobs <= 1 or len(items) <= 1:
            return [_pose_grasps(self.ctx, it) for it in items]
        pool = self._forked()
        # each attempt's clusters are queued as soon as its plan is back, so a worker that
        # finishes the last plans early refines clusters meanwhile (the results are put in order)
        plans: list[Any] = [None] * len(items)
        clusters: list[list[Any]] = [[] for _ in items]
        for k, plan in pool.imap_unordered(_indexed_pose_work, list(enumerate(items)), chunksize=1):
            plans[k] = plan
            clusters[k] = [pool.apply_async(_cluster_work, ((plan, ci),)) for ci in range(len(plan.starts))]
        return [_assemble(plan, [c.get() for c in cs]) for plan, cs in zip(plans, clusters, strict=True)]


def _assemble(
    plan: _PosePlan, clusters: list[tuple[Grasp, float, float]]
) -> tuple[dict[str, Any], list[Grasp], dict[str, float]]:
    """The attempt's (candidates entry, grasps, seconds) from its plan and its clusters' grasps."""
    seconds = dict(plan.seconds)
    seconds["refine"] += sum(c[1] for c in clusters)
    seconds["quality"] += sum(c[2] for c in clusters)
    return plan.entry, [c[0] for c in clusters], seconds


def _pose_grasps(ctx: _PoseContext, att: Any) -> tuple[dict[str, Any], list[Grasp], dict[str, float]]:
    """Align, prune, cluster, refine and evaluate one attempt (a candidate pose with its
    parameters, :class:`graspmatch.fallback.Attempt`): (its candidates entry, its grasps, seconds
    per stage).  Depends only on the query and the attempt, not on other poses."""
    plan = _plan_pose(ctx, att)
    return _assemble(plan, [_cluster_grasp(ctx, plan, ci) for ci in range(len(plan.starts))])


def _plan_pose(ctx: _PoseContext, att: Any, cores: IdleCores | None = None) -> _PosePlan:
    """Align, prune and cluster one attempt, and choose each cluster's alignments to refine
    (``cores``: in a pool worker, the pool's idle-core count, for a long pruning round)."""
    from graspmatch.align import align_pose
    from graspmatch.cluster import cluster_rotations

    obj, query, params, hand, index, seed = ctx.obj, ctx.query, ctx.params, ctx.hand, ctx.index, ctx.seed
    score, rec, p_att = att.score, att.record, att.params  # p_att: this attempt's tolerances
    t = time.perf_counter()
    al = align_pose(
        rec, obj, query.points, query.features, p_att, hand=hand, surface=query.surface, index=index, cores=cores
    )
    seconds = {"align": time.perf_counter() - t, "cluster": 0.0, "refine": 0.0, "quality": 0.0}
    entry = {
        "pose": score.pose,
        "extra": att.extra,
        "E": score.E,
        "Ew": score.Ew,
        "triangles_tested": int(al.n_triangles_tested),
        "triangle_matches": int(al.n_triangle_matches),
        "after_contact_check": int(al.n_after_contact_check),
        "alignments": int(al.n_valid),
        "clusters": 0,
        "clustered": False,
        **({"relaxed": att.relaxed} if att.relaxed else {}),
        **({"fallback": att.fallback} if att.fallback else {}),
    }
    if al.n_valid == 0:
        return _PosePlan(att, entry, seconds, [], [])
    t = time.perf_counter()
    # Params.keyed_draws: draws keyed to each alignment's matched object triangle
    keys = tuple(np.asarray(al.object_triangles, dtype=np.int64).T) if params.keyed_draws else None
    cl = cluster_rotations(
        al.T_object_hand[:, :3, :3],
        seed=seed,
        max_k=params.max_clusters,
        min_to_cluster=params.min_alignments_to_cluster,
        keys=keys,
        among_partitions=bool(params.kl_among_partitions),
        map_runs=cores.map if cores is not None and al.n_valid >= SPLIT_CLUSTERING_MIN else None,
    )
    seconds["cluster"] = time.perf_counter() - t
    entry["clusters"] = int(cl.k) if cl.clustered else 0
    entry["clustered"] = bool(cl.clustered)
    rep_lists = [[int(a)] for a in cl.representatives]
    if cl.clustered and params.representatives == "quality":  # graspmatch.prescreen (fast mode)
        from graspmatch.prescreen import predicted_quality, quality_representatives

        t = time.perf_counter()
        p_hand = hand.contact_positions(rec.q, rec.contact_ids)  # the same for every alignment

        def predict(T_a: np.ndarray) -> float:
            return predicted_quality(
                hand, rec.q, rec.contact_ids, T_a, obj.distance_arrays, task=ctx.task_obj, tendons=ctx.tendon_model,
                center_of_mass=ctx.props.center_of_mass, mu=params.mu, distance_tol_m=p_att.contact_distance_tol_m,
                p_hand=p_hand,
            )  # fmt: skip

        rep_lists = quality_representatives(
            al.T_object_hand, cl.labels, cl.representatives, predict, budget=params.prescreen_budget, seed=seed,
            refine=params.prescreen_refine, keys=keys,
            map_predict=cores.map if cores is not None and al.n_valid >= SPLIT_PRESCREEN_MIN else None,
        )  # fmt: skip
        seconds["quality"] += time.perf_counter() - t
    starts = [np.asarray(al.T_object_hand[np.asarray(c, dtype=np.int64)]) for c in rep_lists]
    sizes = [int(cl.sizes[ci]) if cl.clustered else 1 for ci in range(len(rep_lists))]
    return _PosePlan(att, entry, seconds, starts, sizes)


def _cluster_grasp(ctx: _PoseContext, plan: _PosePlan, ci: int) -> tuple[Grasp, float, float]:
    """Refine and evaluate cluster ``ci`` of a planned attempt: its grasp (the better of its
    refined alignments, then settled), and the seconds of refinement and of quality."""
    from graspmatch.quality import evaluate
    from graspmatch.refine import refine_grasp, settle

    obj, params, hand, skin = ctx.obj, ctx.params, ctx.hand, ctx.skin
    att = plan.att
    score, rec, p_att = att.score, att.record, att.params
    sdf = obj.distance_arrays
    names = hand.contact_names
    bounds = None  # the far-point test's cap queries are spared where the distance grid decides
    if params.link_collision and params.link_sphere_depth == "far" and getattr(obj, "watertight", False):
        from graspmatch.export.distance_grid import distance_grid

        bounds = distance_grid(obj).bounds

    def refine_from(q0: np.ndarray, T0: np.ndarray) -> Any:
        return refine_grasp(
            hand,
            q0,
            T0,
            rec.contact_ids,
            sdf,
            skin_segment=skin.segment,
            skin_local=skin.local,
            params=p_att,
            optimise_wrist=bool(params.refine_wrist),
            link_collision=bool(params.link_collision),
            distance_bounds=bounds,
            fixed_iterations=params.refine_fixed_iterations,
            skin_hinge=bool(params.refine_skin_hinge),
            skin_margin_m=float(cast(float, params.refine_skin_margin_m)),  # set by the mode's preset
        )

    def grasp_of(ref: Any) -> Grasp:
        """The evaluated grasp of a refinement (Q; epsilon later, for the ranked grasps only:
        a 6-D hull each)."""
        q, T = ref.q, ref.T_object_hand
        P = apply_T(T, hand.contact_positions(q, rec.contact_ids))
        d, closest, normal = sdf(P)
        normal = outward_directions(P, d, closest, normal)  # not the closest face's: a tie at edges
        ok = np.abs(d) <= params.contact_achieved_m
        g = Grasp(
            object=ctx.obj_ref,
            hand=ctx.hand_ref,
            task=ctx.task_name,
            mu=params.mu,
            tendons=cast(Any, params.tendons),
            mode=params.mode,
            T_object_hand=np.asarray(T).tolist(),
            joint_angles=hand.angles_to_dict(q),
            contacts=[
                Contact(
                    id=int(i),
                    name=names[int(i)],
                    position=P[k].tolist(),
                    normal=normal[k].tolist(),
                    distance=float(d[k]),
                    achieved=bool(ok[k]),
                )
                for k, i in enumerate(rec.contact_ids)
            ],
            pose=score.pose,
            cluster=int(ci),
            cluster_size=plan.sizes[ci],
            contacts_achieved=int(ok.sum()),
            contacts_desired=len(rec.contact_ids),
            max_penetration_m=float(ref.max_penetration_m),
            match=Match(E=score.E, Ew=score.Ew),
            relaxed=att.relaxed,
            fallback=att.fallback,
        )
        ev = evaluate(
            g, obj, task=ctx.task_obj, tendons=ctx.tendon_model, hand=hand, properties=ctx.props, epsilon=False
        )
        alphas = [float(x) for x in ev.quality.alphas]
        g.quality = Quality(Q=float(ev.quality.Q), alphas=alphas, reason=ev.quality.reason)
        return g

    sound_names = names if params.rank_sound_first else None
    t_refine = t_quality = 0.0
    best_g: Grasp | None = None
    for T_start in plan.starts[ci]:
        t = time.perf_counter()
        ref = refine_from(rec.q, T_start)
        t_refine += time.perf_counter() - t
        t = time.perf_counter()
        g = grasp_of(ref)
        t_quality += time.perf_counter() - t
        if best_g is None or _better(g, best_g, sound_names):
            best_g = g
    assert best_g is not None
    if params.settle_rounds:  # refine.settle: deep grasps refined again, kept while as sound
        t = time.perf_counter()
        rounds = settle(
            refine_from, best_g.q, best_g.T, float(best_g.max_penetration_m or 0.0), int(params.settle_rounds),
            params.settle_above_m,
        )  # fmt: skip
        for ref in rounds:
            g = grasp_of(ref)
            if not _keeps_soundness(g, best_g, hand.contact_names):
                break
            best_g = g
        t_refine += time.perf_counter() - t  # its refinements and their evaluations
    return best_g, t_refine, t_quality


def _Q(g: Grasp) -> float:
    return g.quality.Q if g.quality is not None else 0.0


def _better(g: Grasp, than: Grasp, sound_names: list[str] | None) -> bool:
    """Whether ``g`` beats ``than`` as a cluster's grasp: sound first (when ``sound_names``,
    :func:`graspmatch.fallback.is_sound`), then a Q larger by more than a relative 1e-9 (so that
    last-bit differences keep the earlier, best predicted, one)."""
    if sound_names is not None:
        from graspmatch.fallback import is_sound

        a, b = is_sound(g, sound_names), is_sound(than, sound_names)
        if a != b:
            return a
    return _Q(g) > _Q(than) * (1.0 + 1e-9) if _Q(than) > 0 else _Q(g) > 0


def _keeps_soundness(g: Grasp, than: Grasp, contact_names: list[str]) -> bool:
    """Whether a settled grasp ``g`` may replace ``than`` (:func:`graspmatch.refine.settle`): Q > 0,
    sound when ``than`` was (:func:`graspmatch.fallback.is_sound`), and no fewer achieved contacts
    than the fewer of ``than``'s and the sound minimum (3)."""
    from graspmatch.fallback import SOUND_MIN_CONTACTS, is_sound

    if _Q(g) <= 0:
        return False
    if is_sound(than, contact_names) and not is_sound(g, contact_names):
        return False
    return g.contacts_achieved >= min(than.contacts_achieved, SOUND_MIN_CONTACTS)


@dataclass(eq=False)
class _OutputContext:
    """What writing every ranked grasp's GLB reads (shared by the forked workers)."""

    result: SynthesisResult
    folder: Path
    obj: GraspObject | None
    hand_geometry: str


_OUT: _OutputContext | None = None  # the context the forked writers inherit


def _grasp_output(ctx: _OutputContext, i: int) -> tuple[str, dict[str, Any]]:
    """Plan (when animated) and write the ``i``-th ranked grasp's GLB (1-based): (its file name,
    the fields it adds to the grasp's JSON)."""
    from graspmatch.export.animation import reach_and_grasp
    from graspmatch.export.gltf import write_grasp_glb
    from graspmatch.export.openxr import openxr_joints

    res = ctx.result
    g = res.grasps[i - 1]
    anim = reach_and_grasp(res.hand, g.q, g.T, ctx.obj) if ctx.obj is not None else None
    p = write_grasp_glb(
        ctx.folder / f"grasp_{i:02d}.glb",
        res.mesh,
        res.hand,
        g.q,
        g.T,
        g.contact_positions,
        contact_names=[c.name for c in g.touching()],
        hand_geometry=ctx.hand_geometry,  # type: ignore[arg-type]
        animation=anim,
    )
    extra: dict[str, Any] = {"openxr": openxr_joints(res.hand, g.q, g.T)}
    if anim is not None:
        extra["animation"] = anim.summary()
    return p.name, extra


def _grasp_output_work(i: int) -> tuple[str, dict[str, Any]]:
    assert _OUT is not None
    return _grasp_output(_OUT, i)


def _map_outputs(ctx: _OutputContext, n_jobs: int) -> list[tuple[str, dict[str, Any]]]:
    """:func:`_grasp_output` of every ranked grasp, in order, in ``n_jobs`` forked processes (in
    this process when 1, from a daemonic worker, or where fork is unavailable)."""
    items = list(range(1, len(ctx.result.grasps) + 1))
    if n_jobs <= 1 or len(items) <= 1 or not forkable():
        return [_grasp_output(ctx, i) for i in items]
    global _OUT
    if ctx.obj is not None:  # the distance tree, the grid and the skin's groups once, before forking
        from graspmatch.export.animation import _Checker

        ctx.obj.signed_distance(np.zeros((1, 3)))
        _Checker(ctx.result.hand, ctx.obj)
    _OUT = ctx
    try:
        with forked_pool(min(n_jobs, len(items))) as pool:
            return pool.map(_grasp_output_work, items, chunksize=1)
    finally:
        _OUT = None


def write_outputs(
    result: SynthesisResult,
    out: str | Path,
    *,
    hand_geometry: str = "skinned",
    animation: bool = False,
    jobs: int | None = 1,
) -> list[Path]:
    """Write ``grasps.json`` and ``grasp_NN.glb`` into ``out``; the mesh is copied beside them.

    ``hand_geometry`` (``skinned``/``rigid``) and ``animation`` (the ``reach_and_grasp``
    animation, its summary stored per grasp as ``animation``) are passed to the GLB writer; each
    grasp also gets its OpenXR hand joints (``openxr``, :mod:`graspmatch.export.openxr`).  The
    grasps' files are written by ``jobs`` processes (:func:`resolve_jobs`; default 1); the files
    do not depend on it (the animation planner's budget counts checks, not time).
    """
    import json

    d = Path(out)
    d.mkdir(parents=True, exist_ok=True)
    mesh_path = d / "object.ply"
    result.mesh.export(mesh_path)
    data = result.to_json()
    src = result.object["path"]
    data["object"] = {**data["object"], "path": mesh_path.name, "units": "m", "source_path": src}

    def moved(g: Grasp, **update: Any) -> Grasp:
        ref = g.object.model_copy(update={"path": mesh_path.name, "units": "m", "source_path": src})
        return g.model_copy(update={"object": ref, **update})

    obj = None
    if animation:
        obj = result.graspable
        if obj is None or obj.mesh is not result.mesh:
            obj = object_from_mesh(result.mesh, name=str(result.object.get("name") or "object"))
    ctx = _OutputContext(result, d, obj, hand_geometry)
    files = _map_outputs(ctx, resolve_jobs(jobs))
    written = [d / name for name, _ in files]
    data["grasps"] = [
        moved(g, glb=name, **extra).to_json() for g, (name, extra) in zip(result.grasps, files, strict=True)
    ]
    data["rejected"] = [moved(g).to_json() for g in result.rejected]
    data["unranked"] = [moved(g).to_json() for g in result.unranked]
    tmp = d / "grasps.json.tmp"
    tmp.write_text(json.dumps(data, indent=1) + "\n")
    tmp.replace(d / "grasps.json")
    return [d / "grasps.json", *written]
