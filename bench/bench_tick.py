"""One full control tick (issue 3): teleop step + every supervisor stage (watchdog, deadman, e-stop, walls,
direction-aware self-collision of both arms over all pairs plus ground, joint gate, final exact
check).

Two scenes at 1 kHz: free motion (Cartesian push, nothing near) and a contact scene (the long arm held at the
short arm, every tick limited, with the final-check fall-back). Baselines in the same run: FK alone and
the exact all-pairs distance of both arms (robot + ground), to give the ratio.
Run: ``python -m bench.bench_tick``. Another robot (``./run bench --config FILE tick``): its first arm pushed
from its first preset (free motion) and held at its wall moved 5 cm ahead of the tool (contact), as
``bench_robot.py`` does, at the same 1 ms.
"""

from __future__ import annotations

import time

import numpy as np
import pinocchio as pin

from bench.robots import load
from bench.stats import print_row, summary_us, time_calls
from onboard.model import RobotModel
from onboard.model.collision_check import CompiledMeasure
from onboard.model.native.build import load_kernel
from onboard.model.presets import Presets
from onboard.safety.config import SafetyConfig
from onboard.safety.self_collision import SelfCollision
from onboard.safety.supervisor import Supervisor
from onboard.teleop.config import TeleopConfig
from onboard.teleop.controller import TeleopController
from onboard.teleop.operator_input import OperatorInput


def _scene(model: RobotModel, presets: Presets, warm_ticks: int, x: float, n: int) -> np.ndarray:
    dt = 0.001
    sup = Supervisor(model, SafetyConfig(), dt)
    tel = TeleopController(model, presets, TeleopConfig(), dt)
    sup.seed(presets.configuration("folded", "folded"))
    sup.operator.arm(255, OperatorInput(stamp_s=0.0))
    state = {"t": 0.0, "seq": 0}

    def tick() -> None:
        state["t"] += dt
        state["seq"] += 1
        inp = OperatorInput(stamp_s=state["t"], x=x if state["seq"] > 3 else 0.0,
                            held=frozenset({"deadman"}) if state["seq"] > 1 else frozenset(),
                            seq=state["seq"])
        sup.tick(tel.step(inp, sup.q_setpoint), inp, state["t"], 0.1)

    for _ in range(warm_ticks):
        tick()
    return time_calls(tick, n, warmup=0)


def main(n: int = 3000, config: str | None = None) -> dict:
    t0 = time.perf_counter()
    robot = load(config)
    model, presets, q = robot.model, robot.presets, robot.start
    res = {}
    res["baseline_fk"] = summary_us(time_calls(lambda: model.forward(q), n))

    # two configurations 1 mrad apart, alternated: each call sees a new q, as the supervisor does (the model
    # caches its sphere bounds per q, so repeating one q would hide their cost)
    qs = [q, q + 1e-3]
    it = iter(range(10**9))

    def distances() -> None:
        qq = qs[next(it) % 2]
        for arm in model.arms:
            model.min_distance(qq, arm)
            model.min_distance(qq, arm, ground=True)

    res["baseline_all_pair_distances_both_arms"] = summary_us(time_calls(distances, n))
    # the supervisor's collision measure of one configuration: the Python path (SelfCollision.measure, plus the
    # gradient of every watched pair) against the compiled one (one vk_measure call, gradients included)
    cfg = robot.safety
    sc = SelfCollision(model, cfg, 0.005, compiled=False)

    def measure_python() -> None:
        qq = qs[next(it) % 2]
        meas = sc.measure(qq)
        model.forward(qq)
        pin.computeJointJacobians(model.model, model.data)
        cache: dict = {}
        for r in meas.near.values():
            sc.gradient(r, cache)

    res["collision_measure_python"] = summary_us(time_calls(measure_python, n))
    if load_kernel() is not None:
        cm = CompiledMeasure(model)
        res["collision_measure_compiled"] = summary_us(
            time_calls(lambda: cm.measure_arrays(qs[next(it) % 2], cfg.collision_watch_m), n))
        sc_c = SelfCollision(model, cfg, 0.005, compiled=True)
        res["collision_measure_compiled_as_results"] = summary_us(time_calls(lambda: sc_c.measure(qs[next(it) % 2]), n))
    if robot.ours:
        res["tick_free_motion"] = summary_us(_scene(model, presets, 50, 0.6, n))
        # long arm held at the short arm after 3.5 s of pushing
        res["tick_in_contact"] = summary_us(_scene(model, presets, 3500, 1.0, n))
    else:
        from bench.bench_robot import _tick_scene

        res["tick_free_motion"] = summary_us(_tick_scene(robot.config, model, presets, n, None, dt=0.001))
        res["tick_in_contact"] = summary_us(_tick_scene(robot.config, model, presets, n, 0.05, dt=0.001))
    print(f"one full tick on {robot.name}: teleop + supervisor (every arm, all pairs, final exact check), "
          "dt = 1 ms")
    for k, v in res.items():
        extra = ""
        if k.startswith("tick"):
            ratio = v["median_us"] / res["baseline_all_pair_distances_both_arms"]["median_us"]
            extra = f"= {ratio:.2f} x distances"
        elif k.startswith("collision_measure_compiled"):
            extra = f"= {v['median_us'] / res['collision_measure_python']['median_us']:.2f} x the Python path"
        print_row(k, v, extra)
    res["target_p99_us"] = 500.0
    res["wall_s"] = time.perf_counter() - t0
    return res


if __name__ == "__main__":
    main()
