"""Benchmark: coverage of whole-object synthesis on every shared real mesh (issue 13).

Runs ``synthesize`` (fast mode, whole object, gravity task, seed 0) on every mesh of
``../shared/data/ycb`` and ``../shared/data/grab_objects`` (all but ``table.stl`` and
``hand.stl``) with each database asked for (default: the built-in one; ``ycb-affordance``, the
human database, is run when it can be loaded and skipped with a note otherwise), on a process
pool (``--jobs``, default 2: both cores; each worker synthesises with ``jobs=1``, one mesh per
core; ``--jobs 1``: one mesh at a time on every core), and prints per mesh:

* the outcome: ``grasp`` (a valid grasp without relaxation), ``relaxed`` (a valid grasp that
  needed a relaxation step of the fallback, the step named), or ``none: STAGE`` (the stage that
  left nothing: ``triangle matches``, ``contact check``, ``collision check``, ``quality`` (no
  grasp with Q > 0), ``validity`` (grasps with Q > 0, none valid) or ``error``);
* Q, hand penetration [mm], contacts achieved (within 5 mm) of those desired, whether the thumb
  is among them, and the wall time [s] (inflated when other work shares the cores);

then the totals.  A grasp is *valid* when Q > 0, the hand penetrates at most 5 mm and at least 3
contacts are within 5 mm of the surface, one of them on the thumb; the best valid grasp (highest
Q) is reported, else the best ranked one.

    python benchmarks/bench_coverage.py [--jobs 2] [--database builtin --database ycb-affordance]
        [--json out.json] [--markdown out.md] [--compare before.json] [--only NAME ...]

``--compare`` puts the outcomes of an earlier ``--json`` run beside this one (before/after).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
import warnings
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

# one BLAS thread per worker: the pool already uses the cores (set before numpy is imported)
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
EXCLUDE = {"table.stl", "hand.stl"}
#: A valid grasp: contacts within this distance of the surface [m] ...
CONTACT_M = 5e-3
#: ... at least this many, one of them on the thumb ...
MIN_CONTACTS = 3
#: ... and the hand at most this deep inside the object [m].
MAX_PENETRATION_M = 5e-3


def meshes() -> list[Path]:
    out: list[Path] = []
    for folder, ext in (("ycb", ".ply"), ("grab_objects", ".stl")):
        d = DATA / folder
        if d.is_dir():
            out += sorted(p for p in d.iterdir() if p.suffix == ext and p.name not in EXCLUDE)
    return out


def judge(g: dict[str, Any]) -> dict[str, Any]:
    """Validity figures of one grasp dict (as in grasps.json)."""
    near = [c for c in g["contacts"] if abs(float(c["distance"])) <= CONTACT_M]
    thumb = any(c["name"].startswith("thumb") for c in near)
    pen = float(g["max_penetration_m"])
    Q = float(g["quality"]["Q"])
    valid = Q > 0 and pen <= MAX_PENETRATION_M and len(near) >= MIN_CONTACTS and thumb
    return {
        "Q": Q,
        "penetration_mm": pen * 1e3,
        "contacts": len(near),
        "desired": len(g["contacts"]),
        "thumb": thumb,
        "valid": valid,
        "pose": g["pose"],
        "relaxed": g.get("relaxed"),
        "fallback": g.get("fallback"),
    }


def _none_stage(candidates: list[dict[str, Any]]) -> str:
    if not candidates or all(c["triangle_matches"] == 0 for c in candidates):
        return "triangle matches"
    if all(c["after_contact_check"] == 0 for c in candidates):
        return "contact check"
    if all(c["alignments"] == 0 for c in candidates):
        return "collision check"
    return "refinement"


def run_one(path: str, database: str, jobs: int = 1) -> dict[str, Any]:
    """Synthesise one mesh with ``jobs`` worker processes of its own (1 when the benchmark's
    pool already uses the cores); the outcome row (never raises)."""
    warnings.simplefilter("ignore")
    from graspmatch.errors import GraspmatchError, NoGraspError
    from graspmatch.pipeline import synthesize

    row: dict[str, Any] = {"mesh": f"{Path(path).parent.name}/{Path(path).name}", "database": database}
    t0 = time.perf_counter()
    try:
        r = synthesize(path, units="m", mode="fast", seed=0, database=database, jobs=jobs)
    except NoGraspError as e:
        row.update(outcome=f"none: {_none_stage(e.candidates)}", seconds=time.perf_counter() - t0)
        row["message"] = str(e)[:300]
        return row
    except GraspmatchError as e:
        row.update(outcome="none: error", seconds=time.perf_counter() - t0, message=str(e)[:300])
        return row
    row["seconds"] = time.perf_counter() - t0
    judged = [judge(g.to_json() if hasattr(g, "to_json") else g) for g in r.grasps]
    valid = [j for j in judged if j["valid"]]
    if valid:
        best = max(valid, key=lambda j: j["Q"])
        rel = best["relaxed"]
        row["outcome"] = "relaxed" if rel else "grasp"
        row["relaxed"] = rel
        row["fallback"] = best["fallback"]
    elif judged:
        best = max(judged, key=lambda j: j["Q"])
        row["outcome"] = "none: validity"
    else:
        best = max(
            (judge(g.to_json() if hasattr(g, "to_json") else g) for g in r.rejected),
            key=lambda j: j["contacts"],
            default=None,
        )
        row["outcome"] = "none: quality"
    if best is not None:
        row.update({k: best[k] for k in ("Q", "penetration_mm", "contacts", "desired", "thumb", "pose")})
    return row


def _database_ok(name: str) -> str | None:
    """None when the database loads, else the reason it is skipped."""
    from graspmatch.database.store import load_database
    from graspmatch.errors import GraspmatchError

    try:
        load_database(None if name == "builtin" else name)
    except GraspmatchError as e:
        return str(e)
    return None


def _fmt(row: dict[str, Any] | None) -> str:
    if row is None:
        return "-"
    s = row["outcome"] + ("*" if row.get("carried") else "")
    if row.get("fallback"):
        s += " [" + ", ".join(f"{k}={v}" for k, v in row["fallback"].items()) + "]"
    if row.get("relaxed"):
        s += " (" + ", ".join(f"{k}={v}" for k, v in row["relaxed"].items()) + ")"
    return s


def table(rows: list[dict[str, Any]], before: dict[tuple[str, str], dict[str, Any]] | None) -> str:
    head = (
        "| mesh | db |"
        + (" before |" if before is not None else "")
        + " outcome | pose | Q | pen. mm | contacts | thumb | s |"
    )
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for r in rows:
        cells = [r["mesh"], r["database"]]
        if before is not None:
            cells.append(_fmt(before.get((r["mesh"], r["database"]))))
        has = "Q" in r
        cells += [
            _fmt(r),
            r.get("pose", "-") if has else "-",
            f"{r['Q']:.3g}" if has else "-",
            f"{r['penetration_mm']:.1f}" if has else "-",
            f"{r['contacts']}/{r['desired']}" if has else "-",
            ("yes" if r["thumb"] else "no") if has else "-",
            f"{r['seconds']:.1f}",
        ]
        lines.append("| " + " | ".join(str(c) for c in cells) + " |")
    return "\n".join(lines)


def totals(rows: list[dict[str, Any]]) -> str:
    out = []
    for db in sorted({r["database"] for r in rows}):
        rs = [r for r in rows if r["database"] == db]
        n = len(rs)
        ok = sum(r["outcome"] in ("grasp", "relaxed") for r in rs)
        rel = sum(r["outcome"] == "relaxed" for r in rs)
        fb = sum(r["outcome"] == "grasp" and bool(r.get("fallback")) for r in rs)
        stages: dict[str, int] = {}
        for r in rs:
            if r["outcome"].startswith("none"):
                stages[r["outcome"]] = stages.get(r["outcome"], 0) + 1
        t = sum(r["seconds"] for r in rs)
        by = []
        for folder in ("ycb", "grab_objects"):
            f = [r for r in rs if r["mesh"].startswith(folder + "/")]
            if f:
                by.append(f"{folder} {sum(r['outcome'] in ('grasp', 'relaxed') for r in f)}/{len(f)}")
        out.append(
            f"database {db}: valid {ok}/{n} ({100.0 * ok / max(n, 1):.1f} %; {', '.join(by)}), of them "
            f"relaxed {rel} ({100.0 * rel / max(n, 1):.1f} % of all), found by the fallback with the paper's "
            f"tolerances {fb}; failures: "
            + (", ".join(f"{k[6:]} {v}" for k, v in sorted(stages.items())) or "none")
            + f"; total time {t:.0f} s ({t / max(n, 1):.1f} s per mesh)"
        )
    return "\n".join(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--jobs", type=int, default=2, help="worker processes (default 2)")
    ap.add_argument("--database", action="append", help="builtin (default) or a folder; repeatable")
    ap.add_argument("--json", type=Path, help="write the rows as JSON here")
    ap.add_argument("--markdown", type=Path, help="write the table and totals here")
    ap.add_argument("--compare", type=Path, help="a JSON of an earlier run, shown as 'before'")
    ap.add_argument("--only", nargs="*", help="only meshes whose file name contains one of these")
    ap.add_argument(
        "--rerun-invalid",
        type=Path,
        help="a JSON of an earlier run: run only the meshes "
        "without a valid grasp there and carry the other rows over (marked 'carried'); "
        "sound when the change only acts where no sound grasp was found",
    )
    args = ap.parse_args()
    if not DATA.is_dir():
        sys.exit(f"skipped: {DATA} is absent (the shared real meshes are needed)")
    dbs = args.database or ["builtin", "ycb-affordance"]
    notes = []
    run_dbs = []
    for db in dbs:
        why = _database_ok(db)
        if why is None:
            run_dbs.append(db)
        else:
            notes.append(f"database {db!r} skipped: {why}")
            print(notes[-1], file=sys.stderr)
    paths = meshes()
    if args.only:
        paths = [p for p in paths if any(s in p.name for s in args.only)]
    carried: list[dict[str, Any]] = []
    if args.rerun_invalid:
        prev = {(r["mesh"], r["database"]): r for r in json.loads(args.rerun_invalid.read_text())["rows"]}
        keep = []
        for db in run_dbs:
            for p in paths:
                r = prev.get((f"{p.parent.name}/{p.name}", db))
                if r is not None and r["outcome"] in ("grasp", "relaxed"):
                    carried.append({**r, "carried": True})
                else:
                    keep.append((str(p), db))
        jobs = keep
    else:
        jobs = [(str(p), db) for db in run_dbs for p in paths]
    rows: list[dict[str, Any]] = []
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=max(1, args.jobs)) as ex:
        # one synthesis per core: each runs its poses in this worker alone (the results do not
        # depend on the jobs; nested pools would run 4 processes on 2 cores)
        inner = 1 if args.jobs > 1 else 0
        futs = {ex.submit(run_one, p, db, inner): (p, db) for p, db in jobs}
        for k, f in enumerate(as_completed(futs), 1):
            r = f.result()
            rows.append(r)
            print(
                f"[{k}/{len(jobs)}] {r['mesh']} ({r['database']}): {_fmt(r)} {r['seconds']:.1f} s",
                file=sys.stderr,
                flush=True,
            )
    wall = time.perf_counter() - t0
    rows += carried
    if carried:
        notes.append(f"{len(carried)} rows carried over from {args.rerun_invalid} (valid there; marked *)")
    rows.sort(key=lambda r: (r["database"], r["mesh"]))
    before = None
    if args.compare:
        before = {(r["mesh"], r["database"]): r for r in json.loads(args.compare.read_text())["rows"]}
    text = table(rows, before) + "\n\n" + totals(rows)
    if before is not None:
        text += "\nbefore: " + totals(list(before.values())).replace("\n", "\nbefore: ")
    text += f"\nwall time {wall:.0f} s with {args.jobs} processes (cores shared with other work)"
    if notes:
        text += "\n" + "\n".join(notes)
    print(text)
    if args.markdown:
        args.markdown.write_text(text + "\n")
    if args.json:
        args.json.write_text(json.dumps({"rows": rows, "notes": notes, "wall_s": wall}, indent=1) + "\n")


if __name__ == "__main__":
    main()
