"""``graspmatch synthesize [MESH]``: ranked grasps for an object (the main job)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table


def synthesize_cmd(
    mesh: Annotated[
        str | None,
        typer.Argument(help="Mesh file (OBJ/STL/PLY/OFF/GLB) or builtin:NAME; default: the built-in spray bottle."),
    ] = None,
    units: Annotated[str, typer.Option(help="Units of the mesh file: auto, m, cm or mm.")] = "auto",
    up: Annotated[str, typer.Option(help="Up axis of the object: auto, +x, -x, +y, -y, +z, -z.")] = "auto",
    region: Annotated[str | None, typer.Option(help="Region JSON file or string selecting the part to grasp.")] = None,
    task: Annotated[str, typer.Option(help="'gravity' (the paper's Fig. 10 task) or a task JSON file.")] = "gravity",
    mass: Annotated[
        float | None, typer.Option("--mass", help="Object mass in kg (default: volume x 500 kg/m^3).")
    ] = None,
    database: Annotated[str, typer.Option(help="'builtin' or a database folder.")] = "builtin",
    poses: Annotated[int, typer.Option(help="Candidate poses to align (paper Table II: 5).")] = 5,
    top: Annotated[int | None, typer.Option(help="Keep at most N ranked grasps.")] = None,
    seed: Annotated[int, typer.Option(help="Seed of every random step.")] = 0,
    mode: Annotated[str, typer.Option(help="'fast' (default) or 'paper' (the paper's method as written).")] = "fast",
    tendons: Annotated[
        str | None,
        typer.Option(
            help="Tendon table: 'paper' (Table III as printed) or 'anatomical' (our corrections); "
            "default: paper in paper mode, anatomical in fast mode."
        ),
    ] = None,
    out: Annotated[Path | None, typer.Option(help="Write grasps.json and grasp_NN.glb into this folder.")] = None,
    hand_geometry: Annotated[
        str, typer.Option(help="Hand in the GLB files: 'skinned' (one smooth skinned mesh) or 'rigid' (16 parts).")
    ] = "skinned",
    no_animation: Annotated[
        bool, typer.Option("--no-animation", help="Leave the reach_and_grasp animation out of the GLB files.")
    ] = False,
    json_out: Annotated[bool, typer.Option("--json", help="Print grasps.json on stdout instead of the table.")] = False,
    quiet: Annotated[bool, typer.Option("--quiet", help="No progress bar.")] = False,
) -> None:
    """Synthesise natural whole-hand grasps for MESH, ranked by task quality Q."""
    from graspmatch.errors import OptionError
    from graspmatch.pipeline import synthesize, write_outputs

    if hand_geometry not in ("skinned", "rigid"):
        raise OptionError(f"--hand-geometry must be 'skinned' or 'rigid', not {hand_geometry!r}")
    err = Console(stderr=True)
    with Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        TimeElapsedColumn(),
        console=err,
        disable=quiet or json_out,
        transient=True,
    ) as prog:
        bar = prog.add_task("synthesize", total=1.0)

        def note(stage: str, frac: float) -> None:
            prog.update(bar, description=stage, completed=frac)

        res = synthesize(
            mesh,
            units=units,
            up=up,
            region=region,
            task=task,
            mass_kg=mass,
            database=database,
            poses=poses,
            top=top,
            seed=seed,
            mode=mode,
            tendons=tendons,
            progress=note,
        )
    if out is not None:
        write_outputs(res, out, hand_geometry=hand_geometry, animation=not no_animation)
    if json_out:
        typer.echo(json.dumps(res.to_json(), indent=1))
        return
    con = Console()
    table = Table(title=f"Grasps for {res.object['name']} ({mode} mode, {res.seconds['total']:.2f} s)")
    for col in ("rank", "pose", "cluster", "Q", "contacts", "max pen. (mm)"):
        table.add_column(col, justify="right" if col != "pose" else "left")
    for g in res.grasps:
        table.add_row(
            str(g["rank"]),
            g["pose"],
            str(g["cluster"]),
            f"{g['quality']['Q']:.3g}",
            f"{g['contacts_achieved']}/{g['contacts_desired']}",
            f"{1000 * g['max_penetration_m']:.1f}",
        )
    con.print(table)
    if res.rejected:
        by_pose: dict[str, int] = {}
        for g in res.rejected:
            by_pose[g["pose"]] = by_pose.get(g["pose"], 0) + 1
        con.print(
            f"{len(res.rejected)} grasp(s) screened out with Q = 0 (the contacts cannot hold the task "
            "wrenches; reasons in grasps.json): " + ", ".join(f"{p} x{n}" for p, n in by_pose.items())
        )
    if out is not None:
        con.print(f"wrote {out}/grasps.json and {len(res.grasps)} GLB file(s)")


def register(app: typer.Typer) -> None:
    app.command("synthesize")(synthesize_cmd)
