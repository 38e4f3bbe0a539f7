"""What the service reports each telemetry period, and its encoding as MAVLink messages.

The service fills a :class:`TelemetrySnapshot` (any rate; the endpoint keeps the latest and sends it at
``telemetry_rate_hz``). Encoding: standard ``SYS_STATUS`` (MOTOR_OUTPUTS = CAN drives, RC_RECEIVER = operator
input; ``drop_rate_comm`` / ``errors_comm`` = the link's own receive figures) and the project dialect messages
DUALARM_JOINT_STATE, DUALARM_TOOL_STATE, DUALARM_SAFETY_STATUS and DUALARM_SYSTEM_STATUS
(dialect/dualarm.xml).

The robot's structure is the vehicle's to say: :class:`RobotInfo` (its arms, its joint list, each arm's
presets), sent as DUALARM_ROBOT_INFO items. The joint list orders DUALARM_JOINT_STATE (18 slots a message:
a robot with more joints sends one message per 18, ``first_index`` saying where each starts) and the bits of
the joint masks; a ground station that has not heard the items yet (or a vehicle without them) assumes
:data:`JOINT_NAMES`, the project robot's list.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

from onboard.config import default_value

# the project robot's joints in its drive table's order (models/default.toml [motors.nodes]): the joint list of a
# vehicle that has not named its own
JOINT_NAMES: tuple[str, ...] = tuple(default_value("motors", "nodes"))
WALL_NAMES = ("x_min", "x_max", "y_min", "y_max", "z_min", "z_max")       # bit order of DUALARM_WALL
PLANNER_STATES = ("idle", "planning", "moving", "succeeded", "failed")   # DUALARM_PLANNER_STATE
CAN_STATES = ("ok", "degraded", "fault", "offline")                      # DUALARM_CAN_STATE
OTHER_CODE_BIT = 1 << 31
JOINT_SLOTS = 18                                                         # DUALARM_JOINT_STATE.position
NO_ARM = 255                                                             # DUALARM_ROBOT_INFO.arm: none
ITEM_ARM, ITEM_JOINT, ITEM_PRESET = 0, 1, 2                              # DUALARM_ROBOT_ITEM
NAME_CHARS = 32                                                          # DUALARM_ROBOT_INFO.name
MASK_BITS = 32                                                           # the joint masks are uint32


@dataclass(frozen=True)
class RobotInfo:
    """The vehicle's structure as the link reports it: arm names (the DUALARM_ARM numbers), the joint list
    (the DUALARM_JOINT_STATE slots) with each joint's arm (index, ``NO_ARM`` for none), each arm's presets in
    order (the DUALARM_CMD_PRESET_SWITCH numbers)."""

    arms: tuple[str, ...]
    joints: tuple[str, ...]
    joint_arms: tuple[int, ...]
    presets: tuple[tuple[str, ...], ...]      # per arm

    def __post_init__(self) -> None:
        if len(self.joint_arms) != len(self.joints) or len(self.presets) != len(self.arms):
            raise ValueError("RobotInfo: one arm index per joint and one preset list per arm")
        if not 1 <= len(self.arms) <= 4 or len(self.joints) > MASK_BITS:
            raise ValueError(f"RobotInfo: {len(self.arms)} arms (1-4), {len(self.joints)} joints (at most "
                             f"{MASK_BITS}, the bits of the joint masks)")
        long_names = [n for n in (*self.arms, *self.joints, *(p for ps in self.presets for p in ps))
                      if len(n.encode()) > NAME_CHARS]
        if long_names:
            raise ValueError(f"RobotInfo: names longer than {NAME_CHARS} bytes: {', '.join(long_names)}")

    def items(self) -> list[tuple[int, int, int, int, str]]:
        """(item, index, count, arm, name) of every DUALARM_ROBOT_INFO message, arms first."""
        out = [(ITEM_ARM, i, len(self.arms), NO_ARM, a) for i, a in enumerate(self.arms)]
        out += [(ITEM_JOINT, i, len(self.joints), self.joint_arms[i], j) for i, j in enumerate(self.joints)]
        for a, names in enumerate(self.presets):
            out += [(ITEM_PRESET, i, len(names), a, p) for i, p in enumerate(names)]
        return out


def robot_info_message(dialect: object, item: tuple[int, int, int, int, str]) -> object:
    kind, index, count, arm, name = item
    return dialect.MAVLink_dualarm_robot_info_message(kind, index, count, arm, name.encode()[:NAME_CHARS])


@dataclass(frozen=True)
class ArmTelemetry:
    """An arm beyond the first two (whose fields are the messages' original ones)."""

    tool_m: Sequence[float] = (math.nan, math.nan, math.nan)
    walls: frozenset[str] = frozenset()
    min_distance_m: float = math.nan
    collision_state: int = 0


@dataclass(frozen=True)
class TelemetrySnapshot:
    joint_names: tuple[str, ...] = JOINT_NAMES                             # the vehicle's joint list (RobotInfo)
    joint_positions: Mapping[str, float] = field(default_factory=dict)     # rad / m, by joint name
    joint_velocities: Mapping[str, float] = field(default_factory=dict)    # rad/s / m/s
    long_tool_m: Sequence[float] = (math.nan, math.nan, math.nan)          # in the root frame
    short_tool_m: Sequence[float] = (math.nan, math.nan, math.nan)
    selected_arm: int = 0                                                  # 0 long, 1 short
    mode: int = 0                                                          # onboard.link.modes
    active_codes: tuple[str, ...] = ()                                     # safety code names
    long_walls: frozenset[str] = frozenset()                               # subset of WALL_NAMES
    short_walls: frozenset[str] = frozenset()
    min_distance_m: tuple[float, float] = (math.nan, math.nan)             # long arm, short arm
    min_pair: str = ""                                                     # "linkA|linkB"
    threshold_m: float = math.nan
    collision_state: tuple[int, int] = (0, 0)                              # 0 normal, 1 limited, 2 input
    watchdog_ok: bool = False
    input_age_s: float = math.inf
    estop: bool = False
    deadman: bool = False
    planner_state: str = "idle"                                            # PLANNER_STATES
    planner_progress: float = 0.0                                          # 0..1
    planner_preset: int = 0
    planner_arm: int = 0
    can_state: str = "ok"                                                  # CAN_STATES
    can_bus_load: float = 0.0                                              # 0..1
    can_error_frames: int = 0
    can_emcy_count: int = 0
    can_nodes_ok_mask: int = 0
    can_nodes_expected: int = 0
    unreferenced_joints: frozenset[str] = frozenset()                      # no position reference (joint_names)
    cpu_load: float = 0.0                                                  # 0..1 of the control loop budget
    more_arms: tuple[ArmTelemetry, ...] = ()                               # the third and fourth arm, if any


def code_bits(dialect: object, codes: Sequence[str]) -> tuple[int, list[str]]:
    """Bitmask of DUALARM_SAFETY_CODE for code names (case-insensitive); unknown names set OTHER and are
    returned so they can be spelled out in STATUSTEXT."""
    bits, unknown = 0, []
    for code in codes:
        value = getattr(dialect, f"DUALARM_SAFETY_CODE_{code.upper()}", None)
        if value is None:
            bits |= OTHER_CODE_BIT
            unknown.append(code)
        else:
            bits |= int(value)
    return bits, unknown


def code_names(dialect: object, bits: int) -> list[str]:
    names = []
    for value, entry in dialect.enums["DUALARM_SAFETY_CODE"].items():
        if value and bits & value == value and entry.name.startswith("DUALARM_SAFETY_CODE_"):
            names.append(entry.name.removeprefix("DUALARM_SAFETY_CODE_"))
    return names


def wall_bits(walls: frozenset[str]) -> int:
    return sum(1 << i for i, w in enumerate(WALL_NAMES) if w in walls)


def _f(v: float) -> float:
    return float(v) if v is not None else math.nan


def _u(v: int, hi: int) -> int:
    return max(0, min(hi, int(v)))


def encode_snapshot(dialect: object, s: TelemetrySnapshot, time_boot_ms: int, drop_rate_comm: int,
                    errors_comm: int) -> list[object]:
    d = dialect
    t = time_boot_ms & 0xFFFFFFFF
    names = tuple(s.joint_names)
    codes, _ = code_bits(d, s.active_codes)
    motors = d.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    rc = d.MAV_SYS_STATUS_SENSOR_RC_RECEIVER
    healthy = (motors if s.can_state == "ok" else 0) | (rc if s.watchdog_ok else 0)
    sys_status = d.MAVLink_sys_status_message(
        motors | rc, motors | rc, healthy, _u(s.cpu_load * 1000, 1000), 0xFFFF, -1, -1,
        _u(drop_rate_comm, 10000), _u(errors_comm, 0xFFFF), 0, 0, 0, 0)
    joints = []
    for first in range(0, max(len(names), 1), JOINT_SLOTS):   # one message per 18 joints, NaN-padded
        page = names[first:first + JOINT_SLOTS]
        pad = [math.nan] * (JOINT_SLOTS - len(page))
        joints.append(d.MAVLink_dualarm_joint_state_message(
            t, [_f(s.joint_positions.get(n, math.nan)) for n in page] + pad,
            [_f(s.joint_velocities.get(n, math.nan)) for n in page] + pad, first, len(names)))
    more = (list(s.more_arms) + [ArmTelemetry(), ArmTelemetry()])[:2]   # arms 3 and 4 (MAVLink 2 extensions)
    tools = d.MAVLink_dualarm_tool_state_message(t, [_f(v) for v in s.long_tool_m],
                                                 [_f(v) for v in s.short_tool_m], _u(s.selected_arm, 3),
                                                 [_f(v) for v in more[0].tool_m], [_f(v) for v in more[1].tool_m])
    safety = d.MAVLink_dualarm_safety_status_message(
        t, codes, [_f(v) for v in s.min_distance_m], _f(s.threshold_m),
        min(_f(s.input_age_s), 1e9), [wall_bits(s.long_walls), wall_bits(s.short_walls)],
        [_u(v, 2) for v in s.collision_state], int(bool(s.watchdog_ok)), int(bool(s.estop)),
        int(bool(s.deadman)), s.min_pair.encode("ascii", "replace")[:40],
        [_f(a.min_distance_m) for a in more], [wall_bits(a.walls) for a in more],
        [_u(a.collision_state, 2) for a in more])
    planner_state = PLANNER_STATES.index(s.planner_state) if s.planner_state in PLANNER_STATES else 0
    can_state = CAN_STATES.index(s.can_state) if s.can_state in CAN_STATES else 3
    system = d.MAVLink_dualarm_system_status_message(
        t, min(max(_f(s.planner_progress), 0.0), 1.0), _f(s.can_bus_load), _u(s.can_error_frames, 2**32 - 1),
        _u(s.can_emcy_count, 2**32 - 1), _u(s.can_nodes_ok_mask, 2**32 - 1), _u(s.can_nodes_expected, 255),
        can_state, planner_state, _u(s.planner_preset, 255), _u(s.planner_arm, 2),
        sum(1 << i for i, n in enumerate(names[:MASK_BITS]) if n in s.unreferenced_joints))
    return [sys_status, *joints, tools, safety, system]
