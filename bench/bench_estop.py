"""E-stop stopping distance of each arm's tool (issue 11): stop category 1 at the drives, from the log.

The real service with its simulated drives; each arm in turn is driven at full stick (the tool's top speed) and
the e-stop (GUIDE) pressed while it moves. From the MCAP log: the tool position computed from the *measured*
joints (``/joint_states``) at the e-stop event and where it came to rest, and the time it took.

``./run bench estop`` (about 40 s).
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("MAVLINK20", "1")


def _stop_one(arm: str, axes: dict, workdir: Path) -> dict:
    from onboard.record.reader import read_log
    from tests.service_harness import Operator, ServiceRun

    run = ServiceRun(workdir)
    op = Operator(run.port).connect()
    try:
        assert op.arm() == 0, op.statustexts()[-3:]
        if arm == "short_arm":
            op.press("RB")
            time.sleep(0.3)
        op.hold("LB")
        time.sleep(0.3)
        op.stick(**axes)
        time.sleep(1.2)                       # at full speed
        op.press("GUIDE")
        time.sleep(2.0)
        op.neutral()
    finally:
        op.close()
        run.stop()
    log = read_log(run.log_path)
    model = run.svc.model
    t_estop = next(t for t, m in log.topic("/events") if "E-STOP" in m.get("message", ""))
    samples = []
    for t, m in log.topic("/joint_states"):
        joints = {j["name"]: j["position"] for j in m["joints"] if j["name"] in model.joint_names}
        samples.append((t, model.q_from_dict(joints)))
    ts = np.array([t for t, _ in samples], dtype=float)
    tools = np.array([model.tool_position_in_arm_base(arm, q) for _, q in samples])
    i0 = int(np.searchsorted(ts, t_estop))
    after = tools[i0:]
    step = np.linalg.norm(np.diff(after, axis=0), axis=1)
    moving = np.flatnonzero(step > 1e-5)
    i_rest = int(moving[-1]) + 1 if moving.size else 0
    dist = float(np.linalg.norm(after[i_rest] - after[0]))
    dt = float((ts[i0 + i_rest] - ts[i0]) * 1e-9)                   # log stamps are ns
    k = max(i0 - 10, 0)
    v0 = float(np.linalg.norm(tools[i0] - tools[k]) / max((ts[i0] - ts[k]) * 1e-9, 1e-9))
    return {"tool_speed_at_estop_m_s": v0, "stopping_distance_m": dist, "stopping_time_s": dt}


def main() -> dict:
    res = {}
    for arm, axes in (("long_arm", {"z": 1.0}), ("short_arm", {"x": 1.0})):
        with tempfile.TemporaryDirectory() as d:
            res[arm] = _stop_one(arm, axes, Path(d))
        print(f"  {arm}: {res[arm]}")
    return res


if __name__ == "__main__":
    main()
