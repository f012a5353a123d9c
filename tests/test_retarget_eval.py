"""The leave-one-object-out evaluation (graspmatch.experiments.human): its database view and its rows."""

from __future__ import annotations

import numpy as np
import pytest

from graspmatch.database.store import Database, compute_pose_features, load_database
from graspmatch.experiments.human import LeaveOutDatabase, LeaveOutWeights, object_of
from graspmatch.params import Params
from helpers import DATA


def test_leave_out_weights_equal_a_database_built_without_the_object():
    """Weights recomputed without one object's poses equal Eq. 5 computed on the smaller database."""
    params = Params()
    db = load_database("builtin")
    loo = LeaveOutWeights(db, params)
    full = db.pose_features(params)
    for i, (_, f) in enumerate(loo.without(set())):
        np.testing.assert_allclose(f.weights, full[i].weights, rtol=1e-12)
    held = object_of(db.records[3])
    view = LeaveOutDatabase(db, loo, {held})
    assert len(view) == len(db) - 1 and held not in {object_of(r) for r in view.records}
    small = Database(db.root, list(view.records), "small")
    small._objects = db._objects
    expect = compute_pose_features(small, params)
    for got, exp in zip(view.pose_features(params), expect, strict=True):
        np.testing.assert_allclose(got.values, exp.values)
        np.testing.assert_allclose(got.weights, exp.weights, rtol=1e-9)
        assert got.epsilon == exp.epsilon


def test_synthesis_hand_is_the_records_own():
    """The records' shared hand size is the one synthesis poses; mixed sizes fall back to the default."""
    from graspmatch.hand.anatomy import HandParams

    db = load_database("builtin")
    assert db.hand_params() == HandParams()
    small = [
        r.model_copy(update={"hand": r.hand.model_copy(update={"length_m": 0.151, "breadth_m": 0.102})})
        for r in db.records
    ]
    same = Database(db.root, small, "retargeted")
    assert same.hand_params() == HandParams(0.151, 0.102, "right")
    mixed = Database(db.root, small[:3] + db.records[3:], "mixed")
    assert mixed.hand_params() == HandParams()


@pytest.mark.skipif(
    not (DATA / "ycb_affordance" / "grasps").is_dir() or not (DATA / "graspit_manohand").is_dir(),
    reason="../shared/data (ycb_affordance, ycb, graspit_manohand) is absent",
)
def test_leave_one_object_out_rows_and_jobs(tmp_path):
    """Two objects (tuna can, sugar box), two grasps each: every row follows the protocol (scores
    and references are IoUs, an object's score the best of its top 3, the reference the median of
    the nearest-other IoUs) and two worker processes give the same rows as one."""
    import shutil

    from graspmatch.experiments.human import evaluate_human_database
    from graspmatch.retarget.importer import import_ycb_affordance

    grasps = tmp_path / "grasps"
    grasps.mkdir()
    for name in ("obj_5_grasp_0", "obj_5_grasp_3", "obj_2_grasp_0", "obj_2_grasp_6"):
        shutil.copyfile(DATA / "ycb_affordance" / "grasps" / f"{name}.pickle", grasps / f"{name}.pickle")
    out = tmp_path / "db"
    import_ycb_affordance(grasps, DATA / "ycb", DATA / "graspit_manohand", out, processes=1)
    runs = [evaluate_human_database(out, data_dir=DATA, poses=2, jobs=j) for j in (1, 2)]
    assert _same_rows(runs[0]["objects"], runs[1]["objects"])
    rows = runs[0]["objects"]
    assert [r["object"] for r in rows] == sorted(r["object"] for r in rows)
    for r in rows:
        assert r["human_grasps"] >= 2 and 0.0 <= r["reference"] <= 1.0
        for label in ("human", "builtin"):
            s = r[label]
            assert len(s["top3_scores"]) == len(s["top3_poses"]) <= 3
            assert s["score"] == max(s["top3_scores"], default=0.0)
            assert all(0.0 <= x <= 1.0 for x in s["top3_scores"])
            assert s["reaches_reference"] == (s["score"] >= r["reference"])
            assert len(s["palm_elevation_deg"]) == len(s["top3_poses"])
            assert all(-90.0 <= e <= 90.0 for e in s["palm_elevation_deg"])
        assert len(r["human_palm_elevation_deg"]) == r["human_grasps"]
        # the held-out object's own grasps are never candidates
        assert not any(p.startswith(r["object"]) for p in r["human"]["top3_poses"])
    summ = runs[0]["summary"]
    assert summ["objects"] == 2 and summ["poses_in_database"] <= 4
    assert runs[1]["timing"]["jobs"] == 2
    # imported by the Python API: no held.json, so no count of records that drop their object
    assert summ["records_dropping_own_object"] is None
    from graspmatch.database.held import simulate_database
    from graspmatch.database.store import load_database
    from graspmatch.experiments.human import _dropped_count

    verdicts, _ = simulate_database(load_database(out), jobs=1)
    assert _dropped_count(load_database(out)) == len(verdicts.dropped()) <= summ["poses_in_database"]


def test_palm_elevation_of_known_poses():
    """+90 deg with the palm (hand +y) facing the object's up axis, -90 facing down, 0 sideways."""
    from graspmatch.experiments.human import palm_elevation_deg
    from graspmatch.transforms import exp_so3

    T = np.eye(4)
    assert palm_elevation_deg(T, "+z") == pytest.approx(0.0, abs=1e-9)
    assert palm_elevation_deg(T, "+y") == pytest.approx(90.0)
    assert palm_elevation_deg(T, "-y") == pytest.approx(-90.0)
    T[:3, :3] = exp_so3(np.array([np.pi / 6, 0.0, 0.0]))  # +y turned 30 deg toward +z
    assert palm_elevation_deg(T, "+z") == pytest.approx(30.0)
    T[:3, 3] = (1.0, 2.0, 3.0)  # the wrist's position does not matter
    assert palm_elevation_deg(T, "+z") == pytest.approx(30.0)


def _same_rows(a, b):
    """Rows equal apart from the seconds (timings differ from run to run)."""

    def strip(rows):
        return [
            {
                k: ({kk: vv for kk, vv in v.items() if kk != "seconds"} if isinstance(v, dict) else v)
                for k, v in r.items()
            }
            for r in rows
        ]

    return strip(a) == strip(b)
