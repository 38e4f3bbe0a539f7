"""The configuration switch in the control loop: planning never blocks the caller, progress and result are
observable, and execution goes through the safety supervisor (deadman release pauses, resume completes); on
each robot the suite runs on (``robot``: each arm from its start preset to its next one, inside the robot's
walls, as the service wires it)."""

import threading
import time

import numpy as np
import pytest
from test_planning_roadmap import NOT_SEPARABLE, robot_name, separation, start_q, with_wall_box

from onboard.model import RobotModel
from onboard.planning import (
    ConfigurationSwitch,
    PlannerConfig,
    PlanningCancelledError,
    SwitchRequest,
    UnknownPresetRequestError,
)
from onboard.safety.motion_request import MotionRequest
from onboard.safety.supervisor import Supervisor
from onboard.safety.walls import Walls
from onboard.teleop.operator_input import OperatorInput
from tests.robots import robot_fixtures, robot_safety, start_configuration

model, presets = robot_fixtures()   # each robot's model and presets (the ``robot`` fixture)

DT_S = 0.01


def planner_model(model) -> RobotModel:
    """A second instance of ``model``'s robot for the plan worker (its own URDF, SRDF and description)."""
    return RobotModel(model.urdf_path, model.srdf_path, description=model.description)


def new_switch(model, presets, config=None, safety=None) -> ConfigurationSwitch:
    """As the service wires it: the robot's clearances and walls (``safety``, default the robot's own)."""
    s = safety or robot_safety(model)
    return ConfigurationSwitch(
        model,
        presets,
        config or PlannerConfig(retries=0, roadmap_nodes=0),
        s.threshold_m,
        s.ground_threshold_m,
        planner_model=planner_model(model),
        safety=s,
    )


@pytest.fixture(scope="module")
def switch(model, presets):
    sw = new_switch(model, presets, PlannerConfig(roadmap_nodes=0))
    yield sw
    sw.shutdown()


def next_presets(model, presets) -> dict[str, str]:
    """Each arm's preset after its start one (the files' order): ours "extended"."""
    return {a: next(n for n in presets.in_order(a) if n != presets.start(a)) for a in model.arms}


def farthest_move(model, presets):
    """(arm, axis, start, goal): the arm whose tool moves farthest along one axis of its base frame from its start
    preset to its next one, and that axis's tool coordinate at both (ours: the long arm, x 0.34 m to 1.29 m)."""
    q0, q1 = start_configuration(presets, model), presets.full_configuration(next_presets(model, presets))
    moves = []
    for a in model.arms:
        t, g = model.tool_position_in_arm_base(a, q0), model.tool_position_in_arm_base(a, q1)
        k = int(np.argmax(np.abs(g - t)))
        moves.append((abs(g[k] - t[k]), a, k, float(t[k]), float(g[k])))
    _, arm, k, t, g = max(moves)
    return arm, k, t, g


def moved_wall(s, model, presets, excludes: bool):
    """(arm, ``s`` with one face of that arm's box moved): across the path of :func:`farthest_move`, halfway
    between the tool's start and goal (``excludes``: the goal is outside), or halfway between the goal and the wall
    (both still inside)."""
    arm, k, t, g = farthest_move(model, presets)
    lo, hi = (list(x) for x in s.wall_box(arm))
    face = hi if g > t else lo
    face[k] = 0.5 * (t + g) if excludes else 0.5 * (g + face[k])
    return arm, with_wall_box(s, arm, lo, hi)


def wait_until_not_planning(sw, timeout_s=5.0):
    assert sw.wait_planned(timeout_s)
    return sw.status()


def goal_in_the_other_part(model, presets):
    """(walls, goal): walls that split the free space (``test_planning_roadmap.separation``: ours its own) and a
    valid goal inside them in another part than the start presets (docs/notes/issue-14.md): no path inside the
    walls reaches it, so a search for it runs its whole budget."""
    if robot_name(model) in NOT_SEPARABLE:
        pytest.skip(NOT_SEPARABLE[robot_name(model)])
    s, arm, rm, _, _, other = separation(model, presets, robot_safety(model))
    goal = start_q(model, presets)
    goal[model.arm_q_indices[arm]] = rm.nodes[np.flatnonzero(rm.component == other)[0]]
    return s, goal


