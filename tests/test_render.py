"""Headless renders: size, content, colours, contacts, z-buffer, determinism, view, CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh
from PIL import Image

from graspmatch.errors import GraspFileError, InputFileError, MeshError, OptionError
from graspmatch.hand.geometry import posed_meshes
from graspmatch.hand.model import JOINT_NAMES, HandModel, HandParams
from graspmatch.render import (
    View,
    backend_available,
    choose_view,
    render_grasp_image,
    render_grasp_png,
    up_in_object,
)

_OK, _WHY = backend_available()
needs_gl = pytest.mark.skipif(
    not _OK, reason=f"headless OpenGL (moderngl + Mesa EGL) unavailable: {_WHY}"
)

RADIUS = 0.035  # cylinder radius [m]
SIZE = (320, 240)


def _power_grasp() -> tuple[HandModel, np.ndarray, np.ndarray]:
    """A power grasp around a vertical cylinder: object z = hand z (radial), palm toward it."""
    hand = HandModel()
    deg = {
        f"{f}_{j}": a
        for f in ("index", "middle", "ring", "little")
        for j, a in (("mcp_flex", 55), ("pip_flex", 75), ("dip_flex", 40))
    }
    deg |= {"thumb_cmc_flex": 5, "thumb_mcp_flex": 30, "thumb_ip_flex": 30}
    q = hand.angles_from_dict({k: np.deg2rad(v) for k, v in deg.items()})
    T = np.eye(4)
    T[:3, 3] = -np.array([0.30 * hand.params.length_m, 0.018 + RADIUS, 0.0])
    return hand, q, T


@pytest.fixture(scope="module")
def scene():
    hand, q, T = _power_grasp()
    cyl = trimesh.creation.cylinder(radius=RADIUS, height=0.12, sections=48)
    meshes = posed_meshes(hand, q, T)
    cp = hand.contact_positions(q) @ T[:3, :3].T + T[:3, 3]
    near = np.abs(np.linalg.norm(cp[:, :2], axis=1) - RADIUS) < 0.006
    return cyl, meshes, cp[near], T


def _classes(img: np.ndarray) -> dict[str, np.ndarray]:
    """Masks of skin-, object- (grey-blue) and contact-red pixels."""
    r, g, b = (img[..., i].astype(int) for i in range(3))
    return {
        "skin": (r - b > 35) & (g > 0.55 * r) & (r > 90),
        "object": (b - r > 8) & (b < 235) & (b > 40),
        "red": (r > 120) & (g < 0.6 * r) & (b < 0.6 * r) & (r - g > 60),
    }


@needs_gl
def test_png_size_and_content(scene, tmp_path):
    cyl, meshes, cp, _ = scene
    out = render_grasp_png(tmp_path / "a" / "g.png", cyl, meshes, cp, "#1 test  Q=0.5", size=SIZE)
    img = np.asarray(Image.open(out).convert("RGB"))
    assert img.shape == (SIZE[1], SIZE[0], 3)
    assert img.std() > 20.0  # not blank
    m = _classes(img)
    n = img.shape[0] * img.shape[1]
    assert m["skin"].sum() > 0.05 * n, m["skin"].sum()
    assert m["object"].sum() > 0.05 * n, m["object"].sum()
    assert m["red"].sum() > 40, m["red"].sum()
    # the shading varies over the object (lit, not flat): a wide spread of brightness
    lum = img[m["object"]].mean(axis=1)
    assert np.percentile(lum, 95) - np.percentile(lum, 5) > 40


@needs_gl
def test_deterministic(scene):
    cyl, meshes, cp, _ = scene
    a, va = render_grasp_image(cyl, meshes, cp, "x", size=SIZE)
    b, vb = render_grasp_image(cyl, meshes, cp, "x", size=SIZE)
    assert va == vb
    diff = np.abs(a.astype(int) - b.astype(int))
    assert diff.max() <= 2 and diff.mean() < 0.01


@needs_gl
def test_contact_markers_drawn(scene):
    cyl, meshes, cp, _ = scene
    view = choose_view(cyl, meshes, cp, size=SIZE)
    with_c, _ = render_grasp_image(cyl, meshes, cp, "", size=SIZE, view=view)
    without, _ = render_grasp_image(cyl, meshes, None, "", size=SIZE, view=view)
    red_with, red_without = _classes(with_c)["red"].sum(), _classes(without)["red"].sum()
    assert red_without == 0
    assert red_with > 40 + red_without


@needs_gl
def test_depth_buffer_hides_what_is_behind(scene):
    """A ball between camera and hand hides the hand; behind it, it does not.

    The object is drawn before the hand, so without a working z-buffer the hand would show in
    both cases.
    """
    _, meshes, _, _ = scene
    hand_c = np.mean([m.centroid for m in meshes.values()], axis=0)
    ball = trimesh.creation.icosphere(subdivisions=3, radius=0.15)
    ball.apply_translation(hand_c - np.array([0.35, 0.0, 0.0]))  # clear of the hand (< 0.1 m)
    up = (0.0, 0.0, 1.0)
    skin = {}
    for side in (+1.0, -1.0):
        eye = hand_c + side * np.array([0.7, 0.0, 0.0])
        img, _ = render_grasp_image(
            ball, meshes, None, "", up, SIZE, view=View(tuple(eye), tuple(hand_c), up)
        )
        skin[side] = int(_classes(img)["skin"].sum())
        assert _classes(img)["object"].sum() > 0.02 * SIZE[0] * SIZE[1]
    assert skin[1.0] > 0.02 * SIZE[0] * SIZE[1]  # ball behind the hand
    assert skin[-1.0] == 0  # ball in front of the hand


@needs_gl
def test_view_shows_the_grasp(scene):
    cyl, meshes, cp, T = scene
    v = choose_view(cyl, meshes, cp, size=SIZE)
    back = np.asarray(v.eye) - np.asarray(v.target)
    back /= np.linalg.norm(back)
    palm_normal = T[:3, :3] @ np.array([0.0, 1.0, 0.0])
    # not from behind the back of the hand, and from slightly above or level
    assert back @ -palm_normal < np.cos(np.deg2rad(60.0))
    assert -10.0 <= v.elevation_deg <= 60.0
    # the image's up is the object's up
    assert v.up == pytest.approx((0.0, 0.0, 1.0))


@needs_gl
def test_caption_is_drawn(scene):
    cyl, meshes, cp, _ = scene
    view = choose_view(cyl, meshes, cp, size=SIZE)
    a, _ = render_grasp_image(cyl, meshes, cp, "", size=SIZE, view=view)
    b, _ = render_grasp_image(cyl, meshes, cp, "#3 power-2  Q=1.25", size=SIZE, view=view)
    h = SIZE[1]
    corner = np.abs(
        a[int(0.8 * h) :, : SIZE[0] // 2].astype(int) - b[int(0.8 * h) :, : SIZE[0] // 2]
    )
    assert (corner.max(axis=2) > 60).sum() > 100  # dark glyphs on the caption box
    assert np.array_equal(a[: h // 2], b[: h // 2])  # nothing else changes


def test_up_in_object():
    assert up_in_object((0, 0, 2)) == pytest.approx([0, 0, 1])
    R_world_object = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])  # object +y is world up
    assert up_in_object(R_world_object) == pytest.approx([0, 1, 0])
    with pytest.raises(ValueError):
        up_in_object((1, 2))


# ----------------------------------------------------------------------------------- CLI
def _grasp_dict(rank: int, T: np.ndarray, q: np.ndarray, contacts: np.ndarray, obj: dict) -> dict:
    return {
        "rank": rank,
        "pose": f"power-{rank}",
        "cluster": 0,
        "quality": {"Q": 0.5 / rank, "alphas": [0.5], "epsilon": 0.1},
        "T_object_hand": T.tolist(),
        "joint_angles": dict(zip(JOINT_NAMES, map(float, q), strict=True)),
        "contacts": [
            {
                "id": i,
                "name": HandModel().contact_names[i],
                "position": list(map(float, p)),
                "normal": [0, 0, 1],
                "distance": 0.0,
            }
            for i, p in enumerate(contacts)
        ],
        "hand": {"length_m": 0.185, "breadth_m": 0.085, "side": "right"},
        "object": obj,
    }


@pytest.fixture
def grasps_file(tmp_path, scene):
    cyl, _, cp, T = scene
    _, q, _ = _power_grasp()
    mesh_dir = tmp_path / "meshes"
    mesh_dir.mkdir()
    mm = cyl.copy()
    mm.apply_scale(1000.0)  # file in millimetres
    mm.export(mesh_dir / "cyl.stl")
    obj = {"path": "../meshes/cyl.stl", "units": "mm", "up": "+z", "mass_kg": 0.3}
    T2 = T.copy()
    T2[2, 3] += 0.02
    data = {
        "format": "graspmatch.grasps",
        "version": 2,
        "object": obj,
        "grasps": [_grasp_dict(1, T, q, cp, obj), _grasp_dict(2, T2, q, cp[:3], obj)],
    }
    path = tmp_path / "run" / "grasps.json"
    path.parent.mkdir()
    path.write_text(json.dumps(data))
    return path


def _run_cli(*args: str):
    """Run ``graspmatch render ...`` the way ``graspmatch.cli.main`` does (errors -> exit 2)."""
    import typer
    from typer.testing import CliRunner

    from graspmatch.commands import render as render_command

    app = typer.Typer()

    @app.callback()
    def _root() -> None:  # keep "render" a subcommand even when it is the only one
        pass

    render_command.register(app)
    return CliRunner().invoke(app, list(args))


def test_cli_registers_render():
    from graspmatch import cli

    assert "render" in [c.name for c in cli.app.registered_commands]


@needs_gl
def test_cli_renders_each_grasp(grasps_file, tmp_path):
    out = tmp_path / "renders"
    res = _run_cli("render", str(grasps_file), "--out", str(out), "--size", "200x150")
    assert res.exit_code == 0, res.output
    files = sorted(p.name for p in out.iterdir())
    assert files == ["grasp_01.png", "grasp_02.png"]
    for name in files:
        img = np.asarray(Image.open(out / name).convert("RGB"))
        assert img.shape == (150, 200, 3)
        m = _classes(img)
        assert m["skin"].sum() > 500 and m["object"].sum() > 500
    assert "grasp_01.png" in res.output


@needs_gl
def test_cli_single_grasp_file(grasps_file, tmp_path):
    data = json.loads(grasps_file.read_text())
    single = grasps_file.parent / "one.json"
    single.write_text(json.dumps(data["grasps"][1]))
    res = _run_cli("render", str(single), "--size", "120x90")
    assert res.exit_code == 0, res.output
    img = Image.open(grasps_file.parent / "grasp_01.png")
    assert img.size == (120, 90)


def test_cli_errors(grasps_file, tmp_path):
    missing = tmp_path / "nope.json"
    res = _run_cli("render", str(missing))
    assert isinstance(res.exception, InputFileError) and "nope.json" in str(res.exception)
    res = _run_cli("render", str(grasps_file), "--size", "0x0")
    assert isinstance(res.exception, OptionError)

    from graspmatch.commands.render import parse_size, read_grasps_for_render

    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(InputFileError, match=r"bad\.json"):
        read_grasps_for_render(bad)
    data = json.loads(grasps_file.read_text())
    data["grasps"][1]["T_object_hand"] = [[1, 0], [0, 1]]
    broken = grasps_file.parent / "broken.json"
    broken.write_text(json.dumps(data))
    with pytest.raises(GraspFileError, match=r"grasps\[1\]: field T_object_hand: must be a 4x4"):
        read_grasps_for_render(broken)
    data["grasps"][1]["T_object_hand"] = data["grasps"][0]["T_object_hand"]
    data["grasps"][1]["joint_angles"] = {"wrist_flex": 0.1}
    broken.write_text(json.dumps(data))
    with pytest.raises(GraspFileError, match="wrist_flex"):
        read_grasps_for_render(broken)
    with pytest.raises(OptionError, match="WIDTHxHEIGHT"):
        parse_size("big")
    assert parse_size("640x480") == (640, 480)
    # a grasps file whose mesh is missing names the mesh
    data = json.loads(grasps_file.read_text())
    for g in data["grasps"]:
        g["object"] = dict(g["object"], path="gone.stl")
    broken.write_text(json.dumps(data))
    res = _run_cli("render", str(broken))
    assert isinstance(res.exception, MeshError) and "gone.stl" in str(res.exception)


def test_read_grasps_fields(grasps_file):
    from graspmatch.commands.render import read_grasps_for_render

    gs = read_grasps_for_render(grasps_file)
    assert [g.index for g in gs] == [1, 2]
    assert gs[0].caption == "#1 power-1  Q=0.5"
    assert gs[1].caption == "#2 power-2  Q=0.25"
    assert gs[0].object.path == (grasps_file.parent.parent / "meshes" / "cyl.stl").resolve()
    assert gs[0].object.units == "mm"
    assert gs[1].contacts_object.shape == (3, 3)
    assert gs[0].q.shape == (21,)


def test_missing_gl_library_is_a_clear_error():
    """Without Mesa's EGL the render raises a GraspmatchError naming the Debian packages."""
    import os
    import subprocess
    import sys

    code = (
        "import trimesh\n"
        "from graspmatch.errors import GraspmatchError\n"
        "from graspmatch.render import render_grasp_png\n"
        "try:\n"
        "    render_grasp_png('x.png', trimesh.creation.box(), {}, None)\n"
        "except GraspmatchError as e:\n"
        "    print('ERR', type(e).__name__, e)\n"
    )
    env = dict(os.environ, GLCONTEXT_LINUX_LIBEGL="/nonexistent/libEGL.so.1")
    res = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120
    )
    assert res.returncode == 0, res.stderr
    assert "ERR RenderBackendError" in res.stdout
    assert "apt-get install -y libegl1 libgl1 libegl-mesa0 libgl1-mesa-dri" in res.stdout


