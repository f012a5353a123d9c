"""Matching scores E (Eq. 1) and E^w (Eq. 3), the ``match`` command, and the paper's discrimination
experiment (Fig. 17, 18) on the built-in database and on real scanned objects."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest
import trimesh

from graspmatch.database.shapes import SHAPES
from graspmatch.database.store import load_database
from graspmatch.errors import MeshError, OptionError
from graspmatch.features import feature_dist, scaled
from graspmatch.match import match_scores, neighbour_scale, query_features
from graspmatch.objects import load_object, object_from_mesh
from graspmatch.params import Params
from graspmatch.query import load_query
from graspmatch.region import RegionError, region_from_dict
from helpers import DATA, invoke

#: Real objects nobody here made, with the built-in poses of the matching kind (issue 3).
REAL_OBJECTS = (
    ("ycb/054_softball.ply", ("softball",)),
    ("ycb/055_baseball.ply", ("baseball",)),
    ("ycb/056_tennis_ball.ply", ("small_ball",)),
    ("ycb/025_mug.ply", ("mug",)),
    ("ycb/005_tomato_soup_can.ply", ("sauce_jar", "jelly_jar")),
    ("grab_objects/lightbulb.stl", ("light_bulb",)),
    ("grab_objects/waterbottle.stl", ("water_bottle",)),
    ("grab_objects/mouse.stl", ("mouse",)),
    ("grab_objects/phone.stl", ("phone",)),
)


def run_cli(*args: object):
    """Invoke ``graspmatch match ...`` as ``graspmatch.cli.main`` does (errors -> exit 2)."""
    from graspmatch.commands import match as match_cmd

    return invoke([match_cmd], *args)


@pytest.fixture(scope="module")
def db():
    """The built-in database with its features and weights loaded (cache built if stale)."""
    d = load_database()
    d.pose_features()
    return d


def _rank_of(scores, kinds, key):
    """1-based rank by ``key`` of the best pose among ``kinds``."""
    order = sorted(scores, key=lambda s: (getattr(s, key), s.pose))
    return min(k for k, s in enumerate(order, 1) if s.pose in kinds)


# ----------------------------------------------------------------------------- the scores
@pytest.mark.parametrize("mode", ["paper", "fast"])
def test_scores_equal_brute_force(db, mode):
    """E is the mean Dist (Eq. 2) from each hand feature to its nearest object feature (paper
    mode; fast mode: the mean of the 8 nearest, rescaled), E^w the w-weighted mean (Eq. 3):
    checked against an exhaustive search."""
    params = Params.preset(mode)
    k = params.match_neighbours
    assert k == (1 if mode == "paper" else 8)
    obj = object_from_mesh(SHAPES["small_ball"].build(), name="small_ball")
    q = query_features(obj, None, params)
    scores = {s.pose: s for s in match_scores(db, q, params)}
    feats = dict(zip(db.names, db.pose_features(params), strict=True))
    for pose in ("mug", "drill"):
        pf = feats[pose]
        dists = [np.sort(feature_dist(v, q.features.values, params.alpha_m_per_rad))[:k] for v in pf.values]
        nearest = np.array([d.mean() for d in dists]) * neighbour_scale(k)
        assert scores[pose].E == pytest.approx(nearest.mean(), rel=1e-9)
        assert scores[pose].Ew == pytest.approx((pf.weights * nearest).sum() / pf.weights.sum(), rel=1e-9)
        assert scores[pose].E > 0
    # scaled features: Euclidean distance there is Dist
    a, b = q.features.values[:50], q.features.values[50:100]
    np.testing.assert_allclose(np.linalg.norm(scaled(a) - scaled(b), axis=1), feature_dist(a, b), rtol=1e-12)


@pytest.mark.parametrize("mode", ["paper", "fast"])
def test_a_long_object_keeps_its_long_pairs_out_of_the_tree_and_the_same_scores(db, mode):
    """On an object longer than NEAR_FEATURE_M the features' tree holds only the shorter pairs,
    and the scores are the same numbers as with one tree over every pair; a hand feature whose
    neighbours could be long pairs (here: made 29 cm long) gets them from the second tree."""
    from graspmatch.match import NEAR_FEATURE_M, QueryFeatures, _feature_tree, nearest_distances

    params = Params.preset(mode)
    obj = object_from_mesh(trimesh.creation.cylinder(radius=0.02, height=0.5, sections=24), name="rod")
    q = query_features(obj, None, params)
    long_ = q.features.values[:, 0] > NEAR_FEATURE_M
    assert q.near_m == NEAR_FEATURE_M and 0.05 < long_.mean() < 0.5
    assert q.tree.n == int((~long_).sum())
    every = QueryFeatures(q.points, q.features, _feature_tree(q.features.scaled(params.alpha_m_per_rad)), q.surface)
    for a, b in zip(match_scores(db, q, params), match_scores(db, every, params), strict=True):
        assert (a.pose, a.E, a.Ew) == (b.pose, b.E, b.Ew)
    assert "far_tree" not in q.__dict__  # no hand feature of the database needed the long pairs
    k = int(params.match_neighbours or 1)
    x = scaled(db.pose_features(params)[0].values, params.alpha_m_per_rad)
    x[:, 0] += 0.29 - x[:, 0].max()  # the longest 29 cm: next to the longest pairs of the tree
    np.testing.assert_array_equal(nearest_distances(q, x, k), nearest_distances(every.tree, x, k))
    assert q.__dict__["far_tree"].n == int(long_.sum())


def test_scores_sorted_and_complete(db):
    q = load_query("builtin:spray_bottle")
    scores = match_scores(db, query_features(q.object, q.region))
    assert sorted(s.pose for s in scores) == sorted(db.names)
    ew = [s.Ew for s in scores]
    assert ew == sorted(ew)
    assert all(0 < s.E < 0.01 and 0 < s.Ew < 0.01 for s in scores)  # Dist of near features: < 1 cm


# ----------------------------------------------------------------------------- the command
def test_match_json_is_the_only_stdout(db):
    code, res = run_cli("match", "--json")
    assert code == 0, res.output
    scores = json.loads(res.stdout)
    assert isinstance(scores, list) and len(scores) == 17
    assert all(set(s) == {"pose", "E", "Ew"} for s in scores)
    assert {s["pose"] for s in scores} == set(db.names)
    assert [s["Ew"] for s in scores] == sorted(s["Ew"] for s in scores)
    q = load_query(None)
    assert q.label == "builtin:spray_bottle" and q.region is None
    direct = match_scores(db, query_features(q.object, None))
    assert [s["pose"] for s in scores] == [s.pose for s in direct]
    np.testing.assert_allclose([s["Ew"] for s in scores], [s.Ew for s in direct], rtol=1e-12)

    code, res = run_cli("match", "--json", "--top", "3")
    assert code == 0 and json.loads(res.stdout) == scores[:3]


def test_match_table_lists_every_pose(db):
    code, res = run_cli("match", "builtin:mug", "--region", "builtin")
    assert code == 0, res.output
    assert "E^w (mm)" in res.output and "built-in region" in res.output
    for name in db.names:
        assert name in res.output
    q = load_query("builtin:mug", region="builtin")
    assert q.region is not None and q.region.box is not None
    best = match_scores(db, query_features(q.object, q.region))[0]
    first_row = next(line for line in res.output.splitlines() if line.strip().startswith("│    1 │"))
    assert best.pose in first_row and f"{best.Ew * 1000:.4f}" in first_row


def test_match_mesh_file_with_units(tmp_path, db):
    mesh = SHAPES["baseball"].build()
    mesh.apply_scale(1000.0)  # the file is in millimetres
    path = tmp_path / "ball_mm.ply"
    mesh.export(path)
    code, res = run_cli("match", path, "--units", "mm", "--json")
    assert code == 0, res.output
    from_file = {s["pose"]: s for s in json.loads(res.stdout)}
    built = {s.pose: s for s in match_scores(db, query_features(object_from_mesh(SHAPES["baseball"].build()), None))}
    for pose, s in built.items():
        assert from_file[pose]["E"] == pytest.approx(s.E, rel=1e-3)
        assert from_file[pose]["Ew"] == pytest.approx(s.Ew, rel=1e-3)
    region = tmp_path / "top.json"
    region.write_text(json.dumps({"halfspace": {"point": [0, 0, 0], "normal": [0, 0, 1]}}))
    code, res = run_cli("match", path, "--units", "mm", "--region", region, "--json", "--top", "2")
    assert code == 0, res.output
    assert len(json.loads(res.stdout)) == 2


def test_match_errors(tmp_path):
    code, res = run_cli("match", "builtin:teapot")
    assert code == 2 and isinstance(res.exception, OptionError)
    assert "spray_bottle" in str(res.exception) and "mug" in str(res.exception)
    path = tmp_path / "ball.stl"
    trimesh.creation.icosphere(radius=0.03).export(path)
    code, res = run_cli("match", path, "--units", "m", "--region", "builtin")
    assert code == 2 and isinstance(res.exception, OptionError) and "builtin:NAME" in str(res.exception)
    code, res = run_cli("match", path, "--units", "m", "--region", '{"sphere": {"center": [1, 1, 1], "radius": 0.01}}')
    assert code == 2 and isinstance(res.exception, RegionError)
    code, res = run_cli("match", tmp_path / "missing.obj")
    assert code == 2 and isinstance(res.exception, MeshError) and "missing.obj" in str(res.exception)
    code, res = run_cli("match", path, "--units", "km")
    assert code == 2 and isinstance(res.exception, OptionError)
    code, res = run_cli("match", "--top", "0")
    assert code == 2 and "--top" in res.output  # usage error
    code, res = run_cli("match", "--database", tmp_path)
    assert code == 2 and "no database.json" in str(res.exception)


# ----------------------------------------------------------------------------- Fig. 17 / 18
@pytest.fixture(scope="module")
def discrimination(db):
    """E[i, j] and Ew[i, j]: pose i against the region of built-in object j (Fig. 17, 18)."""
    params = Params()
    n = len(db)
    E = np.zeros((n, n))
    Ew = np.zeros((n, n))
    for j, rec in enumerate(db.records):
        region = None if rec.region is None else region_from_dict(rec.region, f"region of {rec.name}")
        q = query_features(db.object(rec), region, params)
        for s in match_scores(db, q, params):
            i = db.names.index(s.pose)
            E[i, j], Ew[i, j] = s.E, s.Ew
    ranks = {}
    for key, M in (("E", E), ("Ew", Ew)):
        # rank of the own pose among all poses for each object (1 = best)
        ranks[key] = np.array([1 + int((M[:, j] < M[j, j]).sum()) for j in range(n)])
    summary = {
        key: {
            "top1": int((r == 1).sum()),
            "top3": int((r <= 3).sum()),
            "mean_rank": float(r.mean()),
            "ranks": dict(zip(db.names, r.tolist(), strict=True)),
        }
        for key, r in ranks.items()
    }
    print("\ndiscrimination experiment (own pose rank per object):", json.dumps(summary, indent=1))
    return E, Ew, summary


def test_discrimination_weighted_ranks_better_on_average(discrimination):
    """E^w ranks each object's own pose better on average than E does (the point of Eq. 3)."""
    E, Ew, s = discrimination
    assert E.shape == (17, 17) and np.isfinite(E).all() and (E > 0).all() and (Ew > 0).all()
    assert s["Ew"]["mean_rank"] < s["E"]["mean_rank"], s
    assert s["Ew"]["top3"] >= s["E"]["top3"], s


