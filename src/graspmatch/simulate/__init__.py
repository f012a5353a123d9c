"""Physical validation of grasps in MuJoCo: does the object stay in the hand under gravity?

The scene (:mod:`graspmatch.simulate.scene`): our hand as an MJCF model (its segments' closed
meshes, 21 hinge joints with our limits, one position actuator per joint whose force limit is the
tendon model's joint torque capacity), the wrist fixed at ``T_object_hand``, and the object as a
free body (convex pieces from CoACD, cached by the mesh's content hash; mass from the run,
inertia from the mesh; friction mu, default 0.5, the paper's).

The protocol (fixed; :func:`graspmatch.simulate.run.protocol` writes its constants into every
result)
----------------------------------------------------------------------------------------------
1. **Start** from the synthesised joint angles (clipped to the joint limits), the object where
   the grasp puts it, world axes with the object's up axis along +z.
2. **Squeeze**: every flexion joint (``*_flex``, thumb included) is driven toward its angle plus
   **10 deg** (clipped to its limit); ab/adduction joints hold their angle.  A joint stopped by
   the object at its synthesised angle thus presses with 10/45 of its torque capacity.
3. **Settle** for **0.3 s** without gravity while a weld holds the object in place, so the
   fingers close onto it and penetrations push the fingers out, not the object away.
4. Release the weld, and from that same settled state apply **gravity (9.81 m/s^2) along each
   of the 6 world directions +x, -x, +y, -y, +z, -z** in turn for **1 s** of simulated time
   (``--duration``), the squeeze targets held.
5. **Held** in a direction when, at the end, the object's centre of mass is less than
   **2 cm** from where it started and the object has turned less than **20 deg**.

Reported per direction: ``displacement_m`` and ``rotation_deg``; per grasp: ``held`` (the
task's gravity direction, world -z), ``held_directions`` (how many of 6) and ``settle_drift_m``.
A simulation that diverges (non-finite state, MuJoCo resetting a bad step, the object faster
than 50 m/s or 2000 rad/s) gives ``"error"`` and ``held: false``, never a silent pass.

Entry points: :func:`simulate_result` (adds ``simulation`` to each ranked grasp of a
:class:`~graspmatch.pipeline.SynthesisResult`, re-ranks for ``rank="sim"``),
:func:`~graspmatch.simulate.run.simulate_grasp` (one grasp),
:func:`~graspmatch.simulate.run.prepare_object` (mass properties and convex pieces).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from graspmatch.simulate.run import (
    DEFAULT_MU,
    DIRECTIONS,
    DURATION_S,
    HELD_DISPLACEMENT_M,
    HELD_ROTATION_DEG,
    SQUEEZE_RAD,
    SimObject,
    prepare_object,
    protocol,
    simulate_grasp,
    simulate_grasps,
)

RANKS = ("q", "sim")


def grasp_field(g: Any, name: str) -> Any:
    """A field of a grasp, whether the grasp is a ``grasps.json`` dict or a pydantic model."""
    return g.get(name) if isinstance(g, dict) else getattr(g, name, None)


def set_grasp_field(g: Any, name: str, value: Any) -> None:
    """Set a field of a grasp dict or model (``simulation``, ``rank``)."""
    if isinstance(g, dict):
        g[name] = value
    else:
        setattr(g, name, value)


def grasp_Q(g: Any) -> float:
    """The grasp's task quality Q (0 when absent)."""
    q = grasp_field(g, "quality")
    v = q.get("Q") if isinstance(q, dict) else getattr(q, "Q", None)
    return float(v or 0.0)


def sim_sort_key(g: Any) -> tuple[float, float, float]:
    """Order of ``rank="sim"``: held directions, then held (world -z), then Q; errors last."""
    s = grasp_field(g, "simulation") or {}
    if s.get("error"):
        return (1.0, 0.0, -grasp_Q(g))
    return (-float(s.get("held_directions", 0)), -float(bool(s.get("held"))), -grasp_Q(g))


