"""Vector slew-rate limiter: ``y += clip(target - y, -a*dt, a*dt)`` element-wise (an acceleration limit
on a velocity command)."""

from __future__ import annotations

import numpy as np


def slew(current: np.ndarray, target: np.ndarray, max_step: float | np.ndarray) -> np.ndarray:
    return current + np.minimum(np.maximum(target - current, -max_step), max_step)   # = np.clip, cheaper
