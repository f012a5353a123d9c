"""``graspmatch experiments``: the reduced run end to end, and the pieces it is made of.

The reduced run (``--quick``: 4 database objects, the sander whole and partial, 2 real meshes,
2 candidate poses) is executed once through the CLI; the report, CSV files, figures and JSON are
then checked against direct recomputation.
"""

from __future__ import annotations

import csv
import json
import re
import warnings
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from graspmatch.database.shapes import SHAPES
from graspmatch.database.store import load_database
from graspmatch.experiments import MatchMatrix, MatrixQuery, read_csv, score_matrix
from graspmatch.experiments.matrices import group_stats
from graspmatch.experiments.report import Document
from graspmatch.experiments.runner import (
    QUICK_DATABASE_ROWS,
    QUICK_REAL,
    ExperimentConfig,
    ExperimentResults,
    _real_meshes,
)
from graspmatch.experiments.synthesis import (
    PinnedDatabase,
    R_world_object_for_palm,
    digit_of,
    palm_normal_world,
    reevaluate,
    run_query,
)
from graspmatch.experiments.writeup import build_report
from graspmatch.match import match_scores, query_features
from graspmatch.params import Params
from graspmatch.pipeline import resolve_object
from graspmatch.region import region_from_dict
from graspmatch.render import backend_available
from helpers import DATA, invoke

_GL, _GL_WHY = backend_available()


def run_cli(*args: object):
    """Invoke ``graspmatch experiments ...`` as ``graspmatch.cli.main`` does."""
    from graspmatch.commands import experiments as cmd

    return invoke([cmd], *args)


@pytest.fixture(scope="module")
def db():
    d = load_database()
    d.pose_features()
    return d


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    """The reduced experiments, run once through the command line."""
    out = tmp_path_factory.mktemp("experiments")
    args = ["experiments", "--out", out, "--quick", "--quiet"]
    if DATA.is_dir():
        args += ["--data", DATA]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        code, res = run_cli(*args)
    assert code == 0, res.output
    assert res.stdout.split() == [str(out / "report.md"), str(out / "report.html")]
    return out


# ----------------------------------------------------------------------------- the reduced run
def test_report_has_every_item_with_the_papers_numbers(quick):
    md = (quick / "report.md").read_text()
    for heading in ("Fig. 17 and 18", "Groupings (4, 5, 7; 8, 9; 15, 16)", "Fig. 19 and 20", "Table II",
                    "Fig. 21", "Sec. VI-D", "Palm up versus palm down", "screened out by Q = 0",
                    "Tendon table variants", "Real meshes", "Timings"):
        assert heading in md, heading
    # the paper's own numbers beside ours (Sec. VI-D and Table II for the sander)
    for number in ("12.56", "24.3", "13.2", "13.58", "softball 59 (2)", "softball 31 (4)", "several minutes"):
        assert number in md, number
    n_cmp = md.count("> **Paper:**")
    assert n_cmp == md.count("> **Why:**") == md.count("> **Ours:**") >= 10
    assert "anatomical" in md and "Table III as printed" in md
    html = (quick / "report.html").read_text()
    assert html.startswith("<!DOCTYPE html>") and html.rstrip().endswith("</html>")
    figures = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", md)
    assert html.count("data:image/png;base64,") == len(figures) >= 5
    assert html.count('<div class="cmp">') == n_cmp


def test_figures_exist_and_show_something(quick):
    md = (quick / "report.md").read_text()
    figures = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", md)
    for f in figures:
        im = np.asarray(Image.open(quick / f).convert("L"), dtype=float)
        assert im.shape[0] > 100 and im.shape[1] > 200, f
        assert im.std() > 10.0, f  # not a blank image
    if _GL:
        assert any(f.startswith("fig21_") for f in figures)
        assert "fig26_thumb.png" in figures or "fig26_screened.png" in figures
    else:
        assert "Renders skipped" in md, _GL_WHY


