"""``graspmatch batch INPUT... --out DIR``: grasps for many objects, resumable, on Dask.

Every option of ``graspmatch synthesize`` (except MESH, ``--out``, ``--json`` and ``--quiet``)
is an option of ``batch`` too: the command's signature is built from ``synthesize``'s, so an
option added there appears here without an edit.  See :mod:`graspmatch.catalogue`.
"""

from __future__ import annotations

import inspect
from pathlib import Path
from typing import Annotated, Any

import typer

from graspmatch.commands import synthesize as _synth

#: synthesize command parameters that batch does not take over (it has its own or none).
_NOT_PASSED = ("mesh", "out", "json_out", "quiet", "force")  # batch writes its own folders

#: CLI parameter name -> synthesize() keyword, where they differ.
_RENAMED = {"mass": "mass_kg"}


def _batch_impl(
    inputs: Annotated[
        list[str],
        typer.Argument(
            help="Mesh files, folders (searched for mesh files), CSV manifests (path[,units,up,mass_kg,region]) "
            "or builtin:NAME.",
            show_default=False,
        ),
    ],
    out: Annotated[Path, typer.Option(help="Output folder: DIR/<object>/, summary.csv/.json, index.html.")],
    workers: Annotated[
        int | None,
        typer.Option(help="Worker processes of the local Dask cluster (default: the cores; 0: no Dask, this process)."),
    ] = None,
    scheduler: Annotated[
        str | None,
        typer.Option(help="tcp://HOST:PORT of an existing Dask scheduler to run on instead of a local cluster."),
    ] = None,
    retry_failed: Annotated[
        bool,
        typer.Option("--retry-failed", help="Redo objects that failed last time (finished ones are always skipped)."),
    ] = False,
    quiet: Annotated[bool, typer.Option("--quiet", help="No progress bar and no closing line.")] = False,
    **synth_options: Any,
) -> None:
    """Synthesise grasps for every object of INPUTS into --out, in parallel; rerun to resume."""
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    from graspmatch.catalogue import batch

    options = {_RENAMED.get(k, k): v for k, v in synth_options.items()}
    err = Console(stderr=True)
    failures = 0
    with Progress(
        TextColumn("batch"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("[red]{task.fields[failed]} failed"),
        TextColumn("{task.fields[last]}"),
        TimeElapsedColumn(),
        TextColumn("ETA"),
        TimeRemainingColumn(),
        console=err,
        disable=quiet,
        transient=False,
    ) as prog:
        # The bar counts the objects run now (so the ETA is theirs); skipped ones are only counted.
        bar = prog.add_task("batch", total=None, failed=0, last="")
        skipped = 0

        def started(to_run: int, total: int) -> None:
            prog.update(bar, total=to_run, last=f"({total - to_run} of {total} already done)")

        def result(row: dict[str, Any], done: int, total: int) -> None:
            nonlocal failures, skipped
            if row["status"] != "ok":
                failures += 1
            if row.get("resumed"):
                skipped += 1
                return
            prog.update(
                bar, advance=1, failed=failures, last=f"{row['object']}: {row['status']}, {row.get('seconds', 0):.1f} s"
            )

        rows = batch(
            inputs,
            out,
            workers=workers,
            scheduler=scheduler,
            retry_failed=retry_failed,
            on_result=result,
            on_start=started,
            **options,
        )
    n_bad = sum(r["status"] != "ok" for r in rows)
    if not quiet:
        con = Console()
        con.print(
            f"{len(rows) - n_bad} of {len(rows)} objects ok, {n_bad} failed; "
            f"{sum(bool(r.get('resumed')) for r in rows)} skipped as already done. "
            f"Wrote {out}/summary.csv, summary.json and index.html"
        )
        for r in rows:
            if r["status"] != "ok":
                con.print(f"  [red]{r['object']}[/red]: {r['reason']}")
    if n_bad:
        raise typer.Exit(1)


def _signature() -> inspect.Signature:
    """batch's own parameters followed by synthesize's options."""
    own = inspect.signature(_batch_impl, eval_str=True)
    theirs = inspect.signature(_synth.synthesize_cmd, eval_str=True)
    params = [p for p in own.parameters.values() if p.kind is not inspect.Parameter.VAR_KEYWORD]
    names = {p.name for p in params}
    for p in theirs.parameters.values():
        if p.name in _NOT_PASSED or p.name in names:
            continue
        params.append(p.replace(kind=inspect.Parameter.KEYWORD_ONLY))
    return own.replace(parameters=params)


def batch_cmd(**kwargs: Any) -> None:
    _batch_impl(**kwargs)  # batch's own parameters by name, every other one is a synthesize option


batch_cmd.__doc__ = _batch_impl.__doc__
batch_cmd.__signature__ = _signature()  # type: ignore[attr-defined]


def register(app: typer.Typer) -> None:
    app.command("batch")(batch_cmd)
