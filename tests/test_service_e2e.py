"""The service end to end: UDP MAVLink in, supervisor, CAN out to emulated drives on pybullet, MCAP log out.

Each test runs the real service (in-process, ``--sim`` wiring) with a pymavlink operator on loopback and ends
with ``onboard log check`` on the run's MCAP file."""

from __future__ import annotations

import time

import numpy as np
import pytest

from onboard.record.reader import read_log
from onboard.record.tools import main as log_main
from tests.service_harness import Operator, ServiceRun, geometry_model

pytestmark = [pytest.mark.timeout(120), pytest.mark.serial]   # real time: run alone (./run test)


@pytest.fixture
def run(tmp_path):
    r = ServiceRun(tmp_path)
    op = Operator(r.port).connect()
    r.op = op
    yield r
    op.close()
    code = r.stop()
    assert code == 0
    assert log_main(["check", str(r.log_path)]) == 0, "onboard log check found violations"
    log = read_log(r.log_path)
    for topic in ("/mavlink/in", "/mavlink/out", "/operator/input", "/supervisor/status", "/setpoints",
                  "/joint_states", "/tf", "/robot_description", "/can/arm_long/rx", "/can/arm_long/tx",
                  "/events", "/params", "/config"):
        assert log.topic(topic), f"{topic} missing from the run's log"
    names = {m["msg_name"] for _, m in log.topic("/mavlink/in")}
    assert {"HEARTBEAT", "MANUAL_CONTROL"} <= names
    assert r.svc.link.counters_dict().get("hook_errors", 0) == 0, "the MAVLink recorder hook failed"
    assert r.svc.master.hook_errors == 0, "the CAN recorder hook failed"


def _tool_in_base(r: ServiceRun, arm: str = "long_arm") -> np.ndarray:
    q = r.svc.q_setpoint.copy()
    return geometry_model().tool_position_in_arm_base(arm, q)   # not the loop's model (its FK data is in use)


def test_start_up_reports_ready_and_holds_disarmed(run):
    assert run.startup_s > 0.0  # how fast is a figure (./run bench service), not asserted: the suite shares 2 cores
    run.wait_for(lambda: "DISARMED" in run.codes(), 3.0, "DISARMED")
    q0 = run.svc.q_setpoint.copy()
    run.op.hold("LB")
    run.op.stick(z=1.0)
    time.sleep(0.5)
    assert np.allclose(run.svc.q_setpoint, q0), "a disarmed robot moved"
    run.wait_for(lambda: run.op.messages("HEARTBEAT"), 3.0, "a HEARTBEAT from the robot")
    hb = run.op.messages("HEARTBEAT")
    assert hb[-1].type == 10 and hb[-1].autopilot == 0  # MAV_TYPE_GROUND_ROVER, MAV_AUTOPILOT_GENERIC
    assert not hb[-1].base_mode & 128  # not armed


def test_armed_cartesian_push_up_stops_at_the_wall_and_backs_off(tmp_path):
    # paper 5.1: the tool frame against its wall (the wrist's own wall frame off, so the tool is what stops)
    run = ServiceRun(tmp_path, overrides={"safety": {"wall_extra_frames": []}})
    run.op = Operator(run.port).connect()
    try:
        _push_up_into_the_wall(run)
    finally:
        run.op.close()
        assert run.stop() == 0
    assert log_main(["check", str(run.log_path)]) == 0


def _push_up_into_the_wall(run: ServiceRun) -> None:
    op = run.op
    assert op.arm() == 0
    run.wait_for(lambda: run.svc.armed, 2.0, "armed")
    op.hold("LB")
    op.stick(z=1.0)
    upper = run.cfg.safety.long_arm_wall_upper_m[2]
    run.wait_for(lambda: "WALL_CONTACT" in run.codes(), 15.0, "WALL_CONTACT")
    z_at_wall = _tool_in_base(run)[2]
    time.sleep(0.5)  # stick still pushed
    z_later = _tool_in_base(run)[2]
    assert z_at_wall <= upper + 1e-3 and z_later <= upper + 1e-3
    assert abs(z_later - z_at_wall) < 1e-3, "tool not steady at the wall"
    op.stick(z=-1.0)
    run.wait_for(lambda: _tool_in_base(run)[2] < upper - 0.05, 5.0, "moving away from the wall")
    op.neutral()
    assert any("WALL_CONTACT" in t for t in op.statustexts())


