"""``onboard log check`` holds a tick flagged ``quick_stop`` to the quick-stop deceleration, others to the limit:
on each robot the suite runs on (``tests/robots.py``), for the first joint of every arm."""

from __future__ import annotations

from onboard.record import topics as T
from onboard.record.check import check_log
from onboard.record.config import RecordConfig
from onboard.record.reader import read_log
from onboard.record.recorder import Recorder
from tests.test_record_reseed import arm_first_joints, velocity_limit

V_RAD_S = 0.2   # then stopped within one tick: a = 40 rad/s^2 (limit 8; x6 for a quick stop = 48)


def _log(path, m, joint: str, flag: bool, scale: float = 6.0):
    assert V_RAD_S < velocity_limit(m, joint), joint    # the motion itself is within the joint's limit
    rec = Recorder(path, RecordConfig(fsync=False)).start()
    rec.write("/robot_description", T.robot_description(m.urdf_path.read_text()))
    rec.write("/config", T.config_message(0, {"safety": {"max_joint_accel_rad_s2": 8.0,
                                                         "quick_stop_accel_scale": scale}}))
    t, q, v = 1_000_000_000, 0.0, V_RAD_S
    for k in range(20):
        if k == 10:
            v = 0.0
        q += v * 0.005
        sp = T.setpoints(t + k * 5_000_000, k, 0.005, [joint], [q])
        if flag and k == 10:
            sp["quick_stop"] = True
        rec.write("/setpoints", sp, log_time_ns=t + k * 5_000_000)
    rec.close()


def _accelerations(path) -> list[str]:
    return [v.subject.split()[0] for v in check_log(read_log(path)).violations if v.kind == "acceleration"]


def test_an_unflagged_hard_stop_is_an_acceleration_violation(tmp_path, robot):
    m = robot[0]
    for joint in arm_first_joints(m):
        _log(tmp_path / "a.mcap", m, joint, flag=False)
        assert _accelerations(tmp_path / "a.mcap") == [joint]


def test_a_flagged_quick_stop_is_held_to_the_quick_stop_limit(tmp_path, robot):
    m = robot[0]
    for joint in arm_first_joints(m):
        _log(tmp_path / "b.mcap", m, joint, flag=True)
        rep = check_log(read_log(tmp_path / "b.mcap"))
        assert not [v for v in rep.violations if v.kind == "acceleration"], (joint, rep.violations)
        assert any("quick-stop" in n for n in rep.notes)
        _log(tmp_path / "c.mcap", m, joint, flag=True, scale=2.0)  # 40 > 2 x 8: still a violation
        assert _accelerations(tmp_path / "c.mcap") == [joint]
