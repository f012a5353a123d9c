"""``graspmatch synthesize [MESH]``: ranked grasps for an object (the main job)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

if TYPE_CHECKING:
    pass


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
        float | None,
        typer.Option(
            "--mass", help="Object mass in kg (default: volume x 500 kg/m^3, at least a 0.5 mm sheet's of its surface)."
        ),
    ] = None,
    database: Annotated[str, typer.Option(help="'builtin' or a database folder.")] = "builtin",
    poses: Annotated[int, typer.Option(min=1, help="Candidate poses to align (paper Table II: 5).")] = 5,
    top: Annotated[int | None, typer.Option(min=1, help="Keep at most N ranked grasps.")] = None,
    seed: Annotated[int, typer.Option(min=0, help="Seed of every random step.")] = 0,
    jobs: Annotated[
        int,
        typer.Option(
            min=0,
            help="Worker processes for the candidate poses and the GLB files (0: every core); "
            "results do not depend on it.",
        ),
    ] = 0,
    mode: Annotated[str, typer.Option(help="'fast' (default) or 'paper' (the paper's method as written).")] = "fast",
    tendons: Annotated[
        str | None,
        typer.Option(
            help="Tendon table: 'paper' (Table III as printed) or 'anatomical' (our corrections); "
            "default: paper in paper mode, anatomical in fast mode."
        ),
    ] = None,
    simulate: Annotated[
        bool, typer.Option("--simulate", help="Also simulate each ranked grasp in MuJoCo (held under gravity).")
    ] = False,
    rank: Annotated[
        str,
        typer.Option(
            "--rank",
            help="'q' (the synthesis's order: by task quality Q in paper mode; in fast mode the sound "
            "grasps that hold the task first, by the record's turn against gravity) or 'sim' (by held "
            "directions in simulation, then held, then Q; implies --simulate).",
        ),
    ] = "q",
    out: Annotated[Path | None, typer.Option(help="Write grasps.json and grasp_NN.glb into this folder.")] = None,
    force: Annotated[
        bool, typer.Option("--force", help="Write into a non-empty --out folder that holds other files.")
    ] = False,
    hand_geometry: Annotated[
        str, typer.Option(help="Hand in the GLB files: 'skinned' (one smooth skinned mesh) or 'rigid' (16 parts).")
    ] = "skinned",
    animation: Annotated[
        bool,
        typer.Option(
            "--animation/--no-animation",
            help="Add the reach_and_grasp animation to the GLB files (its summary per grasp in grasps.json).",
        ),
    ] = True,
    json_out: Annotated[bool, typer.Option("--json", help="Print grasps.json on stdout instead of the table.")] = False,
    quiet: Annotated[bool, typer.Option("--quiet", help="No progress bar.")] = False,
) -> None:
    """Synthesise natural whole-hand grasps for MESH, ranked by task quality Q."""
    from contextlib import nullcontext

    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn
    from rich.table import Table

    from graspmatch._checks import SYNTHESIS_RESULT, check_mass, print_warnings, staged_output
    from graspmatch.pipeline import synthesize, write_outputs

    check_mass(mass)
    from graspmatch.errors import OptionError

    if hand_geometry not in ("skinned", "rigid"):
        raise OptionError(f"--hand-geometry must be 'skinned' or 'rigid', not {hand_geometry!r}")
    err = Console(stderr=True)
    # --out is checked now, written to a temporary folder and renamed when complete
    staged = staged_output(out, SYNTHESIS_RESULT, force=force) if out is not None else nullcontext(None)
    with (
        staged as tmp,
        Progress(
            TextColumn("{task.description}"),
            BarColumn(),
            TimeElapsedColumn(),
            console=err,
            disable=quiet or json_out,
            transient=True,
        ) as prog,
    ):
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
            jobs=jobs,
            progress=note,
            simulate=simulate,
            rank=rank,
        )
        if tmp is not None:
            write_outputs(res, tmp, hand_geometry=hand_geometry, animation=animation, jobs=jobs)
    print_warnings(res.warnings)
    if json_out:
        typer.echo(json.dumps(res.to_json(), indent=1))
        return
    from graspmatch._checks import cannot_hold

    con = Console()
    table = Table(title=f"Grasps for {res.object['name']} ({mode} mode, {res.seconds['total']:.2f} s)")
    simulated = any(g.simulation is not None for g in res.grasps)
    sim_cols = ("held", "held dirs") if simulated else ()
    for col in ("rank", "pose", "cluster", "Q", "contacts", "max pen. (mm)", *sim_cols):
        table.add_column(col, justify="right" if col != "pose" else "left", no_wrap=col == "Q")
    for g in res.grasps:
        assert g.quality is not None and g.max_penetration_m is not None
        s = g.simulation or {}
        held = "error" if s.get("error") else "yes" if s.get("held") else "no"
        sim_cells = (held, f"{s.get('held_directions', 0)}/6") if simulated else ()
        table.add_row(
            str(g.rank),
            str(g.pose),
            str(g.cluster),
            f"{g.quality.Q:.3g}" + (" (cannot hold)" if cannot_hold(g.quality.Q) else ""),
            f"{g.contacts_achieved}/{g.contacts_desired}",
            f"{1000 * g.max_penetration_m:.1f}",
            *sim_cells,
        )
    con.print(table)
    if simulated and rank == "q":  # rank 1 dropped in MuJoCo while another grasp holds: say so
        from graspmatch.simulate import rank_one_note

        if (hint := rank_one_note(res.grasps)) is not None:
            con.print(hint)
    if res.rejected:
        by_pose: dict[str, int] = {}
        for g in res.rejected:
            by_pose[str(g.pose)] = by_pose.get(str(g.pose), 0) + 1
        con.print(
            f"{len(res.rejected)} grasp(s) screened out with Q = 0 (the contacts cannot hold the task "
            "wrenches; reasons in grasps.json): " + ", ".join(f"{p} x{n}" for p, n in by_pose.items())
        )
    if res.unranked:
        deep = res.parameters.get("ranked_max_penetration_m")
        con.print(
            f"{len(res.unranked)} grasp(s) with Q > 0 left out of the ranking while better ones exist: not "
            "sound (fewer than 3 contacts, none on the thumb, or the hand over 5 mm inside)"
            + (f" or deeper than {1000 * deep:g} mm" if deep is not None else "")
            + "; listed in grasps.json's unranked"
        )
    if out is not None:
        con.print(f"wrote {out}/grasps.json and {len(res.grasps)} GLB file(s)")


def register(app: typer.Typer) -> None:
    app.command("synthesize")(synthesize_cmd)
