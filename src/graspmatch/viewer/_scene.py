"""The 3-D scene of one result folder, built with viser's scene API (served and exported alike).

Scene tree (object frame, metres; viser's world up is set to the object's up axis)::

    /object              the object mesh (the GLB's ``object`` node)
    /region              the region's faces, drawn over the object (absent without a region)
    /hand/gNN            the posed hand of grasp NN (the GLB's ``hand*`` nodes, one mesh); when the
                         GLB holds the skinned hand and its ``reach_and_grasp`` animation, a viser
                         skinned mesh whose bones the clip poses (:mod:`graspmatch.viewer._clip`)
    /contacts/gNN        achieved contacts (red) and missed ones (orange), from grasps.json
    /normals/gNN         surface normals at the contacts, 40 mm arrows
    /labels/gNN          "#rank pose  Q  held 6/6" beside the grasp

A *layer* (``hand``, ``contacts``, ``normals``, ``labels``, ``region``) is shown or hidden by its
parent node; a grasp by its ``gNN`` nodes.  Exactly one grasp is visible at a time.  The clip
time (:meth:`ResultScene.pose_clip`) poses the shown grasp's animated hand: None is the final
grasp (the GLB's static pose), 0 the open hand 15 cm back.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from graspmatch.viewer._clip import HandClip, matrix_wxyz, read_clip
from graspmatch.viewer._folder import ResultFolder

#: sRGB 0-255 colours (near the GLB's base colours; the skin a little warmer to read under viser's lights).
SKIN_RGB = (235, 180, 145)
OBJECT_RGB = (203, 210, 221)
REGION_RGB = (53, 181, 106)
ACHIEVED_RGB = (230, 20, 20)
MISSED_RGB = (255, 159, 26)
NORMAL_RGB = (160, 0, 0)

#: Drawn length of a surface normal [m].
NORMAL_LENGTH_M = 0.04
#: Radius of a contact marker [m] (same as graspmatch.export.gltf.CONTACT_MARKER_RADIUS_M).
MARKER_RADIUS_M = 0.004
#: Auto view: turned this far about up from the hand's side, raised this far above horizontal [deg].
VIEW_AZIMUTH_DEG = 50.0
VIEW_ELEVATION_DEG = 25.0
#: Vertical field of view of the camera [deg].
FOV_DEG = 40.0

#: The layers a user can show or hide.
LAYERS = ("hand", "contacts", "normals", "labels", "region")


def node_name(rank: int) -> str:
    """The per-grasp node name: ``g01``, ``g02``, ..."""
    return f"g{rank:02d}"


def up_vector(up: str | None) -> np.ndarray:
    """(3,) unit vector of an up-axis string such as ``"+z"`` or ``"-y"`` (default +z)."""
    s = str(up or "+z").strip()
    v = np.zeros(3)
    if len(s) == 2 and s[0] in "+-" and s[1] in "xyz":
        v["xyz".index(s[1])] = -1.0 if s[0] == "-" else 1.0
    else:
        v[2] = 1.0
    return v


def _fmt(x: Any, digits: int = 3) -> str:
    if x is None:
        return "-"
    if isinstance(x, str):
        return "inf" if x == "Infinity" else x
    if not math.isfinite(float(x)):
        return "inf" if x > 0 else "-inf"
    return f"{float(x):.{digits}g}"


def held_text(g: dict[str, Any]) -> str | None:
    """``held 6/6`` / ``not held 2/6`` / ``sim. error`` from the grasp's ``simulation`` section
    (``synthesize --simulate``), None without one.  Held: the object stays in the hand under
    gravity along world -z; n/6: the gravity directions (of +-x, +-y, +-z) it stays under."""
    s = g.get("simulation")
    if not isinstance(s, dict):
        return None
    if s.get("error"):
        return "sim. error"
    return f"{'held' if s.get('held') else 'not held'} {int(s.get('held_directions', 0))}/6"


def grasp_label(g: dict[str, Any]) -> str:
    """``#1 mug  Q 0.123  4/5 contacts`` (and ``  held 6/6`` when simulated)."""
    q = (g.get("quality") or {}).get("Q")
    text = f"#{g['rank']} {g['pose']}  Q {_fmt(q)}  {g.get('contacts_achieved')}/{g.get('contacts_desired')} contacts"
    held = held_text(g)
    return f"{text}  {held}" if held else text


