"""CAN motor layer figures: 200 Hz cycle jitter, frames per second per bus, computed vs observed bus load.

Runs the CiA 402 master against the emulated drives (pybullet, 1 kHz) on python-can's virtual bus for a few
seconds with a moving trajectory on every joint. Jitter is the deviation of the cycle start period from
1/cycle_hz. Observed load is the sum of the exact on-wire bit lengths (with the stuff bits each frame really
needs, ``bus_load.exact_frame_bits``) of every frame seen by the master (sent and received) per second over
the bitrate; computed load is the worst-case budget (``bus_load.bus_loads``). The virtual bus has no bit timing,
so "observed" is what these frames would occupy on a real 1 Mbit/s wire.

    PYTHONPATH=. .venv/bin/python -m bench.bench_can
"""

from __future__ import annotations

import math
import time
from collections import defaultdict

import numpy as np

from onboard.motors.bus_load import bus_loads, exact_frame_bits
from sim.rig import SimRig


def main(duration_s: float = 5.0) -> dict[str, float]:
    seen: dict[str, list[tuple[int, bytes]]] = defaultdict(list)
    counting = {"on": False}

    def hook(bus, direction, msg):  # keep the loop cheap: bits are counted after the run
        if counting["on"]:
            seen[bus].append((msg.arbitration_id, bytes(msg.data)))

    out: dict[str, float] = {}
    with SimRig(frame_hook=hook) as rig:
        t0 = time.monotonic()
        fb0 = rig.master.bring_up()
        out["bring_up_s"] = time.monotonic() - t0
        csv = np.array([rig.config.nodes[j].mode == "csv" for j in rig.master.joint_names])
        q0 = fb0.positions.copy()
        grip = np.array(["gripper" in j for j in rig.master.joint_names])
        w = 2 * math.pi * 0.25

        def targets(t, fb):
            q = q0 + np.where(csv, 0.0, np.where(grip, 0.01 * (1 - math.cos(w * t)), 0.2 * math.sin(w * t)))
            return q, np.where(csv, 3.0, 0.0)

        rig.run(0.2, targets)
        rig.cycle_starts_s.clear()
        counting["on"] = True
        cycle_cost: list[float] = []
        t_start = time.monotonic()
        fb = rig.run(duration_s, targets)
        elapsed = time.monotonic() - t_start
        counting["on"] = False
        starts = np.array(rig.cycle_starts_s)
        periods = np.diff(starts)
        dev = np.abs(periods - rig.period_s)
        # cost of one cycle() call, measured on its own for 200 calls
        for _ in range(200):
            a = time.perf_counter()
            rig.master.cycle()
            cycle_cost.append(time.perf_counter() - a)
            time.sleep(rig.period_s)
        computed = bus_loads(rig.config)
        out.update({
            "cycle_hz": rig.config.cycle_hz,
            "cycles": float(len(starts)),
            "period_median_ms": float(np.median(periods) * 1e3),
            "jitter_median_ms": float(np.median(dev) * 1e3),
            "jitter_p99_ms": float(np.percentile(dev, 99) * 1e3),
            "cycle_call_median_us": float(np.median(cycle_cost) * 1e6),
            "cycle_call_p99_us": float(np.percentile(cycle_cost, 99) * 1e6),
            "sim_overruns": float(rig.sim.overruns),
            "faults": float(len(fb.faults)),
        })
        fault_text = [str(f) for f in fb.faults]
        for name, load in computed.items():
            frames = seen[name]
            bits = sum(exact_frame_bits(cob, data) for cob, data in frames)
            out[f"{name}_frames_per_s_observed"] = len(frames) / elapsed
            out[f"{name}_frames_per_s_computed"] = load.frames_per_s
            out[f"{name}_load_observed_pct"] = 100 * bits / elapsed / load.bitrate
            out[f"{name}_load_computed_worst_pct"] = 100 * load.load
        for name, c in rig.master.counters.items():
            out[f"{name}_missed_tpdo"] = float(c.missed_tpdo)
            out[f"{name}_out_of_order"] = float(c.out_of_order)
    print(f"CAN master at {out['cycle_hz']:.0f} Hz over {duration_s:.1f} s ({out['cycles']:.0f} cycles), "
          f"bring-up {out['bring_up_s'] * 1e3:.0f} ms, faults {out['faults']:.0f} {fault_text}")
    print(f"  cycle period median {out['period_median_ms']:.3f} ms; |period - 5 ms| median "
          f"{out['jitter_median_ms']:.3f} ms, p99 {out['jitter_p99_ms']:.3f} ms")
    print(f"  cycle() call median {out['cycle_call_median_us']:.0f} us, p99 {out['cycle_call_p99_us']:.0f} us; "
          f"sim overruns {out['sim_overruns']:.0f}")
    for name in computed:
        print(f"  bus {name}: {out[f'{name}_frames_per_s_observed']:.0f} frames/s observed "
              f"({out[f'{name}_frames_per_s_computed']:.0f} scheduled), load observed "
              f"{out[f'{name}_load_observed_pct']:.1f} % vs computed worst case "
              f"{out[f'{name}_load_computed_worst_pct']:.1f} %; missed TPDO {out[f'{name}_missed_tpdo']:.0f}, "
              f"out of order {out[f'{name}_out_of_order']:.0f}")
    return out


if __name__ == "__main__":
    main()
