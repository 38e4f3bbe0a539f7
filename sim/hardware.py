"""What the twin knows about the hardware behind each drive: the physical facts of the joint description.

A real drive does not read the master's configuration; it is an EDS (what the vendor ships) plus the motor,
encoder and gear it is built into. So the twin takes from the ``[motors]`` joint description only those
physical facts (bus, node id, drive type and its EDS, gear ratio, encoder resolution, screw lead, direction,
the absolute encoder's reading at the joint's zero, and whether that encoder is absolute) and nothing the
master decides (modes, ramps, windows, heartbeat times, scaling).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from onboard.config import MODELS_DIR


@dataclass(frozen=True)
class JointHardware:
    joint: str
    bus: str
    node_id: int
    eds: Path
    gear_ratio: float  # motor revolutions per joint revolution (per screw revolution for prismatic joints)
    encoder_counts: int  # motor encoder increments per motor revolution (commissioned into 0x608F)
    lead_m: float  # prismatic joints: travel per screw revolution; 0 for revolute joints
    direction: int  # +1: motor and joint turn the same way
    zero_offset_counts: int  # raw multi-turn encoder reading with the joint at zero
    absolute: bool  # multi-turn absolute encoder: referenced at power-up (else: needs homing)
    serial_number: int = 0

    @property
    def joint_rev_per_unit(self) -> float:
        """Joint (screw) revolutions per rad (per m)."""
        import math

        return 1.0 / self.lead_m if self.lead_m > 0 else 1.0 / (2.0 * math.pi)


def hardware_from_config(motors: Any) -> dict[str, JointHardware]:
    """The physical facts of every configured joint (``motors`` is the ``[motors]`` section)."""
    out: dict[str, JointHardware] = {}
    for joint in motors.joint_names:
        n = motors.nodes[joint]
        dt = motors.drive_types[n.drive]
        eds = Path(dt.eds)
        out[joint] = JointHardware(
            joint=joint,
            bus=n.bus,
            node_id=n.node_id,
            eds=eds if eds.is_absolute() else MODELS_DIR / eds,
            gear_ratio=n.gear_ratio,
            encoder_counts=n.encoder_counts,
            lead_m=n.lead_m,
            direction=n.direction,
            zero_offset_counts=n.zero_offset_counts,
            absolute=n.referencing != "homing",
            serial_number=n.serial_number,
        )
    return out
