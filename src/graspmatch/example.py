"""The built-in example grasp: a power grasp of an upright cylinder (``graspmatch quality --example``).

Made by our own code (:func:`_cylinder_power_grasp`), used by the tests, the benchmarks and the
``quality`` and ``render`` commands as a grasp that needs no file.
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from graspmatch.grasp import Grasp, ObjectRef
from graspmatch.hand.model import HandModel, HandParams

FloatArray = NDArray[np.float64]


# --------------------------------------------------------------------------- built-in example
#: The example cylinder: radius and length [m] (a 6 cm-diameter bottle-sized cylinder).
EXAMPLE_CYLINDER_RADIUS_M = 0.03
EXAMPLE_CYLINDER_HEIGHT_M = 0.12


def _cylinder_power_grasp(hand: HandModel, radius: float, height: float, contact_tol: float = 1e-3) -> dict[str, Any]:
    """Pose ``hand`` in a power grasp around a cylinder lying across the palm (hand z axis).

    The cylinder rests on the palm (its axis along the hand's radial direction, over the mid
    palm);
    each finger's MCP/PIP/DIP flexion is solved so that its proximal, middle and distal palmar
    points touch the surface, and the thumb wraps over the far side (its pad at 135 deg around
    the axis, its proximal phalanx on the surface).  Contacts are the potential contact points
    within ``contact_tol`` of the surface, projected onto it; normals are radial.
    """
    from scipy.optimize import least_squares

    from graspmatch.hand.model import FINGERS, JOINT_INDEX

    HL = hand.params.length_m
    lim = hand.joint_limits
    xc = 0.378 * HL  # axis over the mid/distal palm (70 mm for HL = 185 mm)
    palm_ids = [i for i, c in enumerate(hand.contact_points) if c.segment == 0]
    P0 = hand.contact_positions(hand.zero_pose(), np.asarray(palm_ids, dtype=np.int64))
    # lowest axis height that keeps every palm point outside the cylinder
    dx = P0[:, 0] - xc
    near = np.abs(dx) < radius
    yc = float(np.max(P0[near, 1] + np.sqrt(radius**2 - dx[near] ** 2)))
    side = 1.0 if hand.params.side == "right" else -1.0  # hand z is radial (right) or ulnar (left)

    def dist(P: FloatArray) -> FloatArray:
        return np.hypot(P[:, 0] - xc, P[:, 1] - yc)

    q = hand.zero_pose()
    for f in FINGERS:
        idx = [JOINT_INDEX[f"{f}_{j}"] for j in ("mcp_flex", "pip_flex", "dip_flex")]
        ids = [hand.contact_id(f"{f}_{n}") for n in ("proximal_palmar_distal", "middle_palmar", "distal_pad")]

        def res(x: FloatArray, idx: list[int] = idx, ids: list[int] = ids) -> FloatArray:
            qq = q.copy()
            qq[idx] = x
            return dist(hand.contact_positions(qq, np.asarray(ids, dtype=np.int64))) - radius

        sol = least_squares(res, np.deg2rad([40.0, 40.0, 20.0]), bounds=(lim[idx, 0], lim[idx, 1]))
        q[idx] = sol.x
    thumb = ("thumb_cmc_flex", "thumb_cmc_abd", "thumb_mcp_flex", "thumb_mcp_abd", "thumb_ip_flex")
    tidx = [JOINT_INDEX[n] for n in thumb]
    tids = [hand.contact_id("thumb_distal_pad"), hand.contact_id("thumb_proximal_palmar")]
    a = np.deg2rad(135.0)
    target = np.array([xc + radius * np.cos(a), yc + radius * np.sin(a), side * 0.243 * HL])

    def tres(x: FloatArray) -> FloatArray:
        qq = q.copy()
        qq[tidx] = x
        P = hand.contact_positions(qq, np.asarray(tids, dtype=np.int64))
        return np.r_[P[0] - target, dist(P[1:]) - radius]

    q[tidx] = least_squares(tres, np.zeros(5), bounds=(lim[tidx, 0], lim[tidx, 1])).x

    P = hand.contact_positions(q)
    gap = dist(P) - radius
    on = np.nonzero((np.abs(gap) <= contact_tol) & (np.abs(P[:, 2]) <= height / 2))[0]
    # object frame: origin on the axis at the hand's z = 0, object z = the cylinder axis pointing
    # radially (hand +z for a right hand, -z for a left one, whose z is ulnar): thumb side up
    R = np.eye(3) if side > 0 else np.diag([1.0, -1.0, -1.0])
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = -R @ np.array([xc, yc, 0.0])
    p_obj = P[on] @ R.T + T[:3, 3]
    radial = p_obj[:, :2] / np.linalg.norm(p_obj[:, :2], axis=1, keepdims=True)
    normals = np.column_stack([radial, np.zeros(len(on))])
    p_obj[:, :2] = radial * radius  # project onto the surface
    return {"q": q, "T": T, "ids": on, "positions": p_obj, "normals": normals}


@lru_cache(maxsize=4)
def _example_cached(side: str) -> str:
    from graspmatch.quality.task import mass_from_volume

    hand = HandModel(HandParams(side=side))  # type: ignore[arg-type]
    r, hgt = EXAMPLE_CYLINDER_RADIUS_M, EXAMPLE_CYLINDER_HEIGHT_M
    g = _cylinder_power_grasp(hand, r, hgt)
    volume = math.pi * r * r * hgt
    grasp = Grasp.from_arrays(
        q=g["q"],
        T_object_hand=g["T"],
        contact_ids=g["ids"],
        contact_positions=g["positions"],
        contact_normals=g["normals"],
        hand=hand.params,
        object=ObjectRef.model_validate(
            dict(
                name="example_cylinder",
                path=None,
                units="m",
                up="+z",
                mass_kg=mass_from_volume(volume),
                center_of_mass=[0.0, 0.0, 0.0],
                volume_m3=volume,
                torque_scale_m=math.hypot(r, hgt / 2),
                shape={"type": "cylinder", "radius_m": r, "height_m": hgt, "axis": "+z"},
            )
        ),
        description="built-in example: power grasp of an upright 6 cm x 12 cm cylinder",
    )
    return grasp.model_dump_json()


def example_grasp(side: Literal["right", "left"] = "right") -> Grasp:
    """The built-in example: a power grasp of an upright cylinder (6 cm diameter, 12 cm tall).

    Built programmatically (:func:`_cylinder_power_grasp`): the cylinder lies across the palm,
    the four fingers wrap around it and the thumb closes over the far side; mass from volume x the
    default density (0.170 kg), centre of mass at the object-frame origin (on the axis, mid
    height).  The object's +z (its axis) is up, so the hand holds it thumb-up from the side.
    """
    return Grasp.model_validate_json(_example_cached(side))


# --------------------------------------------------------------------------- random contact sets
def random_contact_sets(count: int, seed: int) -> list[tuple[FloatArray, FloatArray, FloatArray, float]]:
    """``count`` seeded random whole-hand-like contact sets, for the epsilon tests and benchmark:
    (positions (m, 3) [m], outward normals (m, 3), centre of mass (3,) [m], torque scale [m]).

    8-16 contacts, alternately on a sphere of radius 3-6 cm and on the faces of an 8 cm cube;
    normals tilted by about 0.2 rad; the centre of mass about 5 mm off the origin; the torque
    scale the largest contact distance from it.
    """
    rng = np.random.default_rng(seed)
    out = []
    for case in range(count):
        m = int(rng.integers(8, 17))
        d = rng.normal(size=(m, 3))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        if case % 2 == 0:
            p, n = rng.uniform(0.03, 0.06) * d, d
        else:
            k = np.argmax(np.abs(d), axis=1)
            n = np.zeros((m, 3))
            n[np.arange(m), k] = np.sign(d[np.arange(m), k])
            p = 0.04 * d / np.abs(d[np.arange(m), k])[:, None]
        n = n + 0.2 * rng.normal(size=(m, 3))
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        com = 0.005 * rng.normal(size=3)
        out.append((p, n, com, float(np.linalg.norm(p - com, axis=1).max())))
    return out
