"""The tendon model of the paper's Appendix: moment arms M and maximal tendon forces P (Eq. 10).

The data is our own transcription of Table III ("TENDON DATA") in ``graspmatch/data/tendons.csv``:
one row per printed entry, ``finger, tendon, muscle, relative_tension, joint, motion,
moment_arm_mm``, moment arms as printed (absolute values, mm).  How each oddity of the printed
table is resolved is written in ``graspmatch/data/tendons_notes.md`` (items A1-A11).

Building M (21 x n, metres)
---------------------------
* Footnote b: flexors and adductors have positive moment arms, extensors and abductors negative.
  So a ``flex``/``add`` row gives ``+|arm|`` and an ``ext``/``abd`` row ``-|arm|``, in the column of
  that joint's DOF.  Our hand model's positive senses are exactly Table III's (flexion, and
  "adduction" as the table means it per finger; see :mod:`graspmatch.hand.model`), so no sign is
  changed per finger.
* Finger rows: ``MCP flex/ext`` -> ``{f}_mcp_flex``, ``MCP add/abd`` -> ``{f}_mcp_abd``,
  ``PIP`` -> ``{f}_pip_flex``, ``DIP`` -> ``{f}_dip_flex``.  Thumb rows: ``CMC flex/ext`` ->
  ``thumb_cmc_flex``, ``CMC add/abd`` -> ``thumb_cmc_abd``, likewise ``MCP``, ``IP`` ->
  ``thumb_ip_flex``.
* The little finger's ``CMC opp`` rows are dropped (the Appendix fixes the ring/little CMC DOFs);
  a tendon left with no DOF (Flexor Digiti Minimi Brevis, Opponens Digiti Minimi) is dropped.
* P = diag(p_max), p_max = 143.5 N x relative tension / 2.7 (FDP index: 4.1 cm^2 x 35 N/cm^2).

Variants (``load_tendon_model(variant=...)``):

``"paper"`` (default)
    Every value exactly as printed (only the structural resolutions A1, A3, A5, A6 applied).
``"anatomical"``
    Also applies the anatomical corrections of the notes: A2 (Palmar Interossei II and III get
    PIP 2.6 / DIP 1.6, as Palmar Interosseus I that they copy), A7 (Dorsal Interosseus IV moved to
    the ring finger, where it inserts; MCP ``abd`` there), A8 (Dorsal Interosseus II abducts the
    middle finger radially: ``abd``, -6.1 mm in our middle-finger convention, which is the index's)
    and A12 (FDP's MCP adduction arm of the middle, ring and little fingers, printed 6 mm, takes
    the index's 1.1 mm; with 6 mm those fingers cannot press along their pad normals at all).
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass
from functools import lru_cache
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from graspmatch._resources import read_text
from graspmatch.hand.model import DIGITS, JOINT_INDEX, N_DOF

FloatArray = NDArray[np.float64]
Variant = Literal["paper", "anatomical"]
VARIANTS: tuple[str, ...] = ("paper", "anatomical")

#: Maximal force of the index FDP [N]: PCSA 4.1 cm^2 x 35 N/cm^2 (Appendix, after Valero-Cuevas).
FDP_INDEX_FORCE_N = 4.1 * 35.0
#: Relative tension of the index FDP (Table III, Brand & Hollister).
FDP_INDEX_RELATIVE_TENSION = 2.7
#: Table III prints moment arms without units; they are millimetres (tendons_notes.md, "Units").
MM = 1e-3

#: Index FDP MCP adduction arm (Table III), used for the other fingers in the anatomical variant.
_FDP_INDEX_ADD_MM = 1.1

_SIGN = {"flex": 1.0, "add": 1.0, "ext": -1.0, "abd": -1.0}
_AXIS = {"flex": "flex", "ext": "flex", "add": "abd", "abd": "abd"}


@dataclass(frozen=True)
class TendonRow:
    """One printed entry of Table III (moment arm as printed, absolute value, mm)."""

    finger: str
    tendon: str
    muscle: str
    relative_tension: float
    joint: str
    motion: str
    moment_arm_mm: float


@dataclass(frozen=True, eq=False)
class TendonModel:
    """Tendon moment arms and maximal forces of one hand (Eq. 10: tau = M P a).

    Attributes:
        names: (n,) tendon names ``"{finger}_{abbreviation}"``, e.g. ``"index_FDP"``.
        fingers: (n,) digit each tendon acts on (``"index"`` ... ``"thumb"``).
        muscles: (n,) muscle names as printed (footnote markers removed).
        M: (21, n) signed moment arms [m], rows in :data:`~graspmatch.hand.model.JOINT_NAMES`
            order; positive = flexion / adduction torque per newton of tendon force.
        max_force: (n,) maximal tendon forces p_max [N].
        variant: which resolution of the printed oddities was used.
    """

    names: tuple[str, ...]
    fingers: tuple[str, ...]
    muscles: tuple[str, ...]
    M: FloatArray
    max_force: FloatArray
    variant: str = "paper"

    @property
    def n(self) -> int:
        """Number of tendons."""
        return len(self.names)

    @property
    def P(self) -> FloatArray:
        """(n, n) diag(p_max) [N]."""
        return np.diag(self.max_force)

    @property
    def MP(self) -> FloatArray:
        """(21, n) joint torque per unit activation, M @ P [N m]."""
        return self.M * self.max_force[None, :]

    def tendons_of(self, digit: str) -> NDArray[np.int64]:
        """Indices of the tendons acting on ``digit``."""
        return np.array([i for i, f in enumerate(self.fingers) if f == digit], dtype=np.int64)

def read_table() -> tuple[TendonRow, ...]:
    """The 133 printed entries of Table III from the package's ``tendons.csv``."""
    text = read_text("tendons.csv")
    rows = []
    for r in csv.DictReader(io.StringIO(text)):
        rows.append(
            TendonRow(
                r["finger"], r["tendon"], r["muscle"], float(r["relative_tension"]), r["joint"],
                r["motion"], float(r["moment_arm_mm"]),
            )
        )
    return tuple(rows)