def test_database_matrix_csv_equals_direct_scores(quick, db):
    rows, cols, E = read_csv(quick / "fig17_E.csv")
    _, cols_w, Ew = read_csv(quick / "fig18_Ew.csv")
    assert cols == cols_w and len(cols) == 17 and cols[0] == "softball" and cols[-1] == "mouse"  # paper order
    assert rows == ["1-Softball", "5-Mug", "9-CD", "15-Phone"] and len(rows) == len(QUICK_DATABASE_ROWS)
    rec = db.record("mug")
    region = region_from_dict(rec.region, "mug region", base_dir=db.root)
    direct = {s.pose: s for s in match_scores(db, query_features(db.object(rec), region, Params()), Params())}
    r = rows.index("5-Mug")
    for c, pose in enumerate(cols):
        assert E[r, c] == pytest.approx(direct[pose].E * 1000, rel=2e-5)
        assert Ew[r, c] == pytest.approx(direct[pose].Ew * 1000, rel=2e-5)
    # the counts in results.json follow from the CSV
    res = json.loads((quick / "results.json").read_text())
    own = [c.split("-", 1)[1] for c in rows]
    own = [next(s for s in SHAPES if SHAPES[s].label == lab) for lab in own]
    for key, M in (("E", E), ("Ew", Ew)):
        ranks = [1 + int((M[i] < M[i, cols.index(p)]).sum()) for i, p in enumerate(own)]
        assert res["database"]["matrix"]["ranks"][key] == ranks
        assert res["database"]["counts"][key]["top1"] == sum(r == 1 for r in ranks)
        assert res["database"]["counts"][key]["top3"] == sum(r <= 3 for r in ranks)


def test_table2_and_timings(quick):
    res = json.loads((quick / "results.json").read_text())
    tim = json.loads((quick / "timings.json").read_text())
    assert set(res["table2"]) == {"fast|sander|0", "paper|sander|0", "fast|sander|1", "paper|sander|1"}
    for key, v in res["table2"].items():
        # the query's 2 poses; fast mode may go on down the ranking for a few distinct grasps
        # (graspmatch.ranking), each such pose marked extra with its fallback step
        first = [c for c in v["candidates"] if not c["extra"]]
        assert len(first) == 2 and v["candidates"][:2] == first
        assert all(c.get("fallback") for c in v["candidates"][2:])
        assert v["n_candidates"] == len(v["grasps"])
        # clusters only for poses with more than 8 alignments (the paper's rule)
        for c in v["candidates"]:
            assert c["clustered"] == (c["alignments"] > 8)
            if not c["clustered"]:
                assert c["clusters"] == 0
        ranked = [g["Q"] for g in v["grasps"] if g["rank"] is not None]
        assert all(q > 0 for q in ranked)
        if key.startswith("paper|"):  # the paper ranks by Q; fast mode puts sound, distinct grasps first
            assert ranked == sorted(ranked, reverse=True)
    # the softball pose aligns to the sander knob in both modes (the paper: 31 alignments, 4 clusters)
    soft = {m: next(c for c in res["table2"][f"{m}|sander|1"]["candidates"] if c["pose"] == "softball")
            for m in ("fast", "paper")}
    assert soft["fast"]["alignments"] >= soft["paper"]["alignments"] >= 1
    for q in ("Sander (whole)", "Sander (partial)"):
        for m in ("fast", "paper"):
            assert tim["per_query"][q][m]["median_s"] > 0.0  # a figure for the report, not bounded here
    assert tim["total_s"] > 0  # the time itself is a benchmark figure, not a test
    best = {(b["object"], b["partial"], b["mode"]): b for b in res["best"]}
    assert best[("sander", True, "fast")]["best_Q"] > 0
    assert best[("sander", True, "fast")]["best_pose"] == "softball"


def test_sec_vi_d_analyses(quick):
    res = json.loads((quick / "results.json").read_text())
    flips = res["palm"]["flips"]
    assert flips and all(f["Q_palm_up"] >= 0 and f["Q_palm_down"] >= 0 for f in flips)
    # Sec. VI-D: palm up is stronger (flexors) for most grasps
    assert sum(f["Q_palm_up"] > f["Q_palm_down"] for f in flips) > len(flips) / 2
    for a in res["thumb_ablation"]:
        assert a["thumb_contacts"] and 0.0 <= a["Q_without_thumb"] <= a["Q"] + 1e-9
    for s in res["screened"]:
        assert s["reason"]
    t = res["tendons"]
    assert t["anatomical"]["candidates"] == t["paper"]["candidates"]


def test_real_meshes_or_skip_reason(quick):
    res = json.loads((quick / "results.json").read_text())
    md = (quick / "report.md").read_text()
    if not DATA.is_dir():
        assert "skipped" in res["real"] and "Skipped:" in md
        return
    assert [g["file"] for g in res["real"]["grasps"]] == list(QUICK_REAL)
    _, cols, Ew = read_csv(quick / "real_Ew.csv")
    soft = Ew[0]
    assert cols[int(np.argmin(soft))] == "softball"  # the YCB softball finds the softball pose
    assert res["real"]["grasps"][0]["best_Q"] > 0


