"""State validity for configuration switches: joint limits and clearance (paper 4.3-4.4).

A configuration ``q`` (all 16 model joints, :attr:`RobotModel.joint_names` order) is valid when every joint is
within its limits and

    d_robot(q)  >= threshold_m         (each arm vs the other arm, base, tracks, flippers, its own far links)
    d_ground(q) >= ground_threshold_m  (each arm vs the ground plane z = 0)

with the pairs of :class:`RobotModel` (SRDF-disabled pairs skipped), i.e. the pairs the supervisor watches,
and, when ``walls`` is given, every walled frame (tools and the configured extra frames) inside its arm's
workspace box and radial bound (paper eq. 2-4), computed by the supervisor's own :class:`Walls`: a planned
path the supervisor would stop at a wall is no path.
The planner searches with the thresholds raised by a small pad (:meth:`is_clear`: a yes/no
:class:`~onboard.model.collision_check.ClearanceCheck`, the compiled kernel where it is built, else the
pure-Python one; both are conservative by ``SLACK_M`` and cross-checked against the exact distances in
``tests/test_planning_collision_check.py``); the exact check (:meth:`violation`) uses the minimum distance
itself (:meth:`RobotModel.min_distance_all`, the same distances as the supervisor's ``min_distance`` per arm).
"""

from __future__ import annotations

import numpy as np

from onboard.model.collision_check import Blocker, ClearanceCheck, clearance_check
from onboard.model.robot_model import DistanceResult, RobotModel
from onboard.safety.walls import Walls


class StateValidity:
    def __init__(self, model: RobotModel, threshold_m: float = 0.05, ground_threshold_m: float = 0.02,
                 walls: Walls | None = None, check: ClearanceCheck | None = None) -> None:
        """``check``: the yes/no check to use (shared between validities of one model: it is rebuilt only
        when not given); its margins are set per call of :meth:`is_clear`."""
        if not (threshold_m > 0.0 and ground_threshold_m > 0.0):
            raise ValueError(f"thresholds must be positive, got robot {threshold_m} m, ground {ground_threshold_m} m")
        self.model = model
        self.threshold_m = float(threshold_m)
        self.ground_threshold_m = float(ground_threshold_m)
        if walls is not None and walls.model is not model:
            raise ValueError("walls must be built on the same RobotModel instance as the validity checker")
        self.walls = walls
        self.check = check if check is not None else clearance_check(model, walls)
        if self.check.walls is not walls:
            raise ValueError("the clearance check must be built with the same walls as the validity checker")

    def wall_excess(self, q: np.ndarray) -> tuple[float, str]:
        """(largest distance (m) of a walled frame outside its box or radial bound, that frame); <= 0 inside.
        Without walls: (-inf, "")."""
        if self.walls is None:
            return -np.inf, ""
        self.model.forward(q)
        ex = self.walls.excess(self.walls.positions())
        k = int(np.argmax(ex))
        return float(ex[k]), self.walls.frames[k][1]

    def within_walls(self, q: np.ndarray, pad_m: float = 0.0) -> bool:
        return self.wall_excess(q)[0] <= -pad_m

    def within_limits(self, q: np.ndarray) -> bool:
        return self.model.within_limits(q)

    def clear_check(self, pad_m: float = 0.0, wall_pad_m: float = 0.0) -> ClearanceCheck:
        """The yes/no check with margins threshold + ``pad_m`` and walls ``wall_pad_m`` inside."""
        return self.check.use(self.threshold_m + pad_m, self.ground_threshold_m + pad_m, wall_pad_m)

    def blocker(self, q: np.ndarray, pad_m: float = 0.0, wall_pad_m: float = 0.0) -> Blocker | None:
        """What makes ``q`` invalid for :meth:`is_clear` (the first pair or walled frame found), or None."""
        return self.clear_check(pad_m, wall_pad_m).check(q)

    def is_clear(self, q: np.ndarray, pad_m: float = 0.0, wall_pad_m: float = 0.0) -> bool:
        """No pair closer than its threshold + ``pad_m`` (fast: stops at the first pair that is), and every
        walled frame at least ``wall_pad_m`` inside its walls."""
        return self.clear_check(pad_m, wall_pad_m).check(q) is None

    def clearance(self, q: np.ndarray) -> tuple[DistanceResult, DistanceResult]:
        """(closest robot pair, closest ground pair) over both arms."""
        return self.model.min_distance_all(q)

    def margins_m(self, q: np.ndarray) -> tuple[float, float]:
        """How far beyond the thresholds ``q`` is: (d_robot - threshold, d_ground - ground threshold)."""
        robot, ground = self.clearance(q)
        return robot.distance_m - self.threshold_m, ground.distance_m - self.ground_threshold_m

    def violation(self, q: np.ndarray) -> DistanceResult | None:
        """The closest pair that is nearer than its threshold (robot pairs first), or None if ``q`` is
        clear."""
        robot, ground = self.clearance(q)
        if robot.distance_m < self.threshold_m:
            return robot
        if ground.distance_m < self.ground_threshold_m:
            return ground
        return None
