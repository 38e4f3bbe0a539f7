"""Execution of a planned switch as a motion source (issue 4: "a motion source like the joystick").

Pure logic, called once per control tick: ``step(now_s, q_measured, motion_allowed)`` returns the
configuration to request from the supervisor this tick (``MotionRequest(source="trajectory",
q_desired=...)``), or None for "nothing to request, hold". It never talks to motors.

- Running: q_desired = trajectory(now - t0).
- ``motion_allowed`` False (deadman released): paused; returns None, the supervisor holds the arms.
- Resume (``motion_allowed`` True again): the arms stopped somewhere near segment i of the polyline. Project
  q_measured on that segment, q_p = q_a + s (q_b - q_a) with s = clip(<q_m - q_a, d> / <d, d>, 0, 1). If
  max_i |q_m,i - q_p,i| <= resume_tolerance_rad, and the short connector q_m -> q_p passes dense validation,
  the remaining polyline [q_m, q_p, q_{i+1}, ..., q_goal] is re-timed from rest and followed; otherwise the
  state becomes NEEDS_REPLAN (the arms moved: the owner plans again from where they are).
- Tracking: if the arms lag the desired configuration by more than ``tracking_tolerance_rad`` (e.g. the
  supervisor is holding them), the executor aborts rather than run ahead.
- Done: when the trajectory time is over and the measured configuration is within ``goal_tolerance_rad`` of the
  goal (until then the goal is requested).
- ``abort(reason)`` (e-stop, stale operator input): stops for good; returns None from then on.
"""

from __future__ import annotations

import enum

import numpy as np

from onboard.planning.config import PlannerConfig
from onboard.planning.dense_validation import validate_dense
from onboard.planning.time_parameterization import JointTrajectory, parameterize
from onboard.planning.validity import StateValidity


class ExecutorState(enum.Enum):
    READY = "ready"  # not started yet
    RUNNING = "running"
    PAUSED = "paused"
    NEEDS_REPLAN = "needs_replan"
    DONE = "done"
    ABORTED = "aborted"


def polyline_length(waypoints: np.ndarray) -> float:
    return float(np.sum(np.linalg.norm(np.diff(waypoints, axis=0), axis=1))) if len(waypoints) > 1 else 0.0


class TrajectoryExecutor:
    def __init__(
        self,
        waypoints: np.ndarray,
        trajectory: JointTrajectory,
        validity: StateValidity,
        config: PlannerConfig,
        velocity_limit: np.ndarray,
    ) -> None:
        self.validity = validity
        self.config = config
        self._vmax = config.velocity_scaling * np.asarray(velocity_limit, dtype=float)
        self._amax = config.acceleration_scaling * config.acceleration_limit_rad_s2
        self._waypoints = np.asarray(trajectory.waypoints, dtype=float)
        self._trajectory = trajectory
        self.goal = np.asarray(waypoints, dtype=float)[-1].copy()
        self._total_length = max(polyline_length(np.asarray(waypoints, dtype=float)), 1e-12)
        self._t0: float | None = None
        self._last_desired: np.ndarray | None = None
        self._last_t = 0.0
        self.state = ExecutorState.READY
        self.reason = ""
        self.pauses = 0
        self.resumes = 0

    # ------------------------------------------------------------------ observers
    @property
    def progress(self) -> float:
        """Fraction of the path's joint-space length covered so far, 0..1."""
        if self.state is ExecutorState.DONE:
            return 1.0
        if self._last_desired is None:
            return 0.0
        rest = self._remaining_from(self._last_desired)
        return float(min(1.0, max(0.0, 1.0 - rest / self._total_length)))

    def _remaining_from(self, q: np.ndarray) -> float:
        i = self._segment_index()
        return (
            float(np.linalg.norm(self._waypoints[i + 1] - q) + polyline_length(self._waypoints[i + 1 :]))
            if len(self._waypoints) > 1
            else 0.0
        )

    def _segment_index(self) -> int:
        if self._t0 is None or self._last_desired is None or not self._trajectory.segments:
            return 0
        return self._trajectory.segment_at(self._last_t - self._t0)

    @property
    def finished(self) -> bool:
        return self.state in (ExecutorState.DONE, ExecutorState.ABORTED, ExecutorState.NEEDS_REPLAN)

    # ------------------------------------------------------------------ commands
    def abort(self, reason: str) -> None:
        if self.state is not ExecutorState.DONE:
            self.state = ExecutorState.ABORTED
            self.reason = reason

    def step(self, now_s: float, q_measured: np.ndarray, motion_allowed: bool) -> np.ndarray | None:
        if self.state in (ExecutorState.DONE, ExecutorState.ABORTED, ExecutorState.NEEDS_REPLAN):
            return None
        q_measured = np.asarray(q_measured, dtype=float)
        if not motion_allowed:
            if self.state is ExecutorState.RUNNING:
                self.state = ExecutorState.PAUSED
                self.pauses += 1
                self.reason = "paused: motion not allowed (deadman released)"
            return None
        if self.state is ExecutorState.READY:
            self._t0 = now_s
            self.state = ExecutorState.RUNNING
        elif self.state is ExecutorState.PAUSED:
            if not self._resume(now_s, q_measured):
                return None
        elif self._last_desired is not None:
            lag = float(np.max(np.abs(q_measured - self._last_desired)))
            if lag > self.config.tracking_tolerance_rad:
                self.abort(
                    f"arms lag the planned path by {lag:.3f} rad (> {self.config.tracking_tolerance_rad} "
                    "rad); check the supervisor status and the drives"
                )
                return None
        self._last_t = now_s
        t = now_s - self._t0
        q = self._trajectory.position(t)
        self._last_desired = q
        if t >= self._trajectory.duration_s:
            # done once the arms are at the goal; until then keep requesting it (the supervisor may lag a tick)
            if float(np.max(np.abs(q_measured - self.goal))) <= self.config.goal_tolerance_rad:
                self.state = ExecutorState.DONE
                self.reason = "done"
            return self.goal.copy()
        return q

    def _resume(self, now_s: float, q_measured: np.ndarray) -> bool:
        i = self._segment_index()
        if len(self._waypoints) == 1:
            q_a = q_b = self._waypoints[0]
        else:
            q_a, q_b = self._waypoints[i], self._waypoints[i + 1]
        d = q_b - q_a
        dd = float(d @ d)
        s = 0.0 if dd < 1e-18 else float(np.clip((q_measured - q_a) @ d / dd, 0.0, 1.0))
        q_p = q_a + s * d
        deviation = float(np.max(np.abs(q_measured - q_p)))
        if deviation > self.config.resume_tolerance_rad:
            self.state = ExecutorState.NEEDS_REPLAN
            self.reason = (
                f"arms moved {deviation:.3f} rad off the path while paused "
                f"(> {self.config.resume_tolerance_rad} rad); re-planning from where they are"
            )
            return False
        rest = [q_measured, q_p] + list(self._waypoints[i + 1 :])
        check = validate_dense(self.validity, np.array(rest[:2]), self.config.dense_step_rad)
        if not check.ok:
            self.state = ExecutorState.NEEDS_REPLAN
            self.reason = f"path back from where the arms stopped is not clear ({check.describe()}); re-planning"
            return False
        self._trajectory = parameterize(np.array(rest), self._vmax, self._amax, self.config.jerk_limit_rad_s3)
        self._waypoints = self._trajectory.waypoints
        self._t0 = now_s
        self._last_t = now_s
        self._last_desired = q_measured.copy()
        self.state = ExecutorState.RUNNING
        self.resumes += 1
        self.reason = ""
        return True
