"""The grasp file: one grasp as versioned, validated JSON (pydantic v2).

Written by synthesis and database tools, read by ``graspmatch quality`` and the viewers.  Format
(``format: "graspmatch.grasp"``, ``version: 1``), all lengths in metres, angles in radians::

    {
      "format": "graspmatch.grasp", "version": 1,
      "object": {
        "path": "mug.obj",          # mesh file, relative to this file's folder (optional)
        "units": "mm",              # units *in the mesh file*: m, cm or mm
        "up_axis": "+z",            # object-frame axis that points up in the world
        "mass_kg": 0.35,            # optional
        "center_of_mass": [0, 0, 0.05],  # optional, object frame [m]
        "volume_m3": 3.4e-4,        # optional
        "torque_scale_m": 0.08      # optional: Ferrari-Canny torque scaling length
      },
      "hand": {"length_m": 0.185, "breadth_m": 0.085, "side": "right"},
      "T_object_hand": [[...4 numbers...], x4],   # rigid, maps hand-frame points to the object
      "joint_angles": {"index_mcp_flex": 0.7, ...},  # all 21 JOINT_NAMES
      "contacts": [{"id": 0, "name": "index_distal_pad",
                    "position": [x, y, z], "normal": [nx, ny, nz]}, ...]
    }

* The **object frame** is the mesh file's coordinates scaled to metres (``units``); it is the
  frame of ``T_object_hand`` and the contacts.  ``up_axis`` names the object-frame axis that is
  up in the world (``R_world_object`` is the smallest rotation taking it to world +z).
* Contact ``position``: the contact point on the object; ``normal``: the object's *outward* unit
  surface normal there; ``id``/``name``: one of the hand's 38 potential contact points (they must
  agree with :attr:`graspmatch.hand.HandModel.contact_names`).
* Extra fields are kept (later stages add rank, quality, cluster, ...), so every entry of a
  ``grasps.json`` is a grasp file; ``format``/``version`` may be omitted in such entries.
  :func:`load_grasp_file` also accepts a file with a top-level ``grasps`` list and reads one entry
  (fields ``object``/``hand`` missing in the entry are taken from the top level).
"""

from __future__ import annotations

import json
import math
from functools import lru_cache
from pathlib import Path
from typing import Annotated, Any, Final, Literal, cast

import numpy as np
from numpy.typing import NDArray
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    PrivateAttr,
    ValidationError,
    field_validator,
    model_validator,
)

from graspmatch._io import read_json_file
from graspmatch.errors import GraspFileError
from graspmatch.hand.model import JOINT_NAMES, HandModel, HandParams

FloatArray = NDArray[np.float64]

FORMAT: Final = "graspmatch.grasp"
VERSION: Final = 1
UNITS_SCALE: dict[str, float] = {"m": 1.0, "cm": 0.01, "mm": 0.001}
UP_AXES: tuple[str, ...] = ("+x", "-x", "+y", "-y", "+z", "-z")
#: Orthonormality tolerance of the rotation part of T_object_hand.
RIGID_TOL = 1e-6
#: Tolerance on the length of a contact normal before it is normalised.
NORMAL_TOL = 1e-3

#: Number of potential contact points on the hand (ids 0..37).
N_CONTACT_POINTS = 38


@lru_cache(maxsize=1)
def contact_names() -> tuple[str, ...]:
    """Names of the hand's potential contact points by id (the same for every hand size)."""
    names = HandModel().contact_names
    assert len(names) == N_CONTACT_POINTS
    return names

Vec3 = Annotated[list[float], Field(min_length=3, max_length=3)]


def up_axis_rotation(up_axis: str) -> FloatArray:
    """R_world_object (3, 3) that turns the object-frame ``up_axis`` to world +z.

    The smallest such rotation: identity for ``+z``, 180 deg about x for ``-z``, 90 deg about x
    (y -> z) for ``+y``, and so on.
    """
    if up_axis not in UP_AXES:
        raise ValueError(f"up axis must be one of {', '.join(UP_AXES)}, not {up_axis!r}")
    u = np.zeros(3)
    u["xyz".index(up_axis[1])] = 1.0 if up_axis[0] == "+" else -1.0
    z = np.array([0.0, 0.0, 1.0])
    if np.allclose(u, z):
        return np.eye(3)
    if np.allclose(u, -z):
        return np.diag([1.0, -1.0, -1.0])
    axis = np.cross(u, z)
    axis /= np.linalg.norm(axis)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + K + K @ K  # Rodrigues, 90 deg


