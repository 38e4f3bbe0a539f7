"""Teleop modes as HEARTBEAT.custom_mode / MAV_CMD_DO_SET_MODE param2 (dialect enum DUALARM_CUSTOM_MODE)."""

from __future__ import annotations

MODE_CARTESIAN = 0
MODE_JOINT = 1
MODE_BASE = 2
MODE_NAMES = {MODE_CARTESIAN: "cartesian", MODE_JOINT: "joint", MODE_BASE: "base"}
MODE_BY_NAME = {v: k for k, v in MODE_NAMES.items()}

ARM_LONG = 0
ARM_SHORT = 1
ARM_BOTH = 2                     # both arms of a two-arm vehicle (the third arm of one with more)
ARM_ALL = 255                    # every arm of the vehicle

PRESET_FOLDED = 0
PRESET_EXTENDED = 1
PRESET_RANDOM = 255              # a seeded random safe configuration of both arms (paper 5.3)
PRESET_NAMES = {PRESET_FOLDED: "folded", PRESET_EXTENDED: "extended", PRESET_RANDOM: "random"}

CMD_PRESET_SWITCH = 31010       # MAV_CMD_USER_1, dialect DUALARM_CMD_PRESET_SWITCH
CMD_FAULT_RESET = 31011         # MAV_CMD_USER_2, dialect DUALARM_CMD_FAULT_RESET
CMD_HOME = 31012                # MAV_CMD_USER_3, dialect DUALARM_CMD_HOME
