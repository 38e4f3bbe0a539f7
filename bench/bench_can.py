"""CAN motor layer figures: SYNC period jitter at a listener, cycle() cost, frames and bus load, with the twin in
this process (python-can ``virtual``) and in its own process (``python -m sim`` on ``udp_multicast``), SYNC from
the loop and from ``send_periodic``; and the per-cycle PDO codec, ours (``struct``) against ``canopen``'s PdoMap.

SYNC jitter is |interval between two SYNC arrivals - 5 ms| seen by a separate listener on the bus (a thread of
its own), so it includes the sender's scheduling, not the loop's intent. On SocketCAN ``send_periodic`` is the
kernel's broadcast manager; this machine has no vcan, so "periodic" here is python-can's thread-based task,
which shows what a timer thread gives, not what the kernel gives. Observed load is the exact on-wire bit
length (stuff bits included, ``bus_load.exact_frame_bits``) of every frame the master sent and received per
second over the bitrate; the computed figure is the worst-case budget.

    ./run bench can
"""

from __future__ import annotations

import dataclasses
import math
import random
import subprocess
import sys
import threading
import time
from collections import defaultdict
from pathlib import Path

import can
import numpy as np

from onboard.motors.bus_load import bus_loads, exact_frame_bits
from onboard.motors.buses import open_buses
from onboard.motors.config import MotorsConfig
from onboard.motors.master import DriveMaster
from sim.rig import SimRig

ROOT = Path(__file__).resolve().parent.parent


class _SyncListener:
    def __init__(self, bus: can.BusABC) -> None:
        self.bus, self.times = bus, []
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            msg = self.bus.recv(timeout=0.05)
            if msg is not None and msg.arbitration_id == 0x080 and not msg.is_error_frame:
                self.times.append(time.monotonic())

    def stop(self) -> None:
        self._stop.set()
        self.thread.join(timeout=1.0)
        self.bus.shutdown()


def _targets(master: DriveMaster, q0: np.ndarray):
    csv = np.array([master.config.nodes[j].mode == "csv" for j in master.joint_names])
    grip = np.array(["gripper" in j for j in master.joint_names])
    w = 2 * math.pi * 0.25

    def fn(t: float):
        q = q0 + np.where(csv, 0.0, np.where(grip, 0.01 * (1 - math.cos(w * t)), 0.1 * math.sin(w * t)))
        return q, np.where(csv, 2.0, 0.0)

    return fn


def _drive(master: DriveMaster, listener: _SyncListener, duration_s: float, seen: dict) -> dict[str, float]:
    fb0 = master.feedback()
    fn = _targets(master, fb0.positions.copy())
    period = master.config.cycle_period_s
    starts, costs = [], []
    t0 = next_t = time.monotonic()
    seen["on"] = True
    listener.times.clear()
    while time.monotonic() - t0 < duration_s:
        now = time.monotonic()
        starts.append(now)
        pos, vel = fn(now - t0)
        a = time.perf_counter()
        fb = master.cycle(pos, vel)
        costs.append(time.perf_counter() - a)
        next_t += period
        delay = next_t - time.monotonic()
        if delay > 0:
            time.sleep(delay)
    seen["on"] = False
    elapsed = time.monotonic() - t0
    sync = np.diff(np.array(listener.times))
    loop = np.diff(np.array(starts))
    out = {
        "cycles": float(len(starts)),
        "sync_intervals": float(len(sync)),
        "sync_jitter_median_ms": float(np.median(np.abs(sync - period)) * 1e3) if len(sync) else math.nan,
        "sync_jitter_p99_ms": float(np.percentile(np.abs(sync - period), 99) * 1e3) if len(sync) else math.nan,
        "sync_period_max_ms": float(sync.max() * 1e3) if len(sync) else math.nan,
        "loop_jitter_p99_ms": float(np.percentile(np.abs(loop - period), 99) * 1e3),
        "cycle_call_median_us": float(np.median(costs) * 1e6),
        "cycle_call_p99_us": float(np.percentile(costs, 99) * 1e6),
        "faults": float(len(fb.faults)),
        "elapsed_s": elapsed,
    }
    if fb.faults:
        print(f"    faults: {'; '.join(str(f) for f in fb.faults[:3])}")
    for name, c in master.counters.items():
        out[f"{name}_missed_tpdo"] = float(c.missed_tpdo)
    return out


