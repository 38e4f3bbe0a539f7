"""MAVLink numbers the project uses, defined once (values from common.xml and the project dialect).

MAV_RESULT, as the command protocol (https://mavlink.io/en/services/command.html) asks them to be used:

| result | when |
| --- | --- |
| ACCEPTED | done (or, for a long-running command, finished successfully) |
| TEMPORARILY_REJECTED | valid, but not now; waiting may fix it: another station controls the robot, |
| | a switch is already running, the command queue is full |
| DENIED | invalid parameters: retrying the same command with the same parameters can never work |
| UNSUPPORTED | a command this vehicle does not implement |
| FAILED | valid, but it failed, or cannot succeed until something is fixed (an e-stop latched, |
| | a drive fault, an internal error while handling it) |
| IN_PROGRESS | long-running (the preset switch): progress follows, then the final result |
| CANCELLED | a long-running command stopped by COMMAND_CANCEL |
"""

from __future__ import annotations

# MAV_RESULT
MAV_RESULT_ACCEPTED = 0
MAV_RESULT_TEMPORARILY_REJECTED = 1
MAV_RESULT_DENIED = 2
MAV_RESULT_UNSUPPORTED = 3
MAV_RESULT_FAILED = 4
MAV_RESULT_IN_PROGRESS = 5
MAV_RESULT_CANCELLED = 6
MAV_RESULT_NAMES = {0: "ACCEPTED", 1: "TEMPORARILY_REJECTED", 2: "DENIED", 3: "UNSUPPORTED", 4: "FAILED",
                    5: "IN_PROGRESS", 6: "CANCELLED"}

# MAV_SEVERITY (STATUSTEXT): lower is more severe
MAV_SEVERITY_EMERGENCY = 0
MAV_SEVERITY_ALERT = 1
MAV_SEVERITY_CRITICAL = 2
MAV_SEVERITY_ERROR = 3
MAV_SEVERITY_WARNING = 4
MAV_SEVERITY_NOTICE = 5
MAV_SEVERITY_INFO = 6
MAV_SEVERITY_DEBUG = 7

# MAV_CMD the project uses
MAV_CMD_DO_SET_MODE = 176
MAV_CMD_DO_FLIGHTTERMINATION = 185
MAV_CMD_COMPONENT_ARM_DISARM = 400
MAV_CMD_GET_MESSAGE_INTERVAL = 510
MAV_CMD_SET_MESSAGE_INTERVAL = 511
MAV_CMD_REQUEST_MESSAGE = 512
MAV_CMD_REQUEST_PROTOCOL_VERSION = 519
MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES = 520
DUALARM_CMD_PRESET_SWITCH = 31010      # MAV_CMD_USER_1 in the project dialect
DUALARM_CMD_FAULT_RESET = 31011        # MAV_CMD_USER_2
DUALARM_CMD_HOME = 31012               # MAV_CMD_USER_3

# COMPONENT_ARM_DISARM param2: force (arm or disarm regardless of checks); with param1 = 0 it is MAVSDK's
# kill() and QGroundControl's emergency stop
ARM_DISARM_FORCE_MAGIC = 21196

# message ids the link answers or streams
MAVLINK_MSG_ID_HEARTBEAT = 0
MAVLINK_MSG_ID_SYS_STATUS = 1
MAVLINK_MSG_ID_COMMAND_CANCEL = 80      # not 32 (LOCAL_POSITION_NED)
MAVLINK_MSG_ID_PROTOCOL_VERSION = 300
MAVLINK_MSG_ID_AUTOPILOT_VERSION = 148
