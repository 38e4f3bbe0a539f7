"""The configuration switch in the control loop: planning never blocks the caller, progress and result are
observable, and execution goes through the safety supervisor (deadman release pauses, resume completes)."""

import threading
import time

import numpy as np
import pytest

from onboard.model import RobotModel
from onboard.planning import (
    ConfigurationSwitch,
    PlannerConfig,
    PlanningCancelledError,
    SwitchRequest,
    UnknownPresetRequestError,
)
from onboard.planning.random_configuration import random_safe_configuration
from onboard.planning.validity import StateValidity
from onboard.safety.config import SafetyConfig
from onboard.safety.motion_request import MotionRequest
from onboard.safety.supervisor import Supervisor
from onboard.safety.walls import Walls
from onboard.teleop.operator_input import OperatorInput

DT_S = 0.01


@pytest.fixture(scope="module")
def switch(model, presets):
    return ConfigurationSwitch(model, presets, planner_model=RobotModel())


def wait_until_not_planning(sw, timeout_s=5.0):
    assert sw.wait_planned(timeout_s)
    return sw.status()


def goal_in_the_other_part(model, presets, safety):
    """A valid goal inside the walls with the long arm's elbow bent the other way than at the presets: no path
    inside the walls reaches it from them (docs/notes/issue-14.md), so a search for it runs its whole budget."""
    validity = StateValidity(model, safety.threshold_m, safety.ground_threshold_m, Walls(model, safety, 0.005))
    rng = np.random.default_rng(3)
    elbow = model.q_index("long_arm_elbow")
    while True:
        q = random_safe_configuration(model, validity, rng, presets.configuration("folded", "folded"))
        if q[elbow] < -1.0:
            return q


def test_request_returns_while_planning_and_the_arms_hold_until_a_path_is_ready(model, presets):
    s = SafetyConfig()
    sw = ConfigurationSwitch(model, presets, PlannerConfig(budget_s=20.0, retries=0, roadmap_nodes=0), s.threshold_m,
                             s.ground_threshold_m, planner_model=RobotModel(), safety=s)
    start = presets.configuration("folded", "folded")
    sw.request(start, SwitchRequest(goal_q=goal_in_the_other_part(model, presets, s)))
    first = sw.status()
    assert first.state == "planning" and 0.0 <= first.progress < 1.0   # request() returned before the plan
    assert sw.step(0.0, start, True) is None                            # and the arms hold meanwhile
    assert sw.status().state == "planning"
    sw.cancel("test over")
    assert wait_until_not_planning(sw).state == "failed"
    sw.shutdown()


def test_a_planned_path_is_observable_and_executing(switch, presets):
    start = presets.configuration("folded", "folded")
    switch.request(start, SwitchRequest(long_arm="extended", short_arm="extended"))
    st = wait_until_not_planning(switch)
    assert st.state == "executing" and st.path is not None and st.path.dense.ok
    assert switch.step(0.0, start, True) is not None


def test_bad_request_ends_failed_with_the_named_error(switch, presets):
    switch.request(presets.configuration("folded", "folded"), SwitchRequest(short_arm="nope"))
    st = wait_until_not_planning(switch)
    assert st.state == "failed" and isinstance(st.error, UnknownPresetRequestError)
    assert "nope" in st.reason


def test_cancel_while_planning_fails_with_cancelled(switch, presets):
    switch.request(presets.configuration("folded", "folded"), SwitchRequest(long_arm="extended"))
    switch.cancel("operator cancelled")
    st = switch.status()
    assert st.state == "failed" and isinstance(st.error, PlanningCancelledError)
    wait_until_not_planning(switch)
    assert switch.status().state == "failed"
    assert switch.step(0.0, presets.configuration("folded", "folded"), True) is None


def run_through_supervisor(model, switch, start, release_ticks=range(0), max_ticks=3000):
    sup = Supervisor(model, SafetyConfig(), DT_S)
    sup.seed(start)
    assert sup.operator.arm(255, OperatorInput(stamp_s=0.0)).ok
    q = start.copy()
    log = []
    for k in range(max_ticks):
        now = k * DT_S
        held = frozenset() if k in release_ticks or k == 0 else frozenset({"deadman"})   # k = 0: fresh press
        inp = OperatorInput(stamp_s=now, held=held)
        req = switch.motion_request(now, q, "deadman" in held)
        if req is None:
            req = MotionRequest(source="hold", q_desired=sup.q_setpoint)
        out = sup.tick(req, inp, now, 0.0)
        q = out.q_setpoint
        log.append((switch.status().state, q.copy(), out.status))
        if switch.status().state in ("done", "failed"):
            break
    return q, log


