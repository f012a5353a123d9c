"""Tasks: the wrenches a grasp must be able to exert on the object (paper Sec. IV-A.1, Fig. 10).

A task is a set of 6-D wrenches ``t_i = (f_x, f_y, f_z, tau_x, tau_y, tau_z)`` [N, N m]: the
extreme points of the set of wrenches the hand must be able to apply *to the object*.  Torques are
about the object's centre of mass.  Wrenches are given in the world frame (gravity along world -z)
unless the task says ``frame: "object"``.

Task file (JSON), schema::

    {
      "name": "lift-and-pour",              # optional, default: the file name
      "frame": "world",                     # optional: "world" (default) or "object"
      "wrenches": [[fx, fy, fz, tx, ty, tz],  # at least one; N and N m; none all zero
                   ...]
    }

Mass for the built-in task: given by the user, or :func:`estimated_mass` (volume x
:data:`~graspmatch.params.DEFAULT_DENSITY_KG_M3`, and no less than a 0.5 mm sheet's of the
same surface).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Literal

import numpy as np
from numpy.typing import NDArray

from graspmatch import params
from graspmatch._checks import MAX_WRENCH, MIN_WRENCH, wrench_size
from graspmatch._io import read_json_file
from graspmatch.errors import OptionError, TaskError

if TYPE_CHECKING:
    from graspmatch.objects import GraspObject

FloatArray = NDArray[np.float64]
Frame = Literal["world", "object"]
FRAMES: tuple[str, ...] = ("world", "object")
BUILTIN_TASKS: tuple[str, ...] = ("gravity",)

_DEFAULTS = params.Params()


@dataclass(frozen=True, eq=False)
class Task:
    """A named set of task wrenches.

    Attributes:
        name: label shown in reports.
        wrenches: (k, 6) wrenches the hand must apply to the object [N, N m], torques about the
            object's centre of mass, in ``frame``.
        frame: ``"world"`` (default; gravity is world -z) or ``"object"``.
    """

    name: str
    wrenches: FloatArray
    frame: Frame = "world"

    def __post_init__(self) -> None:
        w = np.asarray(self.wrenches, dtype=np.float64)
        if w.ndim != 2 or w.shape[1] != 6 or w.shape[0] == 0:
            raise ValueError(f"task wrenches must have shape (k, 6) with k >= 1, got {w.shape}")
        if not np.all(np.isfinite(w)):
            raise ValueError("task wrenches must be finite")
        if np.any(np.linalg.norm(w, axis=1) == 0.0):
            raise ValueError("a task wrench is all zero; every wrench needs a direction")
        if self.frame not in FRAMES:
            raise ValueError(f"task frame must be one of {', '.join(FRAMES)}, not {self.frame!r}")
        w.setflags(write=False)
        object.__setattr__(self, "wrenches", w)

    @property
    def norms(self) -> FloatArray:
        """(k,) ||t_i|| [N or N m, mixed as the paper does]."""
        return np.linalg.norm(self.wrenches, axis=1)

    def scaled(self, factor: float) -> Task:
        """The same task with every wrench multiplied by ``factor``."""
        return Task(self.name, self.wrenches * factor, self.frame)

    def in_world(self, R_world_object: FloatArray) -> FloatArray:
        """(k, 6) wrenches in the world frame."""
        if self.frame == "world":
            return np.array(self.wrenches)
        R = np.asarray(R_world_object, dtype=np.float64)
        return np.hstack([self.wrenches[:, :3] @ R.T, self.wrenches[:, 3:] @ R.T])


def gravity_task(
    mass_kg: float,
    tilt_rad: float = _DEFAULTS.task_tilt_rad,
    count: int = _DEFAULTS.task_tilt_count,
) -> Task:
    """The paper's Fig. 10 task: hold the object against gravity, upright or slightly tilted.

    Pure forces through the centre of mass of magnitude m g: the vertical one ``(0, 0, +m g)``
    and ``count`` forces tilted ``tilt_rad`` from vertical (default 20 deg) at azimuths
    ``360 deg * j / count`` about world +z, starting at world +x (default: 0, 90, 180, 270 deg).
    So by default 5 wrenches; the support force must stay within 20 deg of vertical.

    Args:
        mass_kg: object mass [kg] (> 0).
        tilt_rad: angle of the tilted forces from vertical [rad], 0 <= tilt < pi/2.
        count: number of tilted forces (0 gives the vertical force only).
    """
    if not (mass_kg > 0 and math.isfinite(mass_kg)):
        raise OptionError(f"object mass must be a positive number of kg, got {mass_kg}")
    if not MIN_WRENCH <= mass_kg * params.GRAVITY <= MAX_WRENCH:
        raise OptionError(f"object mass {mass_kg:g} kg gives a task force outside {MIN_WRENCH:g} to {MAX_WRENCH:g} N")
    if not (0.0 <= tilt_rad < math.pi / 2):
        raise OptionError(f"task tilt must be in [0, pi/2) rad, got {tilt_rad}")
    if count < 0:
        raise OptionError(f"task tilt count must be >= 0, got {count}")
    w = mass_kg * params.GRAVITY
    rows = [[0.0, 0.0, w, 0.0, 0.0, 0.0]]
    for j in range(count):
        az = 2.0 * math.pi * j / count
        s = math.sin(tilt_rad)
        rows.append([w * s * math.cos(az), w * s * math.sin(az), w * math.cos(tilt_rad), 0, 0, 0])
    return Task("gravity", np.array(rows, dtype=np.float64), "world")


def mass_from_volume(volume_m3: float, density_kg_m3: float = params.DEFAULT_DENSITY_KG_M3) -> float:
    """Mass [kg] of a solid of ``volume_m3`` [m^3] at the default density (500 kg/m^3)."""
    if not (volume_m3 > 0 and math.isfinite(volume_m3)):
        raise OptionError(f"object volume must be positive to estimate its mass, got {volume_m3} m^3")
    return float(volume_m3 * density_kg_m3)


#: Thickness of the thinnest solid :func:`estimated_mass` assumes [m] (ours): a sheet this thick
#: has a volume of half its surface area (both faces) times it.  Every object of
#: ``../shared/data`` (58 YCB scans, 64 GRAB meshes) encloses at least twice that volume (the
#: closest: the YCB plate, 1.96 times; the cups, 3.8 or more), so none of them is changed; a card, a leaf
#: or a one-sided open scan encloses next to none, and its task force would be next to nothing
#: (Q in the billions).
MIN_SHEET_THICKNESS_M = 5e-4

MASS_FROM_VOLUME = "mesh volume x density"
MASS_FROM_SHEET = "mesh area x 0.5 mm sheet x density"


def estimated_mass(
    volume_m3: float, area_m2: float, density_kg_m3: float = params.DEFAULT_DENSITY_KG_M3
) -> tuple[float, str]:
    """Default mass [kg] of an object of ``volume_m3`` [m^3] and surface ``area_m2`` [m^2], and
    where it came from (:data:`MASS_FROM_VOLUME` or :data:`MASS_FROM_SHEET`).

    The volume (its size, for the signed volume of an open scan) x the density, but no less than
    a sheet :data:`MIN_SHEET_THICKNESS_M` thick covering half the surface: a flat or one-sided
    mesh encloses little or no volume, not little mass.
    """
    if not (area_m2 > 0 and math.isfinite(area_m2)):
        raise OptionError(f"object surface area must be positive to estimate its mass, got {area_m2} m^2")
    volume = abs(volume_m3) if math.isfinite(volume_m3) else 0.0
    sheet = 0.5 * area_m2 * MIN_SHEET_THICKNESS_M
    if volume >= sheet:
        return float(volume * density_kg_m3), MASS_FROM_VOLUME
    return float(sheet * density_kg_m3), MASS_FROM_SHEET


def sheet_mass_warning(obj: GraspObject, mass_kg: float) -> str:
    """The warning for a mass :func:`object_mass` took from the sheet floor."""
    return (
        f"{obj.path or obj.name}: the mesh encloses {abs(obj.volume_m3) * 1e6:.3g} cm^3 for "
        f"{obj.area_m2 * 1e4:.3g} cm^2 of surface (a sheet or an open scan); its mass is taken as a "
        f"{MIN_SHEET_THICKNESS_M * 1e3:g} mm sheet's, {mass_kg * 1e3:.3g} g: pass --mass KG to set it"
    )


def object_mass(obj: GraspObject) -> tuple[float, str]:
    """:func:`estimated_mass` of an object (its ``volume_m3`` and ``area_m2``)."""
    return estimated_mass(obj.volume_m3, obj.area_m2)


def load_task(path: str | Path) -> Task:
    """Read a task JSON file (schema in the module docstring).

    Raises:
        TaskError: naming the file and the problem (unreadable, not JSON, bad field).
    """
    p = Path(path)
    data = read_json_file(p, "the task file", TaskError)
    if not isinstance(data, dict):
        raise TaskError(p, 'the top level must be an object {"name": ..., "wrenches": [...]}')
    unknown = sorted(set(data) - {"name", "frame", "wrenches", "description"})
    if unknown:
        raise TaskError(p, f"unknown field(s) {unknown}; valid: name, frame, wrenches, description")
    if "wrenches" not in data:
        raise TaskError(p, 'missing field "wrenches" (a list of [fx, fy, fz, tx, ty, tz])')
    raw = data["wrenches"]
    if not isinstance(raw, list) or not raw:
        raise TaskError(p, '"wrenches" must be a non-empty list of [fx, fy, fz, tx, ty, tz]')
    rows = []
    for i, w in enumerate(raw):
        if (
            not isinstance(w, list)
            or len(w) != 6
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in w)
        ):
            raise TaskError(p, f"wrenches[{i}] must be a list of 6 numbers [N, N, N, N m, N m, N m]")
        if not all(math.isfinite(v) for v in w):
            raise TaskError(p, f"wrenches[{i}] holds a non-finite number")
        if not any(v != 0 for v in w):
            raise TaskError(p, f"wrenches[{i}] is all zero; every wrench needs a direction")
        size = wrench_size(w)
        if not MIN_WRENCH <= size <= MAX_WRENCH:
            raise TaskError(
                p, f"wrenches[{i}] has size {size:.3g}, outside {MIN_WRENCH:g} to {MAX_WRENCH:g} (N and N m)"
            )
        rows.append([float(v) for v in w])
    frame = data.get("frame", "world")
    if frame not in FRAMES:
        raise TaskError(p, f'"frame" must be one of {", ".join(FRAMES)}, not {frame!r}')
    name = data.get("name", p.stem)
    if not isinstance(name, str):
        raise TaskError(p, '"name" must be a string')
    return Task(name, np.array(rows), frame)


def resolve_task(spec: str | Path, mass_kg: float | None) -> Task:
    """``"gravity"`` (needs ``mass_kg``) or the path of a task JSON file.

    Raises:
        OptionError: ``"gravity"`` without a mass.
        TaskError: a bad task file.
    """
    if isinstance(spec, str) and spec in BUILTIN_TASKS:
        if mass_kg is None:
            raise OptionError("the gravity task needs the object's mass (give --mass KG)")
        return gravity_task(mass_kg)
    p = Path(spec)
    if not p.exists():
        raise TaskError(p, f"no such task file; give a JSON file or one of: {', '.join(BUILTIN_TASKS)}")
    return load_task(p)
