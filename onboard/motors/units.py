"""Drive units <-> SI at the joint, in one place (CiA 402-2 6.4, factor group).

A drive counts its motor encoder's increments; what its position, velocity and acceleration objects mean is
set by its factor group. The two drive types here behave as follows (their EDS say the same):

- with a factor group (0x6091 gear ratio, 0x6092 feed constant): position unit = feed / shaft revolution, i.e.
  ``user = increments * feed / (resolution * gear)`` with resolution = 0x608F:1 / 0x608F:2;
- without one: position unit = motor encoder increment;
- velocity unit from 0x60A9 (SI unit velocity): revolutions of the motor shaft per minute (0x47) or second
  (0x03), times 10^prefix (bits 31..24, signed), e.g. 0x00B44700 = rpm, 0xFEB44700 = 0.01 rpm;
- accelerations (0x6083..0x6085) in velocity units per second; torque (0x6072, 0x6077) in per mille of the
  motor's rated torque 0x6076 (mN m).

The joint side: a revolute joint turns ``1 / (2 pi)`` revolutions per rad, a screw-driven prismatic joint
``1 / lead`` per m; the motor turns ``gear`` times that; ``direction`` -1 when the motor turns the other way;
a multi-turn absolute encoder reads ``zero_offset_counts`` increments with the joint at zero. So, with
``k = direction * joint_rev_per_unit``::

    position_user = k * P * q + offset        P = feed * gear / gear_drive  (factor group)   or  gear * resolution
    offset        = zero_offset_counts * feed / (resolution * gear_drive)  (factor group)   or  zero_offset_counts
    velocity_user = k * gear * (60 | 1) / 10^prefix * dq
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from fractions import Fraction

from onboard.motors.config import NodeConfig

RPM = 0x00B44700  # 0x60A9: motor revolutions per minute
CENTI_RPM = 0xFEB44700  # 0.01 rpm


def joint_rev_per_unit(node: NodeConfig) -> float:
    return 1.0 / node.lead_m if node.prismatic else 1.0 / (2.0 * math.pi)


def velocity_unit_scale(si_unit_velocity: int) -> float:
    """Velocity units per motor revolution per second, from a 0x60A9 value."""
    prefix = struct.unpack("b", bytes([(si_unit_velocity >> 24) & 0xFF]))[0]
    unit, per = (si_unit_velocity >> 16) & 0xFF, (si_unit_velocity >> 8) & 0xFF
    if unit != 0xB4 or per not in (0x03, 0x47):
        raise ValueError(f"0x60A9 = 0x{si_unit_velocity:08X}: only revolutions per minute or second are known")
    return (60.0 if per == 0x47 else 1.0) / 10.0**prefix


def gear_fraction(gear_ratio: float) -> tuple[int, int]:
    """0x6091 (motor revolutions, shaft revolutions) for a gear ratio, as a fraction with denominator <= 1000."""
    f = Fraction(gear_ratio).limit_denominator(1000)
    return f.numerator, f.denominator


def feed_per_rev(node: NodeConfig) -> tuple[int, int]:
    """The 0x6092 feed constant the master sets: 1 position unit = 1 urad (revolute), 1 um (prismatic)."""
    if node.prismatic:
        return round(node.lead_m * 1e6), 1
    return round(2e6 * math.pi), 1


@dataclass(frozen=True)
class DriveUnits:
    """Scales from SI at the joint to the drive's units (signed: the direction is in them)."""

    position_per_si: float  # position units per rad (m)
    position_offset: float  # position units at the joint's zero
    velocity_per_si: float  # velocity units per rad/s (m/s)
    torque_per_si: float  # per mille of rated torque per N m (N) at the joint

    @classmethod
    def from_drive(
        cls,
        node: NodeConfig,
        resolution: tuple[int, int],
        si_unit_velocity: int,
        rated_torque_mnm: int,
        gear_drive: tuple[int, int] | None = None,
        feed: tuple[int, int] | None = None,
    ) -> DriveUnits:
        """From the values the drive holds (read back): 0x608F, 0x60A9, 0x6076 and, with a factor group,
        0x6091 and 0x6092."""
        k = node.direction * joint_rev_per_unit(node)
        res = resolution[0] / resolution[1]
        if feed is not None and gear_drive is not None:
            f, g_d = feed[0] / feed[1], gear_drive[0] / gear_drive[1]
            # the drive reports whole position units: the zero reads as the rounded offset
            pos, offset = k * f * node.gear_ratio / g_d, float(round(node.zero_offset_counts * f / (res * g_d)))
        else:
            pos, offset = k * node.gear_ratio * res, float(node.zero_offset_counts)
        if node.referencing == "homing":
            offset = 0.0  # homing sets the position to 0x607C = position_per_si * home_position
        vel = k * node.gear_ratio * velocity_unit_scale(si_unit_velocity)
        motor_per_joint = node.gear_ratio * 2.0 * math.pi * joint_rev_per_unit(node)  # N m at motor per joint
        torque = 1e6 / (motor_per_joint * rated_torque_mnm) if rated_torque_mnm else 0.0
        return cls(pos, offset, vel, torque)

    def position_user(self, q: float) -> int:
        return round(self.position_per_si * q + self.position_offset)

    def position_si(self, user: int) -> float:
        return (user - self.position_offset) / self.position_per_si

    def velocity_user(self, dq: float) -> int:
        return round(self.velocity_per_si * dq)

    def velocity_si(self, user: int) -> float:
        return user / self.velocity_per_si

    def acceleration_user(self, a: float) -> int:
        return max(1, round(abs(self.velocity_per_si) * a))

    def window_user(self, dq: float) -> int:
        """A position distance (window), always positive."""
        return max(1, round(abs(self.position_per_si) * dq))

    def torque_permille(self, tau: float) -> int:
        return round(self.torque_per_si * tau)

    def as_dict(self) -> dict[str, float]:
        return {
            "position_units_per_si": self.position_per_si,
            "position_offset_units": self.position_offset,
            "velocity_units_per_si": self.velocity_per_si,
            "torque_permille_per_si": self.torque_per_si,
        }