def test_discrimination_meets_issue_thresholds(discrimination):
    """Issue 3: with E^w the own pose ranks first for >= 12 of 17 objects and in the top 3 for
    >= 16, and E^w does better than E."""
    _, _, s = discrimination
    assert s["Ew"]["top1"] >= 12, s["Ew"]
    assert s["Ew"]["top3"] >= 16, s["Ew"]
    # "E^w does better than E": never worse on top-1 / top-3 and a better mean rank of the own pose
    assert s["Ew"]["top1"] >= s["E"]["top1"] and s["Ew"]["top3"] >= s["E"]["top3"], s
    assert s["Ew"]["mean_rank"] < s["E"]["mean_rank"], s


# ----------------------------------------------------------------------------- real objects
@pytest.fixture(scope="module")
def real_ranks(db):
    if not DATA.is_dir():
        pytest.skip(f"shared data folder {DATA} is absent")
    missing = [f for f, _ in REAL_OBJECTS if not (DATA / f).is_file()]
    if missing:
        pytest.skip(f"shared data files missing: {', '.join(missing)}")
    out = {}
    for f, kinds in REAL_OBJECTS:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            obj = load_object(DATA / f, units="m")
        scores = match_scores(db, query_features(obj, None))
        out[f] = {
            "Ew": _rank_of(scores, kinds, "Ew"),
            "E": _rank_of(scores, kinds, "E"),
            "best3": [s.pose for s in scores[:3]],
        }
    print("\nreal objects, rank of the pose of the matching kind:", json.dumps(out, indent=1))
    return out


def test_real_objects_matching_kind_in_top3(real_ranks):
    """Issue 3: the pose of the matching kind is in the top 3 by E^w for >= 6 of the 9 objects."""
    top3 = [f for f, r in real_ranks.items() if r["Ew"] <= 3]
    assert len(real_ranks) == 9
    assert len(top3) >= 6, real_ranks


def test_neighbour_scale_matches_a_poisson_process():
    """The k-nearest rescaling gives the nearest's expected distance: checked on a uniform
    random 3-D point cloud (a Poisson process), within 2 %."""
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(0)
    X = rng.random((200_000, 3))
    Y = 0.25 + 0.5 * rng.random((5000, 3))  # away from the box's faces
    tree = cKDTree(X)
    d, _ = tree.query(Y, k=16)
    assert neighbour_scale(1) == 1.0
    assert d.mean(axis=1).mean() * neighbour_scale(16) == pytest.approx(d[:, 0].mean(), rel=0.02)
