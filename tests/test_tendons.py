"""The tendon model: our transcription of Table III, M and P (paper Appendix, Eq. 10)."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from graspmatch._resources import read_text
from graspmatch.hand import JOINT_INDEX, JOINT_NAMES
from graspmatch.hand.tendons import load_tendon_model, read_table

SHARED_TENDONS = Path(__file__).resolve().parents[2] / "shared" / "data" / "biomech" / "tendons.csv"


def col(model, name: str) -> np.ndarray:
    return model.M[:, model.names.index(name)]


def test_table_has_every_printed_entry() -> None:
    rows = read_table()
    assert len(rows) == 133  # 67 left-column + 66 right-column entries
    assert sum(r.finger in ("index", "middle", "ring") for r in rows) == 67
    assert {r.motion for r in rows} == {"flex", "ext", "add", "abd", "opp"}
    assert len({(r.finger, r.tendon) for r in rows}) == 37
    assert "Extenxor" not in read_text("tendons.csv")  # A6
    assert "tendons_notes" not in read_text("tendons.csv")
    notes = read_text("tendons_notes.md")
    for item in [f"A{i}." for i in range(1, 13)]:
        assert item in notes


def test_transcription_agrees_with_the_shared_one() -> None:
    if not SHARED_TENDONS.is_file():
        pytest.skip(f"{SHARED_TENDONS} not present (only in the project's data area)")
    with SHARED_TENDONS.open() as fh:
        ref = [
            (r["finger"], float(r["relative_tension"]), r["joint"], r["dof"], float(r["moment_arm_mm"]))
            for r in csv.DictReader(fh)
        ]
    ours = [(r.finger, r.relative_tension, r.joint, r.motion, r.moment_arm_mm) for r in read_table()]
    assert ours == ref


def test_paper_model_shapes_units_and_forces() -> None:
    tm = load_tendon_model()
    assert tm.n == 35  # FDMB and ODM (little CMC opposition only) dropped, A3
    assert tm.M.shape == (21, 35) and tm.max_force.shape == (35,)
    assert "little_FDMB" not in tm.names and "little_ODM" not in tm.names
    f = dict(zip(tm.names, tm.max_force, strict=True))
    assert f["index_FDP"] == pytest.approx(143.5)
    assert f["middle_FDS"] == pytest.approx(180.7, abs=0.01)  # the Appendix's worked example
    assert f["thumb_ADPt"] == pytest.approx(143.5 * 3.0 / 2.7)  # A4: as printed
    # metres: the largest arm is adductor pollicis (t) at the CMC, 36.9 mm
    assert np.abs(tm.M).max() == pytest.approx(0.0369)
    assert np.allclose(tm.MP, tm.M * tm.max_force)
    assert np.allclose(tm.P, np.diag(tm.max_force))


def test_signs_follow_footnote_b() -> None:
    tm = load_tendon_model()
    fdp = col(tm, "index_FDP")
    assert fdp[JOINT_INDEX["index_mcp_flex"]] == pytest.approx(0.0111)
    assert fdp[JOINT_INDEX["index_mcp_abd"]] == pytest.approx(0.0011)  # "MCP add" -> +
    assert fdp[JOINT_INDEX["index_dip_flex"]] == pytest.approx(0.0041)
    edc = col(tm, "index_EDC")
    assert edc[JOINT_INDEX["index_mcp_flex"]] == pytest.approx(-0.0086)
    assert edc[JOINT_INDEX["index_mcp_abd"]] == pytest.approx(-0.0002)
    apl = col(tm, "thumb_APL")  # CMC ext 7.1, CMC abd 10.5
    assert apl[JOINT_INDEX["thumb_cmc_flex"]] == pytest.approx(-0.0071)
    assert apl[JOINT_INDEX["thumb_cmc_abd"]] == pytest.approx(-0.0105)
    epl = col(tm, "thumb_EPL")
    assert epl[JOINT_INDEX["thumb_cmc_abd"]] == pytest.approx(0.0095)  # CMC add
    assert epl[JOINT_INDEX["thumb_ip_flex"]] == pytest.approx(-0.0041)
    adm = col(tm, "little_ADM")  # CMC opp dropped, the rest kept
    assert np.count_nonzero(adm) == 3
    # every tendon acts only on its own digit; flexors flex
    for i, (name, digit) in enumerate(zip(tm.names, tm.fingers, strict=True)):
        rows = np.nonzero(tm.M[:, i])[0]
        assert all(JOINT_NAMES[r].startswith(digit + "_") for r in rows), name
    for d in ("index", "middle", "ring", "little"):
        assert col(tm, f"{d}_FDP")[JOINT_INDEX[f"{d}_pip_flex"]] > 0


def test_anatomical_variant_changes_only_the_listed_entries() -> None:
    paper, anat = load_tendon_model("paper"), load_tendon_model("anatomical")
    assert paper.n == anat.n == 35
    # A2: PIP 2.6 / DIP 1.6 for the palmar interossei II and III
    for name, d in (("ring_PI2", "ring"), ("little_PI3", "little")):
        assert col(paper, name)[JOINT_INDEX[f"{d}_dip_flex"]] == pytest.approx(-0.0026)
        assert col(anat, name)[JOINT_INDEX[f"{d}_pip_flex"]] == pytest.approx(-0.0026)
        assert col(anat, name)[JOINT_INDEX[f"{d}_dip_flex"]] == pytest.approx(-0.0016)
    # A7: DI IV on the ring finger
    assert "little_DI4" in paper.names and "ring_DI4" in anat.names
    assert col(anat, "ring_DI4")[JOINT_INDEX["ring_mcp_abd"]] == pytest.approx(-0.0061)
    # A8: DI II abducts the middle finger
    assert col(paper, "middle_DI2")[JOINT_INDEX["middle_mcp_abd"]] == pytest.approx(0.0061)
    assert col(anat, "middle_DI2")[JOINT_INDEX["middle_mcp_abd"]] == pytest.approx(-0.0061)
    # A12: FDP MCP add takes the index value
    for d in ("middle", "ring", "little"):
        assert col(paper, f"{d}_FDP")[JOINT_INDEX[f"{d}_mcp_abd"]] == pytest.approx(0.006)
        assert col(anat, f"{d}_FDP")[JOINT_INDEX[f"{d}_mcp_abd"]] == pytest.approx(0.0011)
    assert sorted(paper.max_force) == pytest.approx(sorted(anat.max_force))


def test_cached_read_only_and_bad_variant() -> None:
    assert load_tendon_model() is load_tendon_model("paper")
    with pytest.raises(ValueError, match="read-only"):
        load_tendon_model().M[0, 0] = 1.0
    with pytest.raises(ValueError, match="anatomical"):
        load_tendon_model("nonsense")  # type: ignore[arg-type]