@dataclass(frozen=True)
class CameraPose:
    """A camera looking at a grasp: position and target in the object frame [m], up (3,)."""

    position: np.ndarray
    look_at: np.ndarray
    up: np.ndarray


def frame_grasp(
    object_vertices: np.ndarray, hand_vertices: np.ndarray, up: np.ndarray, aspect: float = 1.6
) -> CameraPose:
    """A 3/4 view of a grasp whose bounding sphere fills the view.

    The camera is turned :data:`VIEW_AZIMUTH_DEG` about ``up`` from the side the hand is on and
    raised :data:`VIEW_ELEVATION_DEG`.

    Args:
        object_vertices: (n, 3) object points [m].
        hand_vertices: (m, 3) hand points [m].
        up: (3,) unit up vector.
        aspect: width / height of the view.
    """
    pts = np.vstack([object_vertices, hand_vertices])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    center = 0.5 * (lo + hi)
    radius = float(np.linalg.norm(hi - lo)) / 2 or 0.1
    side = hand_vertices.mean(axis=0) - object_vertices.mean(axis=0)
    side = side - side.dot(up) * up
    if np.linalg.norm(side) < 1e-9:
        side = np.cross(up, [1.0, 0.0, 0.0] if abs(up[0]) < 0.9 else [0.0, 1.0, 0.0])
    side = side / np.linalg.norm(side)
    a = math.radians(VIEW_AZIMUTH_DEG)
    side = side * math.cos(a) + np.cross(up, side) * math.sin(a)  # rotate about up
    e = math.radians(VIEW_ELEVATION_DEG)
    direction = side * math.cos(e) + up * math.sin(e)
    vfov = math.radians(FOV_DEG)
    hfov = 2 * math.atan(math.tan(vfov / 2) * aspect)
    dist = 1.1 * radius / math.sin(min(vfov, hfov) / 2)
    return CameraPose(center + dist * direction, center, up)


