"""Planned switches respect the supervisor's walls, and may start where teleop left the arms: inside the
limited zone (d0 <= d < threshold), never below d0. On each robot the suite runs on (``robot``, with its own
safety configuration and wall boxes); the goals outside the walls, the motions that would leave them and the
starts near the robot are searched, seeded, with the model's own distance queries and the supervisor's walls."""

from __future__ import annotations

import re

import numpy as np
import pytest

from onboard.planning.config import PlannerConfig
from onboard.planning.errors import GoalOutsideWallsError, StartInCollisionError
from onboard.planning.planner import SwitchPlanner
from onboard.planning.request import SwitchRequest
from onboard.planning.validity import StateValidity
from onboard.safety.config import SafetyConfig
from onboard.safety.walls import Walls
from tests.robots import load_robot, robot_fixtures, robot_safety, start_configuration

model, presets = robot_fixtures()   # each robot's model and presets (the ``robot`` fixture)


def walled_planner(model, presets, s):
    pl = SwitchPlanner(model, presets, PlannerConfig(budget_s=30.0), s.threshold_m, s.ground_threshold_m, s)
    pl.max_states = 200_000  # a budget in validity checks: the same on a loaded machine
    return pl


@pytest.fixture(scope="module")
def planner(model, presets):
    s = robot_safety(model)
    return walled_planner(model, presets, s), s


def wall_excess(walls: Walls, q: np.ndarray) -> tuple[float, str]:
    """(largest excess of a walled frame, that frame), from the supervisor's walls."""
    walls.model.forward(q)
    ex = walls.excess(walls.positions())
    k = int(np.argmax(ex))
    return float(ex[k]), walls.frames[k][1]


def arm_samples(model, base, arm, rng):
    """``base`` with ``arm``'s joints uniform within their limits less the joint margin, one after another."""
    idx = model.arm_q_indices[arm]
    while True:
        q = base.copy()
        q[idx] = rng.uniform(model.lower[idx] + 0.02, model.upper[idx] - 0.02)
        yield q


def test_a_goal_outside_the_walls_is_refused_naming_the_frame(planner, model, presets):
    """For each arm, a seeded goal of that arm alone, clear of the robot and the ground, whose walled frame is
    1 cm or more outside its walls."""
    pl, s = planner
    walls = Walls(model, s, 0.005)
    start = start_configuration(presets, model)
    nominal = StateValidity(model, s.threshold_m, s.ground_threshold_m)
    for arm in model.arms:
        samples = arm_samples(model, start, arm, np.random.default_rng(7))
        for goal in (next(samples) for _ in range(2000)):
            excess, frame = wall_excess(walls, goal)
            if excess > 0.01 and nominal.violation(goal) is None:
                break
        else:
            raise AssertionError(f"no goal of {arm} outside its walls in 2000 samples")
        assert model.arm_of_frame(frame) == arm
        with pytest.raises(GoalOutsideWallsError, match=rf"puts {re.escape(frame)} {excess:.3f} m outside"):
            pl.plan(start, SwitchRequest(goal_q=goal))


def test_ours_long_arm_straight_up_is_refused_naming_its_tool():
    """Ours: the long arm straight up puts its tool far above the 0.65 m wall."""
    m, p = load_robot("dualarm")
    pl = walled_planner(m, p, SafetyConfig())
    goal = p.configuration("folded", "folded")
    goal[m.q_index("long_arm_elbow")] = 0.0
    with pytest.raises(GoalOutsideWallsError, match="long_arm_tool|long_arm_wrist1"):
        pl.plan(p.configuration("folded", "folded"), SwitchRequest(goal_q=goal))


