"""Grasp quality: the paper's task-based anatomical Q (Eq. 15-18) and Ferrari-Canny epsilon.

* :func:`grasp_quality` (``anatomical``): Q = min_i alpha_i / ||t_i|| with the tendon model,
  friction pyramids and the wrist bound.
* :func:`ferrari_canny_epsilon` (``epsilon``): the L1 grasp-wrench-space epsilon of robotics.
* :class:`Task`, :func:`gravity_task`, :func:`load_task`, :func:`resolve_task` (``task``).
* :func:`evaluate_grasp`: both measures for a :class:`~graspmatch.grasp_file.GraspFile`, with the
  object's mass, centre of mass and torque scale resolved from the file or its mesh.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, cast

import numpy as np
from numpy.typing import NDArray

from graspmatch import params
from graspmatch.errors import GraspFileError, OptionError
from graspmatch.grasp_file import UNITS_SCALE, GraspFile
from graspmatch.hand.tendons import TendonModel
from graspmatch.quality.anatomical import (
    ALPHA_ZERO_N,
    DEFAULT_WRIST,
    QualityResult,
    WristModel,
    alpha_upper_bound,
    grasp_quality,
    max_fingertip_force,
    pyramid_edges,
)
from graspmatch.quality.epsilon import (
    EpsilonResult,
    ferrari_canny_epsilon,
    primitive_wrenches,
    torque_scale_from_vertices,
)
from graspmatch.quality.task import (
    BUILTIN_TASKS,
    Task,
    gravity_task,
    load_task,
    mass_from_volume,
    resolve_task,
)

if TYPE_CHECKING:
    import trimesh

FloatArray = NDArray[np.float64]

__all__ = [
    "ALPHA_ZERO_N",
    "BUILTIN_TASKS",
    "DEFAULT_WRIST",
    "EpsilonResult",
    "GraspEvaluation",
    "ObjectProperties",
    "QualityResult",
    "Task",
    "WristModel",
    "alpha_upper_bound",
    "evaluate_grasp",
    "ferrari_canny_epsilon",
    "grasp_quality",
    "gravity_task",
    "load_task",
    "mass_from_volume",
    "max_fingertip_force",
    "object_properties",
    "primitive_wrenches",
    "pyramid_edges",
    "resolve_task",
    "torque_scale_from_vertices",
]


@dataclass(frozen=True, eq=False)
class ObjectProperties:
    """Mass, centre of mass and torque scale of a grasp's object, with where each came from.

    Attributes:
        mass_kg: mass [kg] (None if it could not be found; the gravity task then fails).
        mass_source: ``"option"``, ``"file"``, ``"file volume x density"``,
            ``"mesh volume x density"`` or ``"unknown"``.
        center_of_mass: (3,) object frame [m].
        com_source: ``"file"`` or ``"mesh"``.
        torque_scale_m: Ferrari-Canny torque scaling length [m].
        torque_scale_source: ``"file"``, ``"mesh"`` or ``"contacts"`` (max distance from the
            centre of mass to a contact: a stand-in when no mesh is readable).
    """

    mass_kg: float | None
    mass_source: str
    center_of_mass: FloatArray
    com_source: str
    torque_scale_m: float
    torque_scale_source: str


@dataclass(frozen=True, eq=False)
class GraspEvaluation:
    """Both quality measures of one grasp file."""

    quality: QualityResult
    epsilon: EpsilonResult
    object: ObjectProperties
    mu: float


def _load_mesh(grasp: GraspFile) -> tuple[trimesh.Trimesh | None, str | None]:
    """The grasp's object mesh in metres (object frame), or (None, reason)."""
    path = grasp.object_path()
    if path is None:
        return None, "the grasp file names no object mesh (object.path)"
    if not path.is_file():
        return None, f"object mesh {path} does not exist"
    try:
        import trimesh

        mesh = cast("trimesh.Trimesh", trimesh.load(str(path), force="mesh"))
    except Exception as e:  # trimesh raises many types on bad files
        return None, f"object mesh {path} cannot be read ({e})"
    if len(getattr(mesh, "vertices", ())) == 0:
        return None, f"object mesh {path} is empty"
    mesh.apply_scale(UNITS_SCALE[grasp.object.units])
    return mesh, None


