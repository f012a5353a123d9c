"""Add a grasp to a database folder: the animator's workflow (paper Sec. V).

An animator poses the hand on an object (wrist pose ``T_object_hand`` and joint angles) and saves
the pose; :func:`add_grasp` turns it into a :class:`~graspmatch.database.record.GraspRecord`:

1. the object is loaded (units, up axis, safe repairs: :func:`graspmatch.objects.load_object`);
2. the contacts are found automatically, as the paper does: every one of the hand's 38 potential
   contact points whose unsigned distance to the surface is at most ``contact_distance_m``
   (default 5 mm; ``object.signed_distance``) is a contact.  Its recorded position is the
   nearest object surface point (the paper takes the normal from the closest object point; we
   take the position there too, so a record's features are exact on its own object instead of
   carrying the up-to-5 mm gap of the hand point; the hand point is ``hand.contact_positions``
   of the stored pose), with the outward normal there (the normal of the closest face).  Fewer
   than 3 contacts is an error that gives the nearest distances;
3. the mesh is copied into ``DB/meshes`` (a file of the same name but other content gets a
   content-hash suffix; the same file is reused), and so is a region's part mesh;
4. the record is written to ``DB/records/NAME.json`` and ``DB/database.json`` lists it.

The database folder is created when it does not exist.  The feature cache is not touched: it is
rebuilt on the next ``graspmatch db build`` or ``graspmatch match``, since its content hash changes.

A pose file (:func:`read_pose_file`) is a :class:`~graspmatch.grasp.Grasp`: JSON with
``T_object_hand`` (4x4, metres, hand frame to object frame), ``joint_angles`` (name -> rad,
missing joints 0, or a list of the 21 angles in :data:`~graspmatch.hand.model.JOINT_NAMES` order)
and optionally ``hand`` (``{"length_m", "breadth_m", "side"}``).  Any grasp file is a pose file;
its contacts are ignored and found again.
"""

from __future__ import annotations

import hashlib
import re
import shutil
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import numpy as np

from graspmatch._io import database_error, read_json_file
from graspmatch._version import __version__
from graspmatch.database.record import (
    GraspRecord,
    RecordContact,
    RecordHand,
    RecordObject,
    as_vec3,
    largest_triangle,
    save_record,
)
from graspmatch.database.store import DB_FORMAT, builtin_database_path, write_database_meta
from graspmatch.errors import DatabaseError, GraspFileError, OptionError
from graspmatch.grasp import Grasp, parse_grasp
from graspmatch.hand.model import HandModel, HandParams
from graspmatch.objects import GraspObject, load_object
from graspmatch.params import Params
from graspmatch.region import Region, load_region, region_from_dict
from graspmatch.transforms import apply_T

FloatArray = np.ndarray

#: Default distance within which a potential contact point is a contact [m] (Params, 5 mm).
DEFAULT_CONTACT_DISTANCE_M = Params().record_contact_distance_m
#: Fewest contacts a record needs (three make an alignment triangle, Sec. III-C.1).  Not a Params
#: field: a structural minimum of the record format, not a tuning constant.
MIN_CONTACTS = 3
#: Record names: letters, digits, ``_``, ``-`` and ``.`` (they are file names).
NAME_PATTERN = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,99}$")


# --------------------------------------------------------------------------------------------
# pose input
# --------------------------------------------------------------------------------------------


def parse_pose(data: Any, source: str = "<pose>") -> Grasp:
    """Validate a parsed pose JSON value as a :class:`~graspmatch.grasp.Grasp` (a pose file is
    a grasp; its contacts, if any, are ignored and found again)."""
    if isinstance(data, Mapping):
        for key in ("T_object_hand", "joint_angles"):
            if key not in data:
                raise GraspFileError(source, f'has no "{key}"')
    return parse_grasp(data, source)


