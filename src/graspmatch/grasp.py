"""The grasp: one validated model (pydantic v2) for every grasp graspmatch writes or reads.

The pipeline's output (``SynthesisResult.grasps``), the grasp file, the entries of
``grasps.json``, the input of ``graspmatch render``, ``graspmatch view`` and ``graspmatch quality``
and the pose input of ``graspmatch db add`` are all a :class:`Grasp`.  All lengths in metres,
angles in radians.  A grasp carries everything needed to evaluate it again exactly
(:func:`graspmatch.quality.evaluate`): the object reference (mesh path, units, up axis, mass,
centre of mass, torque scale), the task, mu, the tendon table, the hand's size and side and the
mode it was synthesised in::

    {
      "format": "graspmatch.grasp", "version": 2,
      "object": {"path": "mug.ply", "units": "mm", "up": "+y", "mass_kg": 0.35,
                 "center_of_mass": [0, 0, 0.05], "torque_scale_m": 0.08},
      "hand": {"length_m": 0.185, "breadth_m": 0.085, "side": "right"},
      "task": "gravity", "mu": 0.5, "tendons": "anatomical", "mode": "fast",
      "T_object_hand": [[...4 numbers...], x4],      # rigid, maps hand-frame points to the object
      "joint_angles": {"index_mcp_flex": 0.7, ...},  # names of JOINT_NAMES (missing: 0), or
                                                     # a list of the 21 in JOINT_NAMES order
      "contacts": [{"id": 0, "name": "index_distal_pad", "position": [x, y, z],
                    "normal": [nx, ny, nz], "achieved": true}, ...],
      "quality": {"Q": 6.79, "alphas": [...], "epsilon": 0.12, "reason": null},
      "rank": 1, "pose": "spray_bottle_power", ...   # what synthesis adds
    }

* The **object frame** is the mesh file's coordinates scaled to metres (``units``); it is the
  frame of ``T_object_hand`` and the contacts.  ``up`` names the object-frame axis that is up in
  the world (``R_world_object = graspmatch.transforms.rotation_world_object(up)``).
* Contact ``position``: the contact point on the object; ``normal``: the object's *outward* unit
  normal there; ``id``/``name``: one of the hand's 38 potential contact points.  Only contacts
  with ``achieved: true`` (the default) enter the quality measures.
* Unknown fields are errors (``extra="forbid"``), so a misspelt field never passes silently.
  Optional sections that later tools add are typed fields defaulting to None: subclass
  :class:`Section` and add ``name: MySection | None = None`` to :class:`Grasp`.
* **Version 1** files (before the grasp model) still load: ``up_axis`` reads as ``up``; a
  ``grasps.json`` entry takes ``task``, ``mu``, ``tendons`` and ``mode`` from the file's
  ``parameters``; any of them still missing gets its default with a :class:`GraspFileWarning`
  naming the file (its Q may then differ from the one synthesis printed).  Files are written as
  version 2.
"""

from __future__ import annotations

import json
import math
import warnings
from collections.abc import Mapping
from functools import lru_cache
from pathlib import Path
from typing import Annotated, Any, Final, Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, PrivateAttr, ValidationError, field_validator, model_validator

from graspmatch._io import read_json_file
from graspmatch.errors import GraspFileError
from graspmatch.hand.model import JOINT_NAMES, HandModel, HandParams
from graspmatch.params import Mode, Params, Tendons
from graspmatch.transforms import is_rigid, rotation_world_object

FloatArray = NDArray[np.float64]

FORMAT: Final = "graspmatch.grasp"
#: The version written; version 1 files are read too (module docstring).
VERSION: Final = 2
#: ``grasps.json``: the file synthesis writes (a list of grasps with the run's candidates).
GRASPS_FORMAT: Final = "graspmatch.grasps"
#: Tolerance of the rigid-transform check of ``T_object_hand`` (:func:`transforms.is_rigid`).
RIGID_TOL = 1e-6
#: Tolerance on the length of a contact normal before it is normalised.
NORMAL_TOL = 1e-3
#: Number of potential contact points on the hand (ids 0..37).
N_CONTACT_POINTS = 38
#: Fields a version-1 file may lack that re-evaluation needs, with the default used.
V1_DEFAULTS: Final[dict[str, Any]] = {"task": "gravity", "mu": Params.mu, "tendons": "paper", "mode": None}

Vec3 = Annotated[list[float], Field(min_length=3, max_length=3)]
UpAxis = Literal["+x", "-x", "+y", "-y", "+z", "-z"]


class GraspFileWarning(UserWarning):
    """A grasp file loads but lacks something (version 1 files): the message says what."""


@lru_cache(maxsize=1)
def contact_names() -> tuple[str, ...]:
    """Names of the hand's potential contact points by id (the same for every hand size)."""
    return tuple(HandModel().contact_names)


