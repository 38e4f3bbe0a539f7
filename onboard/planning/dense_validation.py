"""Dense re-validation of a joint path (issue 4: "every 0.5 deg of joint motion, or finer").

A path is a polyline through waypoints q_0 .. q_k in joint space, executed segment by segment on straight
lines (the time parameterisation keeps every joint on the segment, see ``time_parameterization.py``). Each
segment q_a -> q_b is split into n = ceil(max_i |q_b,i - q_a,i| / step) equal parts, so consecutive checked
states differ by at most ``step`` in every joint, and every state q_a + (j/n)(q_b - q_a), j = 0..n, is
checked with the exact minimum distance (:meth:`StateValidity.violation`). A path with any state nearer than
a threshold is rejected.

``fast=True`` (what the planner uses) checks the same states with the yes/no clearance check at the
thresholds themselves (``StateValidity.is_clear`` with no pad: conservative by ``SLACK_M``, cross-checked
against the exact distances in ``tests/test_planning_collision_check.py``) and computes the exact distance
only at a state it rejects, to name the pair. Its reported minimum distances are then the thresholds the
path was proven to keep (lower bounds), not measured minima (``DenseCheck.exact`` False). The exact form
stays the tests' and the benchmark's independent oracle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from onboard.planning.validity import StateValidity


def segment_steps(q_a: np.ndarray, q_b: np.ndarray, step_rad: float) -> int:
    """Number of equal parts so that no joint moves more than ``step_rad`` between checked states (>= 1)."""
    return max(1, math.ceil(float(np.max(np.abs(np.asarray(q_b) - np.asarray(q_a)))) / step_rad - 1e-12))


def densify(waypoints: np.ndarray, step_rad: float) -> np.ndarray:
    """Every state that dense validation checks, endpoints included, shape (m, n)."""
    waypoints = np.asarray(waypoints, dtype=float)
    if len(waypoints) == 1:
        return waypoints.copy()
    parts = [waypoints[:1]]
    for q_a, q_b in zip(waypoints[:-1], waypoints[1:], strict=True):
        n = segment_steps(q_a, q_b, step_rad)
        s = np.arange(1, n + 1)[:, None] / n
        parts.append(q_a + s * (q_b - q_a))
    return np.concatenate(parts)


WALL_TOLERANCE_M = 5e-4  # = safety.wall_tolerance_m: a frame this far outside a wall still counts as inside


@dataclass(frozen=True)
class DenseCheck:
    """Outcome of :func:`validate_dense`. Distances cover the states checked (all of them when ``ok``)."""

    ok: bool
    n_states: int
    min_robot_distance_m: float
    min_ground_distance_m: float
    bad_q: np.ndarray | None = None  # first state nearer than a threshold
    bad_pair: tuple[str, str] | None = None
    bad_distance_m: float | None = None
    bad_segment: int | None = None  # index of the segment (waypoint i -> i+1) holding it
    outside_limits: bool = False  # the bad state is outside the joint limits
    exact: bool = True  # False: minimum distances are the thresholds proven (fast=True), not measured

    def describe(self) -> str:
        if self.ok:
            return (
                f"{self.n_states} states clear: closest {self.min_robot_distance_m:.4f} m to the robot, "
                f"{self.min_ground_distance_m:.4f} m to the ground"
            )
        if self.outside_limits:
            return f"segment {self.bad_segment} leaves the joint limits"
        return (
            f"segment {self.bad_segment}: {self.bad_pair[0]} - {self.bad_pair[1]} "
            f"at {self.bad_distance_m:.4f} m (below the threshold)"
        )


def validate_dense(validity: StateValidity, waypoints: np.ndarray, step_rad: float, fast: bool = False) -> DenseCheck:
    """Check every state of the polyline at ``step_rad`` (see module docstring); stops at the first bad
    one."""
    waypoints = np.asarray(waypoints, dtype=float)
    if fast:
        return _validate_dense_fast(validity, waypoints, step_rad)
    min_robot = math.inf
    min_ground = math.inf
    n_states = 0
    segments = (
        [(0, waypoints[0], waypoints[0])]
        if len(waypoints) == 1
        else [(i, waypoints[i], waypoints[i + 1]) for i in range(len(waypoints) - 1)]
    )
    for seg, q_a, q_b in segments:
        n = segment_steps(q_a, q_b, step_rad)
        for j in range(0 if seg == 0 else 1, n + 1):
            q = q_a + (j / n) * (q_b - q_a)
            n_states += 1
            if not validity.within_limits(q):
                return DenseCheck(False, n_states, min_robot, min_ground, q, None, None, seg, outside_limits=True)
            excess, frame = validity.wall_excess(q)
            if excess > WALL_TOLERANCE_M:
                return DenseCheck(False, n_states, min_robot, min_ground, q, (frame, "wall"), -excess, seg)
            robot, ground = validity.clearance(q)
            min_robot = min(min_robot, robot.distance_m)
            min_ground = min(min_ground, ground.distance_m)
            if robot.distance_m < validity.threshold_m:
                return DenseCheck(False, n_states, min_robot, min_ground, q, robot.pair, robot.distance_m, seg)
            if ground.distance_m < validity.ground_threshold_m:
                return DenseCheck(False, n_states, min_robot, min_ground, q, ground.pair, ground.distance_m, seg)
    return DenseCheck(True, n_states, min_robot, min_ground)


def _validate_dense_fast(validity: StateValidity, waypoints: np.ndarray, step_rad: float) -> DenseCheck:
    states = densify(waypoints, step_rad)
    seg_of = np.zeros(len(states), dtype=int)
    if len(waypoints) > 1:
        counts = [segment_steps(a, b, step_rad) for a, b in zip(waypoints[:-1], waypoints[1:], strict=True)]
        seg_of[1:] = np.repeat(np.arange(len(counts)), counts)
    lo, hi = validity.model.lower, validity.model.upper
    inside = np.all((states >= lo) & (states <= hi), axis=1)
    check = validity.clear_check(0.0, -WALL_TOLERANCE_M)
    for n, q in enumerate(states):
        if not inside[n]:
            return DenseCheck(False, n + 1, math.nan, math.nan, q, None, None, int(seg_of[n]), outside_limits=True,
                              exact=False)
        if check.check(q) is None:
            continue
        excess, frame = validity.wall_excess(q)
        if excess > WALL_TOLERANCE_M:
            return DenseCheck(False, n + 1, math.nan, math.nan, q, (frame, "wall"), -excess, int(seg_of[n]),
                              exact=False)
        robot, ground = validity.clearance(q)
        bad = robot if robot.distance_m - validity.threshold_m <= ground.distance_m - validity.ground_threshold_m \
            else ground
        return DenseCheck(False, n + 1, robot.distance_m, ground.distance_m, q, bad.pair, bad.distance_m,
                          int(seg_of[n]), exact=False)
    return DenseCheck(True, len(states), validity.threshold_m, validity.ground_threshold_m, exact=False)