def test_request_returns_while_planning_and_the_arms_hold_until_a_path_is_ready(model, presets):
    s, goal = goal_in_the_other_part(model, presets)
    sw = new_switch(model, presets, PlannerConfig(budget_s=20.0, retries=0, roadmap_nodes=0), s)
    start = start_q(model, presets)
    sw.request(start, SwitchRequest(goal_q=goal))
    first = sw.status()
    assert first.state == "planning" and 0.0 <= first.progress < 1.0  # request() returned before the plan
    assert sw.step(0.0, start, True) is None  # and the arms hold meanwhile
    assert sw.status().state == "planning"
    sw.cancel("test over")
    assert wait_until_not_planning(sw).state == "failed"
    sw.shutdown()


def test_a_planned_path_is_observable_and_executing(switch, model, presets):
    start = start_configuration(presets, model)
    switch.request(start, SwitchRequest(presets=next_presets(model, presets)))
    st = wait_until_not_planning(switch)
    assert st.state == "executing" and st.path is not None and st.path.dense.ok
    assert switch.step(0.0, start, True) is not None


def test_bad_request_ends_failed_with_the_named_error(switch, model, presets):
    switch.request(start_configuration(presets, model), SwitchRequest(presets={model.arms[-1]: "nope"}))
    st = wait_until_not_planning(switch)
    assert st.state == "failed" and isinstance(st.error, UnknownPresetRequestError)
    assert "nope" in st.reason


def test_cancel_while_planning_fails_with_cancelled(switch, model, presets):
    start = start_configuration(presets, model)
    first = model.arms[0]
    switch.request(start, SwitchRequest(presets={first: next_presets(model, presets)[first]}))
    switch.cancel("operator cancelled")
    st = switch.status()
    assert st.state == "failed" and isinstance(st.error, PlanningCancelledError)
    wait_until_not_planning(switch)
    assert switch.status().state == "failed"
    assert switch.step(0.0, start, True) is None


def run_through_supervisor(model, switch, start, release_ticks=range(0), max_ticks=3000):
    sup = Supervisor(model, robot_safety(model), DT_S)
    sup.seed(start)
    assert sup.operator.arm(255, OperatorInput(stamp_s=0.0)).ok
    q = start.copy()
    log = []
    for k in range(max_ticks):
        now = k * DT_S
        held = frozenset() if k in release_ticks or k == 0 else frozenset({"deadman"})  # k = 0: fresh press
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
    start = start_configuration(presets, model)
    goal = presets.full_configuration(next_presets(model, presets))
    switch.request(start, SwitchRequest(presets=next_presets(model, presets)))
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
    # the supervisor never had to stop the planned motion for clearance or a wall
    s = robot_safety(model)
    walls = Walls(model, s, DT_S)
    for _, qq, _ in log:
        robot, ground = model.min_distance_all(qq)
        assert robot.distance_m >= s.threshold_m - 1e-9 and ground.distance_m >= s.ground_threshold_m - 1e-9
        model.forward(qq)
        assert np.max(walls.excess(walls.positions())) <= s.wall_tolerance_m


def test_abort_during_execution_stops_it(model, presets, switch):
    start = start_configuration(presets, model)
    first = model.arms[0]
    switch.request(start, SwitchRequest(presets={first: next_presets(model, presets)[first]}))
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

    s = robot_safety(model)
    sw = new_switch(model, presets)
    try:
        start = start_configuration(presets, model)
        goal = SwitchRequest(presets=next_presets(model, presets))
        sw.request(start, goal)
        assert wait_until_not_planning(sw).state == "executing"
        assert not sw.reconfigure(replace(s))  # the same configuration: the switch goes on
        assert not sw.reconfigure(replace(s, stale_input_s=0.2))  # nothing the planner keeps to: recorded only
        assert sw.status().state == "executing" and sw.planner.safety.stale_input_s == 0.2
        # a face of the arm's box across its tool's way, halfway (ours: the long arm's x, 0.34 m folded, 1.29 m
        # extended: a wall at 0.81 m): the goal is outside
        arm, inner = moved_wall(s, model, presets, excludes=True)
        assert sw.reconfigure(inner)
        st = sw.status()
        assert st.state == "failed" and "walls or clearances changed" in st.reason
        assert sw.step(0.0, start, True) is None  # the cancelled path sends nothing more
        sw.request(start, goal)
        st = wait_until_not_planning(sw)
        assert st.state == "failed" and isinstance(st.error, GoalOutsideWallsError), st.reason
        assert model.description.arm(arm).tool_frame in st.reason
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
    sw = new_switch(model, presets)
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
                release.wait(5.0)  # the superseded worker's tail (a dense re-check) as long as the test wants
            return real(*args, **kwargs)
        finally:
            with guard:
                inside[0] -= 1

    sw.planner.plan = plan
    try:
        start = start_configuration(presets, model)
        goals = next_presets(model, presets)
        first = SwitchRequest(presets={model.arms[0]: goals[model.arms[0]]})
        second = SwitchRequest(presets=goals)
        sw.request(start, first)
        _wait(lambda: len(entered) == 1)
        sw.request(start, second)
        time.sleep(0.3)  # without the lock the second worker is inside within milliseconds
        assert entered == [first], "the next worker planned while the superseded one was still inside"
        release.set()
        st = wait_until_not_planning(sw)
        assert entered == [first, second] and peak[0] == 1
        assert st.state == "executing" and st.request_id == 2, st.reason
        np.testing.assert_allclose(st.path.goal, presets.full_configuration(goals), atol=1e-9)
    finally:
        release.set()
        sw.shutdown()


