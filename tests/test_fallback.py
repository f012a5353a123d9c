"""The coverage fallback (issue 13): relaxed contact check, smaller alignment triangles, the
order of the attempts, and whole-object synthesis of objects the paper's stages leave without a
grasp (a thin rod; the GRAB bowl and the YCB large marker when the shared data is present)."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from graspmatch.align.pruning import _contact_check
from graspmatch.database.store import load_database
from graspmatch.fallback import (
    COMPACT_MIN_AREA_M2,
    RANKING_POSES,
    RELAX_POSES,
    SCALED_POSES,
    attempts,
    compact_triangles,
    is_sound,
    relax_steps,
    scaled_record,
)
from graspmatch.hand.model import HandModel
from graspmatch.params import FAST_RELAX_STEPS, FAST_SCALED_POSES, Params
from graspmatch.pipeline import synthesize
from graspmatch.sampling import OrientedPoints
from helpers import DATA

NAMES = HandModel().contact_names


def _plane(n: int = 60) -> OrientedPoints:
    g = np.linspace(-0.1, 0.1, n)
    X = np.array([(x, y, 0.0) for x in g for y in g])
    N = np.tile([0.0, 0.0, 1.0], (len(X), 1))
    return OrientedPoints(X, N, np.zeros(len(X), dtype=np.int64), 0.04)


def _check(C: np.ndarray, params: Params) -> bool:
    pts = _plane()
    Cn = np.tile([0.0, 0.0, 1.0], (len(C), 1))
    order = np.r_[np.arange(3, len(C)), 0, 1, 2]  # the last three are the alignment triangle
    return bool(_contact_check(cKDTree(pts.points), pts, C, Cn, np.eye(4)[None], params, order)[0])


def test_relaxed_contact_check_counts_the_contacts_that_pass():
    C = np.array([[0.0, 0.0, 0.001], [0.03, 0.0, 0.001], [0.0, 0.03, 0.002], [0.05, 0.05, 0.05]])
    strict = Params()
    assert not _check(C, strict)  # the paper: every contact (contact 3 is 5 cm off)
    assert _check(C[:3], strict)
    # 3 of 4 pass: enough at 75 %, not at 90 %
    assert _check(C, strict.with_(contact_min_fraction=0.75))
    assert not _check(C, strict.with_(contact_min_fraction=0.9))
    # a triangle contact off the surface always fails, whatever the fraction
    C2 = C.copy()
    C2[1] = [0.03, 0.0, 0.05]
    C2[3] = [0.05, 0.05, 0.001]
    assert not _check(C2, strict.with_(contact_min_fraction=0.5))
    # the distance tolerance is the step's
    C3 = C.copy()
    C3[3] = [0.05, 0.05, 0.015]
    assert not _check(C3, strict)
    assert _check(C3, strict.with_(contact_distance_tol_m=0.02, contact_min_fraction=0.75))


def test_compact_triangles_are_smaller_thumb_triangles():
    db = load_database(None)
    for rec in db.records:
        own = rec.triangle()
        P = {int(i): p for i, p in zip(rec.contact_ids, rec.contact_positions, strict=True)}

        def longest(t, P=P):
            return max(np.linalg.norm(P[t[a]] - P[t[(a + 1) % 3]]) for a in range(3))

        tris = compact_triangles(rec, 4, NAMES)
        assert len(tris) <= 4
        for t in tris:
            assert set(t) <= set(P) and set(t) != set(own)
            assert any(NAMES[i].startswith("thumb") for i in t)
            area = 0.5 * np.linalg.norm(np.cross(P[t[1]] - P[t[0]], P[t[2]] - P[t[0]]))
            assert area >= COMPACT_MIN_AREA_M2
        # smallest first, spread over the hand (at most one shared vertex)
        assert [longest(t) for t in tris] == sorted(longest(t) for t in tris)
        for a in range(len(tris)):
            for b in range(a):
                assert len(set(tris[a]) & set(tris[b])) <= 1
        assert compact_triangles(rec, 0, NAMES) == []


def _grasp(Q: float, achieved: list[str], pen: float = 0.0) -> SimpleNamespace:
    return SimpleNamespace(
        quality=SimpleNamespace(Q=Q),
        contacts=[SimpleNamespace(name=n, achieved=True) for n in achieved],
        max_penetration_m=pen,
    )


def test_is_sound():
    three = ["thumb_tip", "index_distal_pad", "middle_distal_pad"]
    assert is_sound(_grasp(1.0, three), NAMES)
    assert not is_sound(_grasp(0.0, three), NAMES)
    assert not is_sound(_grasp(1.0, three[:2]), NAMES)
    assert not is_sound(_grasp(1.0, ["index_distal_pad", "middle_distal_pad", "ring_distal_pad"]), NAMES)
    assert not is_sound(_grasp(1.0, three, pen=0.006), NAMES)


def _plan(mode: str, grasps: list, stop_after: int | None = None, poses: int = 5, extra: int = 5):
    db = load_database(None)
    scores = [SimpleNamespace(pose=r.name) for r in db.records]
    messages: list[str] = []
    out = []
    for k, a in enumerate(attempts(scores, db, Params(mode=mode), poses, extra, grasps, NAMES, messages.append)):
        out.append(a)
        if stop_after is not None and k + 1 == stop_after:
            grasps.append(_grasp(1.0, ["thumb_tip", "index_distal_pad", "middle_distal_pad"]))
    return out, messages, len(scores)


def test_paper_mode_has_no_fallback():
    assert relax_steps(Params(mode="paper")) == ()
    out, messages, _ = _plan("paper", [], extra=0)
    assert len(out) == 5 and not messages
    assert all(a.relaxed is None and a.fallback is None for a in out)


def test_fast_mode_fallback_order_and_reports():
    out, messages, n = _plan("fast", [])
    first, rest = out[:10], out[10:]
    assert all(a.relaxed is None and a.fallback is None for a in first)
    # then the rest of the ranking and smaller triangles with the paper's tolerances, reported
    strict = [a for a in rest if a.relaxed is None]
    assert {a.fallback["step"] for a in strict} == {"ranking", "triangle", "scaled"}
    assert sum(a.fallback["step"] == "ranking" for a in strict) == n - 10
    assert all(a.params.contact_distance_tol_m == Params().contact_distance_tol_m for a in strict)
    assert all(a.params.contact_min_fraction == 1.0 for a in strict)
    # the scaled poses come after the ranking and before any relaxation, each scale in order
    steps = [a.fallback["step"] if a.relaxed is None else "relaxed" for a in rest]
    first_scaled = steps.index("scaled")
    assert "ranking" not in steps[first_scaled:] and "scaled" not in steps[:first_scaled]
    assert steps[first_scaled : first_scaled + 2 * SCALED_POSES] == ["scaled"] * (2 * SCALED_POSES)
    scaled = [a for a in strict if a.fallback["step"] == "scaled"]
    assert [a.fallback["scale"] for a in scaled] == [k for k in FAST_SCALED_POSES for _ in range(SCALED_POSES)]
    assert all(a.params.refine_max_gap_m > Params().refine_max_gap_m for a in scaled)
    # then every relaxation step in order, each named with its tolerances
    relaxed = [a for a in rest if a.relaxed is not None]
    assert [s.name for s in FAST_RELAX_STEPS] == sorted(
        {a.relaxed["step"] for a in relaxed}, key=[s.name for s in FAST_RELAX_STEPS].index
    )
    for a in relaxed:
        st = FAST_RELAX_STEPS[a.relaxed["index"] - 1]
        assert a.params.contact_distance_tol_m == st.contact_distance_tol_m
        assert a.params.contact_min_fraction == st.contact_min_fraction
        assert a.params.refine_max_gap_m >= st.contact_distance_tol_m
        assert a.relaxed["contact_normal_tol_rad"] == st.contact_normal_tol_rad
    assert len({a.score.pose for a in relaxed}) <= RELAX_POSES
    idx = [a.relaxed["index"] for a in relaxed]
    assert idx == sorted(idx)
    # each step said on the way (stderr in the CLI)
    assert len(messages) == 1 + 1 + len(FAST_RELAX_STEPS) + 1
    assert "shrunk" in messages[1]
    assert all(s.name in m for s, m in zip(FAST_RELAX_STEPS, messages[2:], strict=False))


def test_fallback_ranking_stops_at_a_bounded_rank_on_a_large_database():
    """A retargeted human database holds hundreds of poses: step 1 goes down the E^w ranking to
    rank RANKING_POSES, not through all of them (it took 10-16 min on a small fruit)."""
    base = load_database(None).records
    records = {f"p{i:03d}": base[i % len(base)] for i in range(300)}
    db = SimpleNamespace(record=records.__getitem__)
    scores = [SimpleNamespace(pose=name) for name in records]
    messages: list[str] = []
    out = list(attempts(scores, db, Params(mode="fast"), 5, 5, [], NAMES, messages.append))
    ranking = [a for a in out if a.fallback is not None and a.fallback["step"] == "ranking"]
    assert len(ranking) == RANKING_POSES - 10
    assert max(a.fallback["rank"] for a in ranking) == RANKING_POSES
    assert f"({RANKING_POSES - 10} more poses)" in messages[0]
    assert len(load_database(None).records) <= RANKING_POSES  # the built-in database: every pose


def test_scaled_record_shrinks_the_contacts_only():
    rec = load_database(None).record("drill")
    k = 0.55
    small, gap = scaled_record(rec, k)
    P, Q = rec.contact_positions, small.contact_positions
    c0 = P.mean(axis=0)
    np.testing.assert_allclose(Q - c0, k * (P - c0), atol=1e-12)
    # every pairwise distance (so the alignment triangle) scales by k
    iu = np.triu_indices(len(P), 1)
    D = np.linalg.norm(P[:, None] - P[None], axis=2)[iu]
    E = np.linalg.norm(Q[:, None] - Q[None], axis=2)[iu]
    np.testing.assert_allclose(E, k * D, rtol=1e-9)
    assert gap == pytest.approx((1 - k) * np.linalg.norm(P - c0, axis=1).max())
    # the hand, normals and ids are the record's
    np.testing.assert_array_equal(small.q, rec.q)
    np.testing.assert_array_equal(small.T, rec.T)
    np.testing.assert_array_equal(small.contact_normals, rec.contact_normals)
    np.testing.assert_array_equal(small.contact_ids, rec.contact_ids)
    assert rec.contact_positions is not small.contact_positions and np.allclose(rec.contact_positions, P)


def test_fallback_stops_at_the_first_sound_grasp():
    out, _, _ = _plan("fast", [], stop_after=12)
    assert len(out) == 12
    # a sound grasp among the first poses: nothing more
    out, messages, _ = _plan("fast", [_grasp(1.0, ["thumb_tip", "index_distal_pad", "middle_distal_pad"])])
    assert len(out) == 5 and not messages


def _valid(g) -> bool:
    near = [c for c in g.contacts if abs(c.distance) <= 5e-3]
    return (
        g.quality.Q > 0
        and g.max_penetration_m <= 5e-3
        and len(near) >= 3
        and any(c.name.startswith("thumb") for c in near)
    )


def test_thin_rod_gets_a_reported_fallback_grasp():
    """A 1.8 cm rod is thinner than every built-in record's alignment triangle: the paper's
    stages find no alignment; the fallback gives a valid grasp and says how."""
    rod = trimesh.creation.cylinder(radius=0.009, height=0.12, sections=48)
    with pytest.warns(UserWarning, match="no sound grasp"):
        r = synthesize(rod, seed=0)
    valid = [g for g in r.grasps if _valid(g)]
    assert valid
    assert is_sound(r.grasps[0], NAMES)  # fast mode ranks the sound grasps first
    for g in r.grasps:
        assert g.relaxed or g.fallback
        if g.relaxed:
            st = g.relaxed
            assert st["step"] in [s.name for s in FAST_RELAX_STEPS]
            assert st["contact_distance_tol_m"] > Params().contact_distance_tol_m
            assert 0 < st["contact_min_fraction"] < 1
        else:
            assert g.fallback["step"] in ("ranking", "triangle", "scaled", "more-ranked")
            if g.fallback["step"] == "scaled":
                assert g.fallback["scale"] in FAST_SCALED_POSES
    assert any(c.get("relaxed") or c.get("fallback") for c in r.candidates)
    assert all(math.isfinite(g.quality.Q) and g.quality.Q > 0 for g in r.grasps)
    # and grasps.json says so
    data = r.to_json()
    assert all(g.get("relaxed") or g.get("fallback") for g in data["grasps"])


@pytest.mark.skipif(not DATA.is_dir(), reason=f"shared real data absent ({DATA})")
@pytest.mark.parametrize("mesh", ["grab_objects/bowl.stl", "ycb/040_large_marker.ply"])
def test_real_objects_the_stages_missed_get_a_valid_grasp(mesh):
    r = synthesize(DATA / mesh, units="m", seed=0)
    assert _valid(r.grasps[0])
    # fast mode ranks sound grasps only (within 2 mm when some are); the others (Q > 0) are kept,
    # listed apart, best Q first
    assert all(_valid(g) for g in r.grasps)
    bound = 2e-3 if any(_valid(g) and g.max_penetration_m <= 2e-3 for g in r.grasps) else 5e-3
    assert all(g.max_penetration_m <= bound for g in r.grasps)
    assert all(
        g.quality.Q > 0 and g.rank is None and not (_valid(g) and g.max_penetration_m <= bound) for g in r.unranked
    )
    assert [g.quality.Q for g in r.unranked] == sorted((g.quality.Q for g in r.unranked), reverse=True)
    data = r.to_json()
    assert len(data["unranked"]) == len(r.unranked) and len(data["grasps"]) == len(r.grasps)


def test_fallback_attempts_in_parallel_give_the_one_at_a_time_result():
    """After the first poses the fallback's attempts are made two at a time, each batch drawn
    before its results are known; an attempt the plan would not have made one at a time is
    dropped, and its messages are not said.  The result and the messages match jobs=1."""
    import warnings

    rod = trimesh.creation.cylinder(radius=0.009, height=0.12, sections=48)
    out = {}
    for jobs in (1, 2):
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            r = synthesize(rod, seed=0, jobs=jobs)
        data = r.to_json()
        data.pop("seconds")
        out[jobs] = (data, [str(w.message) for w in caught if issubclass(w.category, UserWarning)])
    assert out[2][0] == out[1][0]
    assert out[2][1] == out[1][1] and any("no sound grasp" in m for m in out[1][1])
    assert any(c.get("relaxed") or c.get("fallback") for c in out[1][0]["candidates"])
