"""End-to-end tests of the synthesis pipeline (issue 4)."""

from __future__ import annotations

import json
import sys

import numpy as np
import pytest

from graspmatch import cli
from graspmatch.errors import NoGraspError, OptionError
from graspmatch.export.gltf import read_glb_nodes
from graspmatch.grasp_file import load_grasp_file
from graspmatch.pipeline import synthesize, write_outputs
from graspmatch.quality import evaluate_grasp


@pytest.fixture(scope="module")
def spray():
    return synthesize(None, poses=3, seed=0)


@pytest.fixture(scope="module")
def spray_out(spray, tmp_path_factory):
    out = tmp_path_factory.mktemp("spray")
    write_outputs(spray, out)
    return out


def test_default_query_gives_ranked_grasps(spray):
    assert spray.object["name"] == "spray_bottle"
    assert len(spray.candidates) == 3
    assert len(spray.grasps) >= 1
    Q = [g["quality"]["Q"] for g in spray.grasps]
    assert all(q > 0 for q in Q) and Q == sorted(Q, reverse=True)
    assert [g["rank"] for g in spray.grasps] == list(range(1, len(Q) + 1))
    for g in spray.rejected:
        assert g["quality"]["Q"] == 0 and g["quality"]["reason"]
    for g in spray.grasps:
        T = np.asarray(g["T_object_hand"])
        assert T.shape == (4, 4) and np.allclose(T[:3, :3].T @ T[:3, :3], np.eye(3), atol=1e-9)
        assert 0 <= g["contacts_achieved"] <= g["contacts_desired"]
        assert len(g["quality"]["alphas"]) == 5  # the gravity task's five wrenches
        assert g["max_penetration_m"] < 0.015  # never deeper than the pruning threshold
    # the best grasp is physically sound: shallow, several contacts with the thumb among them
    best = spray.grasps[0]
    touching = [c["name"] for c in best["contacts"] if abs(c["distance"]) <= 0.005]
    assert len(touching) >= 3


def test_seconds_per_stage_and_candidates(spray):
    for k in ("load", "features", "match", "align", "cluster", "refine", "quality", "total"):
        assert spray.seconds[k] >= 0
    assert spray.seconds["total"] >= sum(spray.seconds[k] for k in ("features", "align", "refine", "quality")) * 0.99
    for c in spray.candidates:
        assert c["triangle_matches"] >= c["after_contact_check"] >= c["alignments"] >= 0
        assert c["Ew"] > 0 and c["E"] > 0


def test_same_seed_same_result(spray):
    again = synthesize(None, poses=3, seed=0)
    assert [g["pose"] for g in again.grasps] == [g["pose"] for g in spray.grasps]
    assert [g["quality"]["Q"] for g in again.grasps] == pytest.approx([g["quality"]["Q"] for g in spray.grasps])
    assert again.candidates == spray.candidates


def test_outputs_are_valid_grasp_files_and_glbs(spray, spray_out):
    data = json.loads((spray_out / "grasps.json").read_text())
    assert data["format"] == "graspmatch.grasps" and data["version"] == 1
    assert (spray_out / data["object"]["path"]).exists()
    for i, g in enumerate(data["grasps"]):
        gf = load_grasp_file(spray_out / "grasps.json", index=i)
        ev = evaluate_grasp(gf, mass_kg=data["object"]["mass_kg"])
        assert ev.quality.Q >= 0
        nodes = read_glb_nodes(spray_out / g["glb"])
        assert "object" in nodes
        hand = [n for n in nodes if n.startswith("hand")]
        assert hand == ["hand"]  # one skinned hand (the default; --hand-geometry rigid gives 16 parts)
        assert g["animation"]["name"] == "reach_and_grasp" and len(g["openxr"]["joints"]) == 26
        assert np.allclose(nodes["object"].bounds, spray.mesh.bounds, atol=1e-6)


def test_cli_synthesize_table_and_json(monkeypatch, capsys, tmp_path):
    monkeypatch.setattr(sys, "argv", ["graspmatch", "synthesize", "--poses", "2", "--quiet", "--json"])
    with pytest.raises(SystemExit) as ex:
        cli.main()
    assert (ex.value.code or 0) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["format"] == "graspmatch.grasps" and len(data["candidates"]) == 2


def test_cli_bad_mesh_is_one_clear_line(monkeypatch, capsys, tmp_path):
    bad = tmp_path / "broken.stl"
    bad.write_bytes(b"not a mesh at all")
    monkeypatch.setattr(sys, "argv", ["graspmatch", "synthesize", str(bad), "--quiet"])
    with pytest.raises(SystemExit) as ex:
        cli.main()
    assert ex.value.code == 2
    err = capsys.readouterr().err
    assert "broken.stl" in err and "Traceback" not in err


def test_bad_options():
    with pytest.raises(OptionError, match="mode"):
        synthesize(None, mode="quick")
    with pytest.raises(OptionError, match="poses"):
        synthesize(None, poses=0)
    with pytest.raises(OptionError, match="tendons"):
        synthesize(None, tendons="robot")


def test_nothing_survives_names_the_stage():
    import trimesh

    # a 1.5 cm cube: no database grasp can be aligned on it
    with pytest.raises(NoGraspError, match="triangle matches") as ex:
        synthesize(trimesh.creation.box((0.015, 0.015, 0.015)), poses=2)
    assert "after the contact check" in str(ex.value)


def test_fast_mode_finds_at_least_as_many_alignments_as_paper():
    fast = synthesize("builtin:mouthwash_bottle", poses=3, mode="fast")
    paper = synthesize("builtin:mouthwash_bottle", poses=3, mode="paper", top=None)
    nf = {c["pose"]: c["alignments"] for c in fast.candidates}
    npap = {c["pose"]: c["alignments"] for c in paper.candidates}
    assert nf.keys() == npap.keys()
    assert all(nf[k] >= npap[k] for k in nf), (nf, npap)
    assert paper.parameters["tendons"] == "paper" and fast.parameters["tendons"] == "anatomical"


def test_python_api_matches_the_json(spray):
    import graspmatch

    r = graspmatch.synthesize(None, poses=3, seed=0)
    d = r.to_json()
    assert d["grasps"] == json.loads(json.dumps(d["grasps"]))  # plain JSON data
    assert [g["quality"]["Q"] for g in d["grasps"]] == pytest.approx([g["quality"]["Q"] for g in spray.grasps])


def test_fast_mode_goes_on_down_the_ranking_when_nothing_holds():
    from graspmatch.database.shapes import SHAPES

    region = json.dumps(SHAPES["spray_bottle"].region)
    # on the spray bottle's neck the best pose by E^w (mouse) has no valid alignment
    with pytest.raises(NoGraspError, match="mouse") as ex:
        synthesize("builtin:spray_bottle", region=region, poses=1, extra_poses=0)
    assert [c["pose"] for c in ex.value.candidates] == ["mouse"] and ex.value.candidates[0]["alignments"] == 0
    r = synthesize("builtin:spray_bottle", region=region, poses=1)
    assert r.candidates[0]["pose"] == "mouse" and not r.candidates[0]["extra"]
    assert r.candidates[0]["alignments"] == 0
    assert all(c["extra"] for c in r.candidates[1:]) and len(r.grasps) >= 1
    assert {g["pose"] for g in r.grasps} <= {c["pose"] for c in r.candidates[1:]}
