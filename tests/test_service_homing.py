"""Referencing on operator request, end to end (issue 12 item 3), over UDP MAVLink + CAN + MCAP.

The front flipper is configured with an incremental encoder (``referencing = "homing"``, method 37: the current
position becomes the home position, the joint held in its fixture at 0 rad). The service starts with every drive
held, the HUD's telemetry names the unreferenced joint, arming is refused; a homing request from a pushed stick
is refused and changes nothing; from rest it runs the twin drive's homing mode, after which the flipper reports
the twin's position, every drive is enabled and the robot arms. Judged on the twin (its drives' states and
reference), not on the service's own status.
"""

from __future__ import annotations

import math
import time

import pytest

from groundstation.hud_state import HudState
from onboard.link.modes import CMD_HOME
from onboard.link.telemetry import JOINT_NAMES
from onboard.record.tools import main as log_main
from sim.cia402 import State
from tests.service_harness import Operator, ServiceRun

pytestmark = [pytest.mark.timeout(180), pytest.mark.serial]

FLIPPER = "front_flipper"
OVERRIDES = {"motors": {"nodes": {FLIPPER: {"referencing": "homing", "homing_method": 37, "home_position": 0.0}}}}
ACCEPTED, TEMPORARILY_REJECTED, DENIED, FAILED = 0, 1, 2, 4


@pytest.fixture
def run(tmp_path):
    r = ServiceRun(tmp_path, overrides=OVERRIDES)
    r.op = Operator(r.port).connect()
    yield r
    r.op.close()
    assert r.stop() == 0
    assert log_main(["check", str(r.log_path)]) == 0, "onboard log check found violations"


def hud(op: Operator) -> HudState:
    s = HudState()
    for m in op.messages("DUALARM_SYSTEM_STATUS")[-1:]:
        s.update(m, time.monotonic())
    return s


def enabled(r: ServiceRun) -> list[str]:
    return [j for j in r.svc.master.joint_names if r.svc.sim_robot.drive_state(j) is State.OPERATION_ENABLED]


def test_unreferenced_flipper_holds_every_drive_until_the_operator_homes_it(run):
    op, sim = run.op, run.svc.sim_robot
    drive = sim.drives[FLIPPER]
    run.wait_for(lambda: hud(op).unreferenced, 3.0, "a DUALARM_SYSTEM_STATUS naming the unreferenced joint")
    assert hud(op).unreferenced == (FLIPPER,)
    assert not drive.referenced and enabled(run) == [], "a drive was enabled before the flipper was referenced"
    assert op.arm() != ACCEPTED, "armed with an unreferenced joint"
    # its reading (counts from wherever it powered up) is no joint angle: unknown to the HUD
    k = JOINT_NAMES.index(FLIPPER)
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
    assert op.command(CMD_HOME, float(JOINT_NAMES.index("long_arm_turret")))[-1].result == FAILED

    assert op.command(CMD_HOME, float(JOINT_NAMES.index(FLIPPER)))[-1].result == ACCEPTED
    run.wait_for(lambda: drive.referenced and drive.mode == 8 and len(enabled(run)) == len(run.svc.master.joint_names),
                 10.0, "the flipper referenced, back in CSP (mode 8), and every drive enabled")
    run.wait_for(lambda: not hud(op).unreferenced, 3.0, "telemetry without unreferenced joints")
    fb = run.svc.master.feedback()
    assert fb.position(FLIPPER) == pytest.approx(sim.joint_positions()[FLIPPER], abs=1e-3)
    assert any(f"{FLIPPER} referenced" in t for t in op.statustexts())
    # DUALARM_JOINT_STATE is its own stream: its first message after the homing may come after the status's
    run.wait_for(lambda: not math.isnan(op.messages("DUALARM_JOINT_STATE")[-1].position[k]), 3.0,
                 "a DUALARM_JOINT_STATE with the flipper's angle")
    assert op.messages("DUALARM_JOINT_STATE")[-1].position[k] == pytest.approx(sim.joint_positions()[FLIPPER],
                                                                                abs=2e-3)
    time.sleep(0.3)
    assert op.arm() == ACCEPTED, op.statustexts()[-4:]
