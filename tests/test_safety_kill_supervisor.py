"""supervisor.py alone (docs/notes/mutation.md): the final exact check's rule (every walled frame within its box +
wall_tolerance_m or no worse than the current setpoint + 1e-9, and every watched pair safe), the path of the
collision measure, and the tick's bookkeeping that the stage tests do not look at. Fast, seeded.

On each robot the suite runs on (``robot``: ours, Baxter, the four-arm robot; ``tests/robots.py``), from its start
preset with its own safety configuration: the arm whose wall a test moves is the robot's second (its tool the
second walled frame), the teleop drives the first; every wall and pair situation is computed from the robot's own
description (its arms, joints, tool and base frames, walls). The tracks exist on ours only: their tests skip
elsewhere."""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin
import pytest

from onboard.safety.config import OWN_ARMS, SafetyConfig
from onboard.safety.motion_request import MotionRequest
from onboard.safety.supervisor import Supervisor
from tests._loop_helpers import Loop
from tests.robots import robot_safety, start_configuration

DT = 0.005


# ---------------------------------------------------------------------------------------------- the situations
def _name(m) -> str:
    return m.urdf_path.stem


def _start(robot):
    """(model, the start configuration, its safety configuration); mimic joints where their leads put them."""
    m, p = robot
    return m, m.apply_mimic(start_configuration(p, m)), robot_safety(m)


def _with_upper(cfg: SafetyConfig, arm: str, upper) -> SafetyConfig:
    """``cfg`` with ``arm``'s box's upper corner ``upper`` (ours: its keys; another robot: ``arm_walls``)."""
    upper = tuple(float(v) for v in upper)
    if arm in OWN_ARMS:
        return dataclasses.replace(cfg, **{f"{arm}_wall_upper_m": upper})
    return dataclasses.replace(cfg, arm_walls={**cfg.arm_walls,
                                               arm: dataclasses.replace(cfg.arm_walls[arm], upper_m=upper)})


def _tool_x_row(m, q, arm: str) -> np.ndarray:
    """The row (nq) of the Jacobian of ``arm``'s tool position along its base frame's x (the x+ wall's normal)."""
    d = m.description.arm(arm)
    m.forward(q)
    pin.computeJointJacobians(m.model, m.data)
    J = pin.getFrameJacobian(m.model, m.data, m.frame_ids[d.tool_frame], pin.LOCAL_WORLD_ALIGNED)[:3]
    Rb = m.data.oMf[m.frame_ids[d.base_frame]].rotation
    return (Rb.T @ J)[0]


def _tool_at_start(robot, q=None):
    """(model, q (default: the start), its safety configuration, the wall arm (the second), its tool's
    walled-frame row, the tool's x in the arm's base frame, the arm's upper wall corner)."""
    m, q0, cfg = _start(robot)
    q = q0 if q is None else m.apply_mimic(np.array(q, dtype=float))
    arm = m.arms[1]
    sup = Supervisor(m, cfg, DT)
    sup.seed(q)
    i = [f for _, f in sup.walls.frames].index(m.description.arm(arm).tool_frame)
    # the tool's x computed here, not read from the walls stage
    d = m.description.arm(arm)
    m.forward(q)
    x = float(m.data.oMf[m.frame_ids[d.base_frame]].actInv(m.data.oMf[m.frame_ids[d.tool_frame]].translation)[0])
    assert x == pytest.approx(float(sup.walls.positions()[i][0]), abs=1e-12)
    return m, q, cfg, arm, i, x, cfg.wall_box(arm)[1]


def _tool_out_of_box(robot, excess_m: float):
    """(model, q, cfg, arm, row): a configuration whose wall arm's box ends ``excess_m`` inside its tool at the
    start (x+ face): the tool is that far outside its wall."""
    m, q, cfg, arm, i, x, hi = _tool_at_start(robot)
    return m, q, _with_upper(cfg, arm, (x - excess_m, hi[1], hi[2])), arm, i


def _x_joint(m, q, arm: str) -> str:
    """The joint of ``arm`` that moves its tool most along its base frame's x."""
    idx = m.arm_q_indices[arm]
    return m.joint_names[int(idx[np.argmax(np.abs(_tool_x_row(m, q, arm)[idx]))])]


def _moved(m, q, joint: str, dv: float) -> np.ndarray:
    q2 = q.copy()
    q2[m.q_index(joint)] += dv
    return q2


def _arm_joints(m, arm: str) -> list[str]:
    return [m.joint_names[int(k)] for k in m.arm_q_indices[arm]]


def _worse_step(m, q, sup, joint: str, i: int) -> float:
    """The direction (+-0.01 rad) of ``joint`` that carries walled frame ``i`` further out."""
    return next(dv for dv in (0.01, -0.01) if float(sup._check(_moved(m, q, joint, dv))[2][i]) > sup._excess[i])


