"""Shared set-up for the teleop/safety tests: a model, the presets and a closed loop teleop -> supervisor."""

from __future__ import annotations

import functools

import numpy as np

from onboard.model.presets import Presets
from onboard.model.robot_model import RobotModel
from onboard.safety.config import SafetyConfig
from onboard.safety.supervisor import Supervisor, TickOutput
from onboard.teleop.config import TeleopConfig
from onboard.teleop.controller import TeleopController
from onboard.teleop.operator_input import OperatorInput


@functools.lru_cache(maxsize=1)
def model_and_presets() -> tuple[RobotModel, Presets]:
    m = RobotModel()
    return m, Presets(m)


class Loop:
    """teleop.step -> supervisor.tick at period dt, with a clock and an input sequence counter."""

    def __init__(self, q0: np.ndarray, dt_s: float = 0.01, safety: SafetyConfig | None = None,
                 teleop: TeleopConfig | None = None, robot: tuple[RobotModel, Presets] | None = None) -> None:
        """``robot``: another robot's (model, presets) (``tests/robots.py``); its own safety configuration and
        its first arm selected unless ``safety`` / ``teleop`` are given."""
        self.model, self.presets = robot if robot is not None else model_and_presets()
        if robot is not None:
            from tests.robots import robot_safety

            safety = safety or robot_safety(self.model)
            teleop = teleop or TeleopConfig(initial_arm=self.model.arms[0])
        self.dt = dt_s
        self.sup = Supervisor(self.model, safety or SafetyConfig(), dt_s)
        self.tel = TeleopController(self.model, self.presets, teleop or TeleopConfig(), dt_s)
        self.sup.seed(q0)
        self.t = 0.0
        self.seq = 0
        # armed by a station with neutral sticks, then one tick with the deadman up: the next tick that holds
        # the deadman is the fresh press that motion needs (operator_state.py)
        assert self.sup.operator.arm(255, self.inp(deadman=False)).ok
        self.step(self.inp(deadman=False))

    def inp(self, deadman: bool = True, held: frozenset[str] = frozenset(),
            pressed: frozenset[str] = frozenset(), **axes: float) -> OperatorInput:
        self.seq += 1
        h = set(held) | ({"deadman"} if deadman else set())
        return OperatorInput(stamp_s=self.t, held=frozenset(h), pressed=frozenset(pressed), seq=self.seq,
                             **axes)

    def step(self, inp: OperatorInput | None, heartbeat_age_s: float = 0.1,
             q_measured: np.ndarray | None = None, measured_age_ticks: np.ndarray | None = None) -> TickOutput:
        self.t += self.dt
        req = self.tel.step(inp, self.sup.q_setpoint)
        return self.sup.tick(req, inp, self.t, heartbeat_age_s, q_measured, measured_age_ticks)

    def run(self, n: int, **kw: float) -> TickOutput:
        out = None
        for _ in range(n):
            out = self.step(self.inp(**kw))
        return out
