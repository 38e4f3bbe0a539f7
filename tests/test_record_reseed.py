"""``onboard log check`` restarts its finite differences at a logged setpoint re-seed, and says so."""

from __future__ import annotations

from onboard.model.robot_model import URDF_PATH
from onboard.record import topics as T
from onboard.record.check import check_log
from onboard.record.config import RecordConfig
from onboard.record.reader import read_log
from onboard.record.recorder import Recorder


def _log(path, reseed: bool):
    rec = Recorder(path, RecordConfig(fsync=False)).start()
    rec.write("/robot_description", T.robot_description(URDF_PATH.read_text()))
    names = ["long_arm_elbow"]
    t = 1_000_000_000
    for k in range(20):
        q = 0.0 if k < 10 else 0.05  # a 50 mrad step at tick 10: 10 rad/s, far beyond the 1 rad/s limit
        sp = T.setpoints(t + k * 5_000_000, k, 0.005, names, [q])
        if reseed and k == 10:
            sp["reseeded"] = True
        rec.write("/setpoints", sp, log_time_ns=t + k * 5_000_000)
    rec.close()


def test_a_setpoint_jump_is_a_violation_unless_it_is_a_logged_reseed(tmp_path):
    _log(tmp_path / "jump.mcap", reseed=False)
    _log(tmp_path / "reseed.mcap", reseed=True)
    jump = check_log(read_log(tmp_path / "jump.mcap"))
    reseed = check_log(read_log(tmp_path / "reseed.mcap"))
    assert any(v.kind == "velocity" for v in jump.violations)
    assert not reseed.violations
    assert any("re-seed" in n for n in reseed.notes)
