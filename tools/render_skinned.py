"""Render the skinned hand on synthesised grasps, and a frame strip of one reach-and-grasp animation.

Usage:  python tools/render_skinned.py OUT_DIR RESULT_DIR [RESULT_DIR ...]

Each RESULT_DIR is a ``graspmatch synthesize --out`` folder (grasps.json + object.ply).  Writes
``OUT_DIR/skinned_<object>.png`` (the best grasp of each folder, skinned hand, contacts in red) and
``OUT_DIR/reach_and_grasp_<object>.png`` for the first folder: four frames of its best grasp's
animation side by side (start, mid-approach, pre-shape, closed).  Headless (Mesa llvmpipe).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
from PIL import Image

from graspmatch.export.animation import T_CLOSE, T_PREGRASP, reach_and_grasp
from graspmatch.export.skinned import skinned_hand
from graspmatch.hand.model import HandModel, HandParams
from graspmatch.objects import load_object, rotation_world_object
from graspmatch.render import render_grasp_image

SIZE = (640, 480)


def _best(folder: Path):
    data = json.loads((folder / "grasps.json").read_text())
    g = data["grasps"][0]
    h = g.get("hand", {})
    hand = HandModel(HandParams(h.get("length_m", 0.185), h.get("breadth_m", 0.085), h.get("side", "right")))
    obj = load_object(folder / data["object"]["path"], units="m", up=data["object"].get("up") or "+z")
    return data, g, hand, obj


def main(out: Path, folders: list[Path]) -> None:
    out.mkdir(parents=True, exist_ok=True)
    for k, folder in enumerate(folders):
        data, g, hand, obj = _best(folder)
        name = data["object"]["name"]
        q = hand.angles_from_dict(g["joint_angles"])
        T = np.asarray(g["T_object_hand"])
        up = rotation_world_object(obj.up)
        P = np.array([c["position"] for c in g["contacts"] if c["achieved"]]).reshape(-1, 3)
        skin = skinned_hand(hand)
        cap = f"{name}  #1 {g['pose']}  Q={g['quality']['Q']:.3g}"
        img, view = render_grasp_image(obj.mesh, {"hand": skin.posed_mesh(hand, q, T)}, P, cap, up, SIZE)
        Image.fromarray(img).save(out / f"skinned_{name}.png")
        print(f"wrote {out / f'skinned_{name}.png'}")
        if k == 0:
            anim = reach_and_grasp(hand, q, T, obj)
            n = len(anim.times) - 1
            picks = [
                ("start", 0),
                ("mid-approach", round(0.5 * T_PREGRASP * n)),
                ("pre-shape", round(0.5 * (T_PREGRASP + T_CLOSE) * n)),
                ("closed", n),
            ]
            tiles = []
            # one camera for the strip, chosen with the hand at its start (the widest scene)
            start = skin.posed_mesh(hand, anim.q[0], anim.T_object_hand[0])
            _, view = render_grasp_image(obj.mesh, {"hand": start}, None, "", up, SIZE)
            for label, f in picks:
                mesh = skin.posed_mesh(hand, anim.q[f], anim.T_object_hand[f])
                tile, _ = render_grasp_image(
                    obj.mesh, {"hand": mesh}, None, f"{label}  t={anim.times[f]:.2f} s", up, SIZE, view=view
                )
                tiles.append(tile)
            Image.fromarray(np.concatenate(tiles, axis=1)).save(out / f"reach_and_grasp_{name}.png")
            pen = 1000 * anim.max_penetration_m
            print(f"wrote {out / f'reach_and_grasp_{name}.png'} (max penetration {pen:.2f} mm)")


if __name__ == "__main__":
    if len(sys.argv) < 3:
        sys.exit(__doc__)
    main(Path(sys.argv[1]), [Path(a) for a in sys.argv[2:]])