def test_deadman_release_holds_and_e_stop_latches_until_reset_with_neutral_sticks(run):
    op = run.op
    assert op.arm() == 0
    op.hold("LB")
    op.stick(z=1.0)
    time.sleep(0.5)
    op.release("LB")
    run.wait_for(lambda: "DEADMAN_RELEASED" in run.codes(), 2.0, "DEADMAN_RELEASED")
    time.sleep(0.2)
    q_hold = run.svc.q_setpoint.copy()
    time.sleep(0.3)
    assert np.allclose(run.svc.q_setpoint, q_hold)
    op.hold("LB")
    op.press("GUIDE")  # e-stop
    run.wait_for(lambda: "ESTOP_LATCHED" in run.codes(), 2.0, "ESTOP_LATCHED")
    time.sleep(0.2)
    q_stop = run.svc.q_setpoint.copy()
    op.press("BACK")  # reset refused: stick still pushed
    time.sleep(0.3)
    assert "ESTOP_LATCHED" in run.codes()
    assert np.allclose(run.svc.q_setpoint, q_stop)
    op.neutral()
    time.sleep(0.1)
    op.press("BACK")
    run.wait_for(lambda: "ESTOP_LATCHED" not in run.codes(), 2.0, "e-stop reset")


def test_preset_switch_plans_and_moves_both_arms_with_progress_acks_and_pauses_on_deadman_release(run):
    op = run.op
    assert op.arm() == 0
    op.hold("LB")
    m, presets = run.svc.model, run.svc.presets
    idx = m.planning_q_indices
    start = len(op.received)
    # MAV_CMD_USER_1 = DUALARM_CMD_PRESET_SWITCH: param1 arm (2 both), param2 preset (1 extended)
    op.conn.mav.command_long_send(1, 1, 31010, 0, 2, 1, 0, 0, 0, 0, 0)
    run.wait_for(lambda: "PLANNED_MOTION" in run.codes(), 10.0, "the planned motion to start")
    time.sleep(0.5)
    op.release("LB")
    run.wait_for(lambda: run.svc.switch.status().state == "paused", 2.0, "the switch to pause")
    time.sleep(0.2)
    q_paused = run.svc.q_setpoint.copy()
    time.sleep(0.4)
    assert np.allclose(run.svc.q_setpoint, q_paused), "arms moved with the deadman released"
    op.hold("LB")
    run.wait_for(lambda: run.svc.switch.status().state == "done", 30.0, "the switch to finish")
    goal = presets.configuration("extended", "extended")
    assert np.max(np.abs(run.svc.q_setpoint[idx] - goal[idx])) < 2e-3

    def acks():
        return [mm for _, mm in op.received[start:] if mm.get_type() == "COMMAND_ACK" and mm.command == 31010]

    run.wait_for(lambda: acks() and acks()[-1].result == 0, 2.0, "COMMAND_ACK ACCEPTED")
    acks = acks()
    assert acks[0].result == 5  # IN_PROGRESS first
    assert any(0 < a.progress < 100 for a in acks if a.result == 5)


def test_a_preset_switch_request_with_an_unknown_preset_is_denied_without_motion(run):
    op = run.op
    assert op.arm() == 0
    op.hold("LB")
    q0 = run.svc.q_setpoint.copy()
    acks = op.command(31010, 0, 7)
    assert acks[-1].result in (2, 4)  # DENIED / FAILED
    time.sleep(0.3)
    assert np.allclose(run.svc.q_setpoint, q0)
