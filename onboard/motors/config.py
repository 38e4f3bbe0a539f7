"""Configuration of the CAN motor layer (TOML section ``[motors]``), validated at load by ``onboard.config``.

Each joint names a drive type (an EDS under ``models/drives/``) and its mechanics (gear, encoder, lead, direction,
zero offset); the master derives every drive-unit value from those and from what the drive reports
(``onboard/motors/units.py``). SI units here (rad, m, s); converted to drive units and CANopen milliseconds only
when written to the drives.

Defaults: two 1 Mbit/s buses, ``arm_long`` (long arm, 7 nodes) and ``arm_short_base`` (short arm, flippers,
tracks; 11 nodes), 200 Hz cycle, the master's own heartbeat as node 127 (CiA 301 node ids are 1..127).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from onboard.config import ConfigError, choice, rng

# The robot's actuated joints (models/dualarm.urdf). The fixed joint order of arrays passed to and returned
# by the
# master is this tuple, filtered to the configured nodes.
JOINT_NAMES: tuple[str, ...] = (
    "long_arm_turret",
    "long_arm_shoulder",
    "long_arm_elbow",
    "long_arm_wrist1",
    "long_arm_wrist2",
    "long_arm_wrist3",
    "long_arm_gripper",
    "short_arm_yaw",
    "short_arm_shoulder",
    "short_arm_elbow",
    "short_arm_wrist1",
    "short_arm_wrist2",
    "short_arm_wrist3",
    "short_arm_gripper",
    "front_flipper",
    "rear_flipper",
    "left_track",
    "right_track",
)

@dataclass(frozen=True)
class BusConfig:
    interface: str = field(default="virtual", metadata=choice("virtual", "socketcan", "udp_multicast"))
    channel: str = "vcan0"
    bitrate: int = field(default=1_000_000, metadata=rng(10_000, 1_000_000))  # classic CAN: at most 1 Mbit/s


@dataclass(frozen=True)
class DriveTypeConfig:
    """A kind of drive: its EDS (relative to ``models/``), whose ``[DeviceInfo]`` vendor, product and revision
    numbers are checked against the drive's 0x1018 before anything is written, and the statusword bit that
    reports its holding brake (manufacturer-specific bits 14/15; -1: the drive does not report it)."""

    eds: str = "drives/gs402.eds"
    brake_status_bit: int = field(default=14, metadata=rng(-1, 15))
    check_revision: bool = True


@dataclass(frozen=True)
class NodeConfig:
    """One joint's drive: wiring, mechanics and what the master configures on it.

    Mechanics: ``gear_ratio`` motor revolutions per joint revolution (per screw revolution for a prismatic
    joint, whose ``lead_m`` is the travel per screw revolution; 0 for revolute joints), ``encoder_counts`` the
    motor encoder's increments per revolution (checked against the drive's 0x608F), ``direction`` +1 when
    motor and joint turn the same way, ``zero_offset_counts`` the multi-turn absolute encoder's raw reading
    with the joint at its zero. ``referencing``: "absolute" (the drive reports 0x2010 = 1 at power-up),
    "homing" (``homing_method`` 0x6098 run on request by ``DriveMaster.home``, with the joint at
    ``home_position``), "none" (velocity-only joints such as tracks).

    Stops and windows, in SI: ``quick_stop_decel`` (rad/s^2, m/s^2) -> 0x6085, ``following_error_window``
    (rad, m) and ``following_error_time_s`` -> 0x6065/0x6066 (CSP only; a CSV drive gets 0xFFFFFFFF = off).
    """

    bus: str = "arm_long"
    node_id: int = field(default=1, metadata=rng(1, 127))
    drive: str = "gs402"
    mode: str = field(default="csp", metadata=choice("csp", "csv"))
    gear_ratio: float = field(default=100.0, metadata=rng(0.01, 10_000.0))
    encoder_counts: int = field(default=131072, metadata=rng(4, 2**31 - 1))
    lead_m: float = field(default=0.0, metadata=rng(0.0, 1.0))
    direction: int = field(default=1, metadata=rng(-1, 1))
    zero_offset_counts: int = field(default=0, metadata=rng(-(2**31), 2**31 - 1))
    referencing: str = field(default="absolute", metadata=choice("absolute", "homing", "none"))
    homing_method: int = field(default=37, metadata=rng(-128, 127))  # 0x6098; 37: on the current position
    home_position: float = 0.0  # rad (m): where the joint is (a reference fixture) when homing runs
    serial_number: int = field(default=0, metadata=rng(0, 2**32 - 1))  # 0: not checked
    # the e-stop's ramp (0x6085): the supervisor's quick-stop deceleration for the arm joints,
    # safety.arm_accel_limit_rad_s2 (8) x safety.quick_stop_accel_scale (6): an e-stop must stop faster than a
    # released deadman (a ramp at 8 rad/s^2), not slower
    quick_stop_decel: float = field(default=48.0, metadata=rng(1e-3, 1e4))
    following_error_window: float = field(default=0.1, metadata=rng(1e-6, 100.0))
    following_error_time_s: float = field(default=0.05, metadata=rng(0.0, 10.0))
    heartbeat_producer_s: float = field(default=0.05, metadata=rng(0.001, 10.0))  # drive's 0x1017
    heartbeat_timeout_s: float = field(default=0.15, metadata=rng(0.002, 30.0))  # master watching the drive
    master_heartbeat_timeout_s: float = field(default=0.15, metadata=rng(0.002, 30.0))  # drive's 0x1016

    @property
    def prismatic(self) -> bool:
        return self.lead_m > 0


def _node(bus: str, node_id: int, gear: float, **kw: object) -> NodeConfig:
    return NodeConfig(bus=bus, node_id=node_id, gear_ratio=gear, **kw)  # type: ignore[arg-type]


def _default_buses() -> dict[str, BusConfig]:
    return {"arm_long": BusConfig(channel="can0"), "arm_short_base": BusConfig(channel="can1")}


def _default_drive_types() -> dict[str, DriveTypeConfig]:
    return {
        "gs402": DriveTypeConfig(eds="drives/gs402.eds"),
        "cx402": DriveTypeConfig(eds="drives/cx402.eds"),
    }


def _default_nodes() -> dict[str, NodeConfig]:
    lo, sb = "arm_long", "arm_short_base"
    grip = {"lead_m": 0.002, "following_error_window": 0.01, "quick_stop_decel": 6.0}   # 1 m/s^2 x 6
    cx = {"drive": "cx402", "encoder_counts": 16384}
    return {
        "long_arm_turret": _node(lo, 1, 160.0, zero_offset_counts=1_204_112),
        "long_arm_shoulder": _node(lo, 2, 160.0, zero_offset_counts=-877_301, direction=-1),
        "long_arm_elbow": _node(lo, 3, 160.0, zero_offset_counts=533_020),
        "long_arm_wrist1": _node(lo, 4, 50.0, zero_offset_counts=61_770),
        "long_arm_wrist2": _node(lo, 5, 50.0, zero_offset_counts=-12_450),
        "long_arm_wrist3": _node(lo, 6, 50.0, zero_offset_counts=99_001),
        "long_arm_gripper": _node(lo, 7, 1.0, zero_offset_counts=4_096, **grip),
        "short_arm_yaw": _node(sb, 1, 100.0, zero_offset_counts=-340_112),
        "short_arm_shoulder": _node(sb, 2, 100.0, zero_offset_counts=720_555),
        "short_arm_elbow": _node(sb, 3, 100.0, zero_offset_counts=-66_000, direction=-1),
        "short_arm_wrist1": _node(sb, 4, 50.0, zero_offset_counts=10_203),
        "short_arm_wrist2": _node(sb, 5, 50.0, zero_offset_counts=-41_000),
        "short_arm_wrist3": _node(sb, 6, 50.0, zero_offset_counts=77_777),
        "short_arm_gripper": _node(sb, 7, 1.0, zero_offset_counts=-2_048, **grip),
        "front_flipper": _node(sb, 8, 160.0, zero_offset_counts=88_000, quick_stop_decel=24.0, **cx),  # 4 x 6
        "rear_flipper": _node(sb, 9, 160.0, zero_offset_counts=-123_000, direction=-1, quick_stop_decel=24.0, **cx),
        "left_track": _node(sb, 10, 15.0, mode="csv", referencing="none", quick_stop_decel=20.0, **cx),
        "right_track": _node(sb, 11, 15.0, mode="csv", referencing="none", quick_stop_decel=20.0,
                             direction=-1, **cx),
    }


@dataclass(frozen=True)
class MotorsConfig:
    buses: dict[str, BusConfig] = field(default_factory=_default_buses)
    nodes: dict[str, NodeConfig] = field(default_factory=_default_nodes)
    drive_types: dict[str, DriveTypeConfig] = field(default_factory=_default_drive_types)
    cycle_hz: float = field(default=200.0, metadata=rng(10.0, 1000.0))
    master_node_id: int = field(
        default=127, metadata=rng(1, 127)
    )  # COB-ID of the master heartbeat: 0x700 + id
    master_heartbeat_s: float = field(default=0.05, metadata=rng(0.001, 10.0))
    max_bus_load: float = field(default=0.70, metadata=rng(0.05, 0.70))  # worst-case fraction, refused above
    sdo_timeout_s: float = field(default=0.2, metadata=rng(0.005, 5.0))
    bring_up_timeout_s: float = field(default=3.0, metadata=rng(0.05, 60.0))
    # no TPDO from a node for this many cycles in a row -> fault (stale feedback)
    pdo_timeout_cycles: int = field(default=20, metadata=rng(1, 10_000))
    # who produces SYNC: "loop" (cycle() sends it after the RPDOs), "kernel" (python-can send_periodic, the
    # SocketCAN broadcast manager), "auto" (kernel on socketcan, loop elsewhere)
    sync_source: str = field(default="auto", metadata=choice("auto", "loop", "kernel"))
    # shutdown(): clear each drive's heartbeat consumer (0x1016) and leave it PRE-OPERATIONAL, brake applied
    clear_consumer_on_shutdown: bool = True

    @property
    def cycle_period_s(self) -> float:
        return 1.0 / self.cycle_hz

    @property
    def joint_names(self) -> tuple[str, ...]:
        """The fixed joint order of the master's arrays: for our robot :data:`JOINT_NAMES` filtered to the
        configured nodes; for another robot (a node not in it) the nodes in the configuration's order."""
        if set(self.nodes) <= set(JOINT_NAMES):
            return tuple(j for j in JOINT_NAMES if j in self.nodes)
        return tuple(self.nodes)

    def with_channels(self, channels: dict[str, str] | str) -> MotorsConfig:
        """A copy with other bus channels: a mapping bus -> channel, or a prefix giving ``<prefix>-<bus>``
        (tests use a unique prefix per test so parallel virtual buses never cross-talk)."""
        if isinstance(channels, str):
            channels = {name: f"{channels}-{name}" for name in self.buses}
        buses = {n: dataclasses.replace(b, channel=channels.get(n, b.channel)) for n, b in self.buses.items()}
        return dataclasses.replace(self, buses=buses)

    def validate(self) -> None:
        if not self.buses:
            raise ConfigError("motors.buses: at least one bus is needed")
        if not self.nodes:
            raise ConfigError("motors.nodes: at least one node is needed")
        # our robot's joints, when the nodes are ours (another robot's are checked against its URDF on loading,
        # onboard/service/config.py)
        unknown = sorted(set(self.nodes) - set(JOINT_NAMES))
        if unknown and set(self.nodes) & set(JOINT_NAMES):
            raise ConfigError(
                f"motors.nodes: unknown joint(s) {', '.join(unknown)}; known: {', '.join(JOINT_NAMES)}"
            )
        seen: dict[tuple[str, int], str] = {}
        for joint, n in self.nodes.items():
            where = f"motors.nodes.{joint}"
            if n.bus not in self.buses:
                raise ConfigError(
                    f"{where}.bus = {n.bus!r}: no such bus; configured: {', '.join(self.buses)}"
                )
            if n.node_id == self.master_node_id:
                raise ConfigError(f"{where}.node_id = {n.node_id}: taken by motors.master_node_id")
            other = seen.get((n.bus, n.node_id))
            if other is not None:
                raise ConfigError(f"{where}.node_id = {n.node_id}: already used by {other} on bus {n.bus}")
            seen[(n.bus, n.node_id)] = joint
            if n.drive not in self.drive_types:
                raise ConfigError(
                    f"{where}.drive = {n.drive!r}: no such drive type; configured: {', '.join(self.drive_types)}"
                )
            if n.direction not in (-1, 1):
                raise ConfigError(f"{where}.direction = {n.direction}: must be 1 or -1")
            if n.mode == "csv" and n.referencing == "homing":
                raise ConfigError(f"{where}: a CSV (velocity) joint is not referenced by homing")
            if n.heartbeat_timeout_s <= n.heartbeat_producer_s:
                raise ConfigError(
                    f"{where}.heartbeat_timeout_s must exceed heartbeat_producer_s "
                    f"({n.heartbeat_timeout_s} <= {n.heartbeat_producer_s})"
                )
            if n.master_heartbeat_timeout_s <= self.master_heartbeat_s:
                raise ConfigError(
                    f"{where}.master_heartbeat_timeout_s must exceed motors.master_heartbeat_s "
                    f"({n.master_heartbeat_timeout_s} <= {self.master_heartbeat_s})"
                )
            if n.master_heartbeat_timeout_s <= self.cycle_period_s:
                raise ConfigError(
                    f"{where}.master_heartbeat_timeout_s must exceed one cycle "
                    f"({n.master_heartbeat_timeout_s} <= {self.cycle_period_s})"
                )
            if round(n.heartbeat_producer_s * 1000) < 1 or round(n.master_heartbeat_timeout_s * 1000) < 1:
                raise ConfigError(
                    f"{where}: heartbeat times are sent to the drive in whole ms; use >= 0.001 s"
                )
        channels = [(b.interface, b.channel) for b in self.buses.values()]
        if len(set(channels)) != len(channels):
            raise ConfigError("motors.buses: two buses share one interface and channel")
        from onboard.motors.bus_load import check_bus_load  # late import: bus_load imports this module

        check_bus_load(self)
