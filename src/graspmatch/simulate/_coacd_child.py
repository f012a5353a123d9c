"""Decimation and CoACD in a process of its own: ``python _coacd_child.py IN OUT OPTIONS FACES``.

CoACD and fast_simplification (the decimation) run on GNU OpenMP (libgomp) threads, and libgomp's
thread pool does not survive ``fork``: a process that ran CoACD and then forks a worker pool (the
experiments' simulation section, a batch) leaves the workers' own CoACD calls waiting forever on
the parent's pool (seen on the test suite, when one pytest-xdist worker ran both).
:func:`graspmatch.simulate.decompose.convex_pieces` therefore runs neither in its own process: it
starts this file as a script (a fresh interpreter that imports numpy and coacd, and trimesh to
decimate, not graspmatch) and reads the pieces back.

``IN``: an ``.npz`` with ``vertices`` (n, 3) and ``faces`` (m, 3); ``OUT``: the ``.npz`` written
(``n`` pieces, ``v{i}``, ``f{i}``); ``OPTIONS``: CoACD's keyword arguments as JSON; ``FACES``: a mesh
with more faces is first reduced to this many by quadric decimation (skipped when
fast_simplification is not installed or the result has no volume).  A failure is reported on the
last line of stderr, with exit status 3 for CoACD's own error.
"""

from __future__ import annotations

import json
import sys
from typing import Any


def decimate(V: Any, F: Any, faces: int) -> tuple[Any, Any]:
    """The mesh (V, F) reduced to ``faces`` faces by trimesh's quadric decimation, or as it is."""
    if len(F) <= faces:
        return V, F
    try:
        import fast_simplification  # noqa: F401  (trimesh's decimation backend)
    except ImportError:
        return V, F
    import trimesh  # only here: a small mesh needs none of it

    try:
        small = trimesh.Trimesh(V, F, process=False).simplify_quadric_decimation(face_count=faces)
    except Exception:
        return V, F
    return (small.vertices, small.faces) if len(small.faces) >= 4 and abs(small.volume) > 0 else (V, F)


def main(argv: list[str]) -> int:
    import numpy as np

    src, dst, options, faces = argv
    with np.load(src) as z:
        V, F = np.asarray(z["vertices"], dtype=np.float64), np.asarray(z["faces"], dtype=np.int64)
    V, F = decimate(V, F, int(faces))
    import coacd

    coacd.set_log_level("error")
    try:
        parts = coacd.run_coacd(coacd.Mesh(np.asarray(V), np.asarray(F)), **json.loads(options))
    except Exception as e:  # CoACD raises RuntimeError (and others) on broken input
        print(f"{type(e).__name__}: {e}", file=sys.stderr)
        return 3
    arrays = {"n": np.array(len(parts))}
    for i, (v, f) in enumerate(parts):
        arrays[f"v{i}"], arrays[f"f{i}"] = np.asarray(v, dtype=np.float64), np.asarray(f, dtype=np.int64)
    np.savez(dst, **arrays)  # type: ignore[arg-type]
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
