"""The whole system with four arms (issue 15 item 2): the four-arm test robot (``models/quadarm``) in the real
service (``--sim`` wiring: the twin behind 16 emulated CiA 402 drives on two virtual CAN buses), a pymavlink
operator on UDP loopback, the MCAP log checked by ``onboard log check`` with the independent oracle. The vehicle
names its four arms; the operator's arm button reaches the fourth, whose state comes in the status messages'
extension fields; the stick moves that arm alone (read on the twin's joints); a planned switch of every arm
(DUALARM_ARM_ALL) ends at each arm's second preset. The twin runs in lockstep with the loop, as Baxter's does
(``tests/test_service_any_robot.py``)."""

from __future__ import annotations

import math
import time

import pytest

from groundstation.hud_state import HudState
from onboard.config import REPO_ROOT
from onboard.record.tools import main as log_main
from tests.service_harness import Operator, ServiceRun, assert_arms_at_preset, first_word

pytestmark = [pytest.mark.timeout(300), pytest.mark.serial]

ARMS = ("front_arm", "left_arm", "rear_arm", "right_arm")


def test_the_operator_selects_the_fourth_arm_moves_it_alone_then_switches_every_arm_and_the_log_checks_clean(
        tmp_path):
    run = ServiceRun(tmp_path, config=REPO_ROOT / "models" / "quadarm" / "robot.toml",
                     overrides={"loop": {"sim_lockstep": True}})
    op = Operator(run.port).connect()
    try:
        svc, twin = run.svc, run.svc.sim_robot
        hud = HudState()

        def fold(*types: str) -> None:
            for t in types:
                for m in op.messages(t)[-8:]:
                    hud.update(m, 0.0)
        start = twin.joint_positions()
        q_stowed = svc.presets.full_configuration({a: "stowed" for a in svc.model.arms})
        for j in svc.master.joint_names:
            assert abs(start[j] - q_stowed[svc.model.q_index(j)]) < 0.02, (j, start[j])
        assert op.arm() == 0
        run.wait_for(lambda: svc.armed, 3.0, "armed")
        assert op.command(512, 53204.0)[-1].result == 0   # MAV_CMD_REQUEST_MESSAGE DUALARM_ROBOT_INFO

        def every_item() -> bool:
            for m in op.messages("DUALARM_ROBOT_INFO"):
                hud.update(m, 0.0)
            return len(hud.info_arms) + len(hud.info_joints) + len(hud.info_presets) >= 4 + 16 + 8
        run.wait_for(every_item, 3.0, "every DUALARM_ROBOT_INFO item")
        assert hud.arm_names == ARMS and len(hud.joint_names) == 16
        assert all(hud.preset_names(i) == ("stowed", "work") for i in range(4))
        # the arm button three times: front -> left -> rear -> right (the HUD's selected arm, from the link)
        for want in (1, 2, 3):
            op.press("RB")
            time.sleep(0.1)   # released for a few MANUAL_CONTROL packets (50 Hz): the next press is a new edge
            run.wait_for(lambda want=want: svc.teleop.arm == ARMS[want], 3.0, f"{ARMS[want]} selected")
        run.wait_for(lambda: (fold("DUALARM_TOOL_STATE"), hud.selected_arm)[1] == 3, 3.0, "the HUD's arm 3")
        fold("DUALARM_SAFETY_STATUS")
        assert len(hud.min_distance_all_m) == 4 and all(math.isfinite(d) for d in hud.min_distance_all_m), \
            hud.min_distance_all_m
        z_before = hud.tools_m[3][2]
        assert math.isfinite(z_before), hud.tools_m
        # the stick up (Cartesian) with the deadman: the fourth arm's tool rises, no other arm moves
        op.hold("LB")
        op.stick(z=1.0)
        ticks = svc.stats.ticks
        run.wait_for(lambda: svc.stats.ticks > ticks + 300, 10.0, "1.5 s of stick")
        op.neutral()
        op.release("LB")
        ticks = svc.stats.ticks
        run.wait_for(lambda: svc.stats.ticks > ticks + 100, 5.0, "0.5 s to settle")
        now = twin.joint_positions()
        moved = {j: abs(now[j] - start[j]) for j in svc.master.joint_names}
        assert max(v for j, v in moved.items() if j.startswith("right_arm_")) > 0.05, moved
        assert all(v < 0.01 for j, v in moved.items() if not j.startswith("right_arm_")), moved
        run.wait_for(lambda: (fold("DUALARM_TOOL_STATE"), hud.tools_m[3][2])[1] > z_before + 0.02, 3.0,
                     "the fourth tool's height in DUALARM_TOOL_STATE (tool4_m) to rise")
        # DUALARM_CMD_PRESET_SWITCH, every arm (255) to preset 1 ("work")
        op.hold("LB")
        op.conn.mav.command_long_send(1, 1, 31010, 0, 255, 1, 0, 0, 0, 0, 0)
        run.wait_for(lambda: svc.switch.status().state == "done", 60.0, "the switch of every arm to work")
        op.release("LB")
        ticks = svc.stats.ticks
        run.wait_for(lambda: svc.stats.ticks > ticks + 200, 5.0, "1 s held at work")
        assert_arms_at_preset(run, "work")
        assert "PROTECTIVE_STOP" not in run.codes() and svc.armed
    finally:
        op.close()
        assert run.stop() == 0
    assert log_main(["check", str(run.log_path)]) == 0, "onboard log check found violations"