def read_pose_file(path: str | Path) -> Grasp:
    """Read a pose file (``T_object_hand``, ``joint_angles``, optional ``hand``)."""
    p = Path(path)
    data = read_json_file(p, "the pose file", GraspFileError)
    from graspmatch._checks import check_version
    from graspmatch.grasp import VERSION as GRASP_VERSION

    check_version(data, GRASP_VERSION, "pose file", lambda problem: GraspFileError(p, problem))
    return parse_pose(data, str(p))


# --------------------------------------------------------------------------------------------
# contacts
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class FoundContacts:
    """Potential contact points near an object's surface.

    Attributes:
        ids: (m,) contact point ids within the distance.
        positions: (m, 3) the nearest object surface points [m] (the recorded positions).
        hand_positions: (m, 3) the potential contact points themselves, object frame [m].
        normals: (m, 3) outward unit normals of the nearest object points.
        distances: (m,) their signed distances [m] (negative inside).
        all_distances: (38,) signed distances of every potential contact point [m].
    """

    ids: np.ndarray
    positions: FloatArray
    hand_positions: FloatArray
    normals: FloatArray
    distances: FloatArray
    all_distances: FloatArray

    @property
    def max_penetration_m(self) -> float:
        """Deepest potential contact point inside the object (>= 0) [m]."""
        return float(max(0.0, -self.all_distances.min()))


def find_contacts(
    obj: GraspObject,
    hand: HandModel,
    q: FloatArray,
    T_object_hand: FloatArray,
    distance_m: float = DEFAULT_CONTACT_DISTANCE_M,
) -> FoundContacts:
    """The potential contact points within ``distance_m`` of the surface (unsigned), with the
    outward normals of their nearest object points (paper Sec. V)."""
    if not distance_m > 0:
        raise OptionError(f"contact distance must be positive, got {distance_m} m")
    T = np.asarray(T_object_hand, dtype=np.float64)
    P = apply_T(T, hand.contact_positions(np.asarray(q, dtype=np.float64)))
    sd = obj.signed_distance(P)
    ids = np.flatnonzero(np.abs(sd.distance) <= distance_m)
    return FoundContacts(
        ids=ids,
        positions=sd.closest[ids],
        hand_positions=P[ids],
        normals=sd.normal[ids],
        distances=sd.distance[ids],
        all_distances=sd.distance,
    )


def _too_few_message(obj: GraspObject, hand: HandModel, found: FoundContacts, distance_m: float) -> str:
    d = found.all_distances
    order = np.argsort(np.abs(d), kind="stable")[:6]
    near = ", ".join(f"{hand.contact_names[i]} {d[i] * 1000:+.1f} mm" for i in order)
    return (
        f"found {len(found.ids)} potential contact point(s) within {distance_m * 1000:.3g} mm of "
        f"the surface of {obj.path or obj.name} (a record needs at least {MIN_CONTACTS}); nearest "
        f"(signed distance, negative inside): {near}. Check that T_object_hand is in metres in "
        f"the object frame (object read as {obj.units}, up {obj.up}), or pass a larger "
        "--contact-distance"
    )


# --------------------------------------------------------------------------------------------
# files
# --------------------------------------------------------------------------------------------


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _copy_into(db_root: Path, src: Path) -> str:
    """Copy ``src`` into ``db_root/meshes`` and return its path relative to ``db_root``.

    A file already inside the database is used in place; a same-named file with other content
    gets an 8-hex content-hash suffix; identical content is reused.  A ``.gltf`` (which may refer
    to side files) is re-exported as a self-contained ``.glb`` with the same frame and units.
    """
    src = src.resolve()
    root = db_root.resolve()
    if src.is_relative_to(root):
        return src.relative_to(root).as_posix()
    meshes = root / "meshes"
    meshes.mkdir(parents=True, exist_ok=True)
    if src.suffix.lower() == ".gltf":
        import trimesh

        data = cast(trimesh.Scene, trimesh.load(str(src), process=False)).export(file_type="glb")
        tmp = meshes / f".{src.stem}.glb.tmp"
        tmp.write_bytes(data)
        src_bytes_path, suffix = tmp, ".glb"
    else:
        tmp, src_bytes_path, suffix = None, src, src.suffix.lower()
    try:
        digest = _sha(src_bytes_path)
        stem = re.sub(r"[^A-Za-z0-9_.-]", "_", src.stem) or "mesh"
        dest = meshes / f"{stem}{suffix}"
        if dest.exists() and _sha(dest) != digest:
            dest = meshes / f"{stem}-{digest[:8]}{suffix}"
        if not dest.exists():
            part = dest.with_name(dest.name + ".tmp")
            shutil.copyfile(src_bytes_path, part)
            part.replace(dest)
    finally:
        if tmp is not None and tmp.exists():
            tmp.unlink()
    return dest.relative_to(root).as_posix()