def test_the_final_check_accepts_a_frame_within_tolerance_or_no_worse_than_now(robot):
    m, q, cfg, arm, i = _tool_out_of_box(robot, 0.004)
    sup = Supervisor(m, cfg, DT)
    sup.seed(q)
    e0 = float(sup._excess[i])
    assert e0 == pytest.approx(0.004, abs=1e-9)
    assert sup._check(q)[0] is True                    # no worse than now: fine although outside
    # a candidate that makes it worse, by more than 1e-9 (not by a metre): refused
    j = _x_joint(m, q, arm)
    for dv in (0.01, -0.01):
        q2 = _moved(m, q, j, dv)
        e2 = float(sup._check(q2)[2][i])
        assert (sup._check(q2)[0] is True) == (e2 <= e0 + 1e-9 or e2 <= cfg.wall_tolerance_m), (dv, e2)
    worse = [dv for dv in (0.01, -0.01) if float(sup._check(_moved(m, q, j, dv))[2][i]) > e0]
    assert worse, "one direction goes further out"
    assert sup._check(_moved(m, q, j, worse[0]))[0] is False
    # inside, moving toward a wall but staying within the tolerance: fine
    sup2 = Supervisor(m, robot_safety(m), DT)
    sup2.seed(q)
    q3 = next(q3 for j in _arm_joints(m, arm) for dv in (0.01, -0.01)
              if float(sup2._check(q3 := _moved(m, q, j, dv))[2][i]) > float(sup2._excess[i]))
    assert float(sup2._check(q3)[2][i]) < 0.0 and sup2._check(q3)[0] is True


def test_the_final_check_tolerance_and_the_no_worse_margin_are_inclusive(robot):
    m, q, cfg0, arm, i = _tool_out_of_box(robot, 0.004)
    sup0 = Supervisor(m, cfg0, DT)
    sup0.seed(q)
    j = _x_joint(m, q, arm)
    q2 = _moved(m, q, j, _worse_step(m, q, sup0, j, i))
    e2 = sup0._check(q2)[2]
    # the tolerance exactly at the candidate's excess: accepted
    cfg = dataclasses.replace(cfg0, wall_tolerance_m=float(e2[i]))
    sup = Supervisor(m, cfg, DT)
    sup.seed(q)
    assert float(sup._excess[i]) < float(e2[i]) and sup._check(q2)[0] is True
    # the current excess exactly 1e-9 below the candidate's: accepted (within the margin)
    sup0._excess = e2.copy()
    for k in range(len(e2)):
        x = e2[k] - 1e-9
        for _ in range(100):
            if x + 1e-9 == e2[k]:
                break
            x = np.nextafter(x, np.inf if x + 1e-9 < e2[k] else -np.inf)
        assert x + 1e-9 == e2[k]
        sup0._excess[k] = x
    assert sup0._check(q2)[0] is True
    sup0._excess = e2 - 2e-9
    assert sup0._check(q2)[0] is False


def _walled_excess(m, cfg, q) -> np.ndarray:
    from onboard.safety.walls import Walls

    w = Walls(m, cfg, DT)
    m.forward(q)
    return w.excess(w.positions())


def _near_a_pair(robot):
    """(model, q, q_in, arm): the wall arm (the second) moved from the start on a straight line in its joints
    toward a seeded configuration where it is 1 cm or more below d0 from another body of the robot (the chassis,
    a flipper, the pedestal, another arm; the model's own exact distance), meeting such a body, not its own links,
    first: ``q`` the last sample of the line with every pair of the arm above d0, ``q_in`` the next, below it; both
    inside the walls."""
    m, q0, cfg = _start(robot)
    arm = m.arms[1]
    idx = m.arm_q_indices[arm]
    d0 = cfg.d0_m
    lo = np.maximum(m.lower[idx], -np.pi)
    hi = np.minimum(m.upper[idx], np.pi)
    rng = np.random.default_rng(20240615)
    assert m.min_distance(q0, arm).distance_m > d0
    for _ in range(400):
        target = q0.copy()
        target[idx] = rng.uniform(lo, hi)
        r = m.min_distance(target, arm)
        if r.distance_m > d0 - 0.01 or m.arm_of_frame(r.body_other) == arm:
            continue
        prev = q0
        for s in np.linspace(0.0, 1.0, 201)[1:]:
            qs = q0 + s * (target - q0)
            r = m.min_distance(qs, arm)
            if r.distance_m < d0:
                break
            prev = qs
        if m.arm_of_frame(r.body_other) == arm:      # met its own links first
            continue
        if np.all(_walled_excess(m, cfg, prev) < 0.0) and np.all(_walled_excess(m, cfg, qs) < 0.0):
            return m, prev, qs, arm
    pytest.fail(f"{_name(m)}: no seeded line from the start brings {arm} below d0 inside its walls")


