"""The measured state under full-deflection input (issue 11 item 3): how close the *drives* come, not the
setpoints.

The real service with its simulated drives (``--sim`` wiring, pybullet behind python-can's virtual bus) and a
pymavlink operator that holds the deadman and throws the sticks to full deflection in random directions, every
0.3-1.5 s, switching arms now and then (seeded). Afterwards every ``/joint_states`` sample (the drives'
measured positions) and every ``/setpoints`` sample of the MCAP log is evaluated with the independent oracle
(``onboard/record/oracle.py``: exhaustive distances on the URDF's own geometry). Reported: the smallest
measured and setpoint distances (robot pairs and ground), against d0 - 5 mm, the protective stops and the
following-error excursions the supervisor saw.

``./run bench adversarial`` (about 2 minutes: 60 s of driving, then the oracle over the log).
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("MAVLINK20", "1")

DURATION_S = float(os.environ.get("ADVERSARIAL_S", "60"))
SEED = int(os.environ.get("ADVERSARIAL_SEED", "0"))


def drive(duration_s: float, seed: int, workdir: Path) -> tuple[Path, dict]:
    from tests.service_harness import Operator, ServiceRun

    rng = np.random.default_rng(seed)
    run = ServiceRun(workdir)
    op = Operator(run.port).connect()
    stops = 0
    try:
        assert op.arm() == 0, op.statustexts()[-3:]
        op.release("LB")
        time.sleep(0.2)
        op.hold("LB")
        t_end = time.monotonic() + duration_s
        while time.monotonic() < t_end:
            if rng.random() < 0.12:
                op.neutral()
                op.press("RB")                       # the other arm (applied once at rest)
                time.sleep(0.3)
            axes = rng.choice([-1.0, 0.0, 1.0], size=4)
            op.stick(x=axes[0], y=axes[1], z=axes[2], r=axes[3])
            time.sleep(float(rng.uniform(0.3, 1.5)))
            if "PROTECTIVE_STOP" in run.codes():
                stops += 1
                op.neutral()
                op.release("LB")
                op.press("RSTICK")                   # fault reset
                time.sleep(0.5)
                op.hold("LB")
        op.neutral()
        time.sleep(0.3)
        ticks, over = run.svc.stats.ticks, run.svc.stats.overruns
    finally:
        op.close()
        run.stop()
    return run.log_path, {"protective_stops": stops, "ticks": ticks, "overruns": over}


def evaluate(log_path: Path) -> dict:
    from onboard.record.oracle import GeometryOracle
    from onboard.record.reader import read_log
    from onboard.safety.config import SafetyConfig

    log = read_log(log_path)
    oracle = GeometryOracle()
    out = {}
    for topic in ("/joint_states", "/setpoints"):
        d_min, g_min, pair = np.inf, np.inf, None
        n = 0
        for _, m in log.topic(topic):
            if topic == "/joint_states":
                joints = m.get("joints") or []
                names, pos = [j["name"] for j in joints], [j.get("position") for j in joints]
            else:
                names, pos = m.get("joint_names"), m.get("positions")
            if not names or pos is None:
                continue
            q = oracle.q(names=names, positions=pos)
            d, k = oracle.closest_pair(q)
            if d < d_min:
                d_min, pair = d, oracle.pair_links(k)
            g_min = min(g_min, min(r.distance_m for r in oracle.ground_distances().values()))
            n += 1
        key = "measured" if topic == "/joint_states" else "setpoint"
        out[f"{key}_min_distance_m"] = float(d_min)
        out[f"{key}_min_pair"] = "|".join(pair) if pair else ""
        out[f"{key}_min_ground_m"] = float(g_min)
        out[f"{key}_samples"] = n
    c = SafetyConfig()
    out["d0_m"], out["limit_m"] = c.d0_m, c.d0_m - c.measured_distance_tolerance_m
    codes = [set(m.get("active_codes", [])) for _, m in log.topic("/supervisor/status")]
    out["ticks_following_error"] = sum("FOLLOWING_ERROR" in s for s in codes)
    out["ticks_measured_too_close"] = sum("MEASURED_TOO_CLOSE" in s for s in codes)
    out["ticks_halt_for_collision"] = sum("HALT_FOR_COLLISION" in s for s in codes)
    out["ticks_final_check_hold"] = sum("FINAL_CHECK_HOLD" in s for s in codes)
    return out


def main() -> dict:
    """The run's log is kept in ``logs/adversarial/`` (``onboard log check`` / ``plot`` it)."""
    out = Path(__file__).resolve().parents[1] / "logs" / "adversarial"
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=out) as d:
        t0 = time.perf_counter()
        log_path, run = drive(DURATION_S, SEED, Path(d))
        kept = out / "run.mcap"
        log_path.replace(kept)
        res = {"duration_s": DURATION_S, "seed": SEED, **run, **evaluate(kept), "log": str(kept)}
        res["wall_s"] = time.perf_counter() - t0
    for k, v in res.items():
        print(f"  {k}: {v}")
    return res


if __name__ == "__main__":
    main()
