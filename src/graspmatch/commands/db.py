"""``graspmatch db``: build, list, show, validate and add to grasp databases (paper Sec. V).

* ``db build [DIR] [--builtin] [--force]``: with ``--builtin``, regenerate the 17 built-in records
  and meshes into DIR (default: the package's built-in database), then build the feature and
  weight cache; without it, (re)build the cache of the database at DIR (default: built-in).
  A cache that is up to date (same content hash) is kept unless ``--force``.
* ``db list [--database builtin|DIR]``: one row per record (name, object, grasp type, contacts,
  region).
* ``db show NAME [--database ...]``: a record's object, contacts, alignment triangle and pose.
* ``db validate [--database ...]``: checks every record
  (:func:`graspmatch.database.validate.validate_database`); exit
  code 1 and a list of the problems when any is found.
* ``db add --mesh FILE --pose POSE.json --database DIR [...]``: the animator's workflow
  (:func:`graspmatch.database.add.add_grasp`).
* ``db simulate --database DIR [--jobs N] [--force]``: every record on its own object in MuJoCo,
  the verdicts in ``DIR/held.json`` (:mod:`graspmatch.database.held`; fast mode skips the records
  that drop their object).
* ``db import FORMAT ...``: build a database from another dataset's grasps
  (:mod:`graspmatch.commands.db_import`; ``ycb-affordance``).

``--database`` takes ``builtin`` (the shipped database), ``ycb-affordance`` (once imported) or a
database folder.
"""

from __future__ import annotations

import json
import time
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from graspmatch.commands._ui import progress_bar

if TYPE_CHECKING:
    from rich.console import Console
    from rich.table import Table

    from graspmatch.database.record import GraspRecord
    from graspmatch.database.store import Database
    from graspmatch.params import Params

DatabaseOpt = Annotated[
    str, typer.Option("--database", "-d", help="'builtin', 'ycb-affordance' (once imported) or a database folder")
]


def _stderr() -> Console:
    from rich.console import Console

    return Console(stderr=True)


def _stdout() -> Console:
    """Console for tables on stdout (160 columns wide when not a terminal, e.g. piped)."""
    from rich.console import Console

    c = Console()
    return c if c.is_terminal else Console(width=160)


