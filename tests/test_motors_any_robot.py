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


def _rig(robot: str) -> SimRig:
    """Another robot's drives and twin, from its first preset (see the test above)."""
    import xml.etree.ElementTree as ET

    cfg = load_config(REPO_ROOT / f"models/{robot}/robot.toml")
    srdf = ET.parse(cfg.model.path(cfg.model.srdf)).getroot()
    first_preset = next(srdf.iter("group_state")).get("name")
    start = {j.get("name"): float(j.get("value")) for gs in srdf.iter("group_state")
             if gs.get("name") == first_preset for j in gs.findall("joint")}
    return SimRig(cfg.motors, urdf_path=str(cfg.model.path(cfg.model.urdf)), physics_hz=500.0,
                  initial_positions=start)


@pytest.mark.parametrize("robot", ["baxter", "quadarm"])
def test_another_robots_lost_heartbeat_and_emcy_are_named_stop_every_drive_and_a_fault_reset_recovers(robot):
    """The CAN master's fault reactions on another robot's nodes (``tests/test_motors_faults.py`` times them on
    ours): a node that stops its heartbeat is HEARTBEAT_LOST naming its joint, node id and bus; an EMCY error is
    EMCY naming its joint and code; each time every other drive of every bus is quick-stopped (read on the twin's
    drive states), nothing is reset by itself, and the operator's fault reset brings every drive back."""
    from onboard.motors.faults import FaultReason
    from sim.cia402 import State as DriveState

    stopped = (DriveState.QUICK_STOP_ACTIVE, DriveState.SWITCH_ON_DISABLED)
    with _rig(robot) as rig:
        fb = rig.master.bring_up(timeout_s=5.0)
        assert fb.enabled and not fb.faults, [str(f) for f in fb.faults]
        names = list(rig.master.joint_names)
        for joint, inject, reason in ((names[len(names) // 2], "heartbeat", FaultReason.HEARTBEAT_LOST),
                                      (names[-2], "emcy", FaultReason.EMCY)):
            node = rig.config.nodes[joint]
            if inject == "heartbeat":
                rig.sim.stop_heartbeat(joint)
            else:
                rig.sim.send_emcy(joint, 0x2310)
            fb = rig.run(3.0, until=lambda f, r=reason: any(x.reason is r for x in f.faults))
            fault = next(x for x in fb.faults if x.reason is reason)
            assert (fault.joint, fault.node_id, fault.bus) == (joint, node.node_id, node.bus), str(fault)
            assert f"CAN node {node.node_id} ({joint}) on bus {node.bus}" in str(fault)
            if inject == "emcy":
                assert "0x2310 (continuous over-current)" in fault.detail
            others = [j for j in names if j != joint]
            rig.run(2.0, until=lambda f, o=others: all(rig.sim.drive_state(j) in stopped for j in o))
            assert [j for j in others if rig.sim.drive_state(j) not in stopped] == []
            fb = rig.run(0.3)
            assert not fb.enabled and any(x.reason is reason for x in fb.faults)     # latched, never reset alone
            if inject == "heartbeat":
                rig.sim.stop_heartbeat(joint, False)
                rig.run(0.3)
            rig.master.fault_reset()
            fb = rig.run(3.0, until=lambda f: f.enabled)
            assert fb.enabled and not fb.faults, [str(f) for f in fb.faults]
            rig.run(0.3, until=lambda f: all(rig.sim.drive_state(j) is DriveState.OPERATION_ENABLED for j in names))
            assert all(rig.sim.drive_state(j) is DriveState.OPERATION_ENABLED for j in names)
