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
