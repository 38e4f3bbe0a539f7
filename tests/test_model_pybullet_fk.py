"""Pinocchio (onboard) and pybullet (sim) load the same URDF and agree on every link's pose, on each robot the
suite runs on (``robot``: ours, and Baxter as published)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from sim.kinematics import PybulletRobot


@pytest.fixture(scope="module")
def twin_fk(robot):
    model, _ = robot
    r = PybulletRobot(model.urdf_path)
    links = sorted(n for n in r.link_index if n in model.frame_ids)
    tools = [model.description.arm(a).tool_frame for a in model.arms]
    assert set(tools) <= set(links), "every tool frame is a URDF link both load"
    yield model, r, links, tools
    r.close()


def _set(model, bullet, q) -> None:
    """Every joint of the model's configuration (a mimic joint's value follows its leader: ``random_q``)."""
    bullet.set_positions(dict(zip(model.joint_names, q, strict=True)))


def test_every_link_position_agrees_at_200_seeded_random_configurations(twin_fk):
    model, bullet, links, _ = twin_fk
    rng = np.random.default_rng(2)
    worst = 0.0
    for _ in range(200):
        q = model.random_q(rng)
        _set(model, bullet, q)
        model.forward(q)
        for link in links:
            pos, _ = bullet.link_pose(link)
            worst = max(worst, float(np.linalg.norm(pos - model.frame_position(link))))
    assert worst < 1e-6, f"worst link position error {worst:.2e} m"


def test_tool_orientations_agree(twin_fk):
    model, bullet, _, tools = twin_fk
    rng = np.random.default_rng(3)
    for _ in range(20):
        q = model.random_q(rng)
        _set(model, bullet, q)
        model.forward(q)
        for tool in tools:
            _, quat = bullet.link_pose(tool)
            R_b = np.array(pin.Quaternion(quat[3], quat[0], quat[1], quat[2]).toRotationMatrix())
            np.testing.assert_allclose(R_b, model.frame_pose(tool).rotation, atol=1e-6)
