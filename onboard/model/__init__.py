"""Robot model layer: Pinocchio kinematics and coal collision geometry, presets. No I/O, no time."""

from onboard.model.presets import Presets, UnknownPresetError
from onboard.model.robot_model import (
    ARM_JOINTS,
    ARMS,
    FLIPPER_JOINTS,
    GRIPPER_JOINTS,
    TRACK_JOINTS,
    DistanceResult,
    ModelError,
    RobotModel,
)

__all__ = ["ARMS", "ARM_JOINTS", "FLIPPER_JOINTS", "GRIPPER_JOINTS", "TRACK_JOINTS", "DistanceResult",
           "ModelError", "Presets", "RobotModel", "UnknownPresetError"]
