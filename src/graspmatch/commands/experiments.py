"""``graspmatch experiments --out DIR [--quick] [--seed N] [--data DIR]``: the paper's Sec. VI.

Regenerates, on our data, each result of the paper's results section (Fig. 17-21, Table II,
Sec. VI-D, plus the same analyses on real meshes from ``../shared/data``) and writes
``DIR/report.md`` and ``DIR/report.html`` with the figures, CSV files of the matrices,
``results.json`` (deterministic for a seed) and ``timings.json``.  Progress goes to stderr; the
paths of the two reports are printed on stdout.  ``--quick`` runs a reduced version (a few
objects and queries, 2 candidate poses; well under a minute).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

if TYPE_CHECKING:
    pass


def experiments_cmd(
    out: Annotated[Path, typer.Option("--out", help="Folder for report.md, report.html, figures and CSV files.")],
    quick: Annotated[bool, typer.Option("--quick", help="Reduced run (few objects and queries), for tests.")] = False,
    seed: Annotated[int, typer.Option(min=0, help="Seed of every random step.")] = 0,
    data: Annotated[
        Path | None,
        typer.Option(
            help="Shared data folder with ycb/ and grab_objects/ (default: $GRASPMATCH_DATA or ../shared/data)."
        ),
    ] = None,
    quiet: Annotated[bool, typer.Option("--quiet", help="No progress bar.")] = False,
    force: Annotated[
        bool, typer.Option("--force", help="Write into a non-empty --out folder that holds other files.")
    ] = False,
    database: Annotated[
        str | None,
        typer.Option(
            "--database",
            help="Human-grasp database ('ycb-affordance' or a folder): adds the leave-one-object-out "
            "section against its human grasps, with the built-in database beside it.",
        ),
    ] = None,
    only_database: Annotated[
        bool, typer.Option("--only-database", help="Run only the --database section (report_human.md, human.json).")
    ] = False,
    objects: Annotated[
        str | None,
        typer.Option("--objects", help="With --only-database: comma-separated object ids to evaluate (default: all)."),
    ] = None,
    jobs: Annotated[
        int,
        typer.Option(
            "--jobs",
            min=0,
            help="Worker processes for the independent queries and the grasp renders (0: every core; "
            "1: none). The results and figures do not depend on it.",
        ),
    ] = 0,
) -> None:
    """Reproduce the paper's results section (Sec. VI) on our data and write a report."""
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from graspmatch._checks import EXPERIMENTS_RESULT, staged_output
    from graspmatch.errors import OptionError
    from graspmatch.experiments import ExperimentConfig, find_data_dir, run_experiments

    data_dir = find_data_dir(data)
    if data is not None and data_dir is None:
        raise OptionError(f"--data {data}: no such folder")
    err = Console(stderr=True)
    t0 = time.perf_counter()
    # --out is checked now, written to a temporary folder and renamed when complete
    with (
        staged_output(out, EXPERIMENTS_RESULT, force=force) as tmp,
        Progress(
            TextColumn("{task.description}"),
            BarColumn(),
            TimeElapsedColumn(),
            console=err,
            disable=quiet,
            transient=True,
        ) as prog,
    ):
        bar = prog.add_task("experiments", total=1.0)

        def note(stage: str, frac: float) -> None:
            prog.update(bar, description=stage, completed=frac)

        if only_database:
            if database is None:
                raise OptionError("--only-database needs --database")
            from graspmatch.experiments.human import write_human_report

            chosen = [o.strip() for o in objects.split(",") if o.strip()] if objects else None
            write_human_report(
                tmp,
                database,
                data_dir=data_dir,
                seed=seed,
                poses=2 if quick else 5,
                objects=chosen,
                progress=note,
                jobs=jobs,
            )
            typer.echo(str(out / "report_human.md"))
            return
        run_experiments(
            tmp,
            ExperimentConfig.make(quick=quick, seed=seed, data_dir=data_dir, database=database, jobs=jobs),
            progress=note,
        )
    if not quiet:
        err.print(
            f"experiments done in {time.perf_counter() - t0:.0f} s"
            + ("" if data_dir else " (real meshes skipped: no shared data folder)")
        )
    typer.echo(str(out / "report.md"))
    typer.echo(str(out / "report.html"))


def register(app: typer.Typer) -> None:
    """Add the ``experiments`` command to the CLI."""
    short = "Reproduce the paper's results section (Sec. VI) and write a report."
    app.command("experiments", short_help=short)(experiments_cmd)
