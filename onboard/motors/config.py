"""Configuration of the CAN motor layer (TOML section ``[motors]``), validated at load by ``onboard.config``.

Units: ``counts_per_unit`` is encoder counts per radian (revolute/continuous joints: encoder resolution x gear
ratio / 2 pi) or per metre (prismatic grippers: counts per revolution / lead). ``following_error_bound`` is in
the joint's unit (rad or m) for CSP nodes and in rad/s for CSV nodes. Times are in seconds here and
converted to
the CANopen milliseconds only when written to the drives (0x1016, 0x1017).

Defaults: two 1 Mbit/s buses, ``arm_long`` (long arm, 7 nodes) and ``arm_short_base`` (short arm, flippers,
tracks; 11 nodes), 200 Hz cycle, the master's own heartbeat as node 127 (CiA 301 node ids are 1..127).
"""

from __future__ import annotations

import dataclasses
import math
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

_ENCODER_COUNTS_PER_REV = 2**17  # 17-bit absolute encoder on the motor shaft


def _counts_per_rad(gear_ratio: float) -> float:
    return _ENCODER_COUNTS_PER_REV * gear_ratio / (2.0 * math.pi)


_GRIPPER_COUNTS_PER_M = 4096 / 0.002  # 4096-count encoder on a 2 mm lead screw


@dataclass(frozen=True)
class BusConfig:
    interface: str = field(default="virtual", metadata=choice("virtual", "socketcan"))
    channel: str = "vcan0"
    bitrate: int = field(default=1_000_000, metadata=rng(10_000, 1_000_000))  # classic CAN: at most 1 Mbit/s


@dataclass(frozen=True)
class NodeConfig:
    bus: str = "arm_long"
    node_id: int = field(default=1, metadata=rng(1, 127))
    counts_per_unit: float = field(default=_counts_per_rad(100.0), metadata=rng(1.0, 1e9))
    mode: str = field(default="csp", metadata=choice("csp", "csv"))
    # |target - actual| beyond this for longer than following_error_time_s is a fault (cf. CiA 402
    # 0x6065/0x6066)
    following_error_bound: float = field(default=0.1, metadata=rng(1e-6, 100.0))
    following_error_time_s: float = field(default=0.05, metadata=rng(0.0, 10.0))
    heartbeat_producer_s: float = field(default=0.05, metadata=rng(0.001, 10.0))  # drive's 0x1017
    heartbeat_timeout_s: float = field(default=0.15, metadata=rng(0.002, 30.0))  # master watching the drive
    master_heartbeat_timeout_s: float = field(default=0.15, metadata=rng(0.002, 30.0))  # drive's 0x1016


def _node(bus: str, node_id: int, counts: float, mode: str = "csp", bound: float = 0.1) -> NodeConfig:
    return NodeConfig(
        bus=bus, node_id=node_id, counts_per_unit=counts, mode=mode, following_error_bound=bound
    )


def _default_buses() -> dict[str, BusConfig]:
    return {"arm_long": BusConfig(channel="can0"), "arm_short_base": BusConfig(channel="can1")}


def _default_nodes() -> dict[str, NodeConfig]:
    big, small, wrist = _counts_per_rad(160.0), _counts_per_rad(100.0), _counts_per_rad(50.0)
    lo, sb = "arm_long", "arm_short_base"
    return {
        "long_arm_turret": _node(lo, 1, big),
        "long_arm_shoulder": _node(lo, 2, big),
        "long_arm_elbow": _node(lo, 3, big),
        "long_arm_wrist1": _node(lo, 4, wrist),
        "long_arm_wrist2": _node(lo, 5, wrist),
        "long_arm_wrist3": _node(lo, 6, wrist),
        "long_arm_gripper": _node(lo, 7, _GRIPPER_COUNTS_PER_M, bound=0.01),
        "short_arm_yaw": _node(sb, 1, small),
        "short_arm_shoulder": _node(sb, 2, small),
        "short_arm_elbow": _node(sb, 3, small),
        "short_arm_wrist1": _node(sb, 4, wrist),
        "short_arm_wrist2": _node(sb, 5, wrist),
        "short_arm_wrist3": _node(sb, 6, wrist),
        "short_arm_gripper": _node(sb, 7, _GRIPPER_COUNTS_PER_M, bound=0.01),
        "front_flipper": _node(sb, 8, big),
        "rear_flipper": _node(sb, 9, big),
        "left_track": _node(sb, 10, _counts_per_rad(30.0), mode="csv", bound=5.0),
        "right_track": _node(sb, 11, _counts_per_rad(30.0), mode="csv", bound=5.0),
    }


@dataclass(frozen=True)
class MotorsConfig:
    buses: dict[str, BusConfig] = field(default_factory=_default_buses)
    nodes: dict[str, NodeConfig] = field(default_factory=_default_nodes)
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

    @property
    def cycle_period_s(self) -> float:
        return 1.0 / self.cycle_hz

    @property
    def joint_names(self) -> tuple[str, ...]:
        """The fixed joint order of the master's arrays: :data:`JOINT_NAMES` filtered to the configured
        nodes."""
        return tuple(j for j in JOINT_NAMES if j in self.nodes)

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
        unknown = sorted(set(self.nodes) - set(JOINT_NAMES))
        if unknown:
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
