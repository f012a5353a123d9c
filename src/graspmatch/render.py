"""Headless, shaded renders of a grasp: the object, the posed hand and its contacts.

Rendering is real rasterisation with a z-buffer (OpenGL 3.3 through :mod:`moderngl`) on a
standalone EGL context, which on a machine without a GPU is Mesa's llvmpipe software renderer.
Nothing needs a display or a GPU.  Requirements: the PyPI package ``moderngl>=5.10`` and Mesa's
EGL (Debian: ``apt-get install -y libegl1 libgl1 libegl-mesa0 libgl1-mesa-dri``); without them
:class:`RenderBackendError` names what to install.

The picture
-----------
* Blinn-Phong shading with a key, a fill and a rim light fixed to the camera plus a hemisphere
  ambient term around the object's up axis; 2x supersampling for smooth edges.
* The hand is skin-coloured, the object a neutral grey-blue, contacts are 4 mm red spheres.
  Parts of a contact marker hidden behind geometry are drawn again, translucent, on top, so every
  contact shows even where a finger pad covers it.
* The viewpoint is chosen automatically (:func:`choose_view`): 90 views around the grasp (every
  20 deg of azimuth at elevations -30 to 60 deg) are rendered small into an id buffer, and the one
  showing the most contact markers and the most hand segments (each relative to the view that
  shows it best), then the most object, with a preference for 25 deg above the horizon, wins
  (:data:`VIEW_WEIGHTS`).  Views from the back of the hand lose because the contacts and the
  fingers' inner sides are hidden there.  The object's up axis is the image's up.
* The caption (e.g. ``#1 power-3  Q=0.412``) is drawn with Pillow.

All coordinates are in the object frame [m].
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
import trimesh
from PIL import Image, ImageDraw, ImageFont

from graspmatch.errors import GraspmatchError
from graspmatch.export.gltf import CONTACT_MARKER_RADIUS_M, CONTACT_RGBA, OBJECT_RGBA, SKIN_RGBA
from graspmatch.hand.model import FloatArray

#: Debian packages that provide a headless OpenGL (EGL + llvmpipe) context.
DEBIAN_GL_PACKAGES = ("libegl1", "libgl1", "libegl-mesa0", "libgl1-mesa-dri")

#: Vertical field of view of the camera [rad].
FOV_Y_RAD = np.deg2rad(28.0)
#: Fraction of the half-image the scene may fill when the camera distance is fitted.
FRAME_FILL = 0.88
#: Supersampling factor of the final render (2 = 4 samples per pixel).
SUPERSAMPLE = 2
#: Size [px] of the id-buffer renders used to choose the view.
PICK_SIZE = (200, 150)
#: Candidate view elevations above the object's horizontal plane [deg], and azimuth step [deg].
VIEW_ELEVATIONS_DEG = (-30.0, 0.0, 20.0, 40.0, 60.0)
VIEW_AZIMUTH_STEP_DEG = 20.0
#: Background gradient, top and bottom (sRGB 0-255).
BACKGROUND_TOP = (236, 238, 242)
BACKGROUND_BOTTOM = (252, 252, 253)


class RenderBackendError(GraspmatchError):
    """No headless OpenGL context can be made; the message says what to install."""


_VERTEX_SHADER = """
#version 330
uniform mat4 mvp;
in vec3 in_position;
in vec3 in_normal;
out vec3 v_position;
out vec3 v_normal;
void main() {
    v_position = in_position;
    v_normal = in_normal;
    gl_Position = mvp * vec4(in_position, 1.0);
}
"""

_SHADE_FRAGMENT = """
#version 330
uniform vec3 base_color;      // linear RGB
uniform vec3 eye;             // camera position, object frame
uniform vec3 up;              // object up axis (unit)
uniform vec3 light_key;       // unit directions toward the lights, object frame
uniform vec3 light_fill;
uniform vec3 light_rim;
uniform float shininess;
uniform float alpha;
in vec3 v_position;
in vec3 v_normal;
out vec4 frag;
void main() {
    vec3 n = normalize(v_normal);
    vec3 v = normalize(eye - v_position);
    if (!gl_FrontFacing) n = -n;          // meshes of unknown winding still shade
    if (dot(n, v) < 0.0) n = -n;
    float hemi = 0.5 + 0.5 * dot(n, up);
    vec3 ambient = mix(vec3(0.16, 0.15, 0.15), vec3(0.30, 0.31, 0.33), hemi);
    float dk = max(dot(n, light_key), 0.0);
    float df = max(dot(n, light_fill), 0.0);
    float dr = max(dot(n, light_rim), 0.0);
    vec3 h = normalize(light_key + v);
    float spec = pow(max(dot(n, h), 0.0), shininess) * step(0.0, dk);
    vec3 c = base_color * (ambient + 0.78 * dk + 0.30 * df + 0.22 * dr) + 0.16 * spec;
    frag = vec4(pow(clamp(c, 0.0, 1.0), vec3(1.0 / 2.2)), alpha);
}
"""

_ID_FRAGMENT = """
#version 330
uniform vec3 id_color;
in vec3 v_position;
in vec3 v_normal;
out vec4 frag;
void main() { frag = vec4(id_color, 1.0); }
"""


def _gl() -> tuple[Any, Any, Any]:
    """The standalone context and its two programs (made once per process, also after a fork)."""
    return _gl_for_process(os.getpid())


def context_made() -> bool:
    """Whether this process has made its OpenGL context (:func:`_gl`).  A process that holds
    one must not fork workers that render: Mesa's llvmpipe hangs in them."""
    return os.getpid() in _CONTEXT_PIDS


