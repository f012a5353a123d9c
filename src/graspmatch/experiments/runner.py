"""Run every experiment of the paper's Sec. VI on our data and collect the numbers and figures.

:func:`run_experiments` computes; :mod:`graspmatch.experiments.writeup` turns the collected
:class:`ExperimentResults` into ``report.md`` / ``report.html``.  Files written into ``out``:

* ``fig17_E.csv/.png``, ``fig18_Ew.csv/.png``: the 17 x 17 matrices of the database objects.
* ``fig19_whole_Ew.csv/.png``, ``fig20_partial_Ew.csv/.png`` (and the E CSVs): the new objects.
* ``real_E.csv``, ``real_Ew.csv``, ``real_*.png``: real meshes from ``../shared/data``.
* ``renders/*.png``: shaded grasps; ``fig21_*.png``, ``best_*.png``... montages of them.
* ``results.json``: every number of the report (deterministic for a seed);
  ``timings.json``: the measured seconds (these vary from run to run).
"""

from __future__ import annotations

import json
import os
import statistics
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from graspmatch.database.shapes import DATABASE_SHAPES, QUERY_SHAPES, SHAPES
from graspmatch.database.store import Database, load_database
from graspmatch.experiments import figures
from graspmatch.experiments.matrices import (
    MatchMatrix,
    MatrixQuery,
    database_queries,
    group_stats,
    pose_order,
    reorder,
    score_matrix,
)
from graspmatch.experiments.paper import PAPER_FIG21, PAPER_GROUPS
from graspmatch.experiments.synthesis import (
    PALM_FACING_COS,
    PinnedDatabase,
    QueryRun,
    R_world_object_for_palm,
    achieved_contacts,
    digits_touching,
    palm_normal_world,
    reevaluate,
    run_query,
)
from graspmatch.objects import GraspObject, load_object, object_from_mesh
from graspmatch.params import Params
from graspmatch.region import Region, region_from_dict

Progress = Callable[[str, float], None]

#: Real meshes of the paper's kinds: (file under the data folder, up axis, matching poses).
#: GRAB meshes come in arbitrary orientations; the up axis puts each on a table in its usual way
#: (bulb base down, bottle standing, mouse and phone lying on their backs / faces).
REAL_OBJECTS: tuple[tuple[str, str, tuple[str, ...]], ...] = (
    ("ycb/054_softball.ply", "+z", ("softball",)),
    ("ycb/055_baseball.ply", "+z", ("baseball",)),
    ("ycb/056_tennis_ball.ply", "+z", ("small_ball",)),
    ("ycb/057_racquetball.ply", "+z", ("small_ball",)),
    ("ycb/025_mug.ply", "+z", ("mug",)),
    ("ycb/002_master_chef_can.ply", "+z", ("sauce_jar", "milk_jar")),
    ("ycb/005_tomato_soup_can.ply", "+z", ("sauce_jar", "jelly_jar")),
    ("ycb/006_mustard_bottle.ply", "+z", ("coke_bottle", "water_bottle")),
    ("grab_objects/lightbulb.stl", "+x", ("light_bulb",)),
    ("grab_objects/waterbottle.stl", "+z", ("water_bottle", "coke_bottle")),
    ("grab_objects/mouse.stl", "+z", ("mouse",)),
    ("grab_objects/phone.stl", "+y", ("phone", "remote_control")),
)

#: What ``--quick`` keeps (a reduced run for the test suite).
QUICK_DATABASE_ROWS = ("softball", "mug", "cd_case", "phone")
QUICK_QUERIES = (("sander", False), ("sander", True))
QUICK_REAL = ("ycb/054_softball.ply", "grab_objects/mouse.stl")


