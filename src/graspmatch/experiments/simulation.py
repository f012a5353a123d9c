"""Physical validation on real meshes: do the synthesised grasps hold the object in MuJoCo?

For each mesh (YCB scans and GRAB objects from ``../shared/data``, whole object, default options,
built-in database) and each mode (fast, paper), one synthesis with ``simulate=True``: every ranked
grasp is simulated once with the fixed protocol of :mod:`graspmatch.simulate`.  From that one run:

* **rank 1**: the grasp grasps.json ranks first, as a user gets it (fast mode orders its sound
  grasps by the record's turn against gravity, :mod:`graspmatch.ranking`; paper mode by Q): held
  under gravity (world -z) and its held directions (of 6);
* **by Q** (the paper's order, paper mode's rank 1): the same for the grasp with the largest Q; also the fraction of
  all ranked grasps held;
* **by simulation** (``--rank sim``: held directions, then held, then Q): the same for the top
  grasp of that order (the same simulations, re-ordered: no second run).

Human grasps are the reference (:func:`run_human_reference`): the YCB-Affordance grasps of the
same YCB meshes, retargeted onto our hand by ``graspmatch db import ycb-affordance`` (each record's
joint angles, wrist pose and hand size), simulated with the same protocol, mass (volume x 500
kg/m^3) and mu.  The GRAB objects have no human grasps in that data set.  Without the imported
database the section says so.

:func:`run_simulation` computes (used by ``graspmatch experiments`` and
``benchmarks/bench_simulate.py``); :func:`write_section` adds the report section.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

Progress = Callable[[str, float], None]

#: Meshes of the measurement: (file under the data folder, up axis).  The 12 of
#: :data:`graspmatch.experiments.runner.REAL_OBJECTS` plus three more YCB objects, so that 11
#: YCB scans and 4 GRAB objects are measured.
SIM_OBJECTS: tuple[tuple[str, str], ...] = (
    ("ycb/054_softball.ply", "+z"),
    ("ycb/055_baseball.ply", "+z"),
    ("ycb/056_tennis_ball.ply", "+z"),
    ("ycb/057_racquetball.ply", "+z"),
    ("ycb/025_mug.ply", "+z"),
    ("ycb/002_master_chef_can.ply", "+z"),
    ("ycb/005_tomato_soup_can.ply", "+z"),
    ("ycb/006_mustard_bottle.ply", "+z"),
    ("ycb/010_potted_meat_can.ply", "+z"),
    ("ycb/013_apple.ply", "+z"),
    ("ycb/061_foam_brick.ply", "+z"),
    ("grab_objects/lightbulb.stl", "+x"),
    ("grab_objects/waterbottle.stl", "+z"),
    ("grab_objects/mouse.stl", "+z"),
    ("grab_objects/phone.stl", "+y"),
)
#: What the quick run keeps.
QUICK_SIM_OBJECTS = ("ycb/055_baseball.ply", "grab_objects/mouse.stl")
#: The named human-grasp database the reference row reads (``graspmatch db import ycb-affordance``).
HUMAN_DATABASE = "ycb-affordance"


def _top(grasps: list[dict[str, Any]], key: Callable[[dict[str, Any]], Any]) -> dict[str, Any] | None:
    return min(grasps, key=key) if grasps else None


def _simulate_row(
    f: str, up: str, mode: str, data: Path, seed: int, jobs: int | None, done: Any = None
) -> dict[str, Any]:
    """One row of :func:`run_simulation`: synthesise and simulate one mesh in one mode; ``done``:
    that synthesis already made (the same call, e.g. by the experiments' real-mesh section), then
    only simulated (a copy)."""
    from graspmatch.errors import GraspmatchError
    from graspmatch.objects import load_object
    from graspmatch.pipeline import synthesize
    from graspmatch.simulate import grasp_field, grasp_Q, sim_sort_key, simulate_result

    row: dict[str, Any] = {"file": f, "mode": mode, "error": None}
    t0 = time.perf_counter()
    if done is not None:
        import pickle

        res = pickle.loads(pickle.dumps(done))  # the caller's result stays as it was
        t = time.perf_counter()
        simulate_result(res, mu=float(res.parameters["mu"]), rank="q")  # as synthesize(simulate=True)
        res.seconds["simulate"] = time.perf_counter() - t
        res.seconds["total"] = res.seconds.get("total", 0.0) + res.seconds["simulate"]
    else:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            obj = load_object(data / f, units="m", up=up, name=Path(f).stem)
            try:
                res = synthesize(obj, mode=mode, seed=seed, simulate=True, jobs=jobs)
            except GraspmatchError as e:
                row.update(error=str(e), ranked=0)
                return row
    gs = res.grasps
    sims = [grasp_field(g, "simulation") or {} for g in gs]

    def brief(g: dict[str, Any] | None) -> dict[str, Any] | None:
        if g is None:
            return None
        s = grasp_field(g, "simulation") or {}
        dz = (s.get("directions") or {}).get("-z") or {}
        return {
            "pose": grasp_field(g, "pose"),
            "Q": grasp_Q(g),
            "held": bool(s.get("held")),
            "held_directions": int(s.get("held_directions", 0)),
            "error": s.get("error"),
            "displacement_m": dz.get("displacement_m"),
            "rotation_deg": dz.get("rotation_deg"),
        }

    row.update(
        ranked=len(gs),
        mass_kg=res.object["mass_kg"],
        held_all=float(np.mean([bool(s.get("held")) for s in sims])) if sims else None,
        errors=sum(1 for s in sims if s.get("error")),
        top_rank=brief(gs[0] if gs else None),
        top_q=brief(_top(gs, lambda g: -grasp_Q(g))),
        top_sim=brief(_top(gs, sim_sort_key)),
        seconds={
            "synthesize": res.seconds["total"] - res.seconds.get("simulate", 0.0),
            "simulate": res.seconds.get("simulate", 0.0),
            "per_grasp": [s.get("seconds") for s in sims],
            "wall": time.perf_counter() - t0,
            **({"synthesis_reused": True} if done is not None else {}),
        },
    )
    return row


_ROWS: tuple[Path, int] | None = None  # (data folder, seed) the forked row workers inherit


def _simulate_row_work(item: tuple[str, str, str, Any]) -> dict[str, Any]:
    assert _ROWS is not None
    f, up, mode, done = item
    return _simulate_row(f, up, mode, _ROWS[0], _ROWS[1], 1, done)


def run_simulation(
    data_dir: str | Path,
    *,
    modes: tuple[str, ...] = ("fast", "paper"),
    objects: tuple[tuple[str, str], ...] = SIM_OBJECTS,
    seed: int = 0,
    human_database: str | Path | None = HUMAN_DATABASE,
    progress: Progress | None = None,
    jobs: int | None = 1,
    synthesized: dict[tuple[str, str], Any] | None = None,
) -> dict[str, Any]:
    """Synthesise and simulate each mesh in each mode (module docstring); JSON-ready numbers.

    Args:
        human_database: the imported human-grasp database of the reference row (a folder or a
            named database); None: not run.
        jobs: the (mesh, mode) rows run in this many forked processes
            (:func:`graspmatch.pipeline.resolve_jobs`; default 1, in this process); the numbers
            do not depend on it, only the seconds.
        synthesized: results of ``synthesize(mesh, mode=mode, seed=seed)`` already made, by
            (mesh file, mode), with the mesh loaded as here (``units="m"``, its up axis): they
            are simulated without synthesising again (the numbers are the same).

    Returns:
        ``{"objects": [{"file", "mode", "error", "ranked", "held_all", "top_q": {...},
        "top_sim": {...}, "seconds": {...}}, ...], "summary": {mode: {...}}, "human": {...}
        (:func:`run_human_reference`), "missing": [...]}``.
    """
    from graspmatch._parallel import forkable, forked_pool
    from graspmatch.pipeline import resolve_jobs
    from graspmatch.simulate import protocol

    global _ROWS
    note = progress or (lambda stage, frac: None)
    data = Path(data_dir)
    missing = [f for f, _ in objects if not (data / f).is_file()]
    chosen = [(f, up) for f, up in objects if f not in missing]
    done = synthesized or {}
    items = [(f, up, mode, done.get((f, mode))) for f, up in chosen for mode in modes]
    n_jobs = min(resolve_jobs(jobs), len(items)) if forkable() else 1
    rows: list[dict[str, Any]] = []
    if n_jobs <= 1:
        for i, (f, up, mode, res) in enumerate(items):
            note(f"simulation: {f} ({mode})", i / max(len(items), 1))
            rows.append(_simulate_row(f, up, mode, data, seed, None, res))  # synthesis on every core
    else:
        _ROWS = (data, seed)
        try:
            with forked_pool(n_jobs) as pool:
                for i, row in enumerate(pool.imap(_simulate_row_work, items)):
                    note(f"simulation: {row['file']} ({row['mode']})", (i + 1) / len(items))
                    rows.append(row)
        finally:
            _ROWS = None
    summary: dict[str, Any] = {}
    for mode in modes:
        ok = [r for r in rows if r["mode"] == mode and r.get("top_q")]
        summary[mode] = {
            "objects": len([r for r in rows if r["mode"] == mode]),
            "with_grasps": len(ok),
            "top_rank_held": sum(r["top_rank"]["held"] for r in ok),
            "top_rank_mean_held_directions": (
                float(np.mean([r["top_rank"]["held_directions"] for r in ok])) if ok else None
            ),
            "top_q_held": sum(r["top_q"]["held"] for r in ok),
            "top_q_mean_held_directions": float(np.mean([r["top_q"]["held_directions"] for r in ok])) if ok else None,
            "all_ranked_held": float(np.mean([r["held_all"] for r in ok])) if ok else None,
            "top_sim_held": sum(r["top_sim"]["held"] for r in ok),
            "top_sim_mean_held_directions": (
                float(np.mean([r["top_sim"]["held_directions"] for r in ok])) if ok else None
            ),
        }
    human = (
        {"unavailable": "not run"}
        if human_database is None
        else run_human_reference(human_database, objects=chosen, progress=progress)
    )
    return {
        "objects": rows,
        "summary": summary,
        "human": human,
        "missing": missing,
        "protocol": protocol(),
        "data_dir": str(data),
    }


def run_human_reference(
    database: str | Path = HUMAN_DATABASE,
    *,
    objects: tuple[tuple[str, str], ...] = SIM_OBJECTS,
    mu: float | None = None,
    progress: Progress | None = None,
) -> dict[str, Any]:
    """Simulate the human grasps of the measured meshes (module docstring); JSON-ready numbers.

    Every record of ``database`` whose object is one of ``objects`` (by the mesh's file stem) is
    simulated once: the record's joint angles and ``T_object_hand`` on our hand at the record's
    size and side, the record's mesh (the same YCB file as the synthesis runs), mass the record's
    (imported records have none), else volume x the default density (at least a 0.5 mm sheet's:
    :func:`graspmatch.database.held.prepare_records_object`), mu 0.5 (the protocol of
    :mod:`graspmatch.simulate`).

    Returns:
        ``{"database", "objects": [{"object", "grasps", "held", "held_fraction",
        "mean_held_directions", "best_held_directions", "any_held", "errors"}, ...],
        "summary": {"objects", "grasps", "held", "held_fraction", "mean_held_directions",
        "objects_any_held"}, "hand": {...}}``, or ``{"unavailable": reason}`` when the database
        cannot be loaded or holds none of the objects.
    """
    from graspmatch.database.held import hand_key, prepare_records_object, simulate_on
    from graspmatch.database.store import load_database
    from graspmatch.errors import GraspmatchError, SimulationError
    from graspmatch.simulate import DEFAULT_MU

    note = progress or (lambda stage, frac: None)
    try:
        db = load_database(database)
    except GraspmatchError as e:
        return {"unavailable": f"the human-grasp database cannot be loaded ({e})"}
    wanted = {Path(f).stem for f, _ in objects}
    groups: dict[str, list[Any]] = {}
    for r in db.records:
        oid = str(r.provenance.get("object_id") or Path(r.object.mesh).stem)
        if oid in wanted:
            groups.setdefault(oid, []).append(r)
    if not groups:
        return {"unavailable": f"{db.root} holds no human grasp of the measured meshes"}
    mu_v = DEFAULT_MU if mu is None else float(mu)
    rows: list[dict[str, Any]] = []
    all_sims: list[dict[str, Any]] = []
    hands: set[tuple[float, float, str]] = set()
    order = [Path(f).stem for f, _ in objects if Path(f).stem in groups]
    for k, oid in enumerate(order):
        note(f"simulation: human grasps of {oid}", k / len(order))
        recs = groups[oid]
        t0 = time.perf_counter()
        row: dict[str, Any] = {"object": oid, "grasps": len(recs), "error": None}
        try:
            sim_obj = prepare_records_object(db, recs, name=oid)
        except (GraspmatchError, SimulationError) as e:
            row.update(error=str(e), held=0, held_fraction=0.0)
            rows.append(row)
            continue
        sims = [{"record": r.name, **res} for r, res in zip(recs, simulate_on(sim_obj, recs, mu_v), strict=True)]
        hands.update(hand_key(r) for r in recs)
        all_sims += sims
        dirs = [int(s.get("held_directions", 0)) for s in sims]
        row.update(
            mass_kg=sim_obj.mass_kg,
            held=sum(bool(s.get("held")) for s in sims),
            held_fraction=float(np.mean([bool(s.get("held")) for s in sims])),
            mean_held_directions=float(np.mean(dirs)),
            best_held_directions=max(dirs),
            any_held=any(bool(s.get("held")) for s in sims),
            errors=sum(1 for s in sims if s.get("error")),
            grasps_detail=[
                {
                    "record": s["record"],
                    "held": bool(s.get("held")),
                    "held_directions": int(s.get("held_directions", 0)),
                    "error": s.get("error"),
                }
                for s in sims
            ],
            seconds=time.perf_counter() - t0,
        )
        rows.append(row)
    ok = [r for r in rows if not r.get("error")]
    summary = {
        "objects": len(rows),
        "grasps": len(all_sims),
        "held": sum(bool(s.get("held")) for s in all_sims),
        "held_fraction": float(np.mean([bool(s.get("held")) for s in all_sims])) if all_sims else None,
        "mean_held_directions": (
            float(np.mean([int(s.get("held_directions", 0)) for s in all_sims])) if all_sims else None
        ),
        "objects_any_held": sum(bool(r.get("any_held")) for r in ok),
        "errors": sum(1 for s in all_sims if s.get("error")),
    }
    return {
        "database": str(db.root),
        "objects": rows,
        "summary": summary,
        "hands": [{"length_m": a, "breadth_m": b, "side": c} for a, b, c in sorted(hands)],
        "missing": sorted(wanted - set(groups)),
    }


def experiment_section(
    data_dir: Path | None,
    quick: bool,
    seed: int,
    human_database: str | Path | None = HUMAN_DATABASE,
    jobs: int | None = 1,
    synthesized: dict[tuple[str, str], Any] | None = None,
) -> tuple[dict[str, Any], dict[str, Any]]:
    """The section's numbers (deterministic for a seed) and its timings, for ``graspmatch experiments``.

    ``quick``: two meshes, fast mode only.  ``human_database``: the reference row's database
    (default the locally imported ``ycb-affordance``; the row says when it is not built).
    ``jobs``: processes for the (mesh, mode) rows; ``synthesized``: syntheses already made
    (:func:`run_simulation`).
    """
    if data_dir is None or not Path(data_dir).is_dir():
        return {"skipped": "the shared data folder (../shared/data) is absent; no real meshes simulated"}, {}
    objects = tuple(o for o in SIM_OBJECTS if not quick or o[0] in QUICK_SIM_OBJECTS)
    sim = run_simulation(
        data_dir,
        modes=("fast",) if quick else ("fast", "paper"),
        objects=objects,
        seed=seed,
        human_database=human_database,
        jobs=jobs,
        synthesized=synthesized,
    )
    timings = {f"{r['mode']}|{r['file']}": r.pop("seconds") for r in sim["objects"] if "seconds" in r}
    for r in (sim["human"] or {}).get("objects") or []:
        if "seconds" in r:
            timings[f"human|{r['object']}"] = r.pop("seconds")
    return sim, timings


def _frac(k: int, n: int) -> str:
    return f"{k}/{n} ({100.0 * k / n:.0f} %)" if n else "-"


def summary_rows(sim: dict[str, Any]) -> list[tuple[str, ...]]:
    """The headline table: per mode, the rank-1 grasp, the top grasp by Q and by simulation."""
    rows = []
    for mode, s in sim["summary"].items():
        n = s["objects"]
        rank1 = s.get("top_rank_mean_held_directions")  # absent from results made before it was measured
        rows.append(
            (
                mode,
                str(n),
                str(s["with_grasps"]),
                "-" if s.get("top_rank_held") is None else _frac(s["top_rank_held"], n),
                "-" if rank1 is None else f"{rank1:.2f}",
                _frac(s["top_q_held"], n),
                "-" if s["top_q_mean_held_directions"] is None else f"{s['top_q_mean_held_directions']:.2f}",
                "-" if s["all_ranked_held"] is None else f"{100 * s['all_ranked_held']:.0f} %",
                _frac(s["top_sim_held"], n),
                "-" if s["top_sim_mean_held_directions"] is None else f"{s['top_sim_mean_held_directions']:.2f}",
            )
        )
    return rows


SUMMARY_HEADER = (
    "mode",
    "objects",
    "with a ranked grasp",
    "rank 1 held (-z)",
    "rank 1: mean held dirs",
    "top by Q held (-z)",
    "top by Q: mean held dirs",
    "all ranked grasps held",
    "top by sim held (-z)",
    "top by sim: mean held dirs",
)


def object_rows(sim: dict[str, Any]) -> list[tuple[str, ...]]:
    """One row per mesh and mode."""
    out = []
    for r in sim["objects"]:
        if r.get("error") or not r.get("top_q"):
            out.append((r["file"], r["mode"], "0", "-", "-", "-", "-", "-", r.get("error") or "no ranked grasp"))
            continue
        tq, ts, t1 = r["top_q"], r["top_sim"], r.get("top_rank")

        def cell(t: dict[str, Any] | None) -> str:
            if t is None:
                return "-"
            return f"{t['pose']}: {'held' if t['held'] else 'not held'} {t['held_directions']}/6"

        dz = tq["displacement_m"]
        out.append(
            (
                r["file"],
                r["mode"],
                str(r["ranked"]),
                cell(t1),
                cell(tq),
                "-" if dz is None else f"{1000 * dz:.0f}",
                cell(ts),
                f"{100 * r['held_all']:.0f} %",
                tq["error"] or "",
            )
        )
    return out


OBJECT_HEADER = (
    "mesh",
    "mode",
    "ranked",
    "rank 1",
    "top by Q",
    "top by Q: -z displacement (mm)",
    "top by sim",
    "ranked grasps held",
    "note",
)


HUMAN_HEADER = (
    "grasps of",
    "objects",
    "grasps",
    "held (-z)",
    "mean held dirs",
    "objects with a held grasp",
    "best grasp: mean held dirs",
)
HUMAN_CAPTION = (
    "Reference: human grasps (YCB-Affordance, retargeted onto our hand at the recorded size by "
    "`graspmatch db import ycb-affordance`) of the same YCB meshes, same protocol; the built-in rows: top grasp "
    "of each mode per mesh (fast mode)."
)


def human_rows(sim: dict[str, Any]) -> list[tuple[str, ...]]:
    """The reference table: human grasps of the measured YCB meshes against the built-in database's
    ranked grasps on the same meshes (the first mode measured)."""
    h = sim["human"]
    hs = h["summary"]
    names = {r["object"] for r in h["objects"] if not r.get("error")}
    best = [r["best_held_directions"] for r in h["objects"] if not r.get("error")]
    out = [
        (
            "human (YCB-Affordance)",
            str(hs["objects"]),
            str(hs["grasps"]),
            _frac(hs["held"], hs["grasps"]),
            "-" if hs["mean_held_directions"] is None else f"{hs['mean_held_directions']:.2f}",
            _frac(hs["objects_any_held"], hs["objects"]),
            f"{np.mean(best):.2f}" if best else "-",
        )
    ]
    for mode in sim.get("summary") or {}:
        rows = [
            r
            for r in sim["objects"]
            if r["mode"] == mode and Path(r["file"]).stem in names and r.get("top_q") and not r.get("error")
        ]
        if not rows:
            continue
        n_ranked = sum(r["ranked"] for r in rows)
        held = sum(round(r["held_all"] * r["ranked"]) for r in rows)
        firsts = [r["top_rank"] for r in rows if r.get("top_rank")]
        if firsts:
            out.append(
                (
                    f"built-in, {mode}: rank 1",
                    str(len(rows)),
                    str(len(firsts)),
                    _frac(sum(t["held"] for t in firsts), len(firsts)),
                    f"{np.mean([t['held_directions'] for t in firsts]):.2f}",
                    "-",
                    "-",
                )
            )
        out.append(
            (
                f"built-in, {mode}: top by Q",
                str(len(rows)),
                str(len(rows)),
                _frac(sum(r["top_q"]["held"] for r in rows), len(rows)),
                f"{np.mean([r['top_q']['held_directions'] for r in rows]):.2f}",
                _frac(sum(r["held_all"] > 0 for r in rows), len(rows)),
                f"{np.mean([r['top_sim']['held_directions'] for r in rows]):.2f}",
            )
        )
        out.append(
            (f"built-in, {mode}: all ranked", str(len(rows)), str(n_ranked), _frac(held, n_ranked), "-", "-", "-")
        )
    return out


def write_section(doc: Any, sim: dict[str, Any] | None) -> None:
    """Add the report section ("Physical validation in MuJoCo") to a report Document."""
    doc.h(1, "Physical validation in MuJoCo")
    if sim is None:
        return
    if "skipped" in sim:
        doc.p(f"Skipped: {sim['skipped']}.")
        return
    p = sim["protocol"]
    doc.p(
        f"Every ranked grasp simulated once (MuJoCo, `graspmatch.simulate`): squeeze {p['squeeze_deg']:g} deg of "
        f"extra flexion, settle {p['settle_s']:g} s with the object welded, then gravity along each of "
        f"{', '.join(p['directions'])} for 1 s from the same start; held when the centre moves < "
        f"{100 * p['held_displacement_m']:g} cm and the object turns < {p['held_rotation_deg']:g} deg. "
        "Built-in database, whole objects, default options, mu = 0.5, mass volume x 500 kg/m^3. "
        "Rank 1 is the grasp grasps.json ranks first, as a user gets it (fast mode ranks its sound grasps "
        "by the record's turn against gravity, paper mode by Q); top by Q is the ranked grasp with the "
        "largest Q."
    )
    doc.table(SUMMARY_HEADER, summary_rows(sim), "Rank-1 and top grasp held under gravity (world -z) per mesh.")
    doc.table(OBJECT_HEADER, object_rows(sim))
    human = sim.get("human")
    if isinstance(human, dict) and human.get("summary"):
        doc.table(HUMAN_HEADER, human_rows(sim), HUMAN_CAPTION)
    else:
        why = human.get("unavailable") if isinstance(human, dict) else human
        doc.p(f"Human grasps (reference): not available: {why}.")


__all__ = ["SIM_OBJECTS", "experiment_section", "run_human_reference", "run_simulation", "write_section"]