class _Model(BaseModel):
    model_config = ConfigDict(extra="allow", allow_inf_nan=False, validate_assignment=True)


class ObjectRef(_Model):
    """Reference to the grasped object (mesh file, units, up axis, mass)."""

    path: str | None = None
    units: Literal["m", "cm", "mm"] = "m"
    up_axis: Literal["+x", "-x", "+y", "-y", "+z", "-z"] = "+z"
    mass_kg: Annotated[float, Field(gt=0)] | None = None
    center_of_mass: Vec3 | None = None
    volume_m3: Annotated[float, Field(gt=0)] | None = None
    torque_scale_m: Annotated[float, Field(gt=0)] | None = None
    name: str | None = None


class HandRef(_Model):
    """Hand size and side (:class:`~graspmatch.hand.HandParams`)."""

    length_m: Annotated[float, Field(ge=0.10, le=0.30)] = 0.185
    breadth_m: Annotated[float, Field(ge=0.05, le=0.15)] = 0.085
    side: Literal["right", "left"] = "right"

    def params(self) -> HandParams:
        return HandParams(self.length_m, self.breadth_m, self.side)


class Contact(_Model):
    """One contact: a potential contact point of the hand touching the object (object frame)."""

    id: Annotated[int, Field(ge=0, lt=N_CONTACT_POINTS)]
    name: str
    position: Vec3
    normal: Vec3

    @field_validator("normal")
    @classmethod
    def _unit_normal(cls, v: list[float]) -> list[float]:
        n = math.sqrt(sum(x * x for x in v))
        if abs(n - 1.0) > NORMAL_TOL:
            raise ValueError(f"normal must be a unit vector (length {n:.6g})")
        return [x / n for x in v]

    @model_validator(mode="after")
    def _name_matches_id(self) -> Contact:
        expected = contact_names()[self.id]
        if self.name != expected:
            raise ValueError(f"contact id {self.id} is {expected!r}, not {self.name!r}")
        return self


