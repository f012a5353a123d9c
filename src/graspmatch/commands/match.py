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
from dataclasses import dataclass
from typing import Annotated

import typer
from rich.console import Console
from rich.markup import escape
from rich.table import Table

from graspmatch.errors import OptionError
from graspmatch.match import PoseScore
from graspmatch.objects import GraspObject
from graspmatch.params import Params
from graspmatch.region import Region

#: Query used when no MESH is given (the paper's Fig. 1 / Sec. VI-B object).
DEFAULT_QUERY = "builtin:spray_bottle"
BUILTIN_PREFIX = "builtin:"


@dataclass(frozen=True)
class Query:
    """A query object and the faces to match (None: the whole object).

    Attributes:
        object: the object (metres, object frame).
        region: the part to match, or None for the whole object.
        label: how to name it in messages (file path or ``builtin:NAME``).
        region_label: ``whole object`` or the region's source.
    """

    object: GraspObject
    region: Region | None
    label: str
    region_label: str


def builtin_object(name: str) -> GraspObject:
    """The procedural built-in object ``name`` (see :data:`~graspmatch.database.shapes.SHAPES`)."""
    from graspmatch.database.shapes import SHAPES
    from graspmatch.objects import object_from_mesh

    if name not in SHAPES:
        raise OptionError(f"{BUILTIN_PREFIX}{name}: no such built-in object; built-in objects: {', '.join(SHAPES)}")
    return object_from_mesh(SHAPES[name].build(), name=name)


def load_query(mesh: str | None = None, units: str = "auto", up: str = "auto",
               region: str | None = None) -> Query:
    """The query of ``graspmatch match``: a mesh file or ``builtin:NAME`` (default: the spray
    bottle), and optionally a region (a JSON file or string, or ``builtin``)."""
    from graspmatch.objects import load_object
    from graspmatch.region import load_region, region_from_dict

    spec = mesh if mesh else DEFAULT_QUERY
    shape_region = None
    if spec.startswith(BUILTIN_PREFIX):
        from graspmatch.database.shapes import SHAPES

        name = spec[len(BUILTIN_PREFIX):]
        obj = builtin_object(name)
        shape_region = SHAPES[name].region
    else:
        obj = load_object(spec, units=units, up=up)
    if region is None:
        return Query(obj, None, spec, "whole object")
    if region.strip() == "builtin":
        if not spec.startswith(BUILTIN_PREFIX):
            raise OptionError("--region builtin needs a built-in object (MESH given as builtin:NAME)")
        if shape_region is None:
            return Query(obj, None, spec, "whole object (the built-in region of this object)")
        r = region_from_dict(shape_region, f"built-in region of {spec}")
        r.face_mask(obj)  # selects faces (RegionError otherwise)
        return Query(obj, r, spec, "built-in region")
    r = load_region(region)
    r.face_mask(obj)
    return Query(obj, r, spec, r.source)


def match_query(query: Query, database: str = "builtin", params: Params | None = None,
                console: Console | None = None) -> list[PoseScore]:
    """E and E^w of every pose of ``database`` against ``query``, best first (progress on stderr)."""
    from graspmatch.commands.db import build_cache, database_root
    from graspmatch.database.store import load_database
    from graspmatch.match import match_scores, query_features

    params = params if params is not None else Params()
    err = console or Console(stderr=True)
    db = load_database(database_root(database))
    build_cache(db, params, console=err)
    with err.status(f"features of {query.label}"):
        qf = query_features(query.object, query.region, params)
    return match_scores(db, qf, params)


def register(app: typer.Typer) -> None:
    """Add the ``match`` command to the CLI."""

    @app.command("match")
    def match_cmd(
        mesh: Annotated[str | None, typer.Argument(
            help="mesh file or builtin:NAME (default: builtin:spray_bottle)")] = None,
        units: Annotated[str, typer.Option("--units", help="mesh units: auto, m, cm, mm")] = "auto",
        up: Annotated[str, typer.Option("--up", help="mesh up axis: auto, +z, +y, ...")] = "auto",
        region: Annotated[str | None, typer.Option(
            "--region", help="REGION.json, a JSON string, or 'builtin' (a built-in object's part)")] = None,
        database: Annotated[str, typer.Option("--database", "-d", help="'builtin' or a database folder")] = "builtin",
        as_json: Annotated[bool, typer.Option("--json", help="print a JSON list of {pose, E, Ew} (metres)")] = False,
        top: Annotated[int | None, typer.Option("--top", min=1, help="show only the best N poses")] = None,
    ) -> None:
        """Which database grasps fit this object? Every pose with E and E^w, best first."""
        from graspmatch._checks import check_units_up
        from graspmatch.commands.db import warnings_to_stderr

        check_units_up(units, up)
        with warnings_to_stderr():
            query = load_query(mesh, units, up, region)
        scores = match_query(query, database)
        if top is not None:
            scores = scores[:top]
        if as_json:
            typer.echo(json.dumps([s.as_dict() for s in scores]))
            return
        obj = query.object
        t = Table(title=escape(f"{query.label} ({len(obj.mesh.faces)} faces, {query.region_label}) "
                               f"against database {database}"))
        t.add_column("rank", justify="right")
        t.add_column("pose")
        t.add_column("E^w (mm)", justify="right")
        t.add_column("E (mm)", justify="right")
        for k, s in enumerate(scores, 1):
            t.add_row(str(k), s.pose, f"{s.Ew * 1000:.4f}", f"{s.E * 1000:.4f}")
        out = Console()
        (out if out.is_terminal else Console(width=160)).print(t)
