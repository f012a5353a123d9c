"""``graspmatch db import FORMAT``: build a database from another dataset's grasps.

``db import ycb-affordance --grasps DIR --models DIR --hand DIR [--out DB] [--processes 2]
[--no-iou] [--no-simulate] [--quiet]`` retargets YCB-Affordance's human grasps (GraspIt!'s ManoHand) to our hand
(:mod:`graspmatch.retarget.importer`).  ``--out`` defaults to the user's data folder
(``graspmatch/databases/ycb-affordance`` under platformdirs' user data dir), which
``--database ycb-affordance`` then finds.  Progress goes to stderr; a summary table (imported,
skipped and why, median figures) to stdout.  The database may not be redistributed
(YCB-Affordance: research use only), which is why users build it locally.  Then every imported
grasp is simulated on its object (``graspmatch db simulate``, :mod:`graspmatch.database.held`)
unless ``--no-simulate``.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Annotated

import typer

import_app = typer.Typer(help="Import grasps from another dataset into a database.", no_args_is_help=True)


@import_app.command("ycb-affordance")
def ycb_affordance_cmd(
    grasps: Annotated[Path, typer.Option("--grasps", help="folder of YCB-Affordance grasp pickles")],
    models: Annotated[
        Path, typer.Option("--models", help="YCB meshes: DIR/<id>.ply or DIR/<id>/google_16k/nontextured.ply")
    ],
    hand: Annotated[Path, typer.Option("--hand", help="GraspIt! ManoHand folder (ManoHand.xml in it or in raw/)")],
    out: Annotated[
        Path | None,
        typer.Option(
            "--out", help="database folder (default: the user data folder, found by --database ycb-affordance)"
        ),
    ] = None,
    processes: Annotated[int, typer.Option("--processes", min=1, help="worker processes")] = 2,
    no_iou: Annotated[bool, typer.Option("--no-iou", help="skip the retarget IoU figure (faster)")] = False,
    simulate: Annotated[
        bool,
        typer.Option(
            "--simulate/--no-simulate",
            help="then simulate every imported grasp on its object (MuJoCo, held.json; "
            "fast mode skips the ones that drop it; 'graspmatch db simulate' does it later)",
        ),
    ] = True,
    quiet: Annotated[bool, typer.Option("--quiet", help="no progress bar and no table")] = False,
) -> None:
    """Retarget YCB-Affordance's human ManoHand grasps to our hand and write them as a database."""
    from rich.console import Console
    from rich.table import Table

    from graspmatch.commands._ui import progress_bar
    from graspmatch.database.store import named_database_path
    from graspmatch.retarget.core import make_retargeter
    from graspmatch.retarget.importer import import_ycb_affordance

    dest = out if out is not None else named_database_path("ycb-affordance")
    err = Console(stderr=True)
    t0 = time.perf_counter()
    with err.status("reading the ManoHand and fitting our hand's size", spinner="dots") if not quiet else _null():
        rt = make_retargeter(hand)
    with progress_bar(err) if not quiet else _null() as bar:
        task = bar.add_task("objects", total=None, item="") if bar is not None else None

        def step(item: str, done: int, total: int) -> None:
            if bar is not None:
                bar.update(task, total=total, completed=done, item=item)

        summary = import_ycb_affordance(
            grasps, models, hand, dest, processes=processes, with_iou=not no_iou, progress=step, retargeter=rt
        )
    seconds = time.perf_counter() - t0
    n = len(summary.rows)
    typer.echo(
        f"imported {len(summary.imported)} of {n} grasps into {summary.out} in {seconds:.0f} s "
        f"({processes} process{'es' if processes > 1 else ''}; retargeting took "
        f"{summary.cpu_seconds:.0f} CPU-seconds)"
    )
    if simulate and summary.imported:
        from graspmatch.commands._ui import simulate_with_progress
        from graspmatch.database.store import load_database

        typer.echo(simulate_with_progress(load_database(summary.out), force=False, jobs=processes, quiet=quiet))
    if quiet:
        return
    out_c = Console() if Console().is_terminal else Console(width=160)
    t = Table(title="import summary")
    t.add_column("outcome")
    t.add_column("grasps", justify="right")
    t.add_row("imported", str(len(summary.imported)))
    for reason, k in sorted(summary.skip_reasons().items(), key=lambda x: -x[1]):
        t.add_row(f"skipped: {reason}", str(k))
    out_c.print(t)
    med = summary.medians()
    if med:
        m = Table(title="imported grasps, medians")
        for col in ("keypoint RMS (mm)", "fingertip error (mm)", "contacts", "max penetration (mm)", "retarget IoU"):
            m.add_column(col, justify="right")
        m.add_row(
            *(
                f"{med[k]:.3g}" if k in med else "-"
                for k in ("keypoint_rms_mm", "fingertip_error_mm", "contacts", "max_penetration_mm", "retarget_iou")
            )
        )
        out_c.print(m)
    typer.echo(f"per-grasp figures and skip reasons: {summary.out / 'import_summary.json'}")


class _null:
    """A context manager that yields None (no progress display)."""

    def __enter__(self) -> None:
        return None

    def __exit__(self, *exc: object) -> None:
        return None


def register_import(db_app: typer.Typer) -> None:
    """Add ``import`` (with its formats) to the ``db`` command group (once)."""
    if not any(g.name == "import" for g in db_app.registered_groups):
        db_app.add_typer(import_app, name="import")
