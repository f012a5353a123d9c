"""Convex decomposition of an object mesh for collision (PyPI ``coacd``), cached on disk.

MuJoCo collides the convex hull of each mesh geom, so a concave object (a mug, a drill) needs
its surface split into convex pieces.  :func:`convex_pieces` returns them:

* a mesh that is already convex (trimesh's ``is_convex``) is its own single piece (no
  decomposition);
* otherwise CoACD (Wei et al. 2022) decomposes it with :data:`COACD_OPTIONS`.  Scans are first
  reduced to at most :data:`DECIMATE_FACES` faces by quadric decimation (``fast_simplification``,
  skipped if it is not installed): CoACD's cost grows with the face count, and the 16k-face YCB
  mustard bottle takes about 80 s at CoACD's own defaults on this machine.

Pieces are cached by a SHA-256 of the mesh's vertex and face arrays and of the options, as one
``.npz`` file in ``platformdirs.user_cache_dir("graspmatch")/coacd``, so each mesh is decomposed
once.  A mesh that cannot be decomposed (CoACD fails, or every piece is flat) raises
:class:`~graspmatch.errors.SimulationError`.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh
from numpy.typing import NDArray

from graspmatch.errors import SimulationError

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: CoACD options (ours, chosen for speed at grasp scale): concavity threshold 0.08 (CoACD's default
#: 0.05 splits a YCB mug into the same 16 pieces but takes twice as long), at most 16 pieces of at
#: most 64 hull vertices each (collision cost grows with both), a lighter tree search than CoACD's
#: default (30 iterations of 10 nodes, depth 2, instead of 150 of 20, depth 3), and no manifold
#: pre-processing (our loader has already repaired the mesh; the pre-processing remeshes at a
#: coarse voxel resolution and costs most of the time).
COACD_OPTIONS: dict[str, object] = {
    "threshold": 0.08,
    "max_convex_hull": 16,
    "preprocess_mode": "off",
    "resolution": 500,
    "mcts_nodes": 10,
    "mcts_iterations": 30,
    "mcts_max_depth": 2,
    "merge": True,
    "decimate": True,
    "max_ch_vertex": 64,
    "seed": 0,
}
#: Meshes with more faces are decimated to this many before CoACD (fast_simplification's quadric
#: decimation); 2000 faces keep a YCB scan's shape to about a millimetre.
DECIMATE_FACES = 2000
#: A piece whose convex hull encloses less than this is dropped [m^3] (1 mm^3: slivers).
MIN_PIECE_VOLUME_M3 = 1e-9
#: Bump when the decomposition recipe changes, so old cache entries are not reused.
CACHE_VERSION = 1


@dataclass(frozen=True)
class ConvexPieces:
    """Convex collision pieces of an object, object frame [m].

    Attributes:
        pieces: tuple of (vertices (n, 3) float, faces (m, 3) int) convex hulls.
        decomposed: False when the mesh was convex and used as it is.
        cached: True when the pieces came from the on-disk cache.
        key: the cache key (SHA-256 hex digest).
    """

    pieces: tuple[tuple[FloatArray, IntArray], ...]
    decomposed: bool
    cached: bool
    key: str


def cache_dir() -> Path:
    """Folder of the decomposition cache (``$GRASPMATCH_CACHE/coacd`` if set, else the user cache;
    :func:`graspmatch.diskcache.cache_root`)."""
    from graspmatch.diskcache import cache_root

    return cache_root() / "coacd"


def mesh_key(mesh: trimesh.Trimesh) -> str:
    """SHA-256 of the mesh's vertices, faces and the decomposition recipe."""
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(mesh.vertices, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(mesh.faces, dtype=np.int64).tobytes())
    h.update(json.dumps({"v": CACHE_VERSION, "coacd": COACD_OPTIONS, "dec": DECIMATE_FACES}, sort_keys=True).encode())
    return h.hexdigest()


def _hull_pieces(parts: list[tuple[FloatArray, IntArray]]) -> list[tuple[FloatArray, IntArray]]:
    out = []
    for v, _f in parts:
        v = np.asarray(v, dtype=np.float64)
        if len(v) < 4 or not np.isfinite(v).all():
            continue
        try:
            hull = trimesh.convex.convex_hull(v)
        except Exception:  # qhull fails on flat / degenerate point sets
            continue
        if abs(float(hull.volume)) < MIN_PIECE_VOLUME_M3:
            continue
        out.append((np.asarray(hull.vertices, dtype=np.float64), np.asarray(hull.faces, dtype=np.int64)))
    return out


