"""Run the fixed protocol (see :mod:`graspmatch.simulate`) on one grasp or a whole result."""

from __future__ import annotations

import copy
import math
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import trimesh
from numpy.typing import NDArray

from graspmatch.errors import OptionError, SimulationError
from graspmatch.hand.model import JOINT_NAMES, N_DOF, HandModel
from graspmatch.hand.tendons import TendonModel, load_tendon_model
from graspmatch.simulate.decompose import ConvexPieces, convex_pieces
from graspmatch.simulate.scene import TIMESTEP_S, SceneSpec, build_scene, compile_scene, quat_to_mat

FloatArray = NDArray[np.float64]

#: Extra flexion of every flexion joint over its synthesised angle: the squeeze [rad] (10 deg).
SQUEEZE_RAD = float(np.deg2rad(10.0))
#: Settling time with the object welded in place and no gravity [s].
SETTLE_S = 0.3
#: Default time under gravity per direction [s].
DURATION_S = 1.0
#: Gravity [m/s^2].
GRAVITY_M_S2 = 9.81
#: Held: the object's centre moves less than this [m] ...
HELD_DISPLACEMENT_M = 0.02
#: ... and it turns less than this [deg].
HELD_ROTATION_DEG = 20.0
#: Default friction coefficient (the paper's; ``Params().mu``).
DEFAULT_MU = 0.5
#: Divergence: object speed [m/s] or angular speed [rad/s] beyond these is an exploding simulation
#: (free fall for 1 s reaches 9.8 m/s).
MAX_SPEED_M_S = 50.0
MAX_ANGULAR_SPEED_RAD_S = 2000.0
#: The six gravity directions, in this order (world frame); index 5 (-z) is the task's.
DIRECTIONS: tuple[tuple[str, tuple[float, float, float]], ...] = (
    ("+x", (1.0, 0.0, 0.0)),
    ("-x", (-1.0, 0.0, 0.0)),
    ("+y", (0.0, 1.0, 0.0)),
    ("-y", (0.0, -1.0, 0.0)),
    ("+z", (0.0, 0.0, 1.0)),
    ("-z", (0.0, 0.0, -1.0)),
)
FLEX_MASK = np.array([n.endswith("_flex") for n in JOINT_NAMES])


def protocol() -> dict[str, Any]:
    """The protocol's constants, as written into ``simulation.json``."""
    from graspmatch.simulate.scene import SATURATION_RAD

    return {
        "squeeze_deg": math.degrees(SQUEEZE_RAD),
        "settle_s": SETTLE_S,
        "gravity_m_s2": GRAVITY_M_S2,
        "directions": [d for d, _ in DIRECTIONS],
        "held_displacement_m": HELD_DISPLACEMENT_M,
        "held_rotation_deg": HELD_ROTATION_DEG,
        "timestep_s": TIMESTEP_S,
        "actuator_saturation_deg": math.degrees(SATURATION_RAD),
        "held_direction": "-z",
    }


@dataclass(frozen=True)
class SimObject:
    """The object as the simulation needs it (object frame, metres).

    Attributes:
        mesh: the closed (or repaired) object mesh.
        pieces: its convex collision pieces.
        mass_kg: mass [kg].
        com: (3,) centre of mass [m].
        inertia: (3, 3) inertia about the centre of mass [kg m^2].
        R_world_object: (3, 3) orientation in the world (up axis to +z).
        name: for messages.
    """

    mesh: trimesh.Trimesh
    pieces: ConvexPieces
    mass_kg: float
    com: FloatArray
    inertia: FloatArray
    R_world_object: FloatArray
    name: str


