"""A few distinct ranked grasps (issue 9, :mod:`graspmatch.ranking`): placements compared, repeats
ranked behind the distinct grasps, and the poses past the plan while fewer than
``Params.min_ranked`` distinct sound grasps exist."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from graspmatch.database.store import load_database
from graspmatch.fallback import is_sound
from graspmatch.hand.model import HandModel
from graspmatch.params import Params
from graspmatch.pipeline import synthesize
from graspmatch.ranking import (
    BATCH,
    Q_TIE_RELATIVE,
    SAME_ROTATION_RAD,
    SAME_WRIST_M,
    angle_tiers,
    distinct,
    distinct_first,
    more_ranked,
    n_distinct_sound,
    palm_elevation,
    record_approach_first,
    record_up_angle,
    record_up_order,
    same_placement,
    split_ranked,
    turned_under,
    up_in_hand,
)
from graspmatch.transforms import exp_so3

NAMES = HandModel().contact_names


def _T(t=(0.0, 0.0, 0.0), axis=(0.0, 0.0, 1.0), angle=0.0) -> list[list[float]]:
    T = np.eye(4)
    T[:3, :3] = exp_so3(np.asarray(axis, float) * angle)
    T[:3, 3] = t
    return T.tolist()


def _g(name: str, T, sound: bool = True) -> SimpleNamespace:
    contacts = [SimpleNamespace(name=n, achieved=sound) for n in ("thumb_distal_pad", "index_distal_pad", "palm_0")]
    return SimpleNamespace(
        name=name, T_object_hand=T, contacts=contacts, quality=SimpleNamespace(Q=1.0), max_penetration_m=0.001
    )


def test_same_placement_thresholds():
    a = _g("a", _T())
    assert same_placement(a, _g("b", _T(t=(SAME_WRIST_M * 0.9, 0, 0), angle=SAME_ROTATION_RAD * 0.9)))
    assert not same_placement(a, _g("c", _T(t=(SAME_WRIST_M * 1.1, 0, 0))))
    assert not same_placement(a, _g("d", _T(axis=(1, 0, 0), angle=SAME_ROTATION_RAD * 1.1)))
    # symmetric
    b = _g("e", _T(t=(0.005, 0.01, 0), axis=(0, 1, 0), angle=0.3))
    assert same_placement(a, b) == same_placement(b, a)


def test_distinct_first_moves_repeats_behind_and_drops_none():
    a, a2 = _g("a", _T()), _g("a2", _T(t=(0.005, 0, 0)))
    b = _g("b", _T(t=(0.1, 0, 0)))
    c, c2 = _g("c", _T(axis=(1, 0, 0), angle=2.0)), _g("c2", _T(axis=(1, 0, 0), angle=2.05))
    ranked = [a, a2, c2, b, c]
    out = distinct_first(ranked)
    assert [g.name for g in out] == ["a", "c2", "b", "a2", "c"]
    assert [g.name for g in distinct(ranked)] == ["a", "c2", "b"]
    # with groups (sound first), a repeat stays in its own group
    u = _g("u", _T(t=(0.3, 0, 0)), sound=False)
    u2 = _g("u2", _T(t=(0.3, 0.001, 0)), sound=False)
    grouped = distinct_first([a, a2, b, u, u2], lambda g: is_sound(g, NAMES))
    assert [g.name for g in grouped] == ["a", "b", "a2", "u", "u2"]
    assert distinct_first([]) == []


def _palm_at(elevation_deg: float) -> list[list[float]]:
    """A hand pose whose palm normal (+y) rises ``elevation_deg`` above the x-y plane."""
    return _T(axis=(1, 0, 0), angle=np.radians(elevation_deg))


def test_turned_under_compares_the_palm_with_the_records():
    assert palm_elevation(_palm_at(40.0), "+z") == pytest.approx(np.radians(40.0))
    assert palm_elevation(_palm_at(0.0), "-y") == pytest.approx(-np.pi / 2)  # +y is down there
    side = SimpleNamespace(T_object_hand=_palm_at(0.0), object=SimpleNamespace(up="+z"))
    below = SimpleNamespace(T_object_hand=_palm_at(70.0), object=SimpleNamespace(up="+z"))
    assert turned_under(_g("a", _palm_at(70.0)), side, "+z")
    assert not turned_under(_g("b", _palm_at(20.0)), side, "+z")  # not above 30 deg
    assert not turned_under(_g("c", _palm_at(70.0)), below, "+z")  # the person grasped from below
    assert not turned_under(_g("d", _palm_at(-80.0)), side, "+z")  # from the top
    # each object's own up axis: palm along the query's +z is "up" for up=+z, sideways for up=+y
    up_z = _T(axis=(1, 0, 0), angle=np.pi / 2)
    assert turned_under(_g("e", up_z), side, "+z") and not turned_under(_g("e", up_z), side, "+y")


def test_record_approach_first_is_stable_within_groups():
    gs = [_g(n, _T()) for n in "abcdef"]
    under = {"b", "c", "e"}
    group = {"a": 0, "b": 0, "c": 0, "d": 1, "e": 1, "f": 1}
    out = record_approach_first(gs, lambda g: g.name in under, lambda g: group[g.name])
    assert [g.name for g in out] == ["a", "b", "c", "d", "f", "e"]
    # one group: every turned-under grasp behind, orders kept
    assert [g.name for g in record_approach_first(gs, lambda g: g.name in under)] == ["a", "d", "f", "b", "c", "e"]


def test_n_distinct_sound_counts_placements_of_sound_grasps():
    gs = [_g("a", _T()), _g("a2", _T(t=(0.001, 0, 0))), _g("b", _T(t=(0.2, 0, 0))), _g("x", _T((0, 0.5, 0)), False)]
    assert n_distinct_sound(gs, NAMES) == 2


def _scores(n: int) -> list[SimpleNamespace]:
    names = load_database().names
    return [SimpleNamespace(pose=names[i % len(names)], E=1.0, Ew=1.0 + i) for i in range(n)]


def test_more_ranked_goes_down_the_ranking_until_enough():
    db = load_database()
    scores = _scores(len(db))
    params = Params()
    assert (params.min_ranked, params.min_ranked_poses, params.distinct_ranked) == (6, 10, True)
    assert not params.keep_record_approach  # off until measured on the whole run (graspmatch.ranking)
    candidates = [{"pose": s.pose} for s in scores[:5]]
    grasps: list = []
    batches = []
    for batch in more_ranked(scores, db, params, candidates, grasps, NAMES):
        batches.append(batch)
    flat = [a for b in batches for a in b]
    # nothing sound appeared: the whole budget, in fixed batches, past the poses already aligned
    assert [a.score.pose for a in flat] == [s.pose for s in scores[5:15]]
    assert all(len(b) <= BATCH for b in batches)
    assert [a.fallback for a in flat] == [{"step": "more-ranked", "rank": r} for r in range(6, 16)]
    assert all(a.extra and a.relaxed is None and a.params == params for a in flat)
    # it stops once there are min_ranked distinct sound grasps (looked at between batches)
    grasps = []
    seen = []
    for batch in more_ranked(scores, db, params, candidates, grasps, NAMES):
        seen.extend(batch)
        grasps.extend(_g(a.score.pose, _T(t=(0.1 * len(grasps), 0, 0))) for a in batch)
    need = params.min_ranked
    assert len(seen) == -(-need // BATCH) * BATCH and n_distinct_sound(grasps, NAMES) >= need
    # repeats of one placement do not count
    grasps = []
    seen = []
    for batch in more_ranked(scores, db, params, candidates, grasps, NAMES):
        seen.extend(batch)
        grasps.extend(_g(a.score.pose, _T()) for a in batch)
    assert len(seen) == 10


def test_paper_mode_is_unchanged():
    p = Params(mode="paper")
    assert (p.min_ranked, p.min_ranked_poses, p.distinct_ranked, p.keep_record_approach) == (0, 0, False, False)
    assert p.rank_record_up is False and Params().rank_record_up is True
    db = load_database()
    assert list(more_ranked(_scores(len(db)), db, p, [], [], NAMES)) == []


@pytest.fixture(scope="module")
def mug():
    """One candidate pose: on the built-in mug it leaves fewer than 3 distinct sound grasps (on
    the machines we ran), so the further poses are exercised; the asserts hold either way."""
    return synthesize("builtin:mug", poses=1, seed=0, jobs=1)


def test_synthesis_ranks_distinct_placements_first(mug):
    """Fast mode: sound grasps first; within them no grasp repeats a better-ranked one's placement
    unless every distinct one ranks before it; past the plan, extra poses are marked."""
    sound = [is_sound(g, mug.hand.contact_names) for g in mug.grasps]
    assert sound == sorted(sound, reverse=True)
    # the sound grasps that hold the task lead (graspmatch.ranking, rank_record_up); within each
    # group the distinct placements lead, ordered by the record's turn against gravity in tiers
    # of record_up_tolerance_rad, by Q within a tier
    holds = [s and g.quality.Q >= 1.0 for g, s in zip(mug.grasps, sound, strict=True)]
    assert holds == sorted(holds, reverse=True)
    db = load_database()
    for members in ([g for g, h in zip(mug.grasps, holds, strict=True) if h],
                    [g for g, s, h in zip(mug.grasps, sound, holds, strict=True) if s and not h]):  # fmt: skip
        d = distinct(members)
        assert members[: len(d)] == d
        order, _ = record_up_order(
            members, lambda g: is_sound(g, mug.hand.contact_names), lambda g: db.record(g.pose), "+z",
            mug.parameters["record_up_tolerance_rad"],
        )  # fmt: skip
        assert [id(g) for g in distinct(order)] == [id(g) for g in d]
    top = [g for g, s in zip(mug.grasps, sound, strict=True) if s]
    d = distinct(top)
    more = [c for c in mug.candidates if (c.get("fallback") or {}).get("step") == "more-ranked"]
    before = {c["pose"] for c in mug.candidates if c not in more}
    assert not before & {c["pose"] for c in more}  # only poses not aligned yet
    if len(d) < Params().min_ranked:  # fewer than min_ranked: the whole budget was aligned
        assert len(more) == min(Params().min_ranked_poses, len(load_database()) - len(before))
    for g in mug.grasps:
        if g.fallback and g.fallback.get("step") == "more-ranked":
            assert g.fallback["rank"] >= 2  # past the one candidate pose


def test_angle_tiers_and_the_order_within_them() -> None:
    deg = np.radians
    a = [deg(x) for x in (12.0, 3.0, 1.0, 25.0, 9.5, 14.0, 26.0)]
    # 1, 3, 9.5 from 1 deg; 12, 14 from 12 deg; 25, 26 from 25 deg
    assert angle_tiers(a, deg(10.0)) == [1, 0, 0, 2, 0, 1, 2]
    assert angle_tiers(a, 0.0) == [3, 1, 0, 5, 2, 4, 6]  # no tolerance: the angles' own order
    assert angle_tiers([0.2, 0.2, 0.1], 0.0) == [1, 1, 0]  # equal angles share a tier
    assert angle_tiers([], deg(10.0)) == []
    # record_up_order: within a tier by Q, tiers by angle; groups (sound and holding, ...) first
    up = np.eye(4)

    def grasp(angle_deg: float, Q: float, sound: bool = True) -> SimpleNamespace:
        T = np.eye(4)
        T[:3, :3] = exp_so3([deg(angle_deg), 0.0, 0.0]).T  # the object's up, seen from the hand, turned by it
        return SimpleNamespace(T_object_hand=T, quality=SimpleNamespace(Q=Q), sound=sound)

    rec = SimpleNamespace(T_object_hand=up, object=SimpleNamespace(up="+z"))
    gs = [grasp(2.0, 5.0), grasp(6.0, 50.0), grasp(30.0, 500.0), grasp(1.0, 80.0, sound=False), grasp(0.0, 0.5)]
    order, _ = record_up_order(gs, lambda g: g.sound, lambda g: rec, "+z", deg(10.0))
    assert [g.quality.Q for g in order] == [50.0, 5.0, 500.0, 0.5, 80.0]
    order0, _ = record_up_order(gs, lambda g: g.sound, lambda g: rec, "+z", 0.0)
    assert [g.quality.Q for g in order0] == [5.0, 50.0, 500.0, 0.5, 80.0]
    # Q within Q_TIE_RELATIVE (1 %) of the tier's strongest: a tie, by the angle; 1.5 % is not
    near = [grasp(6.0, 50.0), grasp(4.0, 50.0 * (1.0 + 0.5 * Q_TIE_RELATIVE)), grasp(3.0, 50.0 / 1.015)]
    order, _ = record_up_order(near, lambda g: g.sound, lambda g: rec, "+z", deg(10.0))
    assert [round(g.quality.Q, 2) for g in order] == [50.25, 50.0, 49.26]


def test_further_poses_do_not_depend_on_jobs(mug):
    again = synthesize("builtin:mug", poses=1, seed=0, jobs=2)
    assert again.candidates == mug.candidates
    assert [g.model_dump() for g in again.grasps] == [g.model_dump() for g in mug.grasps]


def test_record_up_angle_is_the_turn_against_gravity_only():
    rec = SimpleNamespace(T_object_hand=_T(t=(0.1, 0, 0)), object=SimpleNamespace(up="+z"))
    assert record_up_angle(rec.T_object_hand, "+z", rec) == pytest.approx(0.0, abs=1e-9)
    # turned about the vertical and moved: the same turn against gravity (objects have no front)
    assert record_up_angle(_T(t=(0, 0.3, 0), axis=(0, 0, 1), angle=2.0), "+z", rec) == pytest.approx(0.0, abs=1e-7)
    # tilted about a horizontal axis by 40 deg
    assert record_up_angle(_T(axis=(1, 0, 0), angle=np.radians(40)), "+z", rec) == pytest.approx(np.radians(40))
    # another up axis: on a +y-up object the same hand is turned by 90 deg against gravity
    assert record_up_angle(_T(), "+y", rec) == pytest.approx(np.pi / 2)
    assert np.linalg.norm(up_in_hand(_T(axis=(0.3, 0.2, 0.9), angle=1.1), "-x")) == pytest.approx(1.0)


def test_record_up_order_groups_then_angle():
    rec = SimpleNamespace(T_object_hand=_T(), object=SimpleNamespace(up="+z"))
    tilt = {"a": 50, "b": 10, "c": 80, "d": 5, "e": 30, "f": 0}
    Q = {"a": 4.0, "b": 2.0, "c": 9.0, "d": 0.5, "e": 3.0, "f": 100.0}
    sound = {"a": True, "b": True, "c": True, "d": True, "e": False, "f": False}
    gs = []
    for n in "abcdef":
        g = _g(n, _T(axis=(1, 0, 0), angle=np.radians(tilt[n])))
        g.quality = SimpleNamespace(Q=Q[n])
        gs.append(g)
    out, group = record_up_order(gs, lambda g: sound[g.name], lambda g: rec, "+z")
    # sound and holding (Q >= 1) by angle: b, a, c; sound, not holding: d; the rest by angle: f, e
    assert [g.name for g in out] == ["b", "a", "c", "d", "f", "e"]
    assert [group(g) for g in out] == [(True, True)] * 3 + [(True, False)] + [(False, True)] * 2


def _scored(name: str, Q: float, sound: bool, depth_mm: float) -> SimpleNamespace:
    return SimpleNamespace(name=name, quality=SimpleNamespace(Q=Q), sound=sound, max_penetration_m=depth_mm / 1000)


def test_split_ranked_keeps_the_shallow_sound_grasps_in_order_and_lists_the_rest_by_Q() -> None:
    ranked = [
        _scored("a", 5, True, 0.5),
        _scored("b", 9, True, 3.0),
        _scored("c", 2, True, 1.9),
        _scored("d", 30, False, 12),
    ]
    keep, out = split_ranked(ranked, lambda g: g.sound, 2e-3)
    assert [g.name for g in keep] == ["a", "c"]  # the ranking's order, not Q's
    assert [g.name for g in out] == ["d", "b"]  # best Q first
    # no sound grasp within the bound: the sound ones stay ranked
    keep, out = split_ranked([ranked[1], ranked[3]], lambda g: g.sound, 2e-3)
    assert [g.name for g in keep] == ["b"] and [g.name for g in out] == ["d"]
    # nothing sound: the best effort stays ranked, nothing left out
    keep, out = split_ranked([ranked[3]], lambda g: g.sound, 2e-3)
    assert [g.name for g in keep] == ["d"] and out == []
    # no depth bound: only soundness; neither rule (the paper's ranking): all kept
    keep, out = split_ranked(ranked, lambda g: g.sound, None)
    assert [g.name for g in keep] == ["a", "b", "c"] and [g.name for g in out] == ["d"]
    keep, out = split_ranked(ranked, lambda g: g.sound, None, sound_only=False)
    assert keep == ranked and out == []


def test_fast_mode_ranks_only_sound_grasps_within_the_animation_bound_paper_mode_all() -> None:
    from graspmatch.export.animation import MAX_PENETRATION_M

    assert Params.preset("fast").ranked_max_penetration_m == MAX_PENETRATION_M
    assert Params.preset("fast").rank_unsound is False
    assert Params.preset("paper").rank_unsound is True and Params.preset("paper").ranked_max_penetration_m is None
    hand = HandModel()
    r = synthesize(None, seed=0)
    sound = [is_sound(g, hand.contact_names) for g in r.grasps]
    if any(sound):
        assert all(sound)
    if any(is_sound(g, hand.contact_names) and g.max_penetration_m <= MAX_PENETRATION_M for g in r.grasps + r.unranked):
        assert all(g.max_penetration_m <= MAX_PENETRATION_M for g in r.grasps)
    assert [g.rank for g in r.grasps] == list(range(1, len(r.grasps) + 1))
    assert all(g.rank is None and g.quality.Q > 0 for g in r.unranked)
    p = synthesize(None, seed=0, mode="paper")
    assert p.unranked == [] and p.to_json()["unranked"] == []
