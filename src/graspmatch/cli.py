"""The ``graspmatch`` command line (typer).

Each command lives in its own module under :mod:`graspmatch.commands` and exposes
``register(app)``.  Every :class:`~graspmatch.errors.GraspmatchError` is printed as one clear line
on stderr with exit code 2; no traceback reaches the user.
"""

from __future__ import annotations

import gc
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
    """Run the command line on ``sys.argv`` and exit with its code."""
    import warnings

    from graspmatch._checks import run_app

    warnings.showwarning = _show_warning
    sys.exit(run_app(app))  # exit codes: graspmatch._checks.EXIT_CODES


def entry() -> None:
    """The ``graspmatch`` console script and ``python -m graspmatch``: :func:`main` in a process of
    its own, with :func:`_process_settings` (which in-process callers of :func:`main`, such as the
    tests, do not get)."""
    _process_settings()
    try:
        main()
    finally:
        # the interpreter's last collection walks every object the run made (about 100k after
        # a synthesis) to free what the process's exit frees anyway: 0.15-0.2 s of each run
        gc.freeze()


def _process_settings() -> None:
    """Settings of a ``graspmatch`` process, made before NumPy is imported (issue 11).

    * One OpenBLAS thread unless ``OPENBLAS_NUM_THREADS`` says otherwise: graspmatch's matrices
      are small (3x3 to a few hundred rows) and its parallel work runs in forked processes
      (``--jobs``); OpenBLAS's second thread only spins after each product, on the core a
      worker needs (the mustard bottle's synthesize used 0.4 s less CPU with this alone, 0.7-1.2 s
      with both settings here and the exit's).
    * The garbage collector's first generation collected every 10,000 allocations instead of
      700: the imports alone (about 100k long-lived objects) triggered 230 collections.
    """
    import os

    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    gc.set_threshold(10_000, 10, 10)
