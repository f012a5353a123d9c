"""Regions: the part of an object's surface a grasp holds (the paper's "partial object", Fig. 16).

A :class:`Region` selects faces of a :class:`~graspmatch.objects.GraspObject`.  It is a small
JSON object with one or more selectors; with several, a face must satisfy all of them (their
intersection).  Box, sphere and half-space test each face's centroid.

Lengths are in **metres in the object frame** (the mesh file's frame after unit conversion,
never recentred) unless the optional ``"units"`` field says ``"cm"`` or ``"mm"``; it applies to
every number in the spec (box corners, centre, radius, half-space point, mesh distance).
Face indices refer to the faces of the *loaded and repaired* object (``obj.mesh.faces``), which
differ from the file's when :attr:`GraspObject.repairs` dropped faces or simplified a closed mesh
of more than 100,000 faces (:data:`graspmatch.objects.SIMPLIFY_ABOVE_FACES`); the other selectors
are geometric and mean the same on either.

.. code-block:: json

    {"faces": [0, 1, 2, 17]}
    {"box": {"min": [-0.03, -0.03, 0.0], "max": [0.03, 0.03, 0.08]}}
    {"sphere": {"center": [0.0, 0.0, 0.1], "radius": 0.04}}
    {"halfspace": {"point": [0.0, 0.0, 0.05], "normal": [0.0, 0.0, -1.0]}}
    {"mesh": {"path": "handle.stl", "distance": 0.002, "units": "object"}}
    {"units": "cm", "name": "neck", "box": {"min": [-3, -3, 12], "max": [3, 3, 20]}}

* ``halfspace`` keeps the side the normal points to: faces with
  ``dot(centroid - point, normal) >= 0``.
* ``mesh`` is a separate mesh of the part (any format :func:`~graspmatch.objects.load_object`
  reads).  A face is selected when its centroid lies within ``distance`` (default 2 mm) of the
  part's surface, or inside the part when the part is a closed mesh and ``inside`` is true (the
  default).  The part's coordinates are in the object file's units (``"units": "object"``, the
  default) or in ``"m"``, ``"cm"``, ``"mm"``; the part is never recentred.  A relative ``path`` is
  resolved against the folder of the JSON file the region was loaded from (else the ``base_dir``
  given to :meth:`Region.face_mask`, else the working directory).

:meth:`Region.face_mask` selects whole faces by their centroids (what sampling with
``face_mask=`` needs); :meth:`Region.point_mask` tests each surface sample's own position, which is
finer on coarse meshes whose large faces straddle the region's boundary.

A region that selects no face raises :class:`RegionError` naming the region's source; a missing or
unreadable part mesh raises :class:`~graspmatch.errors.MeshError` naming that file.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    PrivateAttr,
    ValidationError,
    field_validator,
    model_validator,
)

from graspmatch.errors import InputFileError
from graspmatch.objects import UNIT_SCALES, GraspObject, read_mesh_file
from graspmatch.sampling import OrientedPoints

Vec3 = tuple[float, float, float]

#: Default distance of the ``mesh`` selector, m.  Not a Params field: it is the default of a field
#: of the region file format (``{"mesh": {"path", "distance_m"}}``), so a region file must mean the
#: same faces whatever the mode or parameters of the run that reads it.
DEFAULT_PART_DISTANCE_M = 0.002


class RegionError(InputFileError):
    """A region spec is invalid, unreadable, or selects no face of the object."""


def _finite(v: Vec3) -> Vec3:
    if not all(math.isfinite(x) for x in v):
        raise ValueError("coordinates must be finite")
    return v


class Box(BaseModel):
    """Axis-aligned box ``min`` <= centroid <= ``max`` (object frame)."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    min: Vec3
    max: Vec3

    @field_validator("min", "max")
    @classmethod
    def _fin(cls, v: Vec3) -> Vec3:
        return _finite(v)

    @model_validator(mode="after")
    def _ordered(self) -> Box:
        if any(a > b for a, b in zip(self.min, self.max, strict=True)):
            raise ValueError(f"box min {list(self.min)} exceeds max {list(self.max)}")
        return self