@dataclass(frozen=True)
class ExperimentConfig:
    """What to run.

    Attributes:
        quick: the reduced run (4 database rows, the sander only, 2 real meshes, 2 poses).
        seed: seed of every random step.
        poses: candidate poses per query (Table II: 5).
        timing_repeats: synthesis runs per query and mode for the timing medians.
        data_dir: the shared data folder (None: not used, real meshes skipped).
        render_size: (width, height) of grasp renders [px].
    """

    quick: bool = False
    seed: int = 0
    poses: int = 5
    timing_repeats: int = 3
    data_dir: Path | None = None
    render_size: tuple[int, int] = (480, 360)
    #: a database of human grasps (``ycb-affordance`` or a folder) for the leave-one-object-out
    #: section (:mod:`graspmatch.experiments.human`); None: not run
    database: str | None = None
    #: worker processes for the independent queries (None or 0: every core; 1: none); the
    #: results do not depend on it
    jobs: int | None = None

    @classmethod
    def make(cls, quick: bool = False, seed: int = 0, data_dir: Path | None = None,
             database: str | None = None, jobs: int | None = None) -> ExperimentConfig:
        if quick:
            return cls(True, seed, poses=2, timing_repeats=1, data_dir=data_dir, render_size=(320, 240),
                       database=database, jobs=jobs)
        return cls(False, seed, data_dir=data_dir, database=database, jobs=jobs)


@dataclass
class ExperimentResults:
    """Everything the report needs (numbers JSON-ready; figures as paths relative to ``out``)."""

    config: ExperimentConfig
    out: Path
    results: dict[str, Any] = field(default_factory=dict)
    timings: dict[str, Any] = field(default_factory=dict)
    figures: dict[str, Any] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)


def find_data_dir(explicit: str | Path | None = None) -> Path | None:
    """The shared data folder: ``explicit``, ``$GRASPMATCH_DATA``, ``../shared/data`` from the
    working directory, or ``../shared/data`` beside the source checkout; None if none exists."""
    cands: list[Path] = []
    if explicit is not None:
        return Path(explicit) if Path(explicit).is_dir() else None
    if os.environ.get("GRASPMATCH_DATA"):
        cands.append(Path(os.environ["GRASPMATCH_DATA"]))
    cands.append(Path.cwd() / ".." / "shared" / "data")
    cands.append(Path(__file__).resolve().parents[4] / "shared" / "data")
    for c in cands:
        if c.is_dir():
            return c.resolve()
    return None


def _query_region(name: str, partial: bool) -> Region | None:
    return region_from_dict(SHAPES[name].region, f"highlighted part of {name}") if partial else None


def _query_label(key: tuple[str, bool]) -> str:
    return f"{SHAPES[key[0]].label} ({'partial' if key[1] else 'whole'})"