@contextmanager
def warnings_to_stderr() -> Iterator[None]:
    """Print Python warnings raised inside (e.g. the units assumed for a mesh) as one
    ``warning: ...`` line each on stderr."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            yield
        finally:
            for w in caught:
                typer.secho(f"warning: {w.message}", fg=typer.colors.YELLOW, err=True)


def database_root(database: str) -> Path:
    """Folder of ``--database`` (``builtin`` is the shipped one; ``ycb-affordance`` a built one)."""
    from graspmatch.database.store import resolve_database_path

    return resolve_database_path(database)


def build_cache(
    db: Database,
    params: Params | None = None,
    *,
    force: bool = False,
    prune: bool = False,
    console: Console | None = None,
) -> tuple[Path, bool]:
    """Build (or reuse) the feature and weight cache of ``db``, with a progress bar on stderr.

    Returns the cache file and whether it was rebuilt.  With ``prune``, the database's other
    caches (other content hashes) in its own ``cache/`` folder are removed.
    """
    from graspmatch.params import Params

    params = params if params is not None else Params()
    cache = db.cache_path(params)
    rebuilt = force or not cache.exists()
    if force and cache.exists():
        cache.unlink()
    if rebuilt:
        with progress_bar(console) as bar:
            task = bar.add_task("features and weights", total=len(db), item="")
            done = [0]

            def step(name: str) -> None:  # called before each record
                bar.update(task, completed=done[0], item=name)
                done[0] += 1

            db.pose_features(params, progress=step)
            bar.update(task, completed=len(db))
    else:
        db.pose_features(params)
    if prune and cache.parent.resolve() == (db.root / "cache").resolve():
        for old in cache.parent.glob("match-*.npz"):
            if old.name != cache.name:
                old.unlink()
    return cache, rebuilt


# --------------------------------------------------------------------------------------------
# validation
# --------------------------------------------------------------------------------------------


# --------------------------------------------------------------------------------------------
# printing
# --------------------------------------------------------------------------------------------


def records_table(db: Database) -> Table:
    """Rich table of a database's records (with ``held.json``, whether each record holds its own
    object in simulation: held directions of 6, "-" for a record without a current verdict)."""
    from rich.table import Table

    from graspmatch.database.held import load_held

    held = load_held(db)
    t = Table(title=f"{db.name} ({len(db)} grasps) - {db.root}")
    columns: list[tuple[str, dict[str, Any]]] = [
        ("name", {}),
        ("object", {}),
        ("grasp type", {}),
        ("contacts", {"justify": "right"}),
        ("region", {}),
    ]
    if held.path is not None:
        columns.append(("holds its object (dirs)", {"justify": "right"}))
    for col, kw in columns:
        t.add_column(col, **kw)
    for r in db.records:
        row = [r.name, r.object.mesh, r.grasp_type, str(len(r.contacts)), "yes" if r.region is not None else "no"]
        if held.path is not None:
            v = held.records.get(r.name)
            row.append("-" if v is None else f"{'yes' if v['held'] else 'no'} ({v['held_directions']})")
        t.add_row(*row)
    return t


def _fmt_vec(v: Any, scale: float = 1.0, digits: int = 1) -> str:
    return "(" + ", ".join(f"{x * scale:.{digits}f}" for x in v) + ")"


def show_record(console: Console, db: Database, rec: GraspRecord) -> None:
    """Print a record summary: object, region, hand, contacts, triangle, pose, provenance."""
    import numpy as np
    from rich.markup import escape
    from rich.table import Table

    o = rec.object
    path = db.root / "records" / f"{rec.name}.json"
    console.print(f"[bold]{escape(rec.name)}[/bold]  grasp type: {escape(rec.grasp_type)}  ({escape(str(path))})")
    mass = f", mass {o.mass_kg:.3g} kg" if o.mass_kg is not None else ""
    console.print(escape(f"object: {o.mesh} (units {o.units}, up {o.up}{mass})"))
    console.print("region: " + ("whole object" if rec.region is None else escape(json.dumps(rec.region))))
    h = rec.hand
    console.print(f"hand: {h.side}, length {h.length_m * 1000:.0f} mm, breadth {h.breadth_m * 1000:.0f} mm")
    tri = rec.triangle()
    t = Table(title=f"{len(rec.contacts)} contacts (object frame)")
    for col in ("id", "name", "position (mm)", "normal", "triangle"):
        t.add_column(col, justify="right" if col == "id" else "left")
    for c in rec.contacts:
        t.add_row(
            str(c.id), c.name, _fmt_vec(c.position, 1000.0), _fmt_vec(c.normal, 1.0, 2), "*" if c.id in tri else ""
        )
    console.print(t)
    names = {c.id: c.name for c in rec.contacts}
    src = "stored" if rec.alignment_triangle is not None else "largest area"
    console.print(f"alignment triangle ({src}): " + ", ".join(f"{i} {names.get(i, '?')}" for i in tri))
    T = rec.T
    console.print("T_object_hand (rotation; translation in mm):")
    for row in range(3):
        console.print("  [" + "  ".join(f"{T[row, k]:+.4f}" for k in range(3)) + f"]  {T[row, 3] * 1000:+8.1f}")
    nz = {k: v for k, v in rec.joint_angles.items() if abs(v) > 1e-9}
    angles = ", ".join(f"{k} {np.degrees(v):.1f}" for k, v in nz.items()) or "all zero"
    console.print(f"joint angles (deg): {angles}")
    if rec.provenance:
        console.print(escape("provenance: " + ", ".join(f"{k}: {v}" for k, v in rec.provenance.items())))


# --------------------------------------------------------------------------------------------
# commands
# --------------------------------------------------------------------------------------------


db_app = typer.Typer(help="Build, inspect, validate and extend grasp databases.", no_args_is_help=True)


@db_app.command("build")
def build_cmd(
    directory: Annotated[Path | None, typer.Argument(help="database folder (default: the built-in one)")] = None,
    builtin: Annotated[
        bool, typer.Option("--builtin", help="regenerate the 17 built-in records into the folder first")
    ] = False,
    force: Annotated[bool, typer.Option("--force", help="rebuild the cache even if it is up to date")] = False,
) -> None:
    """Regenerate the built-in database (--builtin) and/or build the feature and weight cache."""
    from graspmatch.database.store import builtin_database_path, load_database

    root = directory if directory is not None else builtin_database_path()
    err = _stderr()
    t0 = time.perf_counter()
    if builtin:
        from graspmatch.database.builtin import BUILTIN_GRASPS
        from graspmatch.database.generate import build_builtin_database

        with progress_bar(err) as bar:
            task = bar.add_task("built-in grasps", total=len(BUILTIN_GRASPS), item="")
            done = [0]

            def step(name: str) -> None:  # called before each record
                bar.update(task, completed=done[0], item=name)
                done[0] += 1

            records = build_builtin_database(root, progress=step)
            bar.update(task, completed=len(BUILTIN_GRASPS))
        typer.echo(f"wrote {len(records)} built-in records to {root}")
    db = load_database(root)
    cache, rebuilt = build_cache(db, force=force, prune=True, console=err)
    what = "built" if rebuilt else "up to date"
    typer.echo(f"cache {what}: {cache} ({len(db)} grasps, {time.perf_counter() - t0:.1f} s)")


@db_app.command("list")
def list_cmd(database: DatabaseOpt = "builtin") -> None:
    """List the records: name, object, grasp type, contact count, region."""
    from graspmatch.database.store import load_database

    db = load_database(database_root(database))
    _stdout().print(records_table(db))


@db_app.command("show")
def show_cmd(name: Annotated[str, typer.Argument(help="record name")], database: DatabaseOpt = "builtin") -> None:
    """Show one record: contacts with names, alignment triangle, pose."""
    from graspmatch.database.store import load_database

    db = load_database(database_root(database))
    show_record(_stdout(), db, db.record(name))


@db_app.command("validate")
def validate_cmd(database: DatabaseOpt = "builtin") -> None:
    """Check every record (loads, mesh, contacts, region, triangle); exit 1 listing problems."""
    from graspmatch.database.validate import validate_database

    report = validate_database(database_root(database))
    if report.ok:
        typer.echo(f"{report.root}: {report.records_checked} records, no problems")
        _note_unsimulated(report.root)
        return
    typer.echo(f"{report.root}: {len(report.problems)} problem(s) in {report.records_checked} records:")
    for p in report.problems:
        typer.echo(f"  {p}")
    typer.secho(
        f"error: {report.root}: {len(report.problems)} problem(s) found (listed on stdout)",
        fg=typer.colors.RED,
        err=True,
    )
    raise typer.Exit(1)


def _note_unsimulated(root: Path) -> None:
    """With held.json, a line on stderr naming the records without a current verdict."""
    from graspmatch.database.held import load_held
    from graspmatch.database.store import load_database

    db = load_database(root)
    held = load_held(db)
    missing = [n for n in db.names if n not in held.records]
    if held.path is not None and missing:
        shown = ", ".join(missing[:5]) + (f" and {len(missing) - 5} more" if len(missing) > 5 else "")
        typer.secho(
            f"note: {len(missing)} record(s) have no current simulation verdict in {held.path} ({shown}): "
            f"'graspmatch db simulate --database {root}' tests them",
            fg=typer.colors.YELLOW,
            err=True,
        )


@db_app.command("simulate")
def simulate_cmd(
    database: Annotated[
        str, typer.Option("--database", "-d", help="'ycb-affordance' (once imported) or a database folder")
    ],
    jobs: Annotated[int, typer.Option("--jobs", min=0, help="worker processes (0: every core)")] = 0,
    force: Annotated[bool, typer.Option("--force", help="simulate every record again")] = False,
    quiet: Annotated[bool, typer.Option("--quiet", help="no progress bar")] = False,
) -> None:
    """Simulate every record on its own object (MuJoCo) and write held.json: fast mode then skips
    the records that drop it as candidate poses."""
    from graspmatch.database.store import builtin_database_path, load_database
    from graspmatch.errors import OptionError

    root = database_root(database)
    if root.resolve() == builtin_database_path().resolve():
        raise OptionError(
            "--database builtin: the built-in database is part of the package; copy it first "
            "('graspmatch db build DIR --builtin') and simulate the copy"
        )
    db = load_database(root)
    from graspmatch.commands._ui import simulate_with_progress

    typer.echo(simulate_with_progress(db, force=force, jobs=jobs, quiet=quiet))


@db_app.command("add")
def add_cmd(
    mesh: Annotated[Path, typer.Option("--mesh", help="the grasped object's mesh file")],
    pose: Annotated[Path, typer.Option("--pose", help="POSE.json: T_object_hand, joint_angles (and hand)")],
    database: Annotated[Path, typer.Option("--database", "-d", help="database folder (created if absent)")],
    region: Annotated[str | None, typer.Option("--region", help="grasped part: REGION.json or a JSON string")] = None,
    name: Annotated[str | None, typer.Option("--name", help="record name (default: the mesh file name)")] = None,
    units: Annotated[str, typer.Option("--units", help="mesh units: auto, m, cm, mm")] = "auto",
    up: Annotated[str, typer.Option("--up", help="mesh up axis: auto, +z, +y, ...")] = "auto",
    grasp_type: Annotated[
        str, typer.Option("--grasp-type", help="e.g. power_cylinder, power_sphere, flat")
    ] = "unknown",
    contact_distance: Annotated[
        float, typer.Option("--contact-distance", min=0.0, help="contact distance to the surface (mm)")
    ] = 5.0,
    mass: Annotated[float | None, typer.Option("--mass", help="object mass (kg)")] = None,
    replace: Annotated[bool, typer.Option("--replace", help="overwrite a record of the same name")] = False,
) -> None:
    """Add a grasp: contacts are found automatically near the surface (the animator's workflow)."""
    from graspmatch._checks import check_mass, check_units_up
    from graspmatch.database.add import add_grasp, read_pose_file
    from graspmatch.errors import OptionError

    check_units_up(units, up)
    check_mass(mass)
    for option, path in (("--mesh", mesh), ("--pose", pose)):  # ('' arrives as '.')
        if path.is_dir():
            raise OptionError(f"{option} {str(path)!r}: is a folder; give a file")

    p = read_pose_file(pose)
    with _stderr().status("finding contacts"), warnings_to_stderr():
        rec = add_grasp(
            database,
            mesh,
            p.T,
            p.q,
            name=name,
            units=units,
            up=up,
            region=region,
            grasp_type=grasp_type,
            hand=p.hand.params(),
            contact_distance_m=contact_distance / 1000.0,
            mass_kg=mass,
            replace=replace,
            provenance={"pose_file": str(pose)},
        )
    names = ", ".join(c.name for c in rec.contacts)
    typer.echo(f"added {rec.name} to {database}: {len(rec.contacts)} contacts ({names})")
    pen = float(rec.provenance.get("max_contact_penetration_m", 0.0))
    if pen > contact_distance / 1000.0:
        _stderr().print(
            f"[yellow]warning:[/yellow] a potential contact point is {pen * 1000:.1f} mm inside "
            "the object; check the pose"
        )
    typer.echo("the feature cache is rebuilt on the next 'graspmatch db build' or 'graspmatch match'")
    if (Path(database) / "held.json").is_file():
        typer.echo(
            f"the database has simulation verdicts (held.json) but none for {rec.name}: "
            f"'graspmatch db simulate --database {database}' tests it"
        )


def register(app: typer.Typer) -> None:
    """Add the ``db`` command group to the CLI."""
    from graspmatch.commands.db_import import register_import

    register_import(db_app)
    app.add_typer(db_app, name="db")
