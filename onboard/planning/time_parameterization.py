"""Time parameterisation of a validated polyline: rest to rest on every segment, with Ruckig.

Why Ruckig (https://github.com/pantor/ruckig, Berscheid & Kroeger, RSS 2021) and not TOPP-RA: the path that
was re-validated densely is the polyline itself, so the executed motion must stay *on* it. TOPP-RA needs a
smooth geometric path (a spline through the waypoints), which cuts the corners and leaves the validated
segments. Per segment q_a -> q_b (d = q_b - q_a) we let Ruckig compute the time-optimal jerk-limited profile
of the scalar path parameter s from rest at 0 to rest at 1 with

    v_s = min_i v_max,i / |d_i|,   a_s = min_i a_max,i / |d_i|,   j_s = min_i j_max,i / |d_i|

and execute q(t) = q_a + s(t) d. So the motion is exactly the straight segment (not only within Ruckig's
phase-synchronisation numerics, which measured ~1e-5 rad off the line), |dq_i/dt| = |d_i| |ds/dt| <= v_max,i
and likewise for acceleration and jerk, and velocity and acceleration are zero at every vertex: the trajectory
starts and ends at rest (checked in tests/test_planning_time_parameterization.py). The cost of stopping at
vertices is small because the shortcut paths have few of them (typically 1-3 interior vertices).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from ruckig import InputParameter, Result, Ruckig, Trajectory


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
        q_a, d = self.waypoints[i], self.waypoints[i + 1] - self.waypoints[i]
        p, v, a = self.segments[i].at_time(tau)
        return q_a + p[0] * d, v[0] * d, a[0] * d

    def position(self, t_s: float) -> np.ndarray:
        return self.sample(t_s)[0]

    def segment_at(self, t_s: float) -> int:
        return max(self._locate(t_s)[0], 0)


def parameterize(
    waypoints: np.ndarray, max_velocity: np.ndarray, max_acceleration: np.ndarray, max_jerk: np.ndarray
) -> JointTrajectory:
    """Rest-to-rest Ruckig trajectory along every segment of the polyline (see module docstring)."""
    waypoints = np.asarray(waypoints, dtype=float)
    n = waypoints.shape[1]
    vmax, amax, jmax = (
        np.broadcast_to(np.asarray(x, dtype=float), (n,)) for x in (max_velocity, max_acceleration, max_jerk)
    )
    if np.any(vmax <= 0) or np.any(amax <= 0) or np.any(jmax <= 0):
        raise TimeParameterizationError("velocity, acceleration and jerk limits must all be positive")
    otg = Ruckig(1)
    segments: list[Trajectory] = []
    starts: list[float] = []
    kept = [waypoints[0]]
    t = 0.0
    for q_b in waypoints[1:]:
        d = np.abs(q_b - kept[-1])
        if np.max(d) < 1e-12:
            continue
        moving = d > 1e-15
        inp = InputParameter(1)
        inp.current_position, inp.current_velocity, inp.current_acceleration = [0.0], [0.0], [0.0]
        inp.target_position, inp.target_velocity, inp.target_acceleration = [1.0], [0.0], [0.0]
        inp.max_velocity = [float(np.min(vmax[moving] / d[moving]))]
        inp.max_acceleration = [float(np.min(amax[moving] / d[moving]))]
        inp.max_jerk = [float(np.min(jmax[moving] / d[moving]))]
        traj = Trajectory(1)
        result = otg.calculate(inp, traj)
        if result not in (Result.Working, Result.Finished):
            raise TimeParameterizationError(f"Ruckig failed on a segment: {result}")
        segments.append(traj)
        starts.append(t)
        kept.append(q_b)
        t += traj.duration
    return JointTrajectory(np.array(kept), tuple(segments), np.array(starts), t)
