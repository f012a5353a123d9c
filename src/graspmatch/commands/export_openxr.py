"""``graspmatch export-openxr GRASPS.json [--out DIR]``: the OpenXR hand joints of each grasp.

Reads a ``synthesize`` output (or any grasps file whose grasps give ``T_object_hand``,
``joint_angles`` and optionally ``hand``: length_m, breadth_m, side) and writes
``grasp_NN.openxr.json`` per grasp: the 26 ``XR_EXT_hand_tracking`` joints with position,
orientation (x, y, z, w) and radius, in the object frame and relative to the wrist joint
(:mod:`graspmatch.export.openxr`).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any

import typer


def _grasps(path: Path) -> list[dict[str, Any]]:
    from graspmatch.errors import GraspFileError

    if not path.is_file():
        raise GraspFileError(path, "no such file")
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise GraspFileError(path, f"not a readable JSON file ({e})") from e
    if isinstance(data, dict) and "T_object_hand" in data:
        return [data]
    if not isinstance(data, dict) or not isinstance(data.get("grasps"), list):
        raise GraspFileError(path, "has no 'grasps' list (expected the grasps.json that synthesize writes)")
    if not data["grasps"]:
        raise GraspFileError(path, "holds no grasps")
    return data["grasps"]


def export_openxr_cmd(
    grasps_json: Annotated[Path, typer.Argument(help="grasps.json written by 'graspmatch synthesize --out'.")],
    out: Annotated[
        Path | None, typer.Option(help="Folder for grasp_NN.openxr.json (default: beside GRASPS_JSON).")
    ] = None,
    quiet: Annotated[bool, typer.Option("--quiet", help="Print nothing.")] = False,
) -> None:
    """Write the 26 OpenXR hand joints (XR_EXT_hand_tracking) of each grasp as one JSON per grasp."""
    import numpy as np

    from graspmatch.errors import GraspFileError
    from graspmatch.export.openxr import openxr_joints
    from graspmatch.hand.model import HandModel, HandParams

    grasps = _grasps(grasps_json)
    folder = out if out is not None else grasps_json.parent
    folder.mkdir(parents=True, exist_ok=True)
    written = []
    for i, g in enumerate(grasps, 1):
        try:
            h = g.get("hand") or {}
            hand = HandModel(
                HandParams(float(h.get("length_m", 0.185)), float(h.get("breadth_m", 0.085)), h.get("side", "right"))
            )
            q = hand.angles_from_dict(g["joint_angles"])
            T = np.asarray(g["T_object_hand"], dtype=float)
            if T.shape != (4, 4) or not np.isfinite(T).all():
                raise ValueError(f"T_object_hand has shape {T.shape}, expected a finite 4x4")
        except (KeyError, TypeError, ValueError) as e:
            raise GraspFileError(grasps_json, f"grasp {i}: {e}") from e
        doc = {
            "format": "graspmatch.openxr_hand",
            "version": 1,
            "grasp": i,
            "rank": g.get("rank"),
            "pose": g.get("pose"),
            **openxr_joints(hand, q, T),
        }
        p = folder / f"grasp_{i:02d}.openxr.json"
        p.write_text(json.dumps(doc, indent=1) + "\n")
        written.append(p)
    if not quiet:
        typer.echo(f"wrote {len(written)} OpenXR hand file(s) to {folder}")


def register(app: typer.Typer) -> None:
    app.command("export-openxr")(export_openxr_cmd)
