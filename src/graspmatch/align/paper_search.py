"""The paper's triangle search (footnote 2).

Search, ``params.search == "paper"`` (footnote 2)
-----------------------------------------------
As many test triangles as there are object features: each feature's point pair ``(i, j)`` plus a
third point drawn uniformly from the other points (``np.random.default_rng(params.seed)``),
tested in all 6 vertex orders (vectorised in chunks).  Expected cost: 6 x 1000 tests per cm^2 of
surface.
"""

from __future__ import annotations

import itertools

import numpy as np

from graspmatch.align.descriptors import IntArray, PoseTriangle, _matches, triangle_descriptors
from graspmatch.features import FeatureSet
from graspmatch.params import Params
from graspmatch.sampling import OrientedPoints

#: The 6 vertex orders: object triangle vertex ``perm[k]`` is assigned to pose vertex k.
_PERMUTATIONS = np.array(list(itertools.permutations(range(3))), dtype=np.int64)
#: Chunk sizes of the vectorised tests (memory vs overhead).
_PAPER_CHUNK = 200_000


def _third_points(rng: np.random.Generator, n: int, i: IntArray, j: IntArray) -> IntArray:
    """One point index per pair, uniform over the points other than i and j (n >= 3)."""
    lo = np.minimum(i, j)
    hi = np.maximum(i, j)
    k = rng.integers(0, n - 2, size=len(i), dtype=np.int64)
    k += k >= lo
    k += k >= hi
    return k


def match_paper(
    points: OrientedPoints, features: FeatureSet, tri: PoseTriangle, params: Params
) -> tuple[IntArray, int]:
    """Footnote 2: one test triangle per feature (its pair plus a random third point), 6 orders.

    Returns:
        ``(matches, n_tested)``: matches (k, 3) indices into ``points`` in the pose triangle's
        vertex order; ``n_tested = 6 x len(features)``.
    """
    n = len(points)
    X, N = points.points, points.normals
    fi = np.asarray(features.i, dtype=np.int64)
    fj = np.asarray(features.j, dtype=np.int64)
    if n < 3 or len(fi) == 0:
        return np.zeros((0, 3), dtype=np.int64), 0
    rng = np.random.default_rng(params.seed)
    fk = _third_points(rng, n, fi, fj)
    T = np.stack([fi, fj, fk], axis=1)  # (f, 3)
    e_tol = params.triangle_edge_tol_m
    out = []
    for s in range(0, len(T), _PAPER_CHUNK):
        Tc = T[s : s + _PAPER_CHUNK]
        Pc = X[Tc]  # (c, 3, 3)
        # the three pairwise distances, d[:, a, b] for vertex slots a, b of the random triple
        d01 = np.linalg.norm(Pc[:, 1] - Pc[:, 0], axis=1)
        d12 = np.linalg.norm(Pc[:, 2] - Pc[:, 1], axis=1)
        d20 = np.linalg.norm(Pc[:, 0] - Pc[:, 2], axis=1)
        dist = {(0, 1): d01, (1, 0): d01, (1, 2): d12, (2, 1): d12, (2, 0): d20, (0, 2): d20}
        for perm in _PERMUTATIONS:
            # pose vertex k <- triple slot perm[k]; edge k joins pose vertices k, k+1
            ok = np.ones(len(Tc), dtype=bool)
            for k in range(3):
                ok &= np.abs(dist[(int(perm[k]), int(perm[(k + 1) % 3]))] - tri.edges[k]) <= e_tol
            if not ok.any():
                continue
            cand = Tc[ok][:, perm]
            edges, gammas = triangle_descriptors(X[cand], N[cand])
            out.append(cand[_matches(edges, gammas, tri, params)])
    matches = np.concatenate(out) if out else np.zeros((0, 3), dtype=np.int64)
    return matches, 6 * len(T)
