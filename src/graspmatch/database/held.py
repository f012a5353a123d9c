"""Which records of a database hold their own object in simulation (ours, not the paper's).

A record is a grasp of one object. Retargeted to our hand (``graspmatch db import``) or posed by
hand (``graspmatch db add``), it may no longer hold that object: on the imported YCB-Affordance
database, 58 % of the people's grasps of 11 YCB objects hold theirs in MuJoCo (the README's
physical validation). Such a record transfers badly. Measured on the imported database, leave one
object out, 8 YCB scans, seeds 0 and 1, every ranked grasp simulated (session 16): the grasps
synthesised from records that hold their own object held the new one in 83 of 95 cases (87 %),
those from records that drop it in 12 of 39 (31 %).

:func:`simulate_database` runs every record on its own object through the protocol of
:mod:`graspmatch.simulate` (the record's joint angles and wrist pose, the record's hand size,
mass ``object.mass_kg`` or :func:`graspmatch.quality.task.object_mass`, mu 0.5; held under
gravity along -z) and writes the verdicts to ``held.json`` in the database folder, each with a
hash of the record and of its mesh (a verdict whose record or mesh changed is ignored).
:meth:`HeldVerdicts.dropped` lists the records that drop their object; fast mode does not try
them as candidate poses (``Params.skip_dropped_records``); paper mode, and databases without
``held.json`` (the built-in one), try every record.

File format (JSON)::

    {"format": "graspmatch.held", "version": 1, "protocol": {...},
     "records": {NAME: {"hash": HEX, "held": bool, "held_directions": int, "error": str|null}}}
"""

from __future__ import annotations

import hashlib
import json
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Final

if TYPE_CHECKING:
    from graspmatch.database.record import GraspRecord
    from graspmatch.database.store import Database

HELD_FILE: Final = "held.json"
HELD_FORMAT: Final = "graspmatch.held"
HELD_VERSION: Final = 1


#: mesh file digests by (path, modification time, size): the records of one object share it
_MESH_DIGESTS: dict[tuple[str, int, int], bytes] = {}


def _mesh_digest(p: Path) -> bytes:
    if not p.is_file():
        return b"<no mesh>"
    st = p.stat()
    key = (str(p), st.st_mtime_ns, st.st_size)
    if key not in _MESH_DIGESTS:
        _MESH_DIGESTS[key] = hashlib.sha256(p.read_bytes()).digest()
    return _MESH_DIGESTS[key]


def record_hash(db: Database, rec: GraspRecord) -> str:
    """SHA-256 of a record (its JSON) and of its mesh file's bytes."""
    h = hashlib.sha256(rec.model_dump_json().encode())
    h.update(_mesh_digest(db.mesh_path(rec)))
    return h.hexdigest()


@dataclass(frozen=True)
class HeldVerdicts:
    """The verdicts of ``held.json`` that match the database's current records."""

    #: record name -> {"held", "held_directions", "error"}
    records: dict[str, dict[str, Any]]
    #: where they were read from (None: no file)
    path: Path | None

    def dropped(self) -> set[str]:
        """Names of the records that do not hold their own object under gravity."""
        return {n for n, v in self.records.items() if not v.get("held")}


def load_held(db: Database) -> HeldVerdicts:
    """The current verdicts of ``db`` (none when it has no ``held.json``, or for records changed
    since)."""
    path = db.root / HELD_FILE
    if not path.is_file():
        return HeldVerdicts({}, None)
    from graspmatch._io import database_error, read_json_file
    from graspmatch.errors import DatabaseError

    data = read_json_file(path, "a held.json file", database_error)
    if not isinstance(data, dict) or data.get("format") != HELD_FORMAT or not isinstance(data.get("records"), dict):
        raise DatabaseError(f"{path}: not a {HELD_FORMAT} file (rebuild it with 'graspmatch db simulate')")
    stored: dict[str, Any] = data["records"]
    current = {}
    for rec in db.records:
        v = stored.get(rec.name)
        if isinstance(v, dict) and v.get("hash") == record_hash(db, rec):
            current[rec.name] = {k: v.get(k) for k in ("held", "held_directions", "error")}
    return HeldVerdicts(current, path)


def hand_key(rec: GraspRecord) -> tuple[float, float, str]:
    """The record's hand: (length [m], breadth [m], side)."""
    return (float(rec.hand.length_m), float(rec.hand.breadth_m), str(rec.hand.side))


def simulate_on(sim_obj: Any, recs: list[GraspRecord], mu: float) -> list[dict[str, Any]]:
    """The protocol's result for each of ``recs`` (records of one object, prepared as
    ``sim_obj`` by :func:`graspmatch.simulate.prepare_object`), in order; one simulator per hand."""
    from graspmatch.hand.model import HandModel
    from graspmatch.simulate import simulate_grasps

    out: dict[int, dict[str, Any]] = {}
    by_hand: dict[tuple[float, float, str], list[int]] = {}
    for i, r in enumerate(recs):
        by_hand.setdefault(hand_key(r), []).append(i)
    for idx in by_hand.values():
        hand = HandModel(recs[idx[0]].hand.params())
        pairs = [(hand.angles_from_dict(recs[i].joint_angles), recs[i].T) for i in idx]
        for i, res in zip(idx, simulate_grasps(sim_obj, hand, pairs, mu=mu), strict=True):
            out[i] = res
    return [out[i] for i in range(len(recs))]


