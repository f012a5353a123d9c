"""``graspmatch render GRASPS.json [--out DIR] [--size WxH]``: one shaded PNG per grasp.

GRASPS.json is the output of ``graspmatch synthesize`` (``{"format": "graspmatch.grasps",
"version": 1, "object": {...}, "grasps": [...]}``) or a single grasp file (a top level with
``T_object_hand``).  Each grasp needs ``T_object_hand`` (4x4, object frame, metres) and
``joint_angles`` (name -> rad); ``rank``, ``pose``, ``quality.Q``, ``contacts[].position``,
``hand`` and ``object`` are used when present.  The object mesh path is relative to the JSON
file's folder unless absolute, and is scaled by ``object.units`` (m, cm, mm); ``object.up`` (or
``up_axis``) is its up axis.  An object without a mesh file may give a primitive ``shape``
(cylinder, sphere or box in metres, as :func:`graspmatch.grasp_file.example_grasp` does).

Writes ``grasp_01.png``, ``grasp_02.png``, ... in file order (best first), captioned
``#rank pose  Q=...`` (and ``held 6/6`` / ``not held 2/6`` when the grasp has a ``simulation``).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer

from graspmatch.errors import GraspFileError, InputFileError, OptionError
from graspmatch.hand.model import JOINT_NAMES, HandModel, HandParams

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
    simulation: str | None = None

    @property
    def caption(self) -> str:
        """``#rank pose  Q=...`` (parts left out when absent)."""
        parts = [f"#{self.rank}" if self.rank is not None else f"grasp {self.index}"]
        if self.pose:
            parts.append(self.pose)
        text = " ".join(parts)
        if self.Q is not None:
            text += f"  Q={self.Q:.4g}"
        if self.simulation:
            text += f"  {self.simulation}"
        return text


def _fail(path: Path, where: str, problem: str) -> GraspFileError:
    return GraspFileError(path, f"{where}: {problem}")


def _matrix(path: Path, where: str, value: Any) -> FloatArray:
    try:
        T = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise _fail(path, where, "T_object_hand is not a 4x4 list of numbers") from None
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise _fail(path, where, f"T_object_hand must be a finite 4x4 matrix, got shape {T.shape}")
    R = T[:3, :3]
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-4) or np.linalg.det(R) < 0:
        raise _fail(path, where, "T_object_hand's 3x3 block is not a rotation")
    return T


def _object_spec(path: Path, where: str, obj: Any) -> ObjectSpec:
    if not isinstance(obj, Mapping):
        raise _fail(path, where, 'needs an "object" with a mesh "path" (or a "shape") to render')
    units = str(obj.get("units", "m"))
    up = str(obj.get("up", obj.get("up_axis", "+z")))  # grasp_file.py spells it up_axis
    if isinstance(obj.get("path"), str) and obj["path"]:
        mesh_path = Path(obj["path"]).expanduser()
        if not mesh_path.is_absolute():
            mesh_path = (path.parent / mesh_path).resolve()
        return ObjectSpec(mesh_path, units, up)
    shape = obj.get("shape")
    if isinstance(shape, Mapping):
        try:
            _primitive(dict(shape))
        except (KeyError, TypeError, ValueError) as e:
            raise _fail(path, where, f'bad object "shape" {dict(shape)}: {e}') from None
        return ObjectSpec(None, "m", up, json.dumps(dict(shape), sort_keys=True))
    raise _fail(path, where, 'needs an "object" with a mesh "path" (or a "shape") to render')


_AXIS_ROTATION = {  # rotation taking +z to the named axis
    "+z": np.eye(3),
    "-z": np.diag([1.0, -1.0, -1.0]),
    "+x": np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]]),
    "-x": np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]]),
    "+y": np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]),
    "-y": np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]]),
}


def _primitive(shape: dict[str, Any]) -> Any:
    """A trimesh primitive [m] from a ``shape`` record (centred on the object-frame origin)."""
    import trimesh

    kind = shape.get("type")
    if kind == "cylinder":
        mesh = trimesh.creation.cylinder(
            radius=float(shape["radius_m"]), height=float(shape["height_m"]), sections=96
        )
        axis = str(shape.get("axis", "+z")).lower()
        if len(axis) == 1:
            axis = "+" + axis
        if axis not in _AXIS_ROTATION:
            raise ValueError(f"axis {axis!r} is not one of {', '.join(_AXIS_ROTATION)}")
        T = np.eye(4)
        T[:3, :3] = _AXIS_ROTATION[axis]
        mesh.apply_transform(T)
        return mesh
    if kind == "sphere":
        return trimesh.creation.icosphere(subdivisions=4, radius=float(shape["radius_m"]))
    if kind == "box":
        ext = np.asarray(shape["extents_m"], dtype=float)
        if ext.shape != (3,):
            raise ValueError("box extents_m must be 3 numbers")
        return trimesh.creation.box(extents=ext)
    raise ValueError(f"shape type {kind!r} is not one of cylinder, sphere, box")