def test_real_meshes_skipped_without_data(tmp_path, db):
    R = ExperimentResults(ExperimentConfig.make(quick=True, data_dir=None), tmp_path)
    _real_meshes(R, db, db.names, Params(), False, lambda s, f: None)
    assert "absent" in R.results["real"]["skipped"]
    R2 = ExperimentResults(ExperimentConfig.make(quick=True, data_dir=tmp_path), tmp_path)
    _real_meshes(R2, db, db.names, Params(), False, lambda s, f: None)
    assert "none of the real meshes" in R2.results["real"]["skipped"]


def test_bad_data_option(tmp_path):
    code, res = run_cli("experiments", "--out", tmp_path, "--quick", "--data", tmp_path / "nope")
    assert code == 2 and "no such folder" in str(res.exception)


# ----------------------------------------------------------------------------- pieces
def _toy_matrix() -> MatchMatrix:
    E = np.array([[1.0, 2.0, 3.0], [2.0, 1.0, 1.5], [4.0, 1.0, 2.0]])
    return MatchMatrix(("a", "b", "c"), ("pa", "pb", "pc"), E, E[:, ::-1].copy(), (("pa",), ("pb",), ("pc",)))


def test_matrix_ranks_counts_and_shade():
    M = _toy_matrix()
    assert M.own_ranks("E").tolist() == [1, 1, 2]
    assert M.top_k("E", 1) == 2 and M.top_k("E", 2) == 3
    assert M.own_ranks("Ew").tolist() == [3, 1, 3]  # Ew rows: [3, 2, 1], [1.5, 1, 2], [2, 1, 4]
    assert M.best("E", 2, 2) == ["pb", "pc"]
    S = M.row_shade("E", white_ratio=4.0)
    assert S[0].tolist() == pytest.approx([0.0, 0.5, np.log(3) / np.log(4)])
    assert S[2, 0] == 1.0 and S.min() == 0.0
    with pytest.raises(ValueError):
        M.values("F")
    # a row with a matching kind of two poses ranks its better one
    M2 = MatchMatrix(M.rows, M.cols, M.E, M.Ew, (("pb", "pc"), (), ("pa",)))
    assert M2.own_ranks("E").tolist() == [2, 0, 3]


def test_group_stats_known_answer():
    # poses x and y confuse each other; z is far from both
    E = np.array([[1.0, 1.2, 5.0], [1.1, 1.0, 6.0], [4.0, 4.0, 1.0]])
    M = MatchMatrix(("X", "Y", "Z"), ("x", "y", "z"), E, E, (("x",), ("y",), ("z",)))
    g = group_stats(M, "E", ["x", "y"])
    assert g.in_group_best == 2 and g.mean_rank_in_group == 1.0
    assert g.ratio == pytest.approx(((1.2 + 1.1) / 2) / ((1.2 + 5.0 + 1.1 + 6.0) / 4))


def test_csv_round_trip(tmp_path):
    M = _toy_matrix()
    rows, cols, V = read_csv(M.write_csv(tmp_path / "m.csv", "Ew"))
    assert rows == list(M.rows) and cols == list(M.cols)
    np.testing.assert_allclose(V, M.Ew * 1000, rtol=1e-6)
    with (tmp_path / "m.csv").open() as fh:
        assert next(csv.reader(fh))[0] == "object \\ pose (Ew, mm)"


def test_score_matrix_is_seeded(db):
    """Same seed, same matrix; the query's random features do depend on the seed.

    (Only the query seed is changed: another ``Params.seed`` would rebuild the database cache.)
    """
    q = [MatrixQuery("ball", resolve_object("builtin:baseball"), None, ("baseball",))]
    a = score_matrix(db, q, Params())
    b = score_matrix(db, q, Params())
    np.testing.assert_array_equal(a.Ew, b.Ew)
    np.testing.assert_array_equal(a.E, b.E)
    assert a.own_ranks("Ew")[0] == 1
    f0 = query_features(q[0].object, None, Params()).features.values
    f1 = query_features(q[0].object, None, Params(seed=1)).features.values
    assert not np.array_equal(f0[:100], f1[:100])


