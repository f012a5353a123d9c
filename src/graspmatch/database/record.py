"""A database record: one human grasp of one object (paper Sec. V), as plain validated data.

Derived data (features, weights) is never stored in a record; it lives in the database's cache
(:mod:`graspmatch.database.store`) and is rebuilt from the records when they change.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable
from pathlib import Path
from typing import Any, Final, Literal, cast

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from graspmatch._checks import check_version
from graspmatch._io import database_error, read_json_file
from graspmatch.errors import DatabaseError
from graspmatch.hand.model import JOINT_NAMES, HandModel, HandParams
from graspmatch.transforms import is_rigid

RECORD_FORMAT: Final = "graspmatch.record"
RECORD_VERSION: Final = 1


class RecordObject(BaseModel):
    """The grasped object: mesh path relative to the database folder, its units and up axis."""

    model_config = ConfigDict(extra="forbid")
    mesh: str
    units: Literal["m", "cm", "mm"] = "m"
    up: str = "+z"
    mass_kg: float | None = Field(default=None, gt=0)


class RecordHand(BaseModel):
    """Hand size and side the grasp was made with."""

    model_config = ConfigDict(extra="forbid")
    length_m: float = 0.185
    breadth_m: float = 0.085
    side: Literal["right", "left"] = "right"

    def params(self) -> HandParams:
        return HandParams(self.length_m, self.breadth_m, self.side)


def as_vec3(a: Iterable[Any]) -> tuple[float, float, float]:
    """``tuple(float(x) for x in a)``, typed as a 3-vector (pydantic checks the length)."""
    return cast(tuple[float, float, float], tuple(float(x) for x in a))


class RecordContact(BaseModel):
    """A contact of the grasp: a potential contact point (id, name), the object surface point it
    touches (the nearest surface point to the hand point, object frame, metres) and the object's
    outward normal there."""

    model_config = ConfigDict(extra="forbid")
    id: int = Field(ge=0, le=37)
    name: str
    position: tuple[float, float, float]
    normal: tuple[float, float, float]


class GraspRecord(BaseModel):
    """One grasp of the database (versioned).

    Attributes:
        name: unique record name (also the file name).
        object: grasped object reference.
        region: the grasped part (:class:`graspmatch.region.Region` JSON) or None for the whole
            object; only this part counts in the numerator of Eq. 5.
        hand: hand parameters.
        T_object_hand: (4, 4) wrist pose in the object frame [m].
        joint_angles: radians by joint name.
        contacts: the grasp's contacts.
        alignment_triangle: three contact ids used for alignment (Sec. III-C.1); default the
            largest-area triangle of the contacts.
        grasp_type: e.g. ``power_cylinder``.
        provenance: how the record was made.
    """

    model_config = ConfigDict(extra="forbid")
    format: Literal["graspmatch.record"] = RECORD_FORMAT
    version: Literal[1] = RECORD_VERSION
    name: str
    object: RecordObject
    region: dict[str, Any] | None = None
    hand: RecordHand = Field(default_factory=RecordHand)
    T_object_hand: list[list[float]]
    joint_angles: dict[str, float]
    contacts: list[RecordContact]
    alignment_triangle: tuple[int, int, int] | None = None
    grasp_type: str = "unknown"
    provenance: dict[str, Any] = Field(default_factory=dict)

    @field_validator("T_object_hand")
    @classmethod
    def _rigid(cls, v: list[list[float]]) -> list[list[float]]:
        T = np.asarray(v, dtype=float)
        if T.shape != (4, 4) or not np.isfinite(T).all():
            raise ValueError("T_object_hand must be a finite 4x4 matrix")
        if not is_rigid(T, tol=1e-6):
            raise ValueError("T_object_hand must be a rigid transform (rotation + translation)")
        return v

    @field_validator("joint_angles")
    @classmethod
    def _joints(cls, v: dict[str, float]) -> dict[str, float]:
        bad = sorted(set(v) - set(JOINT_NAMES))
        if bad:
            raise ValueError(f"unknown joint names {bad}")
        return v

    @field_validator("contacts")
    @classmethod
    def _contacts(cls, v: list[RecordContact]) -> list[RecordContact]:
        if len(v) < 3:
            raise ValueError(f"a record needs at least 3 contacts, got {len(v)}")
        names = HandModel().contact_names
        ids = [c.id for c in v]
        if len(set(ids)) != len(ids):
            raise ValueError("contact ids must be unique")
        for c in v:
            if names[c.id] != c.name:
                raise ValueError(f"contact id {c.id} is {names[c.id]!r}, not {c.name!r}")
        return v

    # ------------------------------------------------------------------ arrays
    @property
    def contact_ids(self) -> np.ndarray:
        return np.array([c.id for c in self.contacts], dtype=np.int64)

    @property
    def contact_positions(self) -> np.ndarray:
        return np.array([c.position for c in self.contacts], dtype=float)

    @property
    def contact_normals(self) -> np.ndarray:
        n = np.array([c.normal for c in self.contacts], dtype=float)
        return n / np.linalg.norm(n, axis=1, keepdims=True)

    @property
    def T(self) -> np.ndarray:
        return np.asarray(self.T_object_hand, dtype=float)

    @property
    def q(self) -> np.ndarray:
        return HandModel().angles_from_dict(self.joint_angles)

    def triangle(self) -> tuple[int, int, int]:
        """Alignment triangle as contact ids (stored, else the largest-area triangle)."""
        if self.alignment_triangle is not None:
            return self.alignment_triangle
        return largest_triangle(self.contact_ids, self.contact_positions)


def largest_triangle(ids: np.ndarray, positions: np.ndarray) -> tuple[int, int, int]:
    """The three contact ids spanning the largest-area triangle."""
    best, best_a = (0, 1, 2), -1.0
    for a, b, c in itertools.combinations(range(len(ids)), 3):
        area = 0.5 * np.linalg.norm(np.cross(positions[b] - positions[a], positions[c] - positions[a]))
        if area > best_a:
            best, best_a = (a, b, c), area
    return int(ids[best[0]]), int(ids[best[1]]), int(ids[best[2]])


def load_record(path: str | Path) -> GraspRecord:
    """Read and validate a record file; DatabaseError names the file and the problem."""
    p = Path(path)
    data = read_json_file(p, "the record", database_error)
    check_version(data, RECORD_VERSION, "record", lambda problem: DatabaseError(f"{p}: {problem}"))
    try:
        return GraspRecord.model_validate(data)
    except ValidationError as e:
        err = e.errors()[0]
        loc = ".".join(str(x) for x in err["loc"])
        raise DatabaseError(f"{p}: invalid record at '{loc}': {err['msg']}") from None


def save_record(record: GraspRecord, path: str | Path) -> None:
    """Write a record as indented JSON (atomically)."""
    p = Path(path)
    tmp = p.with_suffix(p.suffix + ".tmp")
    tmp.write_text(record.model_dump_json(indent=1) + "\n")
    tmp.replace(p)