def test_the_final_check_needs_the_walls_and_the_pairs_both(robot):
    m, q, q_in, arm = _near_a_pair(robot)
    cfg = robot_safety(m)
    sup = Supervisor(m, cfg, DT)
    sup.seed(q)
    assert m.min_distance(q, arm).distance_m > cfg.d0_m
    # a candidate closer to the rest of the robot (below d0): walls fine, pairs not
    assert m.min_distance(q_in, arm).distance_m < cfg.d0_m
    ok, meas, excess = sup._check(q_in)
    assert bool(np.all(excess <= cfg.wall_tolerance_m)) and ok is False
    # a candidate outside a wall with the pairs fine: refused too
    m2, q2, cfg2, arm2, i = _tool_out_of_box(robot, 0.004)
    sup3 = Supervisor(m2, cfg2, DT)
    sup3.seed(q2)
    j = _x_joint(m2, q2, arm2)
    q_out = _moved(m2, q2, j, _worse_step(m2, q2, sup3, j, i))
    ok, meas, excess = sup3._check(q_out)
    assert sup3.collision.is_safe(meas, sup3._meas) and ok is False


@pytest.mark.parametrize("compiled", [None, False])
def test_the_supervisor_passes_its_collision_path_to_the_stage(compiled, robot):
    """compiled=False: the Python path; None: the kernel where it is available (None without it, e.g. with
    DUALARM_PURE_PYTHON=1), also after a reconfiguration."""
    from onboard.safety.self_collision import compiled_measure

    m, _, cfg = _start(robot)
    want = None if compiled is False else compiled_measure(m)
    sup = Supervisor(m, cfg, DT, compiled=compiled)
    assert sup.collision._compiled is want
    sup.reconfigure(dataclasses.replace(cfg, d0_m=0.03))
    assert sup.collision._compiled is want


def _armed(robot, **kw) -> Loop:
    m, q, _ = _start(robot)
    return Loop(q, dt_s=DT, robot=robot, **kw)


def _needs_tracks(m) -> None:
    if not m.description.tracks:
        pytest.skip(f"{_name(m)} has no tracks (its description's tracks are empty): the track ramp is ours only")


def test_the_tracks_follow_the_request_within_the_limits_and_stop_on_a_hold(robot):
    _needs_tracks(robot[0])
    loop = _armed(robot)
    cfg = loop.sup.cfg
    a = cfg.track_accel_limit_rad_s2 * DT
    v = [0.0, 0.0]
    for k in range(60):
        loop.t += DT
        req = MotionRequest("base", loop.sup.q_setpoint, track_velocity_rad_s=[3, -50])   # ints, and beyond the limit
        out = loop.sup.tick(req, loop.inp(), loop.t, 0.1)
        v = [v[0] + min(max(3.0 - v[0], -a), a), v[1] + min(max(-cfg.track_velocity_limit_rad_s - v[1], -a), a)]
        assert np.allclose(out.track_velocity_rad_s, v, rtol=0, atol=1e-12), k
        assert "VELOCITY_LIMITED" in [str(c) for c in out.status.codes]
    assert out.track_velocity_rad_s[0] == 3.0 and out.track_velocity_rad_s[1] < -3.5
    # deadman released: the tracks ramp down at the profile deceleration (not the quick stop)
    loop.t += DT
    out = loop.sup.tick(MotionRequest("base", loop.sup.q_setpoint, track_velocity_rad_s=[3, -50]),
                        loop.inp(deadman=False), loop.t, 0.1)
    assert out.track_velocity_rad_s[0] == pytest.approx(3.0 - a)


def test_the_tracks_quick_stop_on_an_estop(robot):
    _needs_tracks(robot[0])
    loop = _armed(robot)
    cfg = loop.sup.cfg
    for _ in range(30):
        loop.t += DT
        out = loop.sup.tick(MotionRequest("base", loop.sup.q_setpoint, track_velocity_rad_s=[2.0, 2.0]),
                            loop.inp(), loop.t, 0.1)
    v0 = out.track_velocity_rad_s.copy()
    loop.t += DT
    out = loop.sup.tick(MotionRequest("base", loop.sup.q_setpoint, track_velocity_rad_s=[2.0, 2.0]),
                        loop.inp(pressed=frozenset({"estop"})), loop.t, 0.1)
    assert out.status.estop_latched
    assert np.allclose(out.track_velocity_rad_s, np.maximum(v0 - cfg.track_quick_stop_rad_s2 * DT, 0.0))


