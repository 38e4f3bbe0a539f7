"""Joint mode (paper 4.1, mode 2, eq. 1): every joint of the arm goes to its target configuration with

    cq[i] += 0.1 * tanh(2 * (cf[i] - cq[i]))        per tick of the paper's T = 50 ms loop.

Scaled to a loop period ``dt`` so that the motion *in time* is the paper's at any loop rate: eq. 1 is the
forward-Euler step of ``dq/dt = (0.1 / T) tanh(2 (cf - q))``, so each tick adds ``(dt / T) * 0.1 * tanh(...)``
(identical to eq. 1 at dt = T). A step never overshoots the target, and a joint within ``tolerance`` of its
target stays there; the arm has arrived when every joint is within the tolerance.
"""

from __future__ import annotations

import numpy as np

from onboard.teleop.config import TeleopConfig


def joint_mode_step(q: np.ndarray, target: np.ndarray, cfg: TeleopConfig, dt_s: float) -> np.ndarray:
    """The next joint positions toward ``target`` (same shape as ``q``)."""
    err = np.asarray(target, dtype=float) - np.asarray(q, dtype=float)
    step = (dt_s / cfg.joint_period_s) * cfg.joint_step_rad * np.tanh(cfg.joint_gain * err)
    step = np.where(np.abs(step) > np.abs(err), err, step)       # never overshoot
    step = np.where(np.abs(err) <= cfg.joint_tolerance_rad, 0.0, step)
    return q + step


def at_target(q: np.ndarray, target: np.ndarray, cfg: TeleopConfig) -> bool:
    return bool(np.all(np.abs(np.asarray(target) - np.asarray(q)) <= cfg.joint_tolerance_rad))