class Section(BaseModel):
    """Base of every part of a grasp: unknown fields are errors, numbers finite."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, validate_assignment=True)


class ObjectRef(Section):
    """The grasped object: mesh file, how to read it, and its mass properties."""

    path: str | None = None
    name: str | None = None
    units: Literal["m", "cm", "mm"] = "m"
    up: UpAxis = "+z"
    mass_kg: Annotated[float, Field(gt=0)] | None = None
    center_of_mass: Vec3 | None = None
    volume_m3: Annotated[float, Field(gt=0)] | None = None
    torque_scale_m: Annotated[float, Field(gt=0)] | None = None
    #: The region synthesis was restricted to (:class:`graspmatch.region.Region` JSON).
    region: dict[str, Any] | None = None
    #: The mesh synthesis read, when ``path`` names a copy of it (``synthesize --out``).
    source_path: str | None = None
    #: A primitive for an object without a mesh file (``{"type": "cylinder", ...}``, metres).
    shape: dict[str, Any] | None = None

    @model_validator(mode="before")
    @classmethod
    def _up_axis(cls, data: Any) -> Any:
        if isinstance(data, Mapping) and "up_axis" in data:  # version 1 spelling
            data = dict(data)
            up = data.pop("up_axis")
            data.setdefault("up", up)
        return data

    @property
    def R_world_object(self) -> FloatArray:
        """(3, 3) orientation of the object in the world (its ``up`` axis to world +z)."""
        return rotation_world_object(self.up)


class HandRef(Section):
    """Hand size and side (:class:`~graspmatch.hand.HandParams`)."""

    length_m: Annotated[float, Field(ge=0.10, le=0.30)] = HandParams.length_m
    breadth_m: Annotated[float, Field(ge=0.05, le=0.15)] = HandParams.breadth_m
    side: Literal["right", "left"] = "right"

    def params(self) -> HandParams:
        return HandParams(self.length_m, self.breadth_m, self.side)

    @classmethod
    def of(cls, hand: HandParams) -> HandRef:
        return cls(length_m=hand.length_m, breadth_m=hand.breadth_m, side=hand.side)


class Contact(Section):
    """One contact: a potential contact point of the hand touching the object (object frame)."""

    id: Annotated[int, Field(ge=0, lt=N_CONTACT_POINTS)]
    name: str
    position: Vec3
    normal: Vec3
    #: Signed distance of the hand point to the surface after refinement [m] (synthesis).
    distance: float | None = None
    #: Whether the contact touches (enters the quality measures).
    achieved: bool = True

    @field_validator("normal")
    @classmethod
    def _unit_normal(cls, v: list[float]) -> list[float]:
        n = math.sqrt(sum(x * x for x in v))
        if abs(n - 1.0) > NORMAL_TOL:
            raise ValueError(f"normal must be a unit vector (length {n:.6g})")
        return v if abs(n - 1.0) <= 1e-12 else [x / n for x in v]  # no rounding noise on unit input

    @model_validator(mode="after")
    def _name_matches_id(self) -> Contact:
        expected = contact_names()[self.id]
        if self.name != expected:
            raise ValueError(f"contact id {self.id} is {expected!r}, not {self.name!r}")
        return self


class Quality(Section):
    """The quality measures of a grasp as evaluated (:func:`graspmatch.quality.evaluate`)."""

    Q: float
    alphas: list[float]
    #: Ferrari-Canny epsilon (None where it was not computed: synthesis computes it for the
    #: ranked grasps only).
    epsilon: float | None = None
    reason: str | None = None


class Match(Section):
    """The candidate pose's match scores (Sec. III-B)."""

    E: float
    Ew: float


