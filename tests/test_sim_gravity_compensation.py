"""The twin's gravity compensation (``[robot].gravity_compensated``, ``sim/physics.py``): a robot that carries
its arms' gravity load outside its drives (Baxter's controllers add a gravity model's torque) holds a pose that
its drives' published torque alone cannot, only while the drives hold; the drive's reported torque is then
what is left. Measured on the pybullet joints of the published Baxter URDF, stretched out level (every arm
joint 0), where the shoulder s1 needs 56 N m against gravity and its published effort is 50 N m."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from functools import lru_cache

import pinocchio as pin
import pytest

from onboard.config import REPO_ROOT
from onboard.model.description import DescriptionError, RobotDescription
from onboard.model.robot_model import RobotModel
from onboard.service.config import load_config
from sim.physics import JointPhysics, UnknownUrdfJoint

STEPS = 1000   # 1 s at 1 kHz


@lru_cache(maxsize=1)
def _baxter():
    cfg = load_config(REPO_ROOT / "models/baxter/robot.toml")
    return cfg, RobotModel.from_config(cfg)


@contextmanager
def _hold_level(compensated: bool, free_after: int = 0) -> Iterator[tuple[JointPhysics, dict[str, float]]]:
    """The twin's joints held level for STEPS, then ``free_after`` steps without torque; closed afterwards."""
    cfg, m = _baxter()
    names = list(cfg.motors.nodes)
    level = {j: 0.0 for j in names}
    ph = JointPhysics(names, level, urdf_path=str(cfg.model.path(cfg.model.urdf)),
                      gravity_compensated=m.description.gravity_compensated if compensated else ())
    for i in range(STEPS + free_after):
        for k, j in enumerate(names):
            if i < STEPS:
                ph.command_position(k, level[j])   # the drive's torque limit: the URDF effort
            else:
                ph.command_free(k)
        ph.step()
    try:
        yield ph, level
    finally:
        ph.close()


def test_the_published_shoulder_effort_cannot_hold_the_level_arm_against_gravity():
    cfg, m = _baxter()
    q = m.neutral()
    tau = pin.computeGeneralizedGravity(m.model, m.model.createData(), q)
    s1 = m.q_index("left_s1")
    assert abs(tau[s1]) > m.effort_limit[s1] + 5.0, (tau[s1], m.effort_limit[s1])
    with _hold_level(compensated=False) as (ph, _):
        assert abs(ph.q[ph.joint_names.index("left_s1")]) > 0.1, "the shoulder held 56 N m at its 50 N m effort"


def test_gravity_compensated_joints_hold_the_level_arm_and_the_drive_reports_only_the_rest():
    with _hold_level(compensated=True) as (ph, level):
        for k, j in enumerate(ph.joint_names):
            if j.startswith(("left_", "right_")):
                assert abs(ph.q[k] - level[j]) < 1e-3, (j, ph.q[k])
                assert abs(ph.tau[k]) < 1.0, (j, ph.tau[k])   # at rest: gravity is carried outside the drive


def test_gravity_compensation_acts_only_while_the_drive_holds():
    with _hold_level(compensated=True, free_after=300) as (ph, _):
        assert abs(ph.q[ph.joint_names.index("left_s1")]) > 0.1, "a joint without torque (drive off) stayed up"


def test_a_gravity_compensated_joint_must_be_a_driven_moving_joint():
    cfg, m = _baxter()
    urdf, srdf = cfg.model.path(cfg.model.urdf), cfg.model.path(cfg.model.srdf)

    class Robot:
        arms = cfg.robot.arms
        base = "fixed"
        gravity_compensated = ("left_torso_arm_mount",)   # a fixed joint of the URDF

    with pytest.raises(DescriptionError, match="left_torso_arm_mount.*fixed joint"):
        RobotDescription.load(urdf, srdf, Robot)
    Robot.gravity_compensated = ("no_such_joint",)
    with pytest.raises(DescriptionError, match="no_such_joint.*not a joint"):
        RobotDescription.load(urdf, srdf, Robot)
    with pytest.raises(UnknownUrdfJoint, match="left_s1.*not driven"):
        JointPhysics(["left_s0"], urdf_path=str(urdf), gravity_compensated=["left_s1"])