def rank_one_note(grasps: Any) -> str | None:
    """A note for the user when the first of ``grasps`` (in ranked order, each with its
    ``simulation``) drops the object under gravity while another holds it: which one holds in
    the most directions among those held under gravity (:func:`sim_sort_key`), and how to rank by
    the simulation.  None when the first holds, was not simulated, or no other grasp holds."""
    grasps = list(grasps)
    if not grasps:
        return None
    first = grasp_field(grasps[0], "simulation")
    if not first or first.get("held"):
        return None
    holding = [g for g in grasps[1:] if (grasp_field(g, "simulation") or {}).get("held")]
    best = min(holding, key=sim_sort_key, default=None)
    if best is None:
        return None
    s = grasp_field(best, "simulation")

    def name(g: Any, k: int) -> str:
        r = grasp_field(g, "rank")
        return f"rank {r if r is not None else k} ({grasp_field(g, 'pose')})"

    held = int(first.get("held_directions", 0))
    why = (
        "its simulation diverged"
        if first.get("error")
        else "it holds in none of the 6 directions"
        if held == 0
        else f"it holds in {held} of the 6 directions, but not under gravity"
    )
    return (
        f"{name(grasps[0], 1)} drops the object in simulation ({why}); {name(best, grasps.index(best) + 1)} holds "
        f"it in {s.get('held_directions', 0)} of 6: `graspmatch synthesize --rank sim` ranks the grasps by the "
        "simulation"
    )


def simulate_result(
    result: Any,
    *,
    mass_kg: float | None = None,
    mu: float | None = None,
    duration_s: float = DURATION_S,
    rank: str = "q",
    progress: Callable[[str, float], None] | None = None,
) -> Any:
    """Simulate every ranked grasp of a synthesis result (in place) and return it.

    Adds ``simulation`` (see :func:`~graspmatch.simulate.run.simulate_grasp`) to each entry of
    ``result.grasps``, and ``parameters["simulation"]`` (the protocol, mu, mass, rank).  With
    ``rank="sim"`` the grasps are re-ordered by :func:`sim_sort_key` and ``rank`` renumbered;
    ``rank="q"`` keeps the synthesis's order (by Q in paper mode; fast mode's ranking,
    :mod:`graspmatch.ranking`).

    Args:
        result: a :class:`~graspmatch.pipeline.SynthesisResult`.
        mass_kg: object mass (default: the result's ``object.mass_kg``).
        mu: friction coefficient (default: the run's ``parameters.mu``, else 0.5).
        duration_s: time under gravity per direction [s].
        rank: ``"q"`` or ``"sim"``.
        progress: callback(stage, fraction).
    """
    import numpy as np

    from graspmatch.errors import OptionError, SimulationError
    from graspmatch.hand.tendons import load_tendon_model
    from graspmatch.objects import rotation_world_object

    if rank not in RANKS:
        raise OptionError(f"--rank must be 'q' or 'sim', not {rank!r}")
    mass = float(mass_kg if mass_kg is not None else result.object["mass_kg"])
    mu_v = float(mu if mu is not None else result.parameters.get("mu", DEFAULT_MU))
    tendons = load_tendon_model(result.parameters.get("tendons", "anatomical"))
    name = str(result.object.get("name") or "object")
    R = rotation_world_object(result.object.get("up") or "+z")
    try:
        obj = prepare_object(result.mesh, mass, R, name=name)
    except SimulationError as e:
        sims = [{"error": str(e), "held": False, "held_directions": 0} for _ in result.grasps]
    else:
        hand = result.hand
        pairs = [
            (hand.angles_from_dict(grasp_field(g, "joint_angles")), np.asarray(grasp_field(g, "T_object_hand")))
            for g in result.grasps
        ]
        sims = simulate_grasps(obj, hand, pairs, mu=mu_v, duration_s=duration_s, tendons=tendons, progress=progress)
    for g, s in zip(result.grasps, sims, strict=True):
        set_grasp_field(g, "simulation", s)
    if rank == "sim":
        result.grasps.sort(key=sim_sort_key)
        for r, g in enumerate(result.grasps, 1):
            set_grasp_field(g, "rank", r)
    result.parameters["simulation"] = {
        **protocol(),
        "mu": mu_v,
        "mass_kg": mass,
        "duration_s": duration_s,
        "rank": rank,
    }
    return result


__all__ = [
    "DEFAULT_MU",
    "DIRECTIONS",
    "DURATION_S",
    "HELD_DISPLACEMENT_M",
    "HELD_ROTATION_DEG",
    "RANKS",
    "SQUEEZE_RAD",
    "SimObject",
    "grasp_Q",
    "grasp_field",
    "prepare_object",
    "protocol",
    "rank_one_note",
    "set_grasp_field",
    "sim_sort_key",
    "simulate_grasp",
    "simulate_grasps",
    "simulate_result",
]
