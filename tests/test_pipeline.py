"""End-to-end tests of the synthesis pipeline (issue 4)."""

from __future__ import annotations

import json
import sys

import numpy as np
import pytest

from graspmatch import cli
from graspmatch.database.store import load_database
from graspmatch.errors import NoGraspError, OptionError
from graspmatch.export.gltf import read_glb_nodes
from graspmatch.fallback import is_sound
from graspmatch.grasp import load_grasps
from graspmatch.pipeline import synthesize, write_outputs
from graspmatch.quality import evaluate
from graspmatch.ranking import distinct_first, record_up_order
from helpers import DATA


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
    # the first 3 poses; more only while fewer than min_ranked distinct sound grasps (graspmatch.ranking)
    assert [c["extra"] for c in spray.candidates[:3]] == [False] * 3
    assert all(c["fallback"]["step"] == "more-ranked" for c in spray.candidates[3:])
    assert len(spray.grasps) >= 2
    Q = [g.quality.Q for g in spray.grasps]
    assert all(q > 0 for q in Q)
    # fast mode: sound grasps that hold the task first, then the other sound ones, then the rest,
    # each group by the record's turn against gravity; then repeated placements behind the
    # distinct ones of their group (graspmatch.ranking)
    names = spray.hand.contact_names
    db = load_database()
    sound = lambda g: is_sound(g, names)  # noqa: E731
    assert spray.parameters["rank_record_up"] and not spray.parameters["keep_record_approach"]
    tol = spray.parameters["record_up_tolerance_rad"]
    assert tol == pytest.approx(np.radians(10.0))
    order, group = record_up_order(list(reversed(spray.grasps)), sound, lambda g: db.record(g.pose), "+z", tol)
    assert [id(g) for g in spray.grasps] == [id(g) for g in distinct_first(order, group)]
    groups = [group(g) for g in spray.grasps]
    assert groups == sorted(groups, reverse=True)
    assert groups[0] == (True, True)  # the first grasp is sound and holds the task
    assert [g.rank for g in spray.grasps] == list(range(1, len(Q) + 1))
    for g in spray.rejected:
        assert g.quality.Q == 0 and g.quality.reason and g.rank is None and g.quality.epsilon is None
    for g in spray.grasps:
        T = g.T
        assert T.shape == (4, 4) and np.allclose(T[:3, :3].T @ T[:3, :3], np.eye(3), atol=1e-9)
        assert 0 <= g.contacts_achieved <= g.contacts_desired
        assert g.contacts_achieved == len(g.touching())
        assert all(abs(c.distance) <= 0.005 for c in g.touching())  # Params.contact_achieved_m
        assert len(g.quality.alphas) == 5  # the gravity task's five wrenches
        assert g.quality.epsilon is not None and g.quality.epsilon >= 0
        assert g.max_penetration_m < 0.015  # never deeper than the pruning threshold
        # what re-evaluation needs, carried by the grasp (fast mode's preset)
        assert (g.mode, g.tendons, g.task, g.mu) == ("fast", "anatomical", "gravity", 0.5)
        assert g.object.mass_kg == spray.object["mass_kg"] and g.object.up == "+z"
    assert len(spray.grasps[0].touching()) >= 3


def test_contact_normals_are_the_way_out_from_the_surface(spray):
    """Each contact's normal is the signed distance's gradient there (objects.outward_directions):
    from the closest surface point toward the contact, outward, not the closest face's normal,
    which is a tie wherever the closest point lies on an edge."""
    obj = spray.graspable
    for g in spray.grasps:
        P = np.array([c.position for c in g.contacts])
        sd = obj.signed_distance(P)
        way = (P - sd.closest) / sd.distance[:, None]
        way /= np.linalg.norm(way, axis=1, keepdims=True)
        N = np.array([c.normal for c in g.contacts])
        assert np.allclose(np.linalg.norm(N, axis=1), 1.0)
        assert np.einsum("ij,ij->i", N, way).min() > 1.0 - 1e-9


def test_seconds_per_stage_and_candidates(spray):
    for k in ("load", "features", "match", "align", "cluster", "refine", "quality", "total"):
        assert spray.seconds[k] >= 0
    assert spray.seconds["total"] >= sum(spray.seconds[k] for k in ("features", "align", "refine", "quality")) * 0.99
    for c in spray.candidates:
        assert c["triangle_matches"] >= c["after_contact_check"] >= c["alignments"] >= 0
        assert c["Ew"] > 0 and c["E"] > 0


