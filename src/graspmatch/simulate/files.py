"""Reading grasps for ``graspmatch simulate`` and writing ``simulation.json``.

Input: a ``synthesize --out`` folder (its ``grasps.json``), a ``grasps.json`` or one grasp file.
Each grasp needs ``T_object_hand`` (4x4, object frame, metres) and ``joint_angles`` (all 21
names, radians); ``hand``, ``rank``, ``pose`` and ``quality.Q`` are used when present.  The
object is the top-level (or per-grasp) ``object``: mesh ``path`` (relative to the JSON file),
``units``, ``up`` (or ``up_axis``), ``mass_kg``.

Output ``simulation.json``::

    {"format": "graspmatch.simulation", "version": 1, "source": "grasps.json",
     "object": {"name", "path", "mass_kg", "pieces", "decomposed"},
     "protocol": {... the constants of graspmatch.simulate ..., "mu", "duration_s"},
     "grasps": [{"index": 0, "rank": 1, "pose": "mug", "Q": 1.2,
                 "simulation": {"held", "held_directions", "directions": {...}, ...}}, ...]}
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from graspmatch._io import read_json_file
from graspmatch.errors import GraspFileError
from graspmatch.hand.model import JOINT_NAMES, HandParams

FloatArray = NDArray[np.float64]

FORMAT = "graspmatch.simulation"
VERSION = 1


@dataclass(frozen=True)
class GraspEntry:
    """One grasp to simulate (object frame, metres, radians)."""

    index: int
    rank: int | None
    pose: str
    Q: float | None
    q: FloatArray
    T_object_hand: FloatArray
    hand: HandParams


@dataclass(frozen=True)
class GraspsInput:
    """What ``graspmatch simulate`` reads."""

    path: Path
    object: dict[str, Any]
    mesh_path: Path
    parameters: dict[str, Any]
    grasps: list[GraspEntry]


def resolve_grasps_path(target: str | Path) -> Path:
    """``DIR`` -> ``DIR/grasps.json``; a file stays itself."""
    p = Path(target)
    if p.is_dir():
        p = p / "grasps.json"
        if not p.is_file():
            raise GraspFileError(p, "no grasps.json in this folder (run `graspmatch synthesize --out DIR` first)")
    elif not p.is_file():
        raise GraspFileError(p, "no such file or folder")
    return p


def _entry(path: Path, i: int, g: Any, hand_default: Any) -> GraspEntry:
    where = f"grasps[{i}]"
    if not isinstance(g, Mapping):
        raise GraspFileError(path, f"{where}: is not a JSON object")
    try:
        T = np.asarray(g["T_object_hand"], dtype=np.float64)
    except (KeyError, TypeError, ValueError):
        raise GraspFileError(path, f"{where}: needs T_object_hand, a 4x4 list of numbers") from None
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise GraspFileError(path, f"{where}: T_object_hand must be a finite 4x4 matrix")
    R = T[:3, :3]
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-5) or np.linalg.det(R) < 0:
        raise GraspFileError(path, f"{where}: T_object_hand is not rigid (its 3x3 block is not a rotation)")
    ja = g.get("joint_angles")
    if not isinstance(ja, Mapping):
        raise GraspFileError(path, f"{where}: joint_angles must be an object {{joint name: radians}}")
    unknown = sorted(set(ja) - set(JOINT_NAMES))
    missing = [n for n in JOINT_NAMES if n not in ja]
    if unknown or missing:
        raise GraspFileError(path, f"{where}: joint_angles: unknown {unknown}, missing {missing}")
    try:
        q = np.array([float(ja[n]) for n in JOINT_NAMES])
    except (TypeError, ValueError):
        raise GraspFileError(path, f"{where}: joint angles must be numbers (radians)") from None
    if not np.all(np.isfinite(q)):
        raise GraspFileError(path, f"{where}: joint angles must be finite")
    h = g.get("hand", hand_default) or {}
    try:
        hand = HandParams(
            float(h.get("length_m", 0.185)), float(h.get("breadth_m", 0.085)), str(h.get("side", "right"))
        )  # type: ignore[arg-type]
    except (TypeError, ValueError, AttributeError) as e:
        raise GraspFileError(path, f"{where}: bad hand: {e}") from None
    qual = g.get("quality")
    Q = qual.get("Q") if isinstance(qual, Mapping) else None
    Q = float(Q) if isinstance(Q, int | float) and math.isfinite(Q) else None
    rank = g.get("rank")
    rank = int(rank) if isinstance(rank, int) and not isinstance(rank, bool) else None
    return GraspEntry(i, rank, str(g.get("pose") or ""), Q, q, T, hand)


def read_grasps(target: str | Path) -> GraspsInput:
    """Read a grasps file or folder (module docstring).

    Raises:
        GraspFileError: naming the file and the problem.
    """
    path = resolve_grasps_path(target)
    data = read_json_file(path, "the grasps file", GraspFileError)
    if not isinstance(data, Mapping):
        raise GraspFileError(path, "the top level must be a JSON object")
    if "T_object_hand" in data:
        raw = [data]
    else:
        raw = data.get("grasps")
        if not isinstance(raw, list):
            raise GraspFileError(path, 'neither a grasps file (a "grasps" list) nor one grasp ("T_object_hand")')
        if not raw:
            raise GraspFileError(path, 'the "grasps" list is empty: nothing to simulate')
    obj = data.get("object")
    if not isinstance(obj, Mapping) and isinstance(raw[0], Mapping):
        obj = raw[0].get("object")
    if not isinstance(obj, Mapping) or not isinstance(obj.get("path"), str) or not obj["path"]:
        raise GraspFileError(path, 'needs an "object" with a mesh "path" to simulate')
    mesh_path = Path(obj["path"]).expanduser()
    if not mesh_path.is_absolute():
        mesh_path = (path.parent / mesh_path).resolve()
    params = data.get("parameters") if isinstance(data.get("parameters"), Mapping) else {}
    grasps = [_entry(path, i, g, data.get("hand")) for i, g in enumerate(raw)]
    return GraspsInput(path, dict(obj), mesh_path, dict(params or {}), grasps)


def write_simulation(path: str | Path, payload: dict[str, Any]) -> Path:
    """Write ``simulation.json`` atomically; returns the path."""
    p = Path(path)
    tmp = p.with_name(p.name + ".tmp")
    tmp.write_text(json.dumps({"format": FORMAT, "version": VERSION, **payload}, indent=1) + "\n", encoding="utf-8")
    tmp.replace(p)
    return p
