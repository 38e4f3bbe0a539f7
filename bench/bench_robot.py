"""Another robot's figures (issue 15): pairs, the distance query and the supervisor's tick on a description given
by its configuration file (default: Baxter as published, ``models/baxter/robot.toml``), beside ours in the same
run as the baseline.

Per robot: collision objects and watched pairs; FK alone; the exact closest pair of every arm (robot + ground,
what the supervisor's measure computes); one full tick (teleop + every supervisor stage) in free motion
(Cartesian push, nothing near) and in contact (the arm held at its wall). Medians and p99 in microseconds.
Run: ``./run bench robot`` (``python -m bench.bench_robot [CONFIG]``).
"""

from __future__ import annotations

import dataclasses
import sys

import numpy as np

from bench.stats import print_row, summary_us, time_calls
from onboard.config import REPO_ROOT
from onboard.model.description import RobotDescription
from onboard.model.presets import Presets
from onboard.model.robot_model import RobotModel
from onboard.safety.supervisor import Supervisor
from onboard.service.config import load_config
from onboard.teleop.config import TeleopConfig
from onboard.teleop.controller import TeleopController
from onboard.teleop.operator_input import OperatorInput

DT = 0.005


def _load(config: str | None):
    cfg = load_config(config)
    urdf, srdf = cfg.model.path(cfg.model.urdf), cfg.model.path(cfg.model.srdf)
    m = RobotModel(urdf, srdf, description=RobotDescription.load(urdf, srdf, cfg.robot))
    return cfg, m, Presets(m, cfg.model.path(cfg.model.presets))


def _tick_scene(cfg, m, presets, n: int, wall_x: float | None, dt: float = DT) -> np.ndarray:
    """Ticks of a Cartesian push of the first arm from its first preset; with ``wall_x`` its box's front face
    is put that far ahead of the start, so the pushed tool is held at the wall (contact, after 1 s of
    pushing)."""
    arm = m.arms[0]
    names = {a: presets.names(a)[0] for a in m.arms}
    q0 = presets.full_configuration(names)
    safety = cfg.safety
    if wall_x is not None:
        m.forward(q0)
        d = m.description.arm(arm)
        x0 = float(m.data.oMf[m.frame_ids[d.base_frame]].actInv(m.data.oMf[m.frame_ids[d.tool_frame]].translation)[0])
        lo, hi = safety.wall_box(arm)
        if arm in safety.arm_walls:
            box = dataclasses.replace(safety.arm_walls[arm], upper_m=(x0 + wall_x, hi[1], hi[2]))
            safety = dataclasses.replace(safety, arm_walls={**safety.arm_walls, arm: box})
        else:
            safety = dataclasses.replace(safety, **{f"{arm}_wall_upper_m": (x0 + wall_x, hi[1], hi[2])})
    sup = Supervisor(m, safety, dt)
    tel = TeleopController(m, presets, dataclasses.replace(TeleopConfig(), initial_arm=arm), dt)
    sup.seed(q0)
    sup.operator.arm(255, OperatorInput(stamp_s=0.0))
    state = {"t": 0.0, "seq": 0}

    def tick() -> None:
        state["t"] += dt
        state["seq"] += 1
        inp = OperatorInput(stamp_s=state["t"], x=0.5 if state["seq"] > 3 else 0.0,
                            held=frozenset({"deadman"}) if state["seq"] > 1 else frozenset(), seq=state["seq"])
        sup.tick(tel.step(inp, sup.q_setpoint), inp, state["t"], 0.1)

    for _ in range(round(1.0 / dt) if wall_x is not None else 20):   # contact: pushed against the wall first
        tick()
    return time_calls(tick, n, warmup=0)


def _coherence_ab(m, q0: np.ndarray, n: int) -> dict:
    """The compiled measure (watch 0.1 m) along a seeded joint path of 2 mrad steps from ``q0``, with the
    temporal-coherence bound off and on (``CompiledMeasure.set_coherence``; the same calls alternate, A/B in one
    run): medians and exact GJK calls per configuration."""
    from onboard.safety.self_collision import compiled_measure

    cm = compiled_measure(m)
    if cm is None:
        return {}
    rng = np.random.default_rng(3)
    qs = [q0]
    for _ in range(n):
        qs.append(m.apply_mimic(np.clip(qs[-1] + rng.normal(0.0, 0.002, m.nq), m.lower, m.upper)))
    out = {}
    for on in (False, True):
        cm.set_coherence(on)
        cm.measure_arrays(qs[0], 0.1)
        it = iter(qs[1:])
        e0 = cm.check.exact_queries()
        out[f"measure_coherence_{'on' if on else 'off'}"] = summary_us(
            time_calls(lambda it=it: cm.measure_arrays(next(it), 0.1), n, warmup=0))
        out[f"exact_calls_coherence_{'on' if on else 'off'}"] = (cm.check.exact_queries() - e0) / n
    cm.set_coherence(True)
    return out


def one(name: str, config: str | None, n: int) -> dict:
    cfg, m, presets = _load(config)
    q = presets.full_configuration({a: presets.names(a)[0] for a in m.arms})
    rng = np.random.default_rng(1)
    qs = [m.random_q(rng) for _ in range(64)]
    it = iter(range(10**9))
    res: dict = {"objects": len(m.geom.geometryObjects), "pairs": len(m.geom.collisionPairs),
                 "watched_pairs": {a: len(m.group_pairs[a]) for a in m.arms},
                 "meshes": len(m.mesh_covers)}
    print(f"{name}: {res['objects']} collision objects, {res['pairs']} pairs ({res['watched_pairs']}), "
          f"{res['meshes']} mesh covers")
    res["fk"] = summary_us(time_calls(lambda: m.forward(q), n))
    res["closest_all_arms"] = summary_us(time_calls(
        lambda: [m.min_distance(qs[next(it) % 64], a, ground=g) for a in m.arms for g in (False, True)], n))
    res.update(_coherence_ab(m, q, n))
    res["tick_free"] = summary_us(_tick_scene(cfg, m, presets, n, None))
    res["tick_contact"] = summary_us(_tick_scene(cfg, m, presets, n, 0.05))
    for k in ("fk", "closest_all_arms", "measure_coherence_off", "measure_coherence_on", "tick_free", "tick_contact"):
        if k in res:
            extra = f"{res[k.replace('measure', 'exact_calls')]:.1f} GJK calls" if k.startswith("measure") else ""
            print_row(f"{name} {k}", res[k], extra)
    return res


def main(config: str | None = None, n: int = 1000) -> dict:
    other = config or str(REPO_ROOT / "models/baxter/robot.toml")
    out = {"ours": one("ours", None, n), "other": one(other, other, n), "other_config": other}
    for k in ("closest_all_arms", "tick_free", "tick_contact"):
        r = out["other"][k]["median_us"] / out["ours"][k]["median_us"]
        out[f"ratio_{k}"] = r
        print(f"  {k}: other / ours = {r:.2f} (medians)")
    return out


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else None)