@needs_gl
def test_object_only_and_left_hand(scene):
    cyl, _, _, T = scene
    img, _ = render_grasp_image(cyl, {}, None, "", size=SIZE)
    assert _classes(img)["object"].sum() > 0.05 * SIZE[0] * SIZE[1]
    assert _classes(img)["skin"].sum() == 0
    left = HandModel(HandParams(side="left"))
    _, q, _ = _power_grasp()
    img, _ = render_grasp_image(cyl, posed_meshes(left, q, T), None, "", size=SIZE)
    assert _classes(img)["skin"].sum() > 0.03 * SIZE[0] * SIZE[1]


@needs_gl
def test_primitive_shape_without_mesh_file(grasps_file, tmp_path):
    """An object given as a primitive ``shape`` (no mesh file) renders as that primitive."""
    from graspmatch.commands.render import read_grasps_for_render, render_grasps_file

    data = json.loads(grasps_file.read_text())["grasps"][0]
    data["object"] = {
        "path": None,
        "units": "m",
        "up_axis": "+z",
        "shape": {"type": "cylinder", "radius_m": RADIUS, "height_m": 0.12, "axis": "+z"},
    }
    single = tmp_path / "shape.json"
    single.write_text(json.dumps(data))
    (g,) = read_grasps_for_render(single)
    assert g.object.path is None and g.object.up == "+z"
    (png,) = render_grasps_file(single, tmp_path / "out", (160, 120))
    m = _classes(np.asarray(Image.open(png).convert("RGB")))
    assert m["object"].sum() > 0.05 * 160 * 120 and m["skin"].sum() > 0.05 * 160 * 120
    data["object"]["shape"] = {"type": "torus"}
    single.write_text(json.dumps(data))
    with pytest.raises(GraspFileError, match="torus"):
        read_grasps_for_render(single)


