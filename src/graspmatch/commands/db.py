"""``graspmatch db``: build, list, show, validate and add to grasp databases (paper Sec. V).

* ``db build [DIR] [--builtin] [--force]``: with ``--builtin``, regenerate the 17 built-in records
  and meshes into DIR (default: the package's built-in database), then build the feature and
  weight cache; without it, (re)build the cache of the database at DIR (default: built-in).
  A cache that is up to date (same content hash) is kept unless ``--force``.
* ``db list [--database builtin|DIR]``: one row per record (name, object, grasp type, contacts,
  region).
* ``db show NAME [--database ...]``: a record's object, contacts, alignment triangle and pose.
* ``db validate [--database ...]``: checks every record (see :func:`validate_database`); exit
  code 1 and a list of the problems when any is found.
* ``db add --mesh FILE --pose POSE.json --database DIR [...]``: the animator's workflow
  (:func:`graspmatch.database.add.add_grasp`).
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
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer
from rich.console import Console
from rich.markup import escape
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from graspmatch.database.record import GraspRecord, load_record
from graspmatch.database.store import DB_FORMAT, Database, builtin_database_path, load_database
from graspmatch.errors import DatabaseError, GraspmatchError
from graspmatch.hand.model import HandModel
from graspmatch.params import Params

DatabaseOpt = Annotated[
    str, typer.Option("--database", "-d", help="'builtin', 'ycb-affordance' (once imported) or a database folder")
]


def _stderr() -> Console:
    return Console(stderr=True)


def _stdout() -> Console:
    """Console for tables on stdout (160 columns wide when not a terminal, e.g. piped)."""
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


def progress_bar(console: Console | None = None) -> Progress:
    """A rich progress bar on stderr (transient)."""
    return Progress(
        TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
        TextColumn("{task.fields[item]}"), TimeElapsedColumn(),
        console=console or _stderr(), transient=True,
    )


def database_root(database: str) -> Path:
    """Folder of ``--database`` (``builtin`` is the shipped one; ``ycb-affordance`` a built one)."""
    from graspmatch.database.store import resolve_database_path

    return resolve_database_path(database)


def build_cache(db: Database, params: Params | None = None, *, force: bool = False, prune: bool = False,
                console: Console | None = None) -> tuple[Path, bool]:
    """Build (or reuse) the feature and weight cache of ``db``, with a progress bar on stderr.

    Returns the cache file and whether it was rebuilt.  With ``prune``, the database's other
    caches (other content hashes) in its own ``cache/`` folder are removed.
    """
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


@dataclass(frozen=True)
class Problem:
    """One problem found by :func:`validate_database`: where (a file) and what."""

    where: str
    problem: str

    def __str__(self) -> str:
        return f"{self.where}: {self.problem}"


@dataclass(frozen=True)
class ValidationReport:
    """Result of :func:`validate_database`: how many records were checked and the problems."""

    root: Path
    records_checked: int
    problems: tuple[Problem, ...]

    @property
    def ok(self) -> bool:
        return not self.problems


def _check_record(root: Path, path: Path, rec: GraspRecord, params: Params) -> list[Problem]:
    from graspmatch.objects import load_object
    from graspmatch.region import Region

    where = str(path)
    out: list[Problem] = []
    if rec.name != path.stem:
        out.append(Problem(where, f"record name {rec.name!r} differs from the file name {path.stem!r}"))
    names = HandModel(rec.hand.params()).contact_names
    for c in rec.contacts:
        if names[c.id] != c.name:
            out.append(Problem(where, f"contact id {c.id} is {names[c.id]!r}, not {c.name!r}"))
    ids = [c.id for c in rec.contacts]
    tri = rec.alignment_triangle
    if tri is not None:
        missing = [i for i in tri if i not in ids]
        if missing:
            out.append(Problem(where, f"alignment triangle ids {missing} are not contacts of the record "
                               f"(contacts: {ids})"))
        elif len(set(tri)) != 3:
            out.append(Problem(where, f"alignment triangle {list(tri)} repeats a contact"))
        else:
            P = {c.id: np.asarray(c.position) for c in rec.contacts}
            area = 0.5 * np.linalg.norm(np.cross(P[tri[1]] - P[tri[0]], P[tri[2]] - P[tri[0]]))
            if area < 1e-8:
                out.append(Problem(where, f"alignment triangle {list(tri)} is degenerate (area {area:.2g} m^2)"))
    mesh = (root / rec.object.mesh).resolve()
    if not mesh.is_file():
        out.append(Problem(where, f"mesh {rec.object.mesh} not found (looked for {mesh})"))
        return out
    try:
        obj = load_object(mesh, units=rec.object.units, up=rec.object.up, name=rec.name)
    except GraspmatchError as e:
        out.append(Problem(where, f"mesh {rec.object.mesh} does not load: {e}"))
        return out
    if rec.region is not None:
        try:
            Region.model_validate(rec.region).face_mask(obj, base_dir=root)
        except GraspmatchError as e:
            out.append(Problem(where, f"region: {e}"))
        except ValueError as e:  # pydantic ValidationError
            out.append(Problem(where, f"region is not a valid region spec: {str(e).splitlines()[0]}"))
    d = obj.signed_distance(rec.contact_positions).distance
    far = np.flatnonzero(np.abs(d) > params.contact_distance_tol_m)
    for k in far:
        c = rec.contacts[k]
        out.append(Problem(where, f"contact {c.id} ({c.name}) is {d[k] * 1000:+.1f} mm from the object "
                           f"surface (more than {params.contact_distance_tol_m * 1000:.0f} mm: wrong "
                           "units or pose?)"))
    return out


def validate_database(path: str | Path, params: Params | None = None) -> ValidationReport:
    """Check a database folder without stopping at the first problem.

    Checks: ``database.json`` is a database file whose ``order`` names existing records; every
    record file loads and validates (rigid ``T_object_hand``, known joints, >= 3 unique contacts
    whose ids and names agree with the hand model); its name matches its file; its mesh exists and
    loads with the record's units and up axis; its region (if any) selects faces; its alignment
    triangle is three distinct contacts spanning a non-degenerate triangle; every contact lies
    within ``params.contact_distance_tol_m`` (1 cm) of the mesh surface.
    """
    params = params if params is not None else Params()
    root = Path(path)
    problems: list[Problem] = []
    meta_path = root / "database.json"
    if not meta_path.is_file():
        return ValidationReport(root, 0, (Problem(str(root), "not a graspmatch database (no database.json)"),))
    try:
        meta = json.loads(meta_path.read_text())
    except json.JSONDecodeError as e:
        return ValidationReport(root, 0, (Problem(str(meta_path), f"not valid JSON ({e.msg})"),))
    if not isinstance(meta, dict) or meta.get("format") != DB_FORMAT:
        fmt = meta.get("format") if isinstance(meta, dict) else None
        problems.append(Problem(str(meta_path), f"format is {fmt!r}, expected {DB_FORMAT!r}"))
        meta = meta if isinstance(meta, dict) else {}
    files = sorted((root / "records").glob("*.json"))
    if not files:
        problems.append(Problem(str(root), "the database has no records (records/*.json)"))
    stems = {f.stem for f in files}
    for n in meta.get("order", []) or []:
        if n not in stems:
            problems.append(Problem(str(meta_path), f"order lists {n!r}, but there is no records/{n}.json"))
    for f in files:
        try:
            rec = load_record(f)
        except DatabaseError as e:
            problems.append(Problem(str(f), str(e).removeprefix(f"{f}: ")))
            continue
        problems.extend(_check_record(root, f, rec, params))
    return ValidationReport(root, len(files), tuple(problems))


# --------------------------------------------------------------------------------------------
# printing
# --------------------------------------------------------------------------------------------


def records_table(db: Database) -> Table:
    """Rich table of a database's records."""
    t = Table(title=f"{db.name} ({len(db)} grasps) - {db.root}")
    columns: tuple[tuple[str, dict[str, Any]], ...] = (
        ("name", {}), ("object", {}), ("grasp type", {}), ("contacts", {"justify": "right"}), ("region", {}))
    for col, kw in columns:
        t.add_column(col, **kw)
    for r in db.records:
        t.add_row(r.name, r.object.mesh, r.grasp_type, str(len(r.contacts)),
                  "yes" if r.region is not None else "no")
    return t


