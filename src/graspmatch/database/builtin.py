"""The built-in database: one authored grasp of the paper's kind on each of its 17 objects.

Each entry gives a wrist placement and preshape (:class:`~graspmatch.database.autograsp.GraspSpec`);
:func:`~graspmatch.database.autograsp.auto_grasp` closes the hand on the procedural object of
:mod:`graspmatch.database.shapes`.  Grasp kinds follow the paper (Sec. V): power sphere grasps for
the balls, power cylinder grasps (held obliquely across the palm, thumb wrapped) for jars, mug and
bottles, a cone grasp around the light bulb's neck and globe, handle grasps for the drill and bubble
gun, flat grasps with a single thumb contact for the book and CD case, the thumb lying along the
object axis for phone and remote control, and a palm-over grasp for the mouse.

Regenerate the shipped database with ``graspmatch db build --builtin`` (deterministic).
"""

from __future__ import annotations

from dataclasses import dataclass

from graspmatch.database.autograsp import DEFAULT_CLOSING, GraspSpec

FINGER_NAMES = ("index", "middle", "ring", "little")


def _fingers(mcp: float = 0.0, pip: float = 0.0, dip: float = 0.0, spread: float = 0.0) -> dict[str, float]:
    """Preshape of the four fingers; ``spread`` > 0 fans them out (abduction)."""
    out: dict[str, float] = {}
    for i, f in enumerate(FINGER_NAMES):
        out[f"{f}_mcp_flex"] = mcp
        out[f"{f}_pip_flex"] = pip
        out[f"{f}_dip_flex"] = dip
        # abduction is negative "adduction" (Table III sense); the middle finger stays put
        out[f"{f}_mcp_abd"] = -spread * (1.0, 0.0, 0.6, 1.2)[i]
    return out


def _closing(**changes: float) -> dict[str, float]:
    c = dict(DEFAULT_CLOSING)
    for k, v in changes.items():
        if v == 0.0:
            c.pop(k, None)
        else:
            c[k] = v
    return c


@dataclass(frozen=True)
class BuiltinGrasp:
    """An authored grasp of the built-in database."""

    object: str
    grasp_type: str
    spec: GraspSpec


_CYL_THUMB = {"thumb_cmc_abd": -0.8}


def _side_cylinder(z: float, roll: float = -20.0, **pre: float) -> GraspSpec:
    """Power cylinder grasp of an object standing along +z, hand on the +x side, thumb up."""
    return GraspSpec(
        target=(0.0, 0.0, z),
        palm_direction=(-1.0, 0.0, 0.0),
        thumb_direction=(0.0, 0.0, 1.0),
        roll_deg=roll,
        preshape={**_fingers(0.1), **_CYL_THUMB, **pre},
    )


def _sphere(palm_point: tuple[float, float, float], spread: float, thumb_abd: float) -> GraspSpec:
    """Power sphere grasp of a ball centred at the origin, hand on the +x side, thumb up."""
    return GraspSpec(
        target=(0.0, 0.0, 0.0),
        palm_direction=(-1.0, 0.0, 0.0),
        thumb_direction=(0.0, 0.0, 1.0),
        palm_point=palm_point,
        preshape={**_fingers(spread=spread), "thumb_cmc_abd": thumb_abd},
    )


#: Closing of the flat grasps: the fingers curl slowly onto the underside, the thumb adducts.
_FLAT_CLOSING = _closing(
    **{f"{f}_mcp_flex": 0.3 for f in FINGER_NAMES},
    **{f"{f}_pip_flex": 0.2 for f in FINGER_NAMES},
    **{f"{f}_dip_flex": 0.1 for f in FINGER_NAMES},
    thumb_cmc_abd=0.8,
)


