"""The database feature cache (Eq. 5 weights): parallel build, bounded numerator sample."""

from __future__ import annotations

import numpy as np
import pytest

import graspmatch.database.store as store
from graspmatch.database.store import compute_pose_features, load_database, record_features, region_match_counts
from graspmatch.features import scaled
from graspmatch.params import Params


def test_weights_do_not_depend_on_the_number_of_jobs():
    db = load_database("builtin")
    params = Params()
    one = compute_pose_features(db, params, jobs=1)
    two = compute_pose_features(load_database("builtin"), params, jobs=2)
    assert len(one) == len(two) == len(db)
    for a, b in zip(one, two, strict=True):
        np.testing.assert_array_equal(a.values, b.values)
        np.testing.assert_array_equal(a.weights, b.weights)
        assert a.epsilon == b.epsilon


def test_progress_names_every_record_once():
    db = load_database("builtin")
    seen: list[str] = []
    compute_pose_features(db, Params(), progress=seen.append, jobs=2)
    assert sorted(seen) == sorted(db.names)


@pytest.mark.parametrize("name", ["softball", "drill"])
def test_bounded_numerator_estimates_the_full_density_count(name, monkeypatch):
    """Counted on MAX_REGION_FEATURES pairs and scaled, the numerator matches the count at the
    paper's full density: within 5 sigma of the binomial spread for every feature, and the
    weights' total within 3 %."""
    db = load_database("builtin")
    params = Params()
    rec = db.record(name)
    pts = db.region_points(rec, params)
    full_pairs = round(pts.area_m2 * params.features_per_m2)
    assert full_pairs > 2 * store.MAX_REGION_FEATURES  # the bound is in effect here
    hv = record_features(rec).values
    eps = store.pose_epsilon(hv, params)
    P = scaled(hv, params.alpha_m_per_rad)
    ratio = full_pairs / store.MAX_REGION_FEATURES
    capped = region_match_counts(pts, P, eps, params)
    monkeypatch.setattr(store, "MAX_REGION_FEATURES", 10**9)
    exact = region_match_counts(pts, P, eps, params)
    sigma = np.sqrt(np.maximum(exact, 1.0) * ratio)  # std of (count on a 1/ratio sample) x ratio
    assert np.all(np.abs(capped - exact) <= 5 * sigma + ratio)
    assert capped.sum() == pytest.approx(exact.sum(), rel=0.03)


def test_small_regions_are_counted_at_full_density(monkeypatch):
    """Below the bound nothing changes: the count equals the plain count of all region pairs."""
    db = load_database("builtin")
    params = Params()
    rec = db.record("bubble_gun")
    pts = db.region_points(rec, params)
    full_pairs = round(pts.area_m2 * params.features_per_m2)
    monkeypatch.setattr(store, "MAX_REGION_FEATURES", full_pairs + 1)
    hv = record_features(rec).values
    eps = store.pose_epsilon(hv, params)
    P = scaled(hv, params.alpha_m_per_rad)
    from scipy.spatial import cKDTree

    from graspmatch.features import object_features

    of = object_features(pts, density_per_m2=params.features_per_m2, seed=params.seed + 1)
    want = cKDTree(of.scaled(params.alpha_m_per_rad)).query_ball_point(P, eps, return_length=True)
    np.testing.assert_array_equal(region_match_counts(pts, P, eps, params), want)
