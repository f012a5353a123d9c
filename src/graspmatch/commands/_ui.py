"""Small terminal helpers shared by the command modules (rich is imported only when used)."""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from rich.console import Console
    from rich.progress import Progress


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
