"""``onboard log check`` holds a tick flagged ``quick_stop`` to the quick-stop deceleration, others to the limit."""

from __future__ import annotations

from onboard.model.robot_model import URDF_PATH
from onboard.record import topics as T
from onboard.record.check import check_log
from onboard.record.config import RecordConfig
from onboard.record.reader import read_log
from onboard.record.recorder import Recorder


def _log(path, flag: bool, scale: float = 6.0):
    rec = Recorder(path, RecordConfig(fsync=False)).start()
    rec.write("/robot_description", T.robot_description(URDF_PATH.read_text()))
    rec.write("/config", T.config_message(0, {"safety": {"max_joint_accel_rad_s2": 8.0,
                                                         "quick_stop_accel_scale": scale}}))
    t, q, v = 1_000_000_000, 0.0, 0.2  # moving at 0.2 rad/s, then stopped within one tick: a = 40 rad/s^2
    for k in range(20):
        if k == 10:
            v = 0.0
        q += v * 0.005
        sp = T.setpoints(t + k * 5_000_000, k, 0.005, ["long_arm_elbow"], [q])
        if flag and k == 10:
            sp["quick_stop"] = True
        rec.write("/setpoints", sp, log_time_ns=t + k * 5_000_000)
    rec.close()


def test_an_unflagged_hard_stop_is_an_acceleration_violation(tmp_path):
    _log(tmp_path / "a.mcap", flag=False)
    assert any(v.kind == "acceleration" for v in check_log(read_log(tmp_path / "a.mcap")).violations)


def test_a_flagged_quick_stop_is_held_to_the_quick_stop_limit(tmp_path):
    _log(tmp_path / "b.mcap", flag=True)
    rep = check_log(read_log(tmp_path / "b.mcap"))
    assert not [v for v in rep.violations if v.kind == "acceleration"]
    assert any("quick-stop" in n for n in rep.notes)
    _log(tmp_path / "c.mcap", flag=True, scale=2.0)  # 40 > 2 x 8: still a violation
    assert any(v.kind == "acceleration" for v in check_log(read_log(tmp_path / "c.mcap")).violations)
