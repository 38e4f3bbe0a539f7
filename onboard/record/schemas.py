"""JSON Schemas (draft 2020-12) of every recorder topic: the one place that fixes the shapes on disk.

Foxglove well-known schemas are used where one fits, with Foxglove's exact schema names and field names so its
panels recognise them (docs.foxglove.dev/docs/sdk/schemas): ``foxglove.FrameTransforms`` (``/tf``:
transforms[]
of timestamp, parent_frame_id, child_frame_id, translation {x,y,z}, rotation {x,y,z,w}), ``foxglove.Log``
(``/events``: timestamp, level 0..5 = UNKNOWN, DEBUG, INFO, WARNING, ERROR, FATAL, message, name, file, line)
and ``foxglove.JointStates`` (``/joint_states``: timestamp, joints[] of name, position, velocity,
acceleration,
effort). Timestamps are Foxglove ``time`` objects ``{sec, nsec}`` (Unix epoch).

The project's own schemas are named ``dualarm.<Name>``. ``additionalProperties`` is left open so a
layer may add
a field without breaking old readers; the required fields are the contract the log tools rely on.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from typing import Any

_NUM = {"type": "number"}
_INT = {"type": "integer"}
_STR = {"type": "string"}
_BOOL = {"type": "boolean"}
_NUM_OR_NULL = {"type": ["number", "null"]}
_STR_LIST = {"type": "array", "items": _STR}
_NUM_LIST = {"type": "array", "items": _NUM}

TIME = {
    "type": "object",
    "title": "time",
    "properties": {
        "sec": {"type": "integer", "minimum": 0},
        "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999},
    },
    "required": ["sec", "nsec"],
}
VECTOR3 = {
    "title": "foxglove.Vector3",
    "type": "object",
    "properties": {"x": _NUM, "y": _NUM, "z": _NUM},
    "required": ["x", "y", "z"],
}
QUATERNION = {
    "title": "foxglove.Quaternion",
    "type": "object",
    "properties": {"x": _NUM, "y": _NUM, "z": _NUM, "w": _NUM},
    "required": ["x", "y", "z", "w"],
}


def _obj(title: str, description: str, properties: dict[str, Any], required: list[str]) -> dict[str, Any]:
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": title,
        "description": description,
        "type": "object",
        "properties": properties,
        "required": required,
    }


FRAME_TRANSFORMS = _obj(
    "foxglove.FrameTransforms",
    "An array of FrameTransform messages",
    {
        "transforms": {
            "type": "array",
            "items": {
                "title": "foxglove.FrameTransform",
                "type": "object",
                "properties": {
                    "timestamp": TIME,
                    "parent_frame_id": _STR,
                    "child_frame_id": _STR,
                    "translation": VECTOR3,
                    "rotation": QUATERNION,
                },
                "required": ["timestamp", "parent_frame_id", "child_frame_id", "translation", "rotation"],
            },
        },
    },
    ["transforms"],
)

LOG_LEVELS = {"UNKNOWN": 0, "DEBUG": 1, "INFO": 2, "WARNING": 3, "ERROR": 4, "FATAL": 5}
LOG = _obj(
    "foxglove.Log",
    "A log message",
    {
        "timestamp": TIME,
        "level": {
            "type": "integer",
            "enum": list(LOG_LEVELS.values()),
            "description": "0 UNKNOWN, 1 DEBUG, 2 INFO, 3 WARNING, 4 ERROR, 5 FATAL",
        },
        "message": _STR,
        "name": _STR,
        "file": _STR,
        "line": {"type": "integer", "minimum": 0},
    },
    ["timestamp", "level", "message", "name", "file", "line"],
)

JOINT_STATES = _obj(
    "foxglove.JointStates",
    "The state of a set of joints at a given time",
    {
        "timestamp": TIME,
        "joints": {
            "type": "array",
            "items": {
                "title": "foxglove.JointState",
                "type": "object",
                "properties": {
                    "name": _STR,
                    "position": _NUM,
                    "velocity": _NUM,
                    "acceleration": _NUM,
                    "effort": _NUM,
                },
                "required": ["name"],
            },
        },
    },
    ["timestamp", "joints"],
)

SIGNING_RESULTS = ("unsigned", "valid", "invalid", "not_checked")
MAVLINK_PACKET = _obj(
    "dualarm.MavlinkPacket",
    "One MAVLink packet as sent or received",
    {
        "timestamp": TIME,
        "msg_id": _INT,
        "msg_name": _STR,
        "sysid": _INT,
        "compid": _INT,
        "seq": _INT,
        "length": {"type": "integer", "minimum": 0, "description": "raw packet length, bytes"},
        "raw_b64": {
            "type": "string",
            "description": "the whole packet (header, payload, crc, signature), base64",
        },
        "fields": {
            "type": "object",
            "description": "decoded payload fields (pymavlink to_dict without mavpackettype)",
        },
        "signing": {"type": "string", "enum": list(SIGNING_RESULTS)},
        "peer": {"type": "string", "description": "host:port of the other end"},
    },
    ["timestamp", "msg_id", "msg_name", "sysid", "compid", "seq", "raw_b64", "fields", "signing"],
)

OPERATOR_INPUT = _obj(
    "dualarm.OperatorInput",
    "onboard.teleop.operator_input.OperatorInput as the loop took it",
    {
        "timestamp": TIME,
        "stamp_s": _NUM,
        "source_sysid": _INT,
        "x": _NUM,
        "y": _NUM,
        "z": _NUM,
        "r": _NUM,
        "held": _STR_LIST,
        "pressed": _STR_LIST,
        "invalid_axes": _STR_LIST,
        "seq": _INT,
    },
    ["timestamp", "x", "y", "z", "r", "held", "pressed"],
)

WALL_CONTACT = {
    "type": "object",
    "properties": {
        "arm": _STR,
        "axis": {"type": "string", "enum": ["x", "y", "z"]},
        "side": {"type": "string", "enum": ["min", "max"]},
    },
    "required": ["arm", "axis", "side"],
}
ARM_DISTANCE = {
    "type": "object",
    "properties": {
        "min_distance_m": _NUM_OR_NULL,
        "pair": {"type": ["array", "null"], "items": _STR},
        "collision_state": {"type": "integer", "enum": [0, 1, 2]},
    },
    "required": ["min_distance_m"],
}
SUPERVISOR_STATUS = _obj(
    "dualarm.SupervisorStatus",
    "What the supervisor decided this tick, and why",
    {
        "timestamp": TIME,
        "tick": _INT,
        "active_codes": {**_STR_LIST, "description": "every named reason motion is slowed or held"},
        "min_distance_m": _NUM_OR_NULL,
        "pair": {
            "type": ["array", "null"],
            "items": _STR,
            "description": "closest pair (arm link, other link)",
        },
        "arms": {"type": "object", "additionalProperties": ARM_DISTANCE},
        "wall_contacts": {"type": "array", "items": WALL_CONTACT},
        "collision_state": {
            "type": "integer",
            "enum": [0, 1, 2],
            "description": "paper 4.3: 0 normal, 1 limited, 2 operator input while limited",
        },
        "condition_number": _NUM_OR_NULL,
        "mode": _STR,
        "armed": _BOOL,
        "estop": _BOOL,
    },
    ["timestamp", "tick", "active_codes", "min_distance_m", "pair", "wall_contacts", "collision_state"],
)

SETPOINTS = _obj(
    "dualarm.Setpoints",
    "The supervisor's output this tick: what the motors are told",
    {
        "timestamp": TIME,
        "tick": _INT,
        "period_s": {
            "type": "number",
            "exclusiveMinimum": 0,
            "description": "control period the tick assumed",
        },
        "joint_names": _STR_LIST,
        "positions": _NUM_LIST,
        "track_names": _STR_LIST,
        "track_velocities": _NUM_LIST,
        "source": _STR,
        "quick_stop": {"type": "boolean",
                       "description": "the supervisor braked at the quick-stop deceleration this tick"},
        "reseeded": {"type": "boolean",
                     "description": "setpoints restarted from the measured positions (after a drive fault reset)"},
        "group": {**_STR_LIST, "description": "the joints the motion source commanded this tick; every other "
                                              "joint kept its setpoint (one still moving only decelerated)"},
    },
    ["timestamp", "tick", "period_s", "joint_names", "positions", "track_names", "track_velocities"],
)

ROBOT_DESCRIPTION = _obj(
    "dualarm.RobotDescription",
    "The URDF (and SRDF) the run used",
    {
        "data": {"type": "string", "description": "URDF XML"},
        "srdf": {"type": "string", "description": "SRDF XML (disabled collision pairs), empty if none"},
    },
    ["data"],
)

CAN_FRAME = _obj(
    "dualarm.CanFrame",
    "One CAN frame as received or sent",
    {
        "timestamp": TIME,
        "bus": _STR,
        "arbitration_id": {"type": "integer", "minimum": 0},
        "is_extended_id": _BOOL,
        "is_remote_frame": _BOOL,
        "is_error_frame": _BOOL,
        "dlc": {"type": "integer", "minimum": 0, "maximum": 64},
        "data_hex": _STR,
        "description": {"type": "string", "description": "decoded meaning, e.g. 'TPDO1 node 3'"},
    },
    ["timestamp", "bus", "arbitration_id", "dlc", "data_hex"],
)

PLANNER = _obj(
    "dualarm.PlannerEvent",
    "A planner request, result or path",
    {
        "timestamp": TIME,
        "request_id": _INT,
        "kind": {"type": "string", "enum": ["request", "result", "path", "cancel"]},
        "goal": _STR,
        "success": _BOOL,
        "message": _STR,
        "planning_time_s": _NUM,
        "path_duration_s": _NUM,
        "joint_names": _STR_LIST,
        "waypoints": {"type": "array", "items": _NUM_LIST},
    },
    ["timestamp", "request_id", "kind"],
)

PARAMS = _obj(
    "dualarm.Params",
    "The parameter set (full at start, then on every change)",
    {
        "timestamp": TIME,
        "values": {"type": "object", "additionalProperties": {"type": ["number", "string"]}},
        "changed": _STR_LIST,
    },
    ["timestamp", "values"],
)

CONFIG = _obj(
    "dualarm.Config",
    "The effective configuration at start (TOML sections as nested objects)",
    {
        "timestamp": TIME,
        "config": {"type": "object"},
        "source": _STR,
    },
    ["timestamp", "config"],
)

RECORDER_STATS = _obj(
    "dualarm.RecorderStats",
    "The recorder's own counters (cumulative)",
    {
        "timestamp": TIME,
        "written": _INT,
        "dropped": _INT,
        "rejected": _INT,
        "queue_depth": _INT,
        "dropped_by_topic": {"type": "object", "additionalProperties": _INT},
        "rejected_by_reason": {"type": "object", "additionalProperties": _INT},
        "flushes": _INT,
        "final": _BOOL,
    },
    ["timestamp", "written", "dropped", "rejected", "queue_depth"],
)


@dataclass(frozen=True)
class TopicSpec:
    schema_name: str
    schema: dict[str, Any]

    @property
    def schema_bytes(self) -> bytes:
        return json.dumps(self.schema, separators=(",", ":")).encode()


# exact topics, then patterns (checked in order)
TOPICS: dict[str, TopicSpec] = {
    "/mavlink/in": TopicSpec("dualarm.MavlinkPacket", MAVLINK_PACKET),
    "/mavlink/out": TopicSpec("dualarm.MavlinkPacket", MAVLINK_PACKET),
    "/operator/input": TopicSpec("dualarm.OperatorInput", OPERATOR_INPUT),
    "/supervisor/status": TopicSpec("dualarm.SupervisorStatus", SUPERVISOR_STATUS),
    "/setpoints": TopicSpec("dualarm.Setpoints", SETPOINTS),
    "/joint_states": TopicSpec("foxglove.JointStates", JOINT_STATES),
    "/tf": TopicSpec("foxglove.FrameTransforms", FRAME_TRANSFORMS),
    "/robot_description": TopicSpec("dualarm.RobotDescription", ROBOT_DESCRIPTION),
    "/planner": TopicSpec("dualarm.PlannerEvent", PLANNER),
    "/events": TopicSpec("foxglove.Log", LOG),
    "/params": TopicSpec("dualarm.Params", PARAMS),
    "/config": TopicSpec("dualarm.Config", CONFIG),
    "/recorder/stats": TopicSpec("dualarm.RecorderStats", RECORDER_STATS),
}
CAN_TOPIC = re.compile(r"^/can/[A-Za-z0-9_]+/(rx|tx)$")


def topic_spec(topic: str) -> TopicSpec | None:
    """The schema of ``topic``, or None if it is not a recorder topic (``/can/<bus>/rx|tx`` for any bus
    name of letters, digits and underscores)."""
    spec = TOPICS.get(topic)
    if spec is None and CAN_TOPIC.match(topic):
        spec = TopicSpec("dualarm.CanFrame", CAN_FRAME)
    return spec