def test_a_non_finite_operator_input_is_a_fault_that_holds(robot):
    loop = _armed(robot)
    q = loop.sup.q_setpoint
    for bad in ("x", "y", "z", "r", "stamp_s"):
        n0 = loop.sup.rejected_inputs
        inp = loop.inp()
        inp = dataclasses.replace(inp, **{bad: float("nan")})
        loop.t += DT
        out = loop.sup.tick(MotionRequest("joint", q + 0.01, group=tuple(range(loop.model.nq))), inp, loop.t, 0.1)
        assert "FAULT" in [str(c) for c in out.status.codes] and out.status.detail == "non-finite operator input"
        assert loop.sup.rejected_inputs == n0 + 1 and out.status.rejected_inputs == n0 + 1
        assert np.array_equal(out.q_setpoint, q)                       # held


def _near_wall_loop(robot, gap_m: float, q=None, **over):
    """The start configuration (or ``q``) with the wall arm's x+ wall ``gap_m`` ahead of its tool; armed."""
    m, q, cfg, arm, i, x, hi = _tool_at_start(robot, q)
    cfg = dataclasses.replace(_with_upper(cfg, arm, (x + gap_m, hi[1], hi[2])), **over)
    return Loop(q, dt_s=DT, safety=cfg, robot=robot), m, q, arm, i


def test_a_step_against_a_wall_is_the_projection_onto_the_walls_and_the_gates_box(robot):
    """Stages 4-6 together: the request projected onto the wall rows and the joint gate's box at once (the box
    joins the projection where the first result leaves it), so that a joint at its bound does not turn the step
    off the wall. Reference: the same projection with every box row from the start."""
    from onboard.safety.projection import project_onto_halfspaces
    from onboard.safety.status import SupervisorStatus

    loop, m, q, arm_name, i = _near_wall_loop(robot, 0.003)
    sup = loop.sup
    arm = m.arm_q_indices[arm_name]
    group = np.zeros(m.nq, dtype=bool)
    group[arm] = True
    rng = np.random.default_rng(4)
    checked = 0
    for k in range(6):
        q0 = sup.q_setpoint
        dq_last = sup.dq_last.copy()
        # toward the wall, fast: the projection onto the wall alone leaves the gate's box
        Jx = _tool_x_row(m, q0, arm_name)
        dq_req = np.where(group, 0.02 * np.sign(Jx) + rng.normal(0.0, 0.004, m.nq), 0.0)
        m.forward(q0)
        pin.computeJointJacobians(m.model, m.data)
        rows_w, b_w = sup.walls.constraints(sup.walls.positions(), dq_req, group, SupervisorStatus(), restore=True)
        rows_c, b_c, _ = sup.collision.constraints(sup._meas, dq_req, group, SupervisorStatus(), restore=True)
        assert rows_w, "the wall is near"
        lo, hi = sup.gate.box(q0, dq_last)
        box_rows = [e for j in arm for e in (np.eye(m.nq)[j], -np.eye(m.nq)[j])]
        box_b = [x for j in arm for x in (hi[j], -lo[j])]
        A = np.array(rows_w + rows_c + box_rows)
        b = np.array(b_w + b_c + box_b)
        want = np.where(group, project_onto_halfspaces(dq_req, A, b, max_iter=400), 0.0)
        # the box binds: the wall's projection alone leaves it (else the box's joining is not looked at)
        alone = project_onto_halfspaces(dq_req, np.array(rows_w + rows_c), np.array(b_w + b_c))
        assert np.any((alone[arm] > hi[arm] + 1e-9) | (alone[arm] < lo[arm] - 1e-9)), k
        loop.t += DT
        out = sup.tick(MotionRequest("joint", q0 + dq_req, group=tuple(arm.tolist())), loop.inp(), loop.t, 0.1)
        codes = [str(c) for c in out.status.codes]
        assert "FINAL_CHECK_HOLD" not in codes, codes
        assert np.allclose(out.q_setpoint - q0, want, rtol=0, atol=1e-9), (k, out.q_setpoint - q0 - want)
        assert np.any(np.abs(want[arm]) > 1e-7)                       # it does move
        checked += 1
    assert checked == 6


def test_non_numeric_requests_are_faults_not_exceptions(robot):
    """A request whose arrays are not numbers is refused with FAULT and a reason, like any malformed request
    (hold is a valid output, an exception out of tick is not)."""
    loop = _armed(robot)
    m, q = loop.model, loop.sup.q_setpoint
    j = int(m.arm_q_indices[m.arms[0]][0])
    cases = [
        (MotionRequest("base", q, track_velocity_rad_s=["a", "b"]), "request arrays are not numeric"),
        (MotionRequest("cartesian", q, group=(j,), tool_twist=["a"] * 6, dq_per_twist=np.zeros((m.nq, 6))),
         "tool_twist / dq_per_twist malformed or non-finite"),
        (MotionRequest("cartesian", q, group=(j,), tool_twist=np.zeros(6), dq_per_twist=[["x"] * 6] * m.nq),
         "tool_twist / dq_per_twist malformed or non-finite"),
    ]
    for req, why in cases:
        loop.t += DT
        out = loop.sup.tick(req, loop.inp(), loop.t, 0.1)
        assert "FAULT" in [str(c) for c in out.status.codes] and out.status.detail == why
        assert np.array_equal(out.q_setpoint, q)