@dataclass
class ResultScene:
    """The scene of one result folder on a viser server (see the module docstring).

    Attributes:
        folder: the result folder.
        ranks: ranks of the grasps, best first.
        shown: the rank on screen.
        camera: the camera framing the best grasp.
        region_note: why there is no region layer (None when there is one).
    """

    folder: ResultFolder
    ranks: list[int] = field(default_factory=list)
    shown: int | None = None
    camera: CameraPose | None = None
    cameras: dict[int, CameraPose] = field(default_factory=dict)
    region_note: str | None = None
    clips: dict[int, HandClip] = field(default_factory=dict)
    clip_time: float | None = None
    clip_notes: dict[int, str] = field(default_factory=dict)
    _server: Any = None
    _layers: dict[str, Any] = field(default_factory=dict)
    _grasp_nodes: dict[int, list[Any]] = field(default_factory=dict)

    @classmethod
    def build(cls, server: Any, folder: ResultFolder) -> ResultScene:
        """Add the folder's object, region and every ranked grasp to ``server.scene``."""
        from graspmatch.export.gltf import read_glb_nodes

        self = cls(folder)
        self._server = server
        scene = server.scene
        data = folder.data
        up = up_vector((data.get("object") or {}).get("up"))
        scene.set_up_direction(tuple(float(x) for x in up))
        scene.configure_environment_map(None)  # lit by the lights below only: no HDRI glare
        scene.configure_default_lights(enabled=True, cast_shadow=False)
        scene.add_light_hemisphere(
            "/lights/sky", sky_color=(255, 255, 255), ground_color=(120, 125, 135), intensity=1.2
        )
        scene.add_light_ambient("/lights/ambient", intensity=0.5)
        grasps = data["grasps"]
        object_mesh = None
        for name in LAYERS:
            if name != "region":
                self._layers[name] = scene.add_frame(f"/{name}", show_axes=False)
        hand_points: dict[int, np.ndarray] = {}
        for g in grasps:
            rank = int(g["rank"])
            self.ranks.append(rank)
            nodes = read_glb_nodes(folder.root / g["glb"])
            if object_mesh is None:
                object_mesh = nodes["object"]
                scene.add_mesh_simple(
                    "/object",
                    np.asarray(object_mesh.vertices, np.float32),
                    np.asarray(object_mesh.faces, np.uint32),
                    color=OBJECT_RGB,
                    side="double",
                    cast_shadow=False,
                    receive_shadow=False,
                )
            hand_parts = [m for k, m in nodes.items() if k.startswith("hand")]
            verts, faces, off = [], [], 0
            for m in hand_parts:
                verts.append(np.asarray(m.vertices))
                faces.append(np.asarray(m.faces) + off)
                off += len(m.vertices)
            hv = np.vstack(verts)
            hand_points[rank] = hv
            tag = node_name(rank)
            clip = None
            try:
                clip = read_clip(folder.root / g["glb"])
            except (ValueError, KeyError, IndexError) as e:
                self.clip_notes[rank] = f"its animation cannot be played ({e})"
            if clip is not None:
                hand = scene.add_mesh_skinned(
                    f"/hand/{tag}",
                    clip.vertices.astype(np.float32),
                    clip.faces.astype(np.uint32),
                    bone_wxyzs=matrix_wxyz(clip.bind[:, :3, :3]),
                    bone_positions=clip.bind[:, :3, 3],
                    skin_weights=clip.weights.astype(np.float32),
                    color=SKIN_RGB,
                    cast_shadow=False,
                    receive_shadow=False,
                )
                self.clips[rank] = clip
                self._pose_bones(hand, clip, None)
            else:
                hand = scene.add_mesh_simple(
                    f"/hand/{tag}",
                    hv.astype(np.float32),
                    np.vstack(faces).astype(np.uint32),
                    color=SKIN_RGB,
                    cast_shadow=False,
                    receive_shadow=False,
                )
            made = [hand]
            made.append(scene.add_frame(f"/contacts/{tag}", show_axes=False))
            tips, colors = [], []
            for c in g.get("contacts") or []:
                p = np.asarray(c["position"], float)
                scene.add_icosphere(
                    f"/contacts/{tag}/{c['name']}",
                    radius=MARKER_RADIUS_M,
                    color=ACHIEVED_RGB if c.get("achieved") else MISSED_RGB,
                    position=tuple(p),
                    cast_shadow=False,
                    receive_shadow=False,
                )
                n = np.asarray(c.get("normal") or [0, 0, 0], float)
                if np.linalg.norm(n) > 0:
                    tips.append([p, p + NORMAL_LENGTH_M * n / np.linalg.norm(n)])
                    colors.append(NORMAL_RGB if c.get("achieved") else MISSED_RGB)
            if tips:
                made.append(
                    scene.add_arrows(
                        f"/normals/{tag}",
                        np.asarray(tips, np.float32),
                        np.asarray(colors, np.uint8),
                        shaft_radius=0.001,
                        head_radius=0.0025,
                        head_length=0.008,
                    )
                )
            top = hv[np.argmax(hv @ up)]
            made.append(scene.add_label(f"/labels/{tag}", grasp_label(g), position=tuple(top + 0.01 * up)))
            self._grasp_nodes[rank] = made
        assert object_mesh is not None and hand_points  # load_result_folder requires a grasp
        self._add_region(scene, object_mesh)
        obj_v = np.asarray(object_mesh.vertices)
        self.cameras = {r: frame_grasp(obj_v, hv, up) for r, hv in hand_points.items()}
        self.camera = self.cameras[self.ranks[0]]
        cam = server.initial_camera
        cam.fov = math.radians(FOV_DEG)
        cam.position = tuple(self.camera.position)
        cam.look_at = tuple(self.camera.look_at)
        cam.up = tuple(self.camera.up)
        span = float(np.linalg.norm(self.camera.position - self.camera.look_at))
        cam.near = span / 100
        cam.far = span * 100
        self.show(self.ranks[0])
        self.set_layer("normals", False)
        return self

    def _add_region(self, scene: Any, object_mesh: Any) -> None:
        reg = self.folder.region
        if reg is None:
            self.region_note = "no region: the whole object"
            return
        if reg.get("error"):
            self.region_note = f"region not shown: {reg['error']}"
            return
        faces = np.asarray(reg["faces"], dtype=np.int64)
        if reg.get("n_faces") != len(object_mesh.faces):
            self.region_note = (
                f"region not shown: its faces refer to {reg.get('n_faces')} triangles, "
                f"the object has {len(object_mesh.faces)}"
            )
            return
        sub = object_mesh.faces[faces]
        used, inverse = np.unique(sub.ravel(), return_inverse=True)
        verts = np.asarray(object_mesh.vertices)[used]
        # lifted 0.3 mm along the vertex normals so it draws over the object
        normals = np.asarray(object_mesh.vertex_normals)[used]
        self._layers["region"] = scene.add_mesh_simple(
            "/region",
            (verts + 3e-4 * normals).astype(np.float32),
            inverse.reshape(-1, 3).astype(np.uint32),
            color=REGION_RGB,
            side="double",
            cast_shadow=False,
            receive_shadow=False,
        )

    @property
    def has_region(self) -> bool:
        return "region" in self._layers

    def show(self, rank: int) -> None:
        """Show grasp ``rank`` (and hide the others)."""
        if rank not in self._grasp_nodes:
            raise KeyError(f"no ranked grasp #{rank}")
        for r, nodes in self._grasp_nodes.items():
            if r != rank:
                for h in nodes:
                    h.visible = False
        for h in self._grasp_nodes[rank]:
            h.visible = True
        self.shown = rank
        self.camera = self.cameras.get(rank, self.camera)  # the view that frames it
        if rank in self.clips and self.clip_time is not None:
            self.pose_clip(self.clip_time)

    @staticmethod
    def _pose_bones(handle: Any, clip: HandClip, t: float | None) -> None:
        G = clip.joint_transforms(t)
        for bone, q, p in zip(handle.bones, matrix_wxyz(G[:, :3, :3]), G[:, :3, 3], strict=True):
            bone.wxyz = q
            bone.position = p

    def pose_clip(self, t: float | None) -> None:
        """Pose the shown grasp's animated hand at clip time ``t`` [s] (None: the final grasp);
        the time is kept for the grasps shown next.  No effect on a grasp without a clip."""
        self.clip_time = None if t is None else float(t)
        rank = self.shown
        if rank in self.clips:
            hand = self._grasp_nodes[rank][0]
            if self._server is not None:
                with self._server.atomic():
                    self._pose_bones(hand, self.clips[rank], self.clip_time)
            else:
                self._pose_bones(hand, self.clips[rank], self.clip_time)

    @property
    def clip_duration(self) -> float:
        """The longest clip [s] (0 without any)."""
        return max((c.duration for c in self.clips.values()), default=0.0)

    def set_layer(self, layer: str, visible: bool) -> None:
        """Show or hide one of :data:`LAYERS` (a missing region layer is ignored)."""
        if layer not in LAYERS:
            raise KeyError(f"no layer {layer!r}; layers are {', '.join(LAYERS)}")
        if layer in self._layers:
            self._layers[layer].visible = bool(visible)

    def grasp(self, rank: int) -> dict[str, Any]:
        return next(g for g in self.folder.data["grasps"] if int(g["rank"]) == rank)
