"""Pinocchio (onboard) and pybullet (sim) load the same URDF and agree on every tool-frame pose."""

from __future__ import annotations

import numpy as np
import pytest

from onboard.model import ARMS
from sim.kinematics import PybulletRobot


@pytest.fixture(scope="module")
def bullet():
    r = PybulletRobot()
    yield r
    r.close()


def test_tool_frames_agree_at_200_seeded_random_configurations(model, bullet):
    rng = np.random.default_rng(2)
    worst = 0.0
    for _ in range(200):
        q = model.random_q(rng)
        bullet.set_positions(dict(zip(model.joint_names, q, strict=True)))
        model.forward(q)
        for arm in ARMS:
            # the tool frame is a fixed child of the hand link: compare the hand link frames and the tool point
            for link in (f"{arm}_hand_link", f"{arm}_tool"):
                pos, _ = bullet.link_pose(link)
                err = np.linalg.norm(pos - model.frame_position(link))
                worst = max(worst, err)
    assert worst < 1e-6, f"worst tool/hand position error {worst:.2e} m"


def test_link_orientations_agree(model, bullet):
    import pinocchio as pin

    rng = np.random.default_rng(3)
    for _ in range(20):
        q = model.random_q(rng)
        bullet.set_positions(dict(zip(model.joint_names, q, strict=True)))
        model.forward(q)
        for arm in ARMS:
            _, quat = bullet.link_pose(f"{arm}_tool")
            R_b = np.array(pin.Quaternion(quat[3], quat[0], quat[1], quat[2]).toRotationMatrix())
            R_p = model.frame_pose(f"{arm}_tool").rotation
            np.testing.assert_allclose(R_b, R_p, atol=1e-6)
