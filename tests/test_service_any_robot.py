"""The whole system on another robot: Baxter as published (``models/baxter/robot.toml``), the real service
(``--sim`` wiring: the twin on the published URDF and meshes behind 17 emulated CiA 402 drives on two virtual
CAN buses), a pymavlink operator on UDP loopback, the MCAP log checked by ``onboard log check`` with the
independent oracle on the published geometry. What moved is read on the twin's joints, not on what the service
reports: the stick moves one arm, then a planned switch takes both arms to Rethink's "neutral".

The twin runs in lockstep with the loop (``[loop] sim_lockstep``: one period of physics per tick): on this
2-core host the loop takes 20-25 ms a tick on Baxter instead of its 5 ms period (supervisor 7-10 ms, CAN cycle
5 ms, the twin's thread sharing the GIL; issue 14), and in real time the drives then get each setpoint 4-5
periods late, move stop-and-go, and the switch ended in a protective stop (following error 4.5-8.5 mrad at the
shoulders s0, 5-10 mm at the tool, over the 5 mm bound), at any speed tried and at a 50 Hz loop as well. A
real robot would do the same with a loop this late: the loop must keep its rate on the robot's computer."""

from __future__ import annotations

import time

import pytest

from onboard.config import REPO_ROOT
from onboard.record.tools import main as log_main
from tests.service_harness import Operator, ServiceRun

pytestmark = [pytest.mark.timeout(300), pytest.mark.serial]


def test_the_stick_moves_one_arm_of_baxter_then_a_planned_switch_both_on_the_twin_and_the_log_checks_clean(
        tmp_path):
    run = ServiceRun(tmp_path, config=REPO_ROOT / "models" / "baxter" / "robot.toml",
                     overrides={"loop": {"sim_lockstep": True}})
    op = Operator(run.port).connect()
    try:
        svc, twin = run.svc, run.svc.sim_robot
        left = [j for j in svc.master.joint_names if j.startswith("left_")]
        start = twin.joint_positions()
        # it starts where its first preset says (untucked), every drive up
        q_untucked = svc.presets.full_configuration({a: "untucked" for a in svc.model.arms})
        for j in left:
            assert abs(start[j] - q_untucked[svc.model.q_index(j)]) < 0.02, (j, start[j])
        assert op.arm() == 0
        run.wait_for(lambda: svc.armed, 3.0, "armed")
        # Cartesian stick: the left gripper forward until its wall (x 1.35 m ahead of the shoulder) or the arm's
        # reach stops it; the twin's left arm moved, the right did not
        op.hold("LB")
        op.stick(x=1.0)
        run.wait_for(lambda: max(abs(twin.joint_positions()[j] - start[j]) for j in left) > 0.1, 20.0,
                     "the twin's left arm to move")
        op.neutral()
        op.release("LB")
        time.sleep(0.5)
        now = twin.joint_positions()
        for j in svc.master.joint_names:
            if j.startswith("right_"):
                assert abs(now[j] - start[j]) < 0.01, (j, now[j], start[j])
        # DUALARM_CMD_PRESET_SWITCH, both arms (2) to preset 1: Baxter's second preset, "neutral"
        assert svc.presets.in_order("left_arm")[1] == "neutral"
        op.hold("LB")
        op.conn.mav.command_long_send(1, 1, 31010, 0, 2, 1, 0, 0, 0, 0, 0)
        run.wait_for(lambda: svc.switch.status().state == "done", 60.0, "the switch to neutral to finish")
        op.release("LB")
        ticks, t_twin = svc.stats.ticks, twin.clock()
        run.wait_for(lambda: svc.stats.ticks > ticks + 200, 5.0, "1 s held at neutral")
        # lockstep: the twin's time moved by one period per tick, whatever the wall clock did
        assert twin.clock() - t_twin == pytest.approx((svc.stats.ticks - ticks) * svc.dt_s, abs=2 * svc.dt_s)
        q_neutral = svc.presets.full_configuration({a: "neutral" for a in svc.model.arms})
        now = twin.joint_positions()
        for a in svc.model.description.arms:
            for j in a.joints:
                assert abs(now[j] - q_neutral[svc.model.q_index(j)]) < 0.01, (j, now[j])
        assert "PROTECTIVE_STOP" not in run.codes() and svc.armed
    finally:
        op.close()
        assert run.stop() == 0
    assert log_main(["check", str(run.log_path)]) == 0, "onboard log check found violations"
