"""Configuration switches: presets for each arm and both, preset -> random safe -> preset (paper 5.3), every
executed path re-checked densely; and each bad request's named error."""

import math

import numpy as np
import pytest

from onboard.planning import (
    BadSwitchRequestError,
    GoalInCollisionError,
    GoalOutsideLimitsError,
    NoPathFoundError,
    PlannerConfig,
    PlanningCancelledError,
    StartInCollisionError,
    SwitchPlanner,
    SwitchRequest,
    UnknownPresetRequestError,
)
from onboard.planning.dense_validation import validate_dense
from onboard.planning.executor import ExecutorState, TrajectoryExecutor
from onboard.planning.random_configuration import random_safe_configuration
from onboard.planning.rrt_connect import PLANNERS, seed_ompl

HALF_DEG = math.radians(0.5)
DT_S = 0.01


seed_ompl(4)  # effective when no OMPL random number was drawn before in this process


@pytest.fixture(scope="module")
def planner(model, presets):
    # the budget that counts is in validity checks (the same on a loaded machine); the 30 s only backs it up
    pl = SwitchPlanner(model, presets, PlannerConfig(budget_s=30.0))
    pl.max_states = 200_000
    return pl


def execute(planner, path) -> np.ndarray:
    """Run the executor tick by tick with perfect tracking; the commanded configurations, start first."""
    ex = TrajectoryExecutor(
        path.waypoints, path.trajectory, planner.validity, planner.config, planner.model.velocity_limit
    )
    q = path.waypoints[0].copy()
    out = [q.copy()]
    for k in range(100_000):
        qd = ex.step(k * DT_S, q, True)
        if qd is not None:
            q = qd
            out.append(q.copy())
        if ex.state is ExecutorState.DONE:
            break
    assert ex.state is ExecutorState.DONE, ex.reason
    return np.array(out)


def assert_executed_path_is_safe(planner, path, goal):
    executed = execute(planner, path)
    assert np.allclose(executed[-1], goal, atol=1e-9)
    # every commanded state and every 0.5 deg between consecutive ones: nothing nearer than the thresholds
    check = validate_dense(planner.validity, executed, HALF_DEG)
    assert check.ok, check.describe()
    assert check.min_robot_distance_m >= 0.05 and check.min_ground_distance_m >= 0.02
    # velocity limits per tick (with the configured scaling)
    v = np.abs(np.diff(executed, axis=0)) / DT_S
    assert np.all(v <= planner.config.velocity_scaling * planner.model.velocity_limit + 1e-6)


@pytest.mark.parametrize("arm", ["long_arm", "short_arm", "both"])
@pytest.mark.parametrize("direction", [("folded", "extended"), ("extended", "folded")])
def test_folded_extended_switch_is_collision_free(planner, presets, arm, direction):
    a, b = direction
    start = presets.configuration(a, a)
    if arm == "both":
        request = SwitchRequest(long_arm=b, short_arm=b)
    else:
        request = SwitchRequest(**{arm: b})
    path = planner.plan(start, request)
    goal = presets.configuration(b if arm != "short_arm" else a, b if arm != "long_arm" else a)
    assert np.allclose(path.goal, goal)
    assert path.dense.ok and path.dense.min_robot_distance_m >= 0.05
    assert_executed_path_is_safe(planner, path, goal)


def test_locked_arm_does_not_move(planner, presets, model):
    start = presets.configuration("folded", "folded")
    path = planner.plan(start, SwitchRequest(short_arm="extended", lock="long_arm"))
    idx = model.arm_q_indices["long_arm"]
    executed = execute(planner, path)
    assert np.all(executed[:, idx] == start[idx])
    assert np.allclose(executed[-1], presets.configuration("folded", "extended"))


def test_preset_to_random_safe_to_preset_over_seeded_configurations(planner, presets, model):
    rng = np.random.default_rng(20261212)
    names = ["folded", "extended"]
    for k in range(8):
        first = names[k % 2]
        last = names[(k + 1) % 2]
        start = presets.configuration(first, first)
        q_random = random_safe_configuration(model, planner.validity, rng, start)
        to_random = planner.plan(start, SwitchRequest(goal_q=q_random))
        assert_executed_path_is_safe(planner, to_random, q_random)
        back = planner.plan(q_random, SwitchRequest(long_arm=last, short_arm=last))
        assert_executed_path_is_safe(planner, back, presets.configuration(last, last))


# ---------------------------------------------------------------------- bad requests: named errors, no motion
def test_unknown_preset_is_refused(planner, presets):
    with pytest.raises(UnknownPresetRequestError, match="no preset 'stowed' for long_arm"):
        planner.plan(presets.configuration("folded", "folded"), SwitchRequest(long_arm="stowed"))


