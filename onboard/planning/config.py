"""Configuration of the configuration-switch planner (TOML section ``[planning]``).

The self-collision thresholds (0.05 m to the robot, a smaller one to the ground) are not here: they belong
to the safety configuration and are handed to :class:`onboard.planning.planner.SwitchPlanner` as plain
numbers, so the planner plans against exactly what the supervisor enforces (paper 4.3, threshold 0.05 m).

Why these defaults (measured in ``bench/bench_planner.py``, see docs/notes/issue-4.md):

- ``motion_check_step_rad`` (OMPL's motion-validation resolution, as a joint-space L2 distance; converted to
  OMPL's fraction of the space's maximum extent at set-up). Between two checked states no joint moves more
  than this, so a point at radius r from a joint moves at most about r * step: 0.02 rad is 10 mm at 0.5 m.
  Together with ``clearance_pad_m`` (the planner keeps this much more than the threshold) that makes paths
  that pass the dense re-validation the norm, while a long edge still costs only ~50 checks per rad.
- ``dense_step_rad``: the re-validation step of the issue, 0.5 deg of joint motion (maximum over joints) or
  finer; the range enforces it.
- velocity and acceleration scaling: fractions of the URDF velocity limits and of
  ``acceleration_limit_rad_s2`` (the URDF has no acceleration limits); a configuration switch is not a race
  and the supervisor's gate must never have to clip it.
- ``algorithm``: the OMPL planner after the roadmap; RRT-Connect (the paper's) measured best of the ones
  compared in ``bench/bench_planner.py`` (docs/notes/issue-14.md).
- ``roadmap_nodes``: size of the roadmap of the walled free space built at start-up (``roadmap.py``; 0: none);
  ``disconnected_search_s``: how long RRT-Connect still searches when the roadmap says start and goal are in
  different components, before the switch is refused with the reason (a roadmap can miss a passage).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from onboard.config import ConfigError, choice, rng

HALF_DEGREE_RAD = math.radians(0.5)


@dataclass(frozen=True)
class PlannerConfig:
    budget_s: float = field(default=2.0, metadata=rng(0.05, 30.0))  # wall time for the whole plan request
    # a request that found no path within its budget is tried again this many times (RRT-Connect is
    # randomised: a second run often succeeds where the first ran out of time), each with a full budget
    retries: int = field(default=1, metadata=rng(0, 5))
    motion_check_step_rad: float = field(default=0.02, metadata=rng(0.001, 0.2))
    clearance_pad_m: float = field(default=0.005, metadata=rng(0.0, 0.05))
    rrt_range_rad: float = field(default=1.0, metadata=rng(0.0, 10.0))  # RRT-Connect step; 0: OMPL's default
    simplify_time_s: float = field(default=0.05, metadata=rng(0.0, 5.0))  # upper bound for shortcutting
    dense_step_rad: float = field(default=HALF_DEGREE_RAD, metadata=rng(1e-4, HALF_DEGREE_RAD))
    velocity_scaling: float = field(default=0.5, metadata=rng(0.01, 1.0))
    acceleration_scaling: float = field(default=0.5, metadata=rng(0.01, 1.0))
    acceleration_limit_rad_s2: float = field(default=2.0, metadata=rng(0.01, 100.0))
    jerk_limit_rad_s3: float = field(default=20.0, metadata=rng(0.1, 10_000.0))
    # keep this far inside the joint limits (the supervisor's joint gate margin, safety.joint_margin_rad)
    joint_margin_rad: float = field(default=0.02, metadata=rng(0.0, 0.5))
    resume_tolerance_rad: float = field(default=0.02, metadata=rng(0.0, 0.5))  # beyond: re-plan on resume
    goal_tolerance_rad: float = field(default=0.001, metadata=rng(1e-6, 0.1))  # arrived: done
    tracking_tolerance_rad: float = field(default=0.2, metadata=rng(0.001, 2.0))  # measured vs desired: abort
    algorithm: str = field(default="RRTConnect",
                           metadata=choice("RRTConnect", "RRT", "BKPIECE1", "LBKPIECE1", "KPIECE1", "AORRTC"))
    roadmap_nodes: int = field(default=1200, metadata=rng(0, 20_000))
    roadmap_cache: bool = True  # keep the roadmap on disk (keyed by a hash of model, walls and settings)
    disconnected_search_s: float = field(default=0.3, metadata=rng(0.0, 30.0))

    def validate(self) -> None:
        if self.simplify_time_s >= self.budget_s:
            raise ConfigError(
                f"planning.simplify_time_s = {self.simplify_time_s}: must be below planning.budget_s ({self.budget_s})"
            )
        # a dense step coarser than the planner's own motion check would make re-validation weaker than
        # planning
        if self.dense_step_rad > self.motion_check_step_rad:
            raise ConfigError(
                f"planning.dense_step_rad = {self.dense_step_rad}: must not exceed "
                f"planning.motion_check_step_rad ({self.motion_check_step_rad})"
            )