def run_experiments(
    out: str | Path,
    config: ExperimentConfig = ExperimentConfig(),
    progress: Progress | None = None,
) -> ExperimentResults:
    """Run the experiments of Sec. VI (see the module docstring) and write their files."""
    note = progress or (lambda stage, frac: None)
    t_start = time.perf_counter()
    out = Path(out)
    (out / "renders").mkdir(parents=True, exist_ok=True)
    R = ExperimentResults(config, out)
    params = Params(seed=config.seed)
    figs = figures.FigureQueue()  # the renders, drawn together before the report
    can_render, why_not = figures.render_backend()
    R.results["render_backend"] = why_not if can_render else None
    if not can_render:
        R.notes.append(f"Renders skipped: {why_not}")

    note("database features", 0.0)
    db = load_database()
    db.pose_features(params)
    cols = pose_order(db)
    R.results["contacts_per_pose"] = {r.name: len(r.contact_ids) for r in db.records}
    objects = {s.name: object_from_mesh(s.build(), name=s.name, units="m", up="+z") for s in QUERY_SHAPES}

    # ------------------------------------------------------------ Fig. 17, 18
    note("Fig. 17/18: database matrices", 0.05)
    names = QUICK_DATABASE_ROWS if config.quick else None
    M_db = reorder(score_matrix(db, database_queries(db, names), params), cols)
    _matrix_outputs(R, "database", M_db, "fig17_E", "fig18_Ew", "Fig. 17: E", "Fig. 18: E^w")
    groups = []
    for group in PAPER_GROUPS:
        members = [DATABASE_SHAPES[i - 1].name for i in group]
        labels = [f"{i}-{DATABASE_SHAPES[i - 1].label}" for i in group]
        if config.quick and not set(members) & set(QUICK_DATABASE_ROWS):
            continue
        groups.append({key: group_stats(M_db, key, members, labels).__dict__ for key in ("E", "Ew")})
    R.results["groups"] = groups

    # ------------------------------------------------------------ Fig. 19, 20
    note("Fig. 19/20: new objects", 0.15)
    qnames = sorted({k[0] for k in QUICK_QUERIES}) if config.quick else [s.name for s in QUERY_SHAPES]
    for partial, stem, title in ((False, "fig19_whole", "Fig. 19: new objects, whole"),
                                 (True, "fig20_partial", "Fig. 20: new objects, highlighted part")):
        qs = [MatrixQuery(f"{SHAPES[n].label}{' (part)' if partial else ''}", objects[n], _query_region(n, partial))
              for n in qnames]
        M = reorder(score_matrix(db, qs, params), cols)
        M.write_csv(out / f"{stem}_E.csv", "E")
        M.write_csv(out / f"{stem}_Ew.csv", "Ew")
        figures.heatmap(M, "Ew", out / f"{stem}_Ew.png", f"{title} (E^w)")
        R.figures[stem] = f"{stem}_Ew.png"
        near = []
        for r in range(len(M.rows)):
            row = M.Ew[r]
            near.append({"object": M.rows[r], "best5": M.best("Ew", r, 5),
                         "near_best_1.5x": int((row <= 1.5 * row.min()).sum()),
                         "best_Ew_mm": float(row.min() * 1000), "second_over_best": float(np.sort(row)[1] / row.min())})
        R.results[stem] = {"matrix": M.as_dict(), "rows": near}

    # ------------------------------------------------------------ Table II and timings
    keys = list(QUICK_QUERIES) if config.quick else [(n, p) for n in qnames for p in (False, True)]
    runs: dict[tuple[str, str, bool], QueryRun] = {}
    times: dict[str, dict[str, list[float]]] = {}
    # warm-up outside the timings: imports, HiGHS, first KD-trees
    run_query(keys[0], objects[keys[0][0]], _query_region(*keys[0]), db=db, mode="fast", poses=1, seed=config.seed)
    items = [(key, mode, rep) for key in keys for mode in ("fast", "paper") for rep in range(config.timing_repeats)]
    samples: dict[tuple[tuple[str, bool], str], list[float]] = {}
    for k, ((key, mode, rep), run) in enumerate(
        zip(items, _map_queries(_table2_query, items, objects, db, config), strict=True)
    ):
        note(f"Table II: {_query_label(key)}, {mode} mode", 0.25 + 0.35 * (k + 1) / len(items))
        samples.setdefault((key, mode), []).append(run if isinstance(run, float) else run.seconds)
        if rep == 0:
            assert not isinstance(run, float)
            runs[(mode, key[0], key[1])] = run
    for key in keys:
        for mode in ("fast", "paper"):
            times.setdefault(_query_label(key), {})[mode] = samples[(key, mode)]
    R.results["table2"] = {f"{m}|{k0}|{int(k1)}": r.summary() for (m, k0, k1), r in runs.items()}
    R.timings["per_query"] = {
        q: {m: {"median_s": statistics.median(v), "samples_s": v} for m, v in d.items()} for q, d in times.items()
    }
    R.timings["stages"] = {f"{m}|{k0}|{int(k1)}": r.stage_seconds for (m, k0, k1), r in runs.items()}

    # ------------------------------------------------------------ tendon variants (one query)
    key = keys[0]
    other = run_query(key, objects[key[0]], _query_region(*key), db=db, mode="fast", poses=config.poses,
                      seed=config.seed, tendons="paper")
    base = runs[("fast", key[0], key[1])]
    R.results["tendons"] = {
        "query": _query_label(key), "mode": "fast",
        "anatomical": {"best_Q": base.best_Q(), "positive": len(base.grasps), "candidates": base.n_candidates()},
        "paper": {"best_Q": other.best_Q(), "positive": len(other.grasps), "candidates": other.n_candidates()},
    }

    # ------------------------------------------------------------ Fig. 21
    note("Fig. 21: cluster representatives", 0.62)
    fig21 = []
    for name, partial, pose, paper_k in PAPER_FIG21:
        key = (name, partial)
        if key not in keys:
            continue
        pinned = run_query(key, objects[name], _query_region(*key), db=PinnedDatabase(db, [pose], params),
                           mode="fast", poses=1, seed=config.seed)
        entry: dict[str, Any] = {"query": _query_label(key), "paper_pose": pose, "paper_clusters": paper_k,
                                 "pinned": pinned.summary(), "shown": None}
        shown = pinned if pinned.all_grasps else None
        if shown is None:  # our own candidate pose with the most clusters (then alignments)
            fast = runs[("fast", key[0], key[1])]
            order = [c["pose"] for c in fast.candidates]
            usable = [c for c in fast.candidates if c["alignments"] > 0]
            if usable:
                sub = max(usable, key=lambda c: (c["clustered"], c["clusters"], c["alignments"],
                                                 -order.index(c["pose"])))
                shown = run_query(key, objects[name], _query_region(*key),
                                  db=PinnedDatabase(db, [sub["pose"]], params), mode="fast", poses=1, seed=config.seed)
        if shown is not None:
            entry["shown"] = shown.summary()
            if can_render:
                paths = []
                clustered = bool(shown.candidates[0]["clustered"])
                n = len(shown.all_grasps)
                for i, g in enumerate(shown.all_grasps[:8]):
                    what = "cluster" if clustered else "alignment"
                    cap = f"{g['pose']} {what} {g['cluster'] + 1} of {n}  Q={g['quality']['Q']:.3g}"
                    png = out / "renders" / f"fig21_{name}_{int(partial)}_{i}.png"
                    paths.append(figs.grasp(shown.result, g, png, cap, config.render_size))
                stem = f"fig21_{name}_{'partial' if partial else 'whole'}.png"
                figs.montage(paths, out / stem, 4, f"{_query_label(key)}: {shown.candidates[0]['pose']} pose, "
                                f"{n} {'cluster representative' if clustered else 'alignment'}(s)")
                entry["figure"] = stem
        fig21.append(entry)
    R.results["fig21"] = fig21

    # ------------------------------------------------------------ Sec. VI-D
    note("Sec. VI-D: task quality", 0.7)
    best = []
    for key in keys:
        for mode in ("fast", "paper"):
            run = runs[(mode, key[0], key[1])]
            top = run.grasps[0] if run.grasps else None
            best.append({"query": _query_label(key), "object": key[0], "partial": key[1], "mode": mode,
                         "tendons": run.tendons, "best_Q": run.best_Q(), "best_pose": top["pose"] if top else None,
                         "positive": len(run.grasps), "rejected": len(run.rejected),
                         "mass_kg": run.result.object["mass_kg"] if run.result else None,
                         "pose_mean_Q": {p: float(np.mean(v)) for p, v in run.pose_Q().items()},
                         "top3": [{"pose": g["pose"], "Q": g["quality"]["Q"], "digits": digits_touching(g)}
                                  for g in run.grasps[:3]]})
        if can_render:
            run = runs[("fast", key[0], key[1])]
            paths = [figs.grasp(run.result, g, out / "renders" / f"best_{key[0]}_{int(key[1])}_{i}.png",
                                          f"#{g['rank']} {g['pose']} Q={g['quality']['Q']:.3g}", config.render_size)
                     for i, g in enumerate(run.grasps[:3])]
            if paths:
                stem = f"best_{key[0]}_{'partial' if key[1] else 'whole'}.png"
                figs.montage(paths, out / stem, 3, f"Best grasps, {_query_label(key)} (fast mode)")
                R.figures[f"best|{key[0]}|{int(key[1])}"] = stem
    R.results["best"] = best

    # palm up versus palm down (Fig. 27): the same grasps, object turned so the palm faces up / down
    flips = []
    observed: dict[str, list[float]] = {"up": [], "down": [], "side": []}
    for key in keys:
        run = runs[("fast", key[0], key[1])]
        if run.result is None:
            continue
        obj = objects[key[0]]
        for g in run.all_grasps:
            palm_n = palm_normal_world(g, obj.R_world_object)
            facing = "up" if palm_n[2] > PALM_FACING_COS else "down" if palm_n[2] < -PALM_FACING_COS else "side"
            observed[facing].append(float(g["quality"]["Q"]))
        for g in run.grasps[:3]:
            up = reevaluate(run.result, g, obj=obj, R_world_object=R_world_object_for_palm(g, True))
            down = reevaluate(run.result, g, obj=obj, R_world_object=R_world_object_for_palm(g, False))
            flips.append({"query": _query_label(key), "pose": g["pose"], "rank": g["rank"], "Q": g["quality"]["Q"],
                          "Q_palm_up": up.Q, "Q_palm_down": down.Q, "digits": digits_touching(g)})
    R.results["palm"] = {"flips": flips,
                         "observed": {k: {"n": len(v), "mean_Q": float(np.mean(v)) if v else None,
                                          "positive": int(sum(q > 0 for q in v))} for k, v in observed.items()}}
    if can_render and flips:
        # illustrate with the flip of the largest palm-up advantage (both orientations hold)
        both = [f for f in flips if f["Q_palm_down"] > 0] or flips
        pick = max(both, key=lambda f: f["Q_palm_up"] / max(f["Q_palm_down"], 1e-9))
        key = next(k for k in keys if _query_label(k) == pick["query"])
        run = runs[("fast", key[0], key[1])]
        g = next(x for x in run.grasps if x["rank"] == pick["rank"])
        paths = [figs.grasp(run.result, g, out / "renders" / f"palm_{w}.png",
                                      f"palm {w}: {g['pose']} Q={pick['Q_palm_' + w]:.3g}", config.render_size,
                                      R_world_object=R_world_object_for_palm(g, w == "up"))
                 for w in ("up", "down")]
        figs.montage(paths, out / "fig27_palm.png", 2, f"{pick['query']}, #{pick['rank']} {pick['pose']}: "
                        "the same grasp palm up / palm down")
        R.figures["palm"] = "fig27_palm.png"
        R.results["palm"]["figure_example"] = pick

    # Q = 0 screening (Fig. 26): rejected grasps, their reasons, and a positive sibling
    screened = []
    for key in keys:
        for mode in ("fast", "paper"):
            run = runs[(mode, key[0], key[1])]
            for g in run.rejected:
                sib = next((x for x in run.grasps if x["pose"] == g["pose"]), None)
                screened.append({"query": _query_label(key), "mode": mode, "pose": g["pose"], "cluster": g["cluster"],
                                 "reason": g["quality"]["reason"], "digits": digits_touching(g),
                                 "contacts": [c["name"] for c in g["contacts"] if c["achieved"]],
                                 "sibling": None if sib is None else {"rank": sib["rank"], "Q": sib["quality"]["Q"],
                                                                      "digits": digits_touching(sib)}})
    R.results["screened"] = screened

    def lost_digits(s: dict[str, Any]) -> int:
        return len(set(s["sibling"]["digits"]) - set(s["digits"])) if s["sibling"] else -1

    def contrast(s: dict[str, Any]) -> tuple[int, bool, float]:
        return lost_digits(s), s["mode"] == "fast", s["sibling"]["Q"] if s["sibling"] else 0.0

    example = max(screened, key=contrast, default=None)
    R.results["screened_example"] = example
    if can_render and example is not None:
        key = next(k for k in keys if _query_label(k) == example["query"])
        run = runs[(example["mode"], key[0], key[1])]
        g0 = next(g for g in run.rejected if g["pose"] == example["pose"] and g["cluster"] == example["cluster"])
        pics = [(g0, f"{g0['pose']} Q=0 ({'+'.join(example['digits'])})")]
        if example["sibling"] is not None:
            g1 = next(g for g in run.grasps if g["rank"] == example["sibling"]["rank"])
            pics.append((g1, f"{g1['pose']} Q={g1['quality']['Q']:.3g} ({'+'.join(digits_touching(g1))})"))
        paths = [figs.grasp(run.result, g, out / "renders" / f"fig26_screened_{i}.png", cap,
                                      config.render_size) for i, (g, cap) in enumerate(pics)]
        figs.montage(paths, out / "fig26_screened.png", 2, f"{example['query']} ({example['mode']} mode): "
                        "screened out by Q = 0 (left), same pose kept (right)")
        R.figures["screened"] = "fig26_screened.png"
    # the thumb's part (Fig. 26): ranked grasps with a thumb contact, re-evaluated without it
    ablation = []
    for key in keys:
        run = runs[("fast", key[0], key[1])]
        if run.result is None:  # no result, no grasps
            continue
        for g in run.grasps[:3]:
            if "thumb" in digits_touching(g):
                r_no = reevaluate(run.result, g, obj=objects[key[0]], drop=lambda n: n.startswith("thumb"))
                ablation.append({"query": _query_label(key), "key": [key[0], key[1]], "pose": g["pose"],
                                 "rank": g["rank"], "Q": g["quality"]["Q"], "Q_without_thumb": r_no.Q,
                                 "reason": r_no.reason,
                                 "thumb_contacts": [n for n in achieved_contacts(g) if n.startswith("thumb")]})
    R.results["thumb_ablation"] = ablation
    zero = [a for a in ablation if a["Q_without_thumb"] == 0.0]
    thumb_pick = max(zero, key=lambda a: (a["pose"] == "softball", a["Q"]), default=None)
    R.results["thumb_example"] = thumb_pick
    if can_render and thumb_pick is not None:
        run = runs[("fast", thumb_pick["key"][0], thumb_pick["key"][1])]
        g = next(x for x in run.grasps if x["rank"] == thumb_pick["rank"])
        g_no = {**g, "contacts": [{**c, "achieved": c["achieved"] and not c["name"].startswith("thumb")}
                                  for c in g["contacts"]]}
        paths = [figs.grasp(run.result, g_no, out / "renders" / "fig26_thumb_0.png",
                                      f"{g['pose']} without thumb contacts Q=0", config.render_size),
                 figs.grasp(run.result, g, out / "renders" / "fig26_thumb_1.png",
                                      f"{g['pose']} with thumb Q={g['quality']['Q']:.3g}", config.render_size)]
        figs.montage(paths, out / "fig26_thumb.png", 2,
                        f"{thumb_pick['query']}, #{thumb_pick['rank']} {thumb_pick['pose']}: "
                        "contacts on one side (left) vs an extra thumb contact (right)")
        R.figures["thumb"] = "fig26_thumb.png"

    # ------------------------------------------------------------ real meshes
    note("real meshes", 0.8)
    real_results = _real_meshes(R, db, cols, params, figs if can_render else None, note)
    if config.database is not None:
        from graspmatch.experiments.human import evaluate_human_database

        R.results["human"] = evaluate_human_database(config.database, data_dir=config.data_dir, seed=config.seed,
                                                     poses=config.poses, progress=note, jobs=config.jobs)

    # ------------------------------------------------------------ physical validation (MuJoCo)
    note("physical validation (MuJoCo)", 0.9)
    from graspmatch.experiments.simulation import experiment_section

    R.results["simulation"], R.timings["simulation"] = experiment_section(
        config.data_dir, config.quick, config.seed, jobs=config.jobs, synthesized=real_results
    )

    note("renders", 0.95)
    t_draw = time.perf_counter()
    figs.draw(config.jobs)
    R.timings["renders_s"] = time.perf_counter() - t_draw
    R.timings["total_s"] = time.perf_counter() - t_start
    note("report", 0.97)
    (out / "results.json").write_text(json.dumps(_jsonable(R.results), indent=1) + "\n")
    (out / "timings.json").write_text(json.dumps(_jsonable(R.timings), indent=1) + "\n")
    from graspmatch.experiments.writeup import build_report

    build_report(R).write(out)
    R.timings["total_s"] = time.perf_counter() - t_start
    (out / "timings.json").write_text(json.dumps(_jsonable(R.timings), indent=1) + "\n")
    note("done", 1.0)
    return R


