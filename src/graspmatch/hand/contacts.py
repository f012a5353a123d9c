"""The 38 potential contact points (paper Sec. III-A; the paper never lists them).

Our set follows the composition proposed in ``shared/data/biomech/contact_points.md`` (16 finger
palmar points, 3 on the radial side of the index, 5 on the thumb, 14 on the palm and its borders),
but every point is placed on *our* hand geometry: on the skin of the segment's tapered capsule,
or on the palm hull found by casting a ray onto it, so that a contact point is always exactly on
the closed hand surface.  Positions scale with the hand.

=====  =================================  ===========================================
ids    points                             where
=====  =================================  ===========================================
0-15   ``{finger}_distal_pad``,           palmar skin of distal (0.55 along),
       ``_middle_palmar``,                middle (0.5), proximal phalanx near the PIP
       ``_proximal_palmar_distal``,       (0.7) and near the MCP (0.3), for index,
       ``_proximal_palmar_proximal``      middle, ring, little
16-18  ``index_{proximal,middle,distal}   radial side of the index phalanges (0.5)
       _radial``
19-23  thumb distal pad (0.5), tip         thumb pulp side; thenar eminence on the
       (0.85), proximal phalanx (0.5),    metacarpal
       thenar distal (0.7) / proximal
       (0.35)
24     ``index_mcp_radial``               radial side of the 2nd metacarpal head
25-28  ``palm_distal_{index..little}``    palm over the MC heads (ray t = 0.92)
29-32  ``palm_mid_*``                     mid palm (t = 0.6; ray 5 is the distal
                                          hypothenar)
33-35  ``palm_proximal_index/_middle``,   palm heel (t = 0.25)
       ``hypothenar_proximal``
36     ``hypothenar_ulnar_border``        ulnar border of the palm (ray 5, t = 0.55)
37     ``thenar_web_space``               first web space (ray 2, t = 0.7)
=====  =================================  ===========================================
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import trimesh

from graspmatch.hand.anatomy import (
    FINGERS,
    HAND_PROPORTIONS,
    RAY_BASE_X,
    SEGMENT_INDEX,
    ContactPoint,
    FloatArray,
)

if TYPE_CHECKING:
    from graspmatch.hand.model import HandModel


def _capsule_point(hand: HandModel, seg_name: str, frac: float, angle_rad: float) -> tuple[FloatArray, FloatArray]:
    """Skin point of a segment's capsule at ``frac`` along it, ``angle_rad`` from palmar toward radial."""
    seg = hand.segments[SEGMENT_INDEX[seg_name]]
    r0, r1 = seg.radius
    r = r0 + (r1 - r0) * frac
    n = np.array([0.0, np.cos(angle_rad), np.sin(angle_rad)])
    return np.array([frac * seg.length, 0.0, 0.0]) + r * n, n


def _cast(mesh: trimesh.Trimesh, origin: FloatArray, direction: FloatArray) -> tuple[FloatArray, FloatArray]:
    """First hit of a ray on a convex mesh and the face normal there."""
    locs, _, tri = mesh.ray.intersects_location(origin[None], direction[None], multiple_hits=True)
    if len(locs) == 0:
        raise RuntimeError(f"contact ray from {origin} along {direction} missed the palm")
    k = int(np.argmin(np.linalg.norm(locs - origin, axis=1)))
    return locs[k], mesh.face_normals[tri[k]]


def build_contact_points(hand: HandModel) -> tuple[ContactPoint, ...]:
    """Build the 38 potential contact points for ``hand`` (right-hand segment frames)."""
    from graspmatch.hand.geometry import local_meshes

    HL, HB = hand.params.length_m, hand.params.breadth_m
    pts: list[tuple[str, str, FloatArray, FloatArray]] = []
    for f in FINGERS:
        for name, seg, frac in (
            ("distal_pad", "distal", 0.55),
            ("middle_palmar", "middle", 0.5),
            ("proximal_palmar_distal", "proximal", 0.7),
            ("proximal_palmar_proximal", "proximal", 0.3),
        ):
            p, n = _capsule_point(hand, f"{f}_{seg}", frac, 0.0)
            pts.append((f"{f}_{name}", f"{f}_{seg}", p, n))
    radial = np.deg2rad(70.0)
    for seg in ("proximal", "middle", "distal"):
        p, n = _capsule_point(hand, f"index_{seg}", 0.5, radial)
        pts.append((f"index_{seg}_radial", f"index_{seg}", p, n))
    for name, seg, frac in (
        ("thumb_distal_pad", "thumb_distal", 0.5),
        ("thumb_tip", "thumb_distal", 0.85),
        ("thumb_proximal_palmar", "thumb_proximal", 0.5),
        ("thumb_metacarpal_distal_thenar", "thumb_metacarpal", 0.7),
        ("thumb_metacarpal_proximal_thenar", "thumb_metacarpal", 0.35),
    ):
        p, n = _capsule_point(hand, seg, frac, 0.0)
        pts.append((name, seg, p, n))

    palm = local_meshes(hand)[0]

    def ray_xz(ray: int, t: float) -> tuple[float, float]:
        f = FINGERS[ray - 2]
        pr = HAND_PROPORTIONS[f]
        bx, bz = RAY_BASE_X * HL, pr["base_z"] * HB
        mx, mz = pr["mcp_x"] * HL, pr["mcp_z"] * HB
        return bx + t * (mx - bx), bz + t * (mz - bz)

    def palmar(ray: int, t: float) -> tuple[FloatArray, FloatArray]:
        x, z = ray_xz(ray, t)
        return _cast(palm, np.array([x, 0.2, z]), np.array([0.0, -1.0, 0.0]))

    # radial side of the 2nd metacarpal head
    x, _ = ray_xz(2, 0.95)
    p, n = _cast(palm, np.array([x, 0.004, 0.2]), np.array([0.0, 0.0, -1.0]))
    pts.append(("index_mcp_radial", "palm", p, n))
    for i, f in enumerate(FINGERS):
        p, n = palmar(i + 2, 0.92)
        pts.append((f"palm_distal_{f}", "palm", p, n))
    for i, name in enumerate(("palm_mid_index", "palm_mid_middle", "palm_mid_ring", "palm_mid_little_hypothenar")):
        p, n = palmar(i + 2, 0.6)
        pts.append((name, "palm", p, n))
    for name, ray in (("palm_proximal_index", 2), ("palm_proximal_middle", 3), ("hypothenar_proximal", 5)):
        p, n = palmar(ray, 0.25)
        pts.append((name, "palm", p, n))
    x, _ = ray_xz(5, 0.55)
    p, n = _cast(palm, np.array([x, 0.006, -0.2]), np.array([0.0, 0.0, 1.0]))
    pts.append(("hypothenar_ulnar_border", "palm", p, n))
    x, _ = ray_xz(2, 0.7)
    d = np.array([0.0, -0.5, -0.866])
    p, n = _cast(palm, np.array([x, 0.0, 0.0]) - 0.2 * d, d)
    pts.append(("thenar_web_space", "palm", p, n))

    assert len(pts) == 38, len(pts)
    return tuple(
        ContactPoint(i, name, SEGMENT_INDEX[seg], np.asarray(p, float), np.asarray(n, float) / np.linalg.norm(n))
        for i, (name, seg, p, n) in enumerate(pts)
    )