def test_same_seed_same_result(spray):
    again = synthesize(None, poses=3, seed=0)
    assert [g.to_json() for g in again.grasps] == [g.to_json() for g in spray.grasps]
    assert again.candidates == spray.candidates


def test_outputs_re_evaluate_exactly_and_glbs(spray, spray_out):
    data = json.loads((spray_out / "grasps.json").read_text())
    assert data["format"] == "graspmatch.grasps" and data["version"] == 2
    assert (spray_out / data["object"]["path"]).exists()
    loaded = load_grasps(spray_out / "grasps.json")
    assert len(loaded) == len(spray.grasps)
    for g, gf, mine in zip(data["grasps"], loaded, spray.grasps, strict=True):
        assert gf.object_path() == spray_out / "object.ply" and gf.object.units == "m"
        ev = evaluate(gf)  # everything from the file: the synthesised Q and epsilon come back
        assert ev.quality.Q == pytest.approx(mine.quality.Q, rel=1e-9)
        assert ev.epsilon.epsilon == pytest.approx(mine.quality.epsilon, rel=1e-9, abs=1e-12)
        # the mesh the file names (loaded by the object loader) gives the same mass properties
        bare = gf.model_copy(
            update={"object": gf.object.model_copy(update={"center_of_mass": None, "torque_scale_m": None})}
        )
        ev2 = evaluate(bare)
        assert ev2.object.com_source == "mesh"
        assert ev2.quality.Q == pytest.approx(mine.quality.Q, rel=1e-9)
        assert ev2.epsilon.epsilon == pytest.approx(mine.quality.epsilon, rel=1e-9, abs=1e-12)
        nodes = read_glb_nodes(spray_out / g["glb"])
        assert "object" in nodes
        hand = [n for n in nodes if n.startswith("hand")]
        assert hand == ["hand"]  # one skinned hand (the default; --hand-geometry rigid gives 16 parts)
        assert len(g["openxr"]["joints"]) == 26
        assert g.get("animation") is None  # opt-in (synthesize --animation); tests/test_grasp_assets.py
        assert np.allclose(nodes["object"].bounds, spray.mesh.bounds, atol=1e-6)


def test_cli_synthesize_table_and_json(monkeypatch, capsys, tmp_path):
    monkeypatch.setattr(sys, "argv", ["graspmatch", "synthesize", "--poses", "2", "--quiet", "--json"])
    with pytest.raises(SystemExit) as ex:
        cli.main()
    assert (ex.value.code or 0) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["format"] == "graspmatch.grasps" and len(data["candidates"]) >= 2
    assert not any(c["extra"] for c in data["candidates"][:2])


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
    msg = str(ex.value)
    assert "after the contact check" in msg
    # one entry per pose (the fallback's attempts folded in), at most 10 poses named: a line a
    # user can read (it listed every attempt, ~150 of them, before)
    poses = {c["pose"] for c in ex.value.candidates}
    assert len(ex.value.candidates) > len(poses)  # the fallback tried poses again
    assert msg.count("after the collision check") == min(len(poses), 10)
    assert len(msg) < 2500


def test_a_flat_card_gets_a_sheets_mass_and_says_so():
    """A card encloses next to no volume: the gravity task uses a 0.5 mm sheet's mass (0.5 x area x
    0.5 mm x 500 kg/m^3 = 2.5 g for 10 x 10 cm), and the result says so, instead of a task force of
    ~1e-8 N and Q in the billions."""
    import trimesh

    card = trimesh.creation.box((0.1, 0.1, 1e-9))
    r = synthesize(card, units="m", poses=2, seed=0)
    assert r.object["mass_kg"] == pytest.approx(0.5 * 0.02 * 5e-4 * 500.0, rel=1e-6)
    assert any("0.5 mm sheet's, 2.5 g: pass --mass KG" in w for w in r.warnings)
    assert all(g.quality.Q < 1e5 for g in r.grasps)  # a 2.5 g task, not a 1e-9 kg one
    # a given mass is used as given, with no such warning
    r = synthesize(card, units="m", poses=2, seed=0, mass_kg=0.01)
    assert r.object["mass_kg"] == 0.01 and not any("sheet" in w for w in r.warnings)