def _grasp(path: Path, index: int, g: Any, default_object: Any, hand_default: Any) -> GraspToRender:
    where = f"grasp {index}"
    if not isinstance(g, Mapping):
        raise _fail(path, where, "is not a JSON object")
    if "T_object_hand" not in g:
        raise _fail(path, where, 'has no "T_object_hand"')
    T = _matrix(path, where, g["T_object_hand"])
    angles = g.get("joint_angles")
    if not isinstance(angles, Mapping):
        raise _fail(path, where, '"joint_angles" must be an object {joint name: radians}')
    unknown = sorted(set(angles) - set(JOINT_NAMES))
    if unknown:
        raise _fail(path, where, f"unknown joint names {unknown}; valid: {', '.join(JOINT_NAMES)}")
    try:
        q = np.array([float(angles.get(n, 0.0)) for n in JOINT_NAMES])
    except (TypeError, ValueError):
        raise _fail(path, where, "joint angles must be numbers (radians)") from None
    if not np.all(np.isfinite(q)):
        raise _fail(path, where, "joint angles must be finite")
    hand_d = g.get("hand", hand_default) or {}
    try:
        hand = HandParams(
            float(hand_d.get("length_m", HandParams.length_m)),
            float(hand_d.get("breadth_m", HandParams.breadth_m)),
            str(hand_d.get("side", HandParams.side)),  # type: ignore[arg-type]
        )
    except (TypeError, ValueError, AttributeError) as e:
        raise _fail(path, where, f'bad "hand": {e}') from None
    pts = []
    for k, c in enumerate(g.get("contacts") or []):
        pos = c.get("position") if isinstance(c, Mapping) else None
        try:
            p = np.asarray(pos, dtype=np.float64)
        except (TypeError, ValueError):
            p = np.zeros(0)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise _fail(path, f"{where} contact {k}", '"position" must be 3 finite numbers [m]')
        pts.append(p)
    quality = g.get("quality")
    Q = None
    if isinstance(quality, Mapping) and quality.get("Q") is not None:
        try:
            Q = float(quality["Q"])
        except (TypeError, ValueError):
            raise _fail(path, where, '"quality.Q" is not a number') from None
        if not math.isfinite(Q):
            Q = None
    rank = g.get("rank")
    rank = int(rank) if isinstance(rank, int | float) and not isinstance(rank, bool) else None
    sim = g.get("simulation")
    held = None
    if isinstance(sim, Mapping):  # graspmatch.simulate's result: held under gravity, of 6 directions
        held = ("sim error" if sim.get("error") else
                f"{'held' if sim.get('held') else 'not held'} {sim.get('held_directions', 0)}/6")
    return GraspToRender(
        index=index,
        rank=rank,
        pose=str(g.get("pose") or ""),
        Q=Q,
        T_object_hand=T,
        q=q,
        hand=hand,
        contacts_object=np.array(pts).reshape(-1, 3),
        object=_object_spec(path, where, g.get("object", default_object)),
        simulation=held,
    )


def read_grasps_for_render(path: str | Path) -> list[GraspToRender]:
    """Read a grasps file (or a single grasp file) into :class:`GraspToRender` records.

    Raises:
        InputFileError: the file is missing or not JSON.
        GraspFileError: the JSON does not hold grasps as described in the module doc.
    """
    path = Path(path)
    if not path.is_file():
        raise InputFileError(path, "no such grasps file")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise InputFileError(path, f"not a readable JSON file ({e})") from None
    if not isinstance(data, Mapping):
        raise GraspFileError(path, "top level must be a JSON object")
    if "T_object_hand" in data:
        return [_grasp(path, 1, data, data.get("object"), data.get("hand"))]
    grasps = data.get("grasps")
    if not isinstance(grasps, list):
        raise GraspFileError(
            path, 'neither a grasps file (a "grasps" list) nor a single grasp ("T_object_hand")'
        )
    if not grasps:
        raise GraspFileError(path, 'the "grasps" list is empty: nothing to render')
    return [
        _grasp(path, i + 1, g, data.get("object"), data.get("hand")) for i, g in enumerate(grasps)
    ]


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
        grasps: Annotated[
            Path, typer.Argument(help="grasps.json from synthesize, or one grasp file")
        ],
        out: Annotated[
            Path | None, typer.Option("--out", help="output folder (default: beside GRASPS.json)")
        ] = None,
        size: Annotated[
            str, typer.Option("--size", help="image size WIDTHxHEIGHT [px]")
        ] = "800x600",
    ) -> None:
        """Render each grasp (object, posed hand, contacts) as a shaded PNG, headless."""
        written = render_grasps_file(grasps, out, parse_size(size))
        for p in written:
            typer.echo(str(p))
