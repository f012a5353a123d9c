"""The anatomical hand: kinematics, contact points, geometry and tendons."""

from graspmatch.hand.model import (
    DIGITS,
    FINGERS,
    JOINT_INDEX,
    JOINT_NAMES,
    N_DOF,
    SEGMENT_NAMES,
    ContactPoint,
    HandModel,
    HandParams,
    Kinematics,
)

__all__ = [
    "DIGITS",
    "FINGERS",
    "JOINT_INDEX",
    "JOINT_NAMES",
    "N_DOF",
    "SEGMENT_NAMES",
    "ContactPoint",
    "HandModel",
    "HandParams",
    "Kinematics",
]
