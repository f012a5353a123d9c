"""Query and database objects: mesh loading, units, up axis, repair and signed distance.

A :class:`GraspObject` is a triangle mesh in **metres** in the *object frame*, which is the file's
own frame scaled to metres (never recentred, so a region or a pose written against the file keeps
its meaning).  Its up axis says which object direction points against gravity;
``R_world_object`` rotates object coordinates into the world frame, where up is +z and gravity
is -z.

Loading (:func:`load_object`) accepts OBJ, STL, PLY, OFF and glTF/GLB (through trimesh; a scene
is concatenated into one mesh with its node transforms applied) and runs these steps:

1. read the file; unreadable or empty files, files without triangles and NaN/inf vertices are
   :class:`~graspmatch.errors.MeshError` naming the file;
2. units: ``"m"``, ``"cm"``, ``"mm"``, or ``"auto"``, which picks the unit whose reading of the
   largest bounding-box extent lies in hand scale (1 cm to 60 cm) and is nearest (in ratio) to a
   typical hand-held object of 10 cm; 1 to 60 file units therefore read as centimetres below
   31.6 units and millimetres above.  Auto always emits a :class:`UnitsWarning` saying what was
   assumed (never a silent guess);
3. safe repairs, each reported in ``GraspObject.repairs``: merge duplicate vertices, drop
   degenerate and duplicate faces and unreferenced vertices, make the winding consistent and the
   normals point outward (:mod:`trimesh.repair`; an open mesh is turned outward when its signed
   volume is negative).  Duplicate faces are removed orientation-aware: a face and its reverse
   cancel (the zero-volume "fin" left when merging the two ends of a zero-length edge, found in
   16 of the YCB scans), so closed scans stay closed.  Holes are never filled;
4. checks: largest extent within hand scale (else a ``MeshError`` suggesting ``--units``), or a
   *long object* (ours; explicit units only, since ``"auto"`` reads every file in hand scale):
   up to :data:`LONG_OBJECT_MAX_M` (2.5 m) long, at most 60 cm across (its second principal
   extent, :func:`principal_extents`) and with no more surface than a 60 cm cube, taken with a
   :class:`LongObjectWarning` (a broom or a bat is grasped at a part of it); and,
   with ``require_closed=True``, a closed (watertight) surface (else a ``MeshError`` giving the
   number of boundary and non-manifold edges);
5. a mesh of more than :data:`SIMPLIFY_ABOVE_FACES` faces (a high-resolution scan) is
   simplified within :data:`SIMPLIFY_TOLERANCE_M` of its surface (:func:`simplify_mesh`;
   manifold3d's edge collapses, which keep the mesh closed and every point of the result within
   the tolerance of the original; an open mesh has its holes capped for it, the caps kept apart
   by their face id and dropped after it, so it stays open with the same rims; a vertex where
   two holes meet is split first), reported in ``repairs`` and by a :class:`SimplifiedWarning`
   (ours).  The result is checked: every vertex and face centroid of the mesh within
   :data:`SIMPLIFY_CHECK_M` of it and the genus unchanged; else half the tolerance is tried, and
   then the mesh is used as it is.
   Every per-object structure (the distance tree, the winding-number hierarchy, the distance
   grid, mass properties) costs time in proportion to the faces, and libigl's closest-point
   query slows down 3-9x per point from 16k to 262k faces (its tree no longer fits the caches);
   a 1M-face mug took 15.9 s for ``graspmatch synthesize`` against 4.4 s for the same shape at
   16k faces.  The rule depends on the mesh alone, so loading the same file again (``graspmatch
   quality``, ``batch``) gives the same object.  Meshes of at most that many faces (every scan of
   ``../shared/data``) are unchanged, and so are larger ones manifold3d cannot take (an edge of
   three faces) or whose result the check refuses.

Signed distance (:meth:`GraspObject.signed_distance`) is exact: the closest point comes from a
libigl AABB tree built once per object; the sign comes from the angle-weighted pseudonormal test
(Baerentzen & Aanaes 2005) on closed meshes, evaluated for all points at once in numpy, and from
libigl's fast generalised winding number on open meshes (robust to holes, about 15 ms more per
call on 16k faces).  On a closed mesh that crosses itself the pseudonormal test can be wrong
near the faces that lie inside it or face into it (:func:`crossing_faces`, found at repair): a
point whose closest face touches one takes the winding number's sign.  Measured on the 16k-face
YCB mustard bottle (one core), 3000 points per call: 4 ms on the surface, 6 ms within 2 mm, 13 ms
within 1 cm, 24 ms within 5 cm (the tree search dominates; the sign test adds about 1 ms).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any, Literal, cast

import numpy as np
import trimesh
from numpy.typing import NDArray

from graspmatch.errors import MeshError, OptionError
from graspmatch.transforms import UP_AXES as UP_AXES  # re-exported: --up choices
from graspmatch.transforms import parse_up, rotation_world_object

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: File extensions read by :func:`load_object`.
MESH_FORMATS = (".obj", ".stl", ".ply", ".off", ".glb", ".gltf")
#: Length units accepted by ``units=`` (metres per unit).
UNIT_SCALES: dict[str, float] = {"m": 1.0, "cm": 0.01, "mm": 0.001}
#: Up axes accepted by ``up=``.
#: Hand scale: the largest bounding-box extent of a graspable object, metres (1 cm to 60 cm).
HAND_SCALE_M = (0.01, 0.60)
#: A long object (ours): one longer than hand scale, up to this [m], is taken when it is at most
#: ``HAND_SCALE_M[1]`` across (its second-largest principal extent) and has no more surface than
#: :data:`LONG_OBJECT_MAX_AREA_M2`: a broom, a bat, a pole, a guitar (its neck), held at a part of it.
LONG_OBJECT_MAX_M = 2.5
#: ... the surface of the largest hand-scale object, a 60 cm cube [m^2]: a long object costs the
#: synthesis (sampled by area) no more than an object within hand scale can.
LONG_OBJECT_MAX_AREA_M2 = 6.0 * HAND_SCALE_M[1] ** 2
#: Size of a typical hand-held object, m; ``units="auto"`` picks the unit nearest to it in ratio.
TYPICAL_SIZE_M = 0.10
#: A closed mesh with more faces is simplified at load (module docstring, step 5; ours) ...
SIMPLIFY_ABOVE_FACES = 100_000
#: ... within this distance of its surface [m] (0.1 mm: a tenth of a YCB scan's accuracy, a
#: hundredth of the contact tolerance), asked of manifold3d ...
SIMPLIFY_TOLERANCE_M = 1.0e-4
#: ... and checked at every vertex and face centroid of the mesh, with this bound [m]: manifold3d
#: keeps to its tolerance only approximately (0.111-0.124 mm seen where 0.1 mm was asked).
SIMPLIFY_CHECK_M = 1.5e-4

Units = Literal["auto", "m", "cm", "mm"]


class UnitsWarning(UserWarning):
    """Emitted when ``units="auto"`` had to assume the units of a mesh file."""


class SimplifiedWarning(UserWarning):
    """Emitted when a high-resolution mesh was simplified at load (module docstring, step 5)."""


class LongObjectWarning(UserWarning):
    """Emitted when a long object (longer than hand scale, :data:`LONG_OBJECT_MAX_M`) is taken."""


# --------------------------------------------------------------------------------------------
# units and up axis
# --------------------------------------------------------------------------------------------


def _check_units(units: str) -> str:
    u = str(units).strip().lower()
    if u != "auto" and u not in UNIT_SCALES:
        raise OptionError(f"units {units!r} is not one of auto, m, cm, mm")
    return u


def principal_extents(vertices: Any) -> np.ndarray:
    """(3,) extents [m] of the vertices along their principal axes, largest first: an object's
    length, width and thickness whatever its orientation in the file."""
    V = np.asarray(vertices, dtype=np.float64)
    C = V - V.mean(axis=0)
    _, axes = np.linalg.eigh(C.T @ C)
    return np.sort(np.ptp(C @ axes, axis=0))[::-1]


def _long_object(mesh: trimesh.Trimesh) -> tuple[float, float] | None:
    """(length, width) [m] of a long object (:data:`LONG_OBJECT_MAX_M`), or None when ``mesh``
    is not one."""
    length, width, _ = principal_extents(mesh.vertices)
    if (
        float(mesh.extents.max()) <= LONG_OBJECT_MAX_M
        and width <= HAND_SCALE_M[1]
        and float(mesh.area) <= LONG_OBJECT_MAX_AREA_M2
    ):
        return float(length), float(width)
    return None


def guess_units(largest_extent: float) -> str | None:
    """The unit ("m", "cm" or "mm") that puts a largest extent [file units] in hand scale.

    Among the units whose reading lies in :data:`HAND_SCALE_M`, the one nearest in ratio to
    :data:`TYPICAL_SIZE_M`; ``None`` when no unit gives a hand-scale object.
    """
    best: tuple[float, str] | None = None
    for u, s in UNIT_SCALES.items():
        size = largest_extent * s
        if HAND_SCALE_M[0] <= size <= HAND_SCALE_M[1]:
            score = abs(math.log(size / TYPICAL_SIZE_M))
            if best is None or score < best[0]:
                best = (score, u)
    return None if best is None else best[1]


# --------------------------------------------------------------------------------------------
# reading
# --------------------------------------------------------------------------------------------


def _scene_to_mesh(scene: trimesh.Scene) -> trimesh.Trimesh | None:
    """Concatenate every triangle mesh of a scene, each moved by its node transform."""
    parts = []
    for node in scene.graph.nodes_geometry:
        T, geom_name = scene.graph[node]
        geom = scene.geometry.get(geom_name)
        if isinstance(geom, trimesh.Trimesh) and len(geom.faces):
            g = geom.copy()
            g.apply_transform(T)
            parts.append(g)
    if not parts:
        return None
    if len(parts) == 1:
        return parts[0]
    return cast(trimesh.Trimesh, trimesh.util.concatenate(parts))


def read_mesh_file(path: str | Path) -> trimesh.Trimesh:
    """Read a mesh file as one triangle mesh in file units and the file's frame, unprocessed.

    Raises :class:`MeshError` (naming the file) for a missing, empty, unreadable or triangle-free
    file and for NaN/inf vertices.
    """
    p = Path(path)
    if not p.exists():
        raise MeshError(p, "file not found")
    if p.is_dir():
        raise MeshError(p, "is a folder, not a mesh file")
    ext = p.suffix.lower()
    if ext not in MESH_FORMATS:
        raise MeshError(p, f"unsupported mesh format {ext or '(none)'!r}; use one of "
                        + ", ".join(MESH_FORMATS))
    if p.stat().st_size == 0:
        raise MeshError(p, "file is empty")
    from graspmatch import diskcache

    try:
        digest = diskcache.file_digest(p)
    except OSError as e:
        raise MeshError(p, f"cannot be read: {e.strerror or e}") from e
    # parsing is the slow part (ASCII PLY: ~0.3 s for 16k faces): the arrays are cached by the
    # file's bytes (graspmatch.diskcache)
    key = diskcache.key_of(digest, ext, trimesh.__version__, diskcache.source_key("graspmatch.objects"))
    raw = diskcache.cached("mesh-read", key, lambda: _read_arrays(p, ext), names=("vertices", "faces"))
    mesh = trimesh.Trimesh(vertices=raw["vertices"], faces=raw["faces"], process=False)
    _check_finite(mesh, p)
    return mesh


def _read_arrays(p: Path, ext: str) -> dict[str, np.ndarray]:
    """Vertices and faces of a mesh file (:func:`read_mesh_file`'s parse, uncached)."""
    try:
        loaded = trimesh.load(str(p), process=False)
    except Exception as e:  # trimesh raises many types for malformed files
        raise MeshError(p, f"cannot be read as {ext[1:].upper()}: {type(e).__name__}: {e}") from e
    if isinstance(loaded, trimesh.Scene):
        mesh = _scene_to_mesh(loaded)
    elif isinstance(loaded, trimesh.Trimesh):
        mesh = loaded
    else:
        mesh = None
    if mesh is None or len(mesh.faces) == 0:
        what = type(loaded).__name__
        raise MeshError(p, f"contains no triangles (read as an empty {what}); the file is "
                        f"corrupt or not a {ext[1:].upper()} triangle mesh")
    return {"vertices": np.asarray(mesh.vertices, dtype=np.float64), "faces": np.asarray(mesh.faces, dtype=np.int64)}


def _check_finite(mesh: trimesh.Trimesh, where: object) -> None:
    v = np.asarray(mesh.vertices)
    bad = ~np.isfinite(v).all(axis=1)
    if bad.any():
        first = int(np.flatnonzero(bad)[0])
        raise MeshError(where, f"{int(bad.sum())} vertices are NaN or infinite (first: vertex "
                        f"{first} = {v[first].tolist()})")


# --------------------------------------------------------------------------------------------
# repair
# --------------------------------------------------------------------------------------------


def repair_mesh(mesh: trimesh.Trimesh, simplify: bool = False) -> tuple[trimesh.Trimesh, tuple[str, ...]]:
    """Safe repairs of a copy of ``mesh``; returns it and a description of each change.

    Merges duplicate vertices, drops degenerate and duplicate faces and unreferenced vertices,
    makes the winding consistent and the normals outward.  Holes are left open.  With
    ``simplify`` (a mesh of more than :data:`SIMPLIFY_ABOVE_FACES` faces, module docstring step
    5), the result is also simplified (:func:`simplify_mesh`'s rule, an open mesh with its holes
    capped); the winding and the orientation are then checked on the simplified mesh (on a
    1M-face scan they took 4.6 s of a 14 s first load), unless the cleaned mesh is not yet
    consistently wound.  The result is cached by the mesh's arrays (:mod:`graspmatch.diskcache`).
    """
    m, done, _ = _repaired(mesh, simplify)
    return m, done


def _repaired(mesh: trimesh.Trimesh, simplify: bool = False) -> tuple[trimesh.Trimesh, tuple[str, ...], IntArray]:
    """:func:`repair_mesh`, and the repaired mesh's :func:`crossing_faces` when it is closed
    (else none), cached together."""
    from graspmatch import diskcache

    V = np.asarray(mesh.vertices, dtype=np.float64)
    F = np.asarray(mesh.faces, dtype=np.int64)
    tol = float(SIMPLIFY_TOLERANCE_M) if simplify else None
    key = diskcache.key_of(V, F, trimesh.__version__, tol, diskcache.source_key("graspmatch.objects"))

    def build() -> dict[str, np.ndarray]:
        m, done = _repair(V, F, tol)
        crossing = crossing_faces(m) if len(m.faces) and m.is_watertight else np.zeros(0, dtype=np.int64)
        return {
            "vertices": np.asarray(m.vertices),
            "faces": np.asarray(m.faces),
            "repairs": np.array(done, dtype=str),
            "crossing": crossing,
        }

    out = diskcache.cached("mesh-repair", key, build, names=("vertices", "faces", "repairs", "crossing"))
    m = trimesh.Trimesh(vertices=out["vertices"], faces=out["faces"], process=False)
    return m, tuple(str(x) for x in out["repairs"]), np.asarray(out["crossing"], dtype=np.int64)


#: How far beyond either side of a face's centroid :func:`crossing_faces` looks [m].
CROSSING_PROBE_M = 1e-5


def crossing_faces(m: trimesh.Trimesh) -> IntArray:
    """Indices of the faces of a closed mesh that lie inside it or face into it: the winding
    number just beyond their centroid's outer side above 1/2, or just beyond its inner side below
    1/2.  A closed mesh that does not cross itself has none.  Near such faces the pseudonormal
    test's sign can be wrong (the closest face lies inside the solid, or its back is empty space):
    on 5 of the 108 closed meshes of ``../shared/data`` it disagreed with the winding number at up
    to 62 of 40,000 points, up to 25 mm from the surface (GRAB game controller).  Most scans have
    a few (micron-sized folds: the YCB soup can 2 faces of 0.0003-0.004 mm^2)."""
    import igl

    fwn = igl.FastWindingNumberBVH()
    fwn.init(np.ascontiguousarray(m.vertices, dtype=np.float64), np.ascontiguousarray(m.faces, dtype=np.int64))
    C = np.asarray(m.triangles_center, dtype=np.float64)
    N = np.asarray(m.face_normals, dtype=np.float64)
    w_out = np.asarray(fwn.winding_number(np.ascontiguousarray(C + CROSSING_PROBE_M * N)))
    w_in = np.asarray(fwn.winding_number(np.ascontiguousarray(C - CROSSING_PROBE_M * N)))
    return np.flatnonzero((w_out > 0.5) | (w_in < 0.5)).astype(np.int64)


def simplify_mesh(
    mesh: trimesh.Trimesh, tolerance_m: float = SIMPLIFY_TOLERANCE_M
) -> tuple[trimesh.Trimesh, str | None]:
    """A closed mesh with fewer faces whose surface stays within ``tolerance_m`` of the original,
    and a description of the change; ``(mesh, None)`` when nothing was removed or the result would
    not be a closed mesh of positive volume (module docstring, step 5; :func:`repair_mesh` with
    ``simplify`` does this on loading).

    manifold3d's ``Manifold.simplify`` collapses edges while every point stays within the
    tolerance, in double precision where the installed version has ``Mesh64``.  Deterministic:
    the same arrays for the same input.
    """
    small = _simplified(np.asarray(mesh.vertices), np.asarray(mesh.faces), float(tolerance_m))
    if small is None or not (small.is_watertight and small.volume > 0.0):
        return mesh, None
    return small, _simplified_note(len(mesh.faces), len(small.faces), float(tolerance_m))


def _simplified(
    V: FloatArray, F: IntArray, tolerance_m: float, surface_faces: int | None = None, check_m: float | None = None
) -> trimesh.Trimesh | None:
    """manifold3d's simplification of (V, F) within ``tolerance_m``; None when (V, F) is not a
    closed, consistently wound manifold or nothing could be removed.  ``surface_faces``: only the
    first that many faces are the mesh, the others caps closing its holes (:func:`_hole_caps`),
    given their own face id so that no collapse merges a cap with the surface (the holes' rims
    are kept, simplified along themselves within the tolerance); the caps are dropped from the
    result.  ``check_m``: the bound of the check below (default: :data:`SIMPLIFY_CHECK_M` scaled
    to ``tolerance_m``)."""
    import manifold3d

    if check_m is None:
        check_m = tolerance_m * (SIMPLIFY_CHECK_M / SIMPLIFY_TOLERANCE_M)
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    n_surface = len(F) if surface_faces is None else int(surface_faces)
    face_id = (np.arange(len(F)) >= n_surface).astype(np.uint64)
    if hasattr(manifold3d, "Mesh64"):
        src = manifold3d.Mesh64(vert_properties=V, tri_verts=F.astype(np.uint64), face_id=face_id)
    else:  # older manifold3d: single precision, perhaps without face ids
        P32, F32 = V.astype(np.float32), F.astype(np.uint32)
        try:
            src = manifold3d.Mesh(vert_properties=P32, tri_verts=F32, face_id=face_id.astype(np.uint32))
        except TypeError:
            if surface_faces is not None:  # the caps could not be told apart afterwards
                return None
            src = manifold3d.Mesh(vert_properties=P32, tri_verts=F32)
    try:
        M = manifold3d.Manifold(src)
    except manifold3d.ManifoldError:  # open, inconsistently wound or pinched: "Not manifold"
        return None
    if M.status() != manifold3d.Error.NoError:
        return None
    S = M.simplify(tolerance_m)
    if S.genus() != M.genus():  # a thin part pinched off or a handle cut: another shape
        return None
    out = S.to_mesh64() if hasattr(S, "to_mesh64") else S.to_mesh()
    # copies: a view would keep the mesh object alive until exit (nanobind reports it leaked)
    V2 = np.array(out.vert_properties, dtype=np.float64)[:, :3].copy()
    F2 = np.array(out.tri_verts, dtype=np.int64)
    ids = np.array(getattr(out, "face_id", ()), dtype=np.int64)
    del src, M, S, out
    if len(ids) == len(F2):
        F2 = F2[ids == 0]
    elif surface_faces is not None:  # no face ids back: the caps cannot be told apart
        return None
    if not 0 < len(F2) < n_surface:
        return None
    small = trimesh.Trimesh(vertices=V2, faces=F2, process=False)
    small.remove_unreferenced_vertices()
    # manifold3d keeps the result's points within the tolerance of the input; the other way it
    # can drop a small part or move a spike's tip (a 100 mm^2 body of the GRAB game controller,
    # 3.8 mm on the alarm clock, 0.21-0.31 mm on 3 YCB scans at 16k faces): every vertex of the
    # mesh, and every face's centroid, must lie within SIMPLIFY_CHECK_M of the result
    import igl

    Vs = np.ascontiguousarray(small.vertices, dtype=np.float64)
    Fs = np.ascontiguousarray(small.faces, dtype=np.int64)
    tree = igl.AABB()
    tree.init(Vs, Fs)
    surface = F[:n_surface]
    # the surface's vertices and face centroids (the same arrays as V[np.unique(surface)] and
    # V[surface].mean(axis=1), 5x faster at 1M faces)
    used = np.flatnonzero(np.bincount(surface.ravel(), minlength=len(V)))
    centroids = (V[surface[:, 0]] + V[surface[:, 1]] + V[surface[:, 2]]) / 3.0
    probe = np.concatenate([V[used], centroids])
    d2, _, _ = tree.squared_distance(Vs, Fs, np.ascontiguousarray(probe))
    if float(np.sqrt(np.max(d2))) > check_m:
        return None
    return small


def _half_edges(F: IntArray) -> tuple[IntArray, IntArray]:
    """The half-edges (3f, 2) of faces (f, 3), edge k of every face (corner k to k + 1) then edge
    k + 1 (half-edge ``k * f + face``), directed as in their faces, and each one's undirected
    edge as one integer (3f,)."""
    F = np.asarray(F, dtype=np.int64)
    E = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    n = int(F.max()) + 1
    return E, np.minimum(E[:, 0], E[:, 1]) * n + np.maximum(E[:, 0], E[:, 1])


def _hole_caps(V: FloatArray, F: IntArray) -> tuple[FloatArray, IntArray] | None:
    """(V, F) with each hole closed by a fan of triangles from its rim to the rim's centroid
    (the rim's vertices and the fans appended); None when the mesh has no hole, an edge of more
    than two faces, or a rim that is not a simple loop (two holes meeting at a vertex)."""
    E, key = _half_edges(F)
    _, inv, cnt = np.unique(key, return_inverse=True, return_counts=True)
    if (cnt > 2).any():
        return None
    rim = E[cnt[inv.ravel()] == 1]  # directed as in their faces
    if len(rim) == 0 or len(np.unique(rim[:, 0])) != len(rim):
        return None
    nxt = dict(zip(rim[:, 0].tolist(), rim[:, 1].tolist(), strict=True))
    seen: set[int] = set()
    Vc, Fc = [np.asarray(V, dtype=np.float64)], [np.asarray(F, dtype=np.int64)]
    top = len(V)
    for a0 in rim[:, 0].tolist():
        if a0 in seen:
            continue
        loop = [a0]
        seen.add(a0)
        a = nxt[a0]
        while a != a0:
            if a in seen or a not in nxt:
                return None
            loop.append(a)
            seen.add(a)
            a = nxt[a]
        L = np.asarray(loop, dtype=np.int64)
        Vc.append(np.asarray(V)[L].mean(axis=0, keepdims=True))
        # a rim edge a -> b of a face gets the cap face (b, a, centroid): the same winding
        Fc.append(np.column_stack([np.roll(L, -1), L, np.full(len(L), top)]))
        top += 1
    return np.concatenate(Vc), np.concatenate(Fc)


def _simplified_either(m: trimesh.Trimesh, tolerance_m: float, check_m: float | None = None) -> trimesh.Trimesh | None:
    """:func:`_simplified` of a closed mesh, or of an open one with its holes capped (then the
    result is open with the same holes); again with its pinched vertices split
    (:func:`_unpinched`) when that is refused."""
    V, F = np.asarray(m.vertices), np.asarray(m.faces, dtype=np.int64)
    small = _simplified_closed_or_capped(V, F, bool(m.is_watertight), tolerance_m, check_m)
    if small is None and (split := _unpinched(V, F)) is not None:
        small = _simplified_closed_or_capped(*split, None, tolerance_m, check_m)
    return small


def _simplified_closed_or_capped(
    V: FloatArray, F: IntArray, closed: bool | None, tolerance_m: float, check_m: float | None
) -> trimesh.Trimesh | None:
    """:func:`_simplified` of (V, F) as it is when ``closed``, else with its holes capped
    (``closed`` None: capped when it has holes)."""
    capped = None if closed else _hole_caps(V, F)
    if capped is None:
        return _simplified(V, F, tolerance_m, check_m=check_m) if closed is not False else None
    return _simplified(capped[0], capped[1], tolerance_m, surface_faces=len(F), check_m=check_m)


def _unpinched(V: FloatArray, F: IntArray) -> tuple[FloatArray, IntArray] | None:
    """(V, F) with every pinched vertex (one whose faces form two or more fans: two holes, or two
    parts, meeting at a point) split into one copy per fan, so that manifold3d can take the mesh;
    None when it has an edge of three faces or no pinched vertex."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    F = np.asarray(F, dtype=np.int64)
    nf = len(F)
    E, key = _half_edges(F)  # half-edge k * nf + face runs from corner k of its face to corner k + 1
    a = E[:, 0]  # the vertex at corner k * nf + face
    face = np.tile(np.arange(nf), 3)
    ka = np.repeat(np.arange(3), nf)
    kb = (ka + 1) % 3
    order = np.argsort(key, kind="stable")
    _, start, cnt = np.unique(key[order], return_index=True, return_counts=True)
    if (cnt > 2).any():
        return None
    pair = start[cnt == 2]
    e1, e2 = order[pair], order[pair + 1]  # the two half-edges of each interior edge
    # the two faces' corners at each end of a shared edge are one fan's: join them (e2 runs the
    # other way when the winding is consistent, the same way when not)
    same = a[e2] == a[e1]
    at_a = np.where(same, ka[e2], kb[e2])
    at_b = np.where(same, kb[e2], ka[e2])
    rows = np.concatenate([ka[e1] * nf + face[e1], kb[e1] * nf + face[e1]])
    cols = np.concatenate([at_a * nf + face[e2], at_b * nf + face[e2]])
    g = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(3 * nf, 3 * nf))
    n_fans, fan = connected_components(g, directed=False)
    if n_fans == len(np.unique(a)):
        return None
    # one vertex per fan, at its vertex's position, numbered in the order of the fans
    pos = np.zeros(n_fans, dtype=np.int64)
    pos[fan] = a
    return np.asarray(V, dtype=np.float64)[pos], fan.reshape(3, nf).T.copy()


def _simplified_note(n_before: int, n_after: int, tolerance_m: float) -> str:
    return (f"simplified {n_before:,} faces to {n_after:,} within {tolerance_m * 1e3:.2g} mm "
            "of the surface (a high-resolution scan)")


def _repair(V: FloatArray, F: IntArray, simplify_m: float | None = None) -> tuple[trimesh.Trimesh, tuple[str, ...]]:
    """:func:`repair_mesh`, uncached (``simplify_m``: the simplification's tolerance, or None)."""
    m = trimesh.Trimesh(vertices=V, faces=F, process=False)
    done = _clean(m)
    if len(m.faces) == 0:
        return m, tuple(done)
    oriented = False
    check_m = None if simplify_m is None else simplify_m * (SIMPLIFY_CHECK_M / SIMPLIFY_TOLERANCE_M)
    # half the tolerance, with the same check, where the first is refused: on the shared meshes
    # (the limit lowered) 4 more of the 18 refused then pass (a spike's tip moved less far)
    for tol in () if simplify_m is None else (simplify_m, simplify_m / 2):
        small = _simplified_either(m, tol, check_m)
        if small is None and not oriented:  # not yet consistently wound, perhaps: again after the repair
            fixed = _orient(m)
            done += fixed
            oriented = True
            if fixed:
                small = _simplified_either(m, tol, check_m)
        if small is not None:
            small_done = _orient(small)
            closed = bool(m.is_watertight)
            same = bool(small.is_watertight) == closed and (small.volume > 0.0 or not closed)
            # the same area to 1 % (a cap that took surface with it would show)
            if same and abs(small.area - m.area) <= 0.01 * m.area:
                return small, (*done, _simplified_note(len(m.faces), len(small.faces), tol), *small_done)
    if not oriented:
        done += _orient(m)
    return m, tuple(done)


def _clean(m: trimesh.Trimesh) -> list[str]:
    """Merge duplicate vertices, drop degenerate and duplicate faces and unreferenced vertices
    (in place); what was done."""
    done: list[str] = []
    n = len(m.vertices)
    m.merge_vertices(merge_tex=True, merge_norm=True)
    if len(m.vertices) < n:
        done.append(f"merged {n - len(m.vertices)} duplicate vertices")

    keep = m.nondegenerate_faces()
    if not keep.all():
        done.append(f"dropped {int((~keep).sum())} degenerate faces")
        m.update_faces(keep)
    keep = _unique_oriented_faces(np.asarray(m.faces))
    if not keep.all():
        done.append(f"dropped {int((~keep).sum())} duplicate faces")
        m.update_faces(keep)
    n = len(m.vertices)
    m.remove_unreferenced_vertices()
    if len(m.vertices) < n:
        done.append(f"removed {n - len(m.vertices)} unreferenced vertices")
    return done


def _orient(m: trimesh.Trimesh) -> list[str]:
    """Make the winding consistent and the normals outward (in place); what was done."""
    done: list[str] = []
    before = m.faces.copy()
    trimesh.repair.fix_winding(m)
    changed = int((m.faces != before).any(axis=1).sum())
    if changed:
        done.append(f"made the winding consistent ({changed} faces flipped)")

    before = m.faces.copy()
    trimesh.repair.fix_inversion(m, multibody=True)
    changed = int((m.faces != before).any(axis=1).sum())
    if changed:
        done.append(f"turned {changed} inside-out faces so normals point outward")
    elif not m.is_watertight and m.is_winding_consistent and m.volume < 0.0:
        m.invert()
        done.append("inverted all faces so normals point outward (open mesh, judged from its "
                    "negative signed volume)")
    return done


def _unique_oriented_faces(F: IntArray) -> NDArray[np.bool_]:
    """Mask (F,) of faces to keep after removing duplicates, orientation-aware.

    Faces on the same three vertices are a duplicate group; a face and its reverse cancel (a
    zero-volume "fin", as left by merging the two ends of a zero-length edge), so a group keeps
    one face of its majority orientation, or none when both orientations are equally many.
    """
    if len(F) == 0:
        return np.ones(0, dtype=bool)
    s = np.sort(F, axis=1)
    rot = np.argmin(F, axis=1)
    rows = np.arange(len(F))
    # even permutation of the sorted order <=> after rotating the smallest index first, the
    # remaining two are increasing
    positive = F[rows, (rot + 1) % 3] < F[rows, (rot + 2) % 3]
    if int(s[:, 2].max()) < 1 << 21:  # each sorted triple as one integer: the same order, 5x faster
        key = (s[:, 0] << 42) | (s[:, 1] << 21) | s[:, 2]
        _, inv, cnt = np.unique(key, return_inverse=True, return_counts=True)
    else:
        _, inv, cnt = np.unique(s, axis=0, return_inverse=True, return_counts=True)
    inv = inv.ravel()
    if (cnt == 1).all():
        return np.ones(len(F), dtype=bool)
    net = np.bincount(inv, weights=np.where(positive, 1.0, -1.0), minlength=len(cnt)).round().astype(np.int64)
    # candidate: faces whose orientation agrees with their group's majority; keep the first
    agree = np.where(net[inv] > 0, positive, ~positive) & (net[inv] != 0)
    keep = np.zeros(len(F), dtype=bool)
    cand = np.flatnonzero(agree)
    _, first = np.unique(inv[cand], return_index=True)
    keep[cand[first]] = True
    return keep


def _open_edge_counts(mesh: trimesh.Trimesh) -> tuple[int, int]:
    """(boundary edges used by one face, non-manifold edges used by more than two)."""
    _, counts = np.unique(mesh.edges_sorted, axis=0, return_counts=True)
    return int((counts == 1).sum()), int((counts > 2).sum())


# --------------------------------------------------------------------------------------------
# the object
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SignedDistance:
    """Signed distance of query points to an object's surface (object frame, metres).

    ``distance`` (n,) [m] positive outside, negative inside; ``closest`` (n, 3) [m] closest
    surface points; ``normal`` (n, 3) outward unit normal of the closest face; ``face`` (n,)
    index of the closest face.
    """

    distance: FloatArray
    closest: FloatArray
    normal: FloatArray
    face: IntArray


#: Below this distance from the surface [m] a point's outward direction is its closest face's
#: normal (:func:`outward_directions`); above it, the distance field's gradient.
GRADIENT_MIN_M = 1e-7


def outward_directions(
    P: FloatArray, distance: FloatArray, closest: FloatArray, normal: FloatArray, min_distance_m: float = GRADIENT_MIN_M
) -> FloatArray:
    """The signed distance's gradient at points (n, 3) [m]: the unit direction from the closest
    surface point toward the point when outside, away from it when inside (outward both ways).

    In a face's interior it is that face's normal.  Where the closest point lies on an edge or a
    vertex (often, on a fine scan: the regions of space nearest an edge or a corner), which face
    ``normal`` names is a tie, and the normals of the faces meeting there can differ by tens of
    degrees: a vertex moved by 1e-7 m (another CPU's last bits) changes it, and with it a
    contact's friction pyramid and the grasp's Q (measured: 47 deg, Q 109 against 173 on the
    YCB mug).  The gradient is continuous there.  Points within ``min_distance_m`` of the
    surface keep ``normal``.

    Args:
        P: (n, 3) query points; distance (n,), closest (n, 3), normal (n, 3): their signed
            distance query (:meth:`GraspObject.distance_arrays`).
    """
    P = np.asarray(P, dtype=np.float64).reshape(-1, 3)
    d = np.asarray(distance, dtype=np.float64).reshape(-1)
    out = np.array(normal, dtype=np.float64).reshape(-1, 3)
    off = np.abs(d) > min_distance_m
    if off.any():
        g = (P[off] - np.asarray(closest, dtype=np.float64).reshape(-1, 3)[off]) / d[off, None]
        out[off] = g / np.linalg.norm(g, axis=1, keepdims=True)
    return out


class _DistanceField:
    """AABB tree and pseudonormals of one mesh, built once (see :class:`GraspObject`)."""

    def __init__(self, mesh: trimesh.Trimesh, closed: bool, crossing: IntArray | None = None) -> None:
        import igl

        self.V = np.ascontiguousarray(mesh.vertices, dtype=np.float64)
        self.F = np.ascontiguousarray(mesh.faces, dtype=np.int64)
        self.closed = closed
        self._fwn: Any = None  # igl.FastWindingNumberBVH, built on first use (winding_number)
        #: faces that share a vertex with a crossing face (GraspObject.crossing_faces), or None
        self.near_crossing: np.ndarray | None = None
        if closed and crossing is not None and len(crossing):
            touched = np.zeros(len(self.V), dtype=bool)
            touched[self.F[np.asarray(crossing, dtype=np.int64)].ravel()] = True
            self.near_crossing = touched[self.F].any(axis=1)
            self.winding_number(np.zeros((1, 3)))  # its hierarchy now, before any worker forks
        self.tree = igl.AABB()
        self.tree.init(self.V, self.F)
        fn = np.asarray(mesh.face_normals, dtype=np.float64)
        self.FN = fn
        # angle-weighted vertex pseudonormals
        vn = np.zeros_like(self.V)
        ang = np.asarray(mesh.face_angles, dtype=np.float64)
        for k in range(3):
            np.add.at(vn, self.F[:, k], fn * ang[:, k : k + 1])
        self.VN = vn
        # edge pseudonormals: sum of the adjacent face normals; face edge k joins corner k and
        # k+1 (trimesh's edge order), so it lies opposite corner k+2
        self.FE = np.asarray(mesh.faces_unique_edges, dtype=np.int64)
        en = np.zeros((len(mesh.edges_unique), 3))
        np.add.at(en, self.FE.ravel(), np.repeat(fn, 3, axis=0))
        self.EN = en
        # per face, for the barycentric coordinates of closest points (_pseudonormal_sign): the
        # first corner, the two edges from it, their Gram matrix and its determinant
        a = self.V[self.F[:, 0]]
        e1 = self.V[self.F[:, 1]] - a
        e2 = self.V[self.F[:, 2]] - a
        d11 = np.einsum("ij,ij->i", e1, e1)
        d12 = np.einsum("ij,ij->i", e1, e2)
        d22 = np.einsum("ij,ij->i", e2, e2)
        den = d11 * d22 - d12 * d12
        # one row per face (a gather of one row per query instead of eight): a, e1, e2 (3 each),
        # d11, d12, d22, the determinant, the face normal (3)
        self._face_rows = np.column_stack([a, e1, e2, d11, d12, d22, np.where(den > 0.0, den, 1.0), fn])

    def winding_number(self, P: FloatArray) -> FloatArray:
        """igl's fast winding number of points (n, 3), its hierarchy built on first use and kept
        (the same values as ``igl.fast_winding_number(V, F, P)``, which rebuilds it every call:
        10.7 ms against 1.2 ms for 300 points on an 8k-face open scan)."""
        if self._fwn is None:
            import igl

            self._fwn = igl.FastWindingNumberBVH()
            self._fwn.init(self.V, self.F)
        return np.asarray(self._fwn.winding_number(P), dtype=np.float64)

    def query(self, P: FloatArray, sign: str) -> SignedDistance:
        d2, face, closest = self.tree.squared_distance(self.V, self.F, P)
        face = np.asarray(face, dtype=np.int64)
        closest = np.asarray(closest, dtype=np.float64)
        dist = np.sqrt(np.maximum(d2, 0.0))
        method = sign if sign != "auto" else ("pseudonormal" if self.closed else "winding")
        if method == "pseudonormal":
            s = self._pseudonormal_sign(P, closest, face)
            if sign == "auto" and self.near_crossing is not None:
                # where the closest face touches a face lying inside the solid or facing into it,
                # the pseudonormal test can be wrong: the winding number's sign there
                near = np.flatnonzero(self.near_crossing[face])
                if len(near):
                    s[near] = np.where(self.winding_number(np.ascontiguousarray(P[near])) > 0.5, -1.0, 1.0)
        elif method == "winding":
            w = self.winding_number(P)
            s = np.where(w > 0.5, -1.0, 1.0)
        else:
            raise OptionError(f"sign {sign!r} is not one of auto, pseudonormal, winding")
        return SignedDistance(distance=s * dist, closest=closest, normal=self.FN[face], face=face)

    def _pseudonormal_sign(self, P: FloatArray, C: FloatArray, face: IntArray) -> FloatArray:
        rows = self._face_rows[face]
        a, e1, e2 = rows[:, 0:3], rows[:, 3:6], rows[:, 6:9]
        d11, d12, d22, den = rows[:, 9], rows[:, 10], rows[:, 11], rows[:, 12]
        q = C - a
        q1 = np.einsum("ij,ij->i", q, e1)
        q2 = np.einsum("ij,ij->i", q, e2)
        b1 = (d22 * q1 - d12 * q2) / den
        b2 = (d11 * q2 - d12 * q1) / den
        b0 = 1.0 - b1 - b2  # barycentric coordinates of C: (b0, b1, b2)
        tol = 1e-7
        z0, z1, z2 = b0 <= tol, b1 <= tol, b2 <= tol
        n = rows[:, 13:16].copy()  # the closest faces' normals (changed below at edges and vertices)
        if not (z0 | z1 | z2).any():  # every closest point inside its face: the usual case
            return np.where(np.einsum("ij,ij->i", P - C, n) < 0.0, -1.0, 1.0)
        zero = np.stack([z0, z1, z2], axis=1)
        nz = zero.sum(axis=1)
        on_edge = nz == 1
        if on_edge.any():
            k = np.argmax(zero[on_edge], axis=1)  # the corner the point is opposite to
            edge = self.FE[face[on_edge], (k + 1) % 3]
            n[on_edge] = self.EN[edge]
        on_vertex = nz >= 2
        if on_vertex.any():
            bary = np.stack([b0, b1, b2], axis=1)[on_vertex]
            k = np.argmax(bary, axis=1)
            n[on_vertex] = self.VN[self.F[face[on_vertex], k]]
        dot = np.einsum("ij,ij->i", P - C, n)
        return np.where(dot < 0.0, -1.0, 1.0)


@dataclass(frozen=True, eq=False)
class GraspObject:
    """A graspable object: a triangle mesh in metres in the object frame, with its metadata.

    ``mesh`` must not be modified (its distance tree and cached properties are built from it).
    ``R_world_object`` (3, 3) maps object directions to the world (up = +z, gravity = -z).
    """

    mesh: trimesh.Trimesh
    name: str
    path: str | None
    units: str
    scale_to_m: float
    up: str
    R_world_object: FloatArray
    repairs: tuple[str, ...] = ()
    watertight: bool = False
    #: Faces of a closed mesh that lie inside it or face into it (:func:`crossing_faces`): the
    #: signed distance of a point whose closest face touches one takes the winding number's sign.
    crossing_faces: IntArray | None = None

    @cached_property
    def area_m2(self) -> float:
        """Surface area [m^2]."""
        return float(self.mesh.area)

    @cached_property
    def volume_m3(self) -> float:
        """Enclosed volume [m^3] (meaningful when ``watertight``; signed-volume estimate else)."""
        return float(abs(self.mesh.volume))

    @cached_property
    def center_mass(self) -> FloatArray:
        """Centre of mass (3,) [m, object frame]: solid centroid if closed, else area centroid."""
        if self.watertight and self.mesh.volume > 0:
            return np.asarray(self.mesh.center_mass, dtype=np.float64)
        w = self.mesh.area_faces
        return np.asarray((self.mesh.triangles_center * w[:, None]).sum(0) / w.sum())

    @cached_property
    def extents_m(self) -> FloatArray:
        """Bounding-box extents (3,) [m, object axes]."""
        return np.asarray(self.mesh.extents, dtype=np.float64)

    @cached_property
    def _distance_field(self) -> _DistanceField:
        return _DistanceField(self.mesh, self.watertight, self.crossing_faces)

    def signed_distance(
        self, p_object: FloatArray | Sequence[Sequence[float]], sign: str = "auto"
    ) -> SignedDistance:
        """Exact signed distance of points (n, 3) [m, object frame] to the surface.

        ``sign``: "auto" (pseudonormal test on closed meshes, but the winding number near their
        :attr:`crossing_faces`; winding number on open ones), "pseudonormal" (everywhere) or
        "winding".
        """
        P = np.ascontiguousarray(np.asarray(p_object, dtype=np.float64).reshape(-1, 3))
        if not np.isfinite(P).all():
            raise ValueError("signed_distance: query points must be finite")
        if len(P) == 0:
            e = np.zeros((0, 3))
            return SignedDistance(np.zeros(0), e, e.copy(), np.zeros(0, dtype=np.int64))
        return self._distance_field.query(P, sign)

    def winding_inside(self, p_object: FloatArray, margin: float = 0.25) -> NDArray[np.bool_]:
        """(n,) points whose generalised winding number (igl's fast approximation) exceeds
        ``0.5 - margin``: a superset of the points inside (the margin absorbs the approximation
        and the holes of an open scan), for filters that then test those exactly."""
        P = np.ascontiguousarray(np.asarray(p_object, dtype=np.float64).reshape(-1, 3))
        if len(P) == 0:
            return np.zeros(0, dtype=bool)
        return self._distance_field.winding_number(P) > 0.5 - margin

    def distance_arrays(self, p_object: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """:meth:`signed_distance` as a plain tuple (distance (n,), closest (n, 3), normal (n, 3)),
        the form the auto-grasp and the refinement take."""
        r = self.signed_distance(p_object)
        return r.distance, r.closest, r.normal

    def __repr__(self) -> str:
        L = float(self.extents_m.max()) * 100
        return (f"GraspObject({self.name!r}, {len(self.mesh.faces)} faces, {L:.1f} cm, "
                f"units={self.units}, up={self.up}, watertight={self.watertight})")


def _build(
    mesh: trimesh.Trimesh,
    *,
    where: str,
    name: str,
    path: str | None,
    units: str,
    up: str,
    default_up: str,
    require_closed: bool,
) -> GraspObject:
    u = _check_units(units)
    up_axis = parse_up(default_up if str(up).strip().lower() == "auto" else up)
    _check_finite(mesh, where)
    V = np.asarray(mesh.vertices)
    raw_extent = float(np.ptp(V, axis=0).max()) if len(V) else 0.0
    if u == "auto":
        guess = guess_units(raw_extent)
        if guess is None:
            raise MeshError(where, f"largest extent is {raw_extent:.4g} file units, outside hand "
                            "scale (1 cm to 60 cm) read as m, cm or mm; the object is too small or "
                            "too large to grasp (check the file, or pass --units m|cm|mm)")
        u = guess
        warnings.warn(
            f"{where}: units not given; assumed {_UNIT_NAMES[u]} (largest extent "
            f"{raw_extent:.4g} file units = {raw_extent * UNIT_SCALES[u] * 100:.3g} cm); "
            "pass --units m|cm|mm to override",
            UnitsWarning,
            stacklevel=3,
        )
    scale = UNIT_SCALES[u]
    scaled = trimesh.Trimesh(vertices=np.asarray(mesh.vertices, dtype=np.float64) * scale,
                             faces=np.asarray(mesh.faces, dtype=np.int64), process=False)
    repaired, repairs, crossing = _repaired(scaled, simplify=len(scaled.faces) > SIMPLIFY_ABOVE_FACES)
    if len(repaired.faces) == 0:
        raise MeshError(where, "has no non-degenerate triangles")
    extent = float(repaired.extents.max())
    long = _long_object(repaired) if extent > HAND_SCALE_M[1] else None
    if long is not None:
        warnings.warn(
            f"{where}: a long object ({long[0] * 100:.3g} cm long, {long[1] * 100:.3g} cm across), "
            "beyond hand scale (60 cm): grasps are synthesised anywhere along it; a --region of the "
            "part to hold chooses where",
            LongObjectWarning,
            stacklevel=3,
        )
    elif not HAND_SCALE_M[0] <= extent <= HAND_SCALE_M[1]:
        fits = [
            f"--units {v} gives {raw_extent * s * 100:.3g} cm"
            for v, s in UNIT_SCALES.items()
            if v != u and HAND_SCALE_M[0] <= raw_extent * s <= HAND_SCALE_M[1]
        ]
        hint = ("; if the file is in other units: " + ", ".join(fits)) if fits else (
            "; no unit (m, cm, mm) makes it hand-sized")
        if extent > HAND_SCALE_M[1]:
            hint += (f" (a long object, up to {LONG_OBJECT_MAX_M * 100:.3g} cm, is taken when it is at "
                     f"most {HAND_SCALE_M[1] * 100:.3g} cm across and has at most "
                     f"{LONG_OBJECT_MAX_AREA_M2:.3g} m^2 of surface)")
        raise MeshError(where, f"largest extent {extent * 100:.3g} cm (read as {_UNIT_NAMES[u]}) "
                        f"is outside hand scale (1 cm to 60 cm){hint}")
    watertight = bool(repaired.is_watertight)
    for note in repairs:
        if note.startswith("simplified "):  # the user's mesh is not the one the outputs show
            warnings.warn(f"{where}: {note}; the synthesis and its outputs use the simplified mesh",
                          SimplifiedWarning, stacklevel=3)
    if require_closed and not watertight:
        b, nm = _open_edge_counts(repaired)
        raise MeshError(where, f"mesh is not closed: {b} boundary edges, {nm} non-manifold "
                        "edges; a closed (watertight) surface is needed here")
    return GraspObject(
        mesh=repaired,
        name=name,
        path=path,
        units=u,
        scale_to_m=scale,
        up=up_axis,
        R_world_object=rotation_world_object(up_axis),
        repairs=repairs,
        watertight=watertight,
        crossing_faces=crossing,
    )


_UNIT_NAMES = {"m": "metres", "cm": "centimetres", "mm": "millimetres"}


def load_object(
    path: str | Path,
    units: str = "auto",
    up: str = "auto",
    *,
    name: str | None = None,
    require_closed: bool = False,
) -> GraspObject:
    """Load a mesh file (OBJ, STL, PLY, OFF, GLB/glTF) as a :class:`GraspObject` in metres.

    ``units``: "auto" (judged from size, with a :class:`UnitsWarning`), "m", "cm" or "mm".
    ``up``: "auto" (+y for glTF/GLB, +z otherwise) or one of :data:`UP_AXES`.
    ``require_closed``: raise :class:`MeshError` if the repaired mesh is not watertight.
    Every problem with the file raises :class:`MeshError` naming it.
    """
    p = Path(path)
    raw = read_mesh_file(p)
    default_up = "+y" if p.suffix.lower() in (".glb", ".gltf") else "+z"
    return _build(raw, where=str(p), name=name or p.stem, path=str(p), units=units, up=up,
                  default_up=default_up, require_closed=require_closed)


def object_from_mesh(
    mesh: trimesh.Trimesh,
    name: str = "object",
    units: str = "m",
    up: str = "+z",
    *,
    require_closed: bool = False,
) -> GraspObject:
    """A :class:`GraspObject` from an in-memory mesh (same checks and repairs as a file).

    The mesh is copied, never modified.  Errors name ``<memory:NAME>``.
    """
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise MeshError(f"<memory:{name}>", "is not a triangle mesh with at least one face")
    return _build(mesh, where=f"<memory:{name}>", name=name, path=None, units=units, up=up,
                  default_up="+z", require_closed=require_closed)
