"""The trajectory executor as a motion source: pauses when motion is not allowed, resumes from where the arms
are, asks for a re-plan when they moved, stops for good on abort or when the arms do not follow; on each robot
the suite runs on (``robot``: a switch of every arm from its start preset to its second one)."""

import numpy as np
import pytest

from onboard.planning import PlannerConfig, SwitchPlanner, SwitchRequest
from onboard.planning.executor import ExecutorState, TrajectoryExecutor
from tests.robots import start_configuration

DT_S = 0.01


@pytest.fixture(scope="module")
def plan(robot):
    model, presets = robot
    planner = SwitchPlanner(model, presets, PlannerConfig())
    start = start_configuration(presets, model)
    goal = {a: next(n for n in presets.in_order(a) if n != presets.start(a)) for a in model.arms}
    return planner, planner.plan(start, SwitchRequest(presets=goal))


def new_executor(planner, path):
    return TrajectoryExecutor(
        path.waypoints, path.trajectory, planner.validity, planner.config, planner.model.velocity_limit
    )


def test_release_pauses_and_resume_completes_at_the_goal(plan):
    planner, path = plan
    ex = new_executor(planner, path)
    q = path.waypoints[0].copy()
    k = 0
    half = int(0.5 * path.trajectory.duration_s / DT_S)
    while k < half:
        q = ex.step(k * DT_S, q, True)
        k += 1
    assert ex.state is ExecutorState.RUNNING and 0.2 < ex.progress < 0.8
    paused_at = q.copy()
    for _ in range(50):  # deadman released for 0.5 s: nothing requested, the arms hold
        assert ex.step(k * DT_S, paused_at, False) is None
        k += 1
    assert ex.state is ExecutorState.PAUSED and ex.pauses == 1
    while ex.state is not ExecutorState.DONE and k < 100_000:
        out = ex.step(k * DT_S, q, True)
        q = out if out is not None else q
        k += 1
    assert ex.state is ExecutorState.DONE and ex.resumes == 1 and ex.progress == 1.0
    assert np.allclose(q, path.goal)


def test_resume_after_the_arms_moved_asks_for_a_replan(plan):
    planner, path = plan
    ex = new_executor(planner, path)
    q = path.waypoints[0].copy()
    for k in range(30):
        q = ex.step(k * DT_S, q, True)
    assert ex.step(0.31, q, False) is None
    moved = q.copy()
    moved[planner.model.arm_q_indices[planner.model.arms[-1]][0]] += 0.1
    assert ex.step(0.5, moved, True) is None
    assert ex.state is ExecutorState.NEEDS_REPLAN and "re-planning" in ex.reason


def test_abort_stops_for_good(plan):
    planner, path = plan
    ex = new_executor(planner, path)
    q = ex.step(0.0, path.waypoints[0], True)
    ex.abort("e-stop")
    assert ex.step(0.01, q, True) is None and ex.step(0.02, q, True) is None
    assert ex.state is ExecutorState.ABORTED and ex.reason == "e-stop"


def test_arms_not_following_aborts(plan):
    planner, path = plan
    ex = new_executor(planner, path)
    q0 = path.waypoints[0].copy()
    k = 0
    while ex.state is ExecutorState.RUNNING or k == 0:  # the arms never move
        ex.step(k * DT_S, q0, True)
        k += 1
    assert ex.state is ExecutorState.ABORTED and "lag" in ex.reason
