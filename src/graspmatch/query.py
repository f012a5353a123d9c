"""A query: the object to match or grasp and the part of it to use (``graspmatch match``,
``graspmatch synthesize``): a mesh file or ``builtin:NAME`` and an optional region.
"""

from __future__ import annotations

from dataclasses import dataclass

from graspmatch.errors import OptionError
from graspmatch.objects import GraspObject
from graspmatch.region import Region

#: Query used when no MESH is given (the paper's Fig. 1 / Sec. VI-B object).
DEFAULT_QUERY = "builtin:spray_bottle"
BUILTIN_PREFIX = "builtin:"


@dataclass(frozen=True)
class Query:
    """A query object and the faces to match (None: the whole object).

    Attributes:
        object: the object (metres, object frame).
        region: the part to match, or None for the whole object.
        label: how to name it in messages (file path or ``builtin:NAME``).
        region_label: ``whole object`` or the region's source.
    """

    object: GraspObject
    region: Region | None
    label: str
    region_label: str


def builtin_object(name: str, up: str = "+z") -> GraspObject:
    """The procedural built-in object ``name`` (see :data:`~graspmatch.database.shapes.SHAPES`)."""
    from graspmatch.database.shapes import SHAPES
    from graspmatch.objects import object_from_mesh

    if name not in SHAPES:
        raise OptionError(f"no built-in object {name!r}; built-in objects: {', '.join(SHAPES)}")
    return object_from_mesh(SHAPES[name].build(), name=name, units="m", up=up)


def load_query(mesh: str | None = None, units: str = "auto", up: str = "auto", region: str | None = None) -> Query:
    """The query of ``graspmatch match``: a mesh file or ``builtin:NAME`` (default: the spray
    bottle), and optionally a region (a JSON file or string, or ``builtin``)."""
    from graspmatch.objects import load_object
    from graspmatch.region import load_region, region_from_dict

    spec = mesh if mesh else DEFAULT_QUERY
    shape_region = None
    if spec.startswith(BUILTIN_PREFIX):
        from graspmatch.database.shapes import SHAPES

        name = spec[len(BUILTIN_PREFIX) :]
        obj = builtin_object(name)
        shape_region = SHAPES[name].region
    else:
        obj = load_object(spec, units=units, up=up)
    if region is None:
        return Query(obj, None, spec, "whole object")
    if region.strip() == "builtin":
        if not spec.startswith(BUILTIN_PREFIX):
            raise OptionError("--region builtin needs a built-in object (MESH given as builtin:NAME)")
        if shape_region is None:
            return Query(obj, None, spec, "whole object (the built-in region of this object)")
        r = region_from_dict(shape_region, f"built-in region of {spec}")
        r.face_mask(obj)  # selects faces (RegionError otherwise)
        return Query(obj, r, spec, "built-in region")
    r = load_region(region)
    r.face_mask(obj)
    return Query(obj, r, spec, r.source)
