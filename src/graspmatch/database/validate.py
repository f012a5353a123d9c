"""Validation of a database folder (``graspmatch db validate``): every problem, not the first.

:func:`validate_database` checks the database file, every record, its mesh, region, alignment
triangle and contacts, with the same thresholds alignment uses (:class:`~graspmatch.params.Params`).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from graspmatch.database.record import GraspRecord, load_record
from graspmatch.database.store import DB_FORMAT
from graspmatch.errors import DatabaseError, GraspmatchError
from graspmatch.hand.model import HandModel
from graspmatch.params import Params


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
    tri = rec.triangle()  # stored, else the largest-area one: the triangle alignment uses
    missing = [i for i in tri if i not in ids]
    if missing:
        out.append(Problem(where, f"alignment triangle ids {missing} are not contacts of the record (contacts: {ids})"))
    elif len(set(tri)) != 3:
        out.append(Problem(where, f"alignment triangle {list(tri)} repeats a contact"))
    else:
        P = {c.id: np.asarray(c.position) for c in rec.contacts}
        area = 0.5 * np.linalg.norm(np.cross(P[tri[1]] - P[tri[0]], P[tri[2]] - P[tri[0]]))
        if area < params.min_triangle_area_m2:  # the floor alignment applies (align.pose_triangle)
            out.append(
                Problem(
                    where,
                    f"alignment triangle {list(tri)} is degenerate (area {area * 1e4:.3g} "
                    f"cm^2, below {params.min_triangle_area_m2 * 1e4:.3g} cm^2)",
                )
            )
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
        out.append(
            Problem(
                where,
                f"contact {c.id} ({c.name}) is {d[k] * 1000:+.1f} mm from the object "
                f"surface (more than {params.contact_distance_tol_m * 1000:.0f} mm: wrong "
                "units or pose?)",
            )
        )
    return out


def validate_database(path: str | Path, params: Params | None = None) -> ValidationReport:
    """Check a database folder without stopping at the first problem.

    Checks: ``database.json`` is a database file whose ``order`` names existing records; every
    record file loads and validates (rigid ``T_object_hand``, known joints, >= 3 unique contacts
    whose ids and names agree with the hand model); its name matches its file; its mesh exists and
    loads with the record's units and up axis; its region (if any) selects faces; its alignment
    triangle (stored, else the largest-area one) is three distinct contacts spanning at least
    ``params.min_triangle_area_m2`` (the floor alignment applies); every contact lies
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
