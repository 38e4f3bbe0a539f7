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

from groundstation.hud_state import HudState
from onboard.config import REPO_ROOT
from onboard.model.robot_model import RobotModel
from onboard.record.tools import main as log_main
from tests.service_harness import Operator, ServiceRun, assert_arms_at_preset

pytestmark = [pytest.mark.timeout(300), pytest.mark.serial]


def set_param(op: Operator, name: str, value: float) -> None:
    """PARAM_SET over MAVLink; the vehicle echoes the value it took."""
    op.conn.mav.param_set_send(1, 1, name.encode(), value, 9)   # MAV_PARAM_TYPE_REAL32
    deadline = time.monotonic() + 5.0
    while time.monotonic() < deadline:
        got = [m for m in op.messages("PARAM_VALUE") if m.param_id == name]
        if got and got[-1].param_value == pytest.approx(value, abs=1e-6):
            return
        time.sleep(0.02)
    raise AssertionError(f"{name} was not set to {value}: {[m.param_value for m in got] if got else 'no echo'}")


def test_the_stick_moves_one_arm_of_baxter_then_a_planned_switch_both_on_the_twin_and_the_log_checks_clean(
        tmp_path):
    run = ServiceRun(tmp_path, config=REPO_ROOT / "models" / "baxter" / "robot.toml",
                     overrides={"loop": {"sim_lockstep": True}})
    op = Operator(run.port).connect()
    try:
        svc, twin = run.svc, run.svc.sim_robot
        fk = RobotModel.from_config(run.cfg)   # the test's own model (the service's is its loop's)
        arm = fk.description.arm("left_arm")

        def tool_x(joints: dict[str, float]) -> float:
            """The twin's left gripper ahead of its mount (x in the arm's base frame, where its walls are)."""
            q = fk.neutral()
            for j, v in joints.items():
                if j in fk.joint_names:
                    q[fk.q_index(j)] = v
            fk.forward(q)
            d, mm = fk.data, fk.model
            return float((d.oMf[mm.getFrameId(arm.base_frame)].inverse() * d.oMf[mm.getFrameId(arm.tool_frame)])
                         .translation[0])
        left = [j for j in svc.master.joint_names if j.startswith("left_")]
        start = twin.joint_positions()
        # it starts where its first preset says (untucked), every drive up
        q_untucked = svc.presets.full_configuration({a: "untucked" for a in svc.model.arms})
        for j in left:
            assert abs(start[j] - q_untucked[svc.model.q_index(j)]) < 0.02, (j, start[j])
        assert op.arm() == 0
        run.wait_for(lambda: svc.armed, 3.0, "armed")
        # the vehicle names itself: the ground station's HUD state, folding what came over the link, has
        # Baxter's arms, 19 joints (two DUALARM_JOINT_STATE pages) with the twin's angles, and presets
        assert op.command(512, 53204.0)[-1].result == 0   # MAV_CMD_REQUEST_MESSAGE DUALARM_ROBOT_INFO
        hud = HudState()

        def every_item() -> bool:   # the streamed items and the burst interleave: fold until each was seen
            for m in op.messages("DUALARM_ROBOT_INFO"):
                hud.update(m, 0.0)
            return len(hud.info_arms) + len(hud.info_joints) + len(hud.info_presets) >= 27
        run.wait_for(every_item, 3.0, "every DUALARM_ROBOT_INFO item")
        assert hud.arm_names == ("left_arm", "right_arm") and hud.joint_names == svc.robot_info.joints
        assert len(hud.joint_names) == 19 and hud.preset_names(0) == ("untucked", "neutral", "level")
        run.wait_for(lambda: {m.first_index for m in op.messages("DUALARM_JOINT_STATE")[-4:]} == {0, 18}, 3.0,
                     "both DUALARM_JOINT_STATE pages")
        for m in op.messages("DUALARM_JOINT_STATE")[-4:]:
            hud.update(m, 0.0)
        for j in ("left_s1", "right_e1", "head_pan", "r_gripper_l_finger_joint"):
            assert hud.joints[j] == pytest.approx(twin.joint_positions()[j], abs=0.01), j
        assert hud.joints["r_gripper_r_finger_joint"] == pytest.approx(-hud.joints["r_gripper_l_finger_joint"],
                                                                        abs=1e-6)   # the mimic finger
        # the left arm's front wall moved in over MAVLink (arm 0's WALL_0_XMAX, from 1.35 m to 0.5 m ahead of
        # its mount); the Cartesian stick drives the gripper forward into it: the twin's gripper stops there
        set_param(op, "WALL_0_XMAX", 0.5)
        op.hold("LB")
        op.stick(x=1.0)
        run.wait_for(lambda: tool_x(twin.joint_positions()) > 0.49, 20.0, "the gripper to reach x 0.5 m")
        ticks = svc.stats.ticks
        run.wait_for(lambda: svc.stats.ticks > ticks + 200, 5.0, "1 s more pushing into the wall")
        assert tool_x(twin.joint_positions()) <= 0.5 + 0.005, tool_x(twin.joint_positions())
        assert "WALL_CONTACT" in run.codes()
        assert max(abs(twin.joint_positions()[j] - start[j]) for j in left) > 0.1
        op.neutral()
        op.release("LB")
        time.sleep(0.5)
        now = twin.joint_positions()
        for j in svc.master.joint_names:
            if j.startswith("right_"):
                assert abs(now[j] - start[j]) < 0.01, (j, now[j], start[j])
        set_param(op, "WALL_0_XMAX", 1.35)   # "neutral" puts the gripper 0.88 m ahead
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
        assert_arms_at_preset(run, "neutral")
        assert "PROTECTIVE_STOP" not in run.codes() and svc.armed
    finally:
        op.close()
        assert run.stop() == 0
    assert log_main(["check", str(run.log_path)]) == 0, "onboard log check found violations"
    # the log names Baxter's arm at each wall contact (it named one of ours: "short_arm" for left_gripper)
    from onboard.record.reader import read_log

    contacts = [w for _, m in read_log(run.log_path).topic("/supervisor/status") for w in m["wall_contacts"]]
    assert contacts and {(w["arm"], w["frame"]) for w in contacts} == {("left_arm", "left_gripper")}, contacts[:3]
