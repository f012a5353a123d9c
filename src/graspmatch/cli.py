"""The ``graspmatch`` command line (typer).

Each command lives in its own module under :mod:`graspmatch.commands` and exposes
``register(app)``.  Every :class:`~graspmatch.errors.GraspmatchError` is printed as one clear line
on stderr with exit code 2; no traceback reaches the user.
"""

from __future__ import annotations

import importlib
import sys

import typer

app = typer.Typer(
    name="graspmatch",
    help="Synthesise natural whole-hand human grasps for 3-D objects (Li, Fu & Pollard 2007).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    # click's plain help: typer's rich help imports rich's Markdown and table machinery, about
    # half of a --help run (graspmatch's own output still uses rich)
    rich_markup_mode=None,
)


@app.callback()
def _root() -> None:
    """Synthesise natural whole-hand human grasps for 3-D objects (Li, Fu & Pollard 2007)."""


#: Command modules, in help order.
COMMAND_MODULES = (
    "synthesize",
    "batch",
    "quality",
    "match",
    "db",
    "render",
    "simulate",
    "experiments",
    "view",
    "export_openxr",
)


def _register_all() -> None:
    for name in COMMAND_MODULES:
        modname = f"graspmatch.commands.{name}"
        try:
            mod = importlib.import_module(modname)
        except ModuleNotFoundError as e:  # a command not built yet; any other import error raises
            if e.name == modname:
                continue
            raise
        mod.register(app)


_register_all()


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    typer.secho(f"warning: {message}", fg=typer.colors.YELLOW, err=True)


def main() -> None:
    """Console-script entry point."""
    import warnings

    from graspmatch._checks import run_app

    warnings.showwarning = _show_warning
    sys.exit(run_app(app))  # exit codes: graspmatch._checks.EXIT_CODES