def _prepare_region(region: Region | Mapping[str, Any] | str | Path | None, db_root: Path) -> Region | None:
    """The region as a :class:`Region` whose part mesh (if any) is inside the database."""
    if region is None:
        return None
    if isinstance(region, Region):
        r = region
    elif isinstance(region, Mapping):
        r = region_from_dict(dict(region))
    else:
        r = load_region(region)
    if r.mesh is None:
        return r
    part = Path(r.mesh.path).expanduser()
    if not part.is_absolute():
        base = getattr(r, "_base_dir", None)
        part = (Path(base) if base else Path.cwd()) / part
    if not part.is_file():
        raise DatabaseError(f"{r.source}: region part mesh {part} not found")
    rel = _copy_into(db_root, part)
    data = r.model_dump(exclude_none=True)
    data["mesh"]["path"] = rel
    out = region_from_dict(data, r.source, base_dir=db_root)
    return out


def _database_meta(root: Path) -> dict[str, Any] | None:
    meta_path = root / "database.json"
    if not meta_path.exists():
        return None
    meta = read_json_file(meta_path, "the database file", database_error)
    if not isinstance(meta, dict) or meta.get("format") != DB_FORMAT:
        raise DatabaseError(f"{meta_path}: not a graspmatch database file (format should be {DB_FORMAT!r})")
    return meta


# --------------------------------------------------------------------------------------------
# the workflow
# --------------------------------------------------------------------------------------------


