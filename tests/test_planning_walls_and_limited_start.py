"""Planned switches respect the supervisor's walls, and may start where teleop left the arms: inside the
limited zone (d0 <= d < threshold), never below d0."""

from __future__ import annotations

import numpy as np
import pytest

from onboard.planning.config import PlannerConfig
from onboard.planning.errors import GoalOutsideWallsError, StartInCollisionError
from onboard.planning.planner import SwitchPlanner
from onboard.planning.request import SwitchRequest
from onboard.safety.config import SafetyConfig
from onboard.safety.walls import Walls


@pytest.fixture(scope="module")
def planner(model, presets):
    s = SafetyConfig()
    pl = SwitchPlanner(model, presets, PlannerConfig(budget_s=30.0), s.threshold_m, s.ground_threshold_m, s)
    pl.max_states = 200_000  # a budget in validity checks: the same on a loaded machine
    return pl, s


def _limited_start(model, presets, target_m: float) -> np.ndarray:
    """Folded, with the long arm's shoulder tipped forward until the closest pair is at about target_m."""
    q = presets.configuration("folded", "folded")
    k = model.q_index("long_arm_shoulder")
    for a in np.linspace(q[k], q[k] + 1.2, 600):
        q2 = q.copy()
        q2[k] = a
        if model.min_distance(q2, "long_arm").distance_m <= target_m:
            return q2
    raise AssertionError("no limited-zone start found")


def test_a_goal_outside_the_walls_is_refused_naming_the_frame(planner, model, presets):
    pl, s = planner
    goal = presets.configuration("folded", "folded")
    goal[model.q_index("long_arm_elbow")] = 0.0  # long arm straight up: tool far above the 0.65 m wall
    with pytest.raises(GoalOutsideWallsError, match="long_arm_tool|long_arm_wrist1"):
        pl.plan(presets.configuration("folded", "folded"), SwitchRequest(goal_q=goal))


def test_every_state_of_a_planned_path_is_inside_the_walls(planner, model, presets):
    pl, s = planner
    path = pl.plan(presets.configuration("folded", "folded"), SwitchRequest(long_arm="extended",
                                                                            short_arm="extended"))
    walls = Walls(model, s, 0.005)
    for t in np.linspace(0.0, path.trajectory.duration_s, 300):
        model.forward(path.trajectory.position(t))
        assert np.max(walls.excess(walls.positions())) <= 5e-4


def test_a_start_in_the_limited_zone_plans_and_keeps_its_own_clearance(planner, model, presets):
    pl, s = planner
    q0 = _limited_start(model, presets, 0.045)
    d0 = model.min_distance(q0, "long_arm").distance_m
    assert s.d0_m <= d0 < s.threshold_m
    path = pl.plan(q0, SwitchRequest(long_arm="folded", short_arm="folded"))
    assert path.threshold_m <= d0 and path.threshold_m >= s.d0_m
    assert path.dense.ok and path.dense.min_robot_distance_m >= path.threshold_m


def test_a_start_below_d0_is_refused_naming_the_pair(planner, model, presets):
    pl, s = planner
    q0 = _limited_start(model, presets, 0.02)
    with pytest.raises(StartInCollisionError) as e:
        pl.plan(q0, SwitchRequest(long_arm="folded"))
    assert e.value.distance_m < s.d0_m and len(e.value.pair) == 2
