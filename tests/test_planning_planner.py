"""Configuration switches: presets for each arm and all arms, a locked arm that never moves, preset -> random safe
-> preset (paper 5.3), every executed path re-checked densely; and each bad request's named error. On each robot
the suite runs on (``robot``): the arms, presets and vector length are the robot's own, and the poses a test
needs (a goal or start in collision, a straight motion that is blocked) are searched, seeded, with the model's
own distance queries."""

import math
import re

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
from tests.robots import load_robot, robot_fixtures, start_configuration

model, presets = robot_fixtures()   # each robot's model and presets (the ``robot`` fixture)

HALF_DEG = math.radians(0.5)
DT_S = 0.01


seed_ompl(4)  # effective when no OMPL random number was drawn before in this process


@pytest.fixture(scope="module")
def planner(model, presets):
    # the budget that counts is in validity checks (the same on a loaded machine); the 30 s only backs it up
    pl = SwitchPlanner(model, presets, PlannerConfig(budget_s=30.0))
    pl.max_states = 200_000
    return pl


def is_ours(model) -> bool:
    return model is load_robot("dualarm")[0]


def start_names(model, presets) -> dict[str, str]:
    """Each arm's start preset (ours: folded)."""
    return {a: presets.start(a) for a in model.arms}


def second_names(model, presets) -> dict[str, str]:
    """Each arm's first preset other than its start one (ours: extended)."""
    return {a: next(n for n in presets.in_order(a) if n != presets.start(a)) for a in model.arms}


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


def switch_cases(model, presets, moving: str, direction: str) -> list[tuple[str, dict[str, str], dict[str, str]]]:
    """(what, start presets, requested presets): ``moving`` "each arm": every arm alone, to each of its other
    presets ("there": the others in their start presets) and back to its start preset ("back": from there);
    "all arms": every arm at once, from the start presets to the second ones or back."""
    start = start_names(model, presets)
    if moving == "all arms":
        second = second_names(model, presets)
        return [("all arms", start, second) if direction == "there" else ("all arms", second, start)]
    out = []
    for a in model.arms:
        for n in presets.in_order(a):
            if n == start[a]:
                continue
            if direction == "there":
                out.append((f"{a} {start[a]} -> {n}", start, {a: n}))
            else:
                out.append((f"{a} {n} -> {start[a]}", {**start, a: n}, {a: start[a]}))
    return out


@pytest.mark.parametrize("moving", ["each arm", "all arms"])
@pytest.mark.parametrize("direction", ["there", "back"])
def test_preset_switch_is_collision_free(planner, model, presets, moving, direction):
    for what, first, asked in switch_cases(model, presets, moving, direction):
        start = presets.full_configuration(first)
        path = planner.plan(start, SwitchRequest(presets=asked))
        goal = presets.full_configuration({**first, **asked})
        assert np.allclose(path.goal, goal), what
        assert path.dense.ok and path.dense.min_robot_distance_m >= 0.05, what
        assert_executed_path_is_safe(planner, path, goal)


def blocked_single_arm_motion(planner, model, presets, arm, seed):
    """A start and goal that differ only in ``arm``'s joints, both clear (with the planner's pad), whose straight
    motion is not: a path must go around (seeded; exact distances at 9 points of the segment)."""
    base = start_configuration(presets, model)
    idx = model.arm_q_indices[arm]
    rng = np.random.default_rng(seed)

    def sample():
        while True:
            q = base.copy()
            q[idx] = rng.uniform(model.lower[idx] + 0.02, model.upper[idx] - 0.02)
            if planner.validity.is_clear(q, 0.005, 0.005):
                return q

    for _ in range(2000):
        a, b = sample(), sample()
        if any(planner.validity.violation(a + s * (b - a)) is not None for s in np.linspace(0.1, 0.9, 9)):
            return a, b
    raise AssertionError(f"no blocked straight motion of {arm} in 2000 pairs")