class GraspFile(_Model):
    """A grasp: object reference, hand, pose, joint angles and contacts (module docstring)."""

    format: Literal["graspmatch.grasp"] = FORMAT
    version: int = VERSION
    object: ObjectRef
    hand: HandRef = Field(default_factory=HandRef)
    T_object_hand: list[list[float]]
    joint_angles: dict[str, float]
    contacts: list[Contact]

    _source: Path | None = PrivateAttr(default=None)

    @field_validator("version")
    @classmethod
    def _version(cls, v: int) -> int:
        if v != VERSION:
            raise ValueError(f"unsupported grasp file version {v}; this graspmatch reads version {VERSION}")
        return v

    @field_validator("T_object_hand")
    @classmethod
    def _rigid(cls, v: list[list[float]]) -> list[list[float]]:
        if len(v) != 4 or any(len(row) != 4 for row in v):
            raise ValueError("must be a 4x4 matrix (a list of 4 rows of 4 numbers)")
        T = np.array(v, dtype=np.float64)
        if not np.allclose(T[3], [0.0, 0.0, 0.0, 1.0], atol=RIGID_TOL):
            raise ValueError(f"last row must be [0, 0, 0, 1], got {T[3].tolist()}")
        R = T[:3, :3]
        err = float(np.abs(R.T @ R - np.eye(3)).max())
        if err > RIGID_TOL:
            raise ValueError(f"rotation part is not orthonormal (|R^T R - I| = {err:.3g}); not rigid")
        if np.linalg.det(R) < 0:
            raise ValueError("rotation part has determinant -1 (a reflection); not rigid")
        return v

    @field_validator("joint_angles")
    @classmethod
    def _joints(cls, v: dict[str, float]) -> dict[str, float]:
        unknown = sorted(set(v) - set(JOINT_NAMES))
        if unknown:
            raise ValueError(f"unknown joint name(s) {unknown}; valid: {', '.join(JOINT_NAMES)}")
        missing = [n for n in JOINT_NAMES if n not in v]
        if missing:
            raise ValueError(f"missing joint angle(s) {missing}; all 21 are required (radians)")
        return {n: v[n] for n in JOINT_NAMES}

    @field_validator("contacts")
    @classmethod
    def _distinct(cls, v: list[Contact]) -> list[Contact]:
        ids = [c.id for c in v]
        dup = sorted({i for i in ids if ids.count(i) > 1})
        if dup:
            raise ValueError(f"contact id(s) {dup} appear more than once")
        return v

    # ------------------------------------------------------------------ arrays
    @property
    def q(self) -> FloatArray:
        """(21,) joint angles [rad] in JOINT_NAMES order."""
        return np.array([self.joint_angles[n] for n in JOINT_NAMES], dtype=np.float64)

    @property
    def T(self) -> FloatArray:
        """(4, 4) T_object_hand [m]."""
        return np.array(self.T_object_hand, dtype=np.float64)

    @property
    def contact_ids(self) -> NDArray[np.int64]:
        """(m,) contact point ids."""
        return np.array([c.id for c in self.contacts], dtype=np.int64)

    @property
    def contact_positions(self) -> FloatArray:
        """(m, 3) contact points on the object, object frame [m]."""
        return np.array([c.position for c in self.contacts], dtype=np.float64).reshape(-1, 3)

    @property
    def contact_normals(self) -> FloatArray:
        """(m, 3) outward unit object normals at the contacts, object frame."""
        return np.array([c.normal for c in self.contacts], dtype=np.float64).reshape(-1, 3)

    @property
    def R_world_object(self) -> FloatArray:
        """(3, 3) orientation of the object in the world from ``object.up_axis``."""
        return up_axis_rotation(self.object.up_axis)

    def hand_model(self) -> HandModel:
        """The hand model of this grasp's size and side."""
        return HandModel(self.hand.params())

    @property
    def source(self) -> Path | None:
        """The file this grasp was loaded from (None if built in memory)."""
        return self._source

    def object_path(self) -> Path | None:
        """The mesh path, resolved against the grasp file's folder; None if not given."""
        if not self.object.path:
            return None
        p = Path(self.object.path).expanduser()
        if not p.is_absolute() and self._source is not None:
            p = self._source.parent / p
        return p

    @classmethod
    def from_arrays(
        cls,
        *,
        q: FloatArray,
        T_object_hand: FloatArray,
        contact_ids: NDArray[np.int64] | list[int],
        contact_positions: FloatArray,
        contact_normals: FloatArray,
        hand: HandParams | None = None,
        object: ObjectRef | dict[str, Any] | None = None,
        **extra: Any,
    ) -> GraspFile:
        """Build (and validate) a grasp from arrays (object frame, metres, radians)."""
        hp = hand or HandParams()
        n = np.asarray(contact_normals, dtype=np.float64).reshape(-1, 3)
        n = n / np.linalg.norm(n, axis=1, keepdims=True)
        ids = [int(i) for i in np.asarray(contact_ids).reshape(-1)]
        return cls(
            # a dict is validated into an ObjectRef by pydantic
            object=cast(ObjectRef, object) if object is not None else ObjectRef(),
            hand=HandRef(length_m=hp.length_m, breadth_m=hp.breadth_m, side=hp.side),
            T_object_hand=np.asarray(T_object_hand, dtype=np.float64).tolist(),
            joint_angles=HandModel.angles_to_dict(np.asarray(q, dtype=np.float64)),
            contacts=[
                Contact(id=i, name=contact_names()[i], position=[float(x) for x in p],
                        normal=[float(x) for x in nn])
                for i, p, nn in zip(ids, np.asarray(contact_positions).reshape(-1, 3), n, strict=True)
            ],
            **extra,
        )


# --------------------------------------------------------------------------- file I/O
def _describe(e: ValidationError) -> str:
    errs = e.errors()
    parts = []
    for err in errs[:3]:
        loc = ""
        for item in err["loc"]:
            loc += f"[{item}]" if isinstance(item, int) else (f".{item}" if loc else str(item))
        msg = err["msg"].removeprefix("Value error, ")
        parts.append(f"field {loc or '(top level)'}: {msg}")
    more = f" (and {len(errs) - 3} more problems)" if len(errs) > 3 else ""
    return "; ".join(parts) + more


