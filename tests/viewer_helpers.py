"""Helpers of the viewer tests: a reach-and-grasp clip added to a real skinned-hand GLB, and
``simulation`` sections added to a result folder (what ``synthesize --animation`` and
``--simulate`` write, without paying for them in every test run)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np

#: The clip the tests add: the wrist moves in from OFFSET and turns TURN_DEG about z, in CLIP_S.
CLIP_S = 1.2
OFFSET = np.array([0.0, -0.15, 0.02])
TURN_DEG = 60.0


def glb_parts(glb: bytes) -> tuple[dict, bytearray]:
    import struct

    n_json = struct.unpack_from("<I", glb, 12)[0]
    doc = json.loads(glb[20 : 20 + n_json])
    rest = glb[20 + n_json :]
    n_bin = struct.unpack_from("<I", rest, 0)[0]
    return doc, bytearray(rest[8 : 8 + n_bin])


def with_clip(glb: bytes, name: str = "reach_and_grasp") -> bytes:
    """``glb`` (a skinned-hand GLB) with a clip added: the wrist node moves from its static place +
    OFFSET, turned by TURN_DEG about z, to its static pose in CLIP_S (two linear keyframes)."""
    import struct

    from scipy.spatial.transform import Rotation

    doc, binary = glb_parts(glb)
    while len(binary) % 4:
        binary.append(0)
    wi = next(i for i, n in enumerate(doc["nodes"]) if n.get("name") == "wrist")
    w = doc["nodes"][wi]
    t_static = np.asarray(w.get("translation", [0, 0, 0]), float)
    q_static = Rotation.from_quat(w.get("rotation", [0, 0, 0, 1]))
    q_start = Rotation.from_euler("z", TURN_DEG, degrees=True) * q_static
    arrays = [
        (np.array([0.0, CLIP_S], np.float32), "SCALAR", {"min": [0.0], "max": [CLIP_S]}),
        (np.array([t_static + OFFSET, t_static], np.float32), "VEC3", {}),
        (np.array([q_start.as_quat(), q_static.as_quat()], np.float32), "VEC4", {}),
    ]
    views = doc.setdefault("bufferViews", [])
    accessors = doc.setdefault("accessors", [])
    first = len(accessors)
    for data, kind, extra in arrays:
        raw = data.tobytes()
        views.append({"buffer": 0, "byteOffset": len(binary), "byteLength": len(raw)})
        accessors.append({"bufferView": len(views) - 1, "componentType": 5126, "count": 2, "type": kind, **extra})
        binary += raw
    doc["buffers"][0]["byteLength"] = len(binary)
    doc["animations"] = [
        {
            "name": name,
            "samplers": [
                {"input": first, "output": first + 1, "interpolation": "LINEAR"},
                {"input": first, "output": first + 2, "interpolation": "LINEAR"},
            ],
            "channels": [
                {"sampler": 0, "target": {"node": wi, "path": "translation"}},
                {"sampler": 1, "target": {"node": wi, "path": "rotation"}},
            ],
        }
    ]
    js = json.dumps(doc).encode()
    js += b" " * (-len(js) % 4)
    body = struct.pack("<II", len(js), 0x4E4F534A) + js + struct.pack("<II", len(binary), 0x004E4942) + bytes(binary)
    return b"glTF" + struct.pack("<II", 2, 12 + len(body)) + body


def simulated(src: Path, dst: Path) -> Path:
    """A copy of the result folder ``src`` with a ``simulation`` section per grasp: #1 held 6/6,
    #2 not held 2/6, the others a diverged simulation."""
    shutil.copytree(src, dst)
    data = json.loads((dst / "grasps.json").read_text())
    dirs = ("+x", "-x", "+y", "-y", "+z", "-z")
    for g in data["grasps"]:
        held = {1: set(dirs), 2: {"+z", "+y"}}.get(g["rank"])
        if held is None:
            g["simulation"] = {
                "error": "the simulation diverged (-z: non-finite state)",
                "held": False,
                "held_directions": 0,
            }
            continue
        g["simulation"] = {
            "held": "-z" in held,
            "held_directions": len(held),
            "directions": {
                k: {
                    "displacement_m": 0.001 if k in held else 0.2,
                    "rotation_deg": 1.0 if k in held else 45.0,
                    "held": k in held,
                }
                for k in dirs
            },
            "mu": 0.5,
            "mass_kg": 0.3,
            "duration_s": 1.0,
        }
    (dst / "grasps.json").write_text(json.dumps(data))
    return dst
