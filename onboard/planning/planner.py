"""Configuration-switch planner (paper 4.4, 5.3): request checks, RRT-Connect, dense re-validation, timing.

``SwitchPlanner.plan(q_start, request)`` is synchronous pure computation (no threads, no I/O); the worker
thread (``switch.py``) runs it off the control loop. Steps:

1. Check the request: vector shapes, preset names, joint limits of start and goal, clearance of start (the
   error names the closest pair) and goal. Any failure raises a named :class:`PlanningError`: no motion.
2. RRT-Connect over the free joints (both arms: 12; one arm locked: 6) with validity "within limits and
   d >= threshold + pad" (``validity.py``), where pad = min(clearance_pad_m, the start's and goal's own
   margins) so that a start or goal that is valid but nearer than threshold + clearance_pad_m is still
   reachable.
3. Shortcut the path (``rrt_connect.py``), then re-validate every state at ``dense_step_rad`` with the exact
   minimum distance (``dense_validation.py``). A path that fails is discarded and the search repeated while
   the budget lasts; none that passes within the budget is :class:`NoPathFoundError`.
4. Time-parameterise (``time_parameterization.py``) within ``velocity_scaling`` x URDF velocity limits and
   ``acceleration_scaling`` x ``acceleration_limit_rad_s2``, from rest to rest.

Thread safety: a RobotModel holds its own Pinocchio data, so give the planner a model instance of its own (the
worker does), never the control loop's.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from onboard.model.presets import Presets
from onboard.model.robot_model import RobotModel
from onboard.planning.config import PlannerConfig
from onboard.planning.dense_validation import WALL_TOLERANCE_M, DenseCheck, validate_dense
from onboard.planning.errors import (
    GoalInCollisionError,
    GoalOutsideLimitsError,
    GoalOutsideWallsError,
    NoPathFoundError,
    PlanningCancelledError,
    StartInCollisionError,
    StartOutsideLimitsError,
)
from onboard.planning.random_configuration import random_safe_configuration
from onboard.planning.request import SwitchRequest, check_configuration, resolve_goal
from onboard.planning.rrt_connect import JointBox, plan_rrt_connect
from onboard.planning.time_parameterization import JointTrajectory, parameterize
from onboard.planning.validity import StateValidity
from onboard.safety.config import SafetyConfig
from onboard.safety.walls import Walls


@dataclass(frozen=True)
class PlannedPath:
    """A validated, timed configuration switch. ``waypoints``: (k, nq) full configurations, start first."""

    waypoints: np.ndarray
    trajectory: JointTrajectory
    dense: DenseCheck
    goal: np.ndarray
    attempts: int  # RRT-Connect runs (> 1 when a path failed dense re-validation)
    dense_failures: int
    search_time_s: float  # RRT-Connect + shortcutting, all attempts
    validation_time_s: float  # dense re-validation, all attempts
    total_time_s: float  # the whole request, checks included
    threshold_m: float = 0.05  # clearance this path keeps (below the nominal one only if the start was nearer)
    ground_threshold_m: float = 0.02

    @property
    def length_rad(self) -> float:
        """Joint-space length: sum over segments of the L2 norm of the joint change."""
        return float(np.sum(np.linalg.norm(np.diff(self.waypoints, axis=0), axis=1)))


def joint_limit_error(model: RobotModel, q: np.ndarray, what: str, cls: type) -> Exception | None:
    bad = np.nonzero((q < model.lower) | (q > model.upper))[0]
    if not bad.size:
        return None
    i = int(bad[0])
    return cls(
        f"{what}: {model.joint_names[i]} = {q[i]:.4f} rad is outside [{model.lower[i]:.4f}, "
        f"{model.upper[i]:.4f}]; choose a {what} within the joint limits"
    )


class SwitchPlanner:
    def __init__(
        self,
        model: RobotModel,
        presets: Presets | None = None,
        config: PlannerConfig | None = None,
        threshold_m: float = 0.05,
        ground_threshold_m: float = 0.02,
        safety: SafetyConfig | None = None,
    ) -> None:
        """``safety``: the supervisor's config. With it, paths stay inside its walls, and a start that is already
        nearer than the threshold (the supervisor lets teleop stop anywhere down to d0) is accepted down to
        ``d0``; the path then keeps at least the start's own clearance and never less than d0."""
        self.model = model
        self.floor_m = safety.d0_m if safety is not None else threshold_m
        self.ground_floor_m = safety.ground_d0_m if safety is not None else ground_threshold_m
        self.presets = presets
        self.config = config or PlannerConfig()
        # with the safety config, planned paths also stay inside the supervisor's workspace walls
        walls = Walls(model, safety, 0.005) if safety is not None else None
        self.validity = StateValidity(model, threshold_m, ground_threshold_m, walls)

    # ------------------------------------------------------------------ checks
    def check_request(self, q_start: np.ndarray, request: SwitchRequest) -> np.ndarray:
        """Step 1 of the module docstring; returns the full goal configuration."""
        m = self.model
        q_start = check_configuration(m, q_start, "start configuration")
        if request.random_seed is not None:
            # paper 5.3: a random configuration that is safe (thresholds + pad) and inside the walls
            rng = np.random.default_rng(request.random_seed)
            request = replace(request, goal_q=random_safe_configuration(m, self.validity, rng, q_start,
                                                                        margin_rad=self.config.joint_margin_rad),
                              random_seed=None)
        goal = resolve_goal(m, self.presets, q_start, request)
        err = joint_limit_error(m, q_start, "start configuration", StartOutsideLimitsError)
        if err:
            raise err
        err = joint_limit_error(m, goal, "goal", GoalOutsideLimitsError)
        if err:
            raise err
        robot, ground = self.validity.clearance(q_start)
        for bad, floor in ((robot, self.floor_m), (ground, self.ground_floor_m)):
            if bad.distance_m < floor:
                raise StartInCollisionError(
                    f"the arms are in collision now: {bad.body_arm} - {bad.body_other} at {bad.distance_m:.4f} m "
                    f"(below {floor:.3f} m); move them apart in joint mode first",
                    bad.pair,
                    bad.distance_m,
                )
        bad = self.validity.violation(goal)
        if bad is not None:
            raise GoalInCollisionError(
                f"goal ({request.describe()}) is in collision: {bad.body_arm} - {bad.body_other} at "
                f"{bad.distance_m:.4f} m (threshold {self._threshold_for(bad):.3f} m); choose another goal"
            )
        excess, frame = self.validity.wall_excess(goal)
        if excess > WALL_TOLERANCE_M:
            raise GoalOutsideWallsError(
                f"goal ({request.describe()}) puts {frame} {excess:.3f} m outside its workspace walls; "
                "choose another goal or widen the walls (safety.*_wall_*_m)"
            )
        return goal

    def _threshold_for(self, r) -> float:
        return self.validity.ground_threshold_m if r.body_other == "ground" else self.validity.threshold_m

    # ------------------------------------------------------------------ planning
    def plan(
        self,
        q_start: np.ndarray,
        request: SwitchRequest,
        should_stop: Callable[[], bool] = lambda: False,
        budget_s: float | None = None,
    ) -> PlannedPath:
        t0 = time.perf_counter()
        cfg = self.config
        deadline = t0 + (cfg.budget_s if budget_s is None else budget_s)
        goal = self.check_request(q_start, request)
        q_start = np.asarray(q_start, dtype=float)
        m = self.model
        free = (
            m.planning_q_indices
            if request.lock is None
            else np.concatenate([m.arm_q_indices[a] for a in m.arm_q_indices if a != request.lock])
        )
        # search inside the limits by the joint gate's margin, widened to contain start and goal themselves
        lo = np.minimum(m.lower[free] + cfg.joint_margin_rad, np.minimum(q_start[free], goal[free]))
        hi = np.maximum(m.upper[free] - cfg.joint_margin_rad, np.maximum(q_start[free], goal[free]))
        box = JointBox(free, lo, hi)
        # a start inside the limited zone (d0 <= d < threshold): keep at least its own clearance (1 mm less, for
        # numerical slack), never less than d0
        d_robot, d_ground = (r.distance_m for r in self.validity.clearance(q_start))
        thr = min(self.validity.threshold_m, max(self.floor_m, d_robot - 1e-3))
        gthr = min(self.validity.ground_threshold_m, max(self.ground_floor_m, d_ground - 1e-3))
        validity = (self.validity if (thr, gthr) == (self.validity.threshold_m, self.validity.ground_threshold_m)
                    else StateValidity(m, thr, gthr, self.validity.walls))
        # the pad is at most half the start's and goal's own margins, so both stay strictly valid
        pad = max(0.0, min(cfg.clearance_pad_m, *(0.5 * x for x in (*validity.margins_m(q_start),
                                                                    *validity.margins_m(goal)))))
        # a start at a wall (within its tolerance) is valid: the pad may go down to minus that tolerance
        def wall_room(e: float) -> float:  # inside (e < 0): half the room; at/over the wall: just its excess
            return -0.5 * e if e < 0 else -e - 1e-4

        wall_pad = max(-WALL_TOLERANCE_M - 1e-4, min(cfg.clearance_pad_m, wall_room(validity.wall_excess(q_start)[0]),
                                                     wall_room(validity.wall_excess(goal)[0])))
        template = q_start.copy()

        def is_valid(x: np.ndarray) -> bool:
            q = template.copy()
            q[free] = x
            return validity.is_clear(q, pad, wall_pad)

        attempts = 0
        dense_failures = 0
        search_s = 0.0
        validate_s = 0.0
        last = "no attempt"
        while True:
            if should_stop():
                raise PlanningCancelledError(f"switch ({request.describe()}) cancelled before a path was found")
            remaining = deadline - time.perf_counter()
            if remaining <= 0.0:
                break
            attempts += 1
            if np.max(np.abs(goal - q_start)) < 1e-12:
                waypoints = q_start[None, :].copy()
            else:
                out = plan_rrt_connect(
                    box,
                    q_start[free],
                    goal[free],
                    is_valid,
                    cfg.motion_check_step_rad,
                    cfg.rrt_range_rad,
                    cfg.simplify_time_s,
                    remaining,
                    should_stop,
                )
                search_s += out.solve_time_s + out.simplify_time_s
                if not out.solved:
                    last = f"RRT-Connect: {out.status}"
                    if should_stop():
                        raise PlanningCancelledError(f"switch ({request.describe()}) cancelled before a path was found")
                    break
                waypoints = np.repeat(template[None, :], len(out.waypoints), axis=0)
                waypoints[:, free] = out.waypoints
                waypoints[-1] = np.where(np.isin(np.arange(m.nq), free), goal, template)
            tv = time.perf_counter()
            dense = validate_dense(validity, waypoints, cfg.dense_step_rad)
            validate_s += time.perf_counter() - tv
            if not dense.ok:
                dense_failures += 1
                last = f"dense re-validation: {dense.describe()}"
                continue
            trajectory = parameterize(
                waypoints,
                cfg.velocity_scaling * m.velocity_limit,
                cfg.acceleration_scaling * cfg.acceleration_limit_rad_s2,
                cfg.jerk_limit_rad_s3,
            )
            return PlannedPath(
                waypoints,
                trajectory,
                dense,
                goal,
                attempts,
                dense_failures,
                search_s,
                validate_s,
                time.perf_counter() - t0,
                thr,
                gthr,
            )
        raise NoPathFoundError(
            f"no collision-free path for ({request.describe()}) within {deadline - t0:.2f} s "
            f"({attempts} attempt(s), last: {last}); try another goal or move the arms apart first"
        )