def parse_grasp(data: Any, source: str | Path = "<grasp>") -> GraspFile:
    """Validate an already-parsed JSON value as a grasp file.

    Raises:
        GraspFileError: naming ``source`` and the field at fault.
    """
    if not isinstance(data, dict):
        raise GraspFileError(source, "the top level must be a JSON object")
    fmt = data.get("format", FORMAT)
    if fmt != FORMAT:
        raise GraspFileError(source, f"field format: expected {FORMAT!r}, got {fmt!r}")
    try:
        g = GraspFile.model_validate(data)
    except ValidationError as e:
        raise GraspFileError(source, _describe(e)) from None
    g._source = Path(source) if not str(source).startswith("<") else None
    return g


def load_grasp_file(path: str | Path, index: int | None = None) -> GraspFile:
    """Read and validate a grasp file (or one entry of a ``grasps.json``).

    Args:
        path: the JSON file.
        index: for a file with a top-level ``grasps`` list, which entry (default 0, the best);
            an error for a single-grasp file if not 0/None.

    Raises:
        GraspFileError: naming the file and the problem (unreadable, invalid JSON, missing field,
            wrong shape, non-rigid matrix, unknown joint, id/name mismatch...).
    """
    p = Path(path)
    data = read_json_file(p, "the grasp file", GraspFileError)
    if isinstance(data, dict) and "grasps" in data and "joint_angles" not in data:
        from graspmatch._checks import check_version

        check_version(data, VERSION, "grasps file", lambda problem: GraspFileError(p, problem))
        grasps = data["grasps"]
        if not isinstance(grasps, list) or not grasps:
            raise GraspFileError(p, "field grasps: must be a non-empty list of grasps")
        i = 0 if index is None else index
        if not (0 <= i < len(grasps)):
            raise GraspFileError(p, f"grasp index {i} out of range: the file holds {len(grasps)} grasps")
        entry = grasps[i]
        if isinstance(entry, dict):
            entry = {**{k: data[k] for k in ("object", "hand") if k in data}, **entry}
        try:
            return parse_grasp(entry, p)
        except GraspFileError as e:
            raise GraspFileError(p, f"grasps[{i}]: {e.problem}") from None
    if index not in (None, 0):
        raise GraspFileError(p, f"grasp index {index} given, but the file holds a single grasp")
    return parse_grasp(data, p)


def save_grasp_file(grasp: GraspFile, path: str | Path) -> Path:
    """Write ``grasp`` as indented JSON; returns the path."""
    p = Path(path)
    p.write_text(json.dumps(grasp.model_dump(mode="json"), indent=2) + "\n", encoding="utf-8")
    return p


# --------------------------------------------------------------------------- built-in example
#: The example cylinder: radius and length [m] (a 6 cm-diameter bottle-sized cylinder).
EXAMPLE_CYLINDER_RADIUS_M = 0.03
EXAMPLE_CYLINDER_HEIGHT_M = 0.12