def test_deadman_release_mid_path_pauses_and_resume_completes_through_the_supervisor(model, presets, switch):
    start = presets.configuration("folded", "folded")
    goal = presets.configuration("extended", "extended")
    switch.request(start, SwitchRequest(long_arm="extended", short_arm="extended"))
    st = wait_until_not_planning(switch)
    assert st.state == "executing"
    mid = int(0.5 * st.path.trajectory.duration_s / DT_S)
    q, log = run_through_supervisor(model, switch, start, release_ticks=range(mid, mid + 60))
    states = [s for s, _, _ in log]
    assert "paused" in states
    paused = [i for i, s in enumerate(states) if s == "paused"]
    q_pause = log[paused[0]][1]
    assert all(np.max(np.abs(log[i][1] - log[paused[-1]][1])) < 0.05 for i in paused)  # held, barely moving
    assert not np.allclose(q_pause, goal, atol=1e-3)
    assert states[-1] == "done", switch.status().reason
    assert np.allclose(q, goal, atol=PlannerConfig().goal_tolerance_rad)
    # the supervisor never had to stop the planned motion for clearance
    for _, qq, _ in log:
        robot, ground = model.min_distance_all(qq)
        assert robot.distance_m >= 0.05 - 1e-9 and ground.distance_m >= 0.02 - 1e-9


def test_abort_during_execution_stops_it(model, presets, switch):
    start = presets.configuration("folded", "folded")
    switch.request(start, SwitchRequest(long_arm="extended"))
    wait_until_not_planning(switch)
    assert switch.step(0.0, start, True) is not None
    switch.abort("e-stop pressed")
    assert switch.step(0.01, start, True) is None
    st = switch.status()
    assert st.state == "failed" and "e-stop" in st.reason


def test_walls_moved_in_by_a_reconfiguration_reach_the_planner_and_cancel_the_running_switch(model, presets):
    """A PARAM_SET that moves a wall reconfigures the planner as well as the supervisor (the service calls
    ``reconfigure``): a switch that runs is cancelled with the reason (its path was planned inside the old walls),
    and a goal the new wall excludes is refused by name; an unchanged configuration changes nothing."""
    from dataclasses import replace

    from onboard.planning.errors import GoalOutsideWallsError

    s = SafetyConfig()
    sw = ConfigurationSwitch(model, presets, PlannerConfig(retries=0, roadmap_nodes=0), s.threshold_m,
                             s.ground_threshold_m, planner_model=RobotModel(), safety=s)
    try:
        start = presets.configuration("folded", "folded")
        extended = SwitchRequest(long_arm="extended", short_arm="extended")
        sw.request(start, extended)
        assert wait_until_not_planning(sw).state == "executing"
        assert not sw.reconfigure(replace(s))                 # the same configuration: the switch goes on
        assert not sw.reconfigure(replace(s, stale_input_s=0.2))   # nothing the planner keeps to: recorded only
        assert sw.status().state == "executing" and sw.planner.safety.stale_input_s == 0.2
        # the long arm's tool is at x 0.34 m folded, 1.29 m extended (wall frame): a wall at 0.8 m excludes it
        inner = replace(s, long_arm_wall_upper_m=(0.8, *s.long_arm_wall_upper_m[1:]))
        assert sw.reconfigure(inner)
        st = sw.status()
        assert st.state == "failed" and "walls or clearances changed" in st.reason
        assert sw.step(0.0, start, True) is None              # the cancelled path sends nothing more
        sw.request(start, extended)
        st = wait_until_not_planning(sw)
        assert st.state == "failed" and isinstance(st.error, GoalOutsideWallsError), st.reason
        assert "long_arm_tool" in st.reason
    finally:
        sw.shutdown()


def _wait(cond, timeout_s=5.0):
    deadline = time.monotonic() + timeout_s
    while not cond():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.005)


def test_a_superseded_plan_worker_and_the_next_never_use_the_planner_model_at_once(model, presets):
    """The plan workers share the planner's model (Pinocchio and kernel data are not thread-safe). A request
    cancels the running one, whose worker can still be in its dense re-check: the next worker waits for it
    before planning. Here the first worker lingers inside ``plan`` until released; the second request's worker
    does not enter ``plan`` meanwhile, then plans its own goal; at most one worker was ever inside."""
    s = SafetyConfig()
    sw = ConfigurationSwitch(model, presets, PlannerConfig(retries=0, roadmap_nodes=0), s.threshold_m,
                             s.ground_threshold_m, planner_model=RobotModel(), safety=s)
    guard = threading.Lock()
    inside, peak, entered = [0], [0], []
    release = threading.Event()
    real = sw.planner.plan

    def plan(*args, **kwargs):
        with guard:
            inside[0] += 1
            peak[0] = max(peak[0], inside[0])
            entered.append(args[1])
        try:
            if len(entered) == 1:
                release.wait(5.0)   # the superseded worker's tail (a dense re-check) as long as the test wants
            return real(*args, **kwargs)
        finally:
            with guard:
                inside[0] -= 1

    sw.planner.plan = plan
    try:
        start = presets.configuration("folded", "folded")
        first = SwitchRequest(long_arm="extended")
        second = SwitchRequest(long_arm="extended", short_arm="extended")
        sw.request(start, first)
        _wait(lambda: len(entered) == 1)
        sw.request(start, second)
        time.sleep(0.3)            # without the lock the second worker is inside within milliseconds
        assert entered == [first], "the next worker planned while the superseded one was still inside"
        release.set()
        st = wait_until_not_planning(sw)
        assert entered == [first, second] and peak[0] == 1
        assert st.state == "executing" and st.request_id == 2, st.reason
        np.testing.assert_allclose(st.path.goal, presets.configuration("extended", "extended"), atol=1e-9)
    finally:
        release.set()
        sw.shutdown()