def _run_coacd(mesh: trimesh.Trimesh, where: str) -> list[tuple[FloatArray, IntArray]]:
    """CoACD's pieces of ``mesh`` (first decimated to :data:`DECIMATE_FACES`), computed in a fresh
    process (:mod:`graspmatch.simulate._coacd_child`: the OpenMP threads of CoACD and of the
    decimation do not survive a fork, so this process never starts them)."""
    import importlib.util
    import subprocess
    import sys

    if importlib.util.find_spec("coacd") is None:  # a core dependency, but say what to install
        raise SimulationError(f"{where}: convex decomposition needs the 'coacd' package (pip install coacd)")
    with tempfile.TemporaryDirectory(prefix="graspmatch-coacd-") as tmp:
        src, dst = Path(tmp) / "mesh.npz", Path(tmp) / "pieces.npz"
        np.savez(
            src, vertices=np.asarray(mesh.vertices, dtype=np.float64), faces=np.asarray(mesh.faces, dtype=np.int64)
        )
        child = Path(__file__).with_name("_coacd_child.py")  # run as a script: no graspmatch import
        cmd = [sys.executable, str(child), str(src), str(dst), json.dumps(COACD_OPTIONS), str(DECIMATE_FACES)]
        res = subprocess.run(cmd, capture_output=True, text=True)
        if res.returncode != 0 or not dst.is_file():
            lines = [ln for ln in res.stderr.strip().splitlines() if ln.strip()]
            why = lines[-1] if lines else f"CoACD's process ended with status {res.returncode}"
            raise SimulationError(f"{where}: the mesh cannot be decomposed into convex pieces ({why})")
        with np.load(dst) as z:
            return [(np.asarray(z[f"v{i}"]), np.asarray(z[f"f{i}"])) for i in range(int(z["n"]))]


def convex_pieces(mesh: trimesh.Trimesh, *, name: str = "object", use_cache: bool = True) -> ConvexPieces:
    """Convex pieces of ``mesh`` (object frame, metres); see the module docstring.

    Raises:
        SimulationError: the mesh has no volume or cannot be decomposed.
    """
    V = np.asarray(mesh.vertices, dtype=np.float64)
    if len(mesh.faces) == 0 or not np.isfinite(V).all():
        raise SimulationError(f"{name}: the mesh has no faces or non-finite vertices; nothing to simulate")
    try:
        with np.errstate(all="ignore"):
            hull_volume = float(mesh.convex_hull.volume)
    except Exception:  # qhull fails on a flat point set
        hull_volume = 0.0
    if hull_volume < MIN_PIECE_VOLUME_M3:
        raise SimulationError(f"{name}: the mesh encloses no volume (flat or degenerate); it cannot be a solid body")
    key = mesh_key(mesh)
    if mesh.is_convex:
        hull = mesh.convex_hull
        piece = (np.asarray(hull.vertices, dtype=np.float64), np.asarray(hull.faces, dtype=np.int64))
        return ConvexPieces((piece,), decomposed=False, cached=False, key=key)
    path = cache_dir() / f"{key}.npz"
    if use_cache and path.is_file():
        try:
            with np.load(path) as z:
                n = int(z["n"])
                pieces = tuple((z[f"v{i}"].astype(np.float64), z[f"f{i}"].astype(np.int64)) for i in range(n))
            if pieces:
                return ConvexPieces(pieces, decomposed=True, cached=True, key=key)
        except Exception:  # a corrupt cache entry is recomputed
            pass
    pieces_l = _hull_pieces(_run_coacd(mesh, name))
    if not pieces_l:
        raise SimulationError(f"{name}: convex decomposition gave no solid piece (the mesh is flat or degenerate)")
    if use_cache:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            arrays: dict[str, np.ndarray] = {"n": np.array(len(pieces_l))}
            for i, (v, f) in enumerate(pieces_l):
                arrays[f"v{i}"], arrays[f"f{i}"] = v, f
            fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".npz")
            os.close(fd)
            np.savez_compressed(tmp, **arrays)  # type: ignore[arg-type]
            os.replace(tmp, path)
        except OSError:
            pass  # an unwritable cache only costs time
    return ConvexPieces(tuple(pieces_l), decomposed=True, cached=False, key=key)