def test_a_long_object_lying_diagonally_gets_a_sound_grasp():
    """A 1 m broom handle (2.5 cm across) lying diagonally in its file: beyond hand scale, taken
    as a long object and grasped somewhere along it.  Its 40 side triangles are as long as the rod
    (the distance grid cuts them into pieces: 28 s for a 50 cm rod before, 413 s for a 1 m one)."""
    import trimesh

    from graspmatch.objects import LongObjectWarning
    from graspmatch.params import Params

    m = trimesh.creation.cylinder(radius=0.0125, height=1.0, sections=40)
    R = trimesh.transformations.rotation_matrix(np.pi / 4, [0.0, 1.0, 0.0])
    m.apply_transform(R)
    with pytest.warns(LongObjectWarning, match="100 cm long, 2.5 cm across"):
        r = synthesize(m, units="m", seed=0)
    assert r.grasps, r.warnings
    best = r.grasps[0]
    assert is_sound(best, [c.name for c in best.contacts]) and best.quality.Q > 0.0
    # the achieved contacts lie on the rod (within the contact tolerance of it), wherever along it
    P = np.array([c.position for c in best.contacts if c.achieved])
    axis = R[:3, 2]  # the cylinder's axis, z before the turn
    tol = Params().contact_achieved_m + 1e-9
    assert np.all(np.linalg.norm(np.cross(P, axis), axis=1) <= 0.0125 + tol)
    assert np.all(np.abs(P @ axis) <= 0.5 + tol)


def test_fast_mode_finds_at_least_as_many_alignments_as_paper():
    fast = synthesize("builtin:mouthwash_bottle", poses=3, mode="fast")
    paper = synthesize("builtin:mouthwash_bottle", poses=3, mode="paper", top=None)
    # (the poses past the plan that fast mode adds for a few ranked grasps aside: graspmatch.ranking)
    nf = {c["pose"]: c["alignments"] for c in fast.candidates if "fallback" not in c}
    npap = {c["pose"]: c["alignments"] for c in paper.candidates}
    assert nf.keys() == npap.keys()
    assert all(nf[k] >= npap[k] for k in nf), (nf, npap)
    assert paper.parameters["tendons"] == "paper" and fast.parameters["tendons"] == "anatomical"
    assert {g.mode for g in paper.grasps + paper.rejected} == {"paper"}
    assert {g.tendons for g in paper.grasps + paper.rejected} == {"paper"}
    assert paper.parameters["search"] == "paper" and fast.parameters["search"] == "indexed"


def test_python_api_matches_the_json(spray):
    import graspmatch

    r = graspmatch.synthesize(None, poses=3, seed=0)
    d = r.to_json()
    assert d["grasps"] == json.loads(json.dumps(d["grasps"]))  # plain JSON data
    assert d["grasps"] == [g.to_json() for g in spray.grasps]
    old_fields = {
        "pose",
        "cluster",
        "cluster_size",
        "quality",
        "T_object_hand",
        "joint_angles",
        "contacts",
        "contacts_achieved",
        "contacts_desired",
        "max_penetration_m",
        "match",
        "hand",
        "object",
        "rank",
    }
    new_fields = {"task", "mu", "tendons", "mode", "format", "version"}
    assert old_fields | new_fields <= set(d["grasps"][0])
    assert set(d["grasps"][0]["quality"]) == {"Q", "alphas", "epsilon", "reason"}


def test_fast_mode_goes_on_down_the_ranking_when_nothing_holds():
    """Properties of the extra-pose rule that hold on any machine and seed: without extra poses
    only the first pose is tried; with them, poses are tried in E^w order (marked extra) until one
    gives a grasp that holds the task (Q > 0), and every ranked grasp comes from that pose.  (Which
    poses find a grasp on the spray bottle's neck depends on the draw, so no count is asserted.)"""
    from graspmatch.database.shapes import SHAPES
    from graspmatch.params import Params

    EXTRA_POSES = int(Params.preset("fast").extra_poses)

    region = json.dumps(SHAPES["spray_bottle"].region)

    def run(**kw):
        try:
            r = synthesize("builtin:spray_bottle", region=region, poses=1, fallback=False, **kw)
        except NoGraspError as e:
            return e.candidates, [], []
        return r.candidates, r.grasps, r.rejected

    cands0, ranked0, _ = run(extra_poses=0)
    assert len(cands0) == 1 and not cands0[0]["extra"]
    cands, ranked, rejected = run()
    assert cands[0]["pose"] == cands0[0]["pose"] and not cands[0]["extra"]
    assert all(c["extra"] for c in cands[1:]) and 1 <= len(cands) <= 1 + EXTRA_POSES
    assert [c["Ew"] for c in cands] == sorted(c["Ew"] for c in cands)
    holds = [c["pose"] for c in cands if any(g.pose == c["pose"] for g in ranked)]
    if ranked0:  # the first pose holds: nothing more is tried
        assert len(cands) == 1 and holds == [cands[0]["pose"]]
    elif ranked:  # stopped at the first pose that holds
        assert holds == [cands[-1]["pose"]]
        assert all(g.pose == cands[-1]["pose"] and g.quality.Q > 0 for g in ranked)
    else:  # nothing holds: every extra pose was tried
        assert len(cands) == 1 + EXTRA_POSES
    assert all(g.quality.Q <= 0 for g in rejected)
    r2 = run(extra_poses=2)[0]
    assert [c["pose"] for c in r2] == [c["pose"] for c in cands[: len(r2)]] and len(r2) <= 3


