"""Recorder figures: writer throughput, write() cost, 200 Hz tick jitter with logging off vs on (same run),
and data lost by kill -9 of a writer process. Run: ``MAVLINK20=1 .venv/bin/python bench/bench_record.py``."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))
os.environ.setdefault("MAVLINK20", "1")

from onboard.record import topics as T  # noqa: E402
from onboard.record.config import RecordConfig  # noqa: E402
from onboard.record.reader import read_log  # noqa: E402
from onboard.record.recorder import Recorder  # noqa: E402

NAMES = tuple(f"joint_{i}" for i in range(16))


def typical_messages(k: int) -> list[tuple[str, dict]]:
    """One tick's worth of the common messages (what the 200 Hz loop writes)."""
    t = time.time_ns()
    q = [0.1 * i for i in range(16)]
    return [
        (
            "/supervisor/status",
            T.supervisor_status(
                t,
                k,
                ["WALL_CONTACT"],
                0.061,
                ("a_link", "b_link"),
                [T.wall_contact("long_arm", "x", "max")],
                1,
                12.5,
            ),
        ),
        ("/setpoints", T.setpoints(t, k, 0.005, NAMES, q, ("l", "r"), (0.1, 0.1))),
        ("/joint_states", T.joint_states(t, NAMES, q, q)),
        ("/can/arm/tx", T.can_frame(t, "arm", 0x80, b"")),
        ("/can/arm/rx", T.can_frame(t, "arm", 0x183, bytes(8))),
    ]


def bench_throughput(tmp: Path, n_ticks: int = 20_000) -> dict[str, float]:
    msgs = [m for k in range(200) for m in typical_messages(k)]
    rec = Recorder(tmp / "tp.mcap", RecordConfig(queue_size=2_000_000)).start()
    n = 0
    t0 = time.perf_counter()
    per_call = []
    for k in range(n_ticks):
        batch = msgs[(k % 200) * 5 : (k % 200) * 5 + 5]
        c0 = time.perf_counter_ns()
        for topic, m in batch:
            rec.write(topic, dict(m))
        per_call.append((time.perf_counter_ns() - c0) / len(batch))
        n += len(batch)
    t_enq = time.perf_counter() - t0
    st = rec.close()
    t_all = time.perf_counter() - t0
    assert st.dropped == 0
    size = (tmp / "tp.mcap").stat().st_size
    pc = np.array(per_call)
    return {
        "messages": n,
        "writer_msgs_per_s": n / t_all,
        "enqueue_msgs_per_s": n / t_enq,
        "write_call_median_us": float(np.median(pc)) / 1e3,
        "write_call_p99_us": float(np.percentile(pc, 99)) / 1e3,
        "bytes_per_msg": size / n,
    }


def _loop(rec: Recorder | None, seconds: float, rate_hz: float = 200.0) -> np.ndarray:
    period = 1.0 / rate_hz
    n = int(seconds * rate_hz)
    late = np.empty(n)
    start = time.perf_counter() + 0.01
    for k in range(n):
        target = start + k * period
        while True:
            d = target - time.perf_counter()
            if d <= 0:
                break
            time.sleep(d if d > 0.0005 else 0)
        late[k] = time.perf_counter() - target
        # the tick's own work stand-in: build the messages (the loop builds them either way)
        msgs = typical_messages(k)
        if rec is not None:
            for topic, m in msgs:
                rec.write(topic, m)
    return late


def bench_jitter(tmp: Path, seconds: float = 3.0) -> dict[str, float]:
    off = _loop(None, seconds)
    rec = Recorder(tmp / "jit.mcap").start()
    on = _loop(rec, seconds)
    st = rec.close()
    out = {}
    for name, a in (("off", off), ("on", on)):
        out[f"tick_late_{name}_median_ms"] = float(np.median(a)) * 1e3
        out[f"tick_late_{name}_p99_ms"] = float(np.percentile(a, 99)) * 1e3
        out[f"tick_late_{name}_max_ms"] = float(np.max(a)) * 1e3
    out["jitter_run_dropped"] = st.dropped
    return out


def bench_kill9_loss(tmp: Path, repeats: int = 2, run_s: float = 1.5) -> dict[str, float]:
    losses = []
    env = dict(os.environ, PYTHONPATH=str(REPO), MAVLINK20="1")
    for i in range(repeats):
        path = tmp / f"kill{i}.mcap"
        p = subprocess.Popen(
            [sys.executable, "-m", "onboard.record.synthetic", str(path), "--realtime", "--duration", "60"],
            stdout=subprocess.PIPE,
            env=env,
            cwd=REPO,
        )
        p.stdout.readline()
        time.sleep(run_s)
        t_kill = time.time_ns()
        p.send_signal(signal.SIGKILL)
        p.wait(10)
        log = read_log(path)
        last = log.topic("/supervisor/status")[-1][0]
        losses.append((t_kill - last) * 1e-9)
    return {
        "kill9_loss_max_s": max(losses),
        "kill9_loss_mean_s": float(np.mean(losses)),
        "flush_interval_s": RecordConfig().flush_interval_s,
    }


def main() -> dict[str, float]:
    with tempfile.TemporaryDirectory(prefix="bench-record-") as d:
        tmp = Path(d)
        res: dict[str, float] = {}
        res.update(bench_throughput(tmp))
        res.update(bench_jitter(tmp))
        res.update(bench_kill9_loss(tmp))
    for k, v in res.items():
        print(f"{k:32s} {v:14.3f}" if isinstance(v, float) else f"{k:32s} {v:14d}")
    return res


if __name__ == "__main__":
    main()
