"""The one accessor for package data (files under ``graspmatch/data``).

Everything the package ships (tendon table, notes, built-in databases) is read through these
functions, so it works the same from a source tree, an editable install or a wheel.
"""

from __future__ import annotations

from importlib import resources
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from importlib.resources.abc import Traversable


def data_file(name: str) -> Traversable:
    """The package data file ``graspmatch/data/<name>`` (``name`` may contain ``/``).

    Raises:
        FileNotFoundError: naming the file, if the package was installed without it.
    """
    node = resources.files("graspmatch").joinpath("data")
    for part in name.split("/"):
        node = node.joinpath(part)
    if not node.is_file():
        raise FileNotFoundError(f"package data file graspmatch/data/{name} is missing")
    return node


def read_text(name: str, encoding: str = "utf-8") -> str:
    """Text of the package data file ``graspmatch/data/<name>``."""
    return data_file(name).read_text(encoding=encoding)

