"""Service figures (issue 8): start-up time, tick time and loop jitter of the real service with the simulated
drives, and the latency from a MANUAL_CONTROL datagram leaving the operator to the matching CAN RPDO on the bus.

Latency method: the operator (pymavlink, UDP loopback) holds the deadman with the sticks neutral, then pushes
the stick; a third python-can virtual bus node on the long arm's channel timestamps every frame. The latency is
the time from ``sendto`` of the first pushed MANUAL_CONTROL to the first RPDO whose target differs from the
held one (python-can stamps frames with ``time.time()``, the same clock). Repeated ``n`` times, the arm brought
back to rest between trials.

Run: ``./run bench service`` (or ``python -m bench.bench_service``).
"""

from __future__ import annotations

import os
import tempfile
import threading
import time
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")

import can  # noqa: E402
import numpy as np  # noqa: E402
from pymavlink import mavutil  # noqa: E402

from onboard.link.dialect_loader import load_dialect  # noqa: E402
from onboard.service.app import OnboardService  # noqa: E402
from onboard.service.config import load_config  # noqa: E402


def _free_port() -> int:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def main(trials: int = 40, run_s: float = 6.0) -> dict:
    tmp = Path(tempfile.mkdtemp(prefix="bench-service-"))
    port = _free_port()
    cfg = load_config()
    svc = OnboardService(cfg, sim=True, mavlink_url=f"udpin:127.0.0.1:{port}", log_path=tmp / "bench.mcap",
                         param_file=tmp / "params.json")
    t0 = time.monotonic()
    startup_s = svc.start()
    wall_startup_s = time.monotonic() - t0
    loop = threading.Thread(target=svc.run, daemon=True)
    loop.start()
    d = load_dialect()
    conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255, source_component=190)
    conn.mav = d.MAVLink(conn, srcSystem=255, srcComponent=190)
    # a listener on the long arm's bus: the RPDO of node 3 (elbow) carries its position target
    spy = can.Bus(interface="virtual", channel=svc.sim_channels["arm_long"])
    hb = lambda: conn.mav.heartbeat_send(6, 8, 0, 0, 0)  # noqa: E731  GCS, INVALID
    lb = 1 << 9

    def manual(x: float, buttons: int) -> float:
        t = time.time()
        conn.mav.manual_control_send(1, int(x * 1000), 0, 0, 0, buttons, 0)
        return t

    hb()
    time.sleep(0.3)
    conn.mav.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
    deadline = time.monotonic() + 5
    while not svc.armed and time.monotonic() < deadline:
        manual(0.0, lb)
        time.sleep(0.02)
    if not svc.armed:
        raise RuntimeError("bench: the service did not arm")
    # motion after arming needs a fresh deadman press (onboard/safety/operator_state.py): release, press again
    for buttons in (0, lb):
        for _ in range(10):
            manual(0.0, buttons)
            time.sleep(0.02)
    rpdo_ids = {0x200 + nid for nid in range(1, 8)}
    latencies = []
    for k in range(trials):
        hb()
        for _ in range(15):                      # neutral with the deadman: the arm at rest, input fresh
            manual(0.0, lb)
            time.sleep(0.02)
        while spy.recv(0) is not None:           # drain
            pass
        last = {}
        t_end = time.time() + 0.05
        while time.time() < t_end:               # the held targets
            m = spy.recv(0.01)
            if m is not None and m.arbitration_id in rpdo_ids:
                last[m.arbitration_id] = bytes(m.data)
        direction = 1.0 if k % 2 == 0 else -1.0
        t_send = manual(direction * 1.0, lb)
        got = None
        t_end = time.time() + 0.5
        while time.time() < t_end and got is None:
            manual(direction * 1.0, lb) if time.time() - t_send > 0.02 else None
            m = spy.recv(0.002)
            if m is not None and m.arbitration_id in rpdo_ids and m.arbitration_id in last \
                    and bytes(m.data) != last[m.arbitration_id]:
                got = m.timestamp
        if got is not None:
            latencies.append(got - t_send)
        manual(0.0, lb)
    time.sleep(max(0.0, run_s - trials * 0.4))
    svc.request_stop()
    loop.join(timeout=10)
    spy.shutdown()
    conn.close()
    ticks = np.array(svc.stats.tick_s) * 1e3
    jitter = np.abs(np.array(svc.stats.period_s) * 1e3 - 1e3 / cfg.loop.rate_hz)
    lat = np.array(latencies) * 1e3
    period_ms = 1e3 / cfg.loop.rate_hz
    res = {
        "startup_s": startup_s,
        "startup_wall_s": wall_startup_s,
        "tick_ms": {"median": float(np.median(ticks)), "p99": float(np.percentile(ticks, 99))},
        "overruns": svc.stats.overruns,
        "period_jitter_ms": {"median": float(np.median(jitter)), "p99": float(np.percentile(jitter, 99))},
        "ticks": svc.stats.ticks,
        "phases_ms": {k: {"median": float(np.median(v) * 1e3), "p99": float(np.percentile(v, 99) * 1e3)}
                      for k, v in svc.stats.phase_s.items() if v},
        "manual_control_to_rpdo_ms": {"median": float(np.median(lat)) if lat.size else None,
                                      "p99": float(np.percentile(lat, 99)) if lat.size else None,
                                      "trials": int(lat.size), "target_p99": period_ms + 1.0},
    }
    print(f"service (--sim, {cfg.loop.rate_hz:.0f} Hz loop, sim physics {cfg.loop.sim_physics_hz:.0f} Hz, "
          "same process)")
    print(f"  start-up (model, drives, link) {startup_s:.2f} s")
    print(f"  tick time median {res['tick_ms']['median']:.2f} ms, p99 {res['tick_ms']['p99']:.2f} ms; "
          f"overruns {svc.stats.overruns} of {svc.stats.ticks} ticks")
    jit = res["period_jitter_ms"]
    print(f"  loop period |period - {1e3 / cfg.loop.rate_hz:.0f} ms|: median {jit['median']:.3f} ms, "
          f"p99 {jit['p99']:.3f} ms")
    for k, v in res["phases_ms"].items():
        print(f"    {k:<16s} median {v['median']:.3f} ms  p99 {v['p99']:.3f} ms")
    m = res["manual_control_to_rpdo_ms"]
    if lat.size:
        print(f"  MANUAL_CONTROL sent -> first changed RPDO on the bus: median {m['median']:.2f} ms, "
              f"p99 {m['p99']:.2f} ms over {lat.size} trials (target p99 < {period_ms + 1:.1f} ms)")
    else:
        print("  MANUAL_CONTROL -> RPDO: no trial produced a changed RPDO")
    return res


if __name__ == "__main__":
    main()
