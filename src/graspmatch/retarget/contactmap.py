"""Contact maps on an object's surface and their intersection over union (IoU).

Protocol (fixed so that figures compare): 20,000 object-surface samples (area-uniform, fixed
seed, :func:`object_samples`); a sample is in a grasp's map when it lies within 5 mm of the posed
hand's surface (:func:`contact_map`); two maps compare by IoU (:func:`iou`).

The hand's surface is given as triangles (a posed mesh).  The distance from each object sample to
it is found in two steps: a KD-tree over points sampled on the hand's triangles about 1.5 mm
apart (:func:`surface_points`, plus the vertices) gives an upper bound of the exact distance (the
points lie on the surface), so a bound within 5 mm puts the object sample in the map; samples
whose bound lies between 5 and 8 mm get the exact point-to-triangle distance (libigl).  (A
sample with a larger bound is within 5 mm only where the hand points leave a 3 mm hole, which at
this density happens with a probability of about 1e-6 per spot.)  Object samples inside the hand
farther than 5 mm from its skin are not counted (a penetration deeper than 5 mm; the retargeted
grasps keep theirs under 2 mm).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh
from numpy.typing import NDArray
from scipy.spatial import cKDTree

FloatArray = NDArray[np.float64]

#: Object-surface samples of the protocol and their seed.
N_SAMPLES = 20_000
SAMPLE_SEED = 0
#: A sample is in the map within this distance of the hand's surface [m].
MAP_DISTANCE_M = 0.005
#: Spacing of the points that stand in for the hand surface in the first, bounding step [m].
SURFACE_SPACING_M = 0.0015


def object_samples(mesh: trimesh.Trimesh, n: int = N_SAMPLES, seed: int = SAMPLE_SEED) -> FloatArray:
    """(n, 3) area-uniform samples of the object's surface [m] (fixed seed)."""
    pts, _ = trimesh.sample.sample_surface(mesh, n, seed=seed)
    return np.asarray(pts, dtype=np.float64)


@dataclass(frozen=True)
class LocalSurface:
    """Points sampled on rigid parts' triangles (part frames), to pose with the parts.

    Attributes:
        part: (n,) part index of each point.
        local: (n, 3) point in its part's frame [m].
    """

    part: NDArray[np.int64]
    local: FloatArray

    def posed(self, transforms: FloatArray | list[FloatArray]) -> FloatArray:
        """(n, 3) points with each part moved by its (4, 4) transform."""
        T = np.asarray(transforms, dtype=np.float64)[self.part]
        return np.einsum("nij,nj->ni", T[:, :3, :3], self.local) + T[:, :3, 3]


def surface_points(
    parts: list[tuple[FloatArray, NDArray[np.int64]]], spacing_m: float = SURFACE_SPACING_M, seed: int = 0
) -> LocalSurface:
    """Points about ``spacing_m`` apart on each part's triangles (vertices (n, 3) [m], faces)."""
    segs, locs = [], []
    for i, (V, F) in enumerate(parts):
        m = trimesh.Trimesh(np.asarray(V, dtype=np.float64), np.asarray(F, dtype=np.int64), process=False)
        n = max(int(np.ceil(m.area / spacing_m**2)), 1)
        p, _ = trimesh.sample.sample_surface(m, n, seed=seed + i)
        p = np.concatenate([np.asarray(p, dtype=np.float64), np.asarray(V, dtype=np.float64)])
        segs.append(np.full(len(p), i, dtype=np.int64))
        locs.append(p)
    return LocalSurface(np.concatenate(segs), np.concatenate(locs))


def contact_map(
    samples: FloatArray,
    hand_points: FloatArray,
    hand_vertices: FloatArray,
    hand_faces: NDArray[np.int64],
    distance_m: float = MAP_DISTANCE_M,
    spacing_m: float = SURFACE_SPACING_M,
) -> NDArray[np.bool_]:
    """(N,) True for the object samples within ``distance_m`` of the posed hand's triangles.

    Args:
        samples: (N, 3) object-surface samples [m].
        hand_points: (n, 3) points on the posed hand's triangles about ``spacing_m`` apart
            (:meth:`LocalSurface.posed`), the same frame.
        hand_vertices, hand_faces: the posed hand's triangles.
    """
    margin = 2.0 * spacing_m
    reach = distance_m + margin
    out = np.zeros(len(samples), dtype=bool)
    # only samples inside the hand's bounding box grown by the reach can be in the map
    lo, hi = hand_points.min(axis=0) - reach, hand_points.max(axis=0) + reach
    sel = np.flatnonzero(np.all((samples >= lo) & (samples <= hi), axis=1))
    if len(sel) == 0:
        return out
    S = samples[sel]
    lo_s, hi_s = S.min(axis=0) - reach, S.max(axis=0) + reach
    H = hand_points[np.all((hand_points >= lo_s) & (hand_points <= hi_s), axis=1)]
    if len(H) == 0:
        return out
    d_up, _ = cKDTree(H).query(S, k=1, distance_upper_bound=reach)
    inside = d_up <= distance_m  # certainly within: the distance to a sample is an upper bound
    border = np.flatnonzero((d_up > distance_m) & np.isfinite(d_up))
    if len(border):
        import igl

        d2, _, _ = igl.point_mesh_squared_distance(
            np.ascontiguousarray(S[border]),
            np.ascontiguousarray(hand_vertices, dtype=np.float64),
            np.ascontiguousarray(hand_faces, dtype=np.int64),
        )
        inside[border] = np.sqrt(np.maximum(d2, 0.0)) <= distance_m
    out[sel] = inside
    return out


def iou(a: NDArray[np.bool_], b: NDArray[np.bool_]) -> float:
    """Intersection over union of two boolean maps (0 when both are empty)."""
    union = int(np.count_nonzero(a | b))
    return float(np.count_nonzero(a & b) / union) if union else 0.0
