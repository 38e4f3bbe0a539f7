"""Latched faults of the motor layer: every reason the master quick-stops the drives is a named reason."""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum


class FaultReason(Enum):
    HEARTBEAT_LOST = "HEARTBEAT_LOST"  # no heartbeat for longer than the consumer time
    EMCY = "EMCY"  # the drive sent an emergency message with an error code
    DRIVE_FAULT = "DRIVE_FAULT"  # statusword reports FAULT / FAULT REACTION ACTIVE
    DRIVE_LEFT_ENABLED = "DRIVE_LEFT_ENABLED"  # left OPERATION ENABLED on its own (e.g. its own quick stop)
    FOLLOWING_ERROR = "FOLLOWING_ERROR"  # |target - actual| beyond the bound for longer than allowed
    PDO_TIMEOUT = "PDO_TIMEOUT"  # no TPDO for pdo_timeout_cycles cycles
    NMT_STATE = "NMT_STATE"  # the node's heartbeat reports a state other than OPERATIONAL
    ENABLE_TIMEOUT = "ENABLE_TIMEOUT"  # did not re-enable within the bring-up timeout after a reset
    BUS_TX_FAILED = "BUS_TX_FAILED"  # frames could not be sent for several cycles in a row
    QUICK_STOP_COMMANDED = "QUICK_STOP_COMMANDED"  # quick_stop() called by the service
    NOT_REFERENCED = "NOT_REFERENCED"  # the drive's position is not referenced (0x2010 = 0): home it first
    DRIVE_REBOOTED = "DRIVE_REBOOTED"  # boot-up while running: reconfigured, re-enabled on fault_reset()
    RECONFIGURATION_FAILED = "RECONFIGURATION_FAILED"  # a rebooted drive could not be configured again
    BUS_OFF = "BUS_OFF"  # the CAN controller went bus-off (error frame); the bus is re-opened
    BUS_ERROR_PASSIVE = "BUS_ERROR_PASSIVE"  # reported, not latched: see MotorWarning


@dataclass(frozen=True)
class MotorWarning:
    """Something reported, not latched: an EMCY without the error bit, an error-passive bus, a statusword
    warning bit."""

    joint: str | None
    bus: str | None
    node_id: int | None
    detail: str
    t_s: float

    def __str__(self) -> str:
        who = f"CAN node {self.node_id} ({self.joint}) on bus {self.bus}" if self.joint else f"bus {self.bus}"
        return f"{who}: warning: {self.detail}"


@dataclass(frozen=True)
class Fault:
    reason: FaultReason
    joint: str | None  # None for faults of the whole layer (commanded quick stop, a whole bus)
    bus: str | None
    node_id: int | None
    detail: str
    t_s: float  # master clock (time.monotonic) when latched

    def __str__(self) -> str:
        who = (
            f"CAN node {self.node_id} ({self.joint}) on bus {self.bus}"
            if self.joint
            else (f"bus {self.bus}" if self.bus else "motors")
        )
        return f"{who}: {self.reason.value}: {self.detail}"