def add_grasp(
    db_dir: str | Path,
    mesh_path: str | Path,
    T_object_hand: FloatArray | Sequence[Sequence[float]],
    q: FloatArray | Mapping[str, float] | Sequence[float],
    *,
    name: str | None = None,
    units: str = "auto",
    up: str = "auto",
    region: Region | Mapping[str, Any] | str | Path | None = None,
    grasp_type: str = "unknown",
    hand: HandParams | None = None,
    contact_distance_m: float = DEFAULT_CONTACT_DISTANCE_M,
    mass_kg: float | None = None,
    replace: bool = False,
    provenance: Mapping[str, Any] | None = None,
) -> GraspRecord:
    """Add one grasp to the database folder ``db_dir`` (created if absent) and return its record.

    Args:
        db_dir: the database folder.
        mesh_path: the grasped object's mesh file (copied into ``db_dir/meshes``).
        T_object_hand: (4, 4) rigid wrist pose in the object frame [m].
        q: joint angles: (21,) [rad], or a name -> rad mapping.
        name: record name (default: the mesh file's stem); letters, digits, ``_ - .``.
        units, up: how to read the mesh (see :func:`graspmatch.objects.load_object`); the record
            stores the units and up axis actually used.
        region: the grasped part (a :class:`Region`, its dict, a JSON file or a JSON string);
            None for the whole object.  It must select faces of the object.
        grasp_type: e.g. ``power_cylinder``.
        hand: hand size and side (default: the default hand).
        contact_distance_m: potential contact points within this unsigned distance of the
            surface are contacts [m].
        mass_kg: the object's mass, if known.
        replace: overwrite a record of the same name (else an error).
        provenance: extra provenance fields to store.

    Raises:
        DatabaseError: too few contacts (the message gives the nearest distances), a bad name, a
            name already taken, or a folder that is not a database.
        MeshError, RegionError, GraspFileError, OptionError: bad mesh, region, pose or option.
    """
    root = Path(db_dir).expanduser()
    if root.resolve() == builtin_database_path().resolve():
        raise DatabaseError(
            f"{root}: the built-in database is generated, not edited; copy it with "
            "'graspmatch db build DIR --builtin' and add to DIR"
        )
    mesh_path = Path(mesh_path).expanduser()
    rec_name = name if name is not None else re.sub(r"[^A-Za-z0-9_.-]", "_", mesh_path.stem)
    if not NAME_PATTERN.match(rec_name):
        raise DatabaseError(
            f"{'--name' if name is not None else mesh_path}: record name {rec_name!r} is not usable as a "
            "file name: use letters, digits, '_', '-' and '.' (at most 100 characters, starting with a "
            "letter or digit)"
        )
    meta = _database_meta(root)
    record_path = root / "records" / f"{rec_name}.json"
    if record_path.exists() and not replace:
        raise DatabaseError(
            f"{record_path}: a record named {rec_name!r} already exists; pass "
            "--replace to overwrite it or --name to choose another name"
        )

    try:
        angles = dict(q) if isinstance(q, Mapping) else np.asarray(q, dtype=np.float64).tolist()
        T_list = np.asarray(T_object_hand, dtype=np.float64).tolist()
    except (TypeError, ValueError):
        raise GraspFileError("pose", "T_object_hand and joint_angles must be numbers") from None
    pose = parse_pose({"T_object_hand": T_list, "joint_angles": angles}, "pose")
    T, qv = pose.T, pose.q
    hp = hand if hand is not None else HandParams()
    model = HandModel(hp)
    obj = load_object(mesh_path, units=units, up=up, name=rec_name)
    found = find_contacts(obj, model, qv, T, contact_distance_m)
    if len(found.ids) < MIN_CONTACTS:
        raise DatabaseError(_too_few_message(obj, model, found, contact_distance_m))

    # write: folder, meshes, region, record, meta
    if meta is None:
        write_database_meta(root, root.resolve().name, [])
        meta = _database_meta(root)
        assert meta is not None
    (root / "records").mkdir(exist_ok=True)
    reg = _prepare_region(region, root)
    if reg is not None:
        reg.face_mask(obj, base_dir=root)  # must select faces (RegionError otherwise)
    mesh_rel = _copy_into(root, mesh_path)

    ids = found.ids
    contacts = [
        RecordContact(
            id=int(i),
            name=model.contact_names[i],
            position=as_vec3(p),
            normal=as_vec3(n),
        )
        for i, p, n in zip(ids, found.positions, found.normals, strict=True)
    ]
    prov: dict[str, Any] = {
        "source": "graspmatch db add",
        "method": "contacts: potential contact points within the contact distance of the surface; "
        "normals of the nearest object points",
        "mesh_source": str(mesh_path),
        "contact_distance_m": float(contact_distance_m),
        "max_contact_penetration_m": round(found.max_penetration_m, 6),
        "graspmatch_version": __version__,
    }
    prov.update(dict(provenance or {}))
    record = GraspRecord(
        name=rec_name,
        object=RecordObject(mesh=mesh_rel, units=obj.units, up=obj.up, mass_kg=mass_kg),  # type: ignore[arg-type]
        region=None if reg is None else reg.model_dump(exclude_none=True),
        hand=RecordHand(length_m=hp.length_m, breadth_m=hp.breadth_m, side=hp.side),
        T_object_hand=T.tolist(),
        joint_angles=HandModel.angles_to_dict(qv),
        contacts=contacts,
        alignment_triangle=largest_triangle(ids, found.positions),
        grasp_type=grasp_type,
        provenance=prov,
    )
    save_record(record, record_path)
    order = [n for n in meta.get("order", []) if n != rec_name] + [rec_name]
    write_database_meta(root, str(meta.get("name", root.resolve().name)), order)
    return record