def _apply_variant(rows: tuple[TendonRow, ...], variant: str) -> list[TendonRow]:
    if variant == "paper":
        return list(rows)
    out: list[TendonRow] = []
    for r in rows:
        # A2: PI II (ring) and PI III (little) print DIP 2.6 / PIP 1.6; PI I prints PIP 2.6 / DIP 1.6.
        if r.tendon in ("PI2", "PI3") and r.joint in ("PIP", "DIP") and r.motion == "ext":
            r = TendonRow(r.finger, r.tendon, r.muscle, r.relative_tension,
                          "PIP" if r.joint == "DIP" else "DIP", r.motion, r.moment_arm_mm)
        # A7: Dorsal Interosseus IV inserts on the ulnar side of the ring finger.
        if r.finger == "little" and r.tendon == "DI4":
            r = TendonRow("ring", r.tendon, r.muscle, r.relative_tension, r.joint, r.motion,
                          r.moment_arm_mm)
        # A8: Dorsal Interosseus II pulls the middle finger radially (abduction in our convention).
        if r.finger == "middle" and r.tendon == "DI2" and r.motion == "add":
            r = TendonRow(r.finger, r.tendon, r.muscle, r.relative_tension, r.joint, "abd",
                          r.moment_arm_mm)
        # A12: FDP's MCP adduction arm, 6 mm for middle/ring/little, takes the index value.
        if r.tendon == "FDP" and r.finger != "index" and r.joint == "MCP" and r.motion == "add":
            r = TendonRow(r.finger, r.tendon, r.muscle, r.relative_tension, r.joint, r.motion,
                          _FDP_INDEX_ADD_MM)
        out.append(r)
    return out


def _dof_of(finger: str, joint: str, motion: str) -> int | None:
    """Row of M for a printed (finger, joint, motion), or None when the DOF is not modelled."""
    if motion not in _SIGN:  # "opp" of the little finger's fixed CMC (A3)
        return None
    axis = _AXIS[motion]
    if finger == "thumb":
        if joint == "IP":
            return JOINT_INDEX["thumb_ip_flex"]
        if joint in ("CMC", "MCP"):
            return JOINT_INDEX[f"thumb_{joint.lower()}_{axis}"]
        return None
    if joint == "MCP":
        return JOINT_INDEX[f"{finger}_mcp_{axis}"]
    if joint in ("PIP", "DIP") and axis == "flex":
        return JOINT_INDEX[f"{finger}_{joint.lower()}_flex"]
    return None  # CMC of a finger: fixed


def build_tendon_model(rows: tuple[TendonRow, ...] | list[TendonRow], variant: str = "paper") -> TendonModel:
    """Assemble M and p_max from table rows (already resolved for ``variant``)."""
    order: list[tuple[str, str]] = []
    info: dict[tuple[str, str], tuple[str, float]] = {}
    cols: dict[tuple[str, str], FloatArray] = {}
    for r in rows:
        key = (r.finger, r.tendon)
        if key not in info:
            order.append(key)
            info[key] = (r.muscle, r.relative_tension)
            cols[key] = np.zeros(N_DOF)
        elif info[key][1] != r.relative_tension:
            raise ValueError(f"tendon {key} has two relative tensions")
        d = _dof_of(r.finger, r.joint, r.motion)
        if d is None:
            continue
        if cols[key][d] != 0.0:
            raise ValueError(f"tendon {key} has two moment arms for DOF {d}")
        cols[key][d] = _SIGN[r.motion] * r.moment_arm_mm * MM
    kept = [k for k in order if np.any(cols[k] != 0.0)]
    kept.sort(key=lambda k: DIGITS.index(k[0]))  # digit order, table order within a digit
    M = np.column_stack([cols[k] for k in kept])
    rt = np.array([info[k][1] for k in kept])
    return TendonModel(
        names=tuple(f"{f}_{t}" for f, t in kept),
        fingers=tuple(f for f, _ in kept),
        muscles=tuple(info[k][0] for k in kept),
        M=M,
        max_force=FDP_INDEX_FORCE_N * rt / FDP_INDEX_RELATIVE_TENSION,
        variant=variant,
    )


@lru_cache(maxsize=4)
def _load_cached(variant: str) -> TendonModel:
    model = build_tendon_model(_apply_variant(read_table(), variant), variant)
    model.M.setflags(write=False)
    model.max_force.setflags(write=False)
    return model


def load_tendon_model(variant: Variant = "paper") -> TendonModel:
    """The tendon model from the packaged Table III (cached; its arrays are read-only).

    Args:
        variant: ``"paper"`` (every value as printed) or ``"anatomical"`` (notes A2, A7, A8,
            A12).
    """
    if variant not in VARIANTS:
        raise ValueError(f"unknown tendon variant {variant!r}; valid: {', '.join(VARIANTS)}")
    return _load_cached(variant)