def leaving_motion(pl, model, presets, walls, arm, seed):
    """A start and goal of ``arm`` alone, both inside the walls (1 cm) and clear (with the planner's pad), whose
    straight motion is clear of the robot and the ground but takes a walled frame 2 cm or more outside: a
    planner that forgot the walls would take it (seeded; 21 points of the segment)."""
    rng = np.random.default_rng(seed)
    inside = (
        q
        for q in arm_samples(model, start_configuration(presets, model), arm, rng)
        if pl.validity.is_clear(q, 0.005, 0.01)
    )
    nominal = StateValidity(model, pl.validity.threshold_m, pl.validity.ground_threshold_m)
    for _ in range(300):
        a, b = next(inside), next(inside)
        segment = [a + f * (b - a) for f in np.linspace(0.0, 1.0, 21)]
        if max(wall_excess(walls, q)[0] for q in segment) > 0.02 and all(nominal.violation(q) is None for q in segment):
            return a, b
    raise AssertionError(f"no straight motion of {arm} leaving the walls in 300 pairs")


def assert_inside_the_walls(model, walls, path):
    for t in np.linspace(0.0, path.trajectory.duration_s, 300):
        model.forward(path.trajectory.position(t))
        assert np.max(walls.excess(walls.positions())) <= 5e-4


def test_every_state_of_a_planned_path_is_inside_the_walls(planner, model, presets):
    """Every arm from its start preset to its second one, and each arm alone between two states inside the
    walls whose straight motion leaves them."""
    pl, s = planner
    walls = Walls(model, s, 0.005)
    start = start_configuration(presets, model)
    second = {a: next(n for n in presets.in_order(a) if n != presets.start(a)) for a in model.arms}
    assert_inside_the_walls(model, walls, pl.plan(start, SwitchRequest(presets=second)))
    for arm in model.arms:
        a, b = leaving_motion(pl, model, presets, walls, arm, 3)
        path = pl.plan(a, SwitchRequest(goal_q=b))
        assert np.allclose(path.waypoints[-1], b) and len(path.waypoints) > 2
        assert_inside_the_walls(model, walls, path)


def limited_start(pl, model, presets, target_m: float, seed: int = 1) -> np.ndarray:
    """From the start presets toward a seeded random configuration, until the closest robot pair is at
    target_m (bisected to 1e-9 of the way), inside the walls and clear of the ground all along."""
    base = start_configuration(presets, model)
    idx = model.planning_q_indices
    v = pl.validity
    rng = np.random.default_rng(seed)

    def usable(q) -> bool:
        return model.min_distance_all(q)[1].distance_m >= v.ground_threshold_m and v.wall_excess(q)[0] <= 0.0

    for _ in range(200):
        far = base.copy()
        far[idx] = rng.uniform(model.lower[idx], model.upper[idx])
        prev = 0.0
        for f in np.linspace(0.0, 1.0, 201)[1:]:
            q = base + f * (far - base)
            if not usable(q):
                break
            if model.min_distance_all(q)[0].distance_m <= target_m:
                lo, hi = prev, f
                while hi - lo > 1e-9:
                    mid = 0.5 * (lo + hi)
                    lo, hi = (
                        (lo, mid)
                        if model.min_distance_all(base + mid * (far - base))[0].distance_m <= target_m
                        else (mid, hi)
                    )
                q = base + hi * (far - base)
                if usable(q):
                    return q
                break
            prev = f
    raise AssertionError(f"no start at {target_m} m found")


def test_a_start_in_the_limited_zone_plans_and_keeps_its_own_clearance(planner, model, presets):
    pl, s = planner
    q0 = limited_start(pl, model, presets, 0.045)
    d0 = model.min_distance_all(q0)[0].distance_m
    assert s.d0_m <= d0 < s.threshold_m
    path = pl.plan(q0, SwitchRequest(presets={a: presets.start(a) for a in model.arms}))
    assert path.threshold_m <= d0 and path.threshold_m >= s.d0_m
    assert path.dense.ok and path.dense.min_robot_distance_m >= path.threshold_m
    assert np.allclose(path.waypoints[-1], start_configuration(presets, model))


def test_a_start_below_d0_is_refused_naming_the_pair(planner, model, presets):
    pl, s = planner
    q0 = limited_start(pl, model, presets, 0.02)
    closest = model.min_distance_all(q0)[0]
    with pytest.raises(StartInCollisionError) as e:
        pl.plan(q0, SwitchRequest(presets={model.arms[0]: presets.start(model.arms[0])}))
    assert e.value.distance_m < s.d0_m and e.value.pair == closest.pair
    assert abs(e.value.distance_m - closest.distance_m) < 1e-9
