"""Reading the project's small JSON files with one clear error per problem."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

ErrorFactory = Callable[[Path, str], Exception]


def read_json_file(path: str | Path, what: str, error: ErrorFactory) -> Any:
    """Parse the JSON file ``path``; any failure raises ``error(path, problem)``.

    Args:
        path: the file.
        what: what the file is, for the message (``"the task file"``).
        error: builds the exception from the path and the problem, e.g. ``TaskError``.
    """
    p = Path(path)
    if p.is_dir():
        raise error(p, f"is a folder, not {what}")
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        reason = getattr(e, "strerror", None) or str(e)
        raise error(p, f"cannot read {what} ({reason})") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as e:
        raise error(p, f"not valid JSON (line {e.lineno}, column {e.colno}: {e.msg})") from None


def database_error(path: Path, problem: str) -> Exception:
    """ErrorFactory for database files (DatabaseError carries one message)."""
    from graspmatch.errors import DatabaseError

    return DatabaseError(f"{path}: {problem}")
