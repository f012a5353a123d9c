"""One grasp as a binary glTF (GLB) file: the object and the posed hand.

Conventions of the file
-----------------------
* Coordinates are the **object frame, in metres**, exactly as the grasp's ``T_object_hand``
  uses them.  glTF declares +y up; we do not rotate the object to meet that, so a viewer may
  need to turn the scene so the object's own up axis (stored in the scene extras as ``up`` when
  given) points up.
* Nodes (all children of the scene root, identity transforms, geometry already in place):

  - ``object``: the object mesh, a neutral grey-blue PBR material;
  - ``hand_<segment>``: one closed mesh per hand segment (``hand_palm``,
    ``hand_index_proximal``, ...), skin-coloured PBR material;
  - ``contact_<name>``: optional small red spheres at the contact points (these names do *not*
    start with ``hand``, so ``hand*`` nodes are exactly the hand's geometry).

* Scene extras: ``{"units": "m", "frame": "object", ...}`` plus anything passed as ``extras``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import cast

import numpy as np
import trimesh
from trimesh.visual.material import PBRMaterial

from graspmatch.errors import InputFileError
from graspmatch.hand.geometry import posed_meshes
from graspmatch.hand.model import FloatArray, HandModel

#: Base colours (linear RGBA 0-1) of the materials.
SKIN_RGBA = (0.87, 0.66, 0.53, 1.0)
OBJECT_RGBA = (0.60, 0.65, 0.72, 1.0)
CONTACT_RGBA = (0.90, 0.05, 0.05, 1.0)

#: Radius of a contact marker sphere [m] (4 mm: visible at hand scale, smaller than a finger pad).
CONTACT_MARKER_RADIUS_M = 0.004


def _material(name: str, rgba: tuple[float, float, float, float], roughness: float) -> PBRMaterial:
    return PBRMaterial(
        name=name,
        baseColorFactor=[round(255 * c) for c in rgba],
        metallicFactor=0.0,
        roughnessFactor=roughness,
        doubleSided=True,
    )


def _with_material(mesh: trimesh.Trimesh, material: PBRMaterial) -> trimesh.Trimesh:
    out = trimesh.Trimesh(
        vertices=np.asarray(mesh.vertices, dtype=np.float64),
        faces=np.asarray(mesh.faces, dtype=np.int64),
        process=False,
    )
    out.visual = trimesh.visual.TextureVisuals(material=material)
    return out


def write_grasp_glb(
    path: str | Path,
    object_mesh: trimesh.Trimesh,
    hand: HandModel,
    q: FloatArray,
    T_object_hand: FloatArray,
    contact_points_object: FloatArray | None = None,
    *,
    contact_names: Sequence[str] | None = None,
    extras: Mapping[str, object] | None = None,
) -> Path:
    """Write one grasp as a GLB file.

    Args:
        path: output file (``.glb``); parent folders are created.
        object_mesh: the object, in its own frame [m].
        hand: the hand model.
        q: (21,) joint angles [rad].
        T_object_hand: (4, 4) pose of the hand frame in the object frame [m].
        contact_points_object: optional (m, 3) contact positions in the object frame [m], drawn as
            4 mm red spheres named ``contact_<name>``.
        contact_names: optional m names for the contact nodes (default ``00``, ``01``, ...).
        extras: JSON-serialisable values stored in the scene extras (e.g. ``{"up": "+z"}``).

    Returns:
        The path written.
    """
    path = Path(path)
    T = np.asarray(T_object_hand, dtype=np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise ValueError(f"T_object_hand must be a finite (4, 4) matrix, got shape {T.shape}")
    scene = trimesh.Scene()
    scene.add_geometry(
        _with_material(object_mesh, _material("object", OBJECT_RGBA, 0.6)),
        node_name="object",
        geom_name="object",
    )
    skin = _material("skin", SKIN_RGBA, 0.75)
    for name, mesh in posed_meshes(hand, q, T).items():
        scene.add_geometry(_with_material(mesh, skin), node_name=name, geom_name=name)
    if contact_points_object is not None:
        pts = np.asarray(contact_points_object, dtype=np.float64).reshape(-1, 3)
        names = (
            [f"{i:02d}" for i in range(len(pts))] if contact_names is None else list(contact_names)
        )
        if len(names) != len(pts):
            raise ValueError(f"{len(names)} contact names for {len(pts)} contact points")
        red = _material("contact", CONTACT_RGBA, 0.5)
        ball = trimesh.creation.icosphere(subdivisions=2, radius=CONTACT_MARKER_RADIUS_M)
        for name, p in zip(names, pts, strict=True):
            m = ball.copy()
            m.apply_translation(p)
            node = f"contact_{name}"
            scene.add_geometry(_with_material(m, red), node_name=node, geom_name=node)
    scene.metadata.update({"units": "m", "frame": "object", **dict(extras or {})})
    path.parent.mkdir(parents=True, exist_ok=True)
    scene.export(str(path), file_type="glb")
    return path


def read_glb_nodes(path: str | Path) -> dict[str, trimesh.Trimesh]:
    """Read a GLB file back: node name -> mesh with the node's transform applied [file units].

    Vertices are not merged or reordered, so vertex counts match what was written.
    """
    path = Path(path)
    if not path.is_file():
        raise InputFileError(path, "no such GLB file")
    try:
        scene = cast(trimesh.Scene, trimesh.load(str(path), file_type="glb", force="scene", process=False))
    except Exception as e:  # trimesh raises many types for a corrupt file
        raise InputFileError(path, f"not a readable GLB file ({e})") from e
    out: dict[str, trimesh.Trimesh] = {}
    for node in scene.graph.nodes_geometry:
        T, geom = scene.graph[node]
        mesh = scene.geometry[geom].copy()
        mesh.apply_transform(T)
        out[str(node)] = mesh
    return out