class Grasp(Section):
    """A grasp (module docstring)."""

    format: Literal["graspmatch.grasp"] = FORMAT
    version: Literal[1, 2] = VERSION
    object: ObjectRef = Field(default_factory=ObjectRef)
    hand: HandRef = Field(default_factory=HandRef)
    task: str = "gravity"
    mu: Annotated[float, Field(ge=0)] = Params.mu
    tendons: Tendons = "paper"
    mode: Mode | None = None
    T_object_hand: list[list[float]]
    joint_angles: dict[str, float]
    #: Empty for a bare pose (``db add``'s pose file: the contacts are found on the object).
    contacts: list[Contact] = Field(default_factory=list)
    quality: Quality | None = None
    # --- what synthesis adds
    rank: int | None = None
    pose: str | None = None
    cluster: int | None = None
    cluster_size: int | None = None
    contacts_achieved: int | None = None
    contacts_desired: int | None = None
    max_penetration_m: float | None = None
    match: Match | None = None
    glb: str | None = None
    description: str | None = None
    # --- optional extension sections (typed, default None) go here
    #: The coverage fallback's relaxation step this grasp needed (issue 13, :mod:`graspmatch.fallback`:
    #: step name, index, contact tolerances, fraction of contacts, alignment triangle); None: none.
    relaxed: dict[str, Any] | None = None
    #: The fallback step without relaxation that found it (further down the E^w ranking, or a
    #: smaller alignment triangle of the pose, with the paper's tolerances); None: neither.
    fallback: dict[str, Any] | None = None
    #: MuJoCo physical validation (issue 10, :func:`graspmatch.simulate.run.simulate_grasp`):
    #: ``held``, ``held_directions``, per-direction displacement and rotation, or ``error``.
    simulation: dict[str, Any] | None = None
    #: OpenXR hand joints (issue 16, :func:`graspmatch.export.openxr.openxr_joints`), written
    #: with the GLB files.
    openxr: dict[str, Any] | None = None
    #: The GLB's ``reach_and_grasp`` animation summary (issue 16,
    #: :meth:`graspmatch.export.animation.HandAnimation.summary`): max penetration, clearance.
    animation: dict[str, Any] | None = None

    _source: Path | None = PrivateAttr(default=None)

    @field_validator("T_object_hand")
    @classmethod
    def _rigid(cls, v: list[list[float]]) -> list[list[float]]:
        if len(v) != 4 or any(len(row) != 4 for row in v):
            raise ValueError("must be a 4x4 matrix (a list of 4 rows of 4 numbers)")
        if not is_rigid(np.array(v, dtype=np.float64), tol=RIGID_TOL):
            raise ValueError("must be a rigid transform (a rotation and a translation in metres, last row 0 0 0 1)")
        return v

    @field_validator("joint_angles", mode="before")
    @classmethod
    def _joint_list(cls, v: Any) -> Any:
        if isinstance(v, list | tuple):  # the 21 angles in JOINT_NAMES order
            if len(v) != len(JOINT_NAMES):
                raise ValueError(f"as a list needs {len(JOINT_NAMES)} numbers ({', '.join(JOINT_NAMES)}), got {len(v)}")
            return dict(zip(JOINT_NAMES, v, strict=True))
        return v

    @field_validator("joint_angles")
    @classmethod
    def _joints(cls, v: dict[str, float]) -> dict[str, float]:
        unknown = sorted(set(v) - set(JOINT_NAMES))
        if unknown:
            raise ValueError(f"unknown joint name(s) {unknown}; valid: {', '.join(JOINT_NAMES)}")
        return {n: float(v.get(n, 0.0)) for n in JOINT_NAMES}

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

    def touching(self) -> list[Contact]:
        """The achieved contacts (those the quality measures use)."""
        return [c for c in self.contacts if c.achieved]

    @property
    def contact_ids(self) -> NDArray[np.int64]:
        """(m,) ids of the achieved contacts."""
        return np.array([c.id for c in self.touching()], dtype=np.int64)

    @property
    def contact_positions(self) -> FloatArray:
        """(m, 3) achieved contact points on the object, object frame [m]."""
        return np.array([c.position for c in self.touching()], dtype=np.float64).reshape(-1, 3)

    @property
    def contact_normals(self) -> FloatArray:
        """(m, 3) outward unit object normals at the achieved contacts, object frame."""
        return np.array([c.normal for c in self.touching()], dtype=np.float64).reshape(-1, 3)

    @property
    def R_world_object(self) -> FloatArray:
        """(3, 3) orientation of the object in the world from ``object.up``."""
        return self.object.R_world_object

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

    def to_json(self) -> dict[str, Any]:
        """The grasp as JSON data (``grasps.json`` entry / grasp file)."""
        return self.model_dump(mode="json")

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
        **fields: Any,
    ) -> Grasp:
        """Build (and validate) a grasp from arrays (object frame, metres, radians)."""
        n = np.asarray(contact_normals, dtype=np.float64).reshape(-1, 3)
        n = n / np.linalg.norm(n, axis=1, keepdims=True)
        ids = [int(i) for i in np.asarray(contact_ids).reshape(-1)]
        names = contact_names()
        return cls.model_validate(
            {
                "object": object if object is not None else {},
                "hand": HandRef.of(hand or HandParams()),
                "T_object_hand": np.asarray(T_object_hand, dtype=np.float64).tolist(),
                "joint_angles": HandModel.angles_to_dict(np.asarray(q, dtype=np.float64)),
                "contacts": [
                    Contact(id=i, name=names[i], position=[float(x) for x in p], normal=[float(x) for x in nn])
                    for i, p, nn in zip(ids, np.asarray(contact_positions).reshape(-1, 3), n, strict=True)
                ],
                **fields,
            }
        )


# --------------------------------------------------------------------------- file I/O
def describe_validation_error(e: ValidationError) -> str:
    """The first problems of a pydantic error as ``field a.b[0]: message; ...``."""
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


