"""Oriented points: area-unbiased random samples of an object's surface (paper Sec. III-A).

The paper samples "unbiased with respect to the surface area" following Osada et al. (2002):
a face is drawn with probability proportional to its area, then a point uniformly inside it from
two uniform numbers r1, r2 as ``(1 - sqrt(r1)) A + sqrt(r1) (1 - r2) B + sqrt(r1) r2 C``.  The
count is ``round(area x density)`` (the paper: 100 points per cm^2), at least ``min_points``.

Normals are the outward unit normals of the sampled faces (``normals="face"``, default: exact for
the flat pieces the mesh is made of, and never blended across a sharp edge), or, with
``normals="smooth"``, the barycentric blend of the angle-weighted vertex normals (closer to the
true normal of a finely curved scan, but rounded across sharp edges).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import trimesh
from numpy.typing import NDArray

from graspmatch.errors import OptionError
from graspmatch.objects import GraspObject
from graspmatch.params import Params

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: Fewest points drawn, whatever the area (keeps tiny regions usable).
MIN_POINTS = 64


@dataclass(frozen=True)
class OrientedPoints:
    """Surface samples with outward normals (object frame).

    ``points`` (n, 3) [m]; ``normals`` (n, 3) unit, outward; ``face`` (n,) index of the face each
    point lies on; ``area_m2`` area of the surface that was sampled [m^2] (the region's area when
    a face mask was given).
    """

    points: FloatArray
    normals: FloatArray
    face: IntArray
    area_m2: float

    def __len__(self) -> int:
        return len(self.points)

    def subset(self, keep: NDArray[np.bool_] | IntArray) -> OrientedPoints:
        """The points selected by a mask or index array (area scaled by the kept fraction)."""
        idx = np.flatnonzero(keep) if np.asarray(keep).dtype == bool else np.asarray(keep)
        frac = len(idx) / max(len(self), 1)
        return OrientedPoints(self.points[idx], self.normals[idx], self.face[idx],
                              self.area_m2 * frac)


def sample_oriented_points(
    obj: GraspObject | trimesh.Trimesh,
    density_per_m2: float = Params().points_per_m2,
    seed: int = 0,
    face_mask: NDArray[np.bool_] | None = None,
    *,
    count: int | None = None,
    min_points: int = MIN_POINTS,
    normals: Literal["face", "smooth"] = "face",
) -> OrientedPoints:
    """Area-unbiased oriented points on ``obj`` (or on the faces ``face_mask`` (F,) selects).

    ``density_per_m2``: samples per m^2 (default: the paper's 100 per cm^2); ``count`` overrides
    it.  Same ``seed``, same points.
    """
    mesh = obj.mesh if isinstance(obj, GraspObject) else obj
    F = np.asarray(mesh.faces, dtype=np.int64)
    V = np.asarray(mesh.vertices, dtype=np.float64)
    areas = np.asarray(mesh.area_faces, dtype=np.float64)
    if face_mask is not None:
        fm = np.asarray(face_mask, dtype=bool)
        if fm.shape != (len(F),):
            raise ValueError(f"face_mask has shape {fm.shape}, expected ({len(F)},)")
        candidates = np.flatnonzero(fm)
    else:
        candidates = np.arange(len(F))
    a = areas[candidates]
    total = float(a.sum())
    if total <= 0.0:
        raise ValueError("the faces to sample have zero total area")
    if count is None:
        if density_per_m2 <= 0:
            raise ValueError(f"density_per_m2 must be positive, got {density_per_m2}")
        count = max(round(total * density_per_m2), int(min_points))
    if count <= 0:
        raise ValueError(f"count must be positive, got {count}")

    rng = np.random.default_rng(seed)
    cdf = np.cumsum(a)
    pick = np.searchsorted(cdf, rng.random(count) * cdf[-1], side="right")
    pick = np.minimum(pick, len(cdf) - 1)
    face = candidates[pick]
    r = rng.random((count, 2))
    s1 = np.sqrt(r[:, 0])
    w = np.stack([1.0 - s1, s1 * (1.0 - r[:, 1]), s1 * r[:, 1]], axis=1)  # (n, 3) barycentric
    tri = V[F[face]]  # (n, 3, 3)
    points = np.einsum("nk,nkd->nd", w, tri)

    fn = np.asarray(mesh.face_normals, dtype=np.float64)
    if normals == "face":
        nrm = fn[face]
    elif normals == "smooth":
        vn = np.zeros_like(V)
        ang = np.asarray(mesh.face_angles, dtype=np.float64)
        for k in range(3):
            np.add.at(vn, F[:, k], fn * ang[:, k : k + 1])
        nrm = np.einsum("nk,nkd->nd", w, vn[F[face]])
        length = np.linalg.norm(nrm, axis=1, keepdims=True)
        nrm = np.where(length > 1e-12, nrm / np.maximum(length, 1e-300), fn[face])
    else:
        raise OptionError(f"normals {normals!r} is not one of face, smooth")
    return OrientedPoints(points=points, normals=np.ascontiguousarray(nrm), face=face,
                          area_m2=total)
