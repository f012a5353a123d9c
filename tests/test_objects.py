"""Objects: loading, units, up axis, repairs, bad inputs, signed distance."""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import trimesh

import graspmatch.objects as objects_module
from graspmatch.errors import GraspmatchError, InputFileError, MeshError, OptionError
from graspmatch.objects import (
    GRADIENT_MIN_M,
    SIMPLIFY_ABOVE_FACES,
    SIMPLIFY_TOLERANCE_M,
    UP_AXES,
    LongObjectWarning,
    SimplifiedWarning,
    UnitsWarning,
    _unique_oriented_faces,
    crossing_faces,
    guess_units,
    load_object,
    object_from_mesh,
    outward_directions,
    principal_extents,
    rotation_world_object,
    simplify_mesh,
)
from helpers import DATA


def need_data(sub: str) -> Path:
    p = DATA / sub
    if not p.exists():
        pytest.skip(f"{p} is absent (the shared real-data folder is not part of a fresh clone)")
    return p


def write_mesh(mesh: trimesh.Trimesh, path: Path) -> Path:
    path.write_bytes(mesh.export(file_type=path.suffix[1:])) if path.suffix in (
        ".stl", ".ply", ".glb") else path.write_text(mesh.export(file_type=path.suffix[1:]))
    return path


def box(extent: float = 0.08) -> trimesh.Trimesh:
    return trimesh.creation.box(extents=[extent, 0.5 * extent, 0.25 * extent])


# ---------------------------------------------------------------------------------------------
# bad inputs: each a clear MeshError naming the file
# ---------------------------------------------------------------------------------------------


def check_error(exc: pytest.ExceptionInfo[MeshError], path: Path, *words: str) -> None:
    msg = str(exc.value)
    assert isinstance(exc.value, InputFileError) and isinstance(exc.value, GraspmatchError)
    assert exc.value.path == str(path)
    assert msg.startswith(str(path))
    for w in words:
        assert w.lower() in msg.lower(), msg


@pytest.mark.parametrize("ext", [".obj", ".stl", ".ply", ".off", ".glb"])
def test_empty_file(tmp_path: Path, ext: str) -> None:
    p = tmp_path / f"empty{ext}"
    p.write_bytes(b"")
    with pytest.raises(MeshError) as e:
        load_object(p, units="m")
    check_error(e, p, "empty")


@pytest.mark.parametrize("ext", [".stl", ".obj", ".ply", ".glb", ".off"])
def test_garbage_bytes(tmp_path: Path, ext: str) -> None:
    p = tmp_path / f"garbage{ext}"
    p.write_bytes(np.random.default_rng(1).bytes(2000))
    with pytest.raises(MeshError) as e:
        load_object(p, units="m")
    msg = str(e.value)
    check_error(e, p)
    assert "cannot be read" in msg or "no triangles" in msg, msg


def test_missing_and_unsupported(tmp_path: Path) -> None:
    with pytest.raises(MeshError) as e:
        load_object(tmp_path / "nope.obj")
    check_error(e, tmp_path / "nope.obj", "not found")
    p = tmp_path / "mesh.xyz"
    p.write_text("1 2 3\n")
    with pytest.raises(MeshError) as e:
        load_object(p)
    check_error(e, p, "unsupported", ".stl")


def test_nan_vertex(tmp_path: Path) -> None:
    p = tmp_path / "nan.obj"
    p.write_text("v 0 0 0\nv 0.05 0 0\nv nan 0.05 0\nv 0 0 0.05\n"
                 "f 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n")
    with pytest.raises(MeshError) as e:
        load_object(p, units="m")
    check_error(e, p, "nan", "vertex 2")


def test_inf_vertex_in_memory() -> None:
    m = box()
    v = m.vertices.copy()
    v[0, 1] = np.inf
    bad = trimesh.Trimesh(v, m.faces, process=False)
    with pytest.raises(MeshError, match=r"<memory:thing>.*infinite"):
        object_from_mesh(bad, name="thing")


def test_two_metre_object(tmp_path: Path) -> None:
    p = write_mesh(box(2.0), tmp_path / "sofa.stl")
    with pytest.raises(MeshError) as e:
        load_object(p, units="m")
    check_error(e, p, "200 cm", "hand scale", "--units cm")


def rod_mesh(length: float, radius: float = 0.0125, diagonal: bool = False) -> trimesh.Trimesh:
    m = trimesh.creation.cylinder(radius=radius, height=length, sections=32)
    if diagonal:  # lying diagonally in its file: its bounding box is no guide to its width
        m.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 4, [1.0, 1.0, 0.0]))
    return m


