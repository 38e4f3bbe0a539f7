"""Time parameterisation of a validated polyline: rest to rest on every segment, with Ruckig.

Why Ruckig (https://github.com/pantor/ruckig, Berscheid & Kroeger, RSS 2021) and not TOPP-RA: the path that
was re-validated densely is the polyline itself, so the executed motion must stay *on* it. TOPP-RA needs a
smooth geometric path (a spline through the waypoints), which cuts the corners and leaves the validated
segments. Ruckig computes, per segment, the time-optimal jerk-limited motion from rest to rest; with
``Synchronization.Phase`` every joint follows the same normalised profile, so q(t) = q_a + s(t) (q_b - q_a)
with s monotone from 0 to 1: exactly the straight segment, at every instant (checked in
tests/test_planning_time_parameterization.py). For each joint |dq/dt| <= v_max, |d2q/dt2| <= a_max and
|d3q/dt3| <= j_max hold, velocity and acceleration are zero at every vertex, so the trajectory starts and
ends at rest. The cost of stopping at vertices is small because the shortcut paths have few of them
(typically 1-3 interior vertices).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from ruckig import InputParameter, Result, Ruckig, Synchronization, Trajectory


class TimeParameterizationError(RuntimeError):
    """Ruckig could not compute a segment (invalid limits or input); the path is not executed."""


@dataclass(frozen=True)
class JointTrajectory:
    """Piecewise rest-to-rest trajectory through ``waypoints`` (k, n); ``segment_start_s[i]`` is when
    segment i (waypoint i -> i+1) begins; ``duration_s`` is the total."""

    waypoints: np.ndarray
    segments: tuple[Trajectory, ...]
    segment_start_s: np.ndarray
    duration_s: float

    def _locate(self, t_s: float) -> tuple[int, float]:
        if not self.segments:
            return -1, 0.0
        t = min(max(float(t_s), 0.0), self.duration_s)
        i = int(np.searchsorted(self.segment_start_s, t, side="right") - 1)
        i = min(max(i, 0), len(self.segments) - 1)
        return i, min(t - float(self.segment_start_s[i]), self.segments[i].duration)

    def sample(self, t_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(position, velocity, acceleration) at ``t_s`` (clamped to [0, duration])."""
        i, tau = self._locate(t_s)
        if i < 0:
            z = np.zeros(self.waypoints.shape[1])
            return self.waypoints[0].copy(), z, z.copy()
        p, v, a = self.segments[i].at_time(tau)
        return np.array(p), np.array(v), np.array(a)

    def position(self, t_s: float) -> np.ndarray:
        return self.sample(t_s)[0]

    def segment_at(self, t_s: float) -> int:
        return max(self._locate(t_s)[0], 0)


def parameterize(
    waypoints: np.ndarray, max_velocity: np.ndarray, max_acceleration: np.ndarray, max_jerk: np.ndarray
) -> JointTrajectory:
    """Rest-to-rest phase-synchronised Ruckig trajectory through every waypoint (see module docstring)."""
    waypoints = np.asarray(waypoints, dtype=float)
    n = waypoints.shape[1]
    vmax, amax, jmax = (
        np.broadcast_to(np.asarray(x, dtype=float), (n,)) for x in (max_velocity, max_acceleration, max_jerk)
    )
    if np.any(vmax <= 0) or np.any(amax <= 0) or np.any(jmax <= 0):
        raise TimeParameterizationError("velocity, acceleration and jerk limits must all be positive")
    otg = Ruckig(n)
    zero = [0.0] * n
    segments: list[Trajectory] = []
    starts: list[float] = []
    t = 0.0
    for q_a, q_b in zip(waypoints[:-1], waypoints[1:], strict=True):
        if np.max(np.abs(q_b - q_a)) < 1e-12:
            continue
        inp = InputParameter(n)
        inp.current_position = q_a.tolist()
        inp.current_velocity = zero
        inp.current_acceleration = zero
        inp.target_position = q_b.tolist()
        inp.target_velocity = zero
        inp.target_acceleration = zero
        inp.max_velocity = vmax.tolist()
        inp.max_acceleration = amax.tolist()
        inp.max_jerk = jmax.tolist()
        inp.synchronization = Synchronization.Phase
        traj = Trajectory(n)
        result = otg.calculate(inp, traj)
        if result not in (Result.Working, Result.Finished):
            raise TimeParameterizationError(f"Ruckig failed on a segment: {result}")
        segments.append(traj)
        starts.append(t)
        t += traj.duration
    kept = [waypoints[0]] + [
        waypoints[i + 1]
        for i in range(len(waypoints) - 1)
        if np.max(np.abs(waypoints[i + 1] - waypoints[i])) >= 1e-12
    ]
    return JointTrajectory(np.array(kept), tuple(segments), np.array(starts), t)
