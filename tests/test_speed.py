"""Issue 11: results independent of the job count, and keyed random numbers."""

from __future__ import annotations

import numpy as np

from graspmatch.align.keyed import keyed_order, keyed_uniform
from graspmatch.pipeline import resolve_jobs, synthesize


def test_keyed_numbers_depend_on_the_item_not_its_position():
    i = np.arange(20_000)
    u = keyed_uniform(7, 2, i, 3 * i)
    assert u.shape == (20_000,) and np.all((u >= 0) & (u < 1))
    # uniform: mean, spread and decile counts within generous bounds (20 000 draws)
    assert abs(u.mean() - 0.5) < 0.01 and abs(u.std() - np.sqrt(1 / 12)) < 0.01
    counts = np.histogram(u, bins=10, range=(0, 1))[0]
    assert counts.min() > 1800 and counts.max() < 2200
    # the same item gets the same number wherever it stands; other seeds and streams differ
    perm = np.random.default_rng(0).permutation(len(i))
    np.testing.assert_array_equal(keyed_uniform(7, 2, i[perm], 3 * i[perm]), u[perm])
    assert np.mean(keyed_uniform(8, 2, i, 3 * i) == u) < 1e-3
    assert np.mean(keyed_uniform(7, 3, i, 3 * i) == u) < 1e-3
    # dropping one item leaves the others' order unchanged
    o = keyed_order(1, 1, i[:500])
    o2 = keyed_order(1, 1, np.delete(i[:500], 17))
    kept = [k for k in o if k != 17]
    assert [k if k < 17 else k - 1 for k in kept] == o2.tolist()


def test_jobs_do_not_change_the_result():
    a = synthesize("builtin:spray_bottle", poses=3, jobs=1)
    b = synthesize("builtin:spray_bottle", poses=3, jobs=2)
    assert a.candidates == b.candidates
    assert [g.model_dump() for g in a.grasps] == [g.model_dump() for g in b.grasps]
    assert [g.model_dump() for g in a.rejected] == [g.model_dump() for g in b.rejected]
    assert resolve_jobs(None) >= 1 and resolve_jobs(3) == 3