def test_a_measured_frame_outside_its_wall_is_named_and_stops_whichever_frame_it_is(robot):
    """The wall arm's tool (the second walled frame) measured 8 mm outside its x+ wall, the setpoint 2 mm inside:
    a protective stop naming it (the worst frame counts, not the first)."""
    m, q, cfg0, arm, i = _tool_out_of_box(robot, -0.002)
    tool = m.description.arm(arm).tool_frame
    assert i == 1
    if _name(m) == "dualarm":
        assert tool == "short_arm_tool"
    sup = Supervisor(m, cfg0, DT)
    sup.seed(q)
    x0 = sup.walls.positions()[i][0]
    q_meas = None
    for j in _arm_joints(m, arm):
        for dv in (0.05, -0.05):
            sup.seed(_moved(m, q, j, dv))
            if sup.walls.positions()[i][0] > x0 + 0.01:
                q_meas = _moved(m, q, j, dv)
                break
        if q_meas is not None:
            break
    assert q_meas is not None
    loop = Loop(q, dt_s=DT, safety=cfg0, robot=robot)
    out = loop.step(loop.inp(), q_measured=q_meas)
    assert loop.sup.operator.fault == "PROTECTIVE_STOP"
    assert f"measured {tool} " in out.status.detail and "outside its wall" in out.status.detail


@pytest.mark.parametrize("fails", [0, 1, 2, 3])
def test_a_failed_final_check_brakes_then_quick_stops_then_holds(fails, robot):
    """The fall-backs in order (module docstring): the gate-feasible braking step, the quick-stop brake, a plain
    hold; each candidate is checked at q + dq. The check is scripted to fail ``fails`` times."""
    loop = _armed(robot)
    m, sup = loop.model, loop.sup
    for _ in range(40):                                 # moving: the tool on a straight line, fast
        out = loop.step(loop.inp(x=1.0))
    q0, dq_last = sup.q_setpoint, sup.dq_last.copy()
    seen: list[np.ndarray] = []
    real = sup._check

    def scripted(q_cand):
        seen.append(np.array(q_cand))
        ok, meas, excess = real(q_cand)
        return (len(seen) > fails) and ok, meas, excess

    sup._check = scripted
    out = loop.step(loop.inp(x=1.0))
    sup._check = real
    codes = [str(c) for c in out.status.codes]
    brake = sup.gate.limit(q0, dq_last, np.zeros(m.nq), None)
    quick = sup.gate.limit(q0, dq_last, np.zeros(m.nq), None, sup.cfg.quick_stop_accel_scale)
    assert np.any(np.abs(quick) > 1e-6), "too fast to stop in one quick-stop tick"
    if fails == 0:                                      # the candidate itself, checked where it is committed
        assert len(seen) == 1 and np.array_equal(seen[0], out.q_setpoint) and "FINAL_CHECK_HOLD" not in codes
        assert out.status.quick_stop is False
        return
    assert "FINAL_CHECK_HOLD" in codes
    assert np.allclose(seen[1], q0 + brake, rtol=0, atol=1e-15)
    if fails == 1:
        assert np.allclose(out.q_setpoint, q0 + brake, rtol=0, atol=1e-15) and out.status.quick_stop is False
    else:
        assert np.allclose(seen[2], q0 + quick, rtol=0, atol=1e-15) and out.status.quick_stop is True
        want = q0 + quick if fails == 2 else q0
        assert np.allclose(out.q_setpoint, want, rtol=0, atol=1e-15)
    if fails == 3:
        assert np.array_equal(seen[3], q0) and np.array_equal(sup.dq_last, np.zeros(m.nq))
    assert len(seen) == min(fails, 3) + 1
    # the next tick starts from what was committed
    assert np.array_equal(sup.q_setpoint, out.q_setpoint)


def test_a_passing_final_check_commits_the_candidate_without_quick_stop(robot):
    loop = _armed(robot)
    for _ in range(5):
        prev = loop.sup.q_setpoint
        out = loop.step(loop.inp(x=1.0))
        assert out.status.quick_stop is False and "FINAL_CHECK_HOLD" not in [str(c) for c in out.status.codes]
        assert np.allclose(loop.sup.dq_last, out.q_setpoint - prev, rtol=0, atol=1e-15)
    assert np.any(np.abs(loop.sup.dq_last) > 1e-6)