def object_properties(grasp: GraspFile, mass_kg: float | None = None, *, need_mass: bool = True) -> ObjectProperties:
    """Resolve the object's mass, centre of mass and torque scale.

    Mass: ``mass_kg`` if given, else ``object.mass_kg``, else ``object.volume_m3`` x density,
    else the mesh's volume x :data:`~graspmatch.params.DEFAULT_DENSITY_KG_M3` (the convex hull's
    if the mesh is not watertight).  Centre of mass: ``object.center_of_mass``, else the mesh's
    (volume centroid if watertight, else area centroid).  Torque scale: ``object.torque_scale_m``,
    else the largest distance from the centre of mass to a mesh vertex (GraspIt!), else to a contact.

    Raises:
        GraspFileError: mass (when ``need_mass``) or centre of mass cannot be found; the message
            says what to add.
    """
    src = grasp.source or "<grasp>"
    obj = grasp.object
    mesh: trimesh.Trimesh | None = None
    mesh_problem: str | None = None

    def get_mesh() -> trimesh.Trimesh | None:
        nonlocal mesh, mesh_problem
        if mesh is None and mesh_problem is None:
            mesh, mesh_problem = _load_mesh(grasp)
        return mesh

    if mass_kg is not None:
        if not (mass_kg > 0 and np.isfinite(mass_kg)):
            raise OptionError(f"--mass must be a positive number of kg, got {mass_kg}")
        mass, msrc = float(mass_kg), "option"
    elif obj.mass_kg is not None:
        mass, msrc = float(obj.mass_kg), "file"
    elif obj.volume_m3 is not None:
        mass, msrc = mass_from_volume(obj.volume_m3), "file volume x density"
    elif (m := get_mesh()) is not None:
        vol = float(m.volume) if m.is_watertight else float(m.convex_hull.volume)
        mass, msrc = mass_from_volume(abs(vol)), "mesh volume x density"
    else:
        if need_mass:
            raise GraspFileError(
                src,
                f"no object mass: {mesh_problem}; give --mass KG or add object.mass_kg "
                f"(density {params.DEFAULT_DENSITY_KG_M3:g} kg/m^3 is used with a readable mesh)",
            )
        mass, msrc = None, "unknown"

    if obj.center_of_mass is not None:
        com, csrc = np.asarray(obj.center_of_mass, dtype=np.float64), "file"
    elif (m := get_mesh()) is not None:
        com = np.asarray(m.center_mass if m.is_watertight else m.centroid, dtype=np.float64)
        csrc = "mesh"
    else:
        raise GraspFileError(
            src,
            f"no centre of mass: {mesh_problem}; add object.center_of_mass [x, y, z] (object frame, m)",
        )

    if obj.torque_scale_m is not None:
        rho, rsrc = float(obj.torque_scale_m), "file"
    elif (m := get_mesh()) is not None:
        rho, rsrc = torque_scale_from_vertices(m.vertices, com), "mesh"
    else:
        P = grasp.contact_positions
        rho = float(np.max(np.linalg.norm(P - com, axis=1))) if len(P) else 1.0
        rho, rsrc = (rho if rho > 0 else 1.0), "contacts"
    return ObjectProperties(mass, msrc, com, csrc, rho, rsrc)


def evaluate_grasp(
    grasp: GraspFile,
    task: Task | str | Path = "gravity",
    *,
    mass_kg: float | None = None,
    mu: float = params.Params().mu,
    tendons: TendonModel | None = None,
    wrist: WristModel | None = DEFAULT_WRIST,
) -> GraspEvaluation:
    """Anatomical Q and Ferrari-Canny epsilon of a grasp file.

    The world orientation comes from ``object.up_axis``; contact positions and normals from the
    file; the Jacobian from the hand model posed by ``joint_angles``.

    Args:
        grasp: the grasp.
        task: a :class:`Task`, ``"gravity"`` or the path of a task JSON file.
        mass_kg: overrides the file's mass (needed by the gravity task only).
        mu: friction coefficient.
        tendons: tendon model (default: the paper's Table III as printed).
        wrist: wrist model (default :data:`DEFAULT_WRIST`).
    """
    needs_mass = isinstance(task, str) and task in BUILTIN_TASKS
    props = object_properties(grasp, mass_kg, need_mass=needs_mass)
    t = task if isinstance(task, Task) else resolve_task(task, props.mass_kg)
    hand = grasp.hand_model()
    R = grasp.R_world_object
    qr = grasp_quality(
        hand, grasp.q, grasp.T, grasp.contact_ids, grasp.contact_normals, t,
        R_world_object=R, center_of_mass_object=props.center_of_mass, mu=mu,
        contact_positions_object=grasp.contact_positions, tendons=tendons, wrist=wrist,
    )
    eps = ferrari_canny_epsilon(
        grasp.contact_positions, grasp.contact_normals, props.center_of_mass,
        torque_scale_m=props.torque_scale_m, mu=mu,
    )
    return GraspEvaluation(qr, eps, props, mu)
