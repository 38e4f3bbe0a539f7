"""Exceptions of the motor layer; each names the node, the joint and what to check."""

from __future__ import annotations

from onboard.motors.bus_load import BusLoadExceeded  # re-exported: a configuration error of this layer

__all__ = [
    "BusLoadExceeded",
    "MotorsError",
    "BringUpError",
    "NodeNotResponding",
    "SdoAborted",
    "SdoTimeout",
    "ConfigurationMismatch",
    "IdentityMismatch",
    "TxQueueTooShort",
    "DriveDidNotEnable",
    "FaultDuringBringUp",
    "UnknownJoint",
]


class MotorsError(Exception):
    """Base class of the motor layer's run-time errors."""


class UnknownJoint(MotorsError, KeyError):
    """A target named a joint that has no configured drive (a programming error in the caller)."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0])


class BringUpError(MotorsError):
    """A node did not come up; ``joint``, ``bus`` and ``node_id`` name it."""

    def __init__(self, message: str, joint: str, bus: str, node_id: int) -> None:
        super().__init__(message)
        self.joint, self.bus, self.node_id = joint, bus, node_id


class NodeNotResponding(BringUpError):
    """No boot-up or heartbeat after the NMT reset."""


class SdoAborted(BringUpError):
    """The drive refused an SDO write or read (abort code in ``abort_code``)."""

    def __init__(self, message: str, joint: str, bus: str, node_id: int, abort_code: int) -> None:
        super().__init__(message, joint, bus, node_id)
        self.abort_code = abort_code


class SdoTimeout(BringUpError):
    """The drive did not answer an SDO request in time."""


class ConfigurationMismatch(BringUpError):
    """A value read back from the drive differs from what was written (or from the configuration):
    ``obj`` names the object ("0x6085:00"), ``expected`` and ``actual`` the two values."""

    def __init__(
        self,
        message: str,
        joint: str,
        bus: str,
        node_id: int,
        obj: str = "",
        expected: int | None = None,
        actual: int | None = None,
    ) -> None:
        super().__init__(message, joint, bus, node_id)
        self.obj, self.expected, self.actual = obj, expected, actual


class IdentityMismatch(ConfigurationMismatch):
    """0x1000 / 0x1018 differ from the drive type's EDS: checked before anything is written."""


class TxQueueTooShort(MotorsError):
    """A SocketCAN interface's txqueuelen cannot hold one cycle's burst of frames; the message names the fix."""


class DriveDidNotEnable(BringUpError):
    """The CiA 402 state machine did not reach OPERATION ENABLED in time; ``state`` is where it stuck."""

    def __init__(self, message: str, joint: str, bus: str, node_id: int, state: str) -> None:
        super().__init__(message, joint, bus, node_id)
        self.state = state


class FaultDuringBringUp(BringUpError):
    """A fault (EMCY, heartbeat loss, drive fault) was latched while bringing the drives up."""