def test_on_four_arms_a_rearm_with_a_stick_pushed_is_refused_and_the_estop_is_a_quick_stop_at_every_drive(
        tmp_path):
    """The safety semantics of ``tests/test_service_semantics.py`` on another robot, judged on the twin and the
    bus: arming with a stick pushed is refused and names the neutral sticks; armed with the deadman held through
    it nothing moves until a fresh press; the e-stop (GUIDE) ends with every drive of both buses out of OPERATION
    ENABLED, braked, through the CiA 402 quick stop (the controlword on each bus, QUICK STOP ACTIVE then SWITCH ON
    DISABLED with the brake bit in the drives' statuswords), not reported as a drive fault; the e-stop reset
    alone brings the robot back after a fresh deadman press."""
    from onboard.record.reader import read_log

    run = ServiceRun(tmp_path, config=REPO_ROOT / "models" / "quadarm" / "robot.toml",
                     overrides={"loop": {"sim_lockstep": True}})
    op = Operator(run.port).connect()
    try:
        svc, twin = run.svc, run.svc.sim_robot
        joints = list(svc.master.joint_names)

        def wait_ticks(n: int, what: str) -> None:
            ticks = svc.stats.ticks
            run.wait_for(lambda: svc.stats.ticks > ticks + n, 5.0 + n * 0.05, what)

        def moved(before: dict[str, float], tol: float) -> dict[str, float]:
            now = twin.joint_positions()
            return {j: now[j] - before[j] for j in joints if abs(now[j] - before[j]) > tol}

        op.hold("LB")
        op.stick(x=1.0)
        wait_ticks(20, "the stick pushed")
        assert op.arm() != 0, "arming with a stick pushed was accepted"
        run.wait_for(lambda: any("neutral" in t for t in op.statustexts()[-5:]), 3.0, "the refusal named")
        assert not svc.armed
        op.neutral()
        wait_ticks(20, "sticks neutral")
        assert op.arm() == 0                                  # neutral, the deadman still held
        run.wait_for(lambda: svc.armed, 3.0, "armed")
        before = twin.joint_positions()
        op.stick(x=1.0)
        wait_ticks(200, "1 s of stick with the deadman held through arming")
        assert not moved(before, 2e-4), "an arm moved after arming with the deadman held through it"
        op.neutral()
        op.release("LB")
        wait_ticks(20, "deadman released")
        op.hold("LB")
        op.stick(z=1.0)
        wait_ticks(120, "0.6 s of stick after a fresh press")
        assert moved(before, 0.01), f"a fresh deadman press did not move the arm: {run.codes()}"
        op.press("GUIDE")                                     # e-stop while the arm moves
        run.wait_for(lambda: "ESTOP_LATCHED" in run.codes(), 3.0, "e-stop latched")
        op.neutral()
        run.wait_for(lambda: all("OPERATION_ENABLED" not in str(twin.drive_state(j)) for j in joints), 5.0,
                     "every drive out of OPERATION ENABLED")
        run.wait_for(lambda: all(twin.brake_applied(j) for j in joints), 5.0, "every holding brake applied")
        assert "DRIVE_FAULT" not in run.codes(), "the commanded quick stop is reported as a drive fault"
        op.release("LB")
        wait_ticks(20, "deadman released")
        op.press("BACK")                                      # the e-stop reset alone (no fault reset)
        run.wait_for(lambda: svc.master.feedback().enabled, 10.0, "drives enabled after the e-stop reset")
        wait_ticks(40, "settled after the reset")
        before = twin.joint_positions()
        op.hold("LB")
        op.stick(z=-1.0)
        wait_ticks(160, "0.8 s of stick after the reset")
        op.neutral()
        assert moved(before, 0.01), f"no motion after the e-stop reset: {run.codes()}"
    finally:
        op.close()
        assert run.stop() == 0
    log = read_log(run.log_path)
    for bus in svc.cfg.motors.buses:
        tx = [m for _, m in log.topic(f"/can/{bus}/tx")]
        assert any(0x200 <= m["arbitration_id"] < 0x280 and (first_word(m) or 0) & 0x06 == 0x02 for m in tx), \
            f"no quick-stop controlword on bus {bus}"
        sws = [first_word(m) for _, m in log.topic(f"/can/{bus}/rx")
               if 0x180 < m["arbitration_id"] < 0x200 and first_word(m)]
        assert any(sw & 0x6F == 0x07 for sw in sws), f"no drive on bus {bus} reported QUICK STOP ACTIVE"
        assert any(sw & 0x4F == 0x40 and sw & (1 << 14) for sw in sws), \
            f"no drive on bus {bus} reported SWITCH ON DISABLED, braked"
    assert log_main(["check", str(run.log_path)]) == 0, "onboard log check found violations"
