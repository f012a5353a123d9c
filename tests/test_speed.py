"""Issue 11: results independent of the job count, and keyed random numbers."""

from __future__ import annotations

import multiprocessing as mp
import os
import time

import numpy as np
import pytest

from graspmatch._parallel import IdleCores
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


def test_split_pruning_rounds_do_not_change_the_result(monkeypatch):
    """Pruning rounds cut into chunks, the k-means runs of a pose's clustering and its
    prescreen's predictions (shared with a helper process while a core is idle) keep the same
    alignments in the same order, the same clusters and representatives: the result equals one
    process's, unsplit."""
    import graspmatch.align.pruning as pruning
    import graspmatch.pipeline as pipeline

    a = synthesize("builtin:spray_bottle", poses=3, jobs=1)
    monkeypatch.setattr(pruning, "SPLIT_MIN_CANDIDATES", 64)  # the forked workers inherit these
    monkeypatch.setattr(pruning, "SPLIT_CHUNK", 40)
    monkeypatch.setattr(pipeline, "SPLIT_CLUSTERING_MIN", 10)  # and the k-means runs of every k
    monkeypatch.setattr(pipeline, "SPLIT_PRESCREEN_MIN", 10)  # and the prescreen's predictions
    b = synthesize("builtin:spray_bottle", poses=3, jobs=2)
    assert a.candidates == b.candidates
    assert [g.model_dump() for g in a.grasps] == [g.model_dump() for g in b.grasps]


_CORES: IdleCores | None = None  # made before the test's pool forks


def _slow_chunk(k: int) -> tuple[int, int]:
    time.sleep(0.1)  # 16 chunks: 1.6 s for both processes to take some, even on a loaded machine
    return k, os.getpid()


def _map_as_a_pool_task(n: int) -> tuple[int, list[tuple[int, int]], int]:
    assert _CORES is not None
    with _CORES.working():
        return os.getpid(), _CORES.map(_slow_chunk, n), _CORES.busy


def _map_with_a_failing_helper(n: int) -> tuple[list[int], int]:
    assert _CORES is not None
    me = os.getpid()

    def chunk(k: int) -> int:
        if os.getpid() != me:
            raise RuntimeError("the helper fails")
        time.sleep(0.01)
        return 10 * k

    with _CORES.working():
        return _CORES.map(chunk, n), _CORES.busy


def _map_where_fork_fails(n: int) -> tuple[list[tuple[int, int]], int, int]:
    assert _CORES is not None

    def no_fork() -> int:
        raise OSError(11, "Resource temporarily unavailable")

    os.fork = no_fork  # in this pool worker only
    with _CORES.working():
        return _CORES.map(_slow_chunk, n), _CORES.busy, os.getpid()


def test_idle_cores_share_chunks_with_a_helper_in_order():
    """A pool worker with an idle core beside it forks a helper: the chunks come back in order,
    some computed by the helper, and the busy count is the worker's own again afterwards; with
    no idle core it computes every chunk itself; a failing helper's chunks are computed by the
    worker, and so are all chunks when no helper can be forked."""
    global _CORES
    for n_cores, helped in ((2, True), (1, False)):
        _CORES = IdleCores(n_cores)
        with mp.get_context("fork").Pool(1) as pool:
            worker, out, busy = pool.apply(_map_as_a_pool_task, (16,))
        assert [k for k, _ in out] == list(range(16))
        pids = {p for _, p in out}
        assert worker in pids and (len(pids) == 2) == helped, (n_cores, pids)
        assert busy == 1 and _CORES.busy == 0
    _CORES = IdleCores(2)
    with mp.get_context("fork").Pool(1) as pool:
        values, busy = pool.apply(_map_with_a_failing_helper, (6,))
    assert values == [0, 10, 20, 30, 40, 50] and busy == 1
    _CORES = IdleCores(2)  # no process to be had: the worker computes every chunk itself
    with mp.get_context("fork").Pool(1) as pool:
        out, busy, worker = pool.apply(_map_where_fork_fails, (4,))
    assert [k for k, _ in out] == [0, 1, 2, 3] and {p for _, p in out} == {worker} and busy == 1
    _CORES = None


