"""Checks at the boundaries of the command line: exit codes, output folders, file versions and
values that are legal but meaningless (issue 15).

The contract for a user who scripts graspmatch: a command exits 0 with its result, or exits with
one of :data:`EXIT_CODES` and prints one line ``error: ...`` on stderr naming the input (file,
folder or option) and the problem.  Never a traceback.

This module is imported by ``graspmatch.cli`` at start-up, so it imports nothing heavy.
"""

from __future__ import annotations

import fnmatch
import math
import os
import shutil
import sys
import tempfile
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from graspmatch.errors import GraspmatchError, OptionError

# --------------------------------------------------------------------------------------------
# exit codes
# --------------------------------------------------------------------------------------------

EXIT_OK = 0
#: ``db validate`` found problems in a database (it lists them on stdout).
EXIT_PROBLEMS = 1
#: Bad input: a file, folder or option (one ``error:`` line naming it), a usage error, or no
#: grasp survived the pipeline.
EXIT_ERROR = 2
#: Interrupted (Ctrl-C); no half-written result is left behind.
EXIT_INTERRUPTED = 130

#: Every exit code a command may return, with its meaning (the README lists the same).
EXIT_CODES: dict[int, str] = {
    EXIT_OK: "success",
    EXIT_PROBLEMS: "db validate found problems (listed on stdout), or stdout was closed early (a pipe)",
    EXIT_ERROR: "bad input file, folder or option, a usage error, or no grasp survived",
    EXIT_INTERRUPTED: "interrupted",
}


def _error_line(message: str) -> None:
    import typer

    text = " ".join(str(message).split())  # one line, whatever the message held
    typer.secho(f"error: {text}", fg=typer.colors.RED, err=True)


class _Never(Exception):
    """Stands for an exception class this click does not have."""


def run_app(app: Callable[..., Any], args: Sequence[str] | None = None) -> int:
    """Run the typer ``app`` and return its exit code; every error is one ``error:`` line.

    Handles: :class:`GraspmatchError` (the message), click usage errors (``graspmatch CMD:
    Invalid value for '--seed': ...``), an OS error naming a file (e.g. the disk filled up while
    writing a result), Ctrl-C.
    """
    import typer

    # click's exceptions, wherever this typer takes click from (its own copy since typer 0.20)
    exceptions = sys.modules[typer.BadParameter.__module__]
    click_exception: type[Exception] = exceptions.ClickException
    no_args: type[Exception] = getattr(exceptions, "NoArgsIsHelpError", _Never)
    try:
        rv = app(args=None if args is None else list(args), standalone_mode=False)
    except GraspmatchError as e:
        _error_line(str(e))
        return EXIT_ERROR
    except no_args as e:  # `graspmatch` or `graspmatch db` alone: the help, as before
        msg = e.format_message()  # type: ignore[attr-defined]
        if msg:  # (typer's rich help printed itself while the error was made)
            typer.echo(msg, err=True)
        return EXIT_ERROR
    except click_exception as e:
        ctx = getattr(e, "ctx", None)
        where = f"{ctx.command_path}: " if ctx is not None else ""
        hint = f" (see '{ctx.command_path} --help')" if ctx is not None else ""
        _error_line(f"{where}{e.format_message()}{hint}")  # type: ignore[attr-defined]
        return EXIT_ERROR
    except (typer.Abort, KeyboardInterrupt):
        _error_line("interrupted")
        return EXIT_INTERRUPTED
    except OSError as e:
        if e.filename is None:
            raise
        _error_line(f"{e.filename}: {e.strerror or e}")
        return EXIT_ERROR
    if isinstance(rv, int) and not isinstance(rv, bool):
        if rv == EXIT_INTERRUPTED:
            _error_line("interrupted")
        return rv
    return EXIT_OK