def _loads(master: DriveMaster, frames: dict, elapsed: float, out: dict) -> None:
    for name, load in bus_loads(master.config).items():
        bits = sum(exact_frame_bits(cob, data) for cob, data in frames[name])
        out[f"{name}_frames_per_s_observed"] = len(frames[name]) / elapsed
        out[f"{name}_load_observed_pct"] = 100 * bits / elapsed / load.bitrate
        out[f"{name}_load_computed_worst_pct"] = 100 * load.load


def in_process(duration_s: float, sync_source: str) -> dict[str, float]:
    frames: dict = defaultdict(list)
    seen = {"on": False}

    def hook(bus, direction, msg):
        if seen["on"]:
            frames[bus].append((msg.arbitration_id, bytes(msg.data)))

    cfg = dataclasses.replace(MotorsConfig(), sync_source=sync_source)
    with SimRig(cfg, frame_hook=hook, tolerant=False) as rig:
        t0 = time.monotonic()
        rig.master.bring_up()
        bring_up_s = time.monotonic() - t0
        listener = _SyncListener(can.Bus(interface="virtual", channel=rig.config.buses["arm_long"].channel))
        try:
            out = _drive(rig.master, listener, duration_s, seen)
        finally:
            listener.stop()
        out["bring_up_s"] = bring_up_s
        out["sim_overruns"] = float(rig.sim.overruns)
        _loads(rig.master, frames, out["elapsed_s"], out)
    return out


def out_of_process(duration_s: float, sync_source: str) -> dict[str, float]:
    port = random.randint(40_000, 49_000)
    spec = f"udp_multicast:239.74.163.2@{port},239.74.163.3@{port + 1}"
    twin = subprocess.Popen(
        [sys.executable, "-m", "sim", "--can", spec, "--status-s", "3600"],
        cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )
    cfg = dataclasses.replace(MotorsConfig(), sync_source=sync_source, bring_up_timeout_s=10.0)
    frames: dict = defaultdict(list)
    seen = {"on": False}

    def hook(bus, direction, msg):  # udp_multicast hands every sender its own frames too: count them once
        if seen["on"] and not (direction == "rx" and msg.arbitration_id in (0x000, 0x080, 0x77F)) and not (
            direction == "rx" and 0x200 <= msg.arbitration_id < 0x280
        ):
            frames[bus].append((msg.arbitration_id, bytes(msg.data)))

    buses = open_buses(spec, cfg.buses)
    master = DriveMaster(cfg, buses=buses, frame_hook=hook)
    listener = _SyncListener(can.Bus(interface="udp_multicast", channel="239.74.163.2", port=port))
    try:
        time.sleep(2.0)  # the twin's start-up (pybullet, URDF)
        t0 = time.monotonic()
        master.bring_up()
        bring_up_s = time.monotonic() - t0
        out = _drive(master, listener, duration_s, seen)
        out["bring_up_s"] = bring_up_s
        _loads(master, frames, out["elapsed_s"], out)
    finally:
        listener.stop()
        master.shutdown(timeout_s=0.3)
        for b in buses.values():
            b.shutdown()
        twin.terminate()
        twin.wait(timeout=10)
    return out


