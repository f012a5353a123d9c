"""``graspmatch render GRASPS.json [--out DIR] [--size WxH]``: one shaded PNG per grasp.

GRASPS.json is the output of ``graspmatch synthesize`` or a single grasp file, read as
:class:`graspmatch.grasp.Grasp` models (:func:`graspmatch.grasp.load_grasps`).  ``rank``,
``pose``, ``quality.Q`` and the achieved contacts are drawn when present.  The object mesh path is
relative to the JSON file's folder unless absolute, and is read by the object loader with the
grasp's ``object.units`` and ``object.up``.  An object without a mesh file may give a primitive
``shape`` (cylinder, sphere or box in metres, as :func:`graspmatch.example.example_grasp` does).

Writes ``grasp_01.png``, ``grasp_02.png``, ... in file order (best first), captioned
``#rank pose  Q=...``.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from graspmatch.errors import GraspFileError, InputFileError, OptionError

if TYPE_CHECKING:
    import numpy as np

    from graspmatch.grasp import Grasp
    from graspmatch.hand.model import HandModel, HandParams

    FloatArray = np.ndarray


@dataclass(frozen=True)
class ObjectSpec:
    """Where the object mesh is and how to read it.

    Attributes:
        path: absolute path of the mesh file, or None for a primitive ``shape``.
        units: "m", "cm", "mm" (or "auto").
        up: the object's up axis ("+z", "-y", ...).
        shape: for objects without a mesh file, a primitive as JSON text, e.g.
            ``{"type": "cylinder", "radius_m": 0.03, "height_m": 0.12, "axis": "+z"}``
            (types cylinder, sphere, box with ``extents_m``), in metres.
    """

    path: Path | None
    units: str
    up: str
    shape: str | None = None


@dataclass(frozen=True)
class GraspToRender:
    """One grasp read from a grasp file, ready to draw.

    Attributes:
        index: 1-based position in the file (names the output ``grasp_<index>.png``).
        rank: the grasp's rank, or None if the file gives none.
        pose: database pose name ("" if absent).
        Q: task quality, or None if absent.
        T_object_hand: (4, 4) hand pose in the object frame [m].
        q: (21,) joint angles [rad].
        hand: hand size and side.
        contacts_object: (m, 3) contact positions in the object frame [m].
        object: the object it grasps.
    """

    index: int
    rank: int | None
    pose: str
    Q: float | None
    T_object_hand: FloatArray
    q: FloatArray
    hand: HandParams
    contacts_object: FloatArray
    object: ObjectSpec

    @property
    def caption(self) -> str:
        """``#rank pose  Q=...`` (parts left out when absent)."""
        parts = [f"#{self.rank}" if self.rank is not None else f"grasp {self.index}"]
        if self.pose:
            parts.append(self.pose)
        text = " ".join(parts)
        if self.Q is not None:
            text += f"  Q={self.Q:.4g}"
        return text


def _object_spec(path: Path, where: str, g: Grasp) -> ObjectSpec:
    ref = g.object
    mesh_path = g.object_path()
    if mesh_path is not None:
        return ObjectSpec(mesh_path.resolve(), ref.units, ref.up)
    if ref.shape is not None:
        try:
            _primitive(dict(ref.shape))
        except (KeyError, TypeError, ValueError) as e:
            raise GraspFileError(path, f'{where}: bad object "shape" {dict(ref.shape)}: {e}') from None
        return ObjectSpec(None, "m", ref.up, json.dumps(dict(ref.shape), sort_keys=True))
    raise GraspFileError(path, f'{where}: needs an "object" with a mesh "path" (or a "shape") to render')


def _primitive(shape: dict[str, Any]) -> Any:
    """A trimesh primitive [m] from a ``shape`` record (centred on the object-frame origin)."""
    import trimesh

    from graspmatch.transforms import UP_AXES, make_T, rotation_world_object

    kind = shape.get("type")
    if kind == "cylinder":
        mesh = trimesh.creation.cylinder(radius=float(shape["radius_m"]), height=float(shape["height_m"]), sections=96)
        axis = str(shape.get("axis", "+z")).lower()
        if len(axis) == 1:
            axis = "+" + axis
        if axis not in UP_AXES:
            raise ValueError(f"axis {axis!r} is not one of {', '.join(UP_AXES)}")
        # the one up-axis rotation: R_world_object(axis) takes the axis to +z, its transpose +z to it
        mesh.apply_transform(make_T(rotation_world_object(axis).T))
        return mesh
    if kind == "sphere":
        return trimesh.creation.icosphere(subdivisions=4, radius=float(shape["radius_m"]))
    if kind == "box":
        import numpy as np

        ext = np.asarray(shape["extents_m"], dtype=float)
        if ext.shape != (3,):
            raise ValueError("box extents_m must be 3 numbers")
        return trimesh.creation.box(extents=ext)
    raise ValueError(f"shape type {kind!r} is not one of cylinder, sphere, box")