def test_locked_arm_does_not_move(planner, model, presets):
    """Lock the first arm, move the last one, each time to a preset (a straight motion on these robots) and to a
    goal whose straight motion is blocked (a path that goes around: without the lock the search would move the
    locked arm too)."""
    if len(model.arms) < 2:
        pytest.skip("one arm: no other arm to lock")
    lock, moving = model.arms[0], model.arms[-1]
    idx = model.arm_q_indices[lock]
    start = start_configuration(presets, model)
    to_preset = presets.full_configuration(
        {**start_names(model, presets), moving: second_names(model, presets)[moving]}
    )
    around = blocked_single_arm_motion(planner, model, presets, moving, 11)
    for what, (q0, goal) in (("to a preset", (start, to_preset)), ("around", around)):
        path = planner.plan(q0, SwitchRequest(goal_q=goal, lock=lock))
        executed = execute(planner, path)
        assert np.all(executed[:, idx] == q0[idx]), f"{what}: {lock} moved"
        assert np.allclose(executed[-1], goal), what
        if what == "around":
            assert len(path.waypoints) > 2


def test_preset_to_random_safe_to_preset_over_seeded_configurations(planner, model, presets):
    """Ours: 8 rounds; the other robots (a longer search on Baxter's meshes): 4."""
    rng = np.random.default_rng(20261212)
    names = [start_names(model, presets), second_names(model, presets)]
    for k in range(8 if is_ours(model) else 4):
        first = names[k % 2]
        last = names[(k + 1) % 2]
        start = presets.full_configuration(first)
        q_random = random_safe_configuration(model, planner.validity, rng, start)
        to_random = planner.plan(start, SwitchRequest(goal_q=q_random))
        assert_executed_path_is_safe(planner, to_random, q_random)
        back = planner.plan(q_random, SwitchRequest(presets=last))
        assert_executed_path_is_safe(planner, back, presets.full_configuration(last))


# ---------------------------------------------------------------------- bad requests: named errors, no motion
def test_unknown_preset_is_refused(planner, model, presets):
    start = start_configuration(presets, model)
    for arm in model.arms:
        with pytest.raises(UnknownPresetRequestError, match=f"no preset 'no_such_preset' for {arm}"):
            planner.plan(start, SwitchRequest(presets={arm: "no_such_preset"}))


def test_goal_outside_limits_is_refused_naming_the_joint(planner, model, presets):
    """Every arm joint, above its upper limit and below its lower one."""
    start = start_configuration(presets, model)
    for i in model.planning_q_indices:
        for value in (model.upper[i] + 0.1, model.lower[i] - 0.1):
            goal = start.copy()
            goal[i] = value
            with pytest.raises(GoalOutsideLimitsError, match=rf"{re.escape(model.joint_names[i])} = "):
                planner.plan(start, SwitchRequest(goal_q=goal))


def in_collision_configuration(planner, model, base, seed):
    """A seeded configuration (every arm joint uniform in its limits) nearer than the threshold to the robot."""
    rng = np.random.default_rng(seed)
    idx = model.planning_q_indices
    while True:
        q = base.copy()
        q[idx] = rng.uniform(model.lower[idx], model.upper[idx])
        bad = planner.validity.violation(q)
        if bad is not None and bad.body_other != "ground":
            return q, bad


def test_goal_in_collision_is_refused(planner, model, presets):
    start = start_configuration(presets, model)
    goal, bad = in_collision_configuration(planner, model, start, 5)
    with pytest.raises(GoalInCollisionError, match=re.escape(f"{bad.body_arm} - {bad.body_other}")):
        planner.plan(start, SwitchRequest(goal_q=goal))


def test_start_in_collision_is_refused_naming_the_pair(planner, model, presets):
    base = start_configuration(presets, model)
    start, bad = in_collision_configuration(planner, model, base, 6)
    with pytest.raises(StartInCollisionError) as info:
        planner.plan(start, SwitchRequest(presets=start_names(model, presets)))
    assert info.value.pair == bad.pair
    assert abs(info.value.distance_m - bad.distance_m) < 1e-9
    assert bad.body_arm in str(info.value) and bad.body_other in str(info.value)