_QUEUE_SCRIPT = r"""
import sys
sys.path.insert(0, sys.argv[2])
from helpers import queue_three_renders
from graspmatch.experiments.figures import render_backend
from graspmatch import render

ok, why = render_backend()  # asked in a forked child: this process makes no context
assert ok, why
written = queue_three_renders(sys.argv[1]).draw(jobs=2)
assert [p.name for p in written] == ["r0.png", "r1.png", "r2.png", "montage.png"], written
assert not render.context_made(), "the queue drew in this process"
print("ok")
"""


@needs_gl
def test_figure_queue_draws_in_forked_workers_the_files_drawn_one_by_one(tmp_path):
    """The experiments' renders, queued and drawn by 2 forked workers from a process without
    an OpenGL context, are byte-identical to the same renders drawn in this process (which has
    one, so its own queue draws here), montage included; and the forked drawing finishes (a
    process holding a context would hang its forked renderers)."""
    import subprocess
    import sys
    from pathlib import Path

    from helpers import queue_three_renders

    a, b = tmp_path / "forked", tmp_path / "here"
    a.mkdir()
    b.mkdir()
    tests_dir = str(Path(__file__).resolve().parent)
    res = subprocess.run(
        [sys.executable, "-c", _QUEUE_SCRIPT, str(a), tests_dir], capture_output=True, text=True, timeout=240
    )
    assert res.returncode == 0 and res.stdout.strip() == "ok", res.stderr[-3000:]
    fq = queue_three_renders(b)
    assert not (b / "r0.png").exists()  # queued, not drawn yet
    fq.draw(jobs=2)
    for name in ("r0.png", "r1.png", "r2.png", "montage.png"):
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
    # the renders differ from each other (the hand moves), so equal files are not all blank
    assert (a / "r0.png").read_bytes() != (a / "r2.png").read_bytes()