def read_grasps_for_render(path: str | Path) -> list[GraspToRender]:
    """Read a grasps file (or a single grasp file) into :class:`GraspToRender` records.

    Raises:
        GraspFileError: the file is missing, not JSON, or does not hold valid grasps
            (:func:`graspmatch.grasp.load_grasps`), or a grasp has no object to draw.
    """
    from graspmatch.grasp import load_grasps

    path = Path(path)
    if not path.is_file():
        raise InputFileError(path, "no such grasps file")
    out = []
    for i, g in enumerate(load_grasps(path), 1):
        Q = g.quality.Q if g.quality is not None and math.isfinite(g.quality.Q) else None
        out.append(
            GraspToRender(
                index=i,
                rank=g.rank,
                pose=g.pose or "",
                Q=Q,
                T_object_hand=g.T,
                q=g.q,
                hand=g.hand.params(),
                contacts_object=g.contact_positions,
                object=_object_spec(path, f"grasp {i}", g),
            )
        )
    return out


def parse_size(text: str) -> tuple[int, int]:
    """``"800x600"`` -> (800, 600); raises :class:`OptionError` otherwise."""
    try:
        w, h = (int(v) for v in text.lower().replace("*", "x").split("x"))
    except ValueError:
        raise OptionError(f"--size {text!r} is not WIDTHxHEIGHT in pixels, e.g. 800x600") from None
    if not (16 <= w <= 8192 and 16 <= h <= 8192):
        raise OptionError(f"--size {text!r}: width and height must be 16..8192 px")
    return w, h


def render_grasps_file(
    grasps_json: str | Path, out_dir: str | Path | None = None, size: tuple[int, int] = (800, 600)
) -> list[Path]:
    """Render every grasp of a grasps file to ``out_dir/grasp_NN.png``.

    Args:
        grasps_json: the grasps file (or a single grasp file).
        out_dir: output folder (created); the JSON file's folder if None.
        size: image (width, height) [px].

    Returns:
        The PNG paths written, in file order.
    """
    from graspmatch.hand.geometry import posed_meshes
    from graspmatch.hand.model import HandModel
    from graspmatch.objects import load_object, object_from_mesh
    from graspmatch.render import render_grasp_png

    grasps_json = Path(grasps_json)
    grasps = read_grasps_for_render(grasps_json)
    out = Path(out_dir) if out_dir is not None else grasps_json.parent
    objects: dict[ObjectSpec, Any] = {}
    hands: dict[HandParams, HandModel] = {}
    written = []
    width = max(2, len(str(len(grasps))))
    for g in grasps:
        if g.object not in objects:
            spec = g.object
            if spec.path is not None:
                objects[spec] = load_object(spec.path, units=spec.units, up=spec.up)
            else:
                shape = _primitive(json.loads(spec.shape or "{}"))
                objects[spec] = object_from_mesh(shape, name="shape", units="m", up=spec.up)
        obj = objects[g.object]
        hand = hands.setdefault(g.hand, HandModel(g.hand))
        meshes = posed_meshes(hand, g.q, g.T_object_hand)
        written.append(
            render_grasp_png(
                out / f"grasp_{g.index:0{width}d}.png",
                obj.mesh,
                meshes,
                g.contacts_object,
                g.caption,
                up_world=obj.R_world_object,
                size=size,
            )
        )
    return written


def register(app: typer.Typer) -> None:
    """Add the ``render`` command to the CLI."""

    @app.command("render")
    def render_cmd(
        grasps: Annotated[Path, typer.Argument(help="grasps.json from synthesize, or one grasp file")],
        out: Annotated[Path | None, typer.Option("--out", help="output folder (default: beside GRASPS.json)")] = None,
        size: Annotated[str, typer.Option("--size", help="image size WIDTHxHEIGHT [px]")] = "800x600",
    ) -> None:
        """Render each grasp (object, posed hand, contacts) as a shaded PNG, headless."""
        written = render_grasps_file(grasps, out, parse_size(size))
        for p in written:
            typer.echo(str(p))