def test_only_the_requested_group_moves_bit_for_bit(robot):
    """Joints outside the request's group keep their setpoint exactly (module docstring), whether the group is
    one joint (the first arm's third), an arm (the second), or empty (a base request)."""
    loop = _armed(robot)
    m = loop.model
    first = m.arm_q_indices[m.arms[0]]
    j = int(first[min(2, len(first) - 1)])
    second = tuple(int(k) for k in m.arm_q_indices[m.arms[1]])
    toward_mid = np.where(loop.sup.q_setpoint < 0.5 * (loop.sup.gate.lo + loop.sup.gate.hi), 1.0, -1.0)
    for req_group, moved in (((j,), {j}), ((), set()), (second, set(second))):
        for _ in range(5):
            q0 = loop.sup.q_setpoint
            qd = q0 + 0.01 * toward_mid                  # every joint asked to move (away from its limits)
            loop.t += DT
            out = loop.sup.tick(MotionRequest("joint" if req_group else "base", qd, group=req_group), loop.inp(),
                                loop.t, 0.1)
            others = [k for k in range(m.nq) if k not in moved]
            assert np.array_equal(out.q_setpoint[others], q0[others]), req_group
            assert out.status.group == tuple(sorted(moved))
        if moved:
            s = sorted(moved)
            assert np.all((out.q_setpoint[s] - q0[s]) * toward_mid[s] > 0.0), req_group
        for _ in range(30):                              # come to rest before the next group
            loop.t += DT
            loop.sup.tick(MotionRequest("hold", loop.sup.q_setpoint), loop.inp(), loop.t, 0.1)


def test_tracks_within_their_limit_are_not_reported_and_the_sources_numbers_are_passed_on(robot):
    """The source's condition number and codes reach the status on every robot; on ours (tracks) a track request
    within its limit is not reported as limited."""
    loop = _armed(robot)
    tracks = np.array([1.0, -1.0]) if loop.model.description.tracks else np.zeros(2)
    loop.t += DT
    req = MotionRequest("base", loop.sup.q_setpoint, track_velocity_rad_s=tracks, condition_number=12.5,
                        codes=("DECELERATE_FOR_SINGULARITY",))
    out = loop.sup.tick(req, loop.inp(), loop.t, 0.1)
    codes = [str(c) for c in out.status.codes]
    assert "VELOCITY_LIMITED" not in codes and "DECELERATE_FOR_SINGULARITY" in codes
    assert out.status.condition_number == 12.5


def test_a_robot_without_tracks_drives_none_and_reports_no_track_limit(robot):
    """A track request on a robot whose description has no tracks (Baxter, the four-arm robot: the d-pad of the
    base functions still makes one) drives nothing and is not reported as VELOCITY_LIMITED (it was ramped and
    reported, and only the service threw the result away)."""
    m = robot[0]
    if m.description.tracks:
        pytest.skip("this robot has tracks (ours: their ramp is the tests above)")
    loop = _armed(robot)
    for _ in range(20):
        loop.t += DT
        req = MotionRequest("base", loop.sup.q_setpoint, track_velocity_rad_s=np.array([50.0, -50.0]))
        out = loop.sup.tick(req, loop.inp(), loop.t, 0.1)
        assert np.array_equal(out.track_velocity_rad_s, np.zeros(2))
        assert "VELOCITY_LIMITED" not in [str(c) for c in out.status.codes]


def _twist_request(sup, m, arm, tw, outside=None):
    """A Cartesian request: q_desired = q + M tw with M the damped pseudo-inverse of the tool's linear Jacobian
    (arm base frame) times dt, on the arm's joints (``outside``: M's rows of every other joint, which a source's
    map may give and the group must leave alone)."""
    d = m.description.arm(arm)
    q0 = sup.q_setpoint
    m.forward(q0)
    pin.computeJointJacobians(m.model, m.data)
    J = pin.getFrameJacobian(m.model, m.data, m.frame_ids[d.tool_frame], pin.LOCAL_WORLD_ALIGNED)
    Rb = m.data.oMf[m.frame_ids[d.base_frame]].rotation
    idx = m.arm_q_indices[arm]
    Jb = np.vstack([Rb.T @ J[:3], Rb.T @ J[3:]])[:, idx]
    M = np.zeros((m.nq, 6)) if outside is None else np.array(outside, dtype=float)
    M[idx] = Jb.T @ np.linalg.inv(Jb @ Jb.T + 1e-4 * np.eye(6)) * DT
    return MotionRequest("cartesian", q0 + M @ tw, group=tuple(idx.tolist()), arm=arm, tool_twist=tw, dq_per_twist=M)


