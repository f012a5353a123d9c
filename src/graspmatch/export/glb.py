"""A small writer and reader of binary glTF 2.0 (GLB) files: meshes, nodes, skins, animations.

Only what graspmatch's grasp files need: one buffer (the GLB's binary chunk), tightly packed
buffer views aligned to 4 bytes, accessors with the bounds the specification asks for
(``POSITION`` and animation inputs), PBR materials.  The layout follows the glTF 2.0
specification (Khronos, sections 3.6 "Binary data storage", 3.7 "Geometry", 3.8 "Skins",
3.11 "Animations", 4.4 "GLB file format").
"""

from __future__ import annotations

import json
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

FLOAT, UINT32, UINT16, UINT8 = 5126, 5125, 5123, 5121
ARRAY_BUFFER, ELEMENT_ARRAY_BUFFER = 34962, 34963
_TYPES = {1: "SCALAR", 2: "VEC2", 3: "VEC3", 4: "VEC4", 16: "MAT4"}
_DTYPES = {FLOAT: np.float32, UINT32: np.uint32, UINT16: np.uint16, UINT8: np.uint8}


class GLBWriter:
    """Collects glTF objects and binary data; :meth:`to_bytes` makes the GLB."""

    def __init__(self, generator: str = "graspmatch") -> None:
        self.gltf: dict[str, Any] = {
            "asset": {"version": "2.0", "generator": generator},
            "scene": 0,
            "scenes": [{"nodes": []}],
            "nodes": [],
            "meshes": [],
            "materials": [],
            "accessors": [],
            "bufferViews": [],
        }
        self._blob = bytearray()

    # ------------------------------------------------------------------ data
    def _view(self, data: bytes, target: int | None) -> int:
        pad = (-len(self._blob)) % 4
        self._blob.extend(b"\0" * pad)
        view: dict[str, Any] = {"buffer": 0, "byteOffset": len(self._blob), "byteLength": len(data)}
        if target is not None:
            view["target"] = target
        self._blob.extend(data)
        self.gltf["bufferViews"].append(view)
        return len(self.gltf["bufferViews"]) - 1

    def accessor(
        self,
        array: np.ndarray | Packed,
        component: int | None = None,
        *,
        target: int | None = None,
        bounds: bool = False,
        normalized: bool = False,
    ) -> int:
        """Store an array (n,) or (n, k), or one already :func:`pack`-ed, as an accessor; returns
        its index."""
        pk = array if isinstance(array, Packed) else pack(array, int(component or FLOAT), bounds=bounds)
        acc: dict[str, Any] = {
            "bufferView": self._view(pk.data, target),
            "componentType": pk.component,
            "count": pk.count,
            "type": _TYPES[pk.width],
        }
        if normalized:
            acc["normalized"] = True
        if pk.min is not None and pk.max is not None:
            acc["min"], acc["max"] = list(pk.min), list(pk.max)
        self.gltf["accessors"].append(acc)
        return len(self.gltf["accessors"]) - 1

    # ------------------------------------------------------------------ objects
    def material(self, name: str, rgba: tuple[float, float, float, float], roughness: float) -> int:
        self.gltf["materials"].append(
            {
                "name": name,
                "pbrMetallicRoughness": {
                    "baseColorFactor": [float(c) for c in rgba],
                    "metallicFactor": 0.0,
                    "roughnessFactor": float(roughness),
                },
                "doubleSided": True,
            }
        )
        return len(self.gltf["materials"]) - 1

    def mesh(
        self,
        name: str,
        vertices: np.ndarray | MeshData,
        faces: np.ndarray | None = None,
        material: int = 0,
        *,
        normals: np.ndarray | None = None,
        joints: np.ndarray | None = None,
        weights: np.ndarray | None = None,
    ) -> int:
        """A one-primitive triangle mesh; joints/weights make it skinnable (JOINTS_0/WEIGHTS_0).
        ``vertices`` may be a :class:`MeshData` packed once (:func:`mesh_data`) and written into
        many files."""
        md = vertices if isinstance(vertices, MeshData) else mesh_data(vertices, faces, normals, joints, weights)
        attrs = {k: self.accessor(v, target=ARRAY_BUFFER) for k, v in md.attributes}
        idx = self.accessor(md.indices, target=ELEMENT_ARRAY_BUFFER)
        self.gltf["meshes"].append(
            {"name": name, "primitives": [{"attributes": attrs, "indices": idx, "material": material, "mode": 4}]}
        )
        return len(self.gltf["meshes"]) - 1

    def node(self, name: str, *, parent: int | None = None, **fields: Any) -> int:
        """Add a node (``mesh``, ``skin``, ``translation``, ``rotation`` (x, y, z, w), ``extras``...)
        under ``parent`` or at the scene root."""
        node: dict[str, Any] = {"name": name}
        for k, v in fields.items():
            if v is None:
                continue
            node[k] = [float(x) for x in v] if k in ("translation", "rotation", "scale") else v
        self.gltf["nodes"].append(node)
        i = len(self.gltf["nodes"]) - 1
        if parent is None:
            self.gltf["scenes"][0]["nodes"].append(i)
        else:
            self.gltf["nodes"][parent].setdefault("children", []).append(i)
        return i

    def skin(self, name: str, joints: list[int], inverse_bind: np.ndarray, skeleton: int) -> int:
        # glTF matrices are column-major
        ibm = np.transpose(np.asarray(inverse_bind, dtype=np.float64), (0, 2, 1)).reshape(-1, 16)
        acc = self.accessor(ibm, FLOAT)
        self.gltf.setdefault("skins", []).append(
            {"name": name, "joints": joints, "inverseBindMatrices": acc, "skeleton": skeleton}
        )
        return len(self.gltf["skins"]) - 1

    def animation(self, name: str, times: np.ndarray, channels: list[tuple[int, str, np.ndarray]]) -> int:
        """An animation with one shared input (key times) and one LINEAR sampler per channel
        (node, path ``translation``/``rotation``, values (n, 3|4))."""
        t_acc = self.accessor(np.asarray(times, dtype=np.float64), FLOAT, bounds=True)
        samplers, chans = [], []
        for node, path, values in channels:
            samplers.append({"input": t_acc, "output": self.accessor(values, FLOAT), "interpolation": "LINEAR"})
            chans.append({"sampler": len(samplers) - 1, "target": {"node": node, "path": path}})
        self.gltf.setdefault("animations", []).append({"name": name, "samplers": samplers, "channels": chans})
        return len(self.gltf["animations"]) - 1

    def to_bytes(self) -> bytes:
        blob = bytes(self._blob) + b"\0" * ((-len(self._blob)) % 4)
        doc = {k: v for k, v in self.gltf.items() if v != []}
        doc["buffers"] = [{"byteLength": len(blob)}]
        js = json.dumps(doc, separators=(",", ":")).encode()
        js += b" " * ((-len(js)) % 4)
        total = 12 + 8 + len(js) + 8 + len(blob)
        return b"".join(
            [
                struct.pack("<4sII", b"glTF", 2, total),
                struct.pack("<I4s", len(js), b"JSON"),
                js,
                struct.pack("<I4s", len(blob), b"BIN\0"),
                blob,
            ]
        )

    def write(self, path: str | Path) -> Path:
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        tmp = p.with_name(p.name + ".tmp")
        tmp.write_bytes(self.to_bytes())
        tmp.replace(p)
        return p


