"""three.js, read at run time from the installed npm package ``three`` (never copied into the repo).

The package is installed by the documented build step ``npm ci --prefix src/graspmatch/viewer``
(pinned in ``src/graspmatch/viewer/package.json`` and its lock file) into
``src/graspmatch/viewer/node_modules/three``; ``GRASPMATCH_THREE_DIR`` may name another copy (the
folder holding three's ``package.json``).

The page imports three the way three's own documentation does, through an import map:
``import * as THREE from "three"`` and ``"three/addons/..."``.

* Served page: the import map points at ``/_three/...``, which the server answers from the
  package's files (three's relative imports then resolve as usual).
* Exported page: every module the page needs is inlined as a ``data:`` URL.  A ``data:`` URL cannot
  be the base of a relative import, so each module's relative specifiers (``'./three.core.js'``,
  ``'../utils/BufferGeometryUtils.js'``) are rewritten to the module's import-map name
  (``"three/build/three.core.js"``, ...) — the one step a bundler would do, done on the package's
  own text at run time.
"""

from __future__ import annotations

import base64
import json
import os
import posixpath
import re
from dataclasses import dataclass
from pathlib import Path

from graspmatch.errors import GraspmatchError

#: Environment variable naming a three.js package folder (overrides the bundled node_modules).
THREE_DIR_ENV = "GRASPMATCH_THREE_DIR"

#: Where the build step ``npm ci --prefix src/graspmatch/viewer`` puts the package.
DEFAULT_THREE_DIR = Path(__file__).resolve().parent / "node_modules" / "three"

#: The command that installs three.js for the viewer (shown in error messages).
INSTALL_HINT = f"npm ci --prefix {Path(__file__).resolve().parent}"

#: The import-map names the page's own script imports.
PAGE_IMPORTS = (
    "three",
    "three/addons/controls/OrbitControls.js",
    "three/addons/loaders/GLTFLoader.js",
)

# ``from '...'``, ``import '...'`` and ``import('...')`` with a relative specifier.
_RELATIVE_IMPORT = re.compile(r"""(\bfrom\s*|\bimport\s*\(?\s*)(['"])(\.{1,2}/[^'"\s]+)\2""")


class ThreeNotFoundError(GraspmatchError):
    """The npm package ``three`` is not installed where the viewer looks for it."""


@dataclass(frozen=True)
class ThreePackage:
    """An installed copy of the npm package ``three``.

    Attributes:
        root: the folder holding three's ``package.json``.
        version: its version string (``"0.187.0"``).
    """

    root: Path
    version: str

    def file(self, rel: str) -> Path:
        """The package file at POSIX path ``rel`` (relative to :attr:`root`).

        Raises:
            FileNotFoundError: if ``rel`` leaves the package or names no file.
        """
        norm = posixpath.normpath(rel.lstrip("/"))
        if norm.startswith("..") or norm == ".":
            raise FileNotFoundError(rel)
        p = (self.root / norm).resolve()
        if not p.is_relative_to(self.root.resolve()) or not p.is_file():
            raise FileNotFoundError(rel)
        return p

    def license_text(self) -> str:
        """three.js's LICENSE file (MIT), to go with every copy of its code we hand out."""
        return self.file("LICENSE").read_text(encoding="utf-8")


def find_three(path: str | Path | None = None) -> ThreePackage:
    """Locate the installed three.js package.

    Args:
        path: the package folder; default ``$GRASPMATCH_THREE_DIR`` or :data:`DEFAULT_THREE_DIR`.

    Raises:
        ThreeNotFoundError: naming where it looked and the command that installs it.
    """
    if path is None:
        path = os.environ.get(THREE_DIR_ENV) or DEFAULT_THREE_DIR
    root = Path(path)
    meta = root / "package.json"
    if not meta.is_file():
        raise ThreeNotFoundError(
            f"{root}: three.js (npm package 'three') is not installed there; install it with "
            f"`{INSTALL_HINT}` or set {THREE_DIR_ENV} to a folder holding three's package.json")
    try:
        info = json.loads(meta.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ThreeNotFoundError(f"{meta}: not a readable package.json ({e})") from None
    if info.get("name") != "three":
        raise ThreeNotFoundError(f"{meta}: names package {info.get('name')!r}, not 'three'")
    return ThreePackage(root=root, version=str(info.get("version", "?")))


def specifier_path(spec: str) -> str:
    """The package-relative POSIX path an import-map name stands for (three's ``exports``).

    ``"three"`` -> ``build/three.module.js``; ``"three/addons/X"`` -> ``examples/jsm/X``;
    ``"three/X"`` -> ``X``.
    """
    if spec == "three":
        return "build/three.module.js"
    if spec.startswith("three/addons/"):
        return "examples/jsm/" + spec[len("three/addons/"):]
    if spec.startswith("three/"):
        return spec[len("three/"):]
    raise ValueError(f"{spec!r} is not a three.js module name")


def served_import_map(prefix: str = "/_three/") -> dict[str, str]:
    """Import map of the served page: three's files under URL ``prefix``."""
    return {"three": f"{prefix}build/three.module.js", "three/addons/": f"{prefix}examples/jsm/"}


def module_sources(three: ThreePackage, entries: tuple[str, ...] = PAGE_IMPORTS) -> dict[str, str]:
    """Every module reachable from ``entries``, as import-map name -> source text.

    Relative specifiers inside each module are rewritten to the target's import-map name
    (``"three/<package path>"``), so each text can be loaded from a ``data:`` URL.
    """
    out: dict[str, str] = {}
    todo = list(entries)
    while todo:
        spec = todo.pop()
        if spec in out:
            continue
        rel = specifier_path(spec)
        text = three.file(rel).read_text(encoding="utf-8")
        here = posixpath.dirname(rel)

        def rewrite(m: re.Match[str], here: str = here) -> str:
            target = "three/" + posixpath.normpath(posixpath.join(here, m.group(3)))
            todo.append(target)
            return f"{m.group(1)}{m.group(2)}{target}{m.group(2)}"

        out[spec] = _RELATIVE_IMPORT.sub(rewrite, text)
    # Bare imports of "three" itself are covered because "three" is an entry.
    return out


def inline_import_map(three: ThreePackage, entries: tuple[str, ...] = PAGE_IMPORTS) -> dict[str, str]:
    """Import map of the exported page: import-map name -> ``data:text/javascript;base64,...``."""
    return {
        spec: "data:text/javascript;base64," + base64.b64encode(src.encode("utf-8")).decode("ascii")
        for spec, src in sorted(module_sources(three, entries).items())
    }
