"""What the HUD shows, folded from the messages the robot sends (pure: no pygame, no sockets).

Link quality: ``loss`` from sequence gaps of the robot's messages; ``rtt_ms`` from TIMESYNC round trips
(https://mavlink.io/en/services/timesync.html: we send tc1 = 0, ts1 = our time; the reply echoes ts1).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

from onboard.link.modes import MODE_NAMES
from onboard.link.telemetry import (
    CAN_STATES,
    ITEM_ARM,
    ITEM_JOINT,
    ITEM_PRESET,
    JOINT_NAMES,
    PLANNER_STATES,
    WALL_NAMES,
)


def _safety_code_bits() -> tuple[tuple[int, str], ...]:
    """(bit, name) of every DUALARM_SAFETY_CODE, from the dialect XML (the single source)."""
    from onboard.link.dialect_loader import load_dialect

    enum = load_dialect().enums["DUALARM_SAFETY_CODE"]
    return tuple(sorted((int(v), e.name.removeprefix("DUALARM_SAFETY_CODE_")) for v, e in enum.items()
                        if e.name.startswith("DUALARM_SAFETY_CODE_") and not e.name.endswith("_ENUM_END")))


SAFETY_CODE_BITS = _safety_code_bits()
SEVERITY_NAMES = ("EMERG", "ALERT", "CRIT", "ERROR", "WARN", "NOTICE", "INFO", "DEBUG")


@dataclass
class HudState:
    robot_sysid: int = 1
    # from the robot
    heartbeat_s: float = -math.inf
    armed: bool = False
    mode: int = 0
    system_status: int = 0
    selected_arm: int = 0
    active_codes: int = 0
    walls: tuple[int, int] = (0, 0)
    min_distance_m: tuple[float, float] = (math.nan, math.nan)
    threshold_m: float = math.nan
    min_pair: str = ""
    collision_state: tuple[int, int] = (0, 0)
    watchdog_ok: bool = False
    input_age_s: float = math.inf
    estop: bool = False
    deadman: bool = False
    planner_state: int = 0
    planner_progress: float = 0.0
    planner_preset: int = 0
    can_state: int = 0
    can_bus_load: float = 0.0
    can_nodes_ok: int = 0
    can_nodes_expected: int = 0
    can_error_frames: int = 0
    unreferenced: tuple[str, ...] = ()   # joints without a position reference (home them: DUALARM_CMD_HOME)
    joints: dict[str, float] = field(default_factory=dict)
    # the vehicle's structure, from its DUALARM_ROBOT_INFO items (index -> name; count of each kind)
    info_arms: dict[int, str] = field(default_factory=dict)
    info_joints: dict[int, str] = field(default_factory=dict)
    info_presets: dict[tuple[int, int], str] = field(default_factory=dict)   # (arm, index) -> name
    info_counts: dict[object, int] = field(default_factory=dict)   # ITEM_ARM, ITEM_JOINT, (ITEM_PRESET, arm)
    tools_m: tuple[tuple[float, float, float], ...] = ()   # every arm's tool (the first two also below)
    walls_all: tuple[int, ...] = ()                         # every arm's wall bits (the first two: walls)
    min_distance_all_m: tuple[float, ...] = ()
    collision_state_all: tuple[int, ...] = ()              # every arm's (the first two: collision_state)
    long_tool_m: tuple[float, float, float] = (math.nan,) * 3
    short_tool_m: tuple[float, float, float] = (math.nan,) * 3
    statustext: deque = field(default_factory=lambda: deque(maxlen=8))
    _text_id: int = 0   # the id of the chunked STATUSTEXT the last line is (0: none): its next chunks join it
    # link
    received: int = 0
    lost: int = 0
    rtt_ms: float = math.nan
    robot_rx_loss: float = 0.0        # the robot's own measure of what it lost from us (SYS_STATUS)
    robot_rx_errors: int = 0
    last_seq: int | None = None
    # what we send (filled by the app)
    sticks: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    buttons: int = 0
    input_source: str = "none"
    last_command: str = ""

    def _complete(self, key: object, have: dict) -> bool:
        n = self.info_counts.get(key)
        return n is not None and len(have) >= n

    @property
    def names_known(self) -> bool:
        """The vehicle has named all its arms, joints and every arm's presets (DUALARM_ROBOT_INFO)."""
        if not (self._complete(ITEM_ARM, self.info_arms) and self._complete(ITEM_JOINT, self.info_joints)):
            return False
        return all(self._complete((ITEM_PRESET, a), {i: n for (b, i), n in self.info_presets.items() if b == a})
                   for a in range(self.info_counts[ITEM_ARM]))

    @property
    def arm_names(self) -> tuple[str, ...]:
        """The vehicle's arms (DUALARM_ARM order) once it has named them all; until then the project robot's."""
        if self._complete(ITEM_ARM, self.info_arms):
            return tuple(self.info_arms[i] for i in range(self.info_counts[ITEM_ARM]))
        return ("long_arm", "short_arm")

    @property
    def joint_names(self) -> tuple[str, ...]:
        """The vehicle's joint list (DUALARM_JOINT_STATE slots) once it has named every joint; until then (or
        from a vehicle that does not send DUALARM_ROBOT_INFO) the project robot's 18."""
        if self._complete(ITEM_JOINT, self.info_joints):
            return tuple(self.info_joints[i] for i in range(self.info_counts[ITEM_JOINT]))
        return JOINT_NAMES

    def preset_names(self, arm: int) -> tuple[str, ...]:
        """Arm ``arm``'s presets (the DUALARM_CMD_PRESET_SWITCH numbers) once named; until then ours."""
        mine = {i: n for (a, i), n in self.info_presets.items() if a == arm}
        if self._complete((ITEM_PRESET, arm), mine):
            return tuple(mine[i] for i in range(self.info_counts[(ITEM_PRESET, arm)]))
        return ("folded", "extended")

    @property
    def loss(self) -> float:
        total = self.received + self.lost
        return self.lost / total if total else 0.0

    def codes(self) -> list[str]:
        return [name for bit, name in SAFETY_CODE_BITS if self.active_codes & bit]

    def wall_names(self, arm: int) -> list[str]:
        """The walls arm ``arm`` (its index in the vehicle's list, 0 to 3) touches."""
        bits = self.walls_all[arm] if arm < len(self.walls_all) else (self.walls[arm] if arm < 2 else 0)
        return [w for i, w in enumerate(WALL_NAMES) if bits >> i & 1]

    @property
    def mode_name(self) -> str:
        return MODE_NAMES.get(self.mode, str(self.mode))

    @property
    def planner_name(self) -> str:
        return PLANNER_STATES[self.planner_state] if self.planner_state < len(PLANNER_STATES) else "?"

    @property
    def can_name(self) -> str:
        return CAN_STATES[self.can_state] if self.can_state < len(CAN_STATES) else "?"

    def update(self, msg: object, now_s: float) -> None:
        if msg.get_srcSystem() != self.robot_sysid:
            return
        seq = msg.get_seq()
        if self.last_seq is not None:
            gap = (seq - self.last_seq - 1) % 256
            if gap < 128:
                self.lost += gap
        self.last_seq = seq
        self.received += 1
        t = msg.get_type()
        if t == "HEARTBEAT":
            self.heartbeat_s = now_s
            self.armed = bool(msg.base_mode & 128)
            self.mode = int(msg.custom_mode)
            self.system_status = int(msg.system_status)
        elif t == "DUALARM_SAFETY_STATUS":
            self.active_codes = int(msg.active_codes)
            self.walls = tuple(msg.wall_contacts)
            self.min_distance_m = tuple(msg.min_distance_m)
            self.threshold_m = float(msg.threshold_m)
            self.min_pair = str(msg.min_pair)
            self.collision_state = tuple(msg.collision_state)
            self.watchdog_ok = bool(msg.watchdog_ok)
            self.input_age_s = float(msg.input_age_s)
            self.estop = bool(msg.estop)
            self.deadman = bool(msg.deadman)
            n = len(self.arm_names)   # arms three and four: MAVLink 2 extensions (absent from old senders)
            self.walls_all = (*self.walls, *tuple(getattr(msg, "wall_contacts34", None) or (0, 0)))[:n]
            self.min_distance_all_m = (*self.min_distance_m,
                                       *tuple(getattr(msg, "min_distance34_m", None) or (math.nan,) * 2))[:n]
            self.collision_state_all = (*self.collision_state,
                                        *tuple(getattr(msg, "collision_state34", None) or (0, 0)))[:n]
        elif t == "DUALARM_SYSTEM_STATUS":
            self.planner_state = int(msg.planner_state)
            self.planner_progress = float(msg.planner_progress)
            self.planner_preset = int(msg.planner_preset)
            self.can_state = int(msg.can_state)
            self.can_bus_load = float(msg.can_bus_load)
            self.can_nodes_ok = bin(int(msg.can_nodes_ok_mask)).count("1")
            self.can_nodes_expected = int(msg.can_nodes_expected)
            self.can_error_frames = int(msg.can_error_frames)
            mask = int(getattr(msg, "can_joints_unreferenced_mask", 0) or 0)   # a MAVLink 2 extension field
            self.unreferenced = tuple(n for i, n in enumerate(self.joint_names) if mask >> i & 1)
        elif t == "DUALARM_TOOL_STATE":
            self.long_tool_m = tuple(msg.long_tool_m)
            self.short_tool_m = tuple(msg.short_tool_m)
            more = [tuple(getattr(msg, f, None) or (math.nan,) * 3) for f in ("tool3_m", "tool4_m")]
            self.tools_m = (self.long_tool_m, self.short_tool_m, *more)[:len(self.arm_names)]
            self.selected_arm = int(msg.selected_arm)
        elif t == "DUALARM_JOINT_STATE":   # 18 slots from first_index (MAVLink 2 extensions; 0 from old senders)
            names = self.joint_names
            first = int(getattr(msg, "first_index", 0) or 0)
            count = int(getattr(msg, "joint_count", 0) or 0) or len(names)
            if first == 0:
                self.joints = {}
            for k, value in enumerate(msg.position):
                i = first + k
                if i < min(count, len(names)):
                    self.joints[names[i]] = value
        elif t == "DUALARM_ROBOT_INFO":
            item, index, count, name = int(msg.item), int(msg.index), int(msg.count), str(msg.name)
            if item == ITEM_ARM:
                self.info_arms[index] = name
                self.info_counts[ITEM_ARM] = count
            elif item == ITEM_JOINT:
                self.info_joints[index] = name
                self.info_counts[ITEM_JOINT] = count
            elif item == ITEM_PRESET:
                self.info_presets[(int(msg.arm), index)] = name
                self.info_counts[(ITEM_PRESET, int(msg.arm))] = count
        elif t == "SYS_STATUS":
            self.robot_rx_loss = int(msg.drop_rate_comm) / 10000.0
            self.robot_rx_errors = int(msg.errors_comm)
        elif t == "STATUSTEXT":
            sev = SEVERITY_NAMES[msg.severity] if msg.severity < len(SEVERITY_NAMES) else str(msg.severity)
            # a text longer than 50 characters comes in chunks sharing a non-zero id (MAVLink 2), one after the
            # other: shown as one line
            tid = int(getattr(msg, "id", 0) or 0)
            if tid and tid == self._text_id and int(getattr(msg, "chunk_seq", 0)) > 0 and self.statustext:
                self.statustext[-1] += msg.text
            else:
                self.statustext.append(f"{sev}: {msg.text}")
            self._text_id = tid