BUILTIN_GRASPS: tuple[BuiltinGrasp, ...] = (
    BuiltinGrasp("softball", "power_sphere", _sphere(palm_point=(0.060, 0.0, 0.0), spread=0.25, thumb_abd=-0.6)),
    BuiltinGrasp("baseball", "power_sphere", _sphere(palm_point=(0.066, 0.0, 0.0), spread=0.18, thumb_abd=-0.6)),
    BuiltinGrasp("small_ball", "power_sphere", _sphere(palm_point=(0.072, 0.0, -0.008), spread=0.1, thumb_abd=-0.7)),
    BuiltinGrasp("sauce_jar", "power_cylinder", _side_cylinder(0.055)),
    BuiltinGrasp("mug", "power_cylinder", _side_cylinder(0.050, roll=-15.0)),
    BuiltinGrasp("jelly_jar", "power_cylinder", _side_cylinder(0.040, roll=-30.0)),
    BuiltinGrasp("milk_jar", "power_cylinder", _side_cylinder(0.080, roll=-15.0)),
    BuiltinGrasp(
        "large_book",
        "flat",
        GraspSpec(
            target=(0.0, 0.045, 0.015),
            palm_direction=(0.0, 0.0, 1.0),
            thumb_direction=(-1.0, 0.0, 0.0),
            palm_point=(0.125, 0.0, 0.0),
            preshape={**_fingers(0.05, 0.05), "thumb_cmc_abd": -0.9},
            thumb_target=(-0.03, 0.075, 0.030),
            closing=_FLAT_CLOSING,
        ),
    ),
    BuiltinGrasp(
        "cd_case",
        "flat",
        GraspSpec(
            target=(-0.045, 0.003, 0.005),
            palm_direction=(0.0, 0.0, 1.0),
            thumb_direction=(-1.0, 0.0, 0.0),
            palm_point=(0.120, 0.0, 0.0),
            preshape={**_fingers(0.05, 0.05), "thumb_cmc_abd": -0.7},
            thumb_target=(-0.071, 0.03, 0.005),  # the case's edge face on the thumb side
            closing=_FLAT_CLOSING,
        ),
    ),
    BuiltinGrasp("coke_bottle", "power_cylinder", _side_cylinder(0.095)),
    BuiltinGrasp(
        "light_bulb",
        "cone",
        GraspSpec(
            target=(0.0, 0.0, 0.058),
            palm_direction=(-1.0, 0.0, 0.0),
            thumb_direction=(0.0, 0.0, 1.0),
            roll_deg=-20.0,
            palm_point=(0.068, 0.0, 0.0),
            preshape={**_fingers(0.2), **_CYL_THUMB},
        ),
    ),
    BuiltinGrasp("water_bottle", "power_cylinder", _side_cylinder(0.100, roll=-25.0)),
    BuiltinGrasp(
        "drill",
        "power_cylinder",
        GraspSpec(
            target=(-0.016, 0.0, 0.095),
            palm_direction=(1.0, 0.0, 0.0),
            thumb_direction=(-0.21, 0.0, 0.98),
            roll_deg=15.0,
            preshape={**_fingers(0.1), **_CYL_THUMB},
        ),
    ),
    BuiltinGrasp(
        "bubble_gun",
        "power_cylinder",
        GraspSpec(
            target=(-0.016, 0.0, 0.070),
            palm_direction=(1.0, 0.0, 0.0),
            thumb_direction=(-0.26, 0.0, 0.97),
            roll_deg=15.0,
            preshape={**_fingers(0.1), **_CYL_THUMB},
            thumb_target=(-0.018, 0.014, 0.088),
            thumb_reach=False,
        ),
    ),
    BuiltinGrasp(
        "phone",
        "thumb_along_axis",
        GraspSpec(
            target=(0.0, 0.0, 0.070),
            palm_direction=(1.0, 0.0, 0.0),
            thumb_direction=(0.0, 0.0, 1.0),
            roll_deg=-10.0,
            palm_point=(0.062, 0.0, 0.0),
            preshape={**_fingers(0.2), "thumb_cmc_abd": -0.3},
            closing=_closing(thumb_cmc_abd=0.6, thumb_cmc_flex=0.3, thumb_ip_flex=0.2),
        ),
    ),
    BuiltinGrasp(
        "remote_control",
        "thumb_along_axis",
        GraspSpec(
            target=(0.0, 0.0, 0.080),
            palm_direction=(1.0, 0.0, 0.0),
            thumb_direction=(0.0, 0.0, 1.0),
            roll_deg=-5.0,
            palm_point=(0.064, 0.0, 0.0),
            preshape={**_fingers(0.2), "thumb_cmc_abd": -0.3},
            closing=_closing(thumb_cmc_abd=0.6, thumb_cmc_flex=0.3, thumb_ip_flex=0.2),
        ),
    ),
    BuiltinGrasp(
        "mouse",
        "palm_over",
        GraspSpec(
            target=(-0.005, 0.0, 0.020),
            palm_direction=(0.0, 0.0, -1.0),
            thumb_direction=(0.0, 1.0, 0.0),
            palm_point=(0.050, 0.0, 0.0),
            preshape={**_fingers(0.2, 0.2), "thumb_cmc_abd": -0.2},
            closing=_closing(thumb_cmc_abd=0.6, thumb_cmc_flex=0.2, thumb_mcp_flex=0.2, thumb_ip_flex=0.2),
        ),
    ),
)
