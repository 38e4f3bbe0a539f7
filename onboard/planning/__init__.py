"""Configuration-switch protection (paper 4.4): OMPL RRT-Connect over both arms, dense re-validation, Ruckig
time parameterisation, and execution as a motion source that goes through the supervisor every tick."""

from onboard.planning.config import PlannerConfig
from onboard.planning.errors import (
    BadSwitchRequestError,
    ExecutionAbortedError,
    GoalInCollisionError,
    GoalOutsideLimitsError,
    NoPathFoundError,
    PlanningCancelledError,
    PlanningError,
    StartInCollisionError,
    StartOutsideLimitsError,
    UnknownPresetRequestError,
)
from onboard.planning.executor import ExecutorState, TrajectoryExecutor
from onboard.planning.planner import PlannedPath, SwitchPlanner
from onboard.planning.request import SwitchRequest
from onboard.planning.switch import ConfigurationSwitch, SwitchStatus

__all__ = [
    "BadSwitchRequestError",
    "ConfigurationSwitch",
    "ExecutionAbortedError",
    "ExecutorState",
    "GoalInCollisionError",
    "GoalOutsideLimitsError",
    "NoPathFoundError",
    "PlannedPath",
    "PlannerConfig",
    "PlanningCancelledError",
    "PlanningError",
    "StartInCollisionError",
    "StartOutsideLimitsError",
    "SwitchPlanner",
    "SwitchRequest",
    "SwitchStatus",
    "TrajectoryExecutor",
    "UnknownPresetRequestError",
]