@pytest.mark.parametrize("diagonal", [False, True])
def test_a_long_object_is_taken_with_a_warning(tmp_path: Path, diagonal: bool) -> None:
    p = write_mesh(rod_mesh(1.2, diagonal=diagonal), tmp_path / "broom.stl")
    with pytest.warns(LongObjectWarning, match=r"broom\.stl: a long object \(120 cm long, 2\.5 cm across\)"):
        obj = load_object(p, units="m")
    assert obj.watertight and obj.units == "m"
    np.testing.assert_allclose(principal_extents(obj.mesh.vertices), [1.2, 0.025, 0.025], atol=2e-4)
    with warnings.catch_warnings():  # within hand scale: no such warning
        warnings.simplefilter("error")
        load_object(write_mesh(rod_mesh(0.5, diagonal=diagonal), tmp_path / "rod.stl"), units="m")


@pytest.mark.parametrize(
    ("mesh", "words"),
    [
        (rod_mesh(3.0), ("300 cm", "hand scale", "up to 250 cm")),  # too long
        (trimesh.creation.box(extents=(1.0, 0.8, 0.01)), ("100 cm", "at most 60 cm across")),  # too wide
        (trimesh.creation.box(extents=(1.5, 0.6, 0.6)), ("150 cm", "2.16 m^2 of surface")),  # too much surface
    ],
)
def test_objects_beyond_hand_scale_and_not_long_are_refused(tmp_path: Path, mesh: Any, words: tuple[str, ...]) -> None:
    p = write_mesh(mesh, tmp_path / "big.stl")
    with pytest.raises(MeshError) as e:
        load_object(p, units="m")
    check_error(e, p, *words)


def test_one_millimetre_object(tmp_path: Path) -> None:
    p = write_mesh(box(0.001), tmp_path / "grain.obj")
    with pytest.raises(MeshError) as e:  # no unit makes it hand-sized
        load_object(p)
    check_error(e, p, "hand scale", "--units")
    with pytest.raises(MeshError) as e:
        load_object(p, units="m")
    check_error(e, p, "0.1 cm", "hand scale")


def test_wrong_explicit_units_suggests_the_right_one(tmp_path: Path) -> None:
    p = write_mesh(box(0.08), tmp_path / "metres.ply")
    with pytest.raises(MeshError) as e:
        load_object(p, units="mm")
    check_error(e, p, "--units m gives 8 cm")


def test_open_mesh_require_closed(tmp_path: Path) -> None:
    m = box()
    open_box = trimesh.Trimesh(m.vertices, m.faces[1:], process=False)  # one triangle missing
    p = write_mesh(open_box, tmp_path / "open.off")
    obj = load_object(p, units="m")
    assert not obj.watertight
    with pytest.raises(MeshError) as e:
        load_object(p, units="m", require_closed=True)
    check_error(e, p, "not closed", "3 boundary edges")
    assert load_object(write_mesh(m, tmp_path / "closed.off"), units="m",
                       require_closed=True).watertight


def test_bad_options() -> None:
    with pytest.raises(OptionError, match="inch"):
        object_from_mesh(box(), units="inch")
    with pytest.raises(OptionError, match=r"\+x, -x"):
        object_from_mesh(box(), up="up")


# ---------------------------------------------------------------------------------------------
# units, up axis, formats
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(("unit", "scale"), [("m", 1.0), ("cm", 100.0), ("mm", 1000.0)])
def test_units_auto(tmp_path: Path, unit: str, scale: float) -> None:
    ref = trimesh.creation.icosphere(subdivisions=2, radius=0.04)
    m = ref.copy()
    m.apply_scale(scale)
    p = write_mesh(m, tmp_path / f"ball_{unit}.stl")
    word = {"m": "metres", "cm": "centimetres", "mm": "millimetres"}[unit]
    with pytest.warns(UnitsWarning, match=f"assumed {word}"):
        obj = load_object(p)
    assert obj.units == unit
    assert obj.scale_to_m == pytest.approx(1.0 / scale)
    assert obj.extents_m.max() == pytest.approx(0.08, rel=1e-3)
    assert obj.area_m2 == pytest.approx(ref.area, rel=1e-4)
    # explicit units: no warning
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert load_object(p, units=unit).units == unit


def test_guess_units_boundaries() -> None:
    assert guess_units(0.25) == "m"
    assert guess_units(0.6) == "m"
    assert guess_units(0.8) is None  # 80 cm or 8 mm: neither is hand scale
    assert guess_units(20.0) == "cm"  # 20 cm nearer to 10 cm than 2 cm is
    assert guess_units(40.0) == "mm"  # 4 cm nearer than 40 cm
    assert guess_units(600.0) == "mm"
    assert guess_units(5000.0) is None


