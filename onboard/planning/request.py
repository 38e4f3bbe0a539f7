"""What the operator asks for: a preset per arm (paper 4.4: folded / extended) or an explicit configuration,
optionally with one arm locked where it is."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from onboard.model.presets import Presets, UnknownPresetError
from onboard.model.robot_model import RobotModel
from onboard.planning.errors import BadSwitchRequestError, UnknownPresetRequestError


@dataclass(frozen=True)
class SwitchRequest:
    """``presets``: arm -> preset name, for any arm of the description (an arm not named keeps its goal from
    ``goal_q`` or where it is now).
    ``goal_q``: a full configuration (RobotModel.joint_names order); only its arm joints are used.
    ``lock``: an arm that must not move at all (the planner then searches only the other arms' joints)."""

    goal_q: np.ndarray | None = None
    lock: str | None = None
    random_seed: int | None = None  # goal: a seeded random safe configuration of every arm (paper 5.3)
    presets: Mapping[str, str] | None = None

    def arm_presets(self) -> dict[str, str]:
        """Every arm's requested preset."""
        return dict(self.presets or {})

    def describe(self) -> str:
        parts = [f"{a}={n}" for a, n in self.arm_presets().items() if n]
        if self.goal_q is not None:
            parts.append("explicit goal")
        if self.random_seed is not None:
            parts.append(f"random safe configuration (seed {self.random_seed})")
        if self.lock:
            parts.append(f"lock={self.lock}")
        return ", ".join(parts) or "no change"


def check_configuration(model: RobotModel, q: np.ndarray, what: str) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    if q.shape != (model.nq,):
        raise BadSwitchRequestError(
            f"{what} has shape {q.shape}; expected ({model.nq},) in the order {', '.join(model.joint_names)}"
        )
    if not np.all(np.isfinite(q)):
        raise BadSwitchRequestError(f"{what} contains NaN or infinity; send finite joint values")
    return q


def resolve_goal(model: RobotModel, presets: Presets | None, q_start: np.ndarray, request: SwitchRequest) -> np.ndarray:
    """The full goal configuration: ``q_start`` with the requested arm joints replaced."""
    if request.lock is not None and request.lock not in model.arms:
        raise BadSwitchRequestError(f"lock={request.lock!r} is not an arm; use one of {', '.join(model.arms)} "
                                    "or none")
    goal = np.array(q_start, dtype=float)
    if request.goal_q is not None:
        g = check_configuration(model, request.goal_q, "goal_q")
        goal[model.planning_q_indices] = g[model.planning_q_indices]
    for arm, name in request.arm_presets().items():
        if name is None:
            continue
        if arm not in model.arms:
            raise BadSwitchRequestError(f"{arm!r} is not an arm of this robot; its arms are {', '.join(model.arms)}")
        if presets is None:
            raise UnknownPresetRequestError(f"no presets loaded; cannot switch {arm} to {name!r}")
        try:
            goal[model.arm_q_indices[arm]] = presets.get(arm, name)
        except UnknownPresetError as e:
            raise UnknownPresetRequestError(str(e).strip("\"'")) from e
    if request.lock is not None:
        idx = model.arm_q_indices[request.lock]
        if np.max(np.abs(goal[idx] - q_start[idx])) > 1e-9:
            raise BadSwitchRequestError(
                f"{request.lock} is locked but the request moves it; unlock it or leave its goal unchanged"
            )
    return goal
