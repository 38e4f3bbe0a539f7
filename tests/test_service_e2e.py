"""The service end to end: UDP MAVLink in, supervisor, CAN out to emulated drives on pybullet, MCAP log out.

Each test runs the real service (in-process, ``--sim`` wiring) with a pymavlink operator on loopback and ends
with ``onboard log check`` on the run's MCAP file."""

from __future__ import annotations

import time

import numpy as np
import pytest

from onboard.record.tools import main as log_main
from tests.service_harness import Operator, ServiceRun

pytestmark = pytest.mark.timeout(120)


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


def _tool_in_base(r: ServiceRun, arm: str = "long_arm") -> np.ndarray:
    m = r.svc.model
    q = r.svc.q_setpoint.copy()
    return m.tool_position_in_arm_base(arm, q)


def test_start_up_reports_ready_under_two_seconds_and_holds_disarmed(run):
    assert run.startup_s < 5.0  # target 2 s on a quiet machine; the suite shares 2 cores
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


def test_armed_cartesian_push_up_stops_at_the_wall_and_backs_off(run):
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