def test_rotation_world_object_all_axes() -> None:
    axes = {"+x": [1, 0, 0], "-x": [-1, 0, 0], "+y": [0, 1, 0], "-y": [0, -1, 0],
            "+z": [0, 0, 1], "-z": [0, 0, -1]}
    for up in UP_AXES:
        R = rotation_world_object(up)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)
        np.testing.assert_allclose(R @ np.array(axes[up], float), [0, 0, 1], atol=1e-12)
    # glTF +y up: object +z (glTF front) goes to world -y, as Blender imports it
    np.testing.assert_allclose(rotation_world_object("+y") @ [0, 0, 1], [0, -1, 0], atol=1e-12)


def test_gltf_up_axis_and_scene_transforms(tmp_path: Path) -> None:
    a = trimesh.creation.box(extents=[0.02, 0.1, 0.02])  # tall along glTF's +y
    b = trimesh.creation.icosphere(subdivisions=1, radius=0.01)
    scene = trimesh.Scene()
    scene.add_geometry(a, node_name="a")
    scene.add_geometry(b, node_name="b",
                       transform=trimesh.transformations.translation_matrix([0, 0.06, 0]))
    p = tmp_path / "bottle.glb"
    p.write_bytes(scene.export(file_type="glb"))
    obj = load_object(p, units="m")
    assert obj.up == "+y"
    np.testing.assert_allclose(obj.R_world_object @ [0, 1, 0], [0, 0, 1], atol=1e-12)
    # object frame = file frame (not recentred, not rotated); the sphere's node transform applied
    np.testing.assert_allclose(obj.mesh.bounds, [[-0.01, -0.05, -0.01], [0.01, 0.07, 0.01]],
                               atol=1e-6)
    assert len(obj.mesh.faces) == len(a.faces) + len(b.faces)
    assert load_object(p, units="m", up="+z").up == "+z"
    np.testing.assert_allclose(load_object(p, units="m", up="z").R_world_object, np.eye(3))
    # non-glTF files default to +z
    assert load_object(write_mesh(a, tmp_path / "a.obj"), units="m").up == "+z"


@pytest.mark.parametrize("ext", [".obj", ".stl", ".ply", ".off", ".glb"])
def test_formats_agree(tmp_path: Path, ext: str) -> None:
    m = box(0.1)
    obj = load_object(write_mesh(m, tmp_path / f"b{ext}"), units="m", up="+z")
    assert obj.watertight
    assert obj.area_m2 == pytest.approx(m.area, rel=1e-6)
    assert obj.volume_m3 == pytest.approx(m.volume, rel=1e-6)
    assert obj.name == "b"


# ---------------------------------------------------------------------------------------------
# repairs
# ---------------------------------------------------------------------------------------------


def test_repairs_reported(tmp_path: Path) -> None:
    m = trimesh.creation.box(extents=[0.1, 0.06, 0.04])
    soup = m.vertices[m.faces].reshape(-1, 3)  # every face with its own 3 vertices
    faces = np.arange(len(soup)).reshape(-1, 3)
    faces[[0, 5]] = faces[[0, 5]][:, ::-1]  # two flipped faces
    faces = np.vstack([faces, faces[2:3], [[0, 0, 1]]])  # a duplicate and a degenerate face
    bad = trimesh.Trimesh(soup, faces, process=False)
    p = tmp_path / "bad.ply"
    p.write_bytes(bad.export(file_type="ply"))
    obj = load_object(p, units="m")
    text = "; ".join(obj.repairs)
    assert "merged 28 duplicate vertices" in text  # 36 soup vertices -> 8
    assert "dropped 1 degenerate faces" in text
    assert "dropped 1 duplicate faces" in text
    assert "winding" in text
    assert obj.watertight
    assert len(obj.mesh.faces) == 12
    assert obj.mesh.volume == pytest.approx(m.volume, rel=1e-6)  # positive: normals outward
    c = obj.mesh.triangles_center
    assert (np.einsum("ij,ij->i", obj.mesh.face_normals, c) > 0).all()


def test_inside_out_mesh_turned_outward() -> None:
    m = trimesh.creation.icosphere(subdivisions=2, radius=0.05)
    inv = trimesh.Trimesh(m.vertices, m.faces[:, ::-1], process=False)
    faces_before = inv.faces.copy()
    obj = object_from_mesh(inv)
    assert any("outward" in r for r in obj.repairs)
    assert obj.mesh.volume > 0
    assert obj.volume_m3 == pytest.approx(m.volume, rel=1e-9)
    np.testing.assert_array_equal(inv.faces, faces_before)  # the input is not modified
    assert inv.volume < 0


