"""The whole system on another robot: Baxter as published (``models/baxter/robot.toml``), the real service
(``--sim`` wiring: the twin on the published URDF and meshes behind 17 emulated CiA 402 drives on two virtual
CAN buses), a pymavlink operator on UDP loopback, the MCAP log checked by ``onboard log check`` with the
independent oracle on the published geometry. What moved is read on the twin's joints, not on what the service
reports. Not here: a planned preset switch. Tried: to "neutral" it ended in a protective stop, the twin's
shoulders sagging under gravity at the published 50 N m (following error 4.5-8.5 mrad, 5-10 mm at the tool,
over the supervisor's 5 mm bound), at half and at a quarter of the joints' speed limits."""

from __future__ import annotations

import time

import pytest

from onboard.config import REPO_ROOT
from onboard.record.tools import main as log_main
from tests.service_harness import Operator, ServiceRun

pytestmark = [pytest.mark.timeout(300), pytest.mark.serial]


def test_the_stick_moves_one_arm_of_baxter_on_the_twin_and_the_log_checks_clean(tmp_path):
    run = ServiceRun(tmp_path, config=REPO_ROOT / "models" / "baxter" / "robot.toml")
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
    finally:
        op.close()
        assert run.stop() == 0
    assert log_main(["check", str(run.log_path)]) == 0, "onboard log check found violations"
