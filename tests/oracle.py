"""The tests' independent geometry oracle: :mod:`onboard.record.oracle` (exhaustive ``pin.computeDistances``
on the URDF's own geometry, no capsules, no SRDF) plus what the property tests need beside it, all from the
URDF and the configuration's own numbers, never from the supervisor's stages:

- :meth:`Oracle.at` takes a configuration in the product's joint order (``RobotModel.joint_names``, a label
  only: the mapping is by name);
- :meth:`Oracle.step_limits` gives the per-tick position, velocity and acceleration bounds from the URDF
  limits times dt (and the configured acceleration limits times dt^2, since the URDF has none).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from onboard.record.oracle import GROUND, GeometryOracle, OracleJointLimit, PairDistance

__all__ = ["GROUND", "GeometryOracle", "Oracle", "OracleJointLimit", "PairDistance",
           "StepLimits"]


@dataclass(frozen=True)
class StepLimits:
    lower: np.ndarray      # position limits (URDF), product joint order
    upper: np.ndarray
    v_step: np.ndarray     # URDF velocity limit x dt
    a_step: np.ndarray     # configured acceleration limit x dt^2


@dataclass(frozen=True)
class Snapshot:
    arm: dict[str, PairDistance]
    ground: dict[str, PairDistance]
    walled: dict[str, np.ndarray]


class Oracle(GeometryOracle):
    """:class:`GeometryOracle` addressed with vectors in a given joint order."""

    def __init__(self, joint_names: Sequence[str], urdf_text: str | None = None, **kwargs) -> None:
        """``kwargs``: :class:`GeometryOracle`'s (another robot: ``urdf_path``, ``arm_base_links``, ...)."""
        super().__init__(urdf_text, **kwargs)
        self.order = tuple(joint_names)
        missing = [n for n in self.order if n not in self.limits]
        if missing:
            raise ValueError(f"oracle: joints {missing} are not moving joints of the URDF")

    def full_q(self, q: np.ndarray) -> np.ndarray:
        return self.q_from_vector(self.order, np.asarray(q, dtype=float))

    def at(self, q: np.ndarray, extra_frames: Sequence[str] = ()) -> Snapshot:
        fq = self.full_q(q)
        return Snapshot(self.arm_distances(fq), self.ground_distances(fq), self.walled_points(fq, extra_frames))

    def step_limits(self, dt_s: float, accel: dict[str, float]) -> StepLimits:
        """``accel``: joint name -> acceleration limit (rad/s^2 or m/s^2)."""
        lim = [self.limits[n] for n in self.order]
        return StepLimits(np.array([x.lower for x in lim]), np.array([x.upper for x in lim]),
                          np.array([x.velocity for x in lim]) * dt_s,
                          np.array([accel[n] for n in self.order]) * dt_s * dt_s)