def pdo_codecs(n: int = 20_000) -> dict[str, float]:
    """One cycle's PDO work for 18 drives: pack 18 RPDOs, unpack 18 TPDOs. Ours: a precompiled struct per
    layout; canopen: a PdoMap per drive (variables set through ``.raw``, data read back)."""
    import struct

    import canopen

    from onboard.config import MODELS_DIR

    rpdo, tpdo = struct.Struct("<Hi"), struct.Struct("<Hih")
    buf = bytearray(6)
    frame = tpdo.pack(0x0637, 123456, -12)
    t0 = time.perf_counter()
    for _ in range(n):
        for k in range(18):
            rpdo.pack_into(buf, 0, 0x000F, k)
            tpdo.unpack(frame)
    ours = (time.perf_counter() - t0) / n
    od = canopen.objectdictionary.import_od(str(MODELS_DIR / "drives" / "gs402.eds"), 1)
    node = canopen.RemoteNode(1, od)
    rmap, tmap = node.rpdo[1], node.tpdo[1]
    rmap.clear()
    rmap.add_variable(0x6040)
    rmap.add_variable(0x607A)
    tmap.clear()
    tmap.add_variable(0x6041)
    tmap.add_variable(0x6064)
    tmap.add_variable(0x6077)
    cw, tp = rmap[0], rmap[1]
    sw, pos, tq = tmap[0], tmap[1], tmap[2]
    for m in (rmap, tmap):
        m.data = bytearray(sum(v.length for v in m.map) // 8)
    m = max(1, n // 10)
    t0 = time.perf_counter()
    for _ in range(m):
        for k in range(18):
            cw.raw = 0x000F
            tp.raw = k
            bytes(rmap.data)
            tmap.data[:] = frame
            _ = (sw.raw, pos.raw, tq.raw)
    theirs = (time.perf_counter() - t0) / m
    return {"pdo_cycle_struct_us": ours * 1e6, "pdo_cycle_canopen_us": theirs * 1e6}


def main(duration_s: float = 5.0) -> dict[str, float]:
    results: dict[str, float] = {}
    for label, fn, src in (
        ("inproc_loop", in_process, "loop"),
        ("inproc_periodic", in_process, "kernel"),
        ("outproc_loop", out_of_process, "loop"),
        ("outproc_periodic", out_of_process, "kernel"),
    ):
        try:
            r = fn(duration_s, src)
        except Exception as e:  # noqa: BLE001 - one scenario failing is reported, the others still run
            print(f"  {label}: failed: {e!r}")
            results[f"{label}_error"] = 1.0
            continue
        for k, v in r.items():
            results[f"{label}.{k}"] = v
        print(f"  {label:17s}: SYNC |T - 5 ms| median {r['sync_jitter_median_ms']:.2f} ms, p99 "
              f"{r['sync_jitter_p99_ms']:.2f} ms, max period {r['sync_period_max_ms']:.1f} ms; loop jitter p99 "
              f"{r['loop_jitter_p99_ms']:.2f} ms; cycle() median {r['cycle_call_median_us']:.0f} us p99 "
              f"{r['cycle_call_p99_us']:.0f} us; bring-up {r['bring_up_s']:.2f} s; missed TPDO "
              f"{r.get('arm_long_missed_tpdo', 0):.0f}/{r.get('arm_short_base_missed_tpdo', 0):.0f} of "
              f"{r['cycles']:.0f} cycles; faults {r['faults']:.0f}")
        for name in ("arm_long", "arm_short_base"):
            if f"{name}_frames_per_s_observed" in r:
                print(f"      bus {name}: {r[f'{name}_frames_per_s_observed']:.0f} frames/s, load observed "
                      f"{r[f'{name}_load_observed_pct']:.1f} % vs computed worst case "
                      f"{r[f'{name}_load_computed_worst_pct']:.1f} %")
    codec = pdo_codecs()
    results.update(codec)
    print(f"  PDO work per cycle (18 RPDO packs + 18 TPDO unpacks): struct {codec['pdo_cycle_struct_us']:.1f} us, "
          f"canopen PdoMap {codec['pdo_cycle_canopen_us']:.1f} us")
    return results


if __name__ == "__main__":
    main()