def test_pinned_database_keeps_full_scores_and_reevaluate_reproduces_q(db):
    obj = resolve_object("builtin:sander")
    region = region_from_dict(SHAPES["sander"].region)
    full = {s.pose: s for s in match_scores(db, query_features(obj, region))}
    pinned = PinnedDatabase(db, ["softball"])
    (only,) = match_scores(pinned, query_features(obj, region))
    assert only.pose == "softball" and only.Ew == full["softball"].Ew and only.E == full["softball"].E
    run = run_query(("sander", True), obj, region, db=pinned, mode="fast", poses=1)
    assert run.error is None and run.grasps
    for g in run.all_grasps:
        r = reevaluate(run.result, g, obj=obj)
        assert r.Q == pytest.approx(g["quality"]["Q"], rel=1e-7, abs=1e-9)
    g = run.grasps[0]
    for up in (True, False):
        R = R_world_object_for_palm(g, up)
        assert np.allclose(R.T @ R, np.eye(3)) and np.linalg.det(R) == pytest.approx(1.0)
        np.testing.assert_allclose(palm_normal_world(g, R), [0, 0, 1.0 if up else -1.0], atol=1e-9)
    # removing every contact leaves nothing to hold with
    assert reevaluate(run.result, g, obj=obj, drop=lambda n: True).Q == 0.0


def test_no_grasp_run_keeps_its_candidates(db):
    obj = resolve_object("builtin:spray_bottle")
    region = region_from_dict(SHAPES["spray_bottle"].region)
    run = run_query(("spray_bottle", True), obj, region, db=PinnedDatabase(db, ["bubble_gun"]), mode="paper", poses=1)
    if run.error is None:
        pytest.skip("the bubble gun pose now aligns to the spray bottle neck; nothing to check")
    assert run.grasps == [] and run.result is None
    assert [c["pose"] for c in run.candidates] == ["bubble_gun"] and run.candidates[0]["alignments"] == 0
    assert run.candidates[0]["triangle_matches"] >= 0


def test_digits_and_report_document(tmp_path):
    assert [digit_of(n) for n in ("thumb_tip", "index_distal_pad", "palm_mid_ring", "thenar_web_space")] == [
        "thumb", "index", "palm", "palm"]
    doc = Document("T")
    doc.h(1, "Sec")
    doc.p("a **b** `c<d>` e|f")
    doc.table(("x", "y"), [(1, "p|q")], "cap")
    doc.compare("1", "2", "because")
    Image.new("RGB", (4, 4), (10, 20, 30)).save(tmp_path / "f.png")
    doc.figure("f.png", "fig")
    md, html = doc.write(tmp_path)
    m = md.read_text()
    assert "| 1 | p\\|q |" in m and "![fig](f.png)" in m and "> **Why:** because" in m
    h = html.read_text()
    assert "<b>b</b>" in h and "<code>c&lt;d&gt;</code>" in h and "data:image/png;base64," in h


def test_build_report_needs_only_results(quick):
    """The write-up is a pure function of the collected numbers (rebuilt from results.json)."""
    res = json.loads((quick / "results.json").read_text())
    tim = json.loads((quick / "timings.json").read_text())
    R = ExperimentResults(ExperimentConfig.make(quick=True), quick, res, tim, figures=_figure_map(quick))
    doc = build_report(R)
    assert "Table II, Sander (partial)" in doc.markdown()


def _figure_map(out: Path) -> dict[str, str]:
    m = {p.stem: p.name for p in out.glob("*.png")}
    out_map = {k: m[k] for k in ("fig17_E", "fig18_Ew", "fig19_whole_Ew", "fig20_partial_Ew") if k in m}
    out_map["fig19_whole"] = m["fig19_whole_Ew"]
    out_map["fig20_partial"] = m["fig20_partial_Ew"]
    for k in ("real_E", "real_Ew"):
        if k in m:
            out_map[k] = m[k]
    return out_map


def test_results_do_not_depend_on_the_number_of_jobs(quick, tmp_path):
    """The queries run in parallel by default; one process gives the same results.json."""
    args = ["experiments", "--out", tmp_path / "one", "--quick", "--quiet", "--jobs", "1"]
    if DATA.is_dir():
        args += ["--data", DATA]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        code, res = run_cli(*args)
    assert code == 0, res.output
    one = json.loads((tmp_path / "one" / "results.json").read_text())
    default = json.loads((quick / "results.json").read_text())
    assert one == default
