"""Base mode: differential drive of the two tracks and rate commands of the flippers.

Forward speed ``v`` (m/s) and turn rate ``omega`` (rad/s, counter-clockwise +) are slewed toward the
operator's command with the configured acceleration limits, then mapped to sprocket speeds

    w_left  = (v - omega * B / 2) / r,     w_right = (v + omega * B / 2) / r      (rad/s)

with track gauge ``B`` and sprocket radius ``r``. The stick's ``r`` axis is clockwise +, so omega = -r.
"""

from __future__ import annotations

import numpy as np

from onboard.teleop.config import TeleopConfig
from onboard.teleop.rate_limiter import slew


class BaseDrive:
    def __init__(self, cfg: TeleopConfig, dt_s: float) -> None:
        self.cfg = cfg
        self.dt_s = dt_s
        self.v_omega = np.zeros(2)  # current (v m/s, omega rad/s)

    def reset(self) -> None:
        self.v_omega = np.zeros(2)

    def step(self, forward: float, turn_ccw: float) -> np.ndarray:
        """``forward``, ``turn_ccw`` in [-1, 1]; returns (left, right) sprocket speeds in rad/s."""
        c = self.cfg
        target = np.array([min(max(forward, -1.0), 1.0) * c.max_base_speed_m_s,
                           min(max(turn_ccw, -1.0), 1.0) * c.max_turn_rate_rad_s])
        max_step = np.array([c.base_accel_m_s2, c.turn_accel_rad_s2]) * self.dt_s
        self.v_omega = slew(self.v_omega, target, max_step)
        return self.track_speeds(*self.v_omega)

    def track_speeds(self, v_m_s: float, omega_rad_s: float) -> np.ndarray:
        half = 0.5 * self.cfg.track_gauge_m * omega_rad_s
        return np.array([v_m_s - half, v_m_s + half]) / self.cfg.sprocket_radius_m