@dataclass(frozen=True)
class Packed:
    """An array's accessor data: little-endian bytes, glTF component type, count, width and (for
    accessors that need them) the bounds."""

    data: bytes
    component: int
    count: int
    width: int
    min: tuple[float, ...] | None = None
    max: tuple[float, ...] | None = None


def pack(array: np.ndarray, component: int, *, bounds: bool = False) -> Packed:
    """An array (n,) or (n, k) as accessor data of ``component`` type."""
    a = np.ascontiguousarray(array, dtype=_DTYPES[component])
    n = a.shape[0]
    width = 1 if a.ndim == 1 else int(np.prod(a.shape[1:]))
    lo = hi = None
    if bounds:
        flat = a.reshape(n, width)
        cast = float if component == FLOAT else int
        lo = tuple(cast(x) for x in flat.min(axis=0))
        hi = tuple(cast(x) for x in flat.max(axis=0))
    return Packed(a.tobytes(), component, int(n), width, lo, hi)


@dataclass(frozen=True)
class MeshData:
    """A triangle mesh's packed attributes (``POSITION``, ``NORMAL``, ``JOINTS_0``, ``WEIGHTS_0``)
    and indices, to write into any number of files."""

    attributes: tuple[tuple[str, Packed], ...]
    indices: Packed


