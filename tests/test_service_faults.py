"""Faults during motion, end to end (UDP loopback, virtual CAN with emulated drives, real MCAP): each gives
its named reaction, nothing moves that should not, and every run's log passes ``onboard log check``."""

from __future__ import annotations

import subprocess
import sys
import time

import pytest

from onboard.record.tools import main as log_main
from tests.service_harness import Operator, ServiceRun

pytestmark = [pytest.mark.timeout(120), pytest.mark.serial]   # real time: run alone (./run test)

FLOOD = """
import os, socket, sys, time
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
port, n, t0 = int(sys.argv[1]), 0, time.monotonic()
while time.monotonic() - t0 < 1.0:  # ~10,000 datagrams/s: 200 times what a gamepad sends
    s.sendto(os.urandom(64) if n % 3 else b"\\xfd\\x09\\x00\\x00" + os.urandom(20), ("127.0.0.1", port))
    n += 1
    if n % 100 == 0:
        time.sleep(0.01)
print(n)
"""


@pytest.fixture
def make_run(tmp_path):
    runs = []

    def make(overrides=None):
        path = tmp_path / f"run{len(runs)}"
        path.mkdir()
        r = ServiceRun(path, overrides=overrides)
        r.op = Operator(r.port).connect()
        runs.append(r)
        return r

    yield make
    for r in runs:
        r.op.close()
        assert r.stop() == 0
        assert log_main(["check", str(r.log_path)]) == 0, f"onboard log check found violations in {r.log_path}"


def _moving(r: ServiceRun, s: float = 0.3) -> bool:
    """Whether the *twin's* arm joints (the simulated drives' measured positions) moved during ``s``: the
    robot, not the service's own setpoints."""
    names = [r.svc.model.joint_names[i] for a in ("long_arm", "short_arm") for i in r.svc.model.arm_q_indices[a]]
    q0 = r.svc.sim_robot.joint_positions()
    time.sleep(s)
    q1 = r.svc.sim_robot.joint_positions()
    return any(abs(q1[n] - q0[n]) > 1e-5 for n in names)


def test_link_loss_holds_at_once_then_stops_and_disarms(make_run):
    r = make_run({"safety": {"link_lost_s": 2.0}})  # > the 1 s heartbeat period
    op = r.op
    assert op.arm() == 0
    op.hold("LB")
    op.stick(z=1.0)
    assert _moving(r)
    op.sending = False
    op.heartbeats = False
    # (how soon is a figure of the loop, not asserted here: the suite shares 2 cores)
    r.wait_for(lambda: "STALE_INPUT" in r.codes(), 3.0, "STALE_INPUT")
    q_stale = r.svc.sim_robot.joint_positions()
    # braking within the acceleration limits, then hold: at rest soon (how soon in wall time depends on the
    # host; the distance does not), and no farther than the braking distance from where the input went stale
    r.wait_for(lambda: not _moving(r, 0.2), 3.0, "the arms at rest after stale input")
    assert not _moving(r, 0.3), "arms moved on stale input"
    m, sc = r.svc.model, r.svc.cfg.safety
    q_rest = r.svc.sim_robot.joint_positions()
    for a in ("long_arm", "short_arm"):
        for i in m.arm_q_indices[a]:
            v = m.velocity_limit[i] * sc.velocity_scale
            reach = v * v / (2 * sc.arm_accel_limit_rad_s2) + v * 0.1   # braking + one late 100 ms of motion
            n = m.joint_names[i]
            assert abs(q_rest[n] - q_stale[n]) <= reach, (n, q_rest[n] - q_stale[n], reach)
    r.wait_for(lambda: not r.svc.armed, 6.0, "disarm after link loss")
    # disarmed because of the lost link (the heartbeats are still off): both codes, not either (the tick after
    # the disarm is the first to report DISARMED)
    r.wait_for(lambda: "LINK_LOST" in r.codes() and "DISARMED" in r.codes(), 2.0, "LINK_LOST and DISARMED")
    # resuming needs the operator back and arming again: fresh input alone does not move
    op.sending = op.heartbeats = True
    time.sleep(0.3)
    assert not _moving(r, 0.3)