_CONTEXT_PIDS: set[int] = set()


@lru_cache(maxsize=1)
def _gl_for_process(pid: int) -> tuple[Any, Any, Any]:
    try:
        import moderngl
    except ImportError as e:
        raise RenderBackendError(
            "rendering needs the Python package moderngl: pip install 'moderngl>=5.10'"
        ) from e
    try:
        # moderngl's stub types **settings as dict values; backend is a str
        ctx = moderngl.create_standalone_context(backend="egl", require=330)  # type: ignore[arg-type]
    except Exception as e:
        raise RenderBackendError(
            f"cannot create a headless OpenGL 3.3 context through EGL ({e}); install Mesa's "
            f"EGL and software renderer: apt-get install -y {' '.join(DEBIAN_GL_PACKAGES)}"
        ) from e
    _CONTEXT_PIDS.add(pid)
    shade = ctx.program(vertex_shader=_VERTEX_SHADER, fragment_shader=_SHADE_FRAGMENT)
    ident = ctx.program(vertex_shader=_VERTEX_SHADER, fragment_shader=_ID_FRAGMENT)
    return ctx, shade, ident


def backend_available() -> tuple[bool, str]:
    """Whether a headless GL context can be made here, and why not if it cannot."""
    try:
        ctx, _, _ = _gl()
    except RenderBackendError as e:
        return False, str(e)
    return True, str(ctx.info.get("GL_RENDERER", "unknown"))


# ---------------------------------------------------------------------------------- geometry
@dataclass(frozen=True)
class _Part:
    """One draw call: triangles (k, 3, 3) and per-corner normals (k, 3, 3), object frame [m]."""

    kind: str  # "object", "hand" or "contact"
    index: int  # contact index for kind == "contact", else 0
    triangles: np.ndarray
    normals: np.ndarray
    name: str = ""


def _part(
    kind: str,
    mesh: trimesh.Trimesh,
    index: int = 0,
    crease_rad: float | None = None,
    name: str = "",
) -> _Part:
    if crease_rad is not None and len(mesh.faces) < 400_000:
        mesh = trimesh.graph.smooth_shade(mesh, angle=crease_rad, facet_minarea=None)
    v = np.asarray(mesh.vertices, dtype=np.float64)
    f = np.asarray(mesh.faces, dtype=np.int64)
    vn = np.asarray(mesh.vertex_normals, dtype=np.float64)
    return _Part(kind, index, v[f].astype("f4"), vn[f].astype("f4"), name)


def _parts(
    object_mesh: trimesh.Trimesh,
    hand_meshes: Mapping[str, trimesh.Trimesh],
    contacts: FloatArray,
    marker_radius: float,
) -> list[_Part]:
    parts = [_part("object", object_mesh, crease_rad=np.deg2rad(35.0))]
    parts += [_part("hand", m, name=k) for k, m in sorted(hand_meshes.items())]
    ball = trimesh.creation.icosphere(subdivisions=2, radius=marker_radius)
    for i, p in enumerate(contacts):
        m = ball.copy()
        m.apply_translation(p)
        parts.append(_part("contact", m, index=i))
    return parts