def _own_pid() -> int:
    return os.getpid()


def test_forked_computes_in_a_child_or_here_and_reaps_its_child():
    """A Forked value is computed in a child process; where the child fails it is computed in
    this one; a discarded or forgotten child is reaped (no process left behind)."""
    from graspmatch._parallel import Forked

    me = os.getpid()
    assert Forked(_own_pid).result() != me  # computed in the child

    def fails_in_a_child() -> int:
        if os.getpid() != me:
            raise RuntimeError("the child fails")
        return me

    assert Forked(fails_in_a_child).result() == me  # computed here instead
    job = Forked(lambda: time.sleep(0.2) or 1)
    pid = job.pid
    assert pid is not None
    job.discard()
    assert job.pid is None
    with pytest.raises(ChildProcessError):
        os.waitpid(pid, os.WNOHANG)  # already reaped
    job = Forked(_own_pid)
    pid = job.pid
    assert pid is not None
    del job
    import gc

    gc.collect()
    with pytest.raises(ChildProcessError):
        os.waitpid(pid, os.WNOHANG)


def test_a_distance_grid_built_in_another_process_is_the_same_grid():
    """The pose workers' distance grid, built in a child process during the features stage and
    installed here, gives the same bounds and interpolation as one built here."""
    import trimesh

    from graspmatch._parallel import Forked
    from graspmatch.export.distance_grid import DistanceGrid, cached_distance_grid, grid_arrays, install_grid
    from graspmatch.objects import object_from_mesh

    mesh = trimesh.creation.capsule(height=0.08, radius=0.025, count=[24, 24])
    here, there = (object_from_mesh(mesh.copy(), name="capsule") for _ in range(2))
    g = install_grid(there, Forked(lambda: grid_arrays(there)).result())
    assert cached_distance_grid(there) is g and g.obj is there
    ref = DistanceGrid(here)
    P = np.random.default_rng(3).normal(scale=0.04, size=(5000, 3))
    for a, b in zip(g.bounds(P), ref.bounds(P), strict=True):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(g.interpolate(P)[0], ref.interpolate(P)[0])
    assert g.values.shape == tuple(ref.shape) and np.shares_memory(g.values, g._flat)


# --------------------------------------------------------------------------- lossless collision check
def _exact_too_deep(obj, P, depth):
    return obj.signed_distance(P).distance < -depth


def test_collision_shortcut_equals_the_exact_test_closed_and_open():
    """pruning.too_deep skips exact distances only where they cannot matter: on a closed box and
    on an open (lidless) box, every point in and around the object gets the exact verdict."""
    import trimesh

    from graspmatch.align import index_points
    from graspmatch.align.pruning import too_deep
    from graspmatch.objects import object_from_mesh
    from graspmatch.params import Params
    from graspmatch.sampling import sample_oriented_points

    closed = trimesh.creation.box(extents=(0.08, 0.06, 0.05))
    lidless = closed.copy()
    lidless.update_faces(lidless.face_normals[:, 2] < 0.9)  # drop the two +z triangles
    rng = np.random.default_rng(3)
    for mesh in (closed, lidless):
        obj = object_from_mesh(mesh, name="box")
        pts = sample_oriented_points(obj, Params().points_per_m2, seed=0)
        bound = index_points(pts, Params()).bound
        P = rng.uniform(-0.09, 0.09, (20_000, 3))
        for depth in (0.005, 0.015):
            fast = too_deep(obj, bound, P, depth)
            exact = _exact_too_deep(obj, P, depth)
            assert np.array_equal(fast, exact), (obj.watertight, depth, int((fast != exact).sum()))
        if obj.watertight:
            assert too_deep(obj, bound, np.zeros((1, 3)), 0.015)[0]  # the centre is 2.5 cm deep