@dataclass(eq=False)
class _QueryContext:
    """What the forked query workers read (inherited, not pickled)."""

    objects: dict[str, GraspObject]
    db: Database
    config: ExperimentConfig
    jobs: int | None


_QCTX: _QueryContext | None = None


def _table2_query(item: tuple[tuple[str, bool], str, int]) -> QueryRun | float:
    """One Table II synthesis: the run for the first repeat, only its seconds for the others."""
    assert _QCTX is not None
    key, mode, rep = item
    c = _QCTX
    run = run_query(key, c.objects[key[0]], _query_region(*key), db=c.db, mode=mode, poses=c.config.poses,
                    seed=c.config.seed, jobs=c.jobs)
    return run if rep == 0 else run.seconds


def _real_query(item: tuple[str, GraspObject]) -> QueryRun:
    assert _QCTX is not None
    f, o = item
    c = _QCTX
    return run_query((f, False), o, None, db=c.db, mode="fast", poses=c.config.poses, seed=c.config.seed, jobs=c.jobs)


def _map_queries(fn: Callable[[Any], Any], items: list[Any], objects: dict[str, GraspObject], db: Database,
                 config: ExperimentConfig) -> list[Any]:
    """``fn`` over the items in order, in ``config.jobs`` forked processes (each synthesis then
    runs in one process; in this process, with the synthesis's own workers, when 1).  Each
    query's result depends only on the query, so nothing but the seconds depends on the jobs."""
    import multiprocessing as mp

    from graspmatch._parallel import forked_pool
    from graspmatch.pipeline import resolve_jobs

    global _QCTX
    n_jobs = min(resolve_jobs(config.jobs), len(items))
    if "fork" not in mp.get_all_start_methods():
        n_jobs = 1
    _QCTX = _QueryContext(objects, db, config, 1 if n_jobs > 1 else config.jobs)
    try:
        if n_jobs <= 1:
            return [fn(it) for it in items]
        with forked_pool(n_jobs) as pool:
            return pool.map(fn, items, chunksize=1)
    finally:
        _QCTX = None