class Sphere(BaseModel):
    """Ball of ``radius`` around ``center`` (object frame)."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    center: Vec3
    radius: float = Field(gt=0, allow_inf_nan=False)

    @field_validator("center")
    @classmethod
    def _fin(cls, v: Vec3) -> Vec3:
        return _finite(v)


class HalfSpace(BaseModel):
    """The side of the plane through ``point`` that ``normal`` points to."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    point: Vec3
    normal: Vec3

    @field_validator("point", "normal")
    @classmethod
    def _fin(cls, v: Vec3) -> Vec3:
        return _finite(v)

    @field_validator("normal")
    @classmethod
    def _nonzero(cls, v: Vec3) -> Vec3:
        if math.hypot(*v) == 0.0:
            raise ValueError("normal must not be the zero vector")
        return v


class MeshPart(BaseModel):
    """A separate mesh of the part; object faces near (or inside) it are selected."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    path: str
    distance: float | None = Field(default=None, gt=0, allow_inf_nan=False)
    units: Literal["object", "m", "cm", "mm"] = "object"
    inside: bool = True


class Region(BaseModel):
    """A part of an object's surface; see the module docstring for the JSON format."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    name: str | None = None
    units: Literal["m", "cm", "mm"] = "m"
    faces: list[int] | None = None
    box: Box | None = None
    sphere: Sphere | None = None
    halfspace: HalfSpace | None = None
    mesh: MeshPart | None = None

    _source: str = PrivateAttr(default="region")
    _base_dir: str | None = PrivateAttr(default=None)

    @field_validator("faces")
    @classmethod
    def _faces_ok(cls, v: list[int] | None) -> list[int] | None:
        if v is not None:
            if len(v) == 0:
                raise ValueError("faces must list at least one face index")
            if min(v) < 0:
                raise ValueError("face indices must be >= 0")
        return v

    @model_validator(mode="after")
    def _some_selector(self) -> Region:
        if not self.selectors():
            raise ValueError("a region needs at least one of faces, box, sphere, halfspace, mesh")
        return self

    def selectors(self) -> list[str]:
        """Names of the selectors present, in a fixed order."""
        return [k for k in ("faces", "box", "sphere", "halfspace", "mesh")
                if getattr(self, k) is not None]

    @property
    def source(self) -> str:
        """Where the region came from (a file path, or "region"), for messages."""
        return self._source

    def to_json(self) -> str:
        """The spec as compact JSON (unset fields left out)."""
        return self.model_dump_json(exclude_none=True, exclude_defaults=False)

    def face_mask(self, obj: GraspObject, base_dir: str | Path | None = None) -> NDArray[np.bool_]:
        """Faces of ``obj`` the region selects (by face centroid), (F,) bool.

        Raises :class:`RegionError` if it selects none or a face index is out of range.
        """
        mesh = obj.mesh
        centroids = np.asarray(mesh.triangles_center, dtype=np.float64)
        mask = self._select(obj, centroids, np.arange(len(mesh.faces)), base_dir)
        if not mask.any():
            raise RegionError(self._source, f"region ({' & '.join(self.selectors())}) selects no "
                              f"face of object {obj.name!r} (bounds {_bounds_text(obj)} m); "
                              "coordinates are in the object frame, in metres unless 'units' "
                              "says otherwise")
        return mask

    def point_mask(self, obj: GraspObject, points: OrientedPoints,
                   base_dir: str | Path | None = None) -> NDArray[np.bool_]:
        """Samples of ``obj`` the region selects, (n,) bool, testing each point's own position.

        Finer than :meth:`face_mask` on coarse meshes, where a large face is kept or dropped as a
        whole; ``faces`` still selects by each point's face.  Use ``points.subset(mask)``.
        Raises :class:`RegionError` if it selects none.
        """
        mask = self._select(obj, np.asarray(points.points, dtype=np.float64),
                            np.asarray(points.face, dtype=np.int64), base_dir)
        if not mask.any():
            raise RegionError(self._source, f"region ({' & '.join(self.selectors())}) selects none "
                              f"of the {len(points)} surface points of object {obj.name!r}")
        return mask

    def _select(self, obj: GraspObject, X: NDArray[np.float64], face: NDArray[np.int64],
                base_dir: str | Path | None) -> NDArray[np.bool_]:
        """Mask (n,) of positions X (n, 3) [m] lying on faces ``face`` (n,) that are selected."""
        nf = len(obj.mesh.faces)
        s = UNIT_SCALES[self.units]
        mask = np.ones(len(X), dtype=bool)
        if self.faces is not None:
            idx = np.asarray(self.faces, dtype=np.int64)
            if idx.max() >= nf:
                raise RegionError(self._source, f"face index {int(idx.max())} is out of range: "
                                  f"object {obj.name!r} has {nf} faces (after repairs)")
            m = np.zeros(nf, dtype=bool)
            m[idx] = True
            mask &= m[face]
        if self.box is not None:
            lo = np.asarray(self.box.min) * s
            hi = np.asarray(self.box.max) * s
            mask &= ((X >= lo) & (X <= hi)).all(axis=1)
        if self.sphere is not None:
            c = np.asarray(self.sphere.center) * s
            r = self.sphere.radius * s
            mask &= np.einsum("ij,ij->i", X - c, X - c) <= r * r
        if self.halfspace is not None:
            p = np.asarray(self.halfspace.point) * s
            n = np.asarray(self.halfspace.normal)
            mask &= (X - p) @ n >= 0.0
        if self.mesh is not None:
            mask &= self._mesh_mask(obj, X, base_dir)
        return mask

    def _mesh_mask(self, obj: GraspObject, X: NDArray[np.float64],
                   base_dir: str | Path | None) -> NDArray[np.bool_]:
        import igl

        assert self.mesh is not None
        part = self.mesh
        p = Path(part.path)
        if not p.is_absolute():
            base = base_dir if base_dir is not None else self._base_dir
            if base is not None:
                p = Path(base) / p
        raw = read_mesh_file(p)
        scale = obj.scale_to_m if part.units == "object" else UNIT_SCALES[part.units]
        V = np.ascontiguousarray(np.asarray(raw.vertices, dtype=np.float64) * scale)
        F = np.ascontiguousarray(np.asarray(raw.faces, dtype=np.int64))
        dist = (part.distance * UNIT_SCALES[self.units] if part.distance is not None
                else DEFAULT_PART_DISTANCE_M)
        tree = igl.AABB()
        tree.init(V, F)
        d2, _, _ = tree.squared_distance(V, F, np.ascontiguousarray(X))
        sel = d2 <= dist * dist
        if part.inside:
            import trimesh

            pm = trimesh.Trimesh(V, F, process=True)
            if pm.is_watertight:
                w = igl.fast_winding_number(np.asarray(pm.vertices, dtype=np.float64),
                                            np.asarray(pm.faces, dtype=np.int64),
                                            np.ascontiguousarray(X))
                sel |= np.abs(w) > 0.5
        return sel


