"""What one master cycle reports: drive feedback in SI units, states, latched faults, frame counters."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from onboard.motors.cia301 import NmtState
from onboard.motors.cia402 import Cia402State
from onboard.motors.faults import Fault, MotorWarning


@dataclass
class FrameCounters:
    """Per-bus frame statistics; malformed / unknown / out-of-order frames are counted and otherwise
    ignored."""

    rx_frames: int = 0
    tx_frames: int = 0
    rx_bytes: int = 0
    tx_bytes: int = 0
    malformed: int = 0  # wrong length for its COB-ID, remote or extended frames, bad heartbeat state
    unknown: int = 0  # a COB-ID no configured node or service uses
    out_of_order: int = 0  # a second TPDO from a node between two SYNCs, an SDO answer nobody asked for
    error_frames: int = 0
    missed_tpdo: int = 0  # a node's TPDO missing in a cycle
    tx_errors: int = 0
    rejected_targets: int = 0  # non-finite targets (kept the previous one) or targets saturated to int32
    bus_off: int = 0  # bus-off error frames
    error_passive: int = 0  # error-passive error frames
    reopened: int = 0  # times the bus was re-opened after bus-off


@dataclass(frozen=True)
class Feedback:
    """Arrays are in the master's fixed joint order ``joint_names``.

    positions: rad (m for grippers), as sampled by the drives at the last SYNC; for CSV nodes (tracks) the
    integral of the reported velocity. velocities: rad/s (m/s); CSP velocities are differences of successive
    positions over the SYNC interval. effort_fraction: torque actual / rated torque. fresh: a TPDO arrived for
    the node since the previous cycle.
    """

    t_s: float
    cycle: int
    joint_names: tuple[str, ...]
    positions: np.ndarray
    velocities: np.ndarray
    effort_fraction: np.ndarray
    statuswords: np.ndarray
    fresh: np.ndarray
    states: tuple[Cia402State, ...]
    nmt_states: tuple[NmtState, ...]
    enabled: bool  # every drive OPERATION ENABLED, nothing latched, nothing recovering
    faults: tuple[Fault, ...] = field(default=())
    brakes: np.ndarray | None = None  # bool per drive: holding brake applied (statusword bit of the drive type)
    warnings: tuple[MotorWarning, ...] = field(default=())  # the most recent ones (at most 32), not latched
    quick_stop_commanded: bool = False  # quick_stop() latched; enable() or fault_reset() clears it
    referenced: tuple[bool, ...] = ()  # per drive: position referenced (absolute encoder, or homed)

    def position(self, joint: str) -> float:
        return float(self.positions[self.joint_names.index(joint)])

    def state(self, joint: str) -> Cia402State:
        return self.states[self.joint_names.index(joint)]

    def brake(self, joint: str) -> bool:
        return bool(self.brakes is not None and self.brakes[self.joint_names.index(joint)])