def _matrix_outputs(R: ExperimentResults, name: str, M: MatchMatrix, stem_E: str, stem_Ew: str,
                    title_E: str, title_Ew: str) -> None:
    for key, stem, title in (("E", stem_E, title_E), ("Ew", stem_Ew, title_Ew)):
        M.write_csv(R.out / f"{stem}.csv", key)
        t1, t3 = M.top_k(key, 1), M.top_k(key, 3)
        figures.heatmap(M, key, R.out / f"{stem}.png", f"{title} (own pose top-1 {t1}/{len(M.rows)}, top-3 {t3})")
        R.figures[stem] = f"{stem}.png"
    R.results[name] = {
        "matrix": M.as_dict(),
        "counts": {k: {"top1": M.top_k(k, 1), "top3": M.top_k(k, 3), "rows": len(M.rows),
                       "mean_rank": float(np.mean(M.own_ranks(k)))} for k in ("E", "Ew")},
        "best3": {M.rows[r]: M.best("Ew", r, 3) for r in range(len(M.rows))},
    }


def _real_meshes(R: ExperimentResults, db: Database, cols: list[str], params: Params,
                 figs: figures.FigureQueue | None, note: Progress) -> dict[tuple[str, str], Any]:
    """The real-mesh section (its renders queued in ``figs``, none when None); returns its
    fast-mode syntheses by (mesh file, "fast") for the MuJoCo section, when they are the calls it
    makes (the built-in database, its seed, 5 poses)."""
    cfg = R.config
    data = cfg.data_dir
    if data is None or not Path(data).is_dir():
        R.results["real"] = {"skipped": "the shared data folder (../shared/data) is absent; real meshes not run"}
        return {}
    chosen = [r for r in REAL_OBJECTS if not cfg.quick or r[0] in QUICK_REAL]
    missing = [f for f, _, _ in chosen if not (Path(data) / f).is_file()]
    chosen = [r for r in chosen if r[0] not in missing]
    if not chosen:
        R.results["real"] = {"skipped": f"none of the real meshes is in {data}"}
        return {}
    objs: list[tuple[str, GraspObject, tuple[str, ...]]] = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for f, up, kinds in chosen:
            objs.append((f, load_object(Path(data) / f, units="m", up=up, name=Path(f).stem), kinds))
    M = reorder(score_matrix(db, [MatrixQuery(f.rsplit(".", 1)[0], o, None, k) for f, o, k in objs], params), cols)
    _matrix_outputs(R, "real_matrix", M, "real_E", "real_Ew", "Real meshes: E", "Real meshes: E^w")
    grasps: list[dict[str, Any]] = []
    real_runs = _map_queries(_real_query, [(f, o) for f, o, _ in objs], {}, db, cfg)
    for i, ((f, o, kinds), run) in enumerate(zip(objs, real_runs, strict=True)):
        note(f"real meshes: {f}", 0.8 + 0.15 * i / len(objs))
        top = run.grasps[0] if run.grasps else None
        R.timings.setdefault("real_s", {})[f] = run.seconds
        entry: dict[str, Any] = {"file": f, "up": o.up, "kinds": list(kinds),
                 "mass_kg": run.result.object["mass_kg"] if run.result else None,
                 "candidates": [(c["pose"], c["alignments"], c["clusters"] if c["clustered"] else None)
                                for c in run.candidates],
                 "best_Q": run.best_Q(), "best_pose": top["pose"] if top else None,
                 "positive": len(run.grasps), "rejected": len(run.rejected), "error": run.error,
                 "best_of_kind_Q": max((g["quality"]["Q"] for g in run.grasps if g["pose"] in kinds), default=None)}
        if figs is not None and top is not None:
            stem = f"renders/real_{Path(f).stem}.png"
            figs.grasp(run.result, top, R.out / stem, f"{Path(f).stem}: {top['pose']} Q={top['quality']['Q']:.3g}",
                       cfg.render_size, R_world_object=o.R_world_object)
            entry["figure"] = stem
        grasps.append(entry)
    R.results["real"] = {"data_dir": str(data), "missing": missing, "grasps": grasps}
    if figs is not None:
        paths = [R.out / g["figure"] for g in grasps if "figure" in g]
        if paths:
            figs.montage(paths, R.out / "real_best.png", 4, "Best grasp per real mesh (fast mode)")
            R.figures["real_best"] = "real_best.png"
    if cfg.poses != 5:  # the MuJoCo section synthesises with synthesize's defaults (5 poses)
        return {}
    return {(f, "fast"): run.result for (f, _, _), run in zip(objs, real_runs, strict=True) if run.result is not None}


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.floating):
        return float(x)
    if isinstance(x, Path):
        return str(x)
    return x


__all__ = ["REAL_OBJECTS", "ExperimentConfig", "ExperimentResults", "find_data_dir", "run_experiments"]