def test_a_reconfiguration_builds_the_new_planner_off_the_callers_thread_and_before_the_next_plan(
        model, presets, monkeypatch):
    """``reconfigure`` is called in the service's tick: the new planner (validity check, compiled kernel: 6-25
    ms) is built in a thread, not in the caller's; the walls are still refused at once; a request made right
    after plans inside the new walls (its worker builds a pending configuration first)."""
    from dataclasses import replace

    import onboard.planning.switch as switch_module
    from onboard.planning.errors import GoalOutsideWallsError

    built_in: list[str] = []
    real = switch_module.SwitchPlanner

    def recording(*args, **kwargs):
        built_in.append(threading.current_thread().name)
        return real(*args, **kwargs)

    s = SafetyConfig()
    sw = ConfigurationSwitch(model, presets, PlannerConfig(retries=0, roadmap_nodes=0), s.threshold_m,
                             s.ground_threshold_m, planner_model=RobotModel(), safety=s)
    monkeypatch.setattr(switch_module, "SwitchPlanner", recording)
    try:
        with pytest.raises(KeyError, match="long_arm_no_such_frame"):
            sw.reconfigure(replace(s, wall_extra_frames=("long_arm_no_such_frame",)))
        assert built_in == [] and sw.status().state == "idle"
        inner = replace(s, long_arm_wall_upper_m=(0.8, *s.long_arm_wall_upper_m[1:]))
        assert sw.reconfigure(inner)
        sw.request(presets.configuration("folded", "folded"), SwitchRequest(long_arm="extended"))
        st = wait_until_not_planning(sw)
        assert st.state == "failed" and isinstance(st.error, GoalOutsideWallsError), st.reason
        assert built_in and threading.current_thread().name not in built_in, built_in
        assert sw.wait_roadmap(5.0) is False and sw.planner.safety == inner   # no roadmap asked (0 nodes)
    finally:
        sw.shutdown()


def test_a_planner_that_could_not_be_built_fails_requests_naming_why_and_the_next_request_builds_it(
        model, presets, monkeypatch):
    """A reconfiguration whose planner cannot be built (anything ``Walls`` did not refuse at once): each
    request fails naming why and what to do, the old walls' planner is never used, and the build is tried again
    with every request, so one made once the cause is gone plans inside the new walls (a PARAM_SET of the
    same walls is "unchanged" and would not retry it)."""
    from dataclasses import replace

    import onboard.planning.switch as switch_module

    real = switch_module.SwitchPlanner
    fail = {"on": True}

    def flaky(*args, **kwargs):
        if fail["on"]:
            raise RuntimeError("kernel out of memory")
        return real(*args, **kwargs)

    s = SafetyConfig()
    sw = ConfigurationSwitch(model, presets, PlannerConfig(retries=0, roadmap_nodes=0), s.threshold_m,
                             s.ground_threshold_m, planner_model=RobotModel(), safety=s)
    monkeypatch.setattr(switch_module, "SwitchPlanner", flaky)
    try:
        inner = replace(s, long_arm_wall_upper_m=(1.4, *s.long_arm_wall_upper_m[1:]))
        old = sw.planner
        assert sw.reconfigure(inner)
        start = presets.configuration("folded", "folded")
        for _ in range(2):
            sw.request(start, SwitchRequest(long_arm="extended"))
            st = wait_until_not_planning(sw)
            assert st.state == "failed" and "kernel out of memory" in st.reason, st.reason
            assert "request it again" in st.reason and sw.planner is old
        assert not sw.reconfigure(replace(inner))                   # the same walls: nothing to rebuild
        fail["on"] = False
        sw.request(start, SwitchRequest(long_arm="extended"))
        st = wait_until_not_planning(sw, 30.0)
        assert st.state in ("executing", "done"), st.reason
        assert sw.planner is not old and sw.planner.safety == inner and sw.rebuild_error is None
    finally:
        sw.shutdown()
