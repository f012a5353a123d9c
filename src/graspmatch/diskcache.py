"""A small on-disk cache of arrays that are slow to build and never change for the same input.

Each entry is one ``.npz`` file, ``<root>/<kind>/<key>.npz``, where the key is a SHA-256 of the
input (file bytes, array bytes, parameters) *and* of the source files of the code that builds the
entry (:func:`source_key`), so a change of that code is a new key and never reads a stale entry.

The root is ``$GRASPMATCH_CACHE`` when set, else ``platformdirs.user_cache_dir("graspmatch")``.
Entries are written atomically (a temporary file, then a rename).  A missing, unreadable or
corrupt entry is rebuilt; a cache that cannot be written (read-only home, full disk) only costs
the rebuild: the result is the same either way.  Delete the folder to clear it.
"""

from __future__ import annotations

import hashlib
import os
import sys
import tempfile
from collections.abc import Callable, Iterable
from functools import lru_cache
from pathlib import Path

import numpy as np

Arrays = dict[str, np.ndarray]


def cache_root() -> Path:
    """The cache folder (module docstring)."""
    env = os.environ.get("GRASPMATCH_CACHE")
    if env:
        return Path(env)
    import platformdirs

    return Path(platformdirs.user_cache_dir("graspmatch"))


@lru_cache(maxsize=64)
def source_key(*modules: str) -> str:
    """SHA-256 of the source files of the named modules (``"graspmatch.hand.contacts"``, ...)."""
    h = hashlib.sha256()
    for name in modules:
        mod = sys.modules.get(name)
        if mod is None:
            import importlib

            mod = importlib.import_module(name)
        path = getattr(mod, "__file__", None)
        h.update(name.encode())
        if path:
            h.update(Path(path).read_bytes())
    return h.hexdigest()


def key_of(*parts: object) -> str:
    """SHA-256 of the parts: bytes and arrays by content, anything else by ``repr``."""
    h = hashlib.sha256()
    for p in parts:
        if isinstance(p, np.ndarray):
            a = np.ascontiguousarray(p)
            h.update(f"{a.dtype.str}{a.shape}".encode())
            h.update(a.tobytes())
        elif isinstance(p, bytes | bytearray | memoryview):
            h.update(bytes(p))
        else:
            h.update(repr(p).encode())
        h.update(b"\0")
    return h.hexdigest()


def file_digest(path: str | Path) -> str:
    """SHA-256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def cached(kind: str, key: str, build: Callable[[], Arrays], *, names: Iterable[str] | None = None) -> Arrays:
    """The arrays stored under ``kind/key``, built (and stored) when absent or unreadable.

    ``names``: the arrays an entry must hold to count as readable (default: any entry).
    """
    path = cache_root() / kind / f"{key}.npz"
    try:
        with np.load(path, allow_pickle=False) as z:
            out = {k: z[k] for k in z.files}
        if names is None or all(n in out for n in names):
            return out
    except (OSError, ValueError, KeyError, EOFError):
        pass  # absent or corrupt: rebuild
    out = build()
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".tmp-", suffix=".npz")
        try:
            with os.fdopen(fd, "wb") as f:
                np.savez(f, **out)
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
    except OSError:
        pass  # a cache that cannot be written only costs the rebuild
    return out
