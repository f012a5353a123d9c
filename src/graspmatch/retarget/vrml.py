"""A small reader for the VRML 2.0 ``IndexedFaceSet`` meshes GraspIt! ships (``iv/*.wrl``).

GraspIt!'s link files are VRML 2.0 (``#VRML V2.0 utf8``) with one ``Shape`` whose geometry is an
``IndexedFaceSet``: ``coord Coordinate { point [x y z, ...] }`` and ``coordIndex [i, j, k, -1,
...]``.  No maintained Python package reads VRML 2.0 geometry (trimesh, meshio and Open3D do
not), so this module parses exactly that subset:

* every ``IndexedFaceSet`` in the file is read (their meshes are concatenated);
* ``point`` lists are numbers separated by spaces or commas; ``coordIndex`` lists are polygon
  index loops ended by ``-1`` (a missing final ``-1`` closes the last polygon); polygons with more
  than three corners are fanned into triangles;
* comments (``#`` to the end of a line) are ignored; ``Transform`` nodes around the shape must
  be the identity (GraspIt!'s files write ``scale 1 1 1 translation 0 0 0``): any other value is
  an error rather than silently ignored;
* colours, normals, texture coordinates and materials are ignored.

Coordinates are returned as they are in the file (GraspIt!: millimetres).
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from graspmatch.errors import MeshError

_COMMENT = re.compile(r"#[^\n]*")
_IFS = re.compile(r"\bIndexedFaceSet\b")
_NUMBER = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")


def _bracket_after(text: str, start: int, keyword: str, where: str) -> tuple[str, int]:
    """The text inside the ``[...]`` that follows ``keyword`` at or after ``start``."""
    m = re.compile(rf"\b{keyword}\b").search(text, start)
    if m is None:
        raise MeshError(where, f"IndexedFaceSet has no '{keyword}' list")
    i = text.find("[", m.end())
    j = text.find("]", i + 1)
    if i < 0 or j < 0:
        raise MeshError(where, f"'{keyword}' is not followed by a closed [...] list")
    return text[i + 1 : j], j + 1


def _check_transforms(text: str, where: str) -> None:
    for key, ident in (("scale", (1.0, 1.0, 1.0)), ("translation", (0.0, 0.0, 0.0))):
        for m in re.finditer(rf"\b{key}\s+({_NUMBER.pattern})[\s,]+({_NUMBER.pattern})[\s,]+({_NUMBER.pattern})", text):
            vals = tuple(float(m.group(k)) for k in (1, 2, 3))
            if not np.allclose(vals, ident):
                raise MeshError(where, f"Transform {key} {vals} is not supported (only identity transforms)")
    if re.search(r"\brotation\s+[-+.\d]", text):
        for m in re.finditer(rf"\brotation\s+(?:{_NUMBER.pattern}[\s,]+){{3}}({_NUMBER.pattern})", text):
            if abs(float(m.group(1))) > 1e-12:
                raise MeshError(where, "Transform rotation is not supported (only identity transforms)")


def read_indexed_face_sets(path: str | Path) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Vertices (n, 3) in file units and triangles (m, 3) of every IndexedFaceSet in a VRML file.

    Raises:
        MeshError: the file is unreadable, not VRML 2.0, has no IndexedFaceSet, or its lists are
            malformed (non-numbers, indices out of range, no triangles).
    """
    p = Path(path)
    where = str(p)
    try:
        raw = p.read_text(encoding="utf-8", errors="replace")
    except OSError as e:
        raise MeshError(where, f"cannot read the VRML file ({e.strerror or e})") from None
    if not raw.lstrip().startswith("#VRML V2.0"):
        raise MeshError(where, "not a VRML 2.0 file (no '#VRML V2.0' header)")
    text = _COMMENT.sub("", raw)
    _check_transforms(text, where)
    verts: list[NDArray[np.float64]] = []
    tris: list[NDArray[np.int64]] = []
    base = 0
    pos = 0
    while (m := _IFS.search(text, pos)) is not None:
        pts_txt, _ = _bracket_after(text, m.end(), "point", where)
        idx_txt, end = _bracket_after(text, m.end(), "coordIndex", where)
        pos = end
        tokens = pts_txt.replace(",", " ").split()
        try:
            nums = np.array([float(t) for t in tokens], dtype=np.float64)
        except ValueError:
            raise MeshError(where, "a 'point' list holds something that is not a number") from None
        if nums.size == 0 or nums.size % 3:
            raise MeshError(where, f"a 'point' list has {nums.size} numbers, not a multiple of 3")
        V = nums.reshape(-1, 3)
        try:
            idx = [int(t) for t in idx_txt.replace(",", " ").split()]
        except ValueError:
            raise MeshError(where, "a 'coordIndex' list holds something that is not an integer") from None
        faces: list[tuple[int, int, int]] = []
        poly: list[int] = []
        for i in [*idx, -1]:
            if i >= 0:
                if i >= len(V):
                    raise MeshError(where, f"coordIndex {i} is out of range ({len(V)} points)")
                poly.append(i)
                continue
            faces.extend((poly[0], poly[k], poly[k + 1]) for k in range(1, len(poly) - 1))
            poly = []
        verts.append(V)
        tris.append(np.array(faces, dtype=np.int64).reshape(-1, 3) + base)
        base += len(V)
    if not verts:
        raise MeshError(where, "holds no IndexedFaceSet")
    F = np.concatenate(tris)
    if len(F) == 0:
        raise MeshError(where, "its IndexedFaceSet has no triangles")
    return np.concatenate(verts), F
