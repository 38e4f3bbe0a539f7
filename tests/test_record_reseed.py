"""``onboard log check`` restarts its finite differences at a logged setpoint re-seed, and says so: on each robot
the suite runs on (``tests/robots.py``), for the first joint of every arm, the step sized by that joint's own URDF
velocity limit (a check that read our robot's limits, or one joint's, would miss or invent the violation)."""

from __future__ import annotations

import pytest

from onboard.record import topics as T
from onboard.record.check import check_log
from onboard.record.config import RecordConfig
from onboard.record.reader import read_log
from onboard.record.recorder import Recorder

DT_S = 0.005


def arm_first_joints(m) -> list[str]:
    """The first joint of each arm of ``m``, by the description."""
    return [m.joint_names[m.arm_q_indices[a][0]] for a in m.arms]


def velocity_limit(m, joint: str) -> float:
    return float(m.model.velocityLimit[m.model.joints[m.model.getJointId(joint)].idx_v])


def _log(path, m, joint: str, step_rad: float, reseed: bool):
    rec = Recorder(path, RecordConfig(fsync=False)).start()
    rec.write("/robot_description", T.robot_description(m.urdf_path.read_text()))
    t = 1_000_000_000
    for k in range(20):
        q = 0.0 if k < 10 else step_rad  # one step at tick 10
        sp = T.setpoints(t + k * 5_000_000, k, DT_S, [joint], [q])
        if reseed and k == 10:
            sp["reseeded"] = True
        rec.write("/setpoints", sp, log_time_ns=t + k * 5_000_000)
    rec.close()


def test_a_setpoint_jump_is_a_violation_unless_it_is_a_logged_reseed(tmp_path, robot):
    m = robot[0]
    for joint in arm_first_joints(m):
        vmax = velocity_limit(m, joint)
        _log(tmp_path / "jump.mcap", m, joint, 3.0 * vmax * DT_S, reseed=False)   # 3x its limit
        _log(tmp_path / "slow.mcap", m, joint, 0.5 * vmax * DT_S, reseed=False)   # half of it
        _log(tmp_path / "reseed.mcap", m, joint, 3.0 * vmax * DT_S, reseed=True)
        jump = check_log(read_log(tmp_path / "jump.mcap"))
        slow = check_log(read_log(tmp_path / "slow.mcap"))
        reseed = check_log(read_log(tmp_path / "reseed.mcap"))
        assert [v.subject.split()[0] for v in jump.violations if v.kind == "velocity"] == [joint], jump.violations
        assert not [v for v in slow.violations if v.kind == "velocity"], (joint, slow.violations)
        assert not reseed.violations, (joint, reseed.violations)
        assert any("re-seed" in n for n in reseed.notes)


@pytest.mark.parametrize("factor", [3.0, 0.5])
def test_the_limit_is_the_urdfs_of_that_joint(tmp_path, robot, factor):
    """The same step judged on two joints with different URDF limits: a violation on the slower one only
    (skipped on a robot whose arms' first joints share one limit)."""
    m = robot[0]
    arm_joints = [m.joint_names[i] for a in m.arms for i in m.arm_q_indices[a]]
    joints = sorted({velocity_limit(m, j): j for j in arm_joints}.items())
    if len(joints) < 2:
        pytest.skip("every arm joint of this robot has the same URDF velocity limit")
    (v_slow, slow), (v_fast, fast) = joints[0], joints[-1]
    step = min(factor * v_slow, 0.99 * v_fast) * DT_S
    _log(tmp_path / "slow.mcap", m, slow, step, reseed=False)
    _log(tmp_path / "fast.mcap", m, fast, step, reseed=False)
    on_slow = [v for v in check_log(read_log(tmp_path / "slow.mcap")).violations if v.kind == "velocity"]
    on_fast = [v for v in check_log(read_log(tmp_path / "fast.mcap")).violations if v.kind == "velocity"]
    assert bool(on_slow) == (factor > 1.0), (slow, v_slow, on_slow)
    assert not on_fast, (fast, v_fast, on_fast)
