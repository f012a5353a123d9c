"""Shared test helpers (imported by the test modules; pytest puts this folder on sys.path)."""

from __future__ import annotations

from pathlib import Path
from types import ModuleType

import typer
from typer.testing import CliRunner, Result

from graspmatch.errors import GraspmatchError

#: The real data beside the project (absent on a user's fresh clone: tests using it skip).
DATA = Path(__file__).resolve().parents[2] / "shared" / "data"


def invoke(commands: list[ModuleType], *args: object) -> tuple[int, Result]:
    """Run CLI command modules the way ``graspmatch.cli.main`` does: (exit code, result), a
    GraspmatchError counting as exit code 2 (main prints it as one line)."""
    app = typer.Typer()

    @app.callback()
    def _root() -> None:  # keep each command a subcommand even when it is the only one
        pass

    for mod in commands:
        mod.register(app)
    res = CliRunner().invoke(app, [str(a) for a in args])
    if res.exception is not None and not isinstance(res.exception, SystemExit):
        if isinstance(res.exception, GraspmatchError):
            return 2, res
        raise res.exception
    return res.exit_code, res


def synthesis_folder(out: Path) -> Path:
    """A real ``synthesize --out`` folder of the default object (the spray bottle, 3 candidate
    poses, seed 0), which has several ranked grasps: fewer than two is a regression, not a
    reason to try another object."""
    from graspmatch.pipeline import synthesize, write_outputs

    res = synthesize(None, poses=3, seed=0)
    assert len(res.grasps) >= 2, f"the spray bottle gave {len(res.grasps)} ranked grasp(s), expected >= 2"
    write_outputs(res, out)
    return out


def curl(mcp: float, pip: float, dip: float):
    """Joint angles [rad] with the index, middle and ring curled (mcp, pip, dip flexion), the little
    finger straight and the thumb swung out of the way (the refinement tests' cylinder grasp)."""
    import numpy as np

    from graspmatch.hand.model import JOINT_INDEX

    q = np.zeros(21)
    for f in ("index", "middle", "ring"):
        q[JOINT_INDEX[f"{f}_mcp_flex"]] = mcp
        q[JOINT_INDEX[f"{f}_pip_flex"]] = pip
        q[JOINT_INDEX[f"{f}_dip_flex"]] = dip
    q[JOINT_INDEX["thumb_cmc_abd"]] = -0.8
    return q


def queue_three_renders(out: str | Path):  # type: ignore[no-untyped-def]
    """A :class:`graspmatch.experiments.figures.FigureQueue` holding three renders of a hand
    beside a cylinder (``out/r0.png`` .. ``r2.png``, the hand moved 1 cm between them) and their
    montage (``out/montage.png``), not drawn yet.  Importable without making an OpenGL context
    (the forked-drawing test runs it in a process that must have none)."""
    import types

    import numpy as np
    import trimesh

    from graspmatch.experiments.figures import FigureQueue
    from graspmatch.hand.model import HandModel

    hand = HandModel()
    T = np.eye(4)
    T[:3, 3] = [-0.05, 0.06, 0.0]
    result = types.SimpleNamespace(hand=hand, mesh=trimesh.creation.cylinder(radius=0.035, height=0.12, sections=48))
    fq = FigureQueue()
    paths = []
    for i, dy in enumerate((0.0, 0.01, 0.02)):
        Ti = T.copy()
        Ti[1, 3] += dy
        g = {
            "joint_angles": hand.angles_to_dict(hand.zero_pose()),
            "T_object_hand": Ti.tolist(),
            "contacts": [{"position": [0.035, 0.0, 0.01 * i], "achieved": True}],
        }
        paths.append(fq.grasp(result, g, Path(out) / f"r{i}.png", f"render {i}", (160, 120)))
    fq.montage(paths, Path(out) / "montage.png", 2, "three renders")
    return fq
