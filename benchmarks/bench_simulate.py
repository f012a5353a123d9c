"""Benchmark: physical validation in MuJoCo on real meshes, fast and paper mode, in one run.

For 11 YCB scans and 4 GRAB objects from ``../shared/data`` (whole object, default options,
built-in database), synthesises in each mode with ``simulate=True`` and prints: the fraction of
top grasps (by Q) held under gravity and their mean held directions, the fraction of all ranked
grasps held, and the same for the top grasp by ``--rank sim``; then the speed figures: convex
decomposition time per mesh (uncached, CPU and wall seconds) and the wall time of one grasp's
6 directions with the decomposition cached.  The reference row: the human grasps of the same YCB
meshes in the imported YCB-Affordance database (``graspmatch db import ycb-affordance``, or
``--human-db DIR``), retargeted onto our hand, simulated with the same protocol.

    python benchmarks/bench_simulate.py [--modes fast,paper] [--human-db DIR] [--human-only] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
import warnings
from pathlib import Path

from graspmatch.experiments.simulation import (
    HUMAN_DATABASE,
    HUMAN_HEADER,
    OBJECT_HEADER,
    SIM_OBJECTS,
    SUMMARY_HEADER,
    human_rows,
    object_rows,
    run_human_reference,
    run_simulation,
    summary_rows,
)

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"


def _print_table(header: tuple[str, ...], rows: list[tuple[str, ...]]) -> None:
    widths = [max(len(str(x)) for x in col) for col in zip(header, *rows, strict=True)]
    for r in (header, *rows):
        print("  ".join(str(x).ljust(w) for x, w in zip(r, widths, strict=True)))
    print()


def _print_human(human: dict) -> None:
    """The human reference: per object and in all (or why it is not available)."""
    if not human.get("summary"):
        print(f"Human grasps: not available: {human.get('unavailable')}\n")
        return
    rows = [
        (
            r["object"],
            str(r["grasps"]),
            "-" if r.get("error") else f"{r['held']}/{r['grasps']}",
            "-" if r.get("error") else f"{r['mean_held_directions']:.2f}",
            "-" if r.get("error") else f"{r['best_held_directions']}/6",
            r.get("error") or "",
        )
        for r in human["objects"]
    ]
    print(f"Human grasps of {human['database']} (hands: {human['hands']})")
    _print_table(("object", "grasps", "held (-z)", "mean held dirs", "best grasp", "note"), rows)
    s = human["summary"]
    print(
        f"human grasps held under gravity (-z): {s['held']}/{s['grasps']} ({100 * s['held_fraction']:.0f} %), "
        f"mean held directions {s['mean_held_directions']:.2f}, objects with a held grasp "
        f"{s['objects_any_held']}/{s['objects']}, simulation errors {s['errors']}\n"
    )


def decomposition_times() -> list[tuple[str, int, int, float, float]]:
    """(mesh, faces, pieces, cpu s, wall s) of an uncached decomposition of each mesh."""
    from graspmatch.objects import load_object
    from graspmatch.simulate.decompose import convex_pieces

    out = []
    for f, up in SIM_OBJECTS:
        if not (DATA / f).is_file():
            continue
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            o = load_object(DATA / f, units="m", up=up)
        t, w = time.process_time(), time.perf_counter()
        p = convex_pieces(o.mesh, use_cache=False)
        out.append(
            (
                f,
                len(o.mesh.faces),
                len(p.pieces) if p.decomposed else 0,
                time.process_time() - t,
                time.perf_counter() - w,
            )
        )
    return out


def grasp_timing(repeats: int = 3) -> tuple[float, float, int]:
    """Median wall and CPU seconds of one grasp's 6 directions (mustard bottle, top grasp, decomposition
    cached, scene compiled), and the number of threads MuJoCo's rollout used."""
    from graspmatch.objects import load_object
    from graspmatch.pipeline import synthesize
    from graspmatch.simulate.run import Simulator, _n_threads, prepare_object

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        o = load_object(DATA / "ycb" / "006_mustard_bottle.ply", units="m", up="+z")
    res = synthesize(o, top=1)
    g = res.grasps[0]
    sim = Simulator(prepare_object(o.mesh, res.object["mass_kg"], o.R_world_object), res.hand)
    q = g.q
    walls, cpus = [], []
    for _ in range(repeats):
        t, w = time.process_time(), time.perf_counter()
        sim.run(q, g.T)
        walls.append(time.perf_counter() - w)
        cpus.append(time.process_time() - t)
    return statistics.median(walls), statistics.median(cpus), _n_threads()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--modes", default="fast,paper")
    ap.add_argument("--json", type=Path, default=None, help="also write the numbers to this file")
    ap.add_argument("--no-decomposition-timing", action="store_true")
    ap.add_argument(
        "--human-db", default=HUMAN_DATABASE, help="the imported human-grasp database (a folder or 'ycb-affordance')"
    )
    ap.add_argument("--human-only", action="store_true", help="only the human reference row (no synthesis)")
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    if not DATA.is_dir():
        raise SystemExit(f"no shared data folder at {DATA}")
    modes = tuple(m.strip() for m in args.modes.split(","))
    t0 = time.perf_counter()

    def progress(stage: str, frac: float) -> None:
        print(f"[{time.perf_counter() - t0:6.0f} s] {stage}", flush=True)

    if args.human_only:
        human = run_human_reference(args.human_db, progress=progress)
        _print_human(human)
        if args.json:
            args.json.write_text(json.dumps(human, indent=1) + "\n")
        print(f"\ntotal {time.perf_counter() - t0:.0f} s")
        return
    sim = run_simulation(DATA, modes=modes, human_database=args.human_db, progress=progress)
    print("\nTop grasp held under gravity (world -z), built-in database, whole objects, default options")
    _print_table(SUMMARY_HEADER, summary_rows(sim))
    _print_table(OBJECT_HEADER, object_rows(sim))
    if sim["human"].get("summary"):
        print("Reference: human grasps (YCB-Affordance, retargeted onto our hand) against the built-in database")
        _print_table(HUMAN_HEADER, human_rows(sim))
    _print_human(sim["human"])
    per_grasp = [s for r in sim["objects"] for s in (r.get("seconds") or {}).get("per_grasp", []) if s]
    if per_grasp:
        print(
            f"one grasp's 6 directions (decomposition cached, wall, {len(per_grasp)} grasps): median "
            f"{statistics.median(per_grasp):.2f} s, max {max(per_grasp):.2f} s"
        )
    if (DATA / "ycb" / "006_mustard_bottle.ply").is_file():
        w, c, nt = grasp_timing()
        print(
            f"one grasp's 6 directions, mustard bottle top grasp, scene compiled: wall {w:.2f} s, CPU {c:.2f} s "
            f"({nt} rollout threads)"
        )
    dec = [] if args.no_decomposition_timing else decomposition_times()
    if dec:
        print("\nconvex decomposition, uncached (CPU s / wall s):")
        for f, nf, npc, c, w in dec:
            print(f"  {f:34s} {nf:6d} faces  {npc:3d} pieces  {c:6.1f} / {w:6.1f}")
    if args.json:
        sim["decomposition"] = [
            {"file": f, "faces": nf, "pieces": npc, "cpu_s": c, "wall_s": w} for f, nf, npc, c, w in dec
        ]
        args.json.write_text(json.dumps(sim, indent=1) + "\n")
    print(f"\ntotal {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