def mesh_data(
    vertices: np.ndarray,
    faces: np.ndarray | None,
    normals: np.ndarray | None = None,
    joints: np.ndarray | None = None,
    weights: np.ndarray | None = None,
) -> MeshData:
    """Pack a mesh once: positions with their bounds, unit normals, skin joints and weights
    (rows summing to 1 in float32), and 16- or 32-bit indices."""
    if faces is None:
        raise ValueError("mesh_data needs faces")
    attrs = [("POSITION", pack(vertices, FLOAT, bounds=True))]
    if normals is not None:
        nrm = np.asarray(normals, dtype=np.float64)
        nrm = nrm / np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-12)
        attrs.append(("NORMAL", pack(nrm, FLOAT)))
    if joints is not None and weights is not None:
        comp = UINT8 if int(np.max(joints)) < 256 else UINT16
        attrs.append(("JOINTS_0", pack(joints, comp)))
        attrs.append(("WEIGHTS_0", pack(normalised_weights(weights), FLOAT)))
    comp = UINT16 if len(vertices) < 65535 else UINT32
    return MeshData(tuple(attrs), pack(np.asarray(faces).reshape(-1), comp))


def normalised_weights(weights: np.ndarray) -> np.ndarray:
    """float32 weights whose rows sum to 1 in float32 (the largest weight takes the rounding)."""
    w = np.asarray(weights, dtype=np.float64)
    w = w / w.sum(axis=1, keepdims=True)
    w32 = w.astype(np.float32)
    k = np.argmax(w32, axis=1)
    rows = np.arange(len(w32))
    w32[rows, k] = 0.0
    w32[rows, k] = np.float32(1.0) - w32.sum(axis=1, dtype=np.float32)
    return w32


# ---------------------------------------------------------------------------------------------
# reading
# ---------------------------------------------------------------------------------------------


def read_glb(path: str | Path) -> tuple[dict[str, Any], bytes]:
    """The JSON document and the binary chunk of a GLB file (raises ValueError if malformed)."""
    data = Path(path).read_bytes()
    if len(data) < 20 or data[:4] != b"glTF":
        raise ValueError("not a GLB file (no glTF header)")
    (jlen,) = struct.unpack("<I", data[12:16])
    doc = json.loads(data[20 : 20 + jlen])
    rest = data[20 + jlen :]
    blob = b""
    if len(rest) >= 8:
        (blen,) = struct.unpack("<I", rest[:4])
        blob = rest[8 : 8 + blen]
    return doc, blob


def accessor_array(doc: dict[str, Any], blob: bytes, index: int) -> np.ndarray:
    """An accessor's data as a numpy array (n,) or (n, k) (tightly packed views only)."""
    acc = doc["accessors"][index]
    view = doc["bufferViews"][acc["bufferView"]]
    width = {v: k for k, v in _TYPES.items()}[acc["type"]]
    dt = _DTYPES[acc["componentType"]]
    start = view.get("byteOffset", 0) + acc.get("byteOffset", 0)
    a = np.frombuffer(blob, dtype=dt, count=acc["count"] * width, offset=start)
    return a.reshape(acc["count"], width) if width > 1 else a.copy()


def node_world_matrices(doc: dict[str, Any]) -> np.ndarray:
    """(n_nodes, 4, 4) world transform of every node of the default scene (static pose)."""
    from scipy.spatial.transform import Rotation

    nodes = doc.get("nodes", [])
    local = np.tile(np.eye(4), (len(nodes), 1, 1))
    for i, n in enumerate(nodes):
        if "matrix" in n:
            local[i] = np.asarray(n["matrix"], dtype=float).reshape(4, 4).T
            continue
        M = np.eye(4)
        if "rotation" in n:
            M[:3, :3] = Rotation.from_quat(n["rotation"]).as_matrix()
        if "scale" in n:
            M[:3, :3] = M[:3, :3] * np.asarray(n["scale"], dtype=float)
        if "translation" in n:
            M[:3, 3] = n["translation"]
        local[i] = M
    world = local.copy()

    def walk(i: int, parent: np.ndarray) -> None:
        world[i] = parent @ local[i]
        for c in nodes[i].get("children", []):
            walk(c, world[i])

    for r in doc["scenes"][doc.get("scene", 0)]["nodes"]:
        walk(r, np.eye(4))
    return world
