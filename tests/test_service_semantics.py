"""Safety semantics end to end (issue 11), over UDP MAVLink + CAN + MCAP, judged on what the *twin* did (its
measured joints and drive states), not on the service's own setpoints or status codes:

- only what is commanded moves: the long arm pushed into the short arm, the short arm pushed down toward the
  front flipper, leave every other joint where it was;
- a reset never restarts: re-arming with a stick pushed, or with the deadman held through it, moves nothing;
- the e-stop is a quick stop at the drives (stop category 1), seen on the bus;
- every parameter set over MAVLink is applied or refused with a reason, and the service keeps running; a new
  threshold moves the stop distance.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
from pymavlink import mavutil

from onboard.record.reader import read_log
from onboard.record.tools import main as log_main
from onboard.service.service_params import PARAMS
from tests.service_harness import Operator, ServiceRun, first_word, geometry_model, param_set

pytestmark = [pytest.mark.timeout(180), pytest.mark.serial]


@pytest.fixture
def run(tmp_path):
    r = ServiceRun(tmp_path)
    r.op = Operator(r.port).connect()
    yield r
    r.op.close()
    assert r.stop() == 0
    assert log_main(["check", str(r.log_path)]) == 0, "onboard log check found violations"


def twin(r: ServiceRun) -> dict[str, float]:
    return dict(r.svc.sim_robot.joint_positions())


def fresh_deadman(op: Operator) -> None:
    op.release("LB")
    time.sleep(0.15)
    op.hold("LB")
    time.sleep(0.1)


def moved(before: dict[str, float], after: dict[str, float], tol: float) -> dict[str, float]:
    return {j: after[j] - before[j] for j in before if abs(after[j] - before[j]) > tol}


def push_until(r: ServiceRun, stop: callable, timeout_s: float) -> None:
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end and not stop():
        time.sleep(0.02)


def test_long_arm_pushed_into_the_short_arm_moves_nothing_else(run):
    op = run.op
    assert op.arm() == 0
    fresh_deadman(op)
    before = twin(run)
    sp_before = run.svc.q_setpoint.copy()
    op.stick(x=1.0)                      # forward: the long arm sweeps toward the short arm (paper 5.2)
    push_until(run, lambda: "HALT_FOR_COLLISION" in run.codes(), 12.0)
    time.sleep(1.0)                      # keep pushing at the contact
    op.neutral()
    time.sleep(0.5)
    after = twin(run)
    m = run.svc.model
    long_joints = {m.joint_names[i] for i in m.arm_q_indices["long_arm"]}
    assert moved({j: v for j, v in before.items() if j in long_joints}, after, 0.05), "the long arm moved"
    others = {j: v for j, v in before.items() if j not in long_joints and "track" not in j}
    assert not moved(others, after, 2e-4), f"joints outside the long arm moved: {moved(others, after, 2e-4)}"
    idx = [i for i, j in enumerate(m.joint_names) if j not in long_joints]
    assert np.array_equal(run.svc.q_setpoint[idx], sp_before[idx]), "setpoints outside the group changed"


def test_short_arm_pushed_down_toward_the_front_flipper_leaves_the_flipper(run):
    op = run.op
    assert op.arm() == 0
    op.press("RB")                       # select the short arm
    fresh_deadman(op)
    run.wait_for(lambda: run.svc.teleop.arm == "short_arm", 3.0, "short arm selected")
    before = twin(run)
    op.stick(z=-1.0, x=0.5)
    push_until(run, lambda: "HALT_FOR_COLLISION" in run.codes(), 12.0)
    time.sleep(1.0)
    op.neutral()
    time.sleep(0.5)
    after = twin(run)
    m = run.svc.model
    short_joints = {m.joint_names[i] for i in m.arm_q_indices["short_arm"]}
    others = {j: v for j, v in before.items() if j not in short_joints and "track" not in j}
    assert moved({j: v for j, v in before.items() if j in short_joints}, after, 0.02), "the short arm moved"
    assert not moved(others, after, 2e-4), f"joints outside the short arm moved: {moved(others, after, 2e-4)}"


def test_rearm_with_a_stick_pushed_is_refused_and_a_held_deadman_does_not_restart(run):
    op = run.op
    op.hold("LB")
    op.stick(x=1.0)
    time.sleep(0.2)
    assert op.arm() != 0, "arming with a stick pushed was accepted"
    time.sleep(0.3)
    assert any("neutral" in t for t in op.statustexts()[-5:]), op.statustexts()[-5:]
    op.neutral()
    time.sleep(0.2)
    assert op.arm() == 0                 # neutral, deadman still held
    before = twin(run)
    op.stick(x=1.0)
    time.sleep(1.5)
    assert not moved(before, twin(run), 2e-4), "the arm moved after arming with the deadman held through it"
    assert "WAIT_FOR_DEADMAN" in run.codes() or "WAIT_FOR_NEUTRAL" in run.codes()
    op.neutral()
    fresh_deadman(op)
    op.stick(x=1.0)
    time.sleep(1.0)
    assert moved(before, twin(run), 0.01), (f"a fresh deadman press did not move the arm: {run.codes()} "
                                            f"{run.svc.master.faults}")


def test_estop_reset_with_the_dpad_held_does_not_drive_the_tracks(run):
    op = run.op
    assert op.arm() == 0
    fresh_deadman(op)
    op.press("GUIDE")                    # e-stop
    run.wait_for(lambda: "ESTOP_LATCHED" in run.codes(), 3.0, "e-stop latched")
    op.hold("DPAD_UP")
    op.press("BACK")                     # reset refused: a motion button is held
    time.sleep(0.5)
    assert run.svc.supervisor.operator.estop_latched
    op.release("DPAD_UP")
    time.sleep(0.1)
    op.press("BACK")                     # accepted: sticks neutral, nothing held but the deadman
    run.wait_for(lambda: not run.svc.supervisor.operator.estop_latched, 3.0, "e-stop reset")
    op.hold("DPAD_UP")                   # the d-pad at once, the deadman held through the reset
    time.sleep(1.5)
    assert np.all(run.svc.track_setpoint == 0.0), "the tracks started after an e-stop reset"


def test_estop_is_a_quick_stop_at_the_drives_seen_on_the_bus(run):
    op = run.op
    assert op.arm() == 0, op.statustexts()
    fresh_deadman(op)
    op.stick(z=1.0)
    time.sleep(0.6)
    op.press("GUIDE")
    run.wait_for(lambda: "ESTOP_LATCHED" in run.codes(), 3.0, "e-stop latched")
    time.sleep(1.0)
    op.neutral()
    m = run.svc.model
    arm_joints = [m.joint_names[i] for a in ("long_arm", "short_arm") for i in m.arm_q_indices[a]]
    states = {j: str(run.svc.sim_robot.drive_state(j)) for j in arm_joints}
    assert all("OPERATION_ENABLED" not in s for s in states.values()), f"drives still enabled: {states}"
    assert all(run.svc.sim_robot.brake_applied(j) for j in arm_joints), "a holding brake is not applied"
    assert "DRIVE_FAULT" not in run.codes(), "the commanded quick stop is reported as a drive fault"
    # the e-stop reset alone brings the robot back (no fault reset), after a fresh deadman press
    op.release("LB")
    time.sleep(0.2)
    op.press("BACK")
    run.wait_for(lambda: run.svc.master.feedback().enabled, 5.0, "drives enabled after the e-stop reset")
    time.sleep(0.3)
    before = twin(run)
    op.hold("LB")
    op.stick(z=-1.0)
    time.sleep(0.8)
    op.neutral()
    assert moved(before, twin(run), 0.01), f"no motion after the e-stop reset: {run.codes()}"
    run.svc.request_stop()
    run.thread.join(timeout=10)
    log = read_log(run.log_path)
    # controlword quick stop (CiA 402: bits 0..3 = x 0 1 x, i.e. bit 2 cleared with bit 1 set) in the RPDOs
    tx = [m for _, m in log.topic("/can/arm_long/tx")]
    qs = [m for m in tx
          if 0x200 <= m["arbitration_id"] < 0x280 and first_word(m) is not None and (first_word(m) & 0x06) == 0x02]
    assert qs, "no quick-stop controlword on the bus"
    # the drives' statuswords (TPDO1): QUICK STOP ACTIVE (xxxx xxxx x00x 0111), then SWITCH ON DISABLED
    # (x1xx 0000) with bit 14, the brake
    sws = [first_word(m) for _, m in log.topic("/can/arm_long/rx")
           if 0x180 < m["arbitration_id"] < 0x200 and first_word(m)]
    assert any(sw & 0x6F == 0x07 for sw in sws), "no drive reported QUICK STOP ACTIVE"
    assert any(sw & 0x4F == 0x40 and sw & (1 << 14) for sw in sws), "no drive reported SWITCH ON DISABLED, braked"



def _refusal_named(op: Operator, name: str, since: int, timeout_s: float = 3.0) -> bool:
    """A PARAM_ERROR for ``name`` or a STATUSTEXT saying why it was refused, received after message ``since``
    (repeated refusals are summarised by the link at its STATUSTEXT rate, so the text may be a summary, and
    late: it was looked for in the last 300 messages for 1.5 s, and missed in a clean-clone run here)."""
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        for _, m in op.received[since:]:
            if m.get_type() == "PARAM_ERROR" and getattr(m, "param_id", "") == name:
                return True
            if m.get_type() == "STATUSTEXT" and (name in m.text or "refused" in m.text):
                return True
        time.sleep(0.05)
    return False




def test_every_parameter_set_over_mavlink_is_applied_or_refused_and_the_service_keeps_running(run):
    op = run.op
    store = run.svc.params
    for name in store.names():
        spec = store.spec(name)
        cur = store.get(name)
        ptype = mavutil.mavlink.MAV_PARAM_TYPE_INT32 if spec.ptype is int else mavutil.mavlink.MAV_PARAM_TYPE_REAL32
        if spec.ptype is int:
            candidates = [cur]
        else:
            lo = spec.minimum if spec.minimum is not None else cur - 1.0
            hi = spec.maximum if spec.maximum is not None else cur + 1.0
            candidates = [cur + 0.25 * (hi - cur), cur - 0.25 * (cur - lo)]
        for v in candidates:
            before = store.get(name)
            since = len(op.received)
            pv = param_set(op, name, v, ptype)
            assert pv is not None, f"no PARAM_VALUE for {name}"
            assert run.thread.is_alive(), f"PARAM_SET {name}={v} stopped the service: {run.svc.exit_code}"
            if store.get(name) == before and abs(v - before) > 1e-9:
                # refused: the reply carries the old value and a STATUSTEXT the reason
                assert abs(pv.param_value - before) < 1e-6
                assert _refusal_named(op, name, since), f"{name}: refused without PARAM_ERROR or STATUSTEXT"
            else:
                assert abs(pv.param_value - v) < 1e-5 * max(1.0, abs(v)), f"{name}: {pv.param_value} != {v}"
                if name in PARAMS:   # applied to the configuration every layer runs on
                    section, key, i = PARAMS[name]

                    def applied(section=section, key=key, i=i, v=v) -> bool:
                        got = getattr(getattr(run.svc.cfg, section), key)
                        return abs((got if i is None else got[i]) - v) < 1e-5 * max(1.0, abs(v))
                    run.wait_for(applied, 2.0, f"{name} = {v} applied")
                    # every layer on it: the planner keeps to the supervisor's walls and clearances (rebuilt
                    # in its own thread after a wall or clearance change, before any later request plans)
                    assert run.svc.supervisor.cfg == run.svc.cfg.safety, name
                    run.wait_for(lambda: run.svc.switch.planner.safety == run.svc.cfg.safety, 5.0,
                                 f"{name} = {v} reached the planner")
            param_set(op, name, cur, ptype)      # back, so the run's log is judged by the walls it had
    time.sleep(0.3)
    assert run.thread.is_alive()
    assert run.svc.stats.ticks > 0 and "INTERNAL_ERROR" not in run.codes()


def test_a_threshold_set_over_mavlink_moves_where_the_arm_stops(tmp_path):
    r = ServiceRun(tmp_path)
    r.op = op = Operator(r.port).connect()
    try:
        real = mavutil.mavlink.MAV_PARAM_TYPE_REAL32
        pv = param_set(op, "SAF_THRESH_M", 0.2, real)      # above collision_watch_m: refused, old value back
        assert pv is not None and abs(pv.param_value - 0.05) < 1e-6
        assert param_set(op, "SAF_THRESH_M", 0.09, real).param_value == pytest.approx(0.09)
        assert param_set(op, "SAF_D0_M", 0.08, real).param_value == pytest.approx(0.08)
        r.wait_for(lambda: r.svc.supervisor.cfg.d0_m == pytest.approx(0.08), 2.0, "new d0 applied")
        assert op.arm() == 0
        fresh_deadman(op)
        # the pair it is pushed into: long arm vs short arm (with the default d0 this push ends ~0.07 m apart;
        # the folded long arm's own forearm-wrist pair starts below the new d0 and may only not get closer)
        def to_short_arm() -> float:
            near = geometry_model().near_pairs(r.svc.q_setpoint.copy(), "long_arm", 0.3)   # not the loop's model
            return min((x.distance_m for x in near if x.body_other.startswith("short_arm")), default=1.0)

        op.stick(x=1.0)
        push_until(r, lambda: to_short_arm() <= 0.09, 15.0)
        # keep pushing: the arm holds at the new d0, then slides along the short arm (away and back, into a
        # wrist singularity), so where it is after a given wall time depends on the loop's pace; what it must
        # do is come into the new threshold's band and never pass the new d0 (the default stops ~0.07 m apart)
        samples = []
        t_end = time.monotonic() + 2.0
        while time.monotonic() < t_end:
            samples.append(to_short_arm())
            time.sleep(0.01)
        op.neutral()
        d = min(samples)
        assert 0.08 - 1e-6 <= d <= 0.09, f"closest {d:.4f} m from the short arm: not held at the new d0 0.08 m"
    finally:
        op.close()
        assert r.stop() == 0


def test_an_exception_inside_a_tick_stops_the_robot_reports_and_the_service_stays_up(run):
    op = run.op
    assert op.arm() == 0
    fresh_deadman(op)
    op.stick(z=1.0)
    time.sleep(0.5)
    real_step = run.svc.teleop.step
    calls = {"n": 0}

    def broken(inp, q):
        calls["n"] += 1
        if calls["n"] == 1:
            raise ZeroDivisionError("injected by the test")
        return real_step(inp, q)

    run.svc.teleop.step = broken
    run.wait_for(lambda: "INTERNAL_ERROR" in run.codes(), 3.0, "INTERNAL_ERROR latched")
    assert run.thread.is_alive(), "an exception in a tick ended the service"
    assert run.svc.master.faults, "the drives were not quick-stopped"
    time.sleep(1.0)
    before = twin(run)
    time.sleep(0.5)
    assert not moved(before, twin(run), 1e-5), "the arm kept moving after the internal error"
    run.wait_for(lambda: any("internal error" in t for t in op.statustexts()), 3.0, "the operator told why")
    op.neutral()
    time.sleep(0.2)                                      # a neutral input has arrived
    assert op.command(31011)[-1].result == 0, op.statustexts()[-3:]   # fault reset
    run.wait_for(lambda: "INTERNAL_ERROR" not in run.codes(), 3.0, "cleared by the fault reset")
    run.wait_for(lambda: run.svc.master.feedback().enabled, 3.0, "drives enabled again")
    time.sleep(0.2)
    fresh_deadman(op)
    op.stick(z=-1.0)
    time.sleep(0.8)
    assert moved(before, twin(run), 0.01), f"no motion after the reset and a fresh deadman press: {run.codes()}"
