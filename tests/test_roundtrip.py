"""Round trip on real meshes (issue 12): ``graspmatch quality`` gives back every grasp's own Q and
epsilon, as ``synthesize`` computed them, also for an object read with ``--up +y`` and one read
with ``--units mm``."""

from __future__ import annotations

import json
import warnings

import pytest
import trimesh

from graspmatch.commands import quality as quality_command
from graspmatch.transforms import make_T, rotation_world_object
from helpers import DATA, invoke

YCB = DATA / "ycb"
#: The five meshes: the first is turned to y-up (read with up="+y"), the second written in mm.
MESHES = ("006_mustard_bottle", "010_potted_meat_can", "025_mug", "005_tomato_soup_can", "004_sugar_box")
REL = 1e-9

pytestmark = pytest.mark.skipif(not YCB.is_dir(), reason=f"real meshes not found ({YCB} is absent)")


def _prepare(name: str, tmp) -> tuple[str, str, str]:
    """(mesh path, units, up) of the query for ``name``."""
    src = YCB / f"{name}.ply"
    if name == MESHES[0]:  # y-up copy: the file's +y is the object's up
        mesh = trimesh.load(src, force="mesh")
        mesh.apply_transform(make_T(rotation_world_object("+y").T))  # file z (up) -> file y
        path = tmp / f"{name}_yup.ply"
        mesh.export(path)
        return str(path), "m", "+y"
    if name == MESHES[1]:  # millimetre copy
        mesh = trimesh.load(src, force="mesh")
        mesh.apply_scale(1000.0)
        path = tmp / f"{name}_mm.ply"
        mesh.export(path)
        return str(path), "mm", "+z"
    return str(src), "m", "+z"


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    from graspmatch.pipeline import synthesize, write_outputs

    tmp = tmp_path_factory.mktemp("roundtrip")
    out = {}
    for name in MESHES:
        path, units, up = _prepare(name, tmp)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # mesh repairs on the scans
            res = synthesize(path, units=units, up=up, poses=2, top=5, seed=0)
        folder = write_outputs(res, tmp / name)[0]  # grasps.json beside object.ply (metres)
        # the same result as `synthesize --json` prints it, without the centre of mass and torque
        # scale: quality must load the mesh file itself (its units, its up axis) to get them
        data = res.to_json()
        for g in data["grasps"]:
            g["object"].update(center_of_mass=None, torque_scale_m=None)
        bare = tmp / f"{name}_bare.json"
        bare.write_text(json.dumps(data))
        out[name] = (res, units, up, [folder, bare])
    return out


def _quality_json(path) -> list[dict]:
    code, res = invoke([quality_command], "quality", str(path), "--json")
    assert code == 0, res.output
    return json.loads(res.stdout)  # warnings go to stderr


@pytest.mark.parametrize("name", MESHES)
def test_quality_gives_back_each_grasps_Q_and_epsilon(runs, name):
    res, units, up, files = runs[name]
    assert res.grasps, f"{name}: no ranked grasp"
    assert {(g.object.units, g.object.up) for g in res.grasps} == {(units, up)}
    for path in files:
        got = _quality_json(path)
        assert [d["rank"] for d in got] == [g.rank for g in res.grasps]
        for d, g in zip(got, res.grasps, strict=True):
            assert d["up"] == up and d["tendons"] == g.tendons == "anatomical" and d["mu"] == g.mu
            assert d["Q"] == pytest.approx(g.quality.Q, rel=REL, abs=0.0), (path, g.rank)
            assert d["epsilon"] == pytest.approx(g.quality.epsilon, rel=REL, abs=1e-15), (path, g.rank)
            assert d["mass_kg"] == pytest.approx(g.object.mass_kg, rel=REL)
        if path.name.endswith("_bare.json"):
            assert {d["torque_scale_source"] for d in got} == {"mesh"}  # loaded with units and up


def test_the_up_axis_matters(runs):
    """Read with another up axis, the y-up mustard bottle's grasps get other Q: quality does use
    the up axis the grasp carries."""
    res, _, _, files = runs[MESHES[0]]
    data = json.loads(files[0].read_text())
    for g in data["grasps"]:
        g["object"]["up"] = "+z"
    wrong = files[0].parent / "wrong_up.json"
    wrong.write_text(json.dumps(data))
    got = _quality_json(wrong)
    assert any(abs(d["Q"] - g.quality.Q) > 1e-3 * g.quality.Q for d, g in zip(got, res.grasps, strict=True))
