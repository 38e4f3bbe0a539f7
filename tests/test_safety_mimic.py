"""A URDF ``<mimic>`` joint (a gripper's second finger, Baxter's ``*_gripper_r_finger_joint``) has no drive of its
own: it is where its lead puts it. The supervisor's setpoint keeps that relation whatever the request, so the
final check judges the configuration the robot will be in (supervisor.py ``_follow_leads``). Without it a
request that moved one finger alone, or the two apart, was committed as it came: a setpoint the robot cannot
take, checked for collisions in place of the real one, and a following error on the joint no drive moves.

Runs on every robot of the suite that has mimic joints (``tests/robots.py``: Baxter)."""

from __future__ import annotations

import numpy as np
import pytest

from onboard.safety.motion_request import MotionRequest
from tests._loop_helpers import Loop
from tests.robots import ROBOTS, load_robot, start_configuration

WITH_MIMIC = [r for r in ROBOTS if load_robot(r)[0].mimic_indices]


@pytest.fixture(params=WITH_MIMIC)
def mimic_robot(request):
    return load_robot(request.param)


def _consistent(m, q: np.ndarray) -> float:
    """The largest departure of a mimic joint from where its lead puts it (m)."""
    return max(abs(q[i] - min(max(k * q[lead] + off, m.lower[i]), m.upper[i])) for i, lead, k, off in
               m.mimic_indices)


def _loop(robot) -> Loop:
    m, p = robot
    loop = Loop(start_configuration(p, m), robot=robot)
    loop.run(2)
    return loop


def test_the_suite_has_a_robot_with_mimic_joints():
    assert "baxter" in WITH_MIMIC   # else this module tests nothing


@pytest.mark.parametrize("case", ["lead_alone", "follower_alone", "apart"])
def test_the_setpoint_keeps_every_mimic_joint_where_its_lead_puts_it(mimic_robot, case):
    m, _ = mimic_robot
    loop = _loop(mimic_robot)
    for i, lead, k, off in m.mimic_indices:
        q = loop.sup.q_setpoint
        assert _consistent(m, q) < 1e-12
        # the lead halfway into its range, the follower sent elsewhere (or left, or moved alone)
        want_lead = 0.5 * (m.lower[lead] + m.upper[lead])
        want = q.copy()
        if case in ("lead_alone", "apart"):
            want[lead] = want_lead
        if case in ("follower_alone", "apart"):
            # the end of its range farther from where it is and from where the lead would put it
            far = m.upper[i] if q[i] + k * want_lead + off < m.lower[i] + m.upper[i] else m.lower[i]
            want[i] = far
        group = (lead,) if case == "lead_alone" else (i,) if case == "follower_alone" else (lead, i)
        moved = False
        for _ in range(200):
            out = loop.sup.tick(MotionRequest("trajectory", want, group=group), loop.inp(), loop.t, 0.1)
            loop.t += loop.dt
            assert _consistent(m, out.q_setpoint) < 1e-9, (case, m.joint_names[i], out.q_setpoint[[lead, i]])
            moved |= bool(np.any(out.q_setpoint[[lead, i]] != q[[lead, i]]))
        assert abs(want[i] - k * want[lead] - off) > 0.25 * (m.upper[i] - m.lower[i])   # asked apart
        if case == "follower_alone":    # a follower moved alone cannot move: its lead holds it
            assert not moved and np.array_equal(out.q_setpoint, q)
        else:
            assert out.q_setpoint[lead] == pytest.approx(want_lead, abs=1e-6)


def test_a_seed_puts_every_mimic_joint_where_its_lead_is(mimic_robot):
    m, p = mimic_robot
    loop = _loop(mimic_robot)
    q = start_configuration(p, m)
    for i, lead, _, _ in m.mimic_indices:
        q[lead] = 0.5 * (m.lower[lead] + m.upper[lead])
        q[i] = m.lower[i] if q[i] != m.lower[i] else m.upper[i]
    assert _consistent(m, q) > 1e-3
    loop.sup.seed(q)
    assert _consistent(m, loop.sup.q_setpoint) < 1e-12
