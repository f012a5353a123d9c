"""Grasp quality: the paper's task-based anatomical Q (Eq. 15-18) and Ferrari-Canny epsilon.

* :func:`grasp_quality` (``anatomical``): Q = min_i alpha_i / ||t_i|| with the tendon model,
  friction pyramids and the wrist bound.
* :func:`ferrari_canny_epsilon` (``epsilon``): the L1 grasp-wrench-space epsilon of robotics.
* :class:`Task`, :func:`gravity_task`, :func:`load_task`, :func:`resolve_task` (``task``).
* :func:`evaluate`: both measures of a :class:`~graspmatch.grasp.Grasp`, with the object's mass,
  centre of mass and torque scale resolved from the grasp or its mesh.  The one quality path:
  synthesis, ``graspmatch quality`` and the experiments all call it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, cast

import numpy as np
from numpy.typing import NDArray

from graspmatch import params
from graspmatch.errors import GraspFileError, GraspmatchError, OptionError
from graspmatch.grasp import Grasp
from graspmatch.hand.model import HandModel
from graspmatch.hand.tendons import TendonModel, Variant, load_tendon_model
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
    estimated_mass,
    gravity_task,
    load_task,
    mass_from_volume,
    object_mass,
    resolve_task,
)

if TYPE_CHECKING:
    from graspmatch.objects import GraspObject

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
    "estimated_mass",
    "evaluate",
    "ferrari_canny_epsilon",
    "grasp_epsilon",
    "grasp_quality",
    "gravity_task",
    "load_task",
    "mass_from_volume",
    "max_fingertip_force",
    "object_mass",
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
            ``"mesh volume x density"``, ``"mesh area x 0.5 mm sheet x density"``
            (:func:`graspmatch.quality.task.estimated_mass`) or ``"unknown"``.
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
    """Both quality measures of one grasp, and what they were computed with."""

    quality: QualityResult
    epsilon: EpsilonResult | None
    object: ObjectProperties
    mu: float
    tendons: str


def _load_object(grasp: Grasp) -> tuple[GraspObject | None, str | None]:
    """The grasp's object by :func:`graspmatch.objects.load_object` (its units and up axis), or
    (None, reason)."""
    path = grasp.object_path()
    if path is None:
        return None, "the grasp names no object mesh (object.path)"
    if not path.is_file():
        return None, f"object mesh {path} does not exist"
    from graspmatch.objects import load_object

    try:
        return load_object(path, units=grasp.object.units, up=grasp.object.up), None
    except GraspmatchError as e:
        return None, f"object mesh cannot be used ({e})"


def object_properties(
    grasp: Grasp, mass_kg: float | None = None, *, obj: GraspObject | None = None, need_mass: bool = True
) -> ObjectProperties:
    """Resolve the object's mass, centre of mass and torque scale.

    Each comes from the grasp's ``object`` section when it holds it, else from the object: ``obj``
    when given, else the mesh at ``object.path`` loaded by :func:`graspmatch.objects.load_object`
    with the grasp's ``units`` and ``up``.  Mass: ``mass_kg`` if given, else ``object.mass_kg``,
    else ``object.volume_m3`` x density, else the object's
    :func:`~graspmatch.quality.task.object_mass` (its volume x
    :data:`~graspmatch.params.DEFAULT_DENSITY_KG_M3`, at least a 0.5 mm sheet's).  Centre of mass:
    ``object.center_of_mass``, else the object's (:attr:`GraspObject.center_mass`).  Torque
    scale: ``object.torque_scale_m``, else the largest distance from the centre of mass to a mesh
    vertex (GraspIt!), else to a contact.

    Raises:
        GraspFileError: mass (when ``need_mass``) or centre of mass cannot be found; the message
            says what to add.
    """
    src = grasp.source or "<grasp>"
    ref = grasp.object
    loaded: list[GraspObject | None] = [obj]
    problem: list[str | None] = [None]

    def get_obj() -> GraspObject | None:
        if loaded[0] is None and problem[0] is None:
            loaded[0], problem[0] = _load_object(grasp)
        return loaded[0]

    if mass_kg is not None:
        if not (mass_kg > 0 and np.isfinite(mass_kg)):
            raise OptionError(f"--mass must be a positive number of kg, got {mass_kg}")
        mass, msrc = float(mass_kg), "option"
    elif ref.mass_kg is not None:
        mass, msrc = float(ref.mass_kg), "file"
    elif ref.volume_m3 is not None:
        mass, msrc = mass_from_volume(ref.volume_m3), "file volume x density"
    elif (o := get_obj()) is not None:
        mass, msrc = object_mass(o)
    else:
        if need_mass:
            raise GraspFileError(
                src,
                f"no object mass: {problem[0]}; give --mass KG or add object.mass_kg "
                f"(density {params.DEFAULT_DENSITY_KG_M3:g} kg/m^3 is used with a readable mesh)",
            )
        mass, msrc = None, "unknown"

    if ref.center_of_mass is not None:
        com, csrc = np.asarray(ref.center_of_mass, dtype=np.float64), "file"
    elif (o := get_obj()) is not None:
        com, csrc = np.asarray(o.center_mass, dtype=np.float64), "mesh"
    else:
        raise GraspFileError(
            src, f"no centre of mass: {problem[0]}; add object.center_of_mass [x, y, z] (object frame, m)"
        )

    if ref.torque_scale_m is not None:
        rho, rsrc = float(ref.torque_scale_m), "file"
    elif (o := get_obj()) is not None:
        rho, rsrc = torque_scale_from_vertices(np.asarray(o.mesh.vertices), com), "mesh"
    else:
        P = grasp.contact_positions
        rho = float(np.max(np.linalg.norm(P - com, axis=1))) if len(P) else 1.0
        rho, rsrc = (rho if rho > 0 else 1.0), "contacts"
    return ObjectProperties(mass, msrc, com, csrc, rho, rsrc)


def grasp_epsilon(grasp: Grasp, properties: ObjectProperties, *, mu: float | None = None) -> EpsilonResult:
    """Ferrari-Canny epsilon of the grasp's achieved contacts (the epsilon of :func:`evaluate`)."""
    return ferrari_canny_epsilon(
        grasp.contact_positions,
        grasp.contact_normals,
        properties.center_of_mass,
        torque_scale_m=properties.torque_scale_m,
        mu=grasp.mu if mu is None else mu,
    )


#: ``quality.reason`` of a grasp without an achieved contact.
NO_CONTACT_REASON = "no contact achieved"


def evaluate(
    grasp: Grasp,
    obj: GraspObject | None = None,
    *,
    task: Task | str | Path | None = None,
    mass_kg: float | None = None,
    mu: float | None = None,
    tendons: TendonModel | str | None = None,
    wrist: WristModel | None = DEFAULT_WRIST,
    R_world_object: FloatArray | None = None,
    hand: HandModel | None = None,
    epsilon: bool = True,
    properties: ObjectProperties | None = None,
) -> GraspEvaluation:
    """Anatomical Q (Eq. 15-18) and Ferrari-Canny epsilon of a grasp: the one quality path.

    Everything defaults to what the grasp carries, so ``evaluate(grasp)`` gives back the Q and
    epsilon synthesis reported for it.  The achieved contacts (positions and outward normals from
    the grasp) are the contacts; the Jacobian comes from the hand model posed by
    ``joint_angles``; the world orientation from ``object.up``.

    Args:
        grasp: the grasp.
        obj: the grasped object, when already loaded (synthesis); else it is loaded from
            ``object.path`` if the grasp lacks its mass properties (:func:`object_properties`).
        task: a :class:`Task`, ``"gravity"`` or a task JSON file (default ``grasp.task``).
        mass_kg: overrides the grasp's mass (used by the gravity task only).
        mu: friction coefficient (default ``grasp.mu``).
        tendons: tendon model or variant name (default ``grasp.tendons``).
        wrist: wrist model (default :data:`DEFAULT_WRIST`).
        R_world_object: (3, 3) object orientation in the world (default from ``object.up``).
        hand: the hand model, when already built (must match ``grasp.hand``).
        epsilon: also compute the Ferrari-Canny epsilon (else ``epsilon`` is None).
        properties: the object's mass properties, when already resolved (synthesis: once per
            object).
    """
    spec = grasp.task if task is None else task
    needs_mass = isinstance(spec, str) and spec in BUILTIN_TASKS
    props = properties or object_properties(grasp, mass_kg, obj=obj, need_mass=needs_mass)
    t = spec if isinstance(spec, Task) else resolve_task(spec, props.mass_kg)
    mu_ = grasp.mu if mu is None else float(mu)
    if tendons is None or isinstance(tendons, str):
        variant = grasp.tendons if tendons is None else tendons
        tm = load_tendon_model(cast(Variant, variant))  # it checks the name
    else:
        tm, variant = tendons, tendons.variant
    R = grasp.R_world_object if R_world_object is None else R_world_object
    ids, P, N = grasp.contact_ids, grasp.contact_positions, grasp.contact_normals
    if len(ids) == 0:
        k = len(t.wrenches)
        z = np.zeros(k)
        qr = QualityResult(
            0.0, z, z, ("no contacts",) * k, NO_CONTACT_REASON, 0, t,
            np.zeros((k, 0, 3)), np.zeros((k, tm.n)), np.zeros((k, 3)), np.zeros((k, 3)), tm.names,
        )  # fmt: skip
    else:
        qr = grasp_quality(
            hand or grasp.hand_model(), grasp.q, grasp.T, ids, N, t,
            R_world_object=R, center_of_mass_object=props.center_of_mass, mu=mu_,
            contact_positions_object=P, tendons=tm, wrist=wrist,
        )  # fmt: skip
    eps = grasp_epsilon(grasp, props, mu=mu_) if epsilon else None
    return GraspEvaluation(qr, eps, props, mu_, str(variant))