def prepare_records_object(db: Database, recs: list[GraspRecord], name: str | None = None) -> Any:
    """The object of ``recs`` (records of one object) as the simulation needs it
    (:func:`graspmatch.simulate.prepare_object`): mass the record's ``object.mass_kg``, else
    :func:`graspmatch.quality.task.object_mass`.

    Raises:
        GraspmatchError: the mesh cannot be loaded; SimulationError: it cannot be simulated.
    """
    from graspmatch.quality.task import object_mass
    from graspmatch.simulate import prepare_object

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        obj = db.object(recs[0])
    mass = recs[0].object.mass_kg or object_mass(obj)[0]
    return prepare_object(obj.mesh, mass, obj.R_world_object, name=name or obj.name)


def _simulate_object(db: Database, recs: list[GraspRecord], mu: float) -> list[dict[str, Any]]:
    """:func:`simulate_on` for records of one object, the object prepared here (an object that
    cannot be simulated gives each record an ``error``)."""
    from graspmatch.errors import GraspmatchError, SimulationError

    try:
        sim_obj = prepare_records_object(db, recs)
    except (GraspmatchError, SimulationError) as e:
        return [{"held": False, "held_directions": 0, "error": str(e)} for _ in recs]
    return simulate_on(sim_obj, recs, mu)


def object_groups(db: Database, recs: list[GraspRecord] | None = None) -> dict[str, list[GraspRecord]]:
    """Records by their object's mesh file (in the database's order)."""
    groups: dict[str, list[GraspRecord]] = {}
    for r in db.records if recs is None else recs:
        groups.setdefault(r.object.mesh, []).append(r)
    return groups


_WORK: tuple[Database, list[list[GraspRecord]], float] | None = None  # what the forked workers read


def _object_work(k: int) -> list[dict[str, Any]]:
    assert _WORK is not None
    db, groups, mu = _WORK
    return _simulate_object(db, groups[k], mu)


def simulate_records(
    db: Database,
    recs: list[GraspRecord] | None = None,
    *,
    mu: float | None = None,
    jobs: int | None = 1,
    progress: Callable[[str, float], None] | None = None,
) -> dict[str, dict[str, Any]]:
    """Simulate records (default: all of ``db``) on their own objects, one object per task in
    ``jobs`` forked processes (:func:`graspmatch._parallel.resolve_jobs`; the verdicts do not
    depend on it): record name -> the protocol's result (``held``, ``held_directions``,
    ``directions``, ``error``...)."""
    global _WORK
    from graspmatch._parallel import forkable, forked_pool, resolve_jobs
    from graspmatch.simulate import DEFAULT_MU

    note = progress or (lambda stage, frac: None)
    groups = list(object_groups(db, recs).values())
    mu_v = DEFAULT_MU if mu is None else float(mu)
    n_jobs = min(resolve_jobs(jobs), len(groups)) if forkable() else 1
    results: list[list[dict[str, Any]]] = []
    if n_jobs <= 1:
        for k, g in enumerate(groups):
            note(f"simulate {Path(g[0].object.mesh).stem}", k / max(len(groups), 1))
            results.append(_simulate_object(db, g, mu_v))
    else:
        for g in groups:  # the meshes once, before forking
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                db.object(g[0])
        _WORK = (db, groups, mu_v)
        try:
            with forked_pool(n_jobs) as pool:
                for k, res in enumerate(pool.imap(_object_work, range(len(groups)))):
                    note(f"simulated {Path(groups[k][0].object.mesh).stem}", (k + 1) / len(groups))
                    results.append(res)
        finally:
            _WORK = None
    return {r.name: s for g, res in zip(groups, results, strict=True) for r, s in zip(g, res, strict=True)}


def simulate_database(
    db: Database,
    *,
    force: bool = False,
    jobs: int | None = 1,
    progress: Callable[[str, float], None] | None = None,
) -> tuple[HeldVerdicts, int]:
    """Simulate the records of ``db`` without a current verdict (every record with ``force``) and
    write ``held.json``: (the verdicts of every record, how many were simulated now)."""
    from graspmatch.simulate import DEFAULT_MU, protocol

    old = HeldVerdicts({}, None) if force else load_held(db)
    todo = [r for r in db.records if r.name not in old.records]
    fresh = simulate_records(db, todo, jobs=jobs, progress=progress) if todo else {}
    verdicts = dict(old.records)
    for name, s in fresh.items():
        verdicts[name] = {
            "held": bool(s.get("held")),
            "held_directions": int(s.get("held_directions", 0)),
            "error": s.get("error"),
        }
    by_name = {r.name: r for r in db.records}
    doc = {
        "format": HELD_FORMAT,
        "version": HELD_VERSION,
        "protocol": {**protocol(), "mu": DEFAULT_MU},
        "records": {n: {"hash": record_hash(db, by_name[n]), **verdicts[n]} for n in db.names if n in verdicts},
    }
    path = db.root / HELD_FILE
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(doc, indent=1) + "\n")
    tmp.replace(path)
    return HeldVerdicts({n: verdicts[n] for n in db.names if n in verdicts}, path), len(fresh)