# ---------------------------------------------------------------------------------- camera
@dataclass(frozen=True)
class View:
    """A camera: position ``eye`` looking at ``target`` with ``up`` the image's up, object frame.

    Attributes:
        eye: (3,) camera position [m].
        target: (3,) point at the image centre [m].
        up: (3,) unit up direction.
        azimuth_deg, elevation_deg: the candidate direction it came from (for reports).
        score: the view-selection score (higher is better; 0 for a view given by hand).
    """

    eye: tuple[float, float, float]
    target: tuple[float, float, float]
    up: tuple[float, float, float]
    azimuth_deg: float = 0.0
    elevation_deg: float = 0.0
    score: float = 0.0


def _unit(v: FloatArray) -> FloatArray:
    n = float(np.linalg.norm(v))
    if not np.isfinite(n) or n < 1e-12:
        raise ValueError(f"cannot normalise vector {v}")
    return np.asarray(v, dtype=np.float64) / n


def up_in_object(up_world: FloatArray | Sequence[float]) -> FloatArray:
    """The world's up direction in object coordinates.

    Args:
        up_world: either (3,) the up direction already in object coordinates, or (3, 3)
            ``R_world_object``, in which case world +z is mapped into the object frame.
    """
    a = np.asarray(up_world, dtype=np.float64)
    if a.shape == (3, 3):
        return _unit(a.T @ np.array([0.0, 0.0, 1.0]))
    if a.shape == (3,):
        return _unit(a)
    raise ValueError(f"up_world must have shape (3,) or (3, 3), got {a.shape}")