def _fmt_vec(v: Any, scale: float = 1.0, digits: int = 1) -> str:
    return "(" + ", ".join(f"{x * scale:.{digits}f}" for x in v) + ")"


def show_record(console: Console, db: Database, rec: GraspRecord) -> None:
    """Print a record summary: object, region, hand, contacts, triangle, pose, provenance."""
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
        t.add_row(str(c.id), c.name, _fmt_vec(c.position, 1000.0), _fmt_vec(c.normal, 1.0, 2),
                  "*" if c.id in tri else "")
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
    db = load_database(database_root(database))
    _stdout().print(records_table(db))


@db_app.command("show")
def show_cmd(name: Annotated[str, typer.Argument(help="record name")], database: DatabaseOpt = "builtin") -> None:
    """Show one record: contacts with names, alignment triangle, pose."""
    db = load_database(database_root(database))
    show_record(_stdout(), db, db.record(name))


@db_app.command("validate")
def validate_cmd(database: DatabaseOpt = "builtin") -> None:
    """Check every record (loads, mesh, contacts, region, triangle); exit 1 listing problems."""
    report = validate_database(database_root(database))
    if report.ok:
        typer.echo(f"{report.root}: {report.records_checked} records, no problems")
        return
    typer.echo(f"{report.root}: {len(report.problems)} problem(s) in {report.records_checked} records:")
    for p in report.problems:
        typer.echo(f"  {p}")
    raise typer.Exit(1)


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
    from graspmatch.database.add import add_grasp, read_pose_file

    p = read_pose_file(pose)
    with _stderr().status("finding contacts"), warnings_to_stderr():
        rec = add_grasp(database, mesh, p.T_object_hand, p.q, name=name, units=units, up=up,
                        region=region, grasp_type=grasp_type, hand=p.hand,
                        contact_distance_m=contact_distance / 1000.0, mass_kg=mass, replace=replace,
                        provenance={"pose_file": str(pose)})
    names = ", ".join(c.name for c in rec.contacts)
    typer.echo(f"added {rec.name} to {database}: {len(rec.contacts)} contacts ({names})")
    pen = float(rec.provenance.get("max_contact_penetration_m", 0.0))
    if pen > contact_distance / 1000.0:
        _stderr().print(f"[yellow]warning:[/yellow] a potential contact point is {pen * 1000:.1f} mm inside "
                        "the object; check the pose")
    typer.echo("the feature cache is rebuilt on the next 'graspmatch db build' or 'graspmatch match'")


def register(app: typer.Typer) -> None:
    """Add the ``db`` command group to the CLI."""
    from graspmatch.commands.db_import import register_import

    register_import(db_app)
    app.add_typer(db_app, name="db")