def prepare_object(
    mesh: trimesh.Trimesh,
    mass_kg: float,
    R_world_object: FloatArray,
    *,
    name: str = "object",
    use_cache: bool = True,
) -> SimObject:
    """Mass properties and convex pieces of an object (decomposed once, then cached).

    Raises:
        SimulationError: no volume, a non-positive mass, or no decomposition.
    """
    if not (mass_kg > 0 and math.isfinite(mass_kg)):
        raise SimulationError(f"{name}: mass must be a positive number of kg, got {mass_kg}")
    pieces = convex_pieces(mesh, name=name, use_cache=use_cache)
    vol = float(mesh.volume) if mesh.is_watertight else 0.0
    if vol > 1e-9:
        com = np.asarray(mesh.center_mass, dtype=np.float64)
        inertia = np.asarray(mesh.moment_inertia, dtype=np.float64) * (mass_kg / (vol * mesh.density))
    else:  # open mesh: the union of the convex pieces stands in for the solid
        hulls = [trimesh.Trimesh(v, f, process=False) for v, f in pieces.pieces]
        vols = np.array([abs(h.volume) for h in hulls])
        if vols.sum() <= 1e-9:
            raise SimulationError(f"{name}: the mesh encloses no volume; it cannot be a solid body")
        com = (np.array([h.center_mass for h in hulls]) * vols[:, None]).sum(0) / vols.sum()
        inertia = np.zeros((3, 3))
        for h, vi in zip(hulls, vols, strict=True):
            # parallel-axis theorem per piece, each piece's mass share by volume
            mi = mass_kg * vi / vols.sum()
            Ii = np.asarray(h.moment_inertia) * (mi / (abs(h.volume) * h.density))
            r = np.asarray(h.center_mass) - com
            inertia += Ii + mi * (r @ r * np.eye(3) - np.outer(r, r))
    ev = np.linalg.eigvalsh(0.5 * (inertia + inertia.T))
    if not np.all(np.isfinite(ev)) or ev.min() <= 0:
        raise SimulationError(f"{name}: the mesh gives no valid inertia (is it closed and not flat?)")
    return SimObject(mesh, pieces, float(mass_kg), com, inertia, np.asarray(R_world_object, dtype=float), name)