def _basis(up: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Two unit vectors spanning the plane normal to ``up``."""
    helper = np.array([1.0, 0.0, 0.0]) if abs(up[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = _unit(helper - up * (helper @ up))
    return e1, np.cross(up, e1)


def _camera_axes(
    direction: FloatArray, up: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Right, up and back unit axes of a camera looking along ``-direction``."""
    back = _unit(direction)
    right = np.cross(up, back)
    if np.linalg.norm(right) < 1e-6:  # looking straight along up: any right will do
        right = _basis(back)[0]
    right = _unit(right)
    return right, np.cross(back, right), back


def _fit_view(
    direction: FloatArray, up: FloatArray, target: FloatArray, points: FloatArray, aspect: float
) -> tuple[FloatArray, float]:
    """Eye position so every point is inside the frame, and the scene's depth radius."""
    right, cam_up, back = _camera_axes(direction, up)
    d = points - target
    x, y, z = d @ right, d @ cam_up, d @ back
    ty = np.tan(FOV_Y_RAD / 2) * FRAME_FILL
    tx = ty * aspect
    dist = float(np.max(np.concatenate([z + np.abs(x) / tx, z + np.abs(y) / ty])))
    radius = float(np.max(np.linalg.norm(d, axis=1)))
    dist = max(dist, 1e-3)
    return target + back * dist, radius


def _look_at(view: View, aspect: float, radius: float) -> FloatArray:
    """(4, 4) projection @ view matrix (column vectors), float32."""
    eye, target, up = (np.asarray(a, dtype=np.float64) for a in (view.eye, view.target, view.up))
    right, cam_up, back = _camera_axes(eye - target, up)
    V = np.eye(4)
    V[0, :3], V[1, :3], V[2, :3] = right, cam_up, back
    V[:3, 3] = -V[:3, :3] @ eye
    dist = float(np.linalg.norm(eye - target))
    near = max(dist - 1.5 * radius, 1e-3 * dist, 1e-4)
    far = dist + 1.5 * radius
    f = 1.0 / np.tan(FOV_Y_RAD / 2)
    P = np.zeros((4, 4))
    P[0, 0] = f / aspect
    P[1, 1] = f
    P[2, 2] = (far + near) / (near - far)
    P[2, 3] = 2 * far * near / (near - far)
    P[3, 2] = -1.0
    return P @ V


# ---------------------------------------------------------------------------------- GL passes
class _Frame:
    """Off-screen colour + depth framebuffer of a given size, with the parts uploaded once."""

    def __init__(self, parts: list[_Part], size: tuple[int, int]) -> None:
        self.ctx, self.shade, self.ident = _gl()
        self.size = size
        self._color = self.ctx.renderbuffer(size, 4)
        self._depth = self.ctx.depth_renderbuffer(size)
        self.fbo = self.ctx.framebuffer(
            color_attachments=[self._color], depth_attachment=self._depth
        )
        self.parts = parts
        self._buffers = []
        self._vaos: dict[str, list[Any]] = {"shade": [], "ident": []}
        for p in parts:
            data = np.concatenate([p.triangles.reshape(-1, 3), p.normals.reshape(-1, 3)], axis=1)
            vbo = self.ctx.buffer(np.ascontiguousarray(data, dtype="f4").tobytes())
            self._buffers.append(vbo)
            self._vaos["shade"].append(
                self.ctx.vertex_array(self.shade, [(vbo, "3f 3f", "in_position", "in_normal")])
            )
            self._vaos["ident"].append(
                self.ctx.vertex_array(self.ident, [(vbo, "3f 3x4", "in_position")])
            )

    def release(self) -> None:
        for vaos in self._vaos.values():
            for vao in vaos:
                vao.release()
        for b in self._buffers:
            b.release()
        self.fbo.release()
        self._color.release()
        self._depth.release()

    def _begin(self, mvp: FloatArray) -> None:
        import moderngl

        self.fbo.use()
        self.ctx.viewport = (0, 0, *self.size)
        self.fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
        self.ctx.enable(moderngl.DEPTH_TEST)
        self.ctx.disable(moderngl.CULL_FACE)
        self.ctx.disable(moderngl.BLEND)
        self.ctx.depth_func = "<="
        m = mvp.T.astype("f4").tobytes()  # GLSL matrices are column-major
        self.shade["mvp"].write(m)
        self.ident["mvp"].write(m)

    def _read(self) -> np.ndarray:
        raw = self.fbo.read(components=4, dtype="f1")
        img = np.frombuffer(raw, dtype=np.uint8).reshape(self.size[1], self.size[0], 4)
        return img[::-1].copy()

    def ids(self, mvp: FloatArray) -> np.ndarray:
        """(h, w) id image: 0 background, 1 + k where part k is visible."""
        self._begin(mvp)
        for k, (_, vao) in enumerate(zip(self.parts, self._vaos["ident"], strict=True)):
            code = 1 + k
            self.ident["id_color"].value = ((code % 256) / 255.0, (code // 256) / 255.0, 0.0)
            vao.render()
        img = self._read().astype(np.int64)
        return np.where(img[..., 3] > 0, img[..., 0] + 256 * img[..., 1], 0)

    def shaded(self, mvp: FloatArray, view: View) -> np.ndarray:
        """(h, w, 4) RGBA uint8 shaded image; alpha 0 on the background."""
        import moderngl

        self._begin(mvp)
        eye = np.asarray(view.eye, dtype=np.float64)
        target = np.asarray(view.target, dtype=np.float64)
        up = np.asarray(view.up, dtype=np.float64)
        right, cam_up, back = _camera_axes(eye - target, up)
        lights = {
            "light_key": _unit(0.55 * back - 0.45 * right + 0.70 * cam_up),
            "light_fill": _unit(0.70 * back + 0.60 * right - 0.10 * cam_up),
            "light_rim": _unit(-0.80 * back + 0.30 * right + 0.50 * cam_up),
        }
        self.shade["eye"].value = tuple(eye)
        self.shade["up"].value = tuple(up)
        for k, v in lights.items():
            self.shade[k].value = tuple(v)
        colours = {
            "object": (_linear(OBJECT_RGBA), 24.0),
            "hand": (_linear(SKIN_RGBA), 16.0),
            "contact": (_linear(CONTACT_RGBA), 40.0),
        }
        self.shade["alpha"].value = 1.0
        for p, vao in zip(self.parts, self._vaos["shade"], strict=True):
            col, shin = colours[p.kind]
            self.shade["base_color"].value = col
            self.shade["shininess"].value = shin
            vao.render()
        # contacts hidden behind geometry: drawn again, translucent, where they are occluded
        self.ctx.enable(moderngl.BLEND)
        self.ctx.blend_func = moderngl.SRC_ALPHA, moderngl.ONE_MINUS_SRC_ALPHA
        self.ctx.depth_func = ">"
        self.fbo.depth_mask = False
        self.shade["alpha"].value = 0.45
        col, shin = colours["contact"]
        self.shade["base_color"].value = col
        self.shade["shininess"].value = shin
        for p, vao in zip(self.parts, self._vaos["shade"], strict=True):
            if p.kind == "contact":
                vao.render()
        self.fbo.depth_mask = True
        self.ctx.disable(moderngl.BLEND)
        self.ctx.depth_func = "<="
        return self._read()


def _linear(rgba: tuple[float, float, float, float]) -> tuple[float, float, float]:
    """sRGB base colour -> linear RGB for the shader (which re-encodes to sRGB)."""
    r, g, b = (float(c) ** 2.2 for c in rgba[:3])
    return (r, g, b)


# ---------------------------------------------------------------------------------- views
def _candidate_directions(up: FloatArray) -> list[tuple[float, float, FloatArray]]:
    e1, e2 = _basis(up)
    out = []
    for el in VIEW_ELEVATIONS_DEG:
        for az in np.arange(0.0, 360.0, VIEW_AZIMUTH_STEP_DEG):
            a, b = np.deg2rad(az), np.deg2rad(el)
            d = np.cos(b) * (np.cos(a) * e1 + np.sin(a) * e2) + np.sin(b) * up
            out.append((float(az), float(el), d))
    return out


def _scene_points(parts: list[_Part]) -> FloatArray:
    pts = np.concatenate([p.triangles.reshape(-1, 3) for p in parts]).astype(np.float64)
    try:
        return np.asarray(trimesh.convex.convex_hull(pts).vertices)
    except Exception:  # degenerate (flat) scene: use the points themselves
        return pts


def _target(parts: list[_Part]) -> FloatArray:
    """Point the camera looks at: between the hand's centre and the whole scene's centre."""
    allp = np.concatenate([p.triangles.reshape(-1, 3) for p in parts]).astype(np.float64)
    scene_c = 0.5 * (allp.min(axis=0) + allp.max(axis=0))
    hand = [p.triangles.reshape(-1, 3) for p in parts if p.kind == "hand"]
    if not hand:
        return scene_c
    hp = np.concatenate(hand).astype(np.float64)
    return 0.5 * scene_c + 0.5 * (0.5 * (hp.min(axis=0) + hp.max(axis=0)))


#: Weights of the view score: share of contacts seen, share of the hand's segments seen, share
#: of the object seen, and the penalty per radian away from the preferred elevation (ours).
VIEW_WEIGHTS = {"contacts": 1.0, "hand": 1.0, "object": 0.25, "elevation": 0.3}
#: Preferred elevation of the camera above the object's horizontal plane [deg].
PREFERRED_ELEVATION_DEG = 25.0
#: Visible pixels of a contact marker (in the small id render) that count as fully seen.
CONTACT_SEEN_PX = 6.0


def _vec3(a: FloatArray) -> tuple[float, float, float]:
    """A (3,) array as a tuple of three Python floats."""
    x, y, z = map(float, a)
    return x, y, z


def _score_views(parts: list[_Part], up: FloatArray, aspect: float) -> list[View]:
    """Every candidate view with its score (see :data:`VIEW_WEIGHTS`)."""
    target = _target(parts)
    points = _scene_points(parts)
    w = PICK_SIZE[0]
    frame = _Frame(parts, (w, max(round(w / aspect), 8)))
    views, counts = [], []
    try:
        for az, el, d in _candidate_directions(up):
            eye, radius = _fit_view(d, up, target, points, aspect)
            v = View(
                _vec3(eye), _vec3(target), _vec3(up), az, el
            )
            ids = frame.ids(_look_at(v, aspect, radius))
            views.append(v)
            counts.append(np.bincount(ids.ravel(), minlength=len(parts) + 1)[1:])
    finally:
        frame.release()
    px = np.array(counts, dtype=np.float64)  # (views, parts) visible pixels
    kinds = np.array([p.kind for p in parts])
    # each part's visibility relative to the view that shows it best
    rel = px / np.maximum(px.max(axis=0, keepdims=True), 1.0)
    hand = rel[:, kinds == "hand"].mean(axis=1) if np.any(kinds == "hand") else 0.0
    obj = rel[:, kinds == "object"].mean(axis=1)
    c = px[:, kinds == "contact"]
    seen = np.minimum(c / CONTACT_SEEN_PX, 1.0).mean(axis=1) if c.shape[1] else 0.0
    el_rad = np.deg2rad([v.elevation_deg for v in views])
    W = VIEW_WEIGHTS
    score = (
        W["contacts"] * seen
        + W["hand"] * hand
        + W["object"] * obj
        - W["elevation"] * np.abs(el_rad - np.deg2rad(PREFERRED_ELEVATION_DEG))
    )
    return [
        View(v.eye, v.target, v.up, v.azimuth_deg, v.elevation_deg, round(float(sc), 6))
        for v, sc in zip(views, score, strict=True)
    ]


def choose_view(
    object_mesh: trimesh.Trimesh,
    hand_meshes: Mapping[str, trimesh.Trimesh],
    contact_points: FloatArray | None = None,
    up_world: FloatArray | Sequence[float] = (0.0, 0.0, 1.0),
    size: tuple[int, int] = (800, 600),
) -> View:
    """The candidate view that shows the most contacts and the most hand (see module doc).

    Args:
        object_mesh, hand_meshes, contact_points: the scene, object frame [m].
        up_world: (3,) up in object coordinates or (3, 3) ``R_world_object``.
        size: output (width, height) [px] (its aspect ratio is used).
    """
    up = up_in_object(up_world)
    contacts = _contacts_array(contact_points)
    parts = _parts(object_mesh, hand_meshes, contacts, CONTACT_MARKER_RADIUS_M)
    return _best(_score_views(parts, up, size[0] / size[1]))


def _best(views: list[View]) -> View:
    """Highest score; ties go to the first candidate (deterministic)."""
    return views[int(np.argmax([v.score for v in views]))]


def _contacts_array(contact_points: FloatArray | None) -> FloatArray:
    if contact_points is None:
        return np.zeros((0, 3))
    c = np.asarray(contact_points, dtype=np.float64).reshape(-1, 3)
    return c[np.all(np.isfinite(c), axis=1)]


# ---------------------------------------------------------------------------------- image
def _background(w: int, h: int) -> np.ndarray:
    t = np.linspace(0.0, 1.0, h)[:, None, None]
    top, bot = np.array(BACKGROUND_TOP, float), np.array(BACKGROUND_BOTTOM, float)
    return np.broadcast_to((1 - t) * top + t * bot, (h, w, 3)).astype(np.float64)


def _font(px: int) -> ImageFont.ImageFont | ImageFont.FreeTypeFont:
    try:
        return ImageFont.load_default(size=px)
    except TypeError:  # Pillow < 10.1: bitmap font only
        return ImageFont.load_default()


#: Width [supersampled px] and darkening of the outlines drawn where parts meet or end.
OUTLINE_PX = 2
OUTLINE_SHADE = 0.45


def _outline(rgba: np.ndarray, ids: np.ndarray, parts: list[_Part]) -> np.ndarray:
    """Darken pixels where one part meets another or the background.

    Parts are the object, the palm and each digit (its segments together, so the overlapping
    capsule ends at a joint draw no line); contact markers get no outline.  Makes overlapping
    fingers of one colour readable.
    """
    groups: dict[str, int] = {}
    group = [0]
    for p in parts:
        key = p.kind if p.kind != "hand" else p.name.removeprefix("hand_").split("_")[0]
        group.append(groups.setdefault(key, len(groups) + 1))
    is_contact = np.array([False] + [p.kind == "contact" for p in parts])
    lab = np.where(is_contact[ids], -1, np.asarray(group)[ids])
    edge = np.zeros(ids.shape, dtype=bool)
    edge[:, :-1] |= lab[:, :-1] != lab[:, 1:]
    edge[:-1, :] |= lab[:-1, :] != lab[1:, :]
    for _ in range(OUTLINE_PX - 1):
        grown = edge.copy()
        grown[:, 1:] |= edge[:, :-1]
        grown[1:, :] |= edge[:-1, :]
        edge = grown
    edge &= (ids > 0) & ~is_contact[ids]
    out = rgba.copy()
    out[edge, :3] = (out[edge, :3] * OUTLINE_SHADE).astype(np.uint8)
    return out


def _draw_caption(img: Image.Image, caption: str) -> None:
    if not caption:
        return
    draw = ImageDraw.Draw(img, "RGBA")
    h = img.size[1]
    font = _font(max(12, round(h * 0.042)))
    pad = max(6, h // 60)
    box = draw.textbbox((0, 0), caption, font=font)
    tw, th = box[2] - box[0], box[3] - box[1]
    x0, y0 = pad, h - th - 3 * pad
    draw.rectangle(
        (x0 - pad // 2, y0 - pad // 2, x0 + tw + pad, y0 + th + 1.5 * pad),
        fill=(255, 255, 255, 200),
    )
    draw.text(
        (x0 - box[0] + pad // 4, y0 - box[1] + pad // 2), caption, fill=(20, 20, 24, 255), font=font
    )


def render_grasp_image(
    object_mesh: trimesh.Trimesh,
    hand_meshes: Mapping[str, trimesh.Trimesh],
    contact_points: FloatArray | None = None,
    caption: str = "",
    up_world: FloatArray | Sequence[float] = (0.0, 0.0, 1.0),
    size: tuple[int, int] = (800, 600),
    *,
    view: View | None = None,
) -> tuple[np.ndarray, View]:
    """Render a grasp into an array.

    Args:
        object_mesh: the object, object frame [m].
        hand_meshes: posed hand segment meshes, object frame [m] (from
            :func:`graspmatch.hand.geometry.posed_meshes`).
        contact_points: optional (m, 3) contact positions, object frame [m].
        caption: text drawn in the lower left corner (empty for none).
        up_world: (3,) world up in object coordinates, or (3, 3) ``R_world_object``.
        size: (width, height) [px].
        view: a fixed camera; chosen by :func:`choose_view` when None.

    Returns:
        ``(image, view)``: (height, width, 3) uint8 sRGB image and the camera used.
    """
    w, h = int(size[0]), int(size[1])
    if w < 16 or h < 16 or w > 8192 or h > 8192:
        raise ValueError(f"image size {w}x{h} px is outside 16..8192")
    up = up_in_object(up_world)
    contacts = _contacts_array(contact_points)
    parts = _parts(object_mesh, hand_meshes, contacts, CONTACT_MARKER_RADIUS_M)
    aspect = w / h
    if view is None:
        view = _best(_score_views(parts, up, aspect))
    points = _scene_points(parts)
    radius = float(np.max(np.linalg.norm(points - np.asarray(view.target), axis=1)))
    frame = _Frame(parts, (w * SUPERSAMPLE, h * SUPERSAMPLE))
    mvp = _look_at(view, aspect, radius)
    try:
        ids = frame.ids(mvp)
        rgba = frame.shaded(mvp, view)
    finally:
        frame.release()
    rgba = _outline(rgba, ids, parts)
    img = Image.fromarray(rgba, "RGBA")
    if SUPERSAMPLE > 1:
        img = img.reduce(SUPERSAMPLE)
    arr = np.asarray(img, dtype=np.float64)
    a = arr[..., 3:4] / 255.0
    out = arr[..., :3] * a + _background(w, h) * (1 - a)
    pil = Image.fromarray(np.clip(np.rint(out), 0, 255).astype(np.uint8), "RGB")
    _draw_caption(pil, caption)
    return np.asarray(pil), view


def render_grasp_png(
    path: str | Path,
    object_mesh: trimesh.Trimesh,
    hand_meshes: Mapping[str, trimesh.Trimesh],
    contact_points: FloatArray | None = None,
    caption: str = "",
    up_world: FloatArray | Sequence[float] = (0.0, 0.0, 1.0),
    size: tuple[int, int] = (800, 600),
    *,
    view: View | None = None,
) -> Path:
    """Render a grasp (see :func:`render_grasp_image`) and write it as a PNG file.

    Returns:
        The path written.
    """
    img, _ = render_grasp_image(
        object_mesh,
        hand_meshes,
        contact_points,
        caption,
        up_world,
        size,
        view=view,
    )
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(img, "RGB").save(path, format="PNG")
    return path


__all__ = [
    "DEBIAN_GL_PACKAGES",
    "RenderBackendError",
    "View",
    "backend_available",
    "choose_view",
    "render_grasp_image",
    "render_grasp_png",
    "up_in_object",
]