# --------------------------------------------------------------------------- representatives
def test_quality_representatives_pick_the_best_predicted_members():
    from graspmatch.prescreen import quality_representatives

    n = 60
    labels = np.repeat([0, 1, 2], 20)
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, 0, 3] = np.arange(n)  # the "prediction" below reads the alignment's index from x
    centroid = np.array([0, 20, 40])
    calls = []

    def predict(Ta):
        calls.append(int(Ta[0, 3]))
        return float(Ta[0, 3] % 7)  # 0 for the centroid reps (0, 20 -> 6, 40 -> 5)

    lists = quality_representatives(T, labels, centroid, predict, budget=12, seed=0, refine=2)
    assert len(calls) == 12 and len(set(calls)) == 12  # the budget, each scored once
    assert set(centroid) <= set(calls)  # the paper's representatives are always scored
    for j, chosen in enumerate(lists):
        scored = sorted((a for a in calls if labels[a] == j), key=lambda a: -(a % 7))
        assert 1 <= len(chosen) <= 2 and all(labels[a] == j for a in chosen)
        assert chosen[0] % 7 == scored[0] % 7  # the best predicted first
        if len(chosen) == 2:  # the second only when predicted at least half the first
            assert 2 * (chosen[1] % 7) >= chosen[0] % 7
    # the same seed gives the same choice; equal predictions keep the centroid-nearest member
    assert quality_representatives(T, labels, centroid, predict, budget=12, seed=0, refine=2) == lists

    # predictions mapped in another order (as in other processes) choose the same members
    def backwards(f, m):
        return [r for _, r in sorted(((i, f(i)) for i in reversed(range(m))), key=lambda t: t[0])]

    mapped = quality_representatives(T, labels, centroid, predict, budget=12, seed=0, refine=2, map_predict=backwards)
    assert mapped == lists
    flat = quality_representatives(T, labels, centroid, lambda Ta: 1.0, budget=12, seed=0, refine=1)
    assert flat == [[0], [20], [40]]
    zero = quality_representatives(T, labels, centroid, lambda Ta: 0.0, budget=12, seed=0, refine=2)
    assert zero == [[0], [20], [40]]  # nothing predicted to hold: the paper's representative
    # a budget below the number of clusters still scores every cluster's centroid member
    calls.clear()
    quality_representatives(T, labels, centroid, predict, budget=1, seed=0)
    assert sorted(calls) == [0, 20, 40]


def test_keyed_extra_members_do_not_depend_on_the_other_alignments():
    """With keys (``Params.keyed_draws``), the extra members a cluster pre-scores are its members with the
    smallest keyed numbers: an alignment of another cluster removed, or the list shuffled, leaves
    every cluster's scored set and choice the same alignments (positional draws change them)."""
    from graspmatch.prescreen import quality_representatives

    n = 60
    labels = np.repeat([0, 1, 2], 20)
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, 0, 3] = np.arange(n)  # the alignment's own index, read back by the prediction
    keys = (np.arange(n) * 7919 + 13, np.arange(n) % 5)
    centroid = np.array([0, 20, 40])

    def run(idx: np.ndarray) -> tuple[list[list[int]], set[int]]:
        calls: set[int] = set()

        def predict(Ta):
            calls.add(int(Ta[0, 3]))
            return float(Ta[0, 3] % 7)

        pos = {int(a): i for i, a in enumerate(idx)}
        reps = np.array([pos[int(c)] for c in centroid])
        lists = quality_representatives(
            T[idx], labels[idx], reps, predict, budget=15, seed=3, refine=2, keys=tuple(k[idx] for k in keys)
        )
        return [[int(idx[a]) for a in c] for c in lists], calls

    base, scored = run(np.arange(n))
    assert len(scored) == 15
    shuffled, scored_s = run(np.random.default_rng(0).permutation(n))
    assert shuffled == base and scored_s == scored
    # one alignment of cluster 2 less (not one of its scored members): clusters 0 and 1 unchanged
    gone = next(a for a in range(41, 60) if a not in scored)
    fewer, scored_f = run(np.delete(np.arange(n), gone))
    assert fewer[:2] == base[:2]
    assert {a for a in scored_f if a < 40} == {a for a in scored if a < 40}


def test_fast_mode_predicts_paper_mode_does_not():
    from graspmatch.params import Params

    assert Params.preset("paper").representatives == "centroid"
    assert Params.preset("fast").representatives == "quality"
    assert Params.preset("paper").match_neighbours == 1