# --------------------------------------------------------------------------------------------
# output folders
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ResultKind:
    """What a command writes into its ``--out`` folder.

    Attributes:
        what: the result's name in messages.
        markers: files every previous result of this kind holds.
        patterns: ``fnmatch`` patterns of every name such a result (and the tools that add to
            it, e.g. ``render``) may hold at the top of the folder.
    """

    what: str
    markers: tuple[str, ...]
    patterns: tuple[str, ...]

    def is_previous_result(self, folder: Path) -> bool:
        """True if ``folder`` holds a result of this kind and nothing else."""
        names = [p.name for p in folder.iterdir()]
        if not all(m in names for m in self.markers):
            return False
        return all(any(fnmatch.fnmatchcase(n, pat) for pat in self.patterns) for n in names)


#: ``synthesize --out``: grasps.json, the object mesh, one GLB per grasp (+ ``render``'s PNGs).
SYNTHESIS_RESULT = ResultKind(
    "a `graspmatch synthesize` result", ("grasps.json",), ("grasps.json", "object.ply", "grasp_*.glb", "grasp_*.png")
)
#: ``experiments --out``: reports, figures, CSV and JSON files, renders/.
EXPERIMENTS_RESULT = ResultKind(
    "a `graspmatch experiments` report",
    ("report.md", "results.json"),
    ("*.md", "*.html", "*.json", "*.csv", "*.png", "renders"),
)


#: Any folder (for commands that add files to a folder, e.g. ``render --out``).
ANY_RESULT = ResultKind("a folder", (), ("*",))


def _nearest_existing(path: Path) -> Path:
    p = path
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def check_out_dir(out: Path, kind: ResultKind, *, force: bool = False, option: str = "--out") -> str:
    """Check an output folder before any work starts; returns how it will be written.

    Returns ``"new"`` (the folder does not exist, or is empty), ``"replace"`` (it holds a previous
    result of this kind, which is replaced as a whole) or ``"merge"`` (it holds other files and
    ``force`` is set: the result's files are moved in, replacing files of the same name and
    keeping the others).

    Raises:
        OptionError: ``out`` is a file, lies under a file, cannot be written, or is a non-empty
            folder holding something other than a previous result (without ``force``).
    """
    out = Path(out).expanduser()
    label = f"{option} {out}"
    if out.exists() and not out.is_dir():
        raise OptionError(f"{label}: is an existing file, not a folder; give a folder for the results")
    base = _nearest_existing(out.absolute())
    if not base.is_dir():
        raise OptionError(f"{label}: {base} is a file, so the folder cannot be created under it")
    parent = out.absolute().parent if out.exists() else base
    if not os.access(parent, os.W_OK | os.X_OK):
        raise OptionError(f"{label}: no permission to write in {parent}")
    if not out.exists():
        return "new"
    try:
        entries = list(out.iterdir())
    except OSError as e:
        raise OptionError(f"{label}: cannot list the folder ({e.strerror or e})") from None
    if not entries:
        return "new"
    if kind.is_previous_result(out):
        return "replace"
    if force:
        return "merge"
    shown = ", ".join(sorted(p.name for p in entries)[:3]) + (", ..." if len(entries) > 3 else "")
    raise OptionError(
        f"{label}: the folder is not empty and is not {kind.what} (it holds {shown}); "
        "give an empty or new folder, or --force to write into it"
    )


def _move_into(src: Path, dst: Path) -> None:
    """Move every entry of ``src`` into ``dst`` (merging folders, replacing files)."""
    for item in src.iterdir():
        target = dst / item.name
        if item.is_dir() and target.is_dir():
            _move_into(item, target)
        else:
            if target.is_dir():
                shutil.rmtree(target)
            os.replace(item, target)


