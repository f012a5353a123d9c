"""MuJoCo validation on real data and through the whole pipeline."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest
import trimesh

from graspmatch.simulate import sim_sort_key
from graspmatch.simulate.decompose import convex_pieces
from helpers import DATA

MUSTARD = DATA / "ycb" / "006_mustard_bottle.ply"


@pytest.fixture(autouse=True)
def _cache(tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("GRASPMATCH_CACHE", str(tmp_path_factory.getbasetemp() / "cache"))


@pytest.mark.skipif(not MUSTARD.is_file(), reason=f"real data absent: {MUSTARD}")
def test_scan_decomposes_into_pieces_that_cover_it(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from graspmatch.objects import load_object

    monkeypatch.setenv("GRASPMATCH_CACHE", str(tmp_path))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        obj = load_object(MUSTARD, units="m")
    assert len(obj.mesh.faces) > 16000 and not obj.mesh.is_convex
    p = convex_pieces(obj.mesh)
    assert p.decomposed and 2 <= len(p.pieces) <= 16
    hulls = [trimesh.Trimesh(v, f) for v, f in p.pieces]
    assert all(h.is_convex for h in hulls)
    vol = sum(h.volume for h in hulls)
    assert obj.mesh.volume * 0.9 < vol < obj.mesh.convex_hull.volume * 1.05
    lo, hi = obj.mesh.bounds
    for h in hulls:
        assert np.all(h.bounds[0] >= lo - 0.003) and np.all(h.bounds[1] <= hi + 0.003)
    assert convex_pieces(obj.mesh).cached


def test_synthesize_rank_sim_orders_by_simulation() -> None:
    from graspmatch.pipeline import synthesize

    res = synthesize(None, top=3, rank="sim")  # the built-in spray bottle
    assert res.grasps and all(g.simulation is not None for g in res.grasps)
    assert res.parameters["simulation"]["rank"] == "sim"
    assert [g.rank for g in res.grasps] == list(range(1, len(res.grasps) + 1))
    assert sorted(res.grasps, key=sim_sort_key) == res.grasps
    for g in res.grasps:
        s = g.simulation
        assert s.get("error") or set(s["directions"]) == {"+x", "-x", "+y", "-y", "+z", "-z"}
    assert res.seconds["simulate"] > 0


RACQUETBALL = DATA / "ycb" / "057_racquetball.ply"


@pytest.mark.skipif(not RACQUETBALL.is_file(), reason=f"real data absent: {RACQUETBALL}")
def test_simulation_rows_do_not_depend_on_the_number_of_processes() -> None:
    """The experiments' MuJoCo section runs its (mesh, mode) rows in forked processes, and
    simulates the real-mesh section's syntheses instead of making them again: every number but
    the seconds is the same as in one process that synthesises each row, in the same order."""
    from graspmatch.experiments.simulation import run_simulation
    from graspmatch.objects import load_object
    from graspmatch.pipeline import synthesize

    kw = dict(modes=("fast", "paper"), objects=(("ycb/057_racquetball.ply", "+z"),), human_database=None)
    one = run_simulation(DATA, jobs=1, **kw)
    two = run_simulation(DATA, jobs=2, **kw)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        made = synthesize(load_object(RACQUETBALL, units="m", up="+z", name="057_racquetball"), mode="fast", seed=0)
    before = made.to_json()
    reused = run_simulation(DATA, jobs=2, synthesized={("ycb/057_racquetball.ply", "fast"): made}, **kw)
    assert made.to_json() == before  # simulated on a copy
    assert (
        reused["objects"][0]["seconds"]["synthesis_reused"] and "synthesis_reused" not in two["objects"][0]["seconds"]
    )
    for r in (*one["objects"], *two["objects"], *reused["objects"]):
        r.pop("seconds", None)
    assert reused == one
    assert [(r["file"], r["mode"]) for r in two["objects"]] == [
        ("ycb/057_racquetball.ply", "fast"),
        ("ycb/057_racquetball.ply", "paper"),
    ]
    assert two == one
    # rank 1 is the grasp the synthesis ranks first (as grasps.json lists it), whatever its Q
    fast, first = one["objects"][0], made.grasps[0]
    assert fast["top_rank"]["pose"] == first.pose and fast["top_rank"]["Q"] == pytest.approx(first.quality.Q)
    assert fast["top_q"]["Q"] == pytest.approx(max(g.quality.Q for g in made.grasps))
    assert one["summary"]["fast"]["top_rank_held"] == int(fast["top_rank"]["held"])
