"""Referencing on operator request, end to end (issue 12 item 3), over UDP MAVLink + CAN + MCAP, on our robot and
on the four-arm robot (issue 15: every robot).

One joint is configured with an incremental encoder (``referencing = "homing"``, method 37: the current position
becomes the home position, the joint held in its fixture): our front flipper (at 0 rad), the four-arm robot's
rear arm's elbow (at its stowed angle). The service starts with every drive held, the HUD's telemetry names the
unreferenced joint (by the vehicle's own joint list, DUALARM_ROBOT_INFO), arming is refused; a homing request
from a pushed stick is refused and changes nothing; from rest it runs the twin drive's homing mode, after which
the joint reports the twin's position, every drive is enabled and the robot arms. Judged on the twin (its
drives' states and reference), not on the service's own status. The four-arm robot's twin runs in lockstep with
the loop (``tests/test_service_any_robot.py`` says why).
"""

from __future__ import annotations

import math
import time

import pytest

from groundstation.hud_state import HudState
from onboard.config import REPO_ROOT
from onboard.link.modes import CMD_HOME
from onboard.record.tools import main as log_main
from sim.cia402 import State
from tests.service_harness import Operator, ServiceRun

pytestmark = [pytest.mark.timeout(180), pytest.mark.serial]

ACCEPTED, TEMPORARILY_REJECTED, DENIED, FAILED = 0, 1, 2, 4
# robot -> (its configuration file, None: ours; the joint homed; where its fixture holds it (the angle the twin
# starts it at: the first preset's; homed elsewhere its reading is off by the difference, which the measured
# guard stops as a tool outside its wall); an absolute joint; extra overrides)
ROBOTS = {
    "dualarm": (None, "front_flipper", 0.0, "long_arm_turret", {}),
    "quadarm": (REPO_ROOT / "models" / "quadarm" / "robot.toml", "rear_arm_elbow", 2.2, "front_arm_yaw",
                {"loop": {"sim_lockstep": True}}),   # 2.2: "stowed" (quadarm.srdf)
}


@pytest.fixture(params=sorted(ROBOTS))
def run(request, tmp_path):
    config, homed, fixture, absolute, extra = ROBOTS[request.param]
    overrides = {**extra, "motors": {"nodes": {homed: {"referencing": "homing", "homing_method": 37,
                                                       "home_position": fixture}}}}
    r = ServiceRun(tmp_path, config=config, overrides=overrides)
    r.homed, r.absolute = homed, absolute
    r.op = Operator(r.port).connect()
    yield r
    r.op.close()
    assert r.stop() == 0
    assert log_main(["check", str(r.log_path)]) == 0, "onboard log check found violations"


def hud(op: Operator) -> HudState:
    """The HUD's state from what the vehicle sent: its structure (DUALARM_ROBOT_INFO), its last system status."""
    s = HudState()
    for m in op.messages("DUALARM_ROBOT_INFO"):
        s.update(m, time.monotonic())
    for m in op.messages("DUALARM_SYSTEM_STATUS")[-1:]:
        s.update(m, time.monotonic())
    return s


def enabled(r: ServiceRun) -> list[str]:
    return [j for j in r.svc.master.joint_names if r.svc.sim_robot.drive_state(j) is State.OPERATION_ENABLED]


def test_an_unreferenced_joint_holds_every_drive_until_the_operator_homes_it(run):
    op, sim, homed = run.op, run.svc.sim_robot, run.homed
    drive = sim.drives[homed]
    run.wait_for(lambda: hud(op).names_known and hud(op).unreferenced, 5.0,
                 "the vehicle's joint list and a DUALARM_SYSTEM_STATUS naming the unreferenced joint")
    assert hud(op).unreferenced == (homed,)
    JOINT_NAMES = hud(op).joint_names   # the vehicle's list: the joint index of DUALARM_CMD_HOME
    assert not drive.referenced and enabled(run) == [], f"a drive was enabled before {homed} was referenced"
    assert op.arm() != ACCEPTED, "armed with an unreferenced joint"
    # its reading (counts from wherever it powered up) is no joint angle: unknown to the HUD
    k = JOINT_NAMES.index(homed)
    assert math.isnan(op.messages("DUALARM_JOINT_STATE")[-1].position[k])

    # refused from a pushed stick: nothing homed, nothing enabled
    op.stick(x=0.6)
    time.sleep(0.2)
    assert op.command(CMD_HOME, -1.0)[-1].result == TEMPORARILY_REJECTED
    time.sleep(0.3)
    assert not drive.referenced and drive.mode != 6 and enabled(run) == []
    op.neutral()
    time.sleep(0.2)
    # a joint index out of range is denied; an absolute joint needs no homing
    assert op.command(CMD_HOME, 99.0)[-1].result == DENIED
    assert op.command(CMD_HOME, float(JOINT_NAMES.index(run.absolute)))[-1].result == FAILED

    assert op.command(CMD_HOME, float(JOINT_NAMES.index(homed)))[-1].result == ACCEPTED
    run.wait_for(lambda: drive.referenced and drive.mode == 8 and len(enabled(run)) == len(run.svc.master.joint_names),
                 10.0, f"{homed} referenced, back in CSP (mode 8), and every drive enabled")
    run.wait_for(lambda: not hud(op).unreferenced, 3.0, "telemetry without unreferenced joints")
    fb = run.svc.master.feedback()
    assert fb.position(homed) == pytest.approx(sim.joint_positions()[homed], abs=1e-3)
    assert any(f"{homed} referenced" in t for t in op.statustexts())
    # DUALARM_JOINT_STATE is its own stream: its first message after the homing may come after the status's
    run.wait_for(lambda: not math.isnan(op.messages("DUALARM_JOINT_STATE")[-1].position[k]), 3.0,
                 f"a DUALARM_JOINT_STATE with {homed}'s angle")
    assert op.messages("DUALARM_JOINT_STATE")[-1].position[k] == pytest.approx(sim.joint_positions()[homed],
                                                                                abs=2e-3)
    time.sleep(0.3)
    assert op.arm() == ACCEPTED, op.statustexts()[-4:]