@contextmanager
def staged_output(out: str | Path, kind: ResultKind, *, force: bool = False, option: str = "--out") -> Iterator[Path]:
    """Check ``out`` now, give a temporary folder beside it to write into, and rename it to
    ``out`` only when the block succeeds.

    An error or Ctrl-C inside the block removes the temporary folder and leaves ``out`` as it
    was: an interrupted run never leaves a half-written result.  (A killed process may leave
    the hidden ``.NAME.*.partial`` folder beside ``out``, never a partial ``out``.)
    """
    out = Path(out).expanduser()
    how = check_out_dir(out, kind, force=force, option=option)
    parent = out.absolute().parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".partial", dir=parent))
    except OSError as e:
        raise OptionError(f"{option} {out}: cannot create the folder ({e.strerror or e})") from None
    try:
        yield tmp
        if how == "merge":
            _move_into(tmp, out)
            shutil.rmtree(tmp)
        else:
            old = None
            if out.exists():  # an empty folder or a previous result: swapped out, then removed
                old = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".old", dir=parent))
                os.replace(out, old / "result")
            os.replace(tmp, out)
            if old is not None:
                shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def check_writable_file(path: str | Path, option: str) -> Path:
    """Check, before the work, that a file can be written at ``path`` (not a folder, parent
    creatable and writable)."""
    p = Path(path).expanduser()
    if p.is_dir():
        raise OptionError(f"{option} {p}: is a folder; give a file name")
    base = _nearest_existing(p.absolute().parent)
    if not base.is_dir():
        raise OptionError(f"{option} {p}: {base} is a file, so the file cannot be created under it")
    if not os.access(base, os.W_OK | os.X_OK):
        raise OptionError(f"{option} {p}: no permission to write in {base}")
    return p


# --------------------------------------------------------------------------------------------
# versions
# --------------------------------------------------------------------------------------------


def check_version(data: Any, supported: int, what: str, error: Callable[[str], Exception]) -> None:
    """Check the ``version`` field of a parsed file (if it has one).

    A version newer than ``supported`` (the file was written by a newer graspmatch) or not a
    positive integer raises ``error(problem)``.
    """
    if not isinstance(data, dict) or "version" not in data:
        return
    v = data["version"]
    if isinstance(v, bool) or not isinstance(v, int) or v < 1:
        raise error(f"version must be a positive integer, got {v!r}")
    if v > supported:
        raise error(
            f"{what} version {v} is newer than this graspmatch reads (version {supported}); "
            "update graspmatch to read it"
        )


# --------------------------------------------------------------------------------------------
# legal but meaningless values
# --------------------------------------------------------------------------------------------

#: Largest force a human hand exerts [N]: the mean maximum Jamar grip of men, 137 lb = 609 N
#: (Crosby & Wehbe 1994, J Hand Surg; see ../shared/data/biomech/anthropometry.md, (c)).
HAND_MAX_FORCE_N = 609.0
#: Largest torque [N m]: that force at the length of a mid-size hand (0.185 m, Buchholz et al.
#: 1992), 113 N m; a generous bound (ours), since no hand applies its whole grip at a fingertip.
HAND_MAX_TORQUE_NM = HAND_MAX_FORCE_N * 0.185
#: Friction coefficients of skin on everyday materials lie within this range (paper/aluminium
#: 0.27-0.6, rubber and sandpaper about 0.9-1; anthropometry.md (d)).
MU_RANGE = (0.05, 2.0)
#: Smallest task wrench that still gives a direction [N or N m].
MIN_WRENCH = 1e-9
#: Largest task wrench the quality LP computes with (its square stays a finite float).
MAX_WRENCH = 1e150


def wrench_size(w: Sequence[float]) -> float:
    """|w| without underflow (``math.hypot`` scales, so 1e-300 stays 1e-300, not 0)."""
    return math.hypot(*(float(x) for x in w))


def task_warnings(wrenches: Any) -> list[str]:
    """A warning when task wrenches are above what a human hand can exert."""
    sizes = [(wrench_size(w[:3]), wrench_size(w[3:])) for w in wrenches]
    over = [i for i, (f, t) in enumerate(sizes) if f > HAND_MAX_FORCE_N or t > HAND_MAX_TORQUE_NM]
    if not over:
        return []
    f = max(sizes[i][0] for i in over)
    t = max(sizes[i][1] for i in over)
    return [
        f"{len(over)} of {len(sizes)} task wrench(es) (up to {f:.3g} N, {t:.3g} N m) are above what a human "
        f"hand can exert ({HAND_MAX_FORCE_N:.0f} N, the mean maximum grip of men; {HAND_MAX_TORQUE_NM:.0f} N m)"
    ]


