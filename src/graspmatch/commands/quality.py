"""``graspmatch quality GRASP.json [--task gravity|FILE] [--mass KG] [--mu MU] [--json]``.

Prints the paper's task quality Q (Eq. 15), every alpha_i (the largest wrench the hand can apply
along each task wrench) and the Ferrari-Canny epsilon.  ``--example`` evaluates the built-in
example grasp (a cylinder power grasp) instead of a file.  GRASP.json may also be a
``grasps.json`` (``--index`` picks the entry, default 0 = the best).

Mass (for ``--task gravity``): ``--mass`` overrides the file; else ``object.mass_kg``; else the
object's volume x 500 kg/m^3 (from ``object.volume_m3`` or the mesh at ``object.path``); else an
error.  A bad file exits with code 2 and one line naming the file and the problem.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Annotated, Any

import typer

from graspmatch.errors import OptionError
from graspmatch.hand.tendons import VARIANTS, load_tendon_model
from graspmatch.params import Params

_MU = Params().mu


def _finite(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def quality(
    grasp: Annotated[
        Path | None,
        typer.Argument(help="Grasp file (JSON, format graspmatch.grasp) or a grasps.json.", show_default=False),
    ] = None,
    task: Annotated[str, typer.Option("--task", help="'gravity' (paper Fig. 10) or a task JSON file.")] = "gravity",
    mass: Annotated[
        float | None, typer.Option("--mass", help="Object mass in kg (overrides the file).", show_default=False)
    ] = None,
    mu: Annotated[float, typer.Option("--mu", help="Friction coefficient.")] = _MU,
    as_json: Annotated[bool, typer.Option("--json", help="Print the result as JSON.")] = False,
    example: Annotated[bool, typer.Option("--example", help="Evaluate the built-in example grasp.")] = False,
    index: Annotated[
        int | None,
        typer.Option("--index", min=0, help="Entry of a grasps.json (default 0, the best).", show_default=False),
    ] = None,
    tendons: Annotated[
        str, typer.Option("--tendons", help=f"Tendon data variant: {', '.join(VARIANTS)}.")
    ] = "paper",
) -> None:
    """Task quality Q, every alpha_i and Ferrari-Canny epsilon of a grasp."""
    from graspmatch._checks import cannot_hold, check_mass, print_warnings, quality_warnings
    from graspmatch.grasp_file import example_grasp, load_grasp_file
    from graspmatch.quality import evaluate_grasp

    if example and grasp is not None:
        raise OptionError("give either GRASP.json or --example, not both")
    if not example and grasp is None:
        raise OptionError("give a grasp file (GRASP.json) or --example")
    if not (mu >= 0 and math.isfinite(mu)):
        raise OptionError(f"--mu must be a friction coefficient >= 0, got {mu}")
    if tendons not in VARIANTS:
        raise OptionError(f"--tendons must be one of {', '.join(VARIANTS)}, not {tendons!r}")
    check_mass(mass)
    g = example_grasp() if example else load_grasp_file(grasp, index)  # type: ignore[arg-type]
    ev = evaluate_grasp(g, task, mass_kg=mass, mu=mu, tendons=load_tendon_model(tendons))  # type: ignore[arg-type]
    qr, eps, props = ev.quality, ev.epsilon, ev.object
    warns = quality_warnings(qr.task.wrenches, mu, qr.Q)
    print_warnings(warns)
    name = "built-in example (cylinder power grasp)" if example else str(grasp)

    if as_json:
        out: dict[str, Any] = {
            "grasp": name,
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
            "mu": mu,
            "tendons": tendons,
            "contacts": len(g.contacts),
            "holds": not cannot_hold(qr.Q),
            "warnings": warns,
        }
        typer.echo(json.dumps(out, indent=2))
        return

    from rich.console import Console
    from rich.table import Table

    console = Console()
    mass_txt = f"{props.mass_kg:.3f} kg ({props.mass_source})" if props.mass_kg is not None else "n/a"
    console.print(
        f"[bold]{name}[/bold]: {len(g.contacts)} contacts, task {qr.task.name!r} "
        f"({len(qr.alphas)} wrenches, {qr.task.frame} frame), mass {mass_txt}, mu {mu:g}, "
        f"tendons {tendons}"
    )
    has_torque = bool(abs(qr.task.wrenches[:, 3:]).max() > 0)
    table = Table(title="alpha_i: largest wrench the hand can apply along task wrench t_i")
    cols = ["i", "force t_i [N]"] + (["torque t_i [N m]"] if has_torque else [])
    for col in (*cols, "||t_i||", "alpha_i", "ratio", "LP"):
        table.add_column(col, justify="right", no_wrap=True)
    for i, (t, a, r, s) in enumerate(zip(qr.task.wrenches, qr.alphas, qr.ratios, qr.statuses, strict=True)):
        vec = [", ".join(f"{v:.2f}" for v in t[:3])] + ([", ".join(f"{v:.3f}" for v in t[3:])] if has_torque else [])
        mark = "*" if i == qr.limiting else " "
        table.add_row(str(i), *vec, f"{math.hypot(*t):.3f}", f"{a:.2f}", f"{r:.3f}{mark}", s)
    console.print(table)
    holds = "" if not cannot_hold(qr.Q) else " [bold red]cannot hold[/bold red] (Q < 1)"
    console.print(
        f"[bold]Q = {qr.Q:.4g}[/bold]{holds}  (min_i of ratio = alpha_i/||t_i||; * marks the limiting wrench)"
    )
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