def _rotation_deg(R0: FloatArray, R1: FloatArray) -> float:
    c = (np.trace(R0.T @ R1) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def scene_for(
    obj: SimObject,
    hand: HandModel,
    q: FloatArray,
    T_object_hand: FloatArray,
    *,
    mu: float = DEFAULT_MU,
    tendons: TendonModel | None = None,
) -> SceneSpec:
    """The MJCF scene of one grasp (for ``--export-mjcf``)."""
    return build_scene(
        hand,
        tendons or load_tendon_model("anatomical"),
        obj.pieces.pieces,
        mass_kg=obj.mass_kg,
        com_object=obj.com,
        inertia_object=obj.inertia,
        R_world_object=obj.R_world_object,
        T_object_hand=T_object_hand,
        mu=mu,
        q=q,
        name=obj.name,
    )


def _n_threads() -> int:
    return max(1, min(len(DIRECTIONS), os.cpu_count() or 1))


class Simulator:
    """A compiled scene of one object and hand, reused for every grasp (only the wrist moves).

    Args:
        obj: the prepared object.
        hand: the hand model.
        mu: friction coefficient.
        tendons: tendon model of the actuators (default: the anatomical variant).
    """

    def __init__(
        self, obj: SimObject, hand: HandModel, *, mu: float = DEFAULT_MU, tendons: TendonModel | None = None
    ) -> None:
        import mujoco

        if not (mu >= 0 and math.isfinite(mu)):
            raise OptionError(f"--mu must be a non-negative number, got {mu}")
        self.obj, self.hand, self.mu = obj, hand, float(mu)
        self.tendons = tendons or load_tendon_model("anatomical")
        self.spec = scene_for(obj, hand, hand.zero_pose(), np.eye(4), mu=mu, tendons=self.tendons)
        m = compile_scene(self.spec)
        self.model = m
        J = mujoco.mjtObj.mjOBJ_JOINT
        self.qadr = np.array([m.jnt_qposadr[mujoco.mj_name2id(m, J, n)] for n in JOINT_NAMES])
        self.palm = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "hand_palm")
        self.oid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "object")
        oj = mujoco.mj_name2id(m, J, "object")
        self.ja, self.va = int(m.jnt_qposadr[oj]), int(m.jnt_dofadr[oj])
        self.models = []
        for _, g in DIRECTIONS:
            mk = copy.copy(m)
            mk.opt.gravity[:] = GRAVITY_M_S2 * np.asarray(g)
            mk.eq_active0[:] = 0
            self.models.append(mk)
        self.datas = [mujoco.MjData(m) for _ in range(_n_threads())]

    def _place(self, T_object_hand: FloatArray) -> None:
        from graspmatch.simulate.scene import mat_to_quat

        T_wo = np.eye(4)
        T_wo[:3, :3] = self.obj.R_world_object
        T_wh = T_wo @ np.asarray(T_object_hand, dtype=np.float64)
        pos, quat = T_wh[:3, 3], mat_to_quat(T_wh[:3, :3])
        for mk in (self.model, *self.models):
            mk.body_pos[self.palm] = pos
            mk.body_quat[self.palm] = quat

    def run(self, q: FloatArray, T_object_hand: FloatArray, duration_s: float = DURATION_S) -> dict[str, Any]:
        """Run the protocol on one grasp (see :func:`simulate_grasp`)."""
        import mujoco
        from mujoco import rollout

        t0 = time.perf_counter()
        q = np.asarray(q, dtype=np.float64)
        if q.shape != (N_DOF,) or not np.all(np.isfinite(q)):
            raise SimulationError(f"joint angles must be {N_DOF} finite numbers")
        if not (duration_s > 0 and math.isfinite(duration_s)):
            raise OptionError(f"--duration must be a positive number of seconds, got {duration_s}")
        T = np.asarray(T_object_hand, dtype=np.float64)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise SimulationError("T_object_hand must be a finite 4x4 matrix")
        base: dict[str, Any] = {"mu": self.mu, "mass_kg": self.obj.mass_kg, "duration_s": float(duration_s)}
        m, oid = self.model, self.oid
        self._place(T)
        d = mujoco.MjData(m)
        lim = self.hand.joint_limits
        q0 = self.hand.clip(q)
        d.qpos[self.qadr] = q0
        target = np.clip(q0 + SQUEEZE_RAD * FLEX_MASK, lim[:, 0], lim[:, 1])
        d.ctrl[:] = target
        m.opt.gravity[:] = 0.0
        mujoco.mj_forward(m, d)
        p0 = d.xipos[oid].copy()
        R0 = d.xmat[oid].reshape(3, 3).copy()
        # settle: the fingers close onto the welded object, no gravity
        mujoco.mj_step(m, d, nstep=round(SETTLE_S / m.opt.timestep))
        if not (np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))) or d.time < SETTLE_S - 1e-9:
            return {
                **base,
                "error": "the simulation diverged while the fingers settled",
                "held": False,
                "held_directions": 0,
                "seconds": time.perf_counter() - t0,
            }
        settle_drift = float(np.linalg.norm(d.xipos[oid] - p0))
        d.eq_active[:] = 0
        spec_state = mujoco.mjtState.mjSTATE_FULLPHYSICS
        state0 = np.zeros(mujoco.mj_stateSize(m, spec_state))
        mujoco.mj_getState(m, d, state0, spec_state)
        nstep = round(duration_s / m.opt.timestep)
        ctrl = np.broadcast_to(target, (len(DIRECTIONS), 1, m.nu)).copy()
        states, _ = rollout.rollout(self.models, self.datas, np.tile(state0, (len(DIRECTIONS), 1)), ctrl, nstep=nstep)
        # state layout (mjSTATE_FULLPHYSICS): time, qpos, qvel, act, ...
        qa, va = 1 + self.ja, 1 + m.nq + self.va
        com_local = m.body_ipos[oid].copy()
        directions: dict[str, Any] = {}
        errors = []
        for k, (name, _) in enumerate(DIRECTIONS):
            traj = states[k]
            vel = traj[:, va : va + 6]
            finite = bool(np.all(np.isfinite(traj[:, 1 : 1 + m.nq + m.nv])))
            reset = bool(np.any(np.diff(traj[:, 0]) <= 0))  # MuJoCo resets the data on a bad acceleration
            fast = finite and (
                np.abs(vel[:, :3]).max() > MAX_SPEED_M_S or np.abs(vel[:, 3:]).max() > MAX_ANGULAR_SPEED_RAD_S
            )
            if not finite or reset or fast:
                why = (
                    "non-finite state"
                    if not finite
                    else "MuJoCo reset a diverging step"
                    if reset
                    else "exploding velocity"
                )
                errors.append(f"{name}: {why}")
                directions[name] = {"displacement_m": None, "rotation_deg": None, "held": False, "error": why}
                continue
            R1 = quat_to_mat(traj[-1, qa + 3 : qa + 7])
            p1 = traj[-1, qa : qa + 3] + R1 @ com_local
            disp = float(np.linalg.norm(p1 - p0))
            rot = _rotation_deg(R0, R1)
            held = disp < HELD_DISPLACEMENT_M and rot < HELD_ROTATION_DEG
            directions[name] = {"displacement_m": disp, "rotation_deg": rot, "held": bool(held)}
        out = {
            **base,
            "held": bool(directions["-z"]["held"]),
            "held_directions": int(sum(v["held"] for v in directions.values())),
            "directions": directions,
            "settle_drift_m": settle_drift,
            "seconds": time.perf_counter() - t0,
        }
        if errors:
            out["error"] = "the simulation diverged (" + "; ".join(errors) + ")"
            out["held"] = False
        return out