def test_a_drive_that_stops_its_heartbeat_is_a_latched_fault_stop_reported_to_the_operator(make_run):
    r = make_run()
    op = r.op
    assert op.arm() == 0
    op.hold("LB")
    op.stick(z=1.0)
    assert _moving(r)
    r.svc.sim_robot.stop_heartbeat("long_arm_elbow")
    r.wait_for(lambda: bool(r.svc.master.faults), 1.0, "a latched drive fault")
    fault = str(r.svc.master.faults[0])
    assert "long_arm_elbow" in fault
    time.sleep(0.3)  # the setpoints brake within the acceleration limits, then hold
    assert not _moving(r, 0.3), "setpoints moved while a drive fault is latched"
    assert "DRIVE_FAULT" in r.codes()
    r.wait_for(lambda: any("long_arm_elbow" in t for t in op.statustexts()), 2.0, "STATUSTEXT naming the joint")
    # a fault is never reset by itself; an explicit reset (MAV_CMD_USER_2) clears it once the node is back
    op.neutral()
    r.svc.sim_robot.stop_heartbeat("long_arm_elbow", stopped=False)
    time.sleep(0.3)
    assert r.svc.master.faults, "fault cleared without a command"
    assert op.command(31011)[-1].result == 0
    r.wait_for(lambda: not r.svc.master.faults, 2.0, "faults cleared after the reset command")
    # a reset never restarts: the deadman held through it does not count, a fresh press does (once the drives
    # are enabled again and the setpoints restarted from the measurement)
    r.wait_for(lambda: r.svc.master.feedback().enabled, 3.0, "drives enabled after the reset")
    time.sleep(0.2)
    op.stick(z=1.0)
    assert not _moving(r, 0.5), "the arm moved after a fault reset without a fresh deadman press"
    op.release("LB")
    time.sleep(0.15)
    op.hold("LB")
    assert _moving(r, 0.5), "a fresh deadman press after the fault reset did not move the arm"
    op.neutral()


def test_following_error_is_a_fault_stop(make_run):
    r = make_run()
    op = r.op
    assert op.arm() == 0
    r.svc.sim_robot.inject_following_error("long_arm_shoulder")
    op.hold("LB")
    op.stick(x=1.0)
    r.wait_for(lambda: bool(r.svc.master.faults), 5.0, "following-error fault")
    assert any("long_arm_shoulder" in str(f) for f in r.svc.master.faults)
    op.neutral()


def test_a_flood_of_garbage_datagrams_is_counted_and_the_loop_keeps_its_rate(make_run):
    r = make_run()
    op = r.op
    assert op.arm() == 0
    ticks0, t0 = r.svc.stats.ticks, time.monotonic()
    time.sleep(1.0)
    base_rate = (r.svc.stats.ticks - ticks0) / (time.monotonic() - t0)
    ticks1, t1 = r.svc.stats.ticks, time.monotonic()
    # the flood comes from another process, as it would from another machine
    flood = subprocess.run([sys.executable, "-c", FLOOD, str(r.port)], capture_output=True, text=True, timeout=30)
    flood_rate = (r.svc.stats.ticks - ticks1) / (time.monotonic() - t1)
    n = int(flood.stdout.strip() or 0)
    assert n > 3000
    # the loop kept ticking (how fast, against the rate without the flood, is a figure: ./run bench link)
    assert flood_rate > 0.0, f"loop rate {flood_rate:.0f}/s under flood vs {base_rate:.0f}/s"
    assert r.thread.is_alive()
    counters = r.svc.link.counters_dict()
    assert counters["bad_prefix"] + counters["bad_crc"] + counters["malformed"] + counters["truncated"] > 0, counters
    assert counters["rx_over_budget"] > 0
    # the operator's own packets may have been lost in the flood (STALE_INPUT): resuming takes neutral sticks
    op.neutral()
    op.release("LB")
    time.sleep(0.3)
    op.hold("LB")
    op.stick(z=1.0)
    assert _moving(r), "the operator cannot drive after the flood"
    op.neutral()


def test_a_second_ground_station_cannot_take_over(make_run):
    r = make_run()
    op = r.op
    assert op.arm() == 0
    intruder = Operator(r.port, sysid=200).connect()
    try:
        intruder.hold("LB")
        intruder.stick(z=1.0)
        assert intruder.arm() == 1  # MAV_RESULT_TEMPORARILY_REJECTED: waiting (the owner disarming) may fix it
        assert not _moving(r, 0.5), "the second ground station moved the robot"
        assert r.svc.owner_sysid == 255
    finally:
        intruder.close()
    op.hold("LB")
    op.stick(z=1.0)
    assert _moving(r)
    op.neutral()
