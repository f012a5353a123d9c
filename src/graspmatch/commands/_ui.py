"""Small terminal helpers shared by the command modules (rich is imported only when used)."""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from rich.console import Console
    from rich.progress import Progress

    from graspmatch.database.store import Database


def progress_bar(console: Console | None = None) -> Progress:
    """A rich progress bar on stderr (transient)."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    return Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[item]}"),
        TimeElapsedColumn(),
        console=console or _stderr(),
        transient=True,
    )


def _stderr() -> Console:
    from rich.console import Console

    return Console(stderr=True)


def simulate_with_progress(db: Database, *, force: bool, jobs: int | None, quiet: bool) -> str:
    """:func:`graspmatch.database.held.simulate_database` with a progress bar on stderr (none
    with ``quiet``); the line to print: how many records hold their own object and where the
    verdicts are."""
    import contextlib

    from graspmatch.database.held import simulate_database

    with progress_bar() if not quiet else contextlib.nullcontext() as bar:
        task = bar.add_task("simulate records", total=100.0, item="") if bar is not None else None

        def note(stage: str, frac: float) -> None:
            if bar is not None:
                bar.update(task, completed=100.0 * frac, item=stage)

        verdicts, n_new = simulate_database(db, force=force, jobs=jobs, progress=note)
    held = len(verdicts.records) - len(verdicts.dropped())
    return (
        f"{held} of {len(verdicts.records)} records hold their own object in simulation "
        f"({n_new} simulated now); verdicts in {verdicts.path}; fast mode skips the other "
        f"{len(verdicts.dropped())} as candidate poses"
    )