def _cylinder_power_grasp(hand: HandModel, radius: float, height: float, contact_tol: float = 1e-3) -> dict[str, Any]:
    """Pose ``hand`` in a power grasp around a cylinder lying across the palm (hand z axis).

    The cylinder rests on the palm (its axis along the hand's radial direction, over the mid
    palm);
    each finger's MCP/PIP/DIP flexion is solved so that its proximal, middle and distal palmar
    points touch the surface, and the thumb wraps over the far side (its pad at 135 deg around
    the axis, its proximal phalanx on the surface).  Contacts are the potential contact points
    within ``contact_tol`` of the surface, projected onto it; normals are radial.
    """
    from scipy.optimize import least_squares

    from graspmatch.hand.model import FINGERS, JOINT_INDEX

    HL = hand.params.length_m
    lim = hand.joint_limits
    xc = 0.378 * HL  # axis over the mid/distal palm (70 mm for HL = 185 mm)
    palm_ids = [i for i, c in enumerate(hand.contact_points) if c.segment == 0]
    P0 = hand.contact_positions(hand.zero_pose(), np.asarray(palm_ids, dtype=np.int64))
    # lowest axis height that keeps every palm point outside the cylinder
    dx = P0[:, 0] - xc
    near = np.abs(dx) < radius
    yc = float(np.max(P0[near, 1] + np.sqrt(radius**2 - dx[near] ** 2)))
    side = 1.0 if hand.params.side == "right" else -1.0  # hand z is radial (right) or ulnar (left)

    def dist(P: FloatArray) -> FloatArray:
        return np.hypot(P[:, 0] - xc, P[:, 1] - yc)

    q = hand.zero_pose()
    for f in FINGERS:
        idx = [JOINT_INDEX[f"{f}_{j}"] for j in ("mcp_flex", "pip_flex", "dip_flex")]
        ids = [hand.contact_id(f"{f}_{n}") for n in ("proximal_palmar_distal", "middle_palmar", "distal_pad")]

        def res(x: FloatArray, idx: list[int] = idx, ids: list[int] = ids) -> FloatArray:
            qq = q.copy()
            qq[idx] = x
            return dist(hand.contact_positions(qq, np.asarray(ids, dtype=np.int64))) - radius

        sol = least_squares(res, np.deg2rad([40.0, 40.0, 20.0]), bounds=(lim[idx, 0], lim[idx, 1]))
        q[idx] = sol.x
    thumb = ("thumb_cmc_flex", "thumb_cmc_abd", "thumb_mcp_flex", "thumb_mcp_abd", "thumb_ip_flex")
    tidx = [JOINT_INDEX[n] for n in thumb]
    tids = [hand.contact_id("thumb_distal_pad"), hand.contact_id("thumb_proximal_palmar")]
    a = np.deg2rad(135.0)
    target = np.array([xc + radius * np.cos(a), yc + radius * np.sin(a), side * 0.243 * HL])

    def tres(x: FloatArray) -> FloatArray:
        qq = q.copy()
        qq[tidx] = x
        P = hand.contact_positions(qq, np.asarray(tids, dtype=np.int64))
        return np.r_[P[0] - target, dist(P[1:]) - radius]

    q[tidx] = least_squares(tres, np.zeros(5), bounds=(lim[tidx, 0], lim[tidx, 1])).x

    P = hand.contact_positions(q)
    gap = dist(P) - radius
    on = np.nonzero((np.abs(gap) <= contact_tol) & (np.abs(P[:, 2]) <= height / 2))[0]
    # object frame: origin on the axis at the hand's z = 0, object z = the cylinder axis pointing
    # radially (hand +z for a right hand, -z for a left one, whose z is ulnar): thumb side up
    R = np.eye(3) if side > 0 else np.diag([1.0, -1.0, -1.0])
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = -R @ np.array([xc, yc, 0.0])
    p_obj = P[on] @ R.T + T[:3, 3]
    radial = p_obj[:, :2] / np.linalg.norm(p_obj[:, :2], axis=1, keepdims=True)
    normals = np.column_stack([radial, np.zeros(len(on))])
    p_obj[:, :2] = radial * radius  # project onto the surface
    return {"q": q, "T": T, "ids": on, "positions": p_obj, "normals": normals}


@lru_cache(maxsize=4)
def _example_cached(side: str) -> str:
    from graspmatch.quality.task import mass_from_volume

    hand = HandModel(HandParams(side=side))  # type: ignore[arg-type]
    r, hgt = EXAMPLE_CYLINDER_RADIUS_M, EXAMPLE_CYLINDER_HEIGHT_M
    g = _cylinder_power_grasp(hand, r, hgt)
    volume = math.pi * r * r * hgt
    grasp = GraspFile.from_arrays(
        q=g["q"], T_object_hand=g["T"], contact_ids=g["ids"], contact_positions=g["positions"],
        contact_normals=g["normals"], hand=hand.params,
        object=ObjectRef.model_validate(dict(
            name="example_cylinder", path=None, units="m", up_axis="+z",
            mass_kg=mass_from_volume(volume), center_of_mass=[0.0, 0.0, 0.0], volume_m3=volume,
            torque_scale_m=math.hypot(r, hgt / 2),
            shape={"type": "cylinder", "radius_m": r, "height_m": hgt, "axis": "+z"},  # an extra field
        )),
        description="built-in example: power grasp of an upright 6 cm x 12 cm cylinder",
    )
    return grasp.model_dump_json()


def example_grasp(side: Literal["right", "left"] = "right") -> GraspFile:
    """The built-in example: a power grasp of an upright cylinder (6 cm diameter, 12 cm tall).

    Built programmatically (:func:`_cylinder_power_grasp`): the cylinder lies across the palm,
    the four fingers wrap around it and the thumb closes over the far side; mass from volume x the
    default density (0.170 kg), centre of mass at the object-frame origin (on the axis, mid
    height).  The object's +z (its axis) is up, so the hand holds it thumb-up from the side.
    """
    return GraspFile.model_validate_json(_example_cached(side))
