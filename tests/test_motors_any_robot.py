"""The CAN master and the twin on another robot's drives: Baxter's 17 CiA 402 nodes of
``models/baxter/robot.toml`` (two buses, the generic EDS), the twin's physics the published URDF and meshes; and
the four-arm robot's 16 (``models/quadarm``). Bring-up configures and enables every drive; a CSP move of each arm
joint is tracked, measured on the twin's pybullet joints (not on what the master reports)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from onboard.config import REPO_ROOT
from onboard.service.config import load_config
from sim.rig import SimRig

pytestmark = pytest.mark.serial


@pytest.mark.parametrize(("robot", "n_drives", "first"), [("baxter", 17, ("head_pan", "left_s0")),
                                                          ("quadarm", 16, ("front_arm_yaw", "front_arm_shoulder"))])
def test_every_drive_of_another_robot_comes_up_and_tracks_a_move_on_the_twin(robot, n_drives, first):
    from onboard.model.robot_model import RobotModel

    cfg = load_config(REPO_ROOT / f"models/{robot}/robot.toml")
    urdf = str(cfg.model.path(cfg.model.urdf))
    # from the first preset (the SRDF's: Baxter's untucked, where the arms are folded: stretched out level, every
    # joint 0, the published 50 N m shoulder effort cannot hold an arm against gravity, and the twin's drive
    # faults on its following error, as a real one would)
    import xml.etree.ElementTree as ET

    srdf = ET.parse(cfg.model.path(cfg.model.srdf)).getroot()
    first_preset = next(srdf.iter("group_state")).get("name")
    start = {j.get("name"): float(j.get("value")) for gs in srdf.iter("group_state")
             if gs.get("name") == first_preset for j in gs.findall("joint")}
    arm_joints = {j for a in RobotModel.from_config(cfg).description.arms for j in a.joints}
    with SimRig(cfg.motors, urdf_path=urdf, physics_hz=500.0, initial_positions=start) as rig:
        fb0 = rig.master.bring_up(timeout_s=5.0)
        assert fb0.enabled and not fb0.faults, [str(f) for f in fb0.faults]
        names = rig.master.joint_names
        assert len(names) == n_drives and names[:2] == first
        arm = np.array([j in arm_joints for j in names])
        assert arm.sum() == len(arm_joints)
        q0 = fb0.positions.copy()
        amp = np.where(arm, 0.2, 0.0)

        def targets(t, fb):
            s = min(t / 0.8, 1.0)
            return q0 + amp * 0.5 * (1 - math.cos(math.pi * s)), None

        fb = rig.run(1.2, targets, lockstep=True)
        assert fb.enabled, [str(f) for f in fb.faults]
        actual = rig.sim.joint_positions()
        for i, j in enumerate(names):
            assert abs(actual[j] - (q0[i] + amp[i])) < 0.01, (j, actual[j], q0[i] + amp[i])