def mu_warnings(mu: float) -> list[str]:
    """A warning for a friction coefficient outside :data:`MU_RANGE`."""
    lo, hi = MU_RANGE
    if lo <= mu <= hi:
        return []
    return [f"friction coefficient mu = {mu:g} is outside {lo:g}-{hi:g}, the range of skin on real materials"]


def cannot_hold(Q: float | None) -> bool:
    """Q < 1: the hand cannot exert the task wrenches at the given mass (paper Eq. 15)."""
    return Q is not None and Q < 1.0


def cannot_hold_warning(n: int, total: int) -> list[str]:
    """A warning when ``n`` of ``total`` grasps have Q < 1."""
    if n == 0:
        return []
    return [f"{n} of {total} grasp(s) have Q < 1: the hand cannot hold the task at the given mass with them"]


def print_warnings(messages: Sequence[str]) -> None:
    """Each message as one ``warning: ...`` line on stderr."""
    import typer

    for m in messages:
        typer.secho(f"warning: {m}", fg=typer.colors.YELLOW, err=True)


UNIT_CHOICES = ("auto", "m", "cm", "mm")
UP_CHOICES = ("auto", "+x", "-x", "+y", "-y", "+z", "-z")


def check_units_up(units: str, up: str) -> None:
    """``--units`` and ``--up`` of a mesh (the loader's own check does not name the option)."""
    if units not in UNIT_CHOICES:
        raise OptionError(f"--units must be one of {', '.join(UNIT_CHOICES)}, not {units!r}")
    if up not in UP_CHOICES:
        raise OptionError(f"--up must be one of {', '.join(UP_CHOICES)}, not {up!r}")


def check_seed(seed: int, option: str = "--seed") -> int:
    """A seed is a non-negative integer below 2**63 (numpy's generators)."""
    if not 0 <= seed < 2**63:
        raise OptionError(f"{option} must be a non-negative integer below 2**63, got {seed}")
    return seed


def check_mass(mass_kg: float | None, option: str = "--mass") -> float | None:
    """A mass is a positive finite number of kg giving a representable weight."""
    if mass_kg is None:
        return None
    if not (math.isfinite(mass_kg) and mass_kg > 0):
        raise OptionError(f"{option} must be a positive number of kg, got {mass_kg}")
    from graspmatch.params import GRAVITY

    if not MIN_WRENCH <= mass_kg * GRAVITY <= MAX_WRENCH:
        raise OptionError(f"{option} {mass_kg:g} kg gives a task force outside {MIN_WRENCH:g} to {MAX_WRENCH:g} N")
    return mass_kg


__all__ = [
    "EXIT_CODES",
    "EXPERIMENTS_RESULT",
    "HAND_MAX_FORCE_N",
    "HAND_MAX_TORQUE_NM",
    "MU_RANGE",
    "SYNTHESIS_RESULT",
    "ResultKind",
    "cannot_hold",
    "check_out_dir",
    "check_version",
    "run_app",
    "staged_output",
    "task_warnings",
]


def synthesis_warnings(wrenches: Any, mu: float, ranked_Q: Sequence[float]) -> list[str]:
    """The warnings of a synthesis result: a task above a hand's strength, mu outside
    :data:`MU_RANGE`, ranked grasps with Q < 1 (``ranked_Q``: their Q)."""
    n = sum(cannot_hold(q) for q in ranked_Q)
    return task_warnings(wrenches) + mu_warnings(mu) + cannot_hold_warning(n, len(ranked_Q))


def quality_warnings(wrenches: Any, mu: float, Q: float) -> list[str]:
    """Warnings of one grasp's quality: a task above a hand's strength, mu outside
    :data:`MU_RANGE`, Q < 1."""
    held = [] if not cannot_hold(Q) else [f"Q = {Q:.3g} < 1: the hand cannot hold the task at the given mass"]
    return task_warnings(wrenches) + mu_warnings(mu) + held