def test_unique_oriented_faces_cancels_fins() -> None:
    F = np.array([[0, 1, 2], [0, 2, 1], [3, 4, 5], [4, 5, 3], [6, 7, 8], [6, 8, 7], [8, 7, 6],
                  [9, 10, 11]])
    keep = _unique_oriented_faces(F)
    # fin (0,1,2)/(0,2,1) cancels; (3,4,5) twice (same orientation) keeps one; group 6-8 has net
    # orientation -1 (one +, two -), so one face of the majority orientation stays
    assert keep.tolist() == [False, False, True, False, False, True, False, True]
    # vertex indices past 2**21 take the row-wise path (no packed key): the same answer
    assert _unique_oriented_faces(F + (1 << 21)).tolist() == keep.tolist()


def test_clean_mesh_has_no_repairs() -> None:
    obj = object_from_mesh(trimesh.creation.icosphere(subdivisions=2, radius=0.05))
    assert obj.repairs == ()
    assert obj.units == "m" and obj.up == "+z"
    np.testing.assert_allclose(obj.R_world_object, np.eye(3))


def test_center_mass_volume_and_area_centroid() -> None:
    m = trimesh.creation.box(extents=[0.1, 0.04, 0.02])
    m.apply_translation([0.3, -0.1, 0.05])  # never recentred
    obj = object_from_mesh(m)
    np.testing.assert_allclose(obj.center_mass, [0.3, -0.1, 0.05], atol=1e-12)
    # open mesh: a box without its top (two +z faces): area centroid moves down
    keep = m.face_normals[:, 2] < 0.5
    opened = object_from_mesh(trimesh.Trimesh(m.vertices, m.faces[keep], process=False))
    assert not opened.watertight
    a = 0.1 * 0.04  # bottom area; sides: 2 * (0.1 + 0.04) * 0.02 at z = 0.05
    sides = 2 * (0.1 + 0.04) * 0.02
    z = (a * (0.05 - 0.01) + sides * 0.05) / (a + sides)
    assert opened.center_mass[2] == pytest.approx(z, abs=1e-12)


# ---------------------------------------------------------------------------------------------
# signed distance
# ---------------------------------------------------------------------------------------------


