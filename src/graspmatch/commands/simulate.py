"""``graspmatch simulate DIR|grasps.json``: do the ranked grasps hold the object under gravity?

Simulates every grasp of a ``synthesize --out`` folder (or a grasps.json, or one grasp file) in
MuJoCo with the fixed protocol of :mod:`graspmatch.simulate` (squeeze 10 deg, settle, gravity
along +-x, +-y, +-z for 1 s each; held when the object moves < 2 cm and turns < 20 deg), prints a
table and writes ``simulation.json`` beside the grasps file.  ``--export-mjcf FILE.xml`` writes
the scene of one grasp (meshes in ``FILE_meshes/``) for MuJoCo's own viewer
(``python -m mujoco.viewer --mjcf FILE.xml``) instead of simulating.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer


def simulate_cmd(
    target: Annotated[Path, typer.Argument(help="A `synthesize --out` folder, a grasps.json or one grasp file.")],
    mass: Annotated[
        float | None,
        typer.Option(
            "--mass",
            help="Object mass in kg (default: the file's mass_kg, else volume x 500 kg/m^3, at least a 0.5 mm sheet's)",
        ),
    ] = None,
    mu: Annotated[
        float | None, typer.Option("--mu", help="Friction coefficient (default: the run's, else 0.5).")
    ] = None,
    duration: Annotated[float, typer.Option("--duration", help="Seconds under gravity per direction.")] = 1.0,
    index: Annotated[
        int | None, typer.Option("--index", help="Simulate only this entry (0 = the first, the best).")
    ] = None,
    export_mjcf: Annotated[
        Path | None,
        typer.Option(
            "--export-mjcf",
            help="Write the MJCF scene of grasp --index (default 0) to FILE.xml, meshes beside it, and exit.",
        ),
    ] = None,
    json_out: Annotated[
        bool, typer.Option("--json", help="Print simulation.json on stdout instead of the table.")
    ] = False,
    quiet: Annotated[bool, typer.Option("--quiet", help="No progress bar.")] = False,
) -> None:
    """Simulate grasps in MuJoCo: held under gravity along 6 directions (writes simulation.json)."""
    import warnings

    from graspmatch.errors import OptionError
    from graspmatch.hand.model import HandModel
    from graspmatch.hand.tendons import load_tendon_model
    from graspmatch.objects import load_object
    from graspmatch.quality.task import object_mass
    from graspmatch.simulate import protocol, rank_one_note
    from graspmatch.simulate.files import read_grasps, write_simulation
    from graspmatch.simulate.run import DEFAULT_MU, prepare_object, scene_for, simulate_grasps

    if duration <= 0:
        raise OptionError(f"--duration must be positive, got {duration}")
    if mu is not None and mu < 0:
        raise OptionError(f"--mu must be non-negative, got {mu}")
    if mass is not None and mass <= 0:
        raise OptionError(f"--mass must be positive, got {mass}")
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn
    from rich.table import Table

    inp = read_grasps(target)
    entries = inp.grasps
    if index is not None or export_mjcf is not None:
        i = 0 if index is None else index
        if not (0 <= i < len(entries)):
            raise OptionError(f"--index {i} out of range: {inp.path} holds {len(entries)} grasp(s)")
        entries = [entries[i]]
    up = str(inp.object.get("up", inp.object.get("up_axis", "+z")))
    units = str(inp.object.get("units", "m"))
    err = Console(stderr=True)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        obj = load_object(inp.mesh_path, units=units, up=up)
    m_kg = mass if mass is not None else inp.object.get("mass_kg") or object_mass(obj)[0]
    mu_v = mu if mu is not None else float(inp.parameters.get("mu", DEFAULT_MU))
    tendons = load_tendon_model(inp.parameters.get("tendons", "anatomical"))
    name = str(inp.object.get("name") or obj.name)
    with Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        TimeElapsedColumn(),
        console=err,
        disable=quiet or json_out,
        transient=True,
    ) as prog:
        bar = prog.add_task("convex decomposition", total=1.0)
        sim_obj = prepare_object(obj.mesh, float(m_kg), obj.R_world_object, name=name)

        def note(stage: str, frac: float) -> None:
            prog.update(bar, description=stage, completed=frac)

        if export_mjcf is not None:
            e = entries[0]
            hand = HandModel(e.hand)
            spec = scene_for(sim_obj, hand, e.q, e.T_object_hand, mu=mu_v, tendons=tendons)
            p = spec.write(export_mjcf)
            typer.echo(f"wrote {p} and {len(spec.assets)} mesh file(s) in {p.parent / (p.stem + '_meshes')}")
            return
        sims: list[dict] = [{} for _ in entries]
        by_hand: dict[object, list[int]] = {}
        for k, e in enumerate(entries):
            by_hand.setdefault(e.hand, []).append(k)
        done = 0
        for hp, ks in by_hand.items():  # one compiled scene per hand size

            def step(stage: str, frac: float, base: int = done, n: int = len(ks)) -> None:
                note(f"simulate grasp {base + round(frac * n) + 1}/{len(entries)}", (base + frac * n) / len(entries))

            res = simulate_grasps(
                sim_obj,
                HandModel(hp),
                [(entries[k].q, entries[k].T_object_hand) for k in ks],
                mu=mu_v,
                duration_s=duration,
                tendons=tendons,
                progress=step,
            )
            for k, r in zip(ks, res, strict=True):
                sims[k] = r
            done += len(ks)
    payload = {
        "source": inp.path.name,
        "object": {
            "name": name,
            "path": str(inp.mesh_path),
            "mass_kg": float(m_kg),
            "pieces": len(sim_obj.pieces.pieces),
            "decomposed": sim_obj.pieces.decomposed,
        },
        "protocol": {**protocol(), "mu": mu_v, "duration_s": duration},
        "grasps": [
            {"index": e.index, "rank": e.rank, "pose": e.pose, "Q": e.Q, "simulation": s}
            for e, s in zip(entries, sims, strict=True)
        ],
    }
    out = write_simulation(inp.path.parent / "simulation.json", payload)
    if json_out:
        typer.echo(json.dumps({"format": "graspmatch.simulation", "version": 1, **payload}, indent=1))
        return
    con = Console()
    table = Table(title=f"Simulation of {name} (mu = {mu_v:g}, {float(m_kg):.3g} kg, {duration:g} s per direction)")
    for col in ("#", "rank", "pose", "Q", "held (-z)", "held dirs", "-z disp (mm)", "-z rot (deg)", "note"):
        table.add_column(col, justify="left" if col in ("pose", "note") else "right")
    for e, s in zip(entries, sims, strict=True):
        dz = (s.get("directions") or {}).get("-z") or {}
        disp = dz.get("displacement_m")
        rot = dz.get("rotation_deg")
        table.add_row(
            str(e.index),
            "-" if e.rank is None else str(e.rank),
            e.pose,
            "-" if e.Q is None else f"{e.Q:.3g}",
            "yes" if s.get("held") else "no",
            f"{s.get('held_directions', 0)}/6",
            "-" if disp is None else f"{1000 * disp:.1f}",
            "-" if rot is None else f"{rot:.1f}",
            s.get("error", ""),
        )
    con.print(table)
    ranked = sorted((g for g in payload["grasps"] if g["rank"] is not None), key=lambda g: g["rank"])
    if ranked and ranked[0]["rank"] == 1 and (hint := rank_one_note(ranked)) is not None:
        con.print(hint)
    con.print(f"wrote {out}")


def register(app: typer.Typer) -> None:
    """Add the ``simulate`` command to the CLI."""
    app.command("simulate")(simulate_cmd)
