"""Seeded random safe configurations (paper 5.3: switches between presets and random safe ones)."""

from __future__ import annotations

import numpy as np

from onboard.model.robot_model import RobotModel
from onboard.planning.validity import StateValidity


class NoSafeConfigurationError(RuntimeError):
    """Rejection sampling found no safe configuration; loosen the pad or check the thresholds."""


def random_safe_configuration(
    model: RobotModel,
    validity: StateValidity,
    rng: np.random.Generator,
    base: np.ndarray,
    pad_m: float = 0.005,
    margin_rad: float = 0.02,
    max_samples: int = 10_000,
) -> np.ndarray:
    """Both arms' joints uniform within the limits less ``margin_rad``, rejected unless at least ``pad_m``
    beyond every self-collision and ground threshold; the other joints (grippers, flippers) from ``base``.
    About one sample in ten is accepted on this robot."""
    idx = model.planning_q_indices
    for _ in range(max_samples):
        q = np.array(base, dtype=float)
        q[idx] = rng.uniform(model.lower[idx] + margin_rad, model.upper[idx] - margin_rad)
        if validity.is_clear(q, pad_m):
            return q
    raise NoSafeConfigurationError(f"no safe configuration in {max_samples} samples (pad {pad_m} m)")