def _bounds_text(obj: GraspObject) -> str:
    lo, hi = obj.mesh.bounds
    return "[" + ", ".join(f"{a:.3g}..{b:.3g}" for a, b in zip(lo, hi, strict=True)) + "]"


def _format_validation(e: ValidationError) -> str:
    parts = []
    for err in e.errors():
        loc = ".".join(str(x) for x in err["loc"]) or "region"
        parts.append(f"{loc}: {err['msg']}")
    return "invalid region spec: " + "; ".join(parts)


def region_from_dict(data: object, source: str = "region",
                     base_dir: str | Path | None = None) -> Region:
    """Validate a parsed JSON value as a :class:`Region`; errors are :class:`RegionError`."""
    if not isinstance(data, dict):
        raise RegionError(source, f"a region spec is a JSON object, not {type(data).__name__}")
    try:
        r = Region.model_validate(data)
    except ValidationError as e:
        raise RegionError(source, _format_validation(e)) from None
    r._source = source
    r._base_dir = None if base_dir is None else str(base_dir)
    return r


def load_region(spec: str | Path) -> Region:
    """A region from a JSON file path or a JSON string (text starting with ``{`` or ``[``).

    A relative ``mesh.path`` in a file is resolved against that file's folder.
    """
    if isinstance(spec, str) and spec.lstrip()[:1] in ("{", "["):
        try:
            data = json.loads(spec)
        except json.JSONDecodeError as e:
            raise RegionError("region JSON", f"not valid JSON: {e}") from None
        return region_from_dict(data, "region JSON")
    if not str(spec).strip():
        raise RegionError(f"--region {str(spec)!r}", "empty; give a region JSON file or a JSON string")
    p = Path(spec)
    if not p.is_file():
        raise RegionError(p, "region file not found")
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise RegionError(p, f"cannot be read as JSON: {e}") from None
    return region_from_dict(data, str(p), base_dir=p.parent)