def test_goal_outside_limits_is_refused_naming_the_joint(planner, presets, model):
    start = presets.configuration("folded", "folded")
    goal = start.copy()
    goal[model.q_index("long_arm_elbow")] = model.upper[model.q_index("long_arm_elbow")] + 0.1
    with pytest.raises(GoalOutsideLimitsError, match="long_arm_elbow"):
        planner.plan(start, SwitchRequest(goal_q=goal))


def in_collision_configuration(planner, model, base, seed):
    rng = np.random.default_rng(seed)
    idx = model.planning_q_indices
    while True:
        q = base.copy()
        q[idx] = rng.uniform(model.lower[idx], model.upper[idx])
        bad = planner.validity.violation(q)
        if bad is not None and bad.body_other != "ground":
            return q, bad


def test_goal_in_collision_is_refused(planner, presets, model):
    start = presets.configuration("folded", "folded")
    goal, bad = in_collision_configuration(planner, model, start, 5)
    with pytest.raises(GoalInCollisionError, match=bad.body_arm):
        planner.plan(start, SwitchRequest(goal_q=goal))


def test_start_in_collision_is_refused_naming_the_pair(planner, presets, model):
    base = presets.configuration("folded", "folded")
    start, bad = in_collision_configuration(planner, model, base, 6)
    with pytest.raises(StartInCollisionError) as info:
        planner.plan(start, SwitchRequest(long_arm="folded", short_arm="folded"))
    assert info.value.pair == bad.pair
    assert bad.body_arm in str(info.value) and bad.body_other in str(info.value)


def test_no_path_within_the_budget_is_reported(planner, presets):
    start = presets.configuration("folded", "folded")
    with pytest.raises(NoPathFoundError, match="within 0.00 s"):
        planner.plan(start, SwitchRequest(long_arm="extended", short_arm="extended"), budget_s=0.0)


def test_cancelled_request_raises_cancelled(planner, presets):
    start = presets.configuration("folded", "folded")
    with pytest.raises(PlanningCancelledError):
        planner.plan(start, SwitchRequest(long_arm="extended"), should_stop=lambda: True)


@pytest.mark.parametrize("bad", [np.zeros(3), np.full(16, np.nan)])
def test_malformed_start_vector_is_refused(planner, bad):
    with pytest.raises(BadSwitchRequestError):
        planner.plan(bad, SwitchRequest(long_arm="folded"))


def test_locked_arm_with_a_goal_for_it_is_refused(planner, presets):
    with pytest.raises(BadSwitchRequestError, match="locked"):
        planner.plan(
            presets.configuration("folded", "folded"), SwitchRequest(long_arm="extended", lock="long_arm")
        )


def test_a_search_budget_in_validity_checks_ends_the_search(model, presets):
    pl = SwitchPlanner(model, presets, PlannerConfig(budget_s=30.0, retries=0))
    pl.max_states = 20   # fewer than one straight motion between the presets needs
    with pytest.raises(NoPathFoundError, match="1 attempt"):
        pl.plan(presets.configuration("folded", "folded"), SwitchRequest(long_arm="extended", short_arm="extended"))


def test_the_pure_python_validity_plans_the_same_switches(model, presets):
    """Where no C++ compiler built the kernel, the planner runs on the pure-Python check."""
    from onboard.model.collision_check import PythonClearanceCheck
    from onboard.planning.validity import StateValidity

    pl = SwitchPlanner(model, presets, PlannerConfig(budget_s=60.0))
    pl.max_states = 200_000
    pl.validity = StateValidity(model, 0.05, 0.02, None, check=PythonClearanceCheck(model))
    start = presets.configuration("folded", "folded")
    path = pl.plan(start, SwitchRequest(long_arm="extended", short_arm="extended"))
    assert_executed_path_is_safe(pl, path, presets.configuration("extended", "extended"))


@pytest.mark.parametrize("algorithm", sorted(PLANNERS))
def test_every_offered_planner_returns_a_path_from_the_start_to_the_goal_or_none(model, presets, algorithm):
    """(AORRTC reported "Invalid goal" with a one-state "solution" at the goal: it must not become a path.)"""
    pl = SwitchPlanner(model, presets, PlannerConfig(algorithm=algorithm, budget_s=30.0))
    pl.max_states = 50_000
    rng = np.random.default_rng(20261212)
    start = presets.configuration("folded", "folded")
    for _ in range(3):
        goal = random_safe_configuration(model, pl.validity, rng, start)
        try:
            path = pl.plan(start, SwitchRequest(goal_q=goal))
        except NoPathFoundError:
            continue
        assert np.array_equal(path.waypoints[0], start) and np.allclose(path.waypoints[-1], goal, atol=1e-12)
        assert validate_dense(pl.validity, path.waypoints, HALF_DEG).ok