def test_a_twist_clipped_at_a_wall_changes_only_the_arms_joints(robot):
    """6 cm from the x+ wall (no wall row yet), no pair watched, 1 m/s outward: the Cartesian clip (at the wall
    arm's own tool, the first arm's elsewhere: in its second preset) removes most of it, re-mapped through the
    request's map on the group's joints, and no constraint row zeroes what the re-map might add outside the arm
    (the source's map names every joint)."""
    from onboard.safety.status import SupervisorStatus

    m, p = robot
    a0 = m.arms[0]
    q = p.full_configuration({**{a: p.start(a) for a in m.arms}, a0: p.in_order(a0)[1]})
    loop, m, q, arm, i = _near_wall_loop(robot, 0.06, q, collision_watch_m=0.05)
    assert loop.sup._meas.near == {}
    sup = loop.sup
    q0 = sup.q_setpoint
    d = m.description.arm(arm)
    m.forward(q0)
    p_tool = m.data.oMf[m.frame_ids[d.base_frame]].actInv(m.data.oMf[m.frame_ids[d.tool_frame]].translation)
    p_other = m.data.oMf[m.frame_ids[m.description.arm(a0).base_frame]].actInv(
        m.data.oMf[m.frame_ids[m.description.arm(a0).tool_frame]].translation)
    assert abs(p_other[0] - p_tool[0]) > 0.1, "the first arm's tool elsewhere"
    outside = np.random.default_rng(5).normal(0.0, DT, (m.nq, 6))
    tw = np.array([1.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    req = _twist_request(sup, m, arm, tw, outside)
    tw2 = sup.walls.clip_twist(arm, np.array(p_tool), tw, SupervisorStatus())
    assert 0.0 < tw2[0] < 0.9 * tw[0]
    group = list(req.group)
    want = np.zeros(m.nq)
    want[group] = (req.dq_per_twist @ tw2)[group]
    into_gate: list[np.ndarray] = []
    gate_limit = sup.gate.limit

    def spy(q, dq_last, dq, st, *a):
        into_gate.append(np.array(dq))
        return gate_limit(q, dq_last, dq, st, *a)

    sup.gate.limit = spy
    loop.t += DT
    out = sup.tick(req, loop.inp(), loop.t, 0.1)
    del sup.gate.limit
    assert "DECELERATE_FOR_WALL" in [str(c) for c in out.status.codes]
    assert np.allclose(into_gate[0], want, rtol=0, atol=1e-12), into_gate[0] - want
    others = [k for k in range(m.nq) if k not in req.group]
    assert np.array_equal(out.q_setpoint[others], q0[others])
    assert np.any(out.q_setpoint[group] != q0[group])


def test_inside_the_wall_buffer_a_requested_motion_gives_the_margin_back(robot):
    from onboard.safety.walls import WALL_BUFFER_M

    loop, m, q, arm, i = _near_wall_loop(robot, 0.5 * WALL_BUFFER_M)   # the tool 0.1 mm from its wall
    sup = loop.sup
    x0 = sup.walls.positions()[i][0]
    for _ in range(3):                                   # a motion along the wall (y), requested
        req = _twist_request(sup, m, arm, np.array([0.0, 0.05, 0.0, 0.0, 0.0, 0.0]))
        loop.t += DT
        sup.tick(req, loop.inp(), loop.t, 0.1)
    m.forward(sup.q_setpoint)
    x1 = sup.walls.positions()[i][0]
    assert x1 < x0 - 0.3 * WALL_BUFFER_M, (x0, x1)      # moved back inward, not only along


def test_inside_the_collision_buffer_a_requested_motion_gives_the_margin_back(robot):
    """A pair 0.5 mm above d0 (inside BUFFER_M): with a motion requested, the step separates it (the bound is
    negative); the request itself hardly changes the pair (the joint of the arm, its gripper included, that
    changes it least)."""
    from onboard.safety.self_collision import BUFFER_M, SelfCollision

    m, q, _, arm = _near_a_pair(robot)
    cfg0 = robot_safety(m)
    sc = SelfCollision(m, cfg0, DT, compiled=False)
    meas = sc.measure(q)
    k, r = min(((k, r) for k, r in meas.near.items() if not m.is_ground_pair(k)), key=lambda kr: kr[1].distance_m)
    desc = m.description.arm(arm)
    joints = list(m.arm_q_indices[arm]) + ([m.q_index(desc.gripper_joint)] if desc.gripper_joint else [])

    def change(j: int) -> float:      # of the pair, the whole request (15 x 2 mrad) done at once
        qj = q.copy()
        qj[j] += 15 * 0.002
        near = sc.measure(m.apply_mimic(qj)).near
        return abs(near[k].distance_m - r.distance_m) if k in near else np.inf
    j = min(joints, key=change)
    assert change(j) < 0.1 * BUFFER_M, (m.joint_names[j], change(j))
    d0 = r.distance_m - 0.5 * BUFFER_M
    cfg = dataclasses.replace(cfg0, d0_m=d0, threshold_m=d0 + 0.01, collision_watch_m=0.1)
    loop = Loop(q, dt_s=DT, safety=cfg, robot=robot)
    group = tuple(sorted({int(g) for g in joints}))
    for _ in range(15):
        qd = loop.sup.q_setpoint
        qd[j] += 0.002
        loop.t += DT
        loop.sup.tick(MotionRequest("joint", qd, group=group), loop.inp(), loop.t, 0.1)
    d1 = loop.sup._meas.near[k].distance_m
    assert d1 > r.distance_m + 0.2 * BUFFER_M, (r.pair, r.distance_m, d1)


def _far_from_everything(robot):
    """(cfg, joint, q_hi): nothing watched within 0.05 m at the start, and a joint of the first arm (its third
    first) whose upper limit, 10 um inside, leaves it so and the walls clear."""
    m, q, cfg0 = _start(robot)
    cfg = dataclasses.replace(cfg0, collision_watch_m=0.05)
    sup = Supervisor(m, cfg, DT)
    sup.seed(q)
    assert sup._meas.near == {}
    first = [int(k) for k in m.arm_q_indices[m.arms[0]]]
    for j in first[2:] + first[:2]:
        if not np.isfinite(sup.gate.hi[j]):
            continue
        q2 = q.copy()
        q2[j] = sup.gate.hi[j] - 1e-5
        sup.seed(q2)
        if sup._meas.near == {} and np.all(sup._excess < 0.0):
            return cfg, j, q, q2
    pytest.fail(f"{_name(m)}: no joint of {m.arms[0]} reaches its limit clear of every pair and wall")


def test_the_gate_reports_what_it_clipped(robot):
    """Far from every wall and pair (nothing watched within 0.05 m) the joint gate alone limits the step and says
    what it clipped."""
    cfg, j, q, q2 = _far_from_everything(robot)
    loop = Loop(q, dt_s=DT, safety=cfg, robot=robot)
    assert loop.sup._meas.near == {}
    qd = loop.sup.q_setpoint
    qd[j] += 0.5                                         # far beyond one tick's velocity and acceleration
    loop.t += DT
    out = loop.sup.tick(MotionRequest("joint", qd, group=(j,)), loop.inp(), loop.t, 0.1)
    codes = [str(c) for c in out.status.codes]
    assert "ACCELERATION_LIMITED" in codes and "VELOCITY_LIMITED" in codes
    # toward a joint limit from just inside it
    loop2 = Loop(q2, dt_s=DT, safety=cfg, robot=robot)
    qd2 = loop2.sup.q_setpoint
    qd2[j] += 1e-4
    loop2.t += DT
    out2 = loop2.sup.tick(MotionRequest("joint", qd2, group=(j,)), loop2.inp(), loop2.t, 0.1)
    assert "JOINT_BOUND" in [str(c) for c in out2.status.codes]


def test_a_non_finite_step_from_the_stages_is_a_fault_and_brakes(robot):
    """Defence in depth: if the projection ever returned a non-finite step, the tick reports FAULT and commits the
    gate's braking step instead (finite, within the limits)."""
    from unittest import mock

    loop = _armed(robot)
    m = loop.model
    for _ in range(20):
        loop.step(loop.inp(x=1.0))
    sup = loop.sup
    q0, dq_last = sup.q_setpoint, sup.dq_last.copy()
    assert sup._meas.near, "watched pairs: the projection runs"
    assert np.any(np.abs(dq_last) > 1e-6), "moving: the brake is not a hold"
    with mock.patch("onboard.safety.supervisor.project_onto_halfspaces", lambda dq, A, b, **kw: dq * np.nan):
        out = loop.step(loop.inp(x=1.0))
    assert "FAULT" in [str(c) for c in out.status.codes]
    brake = sup.gate.limit(q0, dq_last, np.zeros(m.nq), None)
    assert np.all(np.isfinite(out.q_setpoint)) and np.allclose(out.q_setpoint, q0 + brake, rtol=0, atol=1e-15)


def test_a_new_supervisor_is_at_rest(robot):
    m, _, cfg = _start(robot)
    sup = Supervisor(m, cfg, DT)
    assert np.array_equal(sup.dq_last, np.zeros(m.nq)) and np.array_equal(sup.track, np.zeros(2))
    assert sup.q is None and sup.rejected_inputs == 0


def test_after_a_link_loss_disarm_is_requested_only_once_the_arm_is_at_rest(robot):
    loop = _armed(robot)
    for _ in range(30):                                  # the arm moving, the tracks at rest
        out = loop.step(loop.inp(x=1.0))
    assert np.any(loop.sup.dq_last != 0.0) and not np.any(out.track_velocity_rad_s)
    outs = [loop.step(loop.inp(x=1.0), heartbeat_age_s=4.0) for _ in range(60)]
    moving = [bool(np.any(loop_dq)) for loop_dq in
              (o.q_setpoint - p.q_setpoint for p, o in zip([out, *outs[:-1]], outs, strict=True))]
    assert "LINK_LOST" in [str(c) for c in outs[0].status.codes]
    assert moving[0], "still braking on the first tick of the loss"
    for o, mv in zip(outs, moving, strict=True):
        assert o.status.request_disarm == (not mv), (mv, o.status.request_disarm)
    assert outs[-1].status.request_disarm
