"""Regions (partial objects): every selector, units, files, errors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import trimesh

from graspmatch.errors import MeshError
from graspmatch.objects import GraspObject, load_object, object_from_mesh
from graspmatch.region import Region, RegionError, load_region
from graspmatch.sampling import sample_oriented_points
from helpers import DATA


@pytest.fixture(scope="module")
def cube() -> GraspObject:
    """A 10 cm cube centred at (0, 0, 0.05), subdivided into 768 faces."""
    m = trimesh.creation.box(extents=[0.1, 0.1, 0.1])
    m = m.subdivide().subdivide().subdivide()
    m.apply_translation([0, 0, 0.05])
    return object_from_mesh(m, name="cube")


def centroids(obj: GraspObject) -> np.ndarray:
    return obj.mesh.triangles_center


def test_faces(cube: GraspObject) -> None:
    mask = Region(faces=[3, 0, 7]).face_mask(cube)
    assert mask.shape == (len(cube.mesh.faces),)
    assert np.flatnonzero(mask).tolist() == [0, 3, 7]
    with pytest.raises(RegionError, match=r"face index 5000 is out of range.*768 faces"):
        Region(faces=[5000]).face_mask(cube)


def test_box_in_metres_and_centimetres(cube: GraspObject) -> None:
    c = centroids(cube)
    m = Region(box={"min": [-1, -1, 0.07], "max": [1, 1, 1]}).face_mask(cube)
    np.testing.assert_array_equal(m, c[:, 2] >= 0.07)
    assert 0 < m.sum() < len(m)
    cm = Region(units="cm", box={"min": [-100, -100, 7], "max": [100, 100, 100]}).face_mask(cube)
    np.testing.assert_array_equal(cm, m)


def test_sphere(cube: GraspObject) -> None:
    c = centroids(cube)
    centre = np.array([0.05, 0.05, 0.1])  # a corner
    m = Region(sphere={"center": centre.tolist(), "radius": 0.03}).face_mask(cube)
    np.testing.assert_array_equal(m, np.linalg.norm(c - centre, axis=1) <= 0.03)
    # a corner ball catches three faces' worth of triangles, fewer than a tenth of all
    assert 3 <= m.sum() < 0.1 * len(m)
    mm = Region(units="mm", sphere={"center": (centre * 1000).tolist(), "radius": 30})
    np.testing.assert_array_equal(mm.face_mask(cube), m)


def test_halfspace_keeps_the_side_the_normal_points_to(cube: GraspObject) -> None:
    c = centroids(cube)
    up = Region(halfspace={"point": [0, 0, 0.05], "normal": [0, 0, 1]}).face_mask(cube)
    down = Region(halfspace={"point": [0, 0, 0.05], "normal": [0, 0, -2]}).face_mask(cube)
    assert (c[up, 2] >= 0.05).all() and (c[down, 2] <= 0.05).all()
    assert up.sum() == down.sum() == len(c) // 2  # no centroid lies on the plane z = 5 cm


def test_selectors_intersect(cube: GraspObject) -> None:
    c = centroids(cube)
    r = Region(box={"min": [-1, -1, 0.0999], "max": [1, 1, 1]},
               halfspace={"point": [0, 0, 0], "normal": [1, 0, 0]})
    m = r.face_mask(cube)
    np.testing.assert_array_equal(m, (c[:, 2] >= 0.0999) & (c[:, 0] >= 0))
    assert m.sum() == 64  # the top face has 128 triangles; half of them at x >= 0
    assert r.selectors() == ["box", "halfspace"]


def test_mesh_part(tmp_path: Path, cube: GraspObject) -> None:
    top = cube.mesh.triangles_center[:, 2] > 0.0999
    part = cube.mesh.submesh([np.flatnonzero(top)], append=True)
    p = tmp_path / "top.stl"
    p.write_bytes(part.export(file_type="stl"))
    m = Region(mesh={"path": str(p)}).face_mask(cube)
    np.testing.assert_array_equal(m, top)
    # the same part written in millimetres
    part_mm = part.copy()
    part_mm.apply_scale(1000)
    p_mm = tmp_path / "top_mm.obj"
    p_mm.write_text(part_mm.export(file_type="obj"))
    np.testing.assert_array_equal(
        Region(mesh={"path": str(p_mm), "units": "mm"}).face_mask(cube), top)
    # an object file in mm: its part (same file units, "object") follows it
    cube_mm = cube.mesh.copy()
    cube_mm.apply_scale(1000)
    obj_mm = object_from_mesh(cube_mm, units="mm")
    np.testing.assert_array_equal(Region(mesh={"path": str(p_mm)}).face_mask(obj_mm), top)


def test_closed_mesh_part_selects_inside(tmp_path: Path, cube: GraspObject) -> None:
    ball = trimesh.creation.icosphere(subdivisions=2, radius=0.04)
    ball.apply_translation([0.05, 0.05, 0.1])
    p = tmp_path / "ball.ply"
    p.write_bytes(ball.export(file_type="ply"))
    c = centroids(cube)
    inside = np.linalg.norm(c - [0.05, 0.05, 0.1], axis=1) < 0.035
    m = Region(mesh={"path": str(p)}).face_mask(cube)
    assert m[inside].all()
    assert m.sum() < 0.2 * len(m)
    m_surface_only = Region(mesh={"path": str(p), "inside": False}).face_mask(cube)
    assert m_surface_only.sum() < m.sum()


def test_load_region_file_resolves_relative_mesh(tmp_path: Path, cube: GraspObject) -> None:
    top = cube.mesh.triangles_center[:, 2] > 0.0999
    sub = tmp_path / "parts"
    sub.mkdir()
    (sub / "top.stl").write_bytes(
        cube.mesh.submesh([np.flatnonzero(top)], append=True).export(file_type="stl"))
    spec = sub / "region.json"
    spec.write_text(json.dumps({"name": "lid", "mesh": {"path": "top.stl", "distance": 0.001}}))
    r = load_region(spec)
    assert r.name == "lid" and r.source == str(spec)
    np.testing.assert_array_equal(r.face_mask(cube), top)
    # stored as written (relative), so a record keeps a portable spec
    assert json.loads(r.to_json())["mesh"]["path"] == "top.stl"


def test_json_round_trip(cube: GraspObject) -> None:
    text = '{"units": "cm", "box": {"min": [-6, -6, 8], "max": [6, 6, 11]}}'
    r = load_region(text)
    assert 0 < r.face_mask(cube).sum() < len(cube.mesh.faces)
    r2 = load_region(r.to_json())
    assert r2 == r
    np.testing.assert_array_equal(r2.face_mask(cube), r.face_mask(cube))


@pytest.mark.parametrize(
    ("spec", "words"),
    [
        ("{}", "at least one of"),
        ('{"box": {"min": [1, 1, 1], "max": [0, 0, 0]}}', "exceeds max"),
        ('{"sphere": {"center": [0, 0, 0], "radius": -1}}', "greater than 0"),
        ('{"halfspace": {"point": [0, 0, 0], "normal": [0, 0, 0]}}', "zero vector"),
        ('{"boxx": {"min": [0, 0, 0], "max": [1, 1, 1]}}', "boxx"),
        ('{"faces": []}', "at least one face"),
        ('{"faces": [-1]}', ">= 0"),
        ('{"units": "inch", "faces": [1]}', "units"),
        ('{"box": {"min": [0, 0], "max": [1, 1, 1]}}', "box.min"),
        ("[1, 2]", "JSON object"),
        ("{not json", "not valid JSON"),
    ],
)
def test_invalid_specs(spec: str, words: str) -> None:
    with pytest.raises(RegionError, match="region JSON") as e:
        load_region(spec)
    assert words in str(e.value)


def test_bad_files(tmp_path: Path) -> None:
    with pytest.raises(RegionError, match="region file not found"):
        load_region(tmp_path / "none.json")
    p = tmp_path / "bad.json"
    p.write_text("{oops")
    with pytest.raises(RegionError) as e:
        load_region(p)
    assert str(e.value).startswith(str(p)) and "JSON" in str(e.value)


def test_selects_nothing_names_the_file(tmp_path: Path, cube: GraspObject) -> None:
    p = tmp_path / "far.json"
    p.write_text('{"sphere": {"center": [1, 1, 1], "radius": 0.01}}')
    with pytest.raises(RegionError) as e:
        load_region(p).face_mask(cube)
    msg = str(e.value)
    assert msg.startswith(str(p)) and "selects no face" in msg and "'cube'" in msg
    # a spec written in cm but read as metres selects nothing: the message says so
    with pytest.raises(RegionError, match="metres unless 'units'"):
        Region(box={"min": [-6, -6, 8], "max": [6, 6, 11]}).face_mask(cube)
    with pytest.raises(MeshError, match=r"missing\.stl: file not found"):
        Region(mesh={"path": str(tmp_path / "missing.stl")}).face_mask(cube)


def test_lightbulb_head_part() -> None:
    d = DATA / "grab_objects"
    if not d.exists():
        pytest.skip(f"{d} is absent (the shared real-data folder is not part of a fresh clone)")
    bulb = load_object(d / "lightbulb.stl", units="m")
    r = Region(mesh={"path": str(d / "lightbulb_head.stl")})
    m = r.face_mask(bulb)
    frac = bulb.mesh.area_faces[m].sum() / bulb.area_m2
    assert 0.6 < frac < 0.95  # the glass bulb is most of the surface, the socket the rest
    head_min_x = -0.0298  # the head's bounding box starts there (MANIFEST_meshes.csv)
    assert (bulb.mesh.triangles_center[m, 0] > head_min_x - 0.002).all()
    socket = Region(mesh={"path": str(d / "lightbulb_socket.stl")}).face_mask(bulb)
    a = bulb.mesh.area_faces
    assert a[m & socket].sum() < 0.05 * a[m].sum()  # the parts overlap only at the seam
    assert a[m | socket].sum() > 0.99 * bulb.area_m2


def test_point_mask_is_finer_than_face_mask_on_coarse_meshes() -> None:
    coarse = object_from_mesh(trimesh.creation.box(extents=[0.3, 0.2, 0.03]), name="book")
    r = Region(halfspace={"point": [0.05, 0, 0], "normal": [1, 0, 0]})  # the +x third of it
    pts = sample_oriented_points(coarse, seed=0)
    pm = r.point_mask(coarse, pts)
    np.testing.assert_array_equal(pm, pts.points[:, 0] >= 0.05)
    kept = pts.subset(pm)
    # the kept area is the true area of the selected part, within sampling noise
    true_area = 2 * (0.1 * 0.2 + 0.1 * 0.03) + 0.2 * 0.03
    assert kept.area_m2 == pytest.approx(true_area, rel=0.02)
    # whole-face selection on 12 faces: only the +x end cap's two triangles have centroids there
    fm = r.face_mask(coarse)
    assert fm.sum() == 2
    faces = Region(faces=[0, 1])
    np.testing.assert_array_equal(faces.point_mask(coarse, pts), np.isin(pts.face, [0, 1]))
    with pytest.raises(RegionError, match="selects none of the"):
        Region(sphere={"center": [1, 1, 1], "radius": 0.01}).point_mask(coarse, pts)