def test_a_reconfiguration_builds_the_new_planner_off_the_callers_thread_and_before_the_next_plan(
    model, presets, monkeypatch
):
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

    s = robot_safety(model)
    sw = new_switch(model, presets)
    monkeypatch.setattr(switch_module, "SwitchPlanner", recording)
    try:
        no_such = f"{model.arms[0]}_no_such_frame"
        with pytest.raises(KeyError, match=no_such):
            sw.reconfigure(replace(s, wall_extra_frames=(no_such,)))
        assert built_in == [] and sw.status().state == "idle"
        arm, inner = moved_wall(s, model, presets, excludes=True)
        assert sw.reconfigure(inner)
        sw.request(start_configuration(presets, model), SwitchRequest(presets={arm: next_presets(model, presets)[arm]}))
        st = wait_until_not_planning(sw)
        assert st.state == "failed" and isinstance(st.error, GoalOutsideWallsError), st.reason
        assert built_in and threading.current_thread().name not in built_in, built_in
        assert sw.wait_roadmap(5.0) is False and sw.planner.safety == inner  # no roadmap asked (0 nodes)
    finally:
        sw.shutdown()


def test_a_planner_that_could_not_be_built_fails_requests_naming_why_and_the_next_request_builds_it(
    model, presets, monkeypatch
):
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

    s = robot_safety(model)
    sw = new_switch(model, presets)
    monkeypatch.setattr(switch_module, "SwitchPlanner", flaky)
    try:
        arm, inner = moved_wall(s, model, presets, excludes=False)  # moved, the goal still inside
        request = SwitchRequest(presets={arm: next_presets(model, presets)[arm]})
        old = sw.planner
        assert sw.reconfigure(inner)
        start = start_configuration(presets, model)
        for _ in range(2):
            sw.request(start, request)
            st = wait_until_not_planning(sw)
            assert st.state == "failed" and "kernel out of memory" in st.reason, st.reason
            assert "request it again" in st.reason and sw.planner is old
        assert not sw.reconfigure(replace(inner))  # the same walls: nothing to rebuild
        fail["on"] = False
        sw.request(start, request)
        st = wait_until_not_planning(sw, 30.0)
        assert st.state in ("executing", "done"), st.reason
        assert sw.planner is not old and sw.planner.safety == inner and sw.rebuild_error is None
    finally:
        sw.shutdown()


def test_without_a_planner_model_given_the_worker_gets_a_model_of_this_robot(model, presets):
    """``planner_model`` omitted: the switch builds the worker's own instance from this robot's URDF, SRDF and
    description (it built ``RobotModel(urdf)``: our SRDF's pairs and our arms, for any robot's URDF), and a
    switch planned by it ends at this robot's presets."""
    sw = ConfigurationSwitch(model, presets, PlannerConfig(roadmap_nodes=0), build_roadmap=False)
    try:
        wm = sw.planner.model
        assert wm is not model
        assert wm.arms == model.arms and wm.srdf_path == model.srdf_path
        assert wm.disabled_pairs == model.disabled_pairs and wm.group_pairs == model.group_pairs
        path = sw.planner.plan(start_q(model, presets), SwitchRequest(presets=next_presets(model, presets)))
        goal = presets.full_configuration({**{a: presets.start(a) for a in model.arms}, **next_presets(model, presets)})
        arms = np.concatenate([model.arm_q_indices[a] for a in model.arms])
        assert np.allclose(path.goal[arms], goal[arms])
    finally:
        sw.shutdown()