def test_no_path_within_the_budget_is_reported(planner, model, presets):
    start = start_configuration(presets, model)
    with pytest.raises(NoPathFoundError, match="within 0.00 s"):
        planner.plan(start, SwitchRequest(presets=second_names(model, presets)), budget_s=0.0)


def test_cancelled_request_raises_cancelled(planner, model, presets):
    start = start_configuration(presets, model)
    with pytest.raises(PlanningCancelledError):
        planner.plan(start, SwitchRequest(presets=second_names(model, presets)), should_stop=lambda: True)


def test_malformed_start_vector_is_refused(planner, model, presets):
    """The robot's own length less or more one, the arm joints alone, and NaN or infinity at the right length;
    the same request with the start itself is planned (nothing to do)."""
    arm = model.arms[0]
    request = SwitchRequest(presets={arm: presets.start(arm)})
    start = start_configuration(presets, model)
    for n in (model.nq - 1, model.nq + 1, len(model.planning_q_indices)):
        with pytest.raises(
            BadSwitchRequestError,
            match=rf"start configuration has shape \({n},\); expected "
            rf"\({model.nq},\)",
        ):
            planner.plan(np.zeros(n), request)
    for value in (np.nan, np.inf):
        bad = start.copy()
        bad[model.arm_q_indices[arm][0]] = value
        with pytest.raises(BadSwitchRequestError, match="NaN or infinity"):
            planner.plan(bad, request)
    assert np.array_equal(planner.plan(start, request).goal, start)


def test_locked_arm_with_a_goal_for_it_is_refused(planner, model, presets):
    start = start_configuration(presets, model)
    for arm, other in second_names(model, presets).items():
        with pytest.raises(BadSwitchRequestError, match=f"{arm} is locked"):
            planner.plan(start, SwitchRequest(presets={arm: other}, lock=arm))


def test_a_search_budget_in_validity_checks_ends_the_search(model, presets):
    pl = SwitchPlanner(model, presets, PlannerConfig(budget_s=30.0, retries=0))
    pl.max_states = 20  # fewer than one straight motion between the presets needs
    with pytest.raises(NoPathFoundError, match="1 attempt"):
        pl.plan(start_configuration(presets, model), SwitchRequest(presets=second_names(model, presets)))


def test_the_pure_python_validity_plans_the_same_switches(model, presets):
    """Where no C++ compiler built the kernel, the planner runs on the pure-Python check."""
    from onboard.model.collision_check import PythonClearanceCheck
    from onboard.planning.validity import StateValidity

    pl = SwitchPlanner(model, presets, PlannerConfig(budget_s=60.0))
    pl.max_states = 200_000
    pl.validity = StateValidity(model, 0.05, 0.02, None, check=PythonClearanceCheck(model))
    start = start_configuration(presets, model)
    second = second_names(model, presets)
    path = pl.plan(start, SwitchRequest(presets=second))
    assert_executed_path_is_safe(pl, path, presets.full_configuration(second))


@pytest.mark.parametrize("algorithm", sorted(PLANNERS))
def test_every_offered_planner_returns_a_path_from_the_start_to_the_goal_or_none(model, presets, algorithm):
    """(AORRTC reported "Invalid goal" with a one-state "solution" at the goal: it must not become a path.) Ours:
    3 seeded goals; the other robots 1 (Baxter's 14 joints and meshes: up to 2 s a goal)."""
    pl = SwitchPlanner(model, presets, PlannerConfig(algorithm=algorithm, budget_s=30.0))
    pl.max_states = 50_000
    rng = np.random.default_rng(20261212)
    start = start_configuration(presets, model)
    for _ in range(3 if is_ours(model) else 1):
        goal = random_safe_configuration(model, pl.validity, rng, start)
        try:
            path = pl.plan(start, SwitchRequest(goal_q=goal))
        except NoPathFoundError:
            continue
        assert np.array_equal(path.waypoints[0], start) and np.allclose(path.waypoints[-1], goal, atol=1e-12)
        assert validate_dense(pl.validity, path.waypoints, HALF_DEG).ok
