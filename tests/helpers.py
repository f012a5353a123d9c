"""Shared test helpers (imported by the test modules; pytest puts this folder on sys.path)."""

from __future__ import annotations

from pathlib import Path
from types import ModuleType

import pytest
import typer
from typer.testing import CliRunner, Result

from graspmatch.errors import GraspmatchError, NoGraspError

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


#: Objects tried in turn until one gives two ranked grasps (the default first).
RESULT_OBJECTS = (None, "builtin:mug", "builtin:mouthwash_bottle", "builtin:water_bottle")


def synthesis_folder(out: Path) -> Path:
    """A real ``synthesize --out`` folder (3 candidate poses) with at least two ranked grasps."""
    from graspmatch.pipeline import synthesize, write_outputs

    counts = []
    for obj in RESULT_OBJECTS:
        try:
            res = synthesize(obj, poses=3, seed=0)
        except NoGraspError:
            counts.append(f"{obj or 'default'}: 0")
            continue
        counts.append(f"{obj or 'default'}: {len(res.grasps)}")
        if len(res.grasps) >= 2:
            break
    else:
        pytest.fail(f"no test object gave two ranked grasps ({', '.join(counts)})")
    print(f"\nsynthesized {res.object['name']}: {len(res.grasps)} ranked grasps ({', '.join(counts)})")
    write_outputs(res, out)
    return out