def parse_grasp(data: Any, source: str | Path = "<grasp>", *, defaults: Mapping[str, Any] | None = None) -> Grasp:
    """Validate an already-parsed JSON value as a grasp.

    Args:
        data: the JSON object.
        source: the file, for messages and to resolve a relative mesh path.
        defaults: values for fields ``data`` lacks (a ``grasps.json``'s top-level ``object``,
            ``hand`` and, for version 1, its ``parameters``).

    Raises:
        GraspFileError: naming ``source`` and the field at fault.
    """
    if not isinstance(data, Mapping):
        raise GraspFileError(source, "a grasp must be a JSON object")
    fmt = data.get("format", FORMAT)
    if fmt != FORMAT:
        raise GraspFileError(source, f"field format: expected {FORMAT!r}, got {fmt!r}")
    from graspmatch._checks import check_version

    check_version(dict(data), VERSION, "grasp", lambda problem: GraspFileError(source, problem))
    merged = {**(defaults or {}), **data}
    if merged.get("version", VERSION) == 1:
        missing = [k for k in V1_DEFAULTS if k not in merged]
        if missing:
            warnings.warn(
                f"{source}: version 1 grasp without {', '.join(missing)}; assuming "
                + ", ".join(f"{k}={V1_DEFAULTS[k]}" for k in missing)
                + " (re-evaluation may differ from synthesis)",
                GraspFileWarning,
                stacklevel=3,
            )
    try:
        g = Grasp.model_validate(merged)
    except ValidationError as e:
        raise GraspFileError(source, describe_validation_error(e)) from None
    g._source = Path(source) if not str(source).startswith("<") else None
    return g


def _v1_parameters(data: Mapping[str, Any]) -> dict[str, Any]:
    """task, mu, tendons, mode of a version-1 ``grasps.json`` (from its ``parameters``)."""
    params = data.get("parameters")
    if not isinstance(params, Mapping):
        return {}
    return {k: params[k] for k in ("task", "mu", "tendons", "mode") if k in params}


def load_grasps(path: str | Path) -> list[Grasp]:
    """Every grasp of a file: the ranked ``grasps`` of a ``grasps.json`` (in rank order), or the
    one grasp of a grasp file.

    Raises:
        GraspFileError: naming the file and the problem (unreadable, invalid JSON, missing field,
            wrong shape, non-rigid matrix, unknown joint, id/name mismatch...).
    """
    p = Path(path)
    data = read_json_file(p, "the grasp file", GraspFileError)
    if not isinstance(data, dict):
        raise GraspFileError(p, "the top level must be a JSON object")
    from graspmatch._checks import check_version

    what = "grasps file" if "grasps" in data and "joint_angles" not in data else "grasp file"
    check_version(data, VERSION, what, lambda problem: GraspFileError(p, problem))
    if "grasps" not in data or "joint_angles" in data:
        return [parse_grasp(data, p)]
    if data.get("format", GRASPS_FORMAT) != GRASPS_FORMAT:
        raise GraspFileError(p, f"field format: expected {GRASPS_FORMAT!r}, got {data.get('format')!r}")
    grasps = data["grasps"]
    if not isinstance(grasps, list) or not grasps:
        raise GraspFileError(p, "field grasps: must be a non-empty list of grasps")
    version = data.get("version", 1)
    defaults: dict[str, Any] = {k: data[k] for k in ("object", "hand") if k in data}
    defaults["version"] = version
    if version == 1:
        defaults.update(_v1_parameters(data))
        if isinstance(defaults.get("object"), Mapping):  # v1 top-level object had extra keys
            defaults["object"] = {k: v for k, v in defaults["object"].items() if k in ObjectRef.model_fields}
    out = []
    for i, entry in enumerate(grasps):
        try:
            out.append(parse_grasp(entry, p, defaults=defaults))
        except GraspFileError as e:
            raise GraspFileError(p, f"grasps[{i}]: {e.problem}") from None
    return out


def load_grasp(path: str | Path, index: int | None = None) -> Grasp:
    """One grasp of a file (``index`` into a ``grasps.json``'s ranked grasps; default 0, the best).

    Raises:
        GraspFileError: as :func:`load_grasps`, or ``index`` out of range.
    """
    grasps = load_grasps(path)
    i = 0 if index is None else index
    if not (0 <= i < len(grasps)):
        raise GraspFileError(path, f"grasp index {i} out of range: the file holds {len(grasps)} grasp(s)")
    return grasps[i]


def save_grasp(grasp: Grasp, path: str | Path) -> Path:
    """Write ``grasp`` as an indented grasp file (version 2); returns the path."""
    p = Path(path)
    data = grasp.model_copy(update={"version": VERSION}).to_json()
    p.write_text(json.dumps(data, indent=2) + "\n", encoding="utf-8")
    return p