def simulate_grasp(
    obj: SimObject,
    hand: HandModel,
    q: FloatArray,
    T_object_hand: FloatArray,
    *,
    mu: float = DEFAULT_MU,
    duration_s: float = DURATION_S,
    tendons: TendonModel | None = None,
) -> dict[str, Any]:
    """Run the protocol on one grasp.

    Args:
        obj: the prepared object.
        hand: the hand model.
        q: (21,) synthesised joint angles [rad].
        T_object_hand: (4, 4) hand pose in the object frame [m].
        mu: friction coefficient.
        duration_s: time under gravity per direction [s].
        tendons: tendon model of the actuators (default: the anatomical variant).

    Returns:
        The ``simulation`` object of ``grasps.json``: ``held`` (under world -z gravity),
        ``held_directions`` (of 6), ``directions`` ({"+x": {"displacement_m", "rotation_deg",
        "held"}, ...}), ``settle_drift_m`` (the object's drift while welded), ``mu``,
        ``mass_kg``, ``duration_s``, ``seconds`` (wall time); with ``error`` and
        ``held: false`` when the simulation diverged.
    """
    return Simulator(obj, hand, mu=mu, tendons=tendons).run(q, T_object_hand, duration_s)


Progress = Callable[[str, float], None]


def simulate_grasps(
    obj: SimObject,
    hand: HandModel,
    grasps: Sequence[tuple[FloatArray, FloatArray]],
    *,
    mu: float = DEFAULT_MU,
    duration_s: float = DURATION_S,
    tendons: TendonModel | None = None,
    progress: Progress | None = None,
) -> list[dict[str, Any]]:
    """:func:`simulate_grasp` for each (q, T_object_hand); a failing grasp gets an ``error``."""
    out: list[dict[str, Any]] = []
    sim: Simulator | None = None
    for i, (q, T) in enumerate(grasps):
        if progress:
            progress(f"simulate grasp {i + 1}/{len(grasps)}", i / max(len(grasps), 1))
        try:
            sim = sim or Simulator(obj, hand, mu=mu, tendons=tendons)
            out.append(sim.run(q, T, duration_s))
        except SimulationError as e:
            out.append(
                {
                    "error": str(e),
                    "held": False,
                    "held_directions": 0,
                    "mu": float(mu),
                    "mass_kg": obj.mass_kg,
                    "duration_s": float(duration_s),
                }
            )
    return out
