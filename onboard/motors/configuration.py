"""The bring-up script of one drive, generated from its EDS and the joint's configuration (no bus here).

Order (each phase only after the one before succeeded):

1. :func:`identity_checks`: 0x1000 device type and 0x1018 vendor, product, revision (serial where configured)
   against the EDS, before anything is written, so a swapped cable or a wrong node id stops here;
2. :func:`reads_before_plan`: what the plan depends on: the encoder resolution 0x608F, the rated torque 0x6076,
   the velocity unit 0x60A9 where it cannot be set, the PDO COB-IDs (to keep bit 30), the referenced flag;
3. :func:`plan`: the writes, each read back by the executor. Units first (0x6091/0x6092/0x60A9 where the
   drive has them), then timing (0x60C2, 0x1006), stopping (0x605A = 2: quick stop on the 0x6085 ramp, then
   SWITCH ON DISABLED with the brake applied; 0x605B/0x605C = 1: disable after the 0x6084 ramp; 0x605E = 2:
   fault reaction on the quick stop ramp), limits (0x607D from the URDF, 0x6072 from the URDF effort, 0x6080
   from the URDF velocity), the following-error window 0x6065/0x6066, heartbeats (0x1017 producer, 0x1016
   consumer of the master with 0x6007 = 3: quick stop when it stops), the mode 0x6060, and the PDOs by the
   CiA 301 7.2.2.2 mapping procedure (invalidate, transmission type 1, mapping, validate; bit 30 kept).

:class:`DriveUnits` are computed from the values the drive holds once the plan's writes are read back, so
every SI <-> drive conversion uses what the drive was verified to hold.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import canopen

from onboard.motors import pdo
from onboard.motors.config import MotorsConfig, NodeConfig
from onboard.motors.units import CENTI_RPM, DriveUnits, feed_per_rev, gear_fraction, joint_rev_per_unit
from onboard.motors.urdf_limits import UrdfLimit

QUICK_STOP_OPTION = 2  # slow down on the quick stop ramp (0x6085), then SWITCH ON DISABLED, brake applied
SHUTDOWN_OPTION = 1  # shutdown / disable operation: slow down on the 0x6084 ramp, brake, then disable
FAULT_REACTION_OPTION = 2  # fault reaction: slow down on the quick stop ramp
ABORT_CONNECTION_OPTION = 3  # 0x6007: quick stop when the master's heartbeat stops
PROFILE_DECEL_FRACTION = 0.25  # 0x6084 (disable, shutdown) = this x the quick stop deceleration
SPEED_LIMIT_MARGIN = 1.1  # 0x6080 = URDF velocity x gear x this
FE_OFF = 0xFFFFFFFF  # 0x6065 value that switches the following-error monitoring off (CSV drives)
NO_RTR = 1 << 30
INVALID = 1 << 31


@dataclass(frozen=True)
class Step:
    """One SDO write (read back after), or with ``expect`` set, a read compared with an expected value."""

    index: int
    sub: int
    value: int
    why: str

    @property
    def key(self) -> str:
        return f"0x{self.index:04X}:{self.sub:02X}"


@dataclass(frozen=True)
class Check:
    index: int
    sub: int
    expected: int | None  # None: read for the report only
    what: str


def identity_checks(od: canopen.ObjectDictionary, node: NodeConfig, check_revision: bool) -> list[Check]:
    info = od.device_information
    checks = [
        Check(0x1000, 0, int(od[0x1000].default), "device type"),
        Check(0x1018, 1, info.vendor_number, f"vendor id ({info.vendor_name})"),
        Check(0x1018, 2, info.product_number, f"product code ({info.product_name})"),
        Check(0x1018, 3, info.revision_number if check_revision else None, "revision number"),
        Check(0x1018, 4, node.serial_number or None, "serial number"),
    ]
    return checks


def reads_before_plan(od: canopen.ObjectDictionary) -> list[tuple[int, int]]:
    keys = [(0x608F, 1), (0x608F, 2), (0x6076, 0), (0x60A9, 0)]
    keys += [(0x1400 + n, 1) for n in range(4)] + [(0x1800 + n, 1) for n in range(4)]
    if 0x2010 in od:
        keys.append((0x2010, 0))
    return keys


def has_factor_group(od: canopen.ObjectDictionary) -> bool:
    return 0x6091 in od and 0x6092 in od and od[0x6092][1].writable


def velocity_unit_writable(od: canopen.ObjectDictionary) -> bool:
    return 0x60A9 in od and od[0x60A9].writable


def units_for(node: NodeConfig, od: canopen.ObjectDictionary, held: Mapping[tuple[int, int], int]) -> DriveUnits:
    """The units given what the drive holds (``held``: read-back values by (index, sub))."""
    factor = has_factor_group(od)
    return DriveUnits.from_drive(
        node,
        (held[(0x608F, 1)], held[(0x608F, 2)]),
        held[(0x60A9, 0)],
        held[(0x6076, 0)],
        (held[(0x6091, 1)], held[(0x6091, 2)]) if factor else None,
        (held[(0x6092, 1)], held[(0x6092, 2)]) if factor else None,
    )


def interpolation_period(period_s: float) -> tuple[int, int]:
    """0x60C2 (value, index) with value * 10^index s = ``period_s``, value <= 255 (CiA 402-2 6.9)."""
    for index in (-3, -4, -5, -6):
        value = period_s / 10.0**index
        if value <= 255 and abs(value - round(value)) < 1e-6:
            return round(value), index
    return min(255, round(period_s / 1e-4)), -4


def plan(
    joint: str,
    node: NodeConfig,
    motors: MotorsConfig,
    od: canopen.ObjectDictionary,
    read: Mapping[tuple[int, int], int],
    limit: UrdfLimit,
    following_error_window: float | None = None,
) -> tuple[list[Step], dict[tuple[int, int], int]]:
    """The writes for one drive and the values the drive will hold after them (for :func:`units_for`)."""
    steps: list[Step] = []
    held = dict(read)

    def w(index: int, sub: int, value: int, why: str) -> None:
        steps.append(Step(index, sub, value, why))
        held[(index, sub)] = value

    # units
    if has_factor_group(od):
        g = gear_fraction(node.gear_ratio)
        f = feed_per_rev(node)
        w(0x6091, 1, g[0], f"gear ratio {node.gear_ratio:g}: motor revolutions")
        w(0x6091, 2, g[1], "gear ratio: shaft revolutions")
        w(0x6092, 1, f[0], "feed per shaft revolution: 1 position unit = 1 urad (1 um)")
        w(0x6092, 2, f[1], "feed constant: shaft revolutions")
    if velocity_unit_writable(od):
        w(0x60A9, 0, CENTI_RPM, "velocity unit 0.01 rpm of the motor")
    units = units_for(node, od, held)
    period = motors.cycle_period_s
    # timing
    ip = interpolation_period(period)
    w(0x60C2, 1, ip[0], f"interpolation period = cycle {1000 * period:g} ms")
    w(0x60C2, 2, ip[1], "interpolation period index (10^x s)")
    w(0x1006, 0, round(period * 1e6), "communication cycle period (us): the drive watches SYNC")
    # stopping
    a_qs = node.quick_stop_decel
    w(0x6085, 0, units.acceleration_user(a_qs), f"quick stop deceleration {a_qs:g} /s^2")
    w(0x6084, 0, units.acceleration_user(PROFILE_DECEL_FRACTION * a_qs), "profile deceleration (disable ramp)")
    w(0x605A, 0, QUICK_STOP_OPTION, "quick stop: 0x6085 ramp, then SWITCH ON DISABLED, brake applied")
    w(0x605B, 0, SHUTDOWN_OPTION, "shutdown: 0x6084 ramp, brake, then disable")
    if 0x605C in od:
        w(0x605C, 0, SHUTDOWN_OPTION, "disable operation: 0x6084 ramp, brake, then disable")
    w(0x605E, 0, FAULT_REACTION_OPTION, "fault reaction: quick stop ramp, brake")
    w(0x6007, 0, ABORT_CONNECTION_OPTION, "master heartbeat lost: quick stop")
    # limits (drive-side backstops)
    if limit.continuous or node.mode == "csv":
        lo, hi = -(2**31), 2**31 - 1
    else:
        a, b = units.position_user(limit.lower), units.position_user(limit.upper)
        lo, hi = min(a, b), max(a, b)
    w(0x607D, 1, lo, "software position limit min (URDF)")
    w(0x607D, 2, hi, "software position limit max (URDF)")
    motor_nm = limit.effort / (node.gear_ratio * 2.0 * math.pi * joint_rev_per_unit(node))
    rated = held[(0x6076, 0)]
    w(0x6072, 0, max(1, min(0xFFFF, round(1e6 * motor_nm / rated))), f"max torque = URDF effort {limit.effort:g}")
    if 0x6080 in od and od[0x6080].writable and limit.velocity > 0:
        rpm = limit.velocity * joint_rev_per_unit(node) * node.gear_ratio * 60.0 * SPEED_LIMIT_MARGIN
        w(0x6080, 0, math.ceil(rpm), f"max motor speed (rpm) = URDF velocity {limit.velocity:g} x gear")
    if node.mode == "csp":
        window = node.following_error_window if following_error_window is None else following_error_window
        w(0x6065, 0, units.window_user(window), f"following error window {window:g}")
    else:
        w(0x6065, 0, FE_OFF, "following error monitoring off (velocity mode)")
    w(0x6066, 0, round(node.following_error_time_s * 1000), "following error time out (ms)")
    if node.referencing == "homing":
        w(0x6098, 0, node.homing_method, "homing method (run on request)")
        w(0x607C, 0, units.position_user(node.home_position), f"home offset = home position {node.home_position:g}")
    # heartbeats
    w(0x1017, 0, round(node.heartbeat_producer_s * 1000), "producer heartbeat (ms)")
    consumer = (motors.master_node_id << 16) | round(node.master_heartbeat_timeout_s * 1000)
    w(0x1016, 1, consumer, f"consumer heartbeat: master node {motors.master_node_id}")
    # mode of operation
    w(0x6060, 0, pdo.MODE_CODES[node.mode], f"mode of operation {node.mode.upper()}")
    # PDOs (CiA 301 7.2.2.2 mapping procedure)
    layout = pdo.LAYOUTS[node.mode]
    for comm, mapping, base, entries in (
        (0x1400, 0x1600, 0x200, layout.rpdo),
        (0x1800, 0x1A00, 0x180, layout.tpdo),
    ):
        current = read[(comm, 1)]
        keep = current & NO_RTR  # the device's RTR bit stays as the device has it
        w(comm, 1, keep | INVALID | (current & 0x7FF), "PDO 1 invalid while it is mapped")
        w(comm, 2, pdo.TRANSMISSION_SYNC_EVERY, "PDO 1 synchronous, every SYNC")
        w(mapping, 0, 0, "PDO 1 mapping: clear")
        for k, e in enumerate(entries):
            w(mapping, k + 1, e, f"PDO 1 mapping entry {k + 1}")
        w(mapping, 0, len(entries), "PDO 1 mapping: number of entries")
        w(comm, 1, keep | (base + node.node_id), "PDO 1 valid, predefined COB-ID")
        for n in (1, 2, 3):
            cur = read[(comm + n, 1)]
            if not cur & INVALID:
                w(comm + n, 1, cur | INVALID, f"PDO {n + 1} off")
    return steps, held
