"""Procedural meshes of the paper's 17 database objects and its 3 new query objects.

The paper's objects were modelled by hand; we have none of them, so each is built here from
primitives at a realistic, documented size (metres, +z up, base on z = 0 unless stated).  Every
mesh is closed and outward-oriented (unions through manifold3d).  Each shape also gives the
*grasped region* (the paper's highlighted "partial object", Fig. 16) as a region spec in object
coordinates (metres), in the JSON form that :mod:`graspmatch.region` reads.

=================  ==========================================================  ===============
object             model and size                                              region
=================  ==========================================================  ===============
softball           sphere, diameter 97 mm                                      whole
baseball           sphere, diameter 74 mm                                      whole
small_ball         sphere, diameter 64 mm                                      whole
sauce_jar          jar: body d 86 mm x 110 mm, lid d 76 mm                      body
mug                cylinder d 82 mm x 95 mm with a D handle                    body
jelly_jar          short jar: body d 70 mm x 75 mm, wide lid                   body
milk_jar           jug body d 110 mm x 200 mm, neck and cap                     lower body
large_book         box 280 x 215 x 30 mm, rounded                               one long edge
cd_case            box 142 x 125 x 10 mm, rounded                               one edge
coke_bottle        20 oz bottle, body d 66 mm, 205 mm tall                      body
light_bulb         A19 bulb: globe d 60 mm, neck, E26 base; 102 mm              globe, neck
water_bottle       bottle d 62 mm, 215 mm tall                                  body
drill              cordless drill: handle 45 x 34 mm, 120 mm free, motor body   handle
bubble_gun         toy gun: handle 34 x 25 mm x 95 mm, barrel, tank            handle
phone              cordless handset 150 x 50 x 25 mm, rounded                  whole
remote_control     box 180 x 50 x 22 mm, rounded                               whole
mouse              half-ellipsoid shell 112 x 62 x 38 mm                       whole
mouthwash_bottle   rounded box 90 x 55 mm x 170 mm, neck, cap (query)          body
sander             palm sander: pad 112 x 112 mm, body, round knob (query)     knob
spray_bottle       rounded body 90 x 50 x 140 mm, neck d 44, trigger head (query)  neck
=================  ==========================================================  ===============
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import trimesh

MM = 1e-3


def _revolve(profile_mm: list[tuple[float, float]], sections: int = 64) -> trimesh.Trimesh:
    """Closed surface of revolution about +z from (radius, z) points in mm, bottom to top."""
    pts = np.asarray(profile_mm, dtype=float) * MM
    line = np.vstack([[0.0, pts[0, 1]], pts, [0.0, pts[-1, 1]]])
    mesh = trimesh.creation.revolve(line, sections=sections)
    if mesh.volume < 0:
        mesh.invert()
    return mesh


def _rounded_box(size_mm: tuple[float, float, float], radius_mm: float, z0: float = 0.0) -> trimesh.Trimesh:
    """Convex box with rounded edges (hull of corner spheres); base at ``z0`` mm."""
    sx, sy, sz = (np.asarray(size_mm) / 2 - radius_mm) * MM
    r = radius_mm * MM
    ico = trimesh.creation.icosphere(subdivisions=2, radius=r)
    corners = np.array([[x, y, z] for x in (-sx, sx) for y in (-sy, sy) for z in (-sz, sz)])
    corners[:, 2] += (size_mm[2] / 2 + z0) * MM
    return trimesh.convex.convex_hull(np.concatenate([c + ico.vertices for c in corners]))


def _ellipsoid(
    semi_mm: tuple[float, float, float], center_mm=(0.0, 0.0, 0.0), zmin_mm: float | None = None
) -> trimesh.Trimesh:
    sph = trimesh.creation.icosphere(subdivisions=4)
    v = sph.vertices * np.asarray(semi_mm) + np.asarray(center_mm)
    if zmin_mm is not None:
        v[:, 2] = np.maximum(v[:, 2], zmin_mm)
    return trimesh.convex.convex_hull(v * MM)


def _elliptic_prism(a_mm: float, b_mm: float, length_mm: float, round_mm: float = 4.0) -> trimesh.Trimesh:
    """Elliptic cylinder along +z from 0 to ``length_mm`` with rounded ends (convex)."""
    t = np.linspace(0, 2 * np.pi, 48, endpoint=False)
    rings = []
    for z, s in ((0.0, 0.85), (round_mm, 1.0), (length_mm - round_mm, 1.0), (length_mm, 0.85)):
        rings.append(np.column_stack([s * a_mm * np.cos(t), s * b_mm * np.sin(t), np.full_like(t, z)]))
    return trimesh.convex.convex_hull(np.concatenate(rings) * MM)


def _union(parts: list[trimesh.Trimesh]) -> trimesh.Trimesh:
    mesh = trimesh.boolean.union(parts, engine="manifold")
    mesh.merge_vertices()
    return mesh


def _transform(mesh: trimesh.Trimesh, R: np.ndarray | None = None, t_mm=(0.0, 0.0, 0.0)) -> trimesh.Trimesh:
    T = np.eye(4)
    if R is not None:
        T[:3, :3] = R
    T[:3, 3] = np.asarray(t_mm) * MM
    m = mesh.copy()
    m.apply_transform(T)
    return m


def _rot_y(deg: float) -> np.ndarray:
    a = np.deg2rad(deg)
    return np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])


def _box_region(lo_mm, hi_mm) -> dict[str, Any]:
    return {"box": {"min": [v * MM for v in lo_mm], "max": [v * MM for v in hi_mm]}}


WHOLE: dict[str, Any] | None = None


# ----------------------------------------------------------------------------- the 17 objects
def softball() -> trimesh.Trimesh:
    return trimesh.creation.icosphere(subdivisions=4, radius=48.5 * MM)


def baseball() -> trimesh.Trimesh:
    return trimesh.creation.icosphere(subdivisions=4, radius=37.0 * MM)


def small_ball() -> trimesh.Trimesh:
    return trimesh.creation.icosphere(subdivisions=4, radius=32.0 * MM)


def sauce_jar() -> trimesh.Trimesh:
    return _revolve([(36, 0), (41, 2), (43, 8), (43, 95), (39, 102), (36, 104), (38, 105), (38, 118), (35, 120)])


def mug() -> trimesh.Trimesh:
    body = _revolve([(38, 0), (40.5, 3), (41, 8), (41, 95)], sections=64)
    # D-shaped handle: a swept circle (capsule chain) on the -y side
    ang = np.linspace(-np.pi / 2, np.pi / 2, 9)
    centres = np.column_stack([np.zeros_like(ang), -41 - 22 * np.cos(ang), 48 + 30 * np.sin(ang)])
    caps = []
    for a, b in itertools.pairwise(centres):
        ico = trimesh.creation.icosphere(subdivisions=2, radius=6.0)
        caps.append(trimesh.convex.convex_hull(np.concatenate([a + ico.vertices, b + ico.vertices]) * MM))
    ends = [
        trimesh.convex.convex_hull(
            np.concatenate(
                [
                    c + trimesh.creation.icosphere(2, 6.0).vertices,
                    c + np.array([0.0, 18.0, 0.0]) + trimesh.creation.icosphere(2, 6.0).vertices,
                ]
            )
            * MM
        )
        for c in (centres[0], centres[-1])
    ]
    return _union([body, *caps, *ends])


def jelly_jar() -> trimesh.Trimesh:
    return _revolve([(31, 0), (34, 2), (35, 8), (35, 70), (33, 75), (32, 77), (36, 78), (36, 87), (33, 89)])


def milk_jar() -> trimesh.Trimesh:
    return _revolve(
        [
            (50, 0),
            (54, 3),
            (55, 10),
            (55, 140),
            (50, 160),
            (32, 180),
            (20, 188),
            (20, 198),
            (22, 199),
            (22, 210),
            (19, 212),
        ]
    )


def large_book() -> trimesh.Trimesh:
    return _rounded_box((280, 215, 30), 3.0)


def cd_case() -> trimesh.Trimesh:
    return _rounded_box((142, 125, 10), 1.5)


def coke_bottle() -> trimesh.Trimesh:
    return _revolve(
        [
            (28, 0),
            (32, 3),
            (33, 10),
            (33, 60),
            (31, 80),
            (32.5, 105),
            (33, 125),
            (28, 145),
            (18, 165),
            (13.5, 178),
            (13.5, 190),
            (15, 191),
            (15, 205),
            (13, 207),
        ]
    )


def light_bulb() -> trimesh.Trimesh:
    prof: list[tuple[float, float]] = [(8, 0), (12, 2), (13.2, 5), (13.2, 25), (15, 30), (19, 38)]
    # globe of radius 30 mm centred at z = 72
    for a in np.linspace(-1.1, np.pi / 2, 22):
        prof.append((30 * np.cos(a), 72 + 30 * np.sin(a)))
    return _revolve(prof)


def water_bottle() -> trimesh.Trimesh:
    return _revolve(
        [
            (27, 0),
            (30.5, 3),
            (31, 10),
            (31, 150),
            (29, 165),
            (22, 180),
            (15, 190),
            (15, 200),
            (16.5, 201),
            (16.5, 213),
            (14, 215),
        ]
    )


def drill() -> trimesh.Trimesh:
    handle = _transform(_elliptic_prism(22.5, 17.0, 140, 5), _rot_y(-12), (0, 0, 30))
    battery = _rounded_box((110, 75, 32), 6.0, 0.0)
    body = _transform(
        _revolve([(26, 0), (30, 10), (31, 80), (27, 140), (14, 150), (14, 190), (10, 192)]), _rot_y(90), (-70, 0, 185)
    )
    return _union([battery, handle, body])


def bubble_gun() -> trimesh.Trimesh:
    handle = _transform(_elliptic_prism(17.0, 12.5, 110, 4), _rot_y(-15), (0, 0, 5))
    barrel = _transform(
        _revolve([(18, 0), (22, 10), (22, 110), (26, 120), (26, 135), (20, 140)]), _rot_y(90), (-48, 0, 118)
    )
    tank = _transform(_revolve([(20, 0), (22, 5), (22, 40), (18, 45)]), None, (40, 0, 136))
    return _union([handle, barrel, tank])


def phone() -> trimesh.Trimesh:
    return _rounded_box((50, 25, 150), 8.0)


def remote_control() -> trimesh.Trimesh:
    return _rounded_box((50, 22, 180), 6.0)


def mouse() -> trimesh.Trimesh:
    return _ellipsoid((56, 31, 38), (0, 0, 0), zmin_mm=0.0)


# ----------------------------------------------------------------------------- query objects
def mouthwash_bottle() -> trimesh.Trimesh:
    body = _rounded_box((90, 55, 170), 14.0)
    neck = _revolve([(16, 150), (16, 185), (20, 186), (20, 205), (18, 207)])
    return _union([body, neck])


def sander() -> trimesh.Trimesh:
    pad = _rounded_box((112, 112, 22), 5.0)
    body = _rounded_box((92, 92, 60), 12.0, 18.0)
    knob = _ellipsoid((45, 40, 32), (0, 0, 78))
    return _union([pad, body, knob])


def spray_bottle() -> trimesh.Trimesh:
    body = _rounded_box((90, 50, 140), 18.0)
    neck = _revolve([(22, 130), (22, 178), (24, 179), (24, 190)])
    head = _rounded_box((70, 32, 45), 8.0, 185.0)
    head = _transform(head, None, (12, 0, 0))
    trigger = _transform(_rounded_box((12, 16, 40), 5.0, 150.0), None, (42, 0, 0))
    return _union([body, neck, head, trigger])


@dataclass(frozen=True)
class Shape:
    """A procedural object with its grasped region.

    Attributes:
        name: snake_case object name.
        label: the paper's name (e.g. ``"SauceJar"``).
        index: the paper's number (1-17 for the database, 0 for query objects).
        build: function returning the closed mesh in metres.
        region: region spec of the grasped part (see :mod:`graspmatch.region`).
        query_region: for query objects, the paper's highlighted part (Fig. 16 left).
    """

    name: str
    label: str
    index: int
    build: Callable[[], trimesh.Trimesh]
    region: dict[str, Any] | None


DATABASE_SHAPES: tuple[Shape, ...] = (
    Shape("softball", "Softball", 1, softball, WHOLE),
    Shape("baseball", "Baseball", 2, baseball, WHOLE),
    Shape("small_ball", "SmallBall", 3, small_ball, WHOLE),
    Shape("sauce_jar", "SauceJar", 4, sauce_jar, _box_region((-50, -50, 5), (50, 50, 98))),
    Shape("mug", "Mug", 5, mug, _box_region((-50, -45, 5), (50, 50, 95))),
    Shape("jelly_jar", "JellyJar", 6, jelly_jar, _box_region((-45, -45, 3), (45, 45, 74))),
    Shape("milk_jar", "MilkJar", 7, milk_jar, _box_region((-60, -60, 10), (60, 60, 150))),
    Shape("large_book", "LargeBook", 8, large_book, _box_region((-150, 40, -5), (150, 120, 35))),
    Shape("cd_case", "CD", 9, cd_case, _box_region((-80, 15, -5), (80, 70, 15))),
    Shape("coke_bottle", "CokeBottle", 10, coke_bottle, _box_region((-40, -40, 55), (40, 40, 150))),
    Shape("light_bulb", "LightBulb", 11, light_bulb, _box_region((-40, -40, 25), (40, 40, 110))),
    Shape("water_bottle", "WaterBottle", 12, water_bottle, _box_region((-40, -40, 40), (40, 40, 165))),
    Shape("drill", "Drill", 13, drill, _box_region((-50, -40, 38), (45, 40, 150))),
    Shape("bubble_gun", "BubbleGun", 14, bubble_gun, _box_region((-45, -30, 8), (35, 30, 96))),
    Shape("phone", "Phone", 15, phone, WHOLE),
    Shape("remote_control", "RemoteControl", 16, remote_control, WHOLE),
    Shape("mouse", "Mouse", 17, mouse, WHOLE),
)

#: The paper's new objects (Sec. VI-B) with the highlighted part used for the partial queries.
QUERY_SHAPES: tuple[Shape, ...] = (
    Shape("mouthwash_bottle", "MouthwashBottle", 0, mouthwash_bottle, _box_region((-50, -30, 30), (50, 30, 140))),
    Shape("sander", "Sander", 0, sander, _box_region((-50, -50, 62), (50, 50, 115))),
    Shape("spray_bottle", "SprayBottle", 0, spray_bottle, _box_region((-30, -30, 125), (30, 30, 186))),
)

SHAPES: dict[str, Shape] = {s.name: s for s in (*DATABASE_SHAPES, *QUERY_SHAPES)}
