"""``graspmatch match [MESH] [--units] [--up] [--region] [--database] [--json] [--top N]``.

Answers "which database grasps fit this object?": every database pose with its matching scores E
(Eq. 1) and E^w (Eq. 3), best (lowest E^w) first (:func:`graspmatch.match.match_scores`).  Scores
are Dist values (Eq. 2) in metres; the table shows them in millimetres, ``--json`` prints a JSON
list of ``{"pose", "E", "Ew"}`` (metres) on stdout and nothing else there.

MESH is a mesh file, or ``builtin:NAME`` for a procedural object of
:data:`graspmatch.database.shapes.SHAPES` (the 17 database objects and the query objects
``mouthwash_bottle``, ``sander``, ``spray_bottle``); without MESH the query is the built-in spray
bottle (whole).  ``--region`` takes a region JSON file or JSON string (object frame, metres), or
``builtin`` for a built-in object's documented region (its grasped or highlighted part).
"""

from __future__ import annotations

import json
from typing import TYPE_CHECKING, Annotated

import typer

if TYPE_CHECKING:
    from rich.console import Console

    from graspmatch.database.store import Database
    from graspmatch.match import PoseScore
    from graspmatch.params import Params
    from graspmatch.query import Query


def match_query(
    query: Query, database: str | Database = "builtin", params: Params | None = None, console: Console | None = None
) -> list[PoseScore]:
    """E and E^w of every pose of ``database`` (a name, a folder or a loaded database) against
    ``query``, best first (progress on stderr)."""
    from rich.console import Console

    from graspmatch.commands.db import build_cache, database_root
    from graspmatch.database.store import Database, load_database
    from graspmatch.match import match_scores, query_features
    from graspmatch.params import Params

    params = params if params is not None else Params()
    err = console or Console(stderr=True)
    db = database if isinstance(database, Database) else load_database(database_root(database))
    build_cache(db, params, console=err)
    with err.status(f"features of {query.label}"):
        qf = query_features(query.object, query.region, params)
    return match_scores(db, qf, params)


def register(app: typer.Typer) -> None:
    """Add the ``match`` command to the CLI."""

    @app.command("match")
    def match_cmd(
        mesh: Annotated[
            str | None, typer.Argument(help="mesh file or builtin:NAME (default: builtin:spray_bottle)")
        ] = None,
        units: Annotated[str, typer.Option("--units", help="mesh units: auto, m, cm, mm")] = "auto",
        up: Annotated[str, typer.Option("--up", help="mesh up axis: auto, +z, +y, ...")] = "auto",
        region: Annotated[
            str | None,
            typer.Option("--region", help="REGION.json, a JSON string, or 'builtin' (a built-in object's part)"),
        ] = None,
        database: Annotated[str, typer.Option("--database", "-d", help="'builtin' or a database folder")] = "builtin",
        as_json: Annotated[
            bool,
            typer.Option(
                "--json",
                help="print a JSON list of {pose, E, Ew} (metres; with held.json also drops_own_object)",
            ),
        ] = False,
        top: Annotated[int | None, typer.Option("--top", min=1, help="show only the best N poses")] = None,
    ) -> None:
        """Which database grasps fit this object? Every pose with E and E^w, best first."""
        from rich.console import Console
        from rich.markup import escape
        from rich.table import Table

        from graspmatch._checks import check_units_up
        from graspmatch.commands.db import warnings_to_stderr
        from graspmatch.query import load_query

        check_units_up(units, up)
        with warnings_to_stderr():
            query = load_query(mesh, units, up, region)
        from graspmatch.commands.db import database_root
        from graspmatch.database.held import load_held
        from graspmatch.database.store import load_database

        db = load_database(database_root(database))
        scores = match_query(query, db)
        if top is not None:
            scores = scores[:top]
        held = load_held(db)
        dropped = held.dropped()
        if as_json:
            extra = (lambda s: {"drops_own_object": s.pose in dropped}) if held.path is not None else (lambda s: {})
            typer.echo(json.dumps([{**s.as_dict(), **extra(s)} for s in scores]))
            return
        obj = query.object
        t = Table(
            title=escape(
                f"{query.label} ({len(obj.mesh.faces)} faces, {query.region_label}) against database {database}"
            )
        )
        t.add_column("rank", justify="right")
        t.add_column("pose")
        t.add_column("E^w (mm)", justify="right")
        t.add_column("E (mm)", justify="right")
        if held.path is not None:  # graspmatch.database.held: fast mode skips records that drop their object
            t.add_column("fast mode")
        for k, s in enumerate(scores, 1):
            row = [str(k), s.pose, f"{s.Ew * 1000:.4f}", f"{s.E * 1000:.4f}"]
            if held.path is not None:
                row.append("skipped: drops its own object" if s.pose in dropped else "")
            t.add_row(*row)
        out = Console()
        (out if out.is_terminal else Console(width=160)).print(t)
