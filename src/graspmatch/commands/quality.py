"""``graspmatch quality GRASPS.json [--index N] [--json] [--task ...] [--mass KG] [--mu MU] [--tendons V]``.

Evaluates every grasp of a ``grasps.json`` (or the one grasp of a grasp file) with the one quality
path, :func:`graspmatch.quality.evaluate`: the paper's task quality Q (Eq. 15), every alpha_i (the
largest wrench the hand can apply along each task wrench) and the Ferrari-Canny epsilon.  By
default each grasp is evaluated with what it carries (its object's units, up axis and mass, its
task, mu and tendon table), so the Q and epsilon ``synthesize`` reported come back.  ``--task``,
``--mass``, ``--mu`` and ``--tendons`` override them.  ``--index N`` evaluates one grasp (0 = the
best) with its alpha_i table; ``--json`` prints a list in rank order.  ``--example`` evaluates the
built-in example grasp (a cylinder power grasp) instead of a file.

Mass (for ``--task gravity``): ``--mass``; else ``object.mass_kg``; else the object's volume x
500 kg/m^3 (from ``object.volume_m3`` or the mesh at ``object.path``); else an error.  A bad file
exits with code 2 and one line naming the file and the problem.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from graspmatch.errors import OptionError

if TYPE_CHECKING:
    from graspmatch.grasp import Grasp
    from graspmatch.quality import GraspEvaluation

#: --tendons choices (graspmatch.hand.tendons.VARIANTS; not imported here: start-up stays light).
_TENDONS = ("paper", "anatomical")


def _finite(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def _json(g: Grasp, ev: GraspEvaluation, index: int) -> dict[str, Any]:
    qr, eps, props = ev.quality, ev.epsilon, ev.object
    assert eps is not None
    return {
        "index": index,
        "rank": g.rank,
        "pose": g.pose,
        "Q": _finite(qr.Q),
        "reason": qr.reason,
        "task": {"name": qr.task.name, "frame": qr.task.frame, "wrenches": qr.task.wrenches.tolist()},
        "alphas": [_finite(a) for a in qr.alphas],
        "ratios": [_finite(a) for a in qr.ratios],
        "statuses": list(qr.statuses),
        "limiting": qr.limiting,
        "epsilon": eps.epsilon,
        "epsilon_reason": eps.reason,
        "torque_scale_m": eps.torque_scale_m,
        "torque_scale_source": props.torque_scale_source,
        "mass_kg": props.mass_kg,
        "mass_source": props.mass_source,
        "center_of_mass": props.center_of_mass.tolist(),
        "mu": ev.mu,
        "tendons": ev.tendons,
        "up": g.object.up,
        "units": g.object.units,
        "contacts": len(g.contact_ids),
        "Q_recorded": None if g.quality is None else g.quality.Q,
        "epsilon_recorded": None if g.quality is None else g.quality.epsilon,
    }


def quality(
    grasp: Annotated[
        Path | None,
        typer.Argument(
            help="grasps.json from synthesize, or a grasp file (format graspmatch.grasp).", show_default=False
        ),
    ] = None,
    task: Annotated[
        str | None, typer.Option("--task", help="'gravity' (paper Fig. 10) or a task JSON file; default: the grasp's.")
    ] = None,
    mass: Annotated[
        float | None, typer.Option("--mass", help="Object mass in kg (overrides the file).", show_default=False)
    ] = None,
    mu: Annotated[
        float | None, typer.Option("--mu", help="Friction coefficient; default: the grasp's.", show_default=False)
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print a JSON list, in rank order.")] = False,
    example: Annotated[bool, typer.Option("--example", help="Evaluate the built-in example grasp.")] = False,
    index: Annotated[
        int | None, typer.Option("--index", help="Evaluate only this entry (0 = the best).", show_default=False)
    ] = None,
    tendons: Annotated[
        str | None,
        typer.Option(
            "--tendons", help=f"Tendon table: {', '.join(_TENDONS)}; default: the grasp's.", show_default=False
        ),
    ] = None,
) -> None:
    """Task quality Q, every alpha_i and Ferrari-Canny epsilon of each grasp of a file."""
    from graspmatch.grasp import load_grasps
    from graspmatch.quality import evaluate

    if example and grasp is not None:
        raise OptionError("give either GRASPS.json or --example, not both")
    if not example and grasp is None:
        raise OptionError("give a grasps file (GRASPS.json) or --example")
    if mu is not None and not (mu >= 0 and math.isfinite(mu)):
        raise OptionError(f"--mu must be a friction coefficient >= 0, got {mu}")
    if tendons is not None and tendons not in _TENDONS:
        raise OptionError(f"--tendons must be one of {', '.join(_TENDONS)}, not {tendons!r}")
    if example:
        from graspmatch.example import example_grasp

        grasps = [example_grasp()]
        name = "built-in example (cylinder power grasp)"
    else:
        assert grasp is not None
        grasps = load_grasps(grasp)
        name = str(grasp)
    chosen = list(enumerate(grasps))
    if index is not None:
        if not (-len(grasps) <= index < len(grasps)):
            raise OptionError(f"--index {index} out of range: {name} holds {len(grasps)} grasp(s)")
        chosen = [chosen[index]]
    objects: dict[tuple[str, str, str], Any] = {}
    results = []
    for i, g in chosen:
        obj = None
        path, ref = g.object_path(), g.object
        lacks = ref.center_of_mass is None or ref.torque_scale_m is None
        lacks |= mass is None and ref.mass_kg is None and ref.volume_m3 is None
        if lacks and path is not None and path.is_file():
            key = (str(path), ref.units, ref.up)  # each object is loaded once, by the object loader
            if key not in objects:
                from graspmatch.objects import load_object

                objects[key] = load_object(path, units=ref.units, up=ref.up)
            obj = objects[key]
        ev = evaluate(g, obj, task=task, mass_kg=mass, mu=mu, tendons=tendons)
        results.append((i, g, ev))

    if as_json:
        typer.echo(json.dumps([_json(g, ev, i) for i, g, ev in results], indent=2))
        return
    from rich.console import Console
    from rich.table import Table

    console = Console()
    if len(results) > 1:
        settings = sorted({(ev.quality.task.name, ev.mu, ev.tendons, g.object.up) for _, g, ev in results})
        table = Table(title=f"{name}: {len(results)} grasps")
        for col in ("#", "rank", "pose", "Q", "epsilon", "contacts", "limiting"):
            table.add_column(col, justify="left" if col == "pose" else "right", no_wrap=True)
        for i, g, ev in results:
            qr, eps = ev.quality, ev.epsilon
            assert eps is not None
            rank = "-" if g.rank is None else str(g.rank)
            table.add_row(str(i), rank, g.pose or "-", f"{qr.Q:.6g}", f"{eps.epsilon:.4g}",
                          str(len(g.contact_ids)), str(qr.limiting))  # fmt: skip
        console.print(table)
        for task_name, mu_, variant, up in settings:
            console.print(f"task {task_name!r}, mu {mu_:g}, tendons {variant}, object up {up}")
        console.print("--index N shows one grasp's alpha_i; --json prints every value.")
        return
    _print_one(console, name, *results[0])


def _print_one(console: Any, name: str, i: int, g: Grasp, ev: GraspEvaluation) -> None:
    from rich.table import Table

    qr, eps, props = ev.quality, ev.epsilon, ev.object
    assert eps is not None
    mass_txt = f"{props.mass_kg:.3f} kg ({props.mass_source})" if props.mass_kg is not None else "n/a"
    which = f" grasp {i}" + (f" (rank {g.rank}, {g.pose})" if g.rank is not None else "")
    console.print(
        f"[bold]{name}[/bold]{which}: {len(g.contact_ids)} contacts, task {qr.task.name!r} "
        f"({len(qr.alphas)} wrenches, {qr.task.frame} frame), mass {mass_txt}, mu {ev.mu:g}, "
        f"tendons {ev.tendons}, up {g.object.up}"
    )
    has_torque = bool(abs(qr.task.wrenches[:, 3:]).max() > 0)
    table = Table(title="alpha_i: largest wrench the hand can apply along task wrench t_i")
    cols = ["i", "force t_i [N]"] + (["torque t_i [N m]"] if has_torque else [])
    for col in (*cols, "||t_i||", "alpha_i", "ratio", "LP"):
        table.add_column(col, justify="right", no_wrap=True)
    for k, (t, a, r, s) in enumerate(zip(qr.task.wrenches, qr.alphas, qr.ratios, qr.statuses, strict=True)):
        vec = [", ".join(f"{v:.2f}" for v in t[:3])] + ([", ".join(f"{v:.3f}" for v in t[3:])] if has_torque else [])
        mark = "*" if k == qr.limiting else " "
        table.add_row(str(k), *vec, f"{math.hypot(*t):.3f}", f"{a:.2f}", f"{r:.3f}{mark}", s)
    console.print(table)
    console.print(f"[bold]Q = {qr.Q:.4g}[/bold]  (min_i of ratio = alpha_i/||t_i||; * marks the limiting wrench)")
    if qr.reason:
        console.print(f"  reason: {qr.reason}")
    console.print(
        f"[bold]epsilon = {eps.epsilon:.4g}[/bold]  (Ferrari-Canny L1, {eps.n_edges}-edge cones, "
        f"unit normal forces, torque scale rho = {eps.torque_scale_m:.4g} m from {props.torque_scale_source})"
    )
    if eps.reason:
        console.print(f"  epsilon = 0: {eps.reason}")


def register(app: typer.Typer) -> None:
    """Add the ``quality`` command to ``app``."""
    app.command("quality")(quality)


__all__ = ["quality", "register"]
