"""The leave-one-object-out evaluation's database view (graspmatch.experiments.human)."""

from __future__ import annotations

import numpy as np

from graspmatch.database.store import Database, compute_pose_features, load_database
from graspmatch.experiments.human import LeaveOutDatabase, LeaveOutWeights, object_of
from graspmatch.params import Params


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
