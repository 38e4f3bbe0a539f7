"""supervisor.py alone (docs/notes/mutation.md): the final exact check's rule (every walled frame within its box +
wall_tolerance_m or no worse than the current setpoint + 1e-9, and every watched pair safe), the path of the
collision measure, and the tick's bookkeeping that the stage tests do not look at. Fast, seeded."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from onboard.safety.config import SafetyConfig
from onboard.safety.motion_request import MotionRequest
from onboard.safety.supervisor import Supervisor
from tests._loop_helpers import model_and_presets

DT = 0.005


def _folded():
    m, p = model_and_presets()
    return m, p.configuration("folded", "folded")


def _short_tool_at_folded():
    """(model, folded q, the short tool's walled-frame row, its x in the short arm base, the default upper wall)."""
    m, q = _folded()
    sup = Supervisor(m, SafetyConfig(), DT)
    sup.seed(q)
    i = [f for _, f in sup.walls.frames].index("short_arm_tool")
    return m, q, i, float(sup.walls.positions()[i][0]), SafetyConfig().wall_box("short_arm")[1]


def _tool_out_of_box(excess_m: float):
    """A configuration whose short-arm box ends ``excess_m`` inside the folded tool (x+ face): the tool is that
    far outside its wall at the folded preset."""
    m, q, i, x, hi = _short_tool_at_folded()
    return m, q, dataclasses.replace(SafetyConfig(), short_arm_wall_upper_m=(x - excess_m, hi[1], hi[2])), i


def _moved(m, q, joint: str, dv: float) -> np.ndarray:
    q2 = q.copy()
    q2[m.q_index(joint)] += dv
    return q2


def test_the_final_check_accepts_a_frame_within_tolerance_or_no_worse_than_now():
    m, q, cfg, i = _tool_out_of_box(0.004)
    sup = Supervisor(m, cfg, DT)
    sup.seed(q)
    e0 = float(sup._excess[i])
    assert e0 == pytest.approx(0.004, abs=1e-9)
    assert sup._check(q)[0] is True                    # no worse than now: fine although outside
    # a candidate that makes it worse, by more than 1e-9 (not by a metre): refused
    for dv in (0.01, -0.01):
        q2 = _moved(m, q, "short_arm_shoulder", dv)
        e2 = float(sup._check(q2)[2][i])
        assert (sup._check(q2)[0] is True) == (e2 <= e0 + 1e-9 or e2 <= cfg.wall_tolerance_m), (dv, e2)
    worse = [dv for dv in (0.01, -0.01) if float(sup._check(_moved(m, q, "short_arm_shoulder", dv))[2][i]) > e0]
    assert worse, "one direction goes further out"
    assert sup._check(_moved(m, q, "short_arm_shoulder", worse[0]))[0] is False
    # inside, moving toward a wall but staying within the tolerance: fine
    sup2 = Supervisor(m, SafetyConfig(), DT)
    sup2.seed(q)
    q3 = next(q3 for j in ("short_arm_shoulder", "short_arm_elbow", "short_arm_yaw") for dv in (0.01, -0.01)
              if float(sup2._check(q3 := _moved(m, q, j, dv))[2][i]) > float(sup2._excess[i]))
    assert float(sup2._check(q3)[2][i]) < 0.0 and sup2._check(q3)[0] is True


def test_the_final_check_tolerance_and_the_no_worse_margin_are_inclusive():
    m, q, cfg0, i = _tool_out_of_box(0.004)
    sup0 = Supervisor(m, cfg0, DT)
    sup0.seed(q)
    worse = next(dv for dv in (0.01, -0.01)
                 if float(sup0._check(_moved(m, q, "short_arm_shoulder", dv))[2][i]) > sup0._excess[i])
    q2 = _moved(m, q, "short_arm_shoulder", worse)
    e2 = sup0._check(q2)[2]
    # the tolerance exactly at the candidate's excess: accepted
    cfg = dataclasses.replace(cfg0, wall_tolerance_m=float(e2[i]))
    sup = Supervisor(m, cfg, DT)
    sup.seed(q)
    assert float(sup._excess[i]) < float(e2[i]) and sup._check(q2)[0] is True
    # the current excess exactly 1e-9 below the candidate's: accepted (within the margin)
    sup0._excess = e2.copy()
    for j in range(len(e2)):
        x = e2[j] - 1e-9
        for _ in range(100):
            if x + 1e-9 == e2[j]:
                break
            x = np.nextafter(x, np.inf if x + 1e-9 < e2[j] else -np.inf)
        assert x + 1e-9 == e2[j]
        sup0._excess[j] = x
    assert sup0._check(q2)[0] is True
    sup0._excess = e2 - 2e-9
    assert sup0._check(q2)[0] is False


def test_the_final_check_needs_the_walls_and_the_pairs_both():
    m, p = model_and_presets()
    q = p.configuration("folded", "folded")
    q[m.q_index("short_arm_shoulder")], q[m.q_index("short_arm_elbow")] = 0.3, 2.2
    sup = Supervisor(m, SafetyConfig(), DT)
    sup.seed(q)
    d = m.min_distance(q, "short_arm").distance_m
    assert d > SafetyConfig().d0_m
    # a candidate much closer to the chassis (below d0): walls fine, pairs not
    q_in = q.copy()
    q_in[m.q_index("short_arm_elbow")] = 2.6
    ok, meas, excess = sup._check(q_in)
    assert bool(np.all(excess <= SafetyConfig().wall_tolerance_m)) and ok is False
    # a candidate outside a wall with the pairs fine: refused too
    m2, q2, cfg, i = _tool_out_of_box(0.004)
    sup3 = Supervisor(m2, cfg, DT)
    sup3.seed(q2)
    q_out = _moved(m2, q2, "short_arm_shoulder", next(dv for dv in (0.01, -0.01) if float(
        sup3._check(_moved(m2, q2, "short_arm_shoulder", dv))[2][i]) > sup3._excess[i]))
    ok, meas, excess = sup3._check(q_out)
    assert sup3.collision.is_safe(meas, sup3._meas) and ok is False


@pytest.mark.parametrize("compiled", [None, False])
def test_the_supervisor_passes_its_collision_path_to_the_stage(compiled):
    """compiled=False: the Python path; None: the kernel where it is available (None without it, e.g. with
    DUALARM_PURE_PYTHON=1), also after a reconfiguration."""
    from onboard.safety.self_collision import compiled_measure

    m, q = _folded()
    want = None if compiled is False else compiled_measure(m)
    sup = Supervisor(m, SafetyConfig(), DT, compiled=compiled)
    assert sup.collision._compiled is want
    sup.reconfigure(dataclasses.replace(SafetyConfig(), d0_m=0.03))
    assert sup.collision._compiled is want


def _armed(q):
    from tests._loop_helpers import Loop

    return Loop(q, dt_s=DT)


def test_the_tracks_follow_the_request_within_the_limits_and_stop_on_a_hold():
    m, q = _folded()
    loop = _armed(q)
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


def test_the_tracks_quick_stop_on_an_estop():
    m, q = _folded()
    loop = _armed(q)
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


def test_a_non_finite_operator_input_is_a_fault_that_holds():
    m, q = _folded()
    loop = _armed(q)
    for bad in ("x", "y", "z", "r", "stamp_s"):
        n0 = loop.sup.rejected_inputs
        inp = loop.inp()
        inp = dataclasses.replace(inp, **{bad: float("nan")})
        loop.t += DT
        out = loop.sup.tick(MotionRequest("joint", loop.sup.q_setpoint), inp, loop.t, 0.1)
        assert "FAULT" in [str(c) for c in out.status.codes] and out.status.detail == "non-finite operator input"
        assert loop.sup.rejected_inputs == n0 + 1 and out.status.rejected_inputs == n0 + 1


def _near_wall_loop(gap_m: float, **over):
    """The folded pose with the short arm's x+ wall ``gap_m`` ahead of its tool; armed."""
    from tests._loop_helpers import Loop

    m, q, i, x, hi = _short_tool_at_folded()
    cfg = dataclasses.replace(SafetyConfig(), short_arm_wall_upper_m=(x + gap_m, hi[1], hi[2]), **over)
    return Loop(q, dt_s=DT, safety=cfg), m, q, i


def test_a_step_against_a_wall_is_the_projection_onto_the_walls_and_the_gates_box():
    """Stages 4-6 together: the request projected onto the wall rows and the joint gate's box at once (the box
    joins the projection where the first result leaves it), so that a joint at its bound does not turn the step
    off the wall. Reference: the same projection with every box row from the start."""
    import pinocchio as pin

    from onboard.safety.projection import project_onto_halfspaces
    from onboard.safety.status import SupervisorStatus

    loop, m, q, i = _near_wall_loop(0.003)
    sup = loop.sup
    arm = m.arm_q_indices["short_arm"]
    group = np.zeros(m.nq, dtype=bool)
    group[arm] = True
    rng = np.random.default_rng(4)
    checked = 0
    for k in range(6):
        q0 = sup.q_setpoint
        dq_last = sup.dq_last.copy()
        # toward the wall, fast: the projection onto the wall alone leaves the gate's box
        m.forward(q0)
        pin.computeJointJacobians(m.model, m.data)
        J = pin.getFrameJacobian(m.model, m.data, m.frame_ids["short_arm_tool"], pin.LOCAL_WORLD_ALIGNED)[:3]
        Rb = m.data.oMf[m.frame_ids["short_arm_base"]].rotation
        Jx = (Rb.T @ J)[0]
        dq_req = np.where(group, 0.02 * np.sign(Jx) + rng.normal(0.0, 0.004, m.nq), 0.0)
        rows_w, b_w = sup.walls.constraints(sup.walls.positions(), dq_req, group, SupervisorStatus(), restore=True)
        rows_c, b_c, _ = sup.collision.constraints(sup._meas, dq_req, group, SupervisorStatus(), restore=True)
        assert rows_w, "the wall is near"
        lo, hi = sup.gate.box(q0, dq_last)
        box_rows = [e for j in arm for e in (np.eye(m.nq)[j], -np.eye(m.nq)[j])]
        box_b = [x for j in arm for x in (hi[j], -lo[j])]
        A = np.array(rows_w + rows_c + box_rows)
        b = np.array(b_w + b_c + box_b)
        want = np.where(group, project_onto_halfspaces(dq_req, A, b, max_iter=400), 0.0)
        loop.t += DT
        out = sup.tick(MotionRequest("joint", q0 + dq_req, group=tuple(arm.tolist())), loop.inp(), loop.t, 0.1)
        codes = [str(c) for c in out.status.codes]
        assert "FINAL_CHECK_HOLD" not in codes, codes
        assert np.allclose(out.q_setpoint - q0, want, rtol=0, atol=1e-9), (k, out.q_setpoint - q0 - want)
        assert np.any(np.abs(want[arm]) > 1e-7)                       # it does move
        checked += 1
    assert checked == 6


def test_non_numeric_requests_are_faults_not_exceptions():
    """A request whose arrays are not numbers is refused with FAULT and a reason, like any malformed request
    (hold is a valid output, an exception out of tick is not)."""
    m, q = _folded()
    loop = _armed(q)
    cases = [
        (MotionRequest("base", q, track_velocity_rad_s=["a", "b"]), "request arrays are not numeric"),
        (MotionRequest("cartesian", q, group=(1,), tool_twist=["a"] * 6, dq_per_twist=np.zeros((m.nq, 6))),
         "tool_twist / dq_per_twist malformed or non-finite"),
        (MotionRequest("cartesian", q, group=(1,), tool_twist=np.zeros(6), dq_per_twist=[["x"] * 6] * m.nq),
         "tool_twist / dq_per_twist malformed or non-finite"),
    ]
    for req, why in cases:
        loop.t += DT
        out = loop.sup.tick(req, loop.inp(), loop.t, 0.1)
        assert "FAULT" in [str(c) for c in out.status.codes] and out.status.detail == why
        assert np.array_equal(out.q_setpoint, q)


def test_a_measured_frame_outside_its_wall_is_named_and_stops_whichever_frame_it_is():
    """The short arm's tool (the second walled frame) measured 8 mm outside its x+ wall, the setpoint 2 mm inside:
    a protective stop naming it (the worst frame counts, not the first)."""
    from tests._loop_helpers import Loop

    m, q, cfg0, i = _tool_out_of_box(-0.002)
    assert i == 1
    sup = Supervisor(m, cfg0, DT)
    sup.seed(q)
    x0 = sup.walls.positions()[i][0]
    q_meas = None
    for j in ("short_arm_shoulder", "short_arm_elbow", "short_arm_wrist1"):
        for dv in (0.05, -0.05):
            sup.seed(_moved(m, q, j, dv))
            if sup.walls.positions()[i][0] > x0 + 0.01:
                q_meas = _moved(m, q, j, dv)
                break
        if q_meas is not None:
            break
    assert q_meas is not None
    loop = Loop(q, dt_s=DT, safety=cfg0)
    out = loop.step(loop.inp(), q_measured=q_meas)
    assert loop.sup.operator.fault == "PROTECTIVE_STOP"
    assert "measured short_arm_tool " in out.status.detail and "outside its wall" in out.status.detail


@pytest.mark.parametrize("fails", [0, 1, 2, 3])
def test_a_failed_final_check_brakes_then_quick_stops_then_holds(fails):
    """The fall-backs in order (module docstring): the gate-feasible braking step, the quick-stop brake, a plain
    hold; each candidate is checked at q + dq. The check is scripted to fail ``fails`` times."""
    m, q = _folded()
    loop = _armed(q)
    sup = loop.sup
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


def test_a_passing_final_check_commits_the_candidate_without_quick_stop():
    m, q = _folded()
    loop = _armed(q)
    for _ in range(5):
        prev = loop.sup.q_setpoint
        out = loop.step(loop.inp(x=1.0))
        assert out.status.quick_stop is False and "FINAL_CHECK_HOLD" not in [str(c) for c in out.status.codes]
        assert np.allclose(loop.sup.dq_last, out.q_setpoint - prev, rtol=0, atol=1e-15)
    assert np.any(np.abs(loop.sup.dq_last) > 1e-6)


def test_only_the_requested_group_moves_bit_for_bit():
    """Joints outside the request's group keep their setpoint exactly (module docstring), whether the group is
    one joint, an arm, or empty (a base request)."""
    m, q = _folded()
    loop = _armed(q)
    j = m.q_index("long_arm_elbow")
    for req_group, moved in (((j,), {j}), ((), set()), (tuple(m.arm_q_indices["short_arm"].tolist()),
                                                        set(m.arm_q_indices["short_arm"].tolist()))):
        for _ in range(5):
            q0 = loop.sup.q_setpoint
            qd = q0 + 0.01                               # every joint asked to move
            loop.t += DT
            out = loop.sup.tick(MotionRequest("joint" if req_group else "base", qd, group=req_group), loop.inp(),
                                loop.t, 0.1)
            others = [k for k in range(m.nq) if k not in moved]
            assert np.array_equal(out.q_setpoint[others], q0[others]), req_group
            assert out.status.group == tuple(sorted(moved))
        if moved:
            assert np.all(out.q_setpoint[sorted(moved)] > q0[sorted(moved)])
        for _ in range(30):                              # come to rest before the next group
            loop.t += DT
            loop.sup.tick(MotionRequest("hold", loop.sup.q_setpoint), loop.inp(), loop.t, 0.1)


def test_tracks_within_their_limit_are_not_reported_and_the_sources_numbers_are_passed_on():
    m, q = _folded()
    loop = _armed(q)
    loop.t += DT
    req = MotionRequest("base", loop.sup.q_setpoint, track_velocity_rad_s=np.array([1.0, -1.0]), condition_number=12.5,
                        codes=("DECELERATE_FOR_SINGULARITY",))
    out = loop.sup.tick(req, loop.inp(), loop.t, 0.1)
    codes = [str(c) for c in out.status.codes]
    assert "VELOCITY_LIMITED" not in codes and "DECELERATE_FOR_SINGULARITY" in codes
    assert out.status.condition_number == 12.5


def _twist_request(sup, m, arm, tw):
    """A Cartesian request: q_desired = q + M tw with M the damped pseudo-inverse of the tool's linear Jacobian
    (arm base frame) times dt, on the arm's joints."""
    import pinocchio as pin

    q0 = sup.q_setpoint
    m.forward(q0)
    pin.computeJointJacobians(m.model, m.data)
    J = pin.getFrameJacobian(m.model, m.data, m.frame_ids[f"{arm}_tool"], pin.LOCAL_WORLD_ALIGNED)
    Rb = m.data.oMf[m.frame_ids[f"{arm}_base"]].rotation
    idx = m.arm_q_indices[arm]
    Jb = np.vstack([Rb.T @ J[:3], Rb.T @ J[3:]])[:, idx]
    M = np.zeros((m.nq, 6))
    M[idx] = Jb.T @ np.linalg.inv(Jb @ Jb.T + 1e-4 * np.eye(6)) * DT
    return MotionRequest("cartesian", q0 + M @ tw, group=tuple(idx.tolist()), arm=arm, tool_twist=tw, dq_per_twist=M)


def test_a_twist_clipped_at_a_wall_changes_only_the_arms_joints():
    # 6 cm from the x+ wall (no wall row yet), no pair watched, 1 m/s outward: the Cartesian clip removes most of
    # it and no constraint row zeroes what the re-map might add outside the arm
    loop, m, q, i = _near_wall_loop(0.06, collision_watch_m=0.05)
    assert loop.sup._meas.near == {}
    sup = loop.sup
    q0 = sup.q_setpoint
    req = _twist_request(sup, m, "short_arm", np.array([1.0, 0.0, 0.0, 0.0, 0.0, 0.0]))
    loop.t += DT
    out = sup.tick(req, loop.inp(), loop.t, 0.1)
    assert "DECELERATE_FOR_WALL" in [str(c) for c in out.status.codes]
    others = [k for k in range(m.nq) if k not in req.group]
    assert np.array_equal(out.q_setpoint[others], q0[others])


def test_inside_the_wall_buffer_a_requested_motion_gives_the_margin_back():
    from onboard.safety.walls import WALL_BUFFER_M

    loop, m, q, i = _near_wall_loop(0.5 * WALL_BUFFER_M)   # the tool 0.1 mm from its wall: inside the buffer
    sup = loop.sup
    x0 = sup.walls.positions()[i][0]
    for _ in range(3):                                   # a motion along the wall (y), requested
        req = _twist_request(sup, m, "short_arm", np.array([0.0, 0.05, 0.0, 0.0, 0.0, 0.0]))
        loop.t += DT
        sup.tick(req, loop.inp(), loop.t, 0.1)
    m.forward(sup.q_setpoint)
    import pinocchio as pin

    pin.updateFramePlacements(m.model, m.data)
    x1 = sup.walls.positions()[i][0]
    assert x1 < x0 - 0.3 * WALL_BUFFER_M, (x0, x1)      # moved back inward, not only along


def test_inside_the_collision_buffer_a_requested_motion_gives_the_margin_back():
    """A pair 0.5 mm above d0 (inside BUFFER_M): with a motion requested, the step separates it (the bound is
    negative); the request itself hardly changes the pair (the last wrist only)."""
    from onboard.safety.self_collision import BUFFER_M, SelfCollision
    from tests._loop_helpers import Loop

    m, p = model_and_presets()
    q = p.configuration("folded", "folded")
    q[m.q_index("short_arm_shoulder")], q[m.q_index("short_arm_elbow")] = 0.3, 2.2
    meas = SelfCollision(m, SafetyConfig(), DT, compiled=False).measure(q)
    k, r = min(((k, r) for k, r in meas.near.items() if not m.is_ground_pair(k)
                and "short_arm_wrist" not in r.body_other and "short_arm_wrist" not in r.body_arm
                and "finger" not in r.body_other), key=lambda kr: kr[1].distance_m)
    d0 = r.distance_m - 0.5 * BUFFER_M
    cfg = dataclasses.replace(SafetyConfig(), d0_m=d0, threshold_m=d0 + 0.01, collision_watch_m=0.1)
    loop = Loop(q, dt_s=DT, safety=cfg)
    idx = m.arm_q_indices["short_arm"]
    for _ in range(15):
        qd = loop.sup.q_setpoint
        qd[m.q_index("short_arm_wrist3")] += 0.002
        loop.t += DT
        loop.sup.tick(MotionRequest("joint", qd, group=tuple(idx.tolist())), loop.inp(), loop.t, 0.1)
    d1 = loop.sup._meas.near[k].distance_m
    assert d1 > r.distance_m + 0.2 * BUFFER_M, (r.pair, r.distance_m, d1)


def test_the_gate_reports_what_it_clipped():
    """Far from every wall and pair (nothing watched within 0.05 m) the joint gate alone limits the step and says
    what it clipped."""
    from tests._loop_helpers import Loop

    m, q = _folded()
    cfg = dataclasses.replace(SafetyConfig(), collision_watch_m=0.05)
    loop = Loop(q, dt_s=DT, safety=cfg)
    assert loop.sup._meas.near == {}
    j = m.q_index("long_arm_elbow")
    qd = loop.sup.q_setpoint
    qd[j] += 0.5                                         # far beyond one tick's velocity and acceleration
    loop.t += DT
    out = loop.sup.tick(MotionRequest("joint", qd, group=(j,)), loop.inp(), loop.t, 0.1)
    codes = [str(c) for c in out.status.codes]
    assert "ACCELERATION_LIMITED" in codes and "VELOCITY_LIMITED" in codes
    # toward a joint limit from just inside it
    m2, q2 = _folded()
    g = loop.sup.gate
    q2[j] = g.hi[j] - 1e-5
    loop2 = Loop(q2, dt_s=DT, safety=cfg)
    qd2 = loop2.sup.q_setpoint
    qd2[j] += 1e-4
    loop2.t += DT
    out2 = loop2.sup.tick(MotionRequest("joint", qd2, group=(j,)), loop2.inp(), loop2.t, 0.1)
    assert "JOINT_BOUND" in [str(c) for c in out2.status.codes]


def test_a_non_finite_step_from_the_stages_is_a_fault_and_brakes():
    """Defence in depth: if the projection ever returned a non-finite step, the tick reports FAULT and commits the
    gate's braking step instead (finite, within the limits)."""
    from unittest import mock

    m, q = _folded()
    loop = _armed(q)
    for _ in range(20):
        loop.step(loop.inp(x=1.0))
    sup = loop.sup
    q0, dq_last = sup.q_setpoint, sup.dq_last.copy()
    assert sup._meas.near, "watched pairs: the projection runs"
    with mock.patch("onboard.safety.supervisor.project_onto_halfspaces", lambda dq, A, b, **kw: dq * np.nan):
        out = loop.step(loop.inp(x=1.0))
    assert "FAULT" in [str(c) for c in out.status.codes]
    brake = sup.gate.limit(q0, dq_last, np.zeros(m.nq), None)
    assert np.all(np.isfinite(out.q_setpoint)) and np.allclose(out.q_setpoint, q0 + brake, rtol=0, atol=1e-15)


def test_a_new_supervisor_is_at_rest():
    m, _ = _folded()
    sup = Supervisor(m, SafetyConfig(), DT)
    assert np.array_equal(sup.dq_last, np.zeros(m.nq)) and np.array_equal(sup.track, np.zeros(2))
    assert sup.q is None and sup.rejected_inputs == 0


def test_after_a_link_loss_disarm_is_requested_only_once_the_arm_is_at_rest():
    m, q = _folded()
    loop = _armed(q)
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
