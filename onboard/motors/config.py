"""Configuration of the CAN motor layer (TOML section ``[motors]``), validated at load by ``onboard.config``.

Each joint names a drive type (an EDS under ``models/drives/``) and its mechanics (gear, encoder, lead, direction,
zero offset); the master derives every drive-unit value from those and from what the drive reports
(``onboard/motors/units.py``). SI units here (rad, m, s); converted to drive units and CANopen milliseconds only
when written to the drives.

Defaults: the project robot's buses, drive types and drive table as ``models/default.toml`` gives them (two
1 Mbit/s buses, 18 nodes), 200 Hz cycle, the master's own heartbeat as node 127 (CiA 301 node ids are 1..127).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from onboard.config import ConfigError, choice, default_value, load_section, rng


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


def _default_buses() -> dict[str, BusConfig]:
    return {n: load_section(BusConfig, v, f"motors.buses.{n}") for n, v in default_value("motors", "buses").items()}


def _default_drive_types() -> dict[str, DriveTypeConfig]:
    return {n: load_section(DriveTypeConfig, v, f"motors.drive_types.{n}")
            for n, v in default_value("motors", "drive_types").items()}


def _default_nodes() -> dict[str, NodeConfig]:
    """The project robot's drive table, ``[motors.nodes]`` of ``models/default.toml`` (its order is the master's
    joint order)."""
    return {j: load_section(NodeConfig, v, f"motors.nodes.{j}") for j, v in default_value("motors", "nodes").items()}


def default_joint_names() -> tuple[str, ...]:
    """The project robot's driven joints, in the order of its drive table (``models/default.toml``)."""
    return tuple(default_value("motors", "nodes"))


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
        """The fixed joint order of the master's arrays: for the project robot its drive table's order
        (:func:`default_joint_names`) filtered to the configured nodes; for another robot (a node not in it) the
        nodes in the configuration's order."""
        ours = default_joint_names()
        if set(self.nodes) <= set(ours):
            return tuple(j for j in ours if j in self.nodes)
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
        ours = default_joint_names()
        unknown = sorted(set(self.nodes) - set(ours))
        if unknown and set(self.nodes) & set(ours):
            raise ConfigError(f"motors.nodes: unknown joint(s) {', '.join(unknown)}; known: {', '.join(ours)}")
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
