"""Why a configuration switch was refused or failed. Every one means: no motion.

The names say what went wrong and the messages what to do, so the link layer can forward ``str(error)`` to the
operator as the ``COMMAND_ACK`` / ``STATUSTEXT`` text unchanged.
"""

from __future__ import annotations

from onboard.model.presets import UnknownPresetError


class PlanningError(RuntimeError):
    """Base of every refused or failed configuration switch."""


class BadSwitchRequestError(PlanningError):
    """The request itself is malformed (wrong vector length, NaN, unknown arm, contradictory lock)."""


class UnknownPresetRequestError(PlanningError):
    """A preset name the preset file does not define (wraps :class:`UnknownPresetError`)."""


class GoalOutsideLimitsError(PlanningError):
    """A goal joint value lies outside the joint's limits."""


class GoalOutsideWallsError(PlanningError):
    """The goal puts a walled frame (a tool, or an extra frame such as the wrist) outside its workspace walls."""


class StartOutsideLimitsError(PlanningError):
    """The arms are outside their joint limits now; a planned path cannot start there."""


class GoalInCollisionError(PlanningError):
    """The goal configuration is closer than the self-collision threshold to the robot or the ground."""


class StartInCollisionError(PlanningError):
    """The arms are closer than the threshold now; the message names the closest pair."""

    def __init__(self, message: str, pair: tuple[str, str], distance_m: float) -> None:
        super().__init__(message)
        self.pair = pair
        self.distance_m = distance_m


class NoPathFoundError(PlanningError):
    """RRT-Connect found no path (or none that passed dense re-validation) within the time budget."""


class GoalNotConnectedError(NoPathFoundError):
    """The goal lies in another part of the walled free space than the start (roadmap components, and a short
    search found no passage either): ``reason`` (:class:`onboard.planning.reasons.DisconnectionReason`) says
    which arm, what blocks the way and how the operator can resolve it. Definite: a retry does not help."""

    def __init__(self, message: str, reason) -> None:
        super().__init__(message)
        self.reason = reason


class PlanningCancelledError(PlanningError):
    """The request was cancelled before a path was found."""


class ExecutionAbortedError(PlanningError):
    """Execution stopped: e-stop, stale operator input, arms not following, or a failed re-plan on resume."""


__all__ = [
    "BadSwitchRequestError",
    "ExecutionAbortedError",
    "GoalInCollisionError",
    "GoalNotConnectedError",
    "GoalOutsideLimitsError",
    "NoPathFoundError",
    "PlanningCancelledError",
    "PlanningError",
    "StartInCollisionError",
    "StartOutsideLimitsError",
    "UnknownPresetError",
    "UnknownPresetRequestError",
]