def test_signed_distance_sphere() -> None:
    R = 0.05
    obj = object_from_mesh(trimesh.creation.icosphere(subdivisions=4, radius=R), name="ball")
    rng = np.random.default_rng(3)
    u = rng.normal(size=(3000, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    r = rng.uniform(0.02, 0.09, size=3000)
    res = obj.signed_distance(u * r[:, None])
    # the icosphere lies inside the sphere, at most R (1 - cos(half an edge)) ~ 0.12 mm below it
    err = res.distance - (r - R)
    assert err.min() > -1e-6
    assert err.max() < 2e-4
    clear = np.abs(r - R) > 2e-4  # between the icosphere and the sphere the sign may differ
    assert clear.sum() > 2900
    assert (np.sign(res.distance[clear]) == np.sign(r - R)[clear]).all()
    np.testing.assert_allclose(np.linalg.norm(res.closest, axis=1), R, atol=2e-4)
    assert (np.einsum("ij,ij->i", res.normal, u) > 0.99).all()
    np.testing.assert_allclose(np.linalg.norm(res.closest - u * r[:, None], axis=1),
                               np.abs(res.distance), atol=1e-12)
    assert res.face.shape == (3000,) and res.face.max() < len(obj.mesh.faces)
    wn = obj.signed_distance(u * r[:, None], sign="winding")
    np.testing.assert_array_equal(np.sign(wn.distance), np.sign(res.distance))


def test_signed_distance_near_surface_and_on_edges() -> None:
    # points just off vertices, edges and faces of a cube: the pseudonormal sign stays right
    obj = object_from_mesh(trimesh.creation.box(extents=[0.1, 0.1, 0.1]))
    corners = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T * 0.05
    edge_mid = np.array([[0.05, 0.05, 0.0], [0.0, -0.05, 0.05], [-0.05, 0.0, -0.05]])
    base = np.vstack([corners, edge_mid, [[0.05, 0.01, 0.02]]])
    for eps in (1e-7, 1e-4):
        out = base * (1 + eps / 0.05)
        inside = base * (1 - eps / 0.05)
        assert (obj.signed_distance(out).distance > 0).all()
        assert (obj.signed_distance(inside).distance < 0).all()


def test_signed_distance_open_mesh_uses_winding() -> None:
    m = trimesh.creation.icosphere(subdivisions=3, radius=0.05)
    keep = m.triangles_center[:, 2] < 0.045  # a small hole at the top
    obj = object_from_mesh(trimesh.Trimesh(m.vertices, m.faces[keep], process=False))
    assert not obj.watertight
    q = np.array([[0, 0, 0], [0.01, 0, -0.02], [0, 0, 0.08], [0.07, 0, 0], [0, 0, -0.04]])
    s = obj.signed_distance(q).distance
    assert (s[[0, 1, 4]] < 0).all() and (s[[2, 3]] > 0).all()


def test_signed_distance_empty_and_bad_query() -> None:
    obj = object_from_mesh(box())
    r = obj.signed_distance(np.zeros((0, 3)))
    assert r.distance.shape == (0,) and r.closest.shape == (0, 3)
    with pytest.raises(ValueError):
        obj.signed_distance([[np.nan, 0, 0]])
    with pytest.raises(OptionError):
        obj.signed_distance([[0, 0, 0]], sign="guess")


# --------------------------------------------------------------------------- high-resolution scans
def _surface_distance(a: trimesh.Trimesh, P: np.ndarray) -> np.ndarray:
    """Unsigned distances of points (n, 3) to the surface of ``a`` as given (exact, libigl; not
    through a GraspObject, which would simplify ``a`` under the tests' lowered limit)."""
    import igl

    V = np.ascontiguousarray(a.vertices, dtype=np.float64)
    F = np.ascontiguousarray(a.faces, dtype=np.int64)
    tree = igl.AABB()
    tree.init(V, F)
    d2, _, _ = tree.squared_distance(V, F, np.ascontiguousarray(P, dtype=np.float64))
    return np.sqrt(np.asarray(d2))


def test_a_closed_mesh_above_the_face_limit_is_simplified_within_the_tolerance(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("GRASPMATCH_CACHE", str(tmp_path / "cache"))
    # the rule at a smaller limit (the default, 100k faces, takes seconds to build a mesh over)
    monkeypatch.setattr(objects_module, "SIMPLIFY_ABOVE_FACES", 10_000)
    sphere = trimesh.creation.icosphere(subdivisions=5, radius=0.04)  # 20,480 faces
    path = tmp_path / "ball.ply"
    sphere.export(path)
    with pytest.warns(SimplifiedWarning, match=r"ball\.ply: simplified 20,480 faces to .* use the simplified mesh"):
        obj = load_object(path, units="m")
    n = len(obj.mesh.faces)
    assert n < len(sphere.faces) // 4
    assert obj.watertight and obj.mesh.is_winding_consistent and obj.mesh.volume > 0
    assert obj.repairs[-1].startswith(f"simplified {len(sphere.faces):,} faces to {n:,} within 0.1 mm")
    # both ways within the tolerance: the result's vertices and face centres on the original,
    # and points of the original on the result (a sample; 1e-9 m of rounding)
    tol = SIMPLIFY_TOLERANCE_M + 1e-9
    assert _surface_distance(sphere, obj.mesh.vertices).max() <= tol
    assert _surface_distance(sphere, obj.mesh.triangles_center).max() <= tol
    pts, _ = trimesh.sample.sample_surface(sphere, 5000, seed=0)
    assert _surface_distance(obj.mesh, pts).max() <= tol
    assert obj.volume_m3 == pytest.approx(sphere.volume, rel=0.01)
    # the same object again, from the cache and built anew
    with pytest.warns(SimplifiedWarning):  # every load says so
        again = load_object(path, units="m")
    assert np.array_equal(again.mesh.vertices, obj.mesh.vertices) and np.array_equal(again.mesh.faces, obj.mesh.faces)
    monkeypatch.setenv("GRASPMATCH_CACHE", str(tmp_path / "other-cache"))
    with pytest.warns(SimplifiedWarning):
        fresh = load_object(path, units="m")
    assert np.array_equal(fresh.mesh.vertices, obj.mesh.vertices) and np.array_equal(fresh.mesh.faces, obj.mesh.faces)
    # the winding and the orientation are repaired before (an inconsistent winding: manifold3d
    # refuses the mesh) or after the simplification (inside out), and the result is the same shape
    inverted = sphere.copy()
    inverted.invert()
    F = np.asarray(sphere.faces).copy()
    F[::7] = F[::7, ::-1]
    mixed = trimesh.Trimesh(sphere.vertices, F, process=False)
    for mesh, first in ((inverted, "simplified"), (mixed, "made the winding consistent")):
        with pytest.warns(SimplifiedWarning):
            o = object_from_mesh(mesh)
        assert o.watertight and len(o.mesh.faces) < len(sphere.faces) // 4
        assert o.repairs[0].startswith(first) and any(r.startswith("simplified 20,480 faces") for r in o.repairs)
        assert o.mesh.volume == pytest.approx(sphere.volume, rel=0.01)  # outward
        assert _surface_distance(sphere, o.mesh.triangles_center).max() <= tol


def test_an_open_mesh_above_the_limit_keeps_its_holes_and_meshes_within_it_are_unchanged(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("GRASPMATCH_CACHE", str(tmp_path / "cache"))
    assert SIMPLIFY_ABOVE_FACES == 100_000
    sphere = trimesh.creation.icosphere(subdivisions=5, radius=0.04)
    obj = object_from_mesh(sphere)  # 20,480 faces: below the default limit
    assert len(obj.mesh.faces) == len(sphere.faces)
    assert not any("simplified" in r for r in obj.repairs)
    monkeypatch.setattr(objects_module, "SIMPLIFY_ABOVE_FACES", 10_000)
    # an open scan (two holes): its holes are capped for the simplification, the caps dropped
    # after it, so the result is open with the same two rims
    bowl = sphere.copy()
    c = bowl.triangles_center
    bowl.update_faces((c[:, 2] < 0.03) & (np.hypot(c[:, 0] - 0.04, c[:, 2]) > 0.012))
    bowl.remove_unreferenced_vertices()
    with pytest.warns(SimplifiedWarning):
        o = object_from_mesh(bowl)
    assert not o.watertight and len(o.mesh.faces) < len(bowl.faces) // 3
    assert o.mesh.is_winding_consistent
    assert o.mesh.area == pytest.approx(bowl.area, rel=0.01)
    rims = trimesh.Trimesh(o.mesh.vertices, o.mesh.faces, process=False).outline().entities
    assert len(rims) == len(bowl.outline().entities) == 2
    tol = SIMPLIFY_TOLERANCE_M + 1e-9
    assert _surface_distance(bowl, o.mesh.triangles_center).max() <= tol
    pts, _ = trimesh.sample.sample_surface(bowl, 5000, seed=0)
    assert _surface_distance(o.mesh, pts).max() <= tol
    # two holes meeting at a vertex: the vertex is split into one copy per fan of faces first
    F = np.asarray(sphere.faces)
    v = int(F[0, 0])
    around = np.flatnonzero((F == v).any(axis=1))  # the fan of faces around vertex v
    pinched = trimesh.Trimesh(sphere.vertices, np.delete(F, around[[0, 2]], axis=0), process=False)
    with pytest.warns(SimplifiedWarning):
        p_obj = object_from_mesh(pinched)
    assert not p_obj.watertight and len(p_obj.mesh.faces) < len(pinched.faces) // 3
    assert _surface_distance(pinched, p_obj.mesh.triangles_center).max() <= tol
    assert p_obj.mesh.area == pytest.approx(pinched.area, rel=0.01)
    # an edge of three faces (a fin on the sphere): manifold3d cannot take it, left as it is
    a, b = (int(x) for x in F[0, :2])
    tip = np.asarray(sphere.vertices)[[a, b]].mean(axis=0) * 1.2
    finned = trimesh.Trimesh(np.vstack([sphere.vertices, tip]), np.vstack([F, [[a, b, len(sphere.vertices)]]]),
                             process=False)
    f_obj = object_from_mesh(finned)
    assert len(f_obj.mesh.faces) == len(finned.faces)
    assert not any("simplified" in r for r in f_obj.repairs)
    # nothing to remove: the mesh itself, and no note
    box = trimesh.creation.box(extents=(0.05, 0.05, 0.05))
    same, note = simplify_mesh(box)
    assert same is box and note is None


def _loaded_with_a_low_limit(name: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> tuple[Any, list[str], Any]:
    """A GRAB mesh loaded with the simplification's limit lowered to 1,000 faces, the
    SimplifiedWarnings that gave, and the mesh loaded as given."""
    path = need_data("grab_objects") / f"{name}.stl"
    monkeypatch.setenv("GRASPMATCH_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(objects_module, "SIMPLIFY_ABOVE_FACES", 1_000)
    with warnings.catch_warnings(record=True) as said:
        warnings.simplefilter("always", SimplifiedWarning)
        obj = load_object(path, units="m")
    monkeypatch.setattr(objects_module, "SIMPLIFY_ABOVE_FACES", 10**9)
    notes = [str(w.message) for w in said if issubclass(w.category, SimplifiedWarning)]
    return obj, notes, load_object(path, units="m")


def test_a_simplification_that_loses_a_part_of_the_mesh_is_not_used(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # manifold3d's simplification of the GRAB game controller drops a 100 mm^2 body at 0.1 mm and
    # at 0.05 mm: the genus changes, the checks refuse both, and the mesh loads as it is
    obj, said, as_given = _loaded_with_a_low_limit("gamecontroller", tmp_path, monkeypatch)
    assert said == []
    assert np.array_equal(obj.mesh.faces, as_given.mesh.faces)
    assert not any(r.startswith("simplified") for r in obj.repairs)


def test_half_the_tolerance_is_tried_when_the_check_refuses_the_first(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # the GRAB alarm clock at 0.1 mm: the genus changes (and a spike's tip moves 3.8 mm), refused;
    # at 0.05 mm every vertex and centroid stays within 0.026 mm, inside the check's 0.15 mm
    obj, said, as_given = _loaded_with_a_low_limit("alarmclock", tmp_path, monkeypatch)
    assert len(said) == 1 and "within 0.05 mm" in said[0]
    assert len(obj.mesh.faces) < len(as_given.mesh.faces)
    assert _surface_distance(obj.mesh, as_given.mesh.vertices).max() <= objects_module.SIMPLIFY_CHECK_M
    assert _surface_distance(as_given.mesh, obj.mesh.triangles_center).max() <= SIMPLIFY_TOLERANCE_M


# ---------------------------------------------------------------------------------------------
# real data
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["006_mustard_bottle", "025_mug", "054_softball"])
def test_ycb_objects(name: str) -> None:
    p = need_data("ycb") / f"{name}.ply"
    with pytest.warns(UnitsWarning, match="metres"):
        obj = load_object(p)
    assert obj.units == "m" and obj.up == "+z"
    assert obj.watertight  # the repair keeps the scans closed (fins are removed in pairs)
    assert 16370 <= len(obj.mesh.faces) <= 16384
    assert 0.06 < obj.extents_m.max() < 0.2


def test_ycb_signed_distance_near_the_surface() -> None:
    obj = load_object(need_data("ycb") / "006_mustard_bottle.ply", units="m")
    pts, _ = trimesh.sample.sample_surface(obj.mesh, 2000, seed=0)
    q = pts + np.random.default_rng(0).normal(size=pts.shape) * 0.003
    obj.signed_distance(q[:10])  # build the tree
    res = obj.signed_distance(q)  # its speed is measured by benchmarks, not asserted here
    assert np.abs(res.distance).max() < 0.02


@pytest.mark.parametrize(("name", "closed"), [("mouse", True), ("lightbulb", True),
                                              ("phone", False), ("waterbottle", False)])
def test_grab_objects(name: str, closed: bool) -> None:
    obj = load_object(need_data("grab_objects") / f"{name}.stl", units="m")
    assert obj.watertight is closed
    assert any("merged" in r for r in obj.repairs)  # STL stores every triangle separately
    # outward normals: the centroid-side test of the signed volume
    assert obj.mesh.volume > 0
    if not closed:
        with pytest.raises(MeshError, match="boundary edges"):
            load_object(obj.path, units="m", require_closed=True)


# --------------------------------------------------------------------------- outward directions
def test_outward_direction_is_continuous_across_an_edge_where_the_closest_face_is_a_tie() -> None:
    """Beside a box's edge the closest face is a tie: its normal is one of the two faces', 45 deg
    off the way out, whichever way the tie goes for points 1e-9 m apart; the distance field's
    gradient is the edge's bisector for both.  Inside it points out; on a face it is the face's
    normal; within GRADIENT_MIN_M of the surface it stays the face's."""
    obj = object_from_mesh(trimesh.creation.box(extents=(0.1, 0.1, 0.1)), name="box", units="m")
    # the edge x = y = 0.05 (along z); points off it along the bisector, nudged either way
    a = 0.05 + 0.004 / np.sqrt(2.0)
    P = np.array([[a + 1e-9, a, 0.01], [a, a + 1e-9, 0.01], [0.03, 0.02, 0.07], [0.03, 0.02, 0.045]])
    sd = obj.signed_distance(P)
    n = outward_directions(P, sd.distance, sd.closest, sd.normal)
    diag = np.array([1.0, 1.0, 0.0]) / np.sqrt(2.0)
    assert np.allclose(np.abs(sd.normal[:2] @ diag), np.cos(np.pi / 4))  # a face's normal, either one
    assert np.allclose(n[:2], diag, atol=1e-6)  # both sides of the tie: the edge's bisector
    assert np.allclose(n[2], [0.0, 0.0, 1.0], atol=1e-9)  # a face's interior: its normal
    assert sd.distance[3] == pytest.approx(-0.005) and np.allclose(n[3], [0.0, 0.0, 1.0], atol=1e-9)  # inside
    assert np.allclose(np.linalg.norm(n, axis=1), 1.0)
    on = np.array([[0.05, 0.05, 0.0]]) + GRADIENT_MIN_M / 10  # on the edge: the closest face's normal
    s_on = obj.signed_distance(on)
    assert np.allclose(outward_directions(on, s_on.distance, s_on.closest, s_on.normal), s_on.normal)


# ---------------------------------------------------------------------------------------------
# closed meshes that cross themselves
# ---------------------------------------------------------------------------------------------


def overlapping_boxes() -> trimesh.Trimesh:
    """Two closed 6 cm boxes overlapping by half, in one mesh: closed, consistently wound, but the
    first box's +x face lies inside the second."""
    a = trimesh.creation.box(extents=(0.06, 0.06, 0.06))
    b = trimesh.creation.box(extents=(0.06, 0.06, 0.06))
    b.apply_translation((0.03, 0.0, 0.0))
    return trimesh.util.concatenate([a, b])


def test_a_mesh_that_crosses_itself_takes_the_winding_numbers_sign_near_the_crossing() -> None:
    obj = object_from_mesh(overlapping_boxes(), name="two boxes", units="m")
    assert obj.watertight and len(obj.crossing_faces) > 0
    # the buried faces are the first box's +x face (x = 0.03) and the second's -x face (x = 0)
    centres = obj.mesh.triangles_center[obj.crossing_faces]
    assert np.all(np.isclose(centres[:, 0], 0.03) | np.isclose(centres[:, 0], 0.0))
    # inside the second box, 5 mm beyond the first box's +x face: the closest face is that buried
    # face, whose normal points at the point (the pseudonormal test says outside)
    P = np.array([[0.035, 0.0, 0.0], [0.045, 0.01, -0.01], [0.10, 0.0, 0.0], [-0.05, 0.0, 0.0]])
    d = obj.signed_distance(P).distance
    pn = obj.signed_distance(P, sign="pseudonormal").distance
    w = obj.signed_distance(P, sign="winding").distance
    assert pn[0] > 0.0  # the pseudonormal test alone is wrong there
    np.testing.assert_allclose(d, w, atol=0.0)
    np.testing.assert_allclose(d[:2], [-0.005, -0.015], atol=1e-12)
    assert d[2] > 0.0 and d[3] > 0.0


def test_a_mesh_that_does_not_cross_itself_has_no_crossing_faces() -> None:
    ball = object_from_mesh(trimesh.creation.icosphere(subdivisions=3, radius=0.04), name="ball", units="m")
    assert len(ball.crossing_faces) == 0 and len(crossing_faces(ball.mesh)) == 0
    P = np.random.default_rng(0).uniform(-0.06, 0.06, size=(2000, 3))
    pn = ball.signed_distance(P, sign="pseudonormal").distance
    np.testing.assert_array_equal(ball.signed_distance(P).distance, pn)


@pytest.mark.parametrize("name", ["gamecontroller", "scissors", "train"])
def test_grab_meshes_that_cross_themselves_get_the_winding_numbers_sign(name: str) -> None:
    """Closed GRAB meshes that cross themselves: the pseudonormal test disagreed with the winding
    number at up to 62 of 40,000 points (the game controller, up to 25 mm deep); near their crossing
    faces the sign is now the winding number's."""
    obj = load_object(need_data("grab_objects") / f"{name}.stl", units="m")
    assert obj.watertight and len(obj.crossing_faces) > 0
    rng = np.random.default_rng(7)
    lo, hi = obj.mesh.bounds
    surface, _ = trimesh.sample.sample_surface(obj.mesh, 20_000, seed=5)
    near = surface + rng.normal(scale=0.003, size=(20_000, 3))
    P = np.vstack([rng.uniform(lo - 0.01, hi + 0.01, size=(20_000, 3)), near])
    w = obj.signed_distance(P, sign="winding").distance
    auto = obj.signed_distance(P).distance
    pn = obj.signed_distance(P, sign="pseudonormal").distance
    wrong_auto = int((np.sign(auto) != np.sign(w)).sum())
    assert wrong_auto <= 2 and wrong_auto < int((np.sign(pn) != np.sign(w)).sum())