@pytest.mark.skipif(not (DATA / "ycb" / "007_tuna_fish_can.ply").is_file(), reason="needs ../shared/data/ycb")
def test_settle_leaves_every_cluster_grasp_no_deeper():
    """refine.settle (fast mode's settle_rounds): each cluster's grasp refined again while deeper
    than settle_above_m is kept only when shallower and as sound, so the same cluster's grasp is
    never deeper with it than without it, and a grasp deeper than 1 mm without it is shallower or
    unchanged (any machine, any draw: alignment and clustering do not see it)."""
    from graspmatch.params import Params

    assert Params.preset("paper").settle_rounds == 0 and Params.preset("fast").settle_rounds == 2
    mesh = DATA / "ycb" / "007_tuna_fish_can.ply"
    off = synthesize(mesh, units="m", seed=0, settle_rounds=0)
    on = synthesize(mesh, units="m", seed=0)
    with pytest.raises(OptionError, match="settle_rounds"):
        synthesize(mesh, units="m", settle_rounds=-1)

    def by_cluster(res):
        out: dict = {}
        for g in [*res.grasps, *res.rejected]:
            out.setdefault((g.pose, g.cluster, str(g.relaxed), str(g.fallback)), []).append(g)
        return {k: v[0] for k, v in out.items() if len(v) == 1}

    a, b = by_cluster(off), by_cluster(on)
    common = sorted(set(a) & set(b))
    assert common  # the first poses' attempts are the same in both runs
    for k in common:
        pa, pb = a[k].max_penetration_m, b[k].max_penetration_m
        assert pb <= pa + 1e-12, (k, pa, pb)
        if pa <= Params().settle_above_m:  # not settled: the very same grasp
            assert np.array_equal(a[k].q, b[k].q) and np.array_equal(a[k].T, b[k].T)
        elif pb < pa:  # settled: as sound as before, Q > 0
            assert b[k].quality.Q > 0
            assert is_sound(b[k], on.hand.contact_names) or not is_sound(a[k], off.hand.contact_names)


def test_outputs_do_not_depend_on_the_number_of_writers(spray, tmp_path):
    """The GLBs (animated) and grasps.json are the same byte for byte with 1 and 2 writer
    processes: the animation planner's budget counts checks, never time."""
    spray2 = type(spray)(**{**spray.__dict__, "grasps": spray.grasps[:3]})
    one, two = tmp_path / "one", tmp_path / "two"
    files1 = write_outputs(spray2, one, animation=True, jobs=1)
    files2 = write_outputs(spray2, two, animation=True, jobs=2)
    assert [p.name for p in files1] == [p.name for p in files2] == ["grasps.json"] + [
        f"grasp_{i:02d}.glb" for i in range(1, 4)
    ]
    for a, b in zip(files1, files2, strict=True):
        assert a.read_bytes() == b.read_bytes(), a.name
    data = json.loads((two / "grasps.json").read_text())
    assert [g["glb"] for g in data["grasps"]] == ["grasp_01.glb", "grasp_02.glb", "grasp_03.glb"]
    for g in data["grasps"]:  # within the bound unless the grasp pose itself is deeper
        a = g["animation"]
        assert a["within_bound"] or a["final_penetration_m"] > a["penetration_bound_m"], (g["rank"], a)


def test_a_result_crosses_processes_without_its_distance_tree(spray):
    """Batch and experiments workers send results back pickled: the object synthesis ran on (its
    igl tree cannot be pickled) stays behind, everything grasps.json holds arrives."""
    import pickle

    assert spray.graspable is not None
    back = pickle.loads(pickle.dumps(spray))
    assert back.graspable is None
    assert back.to_json() == spray.to_json()
