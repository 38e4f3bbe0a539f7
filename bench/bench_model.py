"""Model figures (issue 2): FK of all frames; FK + minimum distance of one arm against the rest; both arms.
Planner validity (issue 14 item 3): one yes/no check of both arms, every SRDF-enabled pair with the thresholds
as margins (0.05 m robot, 0.03 m ground), walls included, by each implementation measured, with the code at
commit 361dfbc as the A/B baseline (its ``StateValidity.is_clear``, run from a ``git archive`` snapshot in a
subprocess on the same configurations).

Run: ``./run bench model`` (or ``python -m bench.bench_model``); another robot:
``./run bench --config models/baxter/robot.toml model`` (its first arm's figures, every arm's for "all arms"; no
A/B baseline: the old code knew only ours).
"""

from __future__ import annotations

import itertools

import numpy as np

from bench.robots import BenchRobot, load
from bench.stats import print_row, summary_us, time_calls


def main(n: int = 3000, config: str | None = None) -> dict:
    robot = load(config)
    model = robot.model
    arm0 = model.arms[0]
    rng = np.random.default_rng(0)
    qs = [model.random_q(rng) for _ in range(64)]
    it = iter(range(10**9))

    def q() -> np.ndarray:
        return qs[next(it) % len(qs)]

    res = {}
    res["fk_all_frames"] = summary_us(time_calls(lambda: model.forward(q()), n))
    res[f"fk_min_distance_{arm0}_vs_robot"] = summary_us(time_calls(lambda: model.min_distance(q(), arm0), n))
    res[f"fk_min_distance_{arm0}_vs_ground"] = summary_us(
        time_calls(lambda: model.min_distance(q(), arm0, ground=True), n))

    def both() -> None:
        qq = q()
        for arm in model.arms:
            model.min_distance(qq, arm)
            model.min_distance(qq, arm, ground=True)

    res["fk_min_distance_both_arms_all_pairs"] = summary_us(time_calls(both, n))   # every arm
    pairs = {a: len(model.group_pairs[a]) for a in model.arms}
    print(f"model {robot.name} (pairs checked per arm: {pairs}; baseline = FK alone)")
    base = res["fk_all_frames"]["median_us"]
    for k, v in res.items():
        print_row(k, v, f"x{v['median_us'] / base:6.1f} FK")
    res["pairs_per_arm"] = pairs
    res["validity"] = validity(robot, n)
    return res


BASELINE = "361dfbc"
_BASELINE_SCRIPT = r"""
import json, sys, time
import numpy as np
from onboard.model import RobotModel
from onboard.planning.validity import StateValidity
from onboard.safety.config import SafetyConfig
from onboard.safety.walls import Walls
qs = np.load(sys.argv[1])
m = RobotModel(); s = SafetyConfig()
v = StateValidity(m, s.threshold_m, s.ground_threshold_m, Walls(m, s, 0.005))
for q in qs[:50]:
    v.is_clear(q)
out = []
for q in qs:
    t0 = time.perf_counter_ns(); v.is_clear(q); out.append((time.perf_counter_ns() - t0) / 1e3)
print(json.dumps(out))
"""


def _baseline_us(qs: list[np.ndarray]) -> np.ndarray | None:
    import json
    import os
    import subprocess
    import sys
    import tempfile
    from pathlib import Path

    from bench.bench_planner import snapshot

    root = snapshot(BASELINE)
    if root is None:
        return None
    with tempfile.TemporaryDirectory() as d:
        f = Path(d) / "q.npy"
        np.save(f, np.array(qs))
        r = subprocess.run([sys.executable, "-c", _BASELINE_SCRIPT, str(f)], cwd=str(root), capture_output=True,
                           text=True, env=dict(os.environ, PYTHONPATH=str(root)))
    if r.returncode != 0:
        print(f"  ({BASELINE} baseline failed: {r.stderr[-300:]})")
        return None
    return np.array(json.loads(r.stdout.strip().splitlines()[-1]))


def _ompl_callback(fc, dim: int):
    """The validity callback of ``rrt_connect.py`` (fills the kernel's buffer from the OMPL state)."""
    buf, raw, rd = fc.buffer, fc.raw, range(dim)

    def callback(s) -> bool:
        for i in rd:
            buf[i] = s[i]
        return raw()

    return callback


def validity(rb: BenchRobot, n: int) -> dict:
    """Each validity implementation on the same seeded configurations inside the walls (valid ones: every
    pair is looked at, the worst case) and on uniform random ones (what a search mostly sees)."""
    import pinocchio as pin

    from onboard.model.collision_check import CompiledClearanceCheck, PythonClearanceCheck, planner_pairs
    from onboard.model.native.build import load_kernel
    from onboard.planning.rrt_connect import ob
    from onboard.safety.walls import Walls

    model = rb.model

    s = rb.safety
    thr, gthr = s.threshold_m, s.ground_threshold_m
    walls = Walls(model, s, 0.005)
    base = rb.start
    idx = model.planning_q_indices
    rng = np.random.default_rng(14)
    exact_ok = []
    uniform = []
    while len(exact_ok) < 300 or len(uniform) < 1000:
        q = base.copy()
        q[idx] = rng.uniform(model.lower[idx], model.upper[idx])
        if len(uniform) < 1000:
            uniform.append(q)
        r, g = model.min_distance_all(q)
        model.forward(q)
        if r.distance_m >= thr and g.distance_m >= gthr and np.max(walls.excess(walls.positions())) <= 0.0:
            exact_ok.append(q)
    valid = exact_ok[:300]
    sets = {"valid": valid, "uniform": uniform}

    def per_state(fn, qs) -> np.ndarray:
        it = itertools.cycle(qs)
        return time_calls(lambda: fn(next(it)), max(n, len(qs)), warmup=50)

    impls = {}
    py = PythonClearanceCheck(model, walls).use(thr, gthr)
    impls["python_fallback (RobotModel.is_clear + Walls)"] = py.check
    # broad phase with security margins (pinocchio's manager, as in shared/MEASURED.md); walls added in Python
    robot, ground = planner_pairs(model)
    gd = model._masked_data(robot.tolist() + ground.tolist())
    for k in robot:
        gd.collisionRequests[int(k)].security_margin = thr
    for k in ground:
        gd.collisionRequests[int(k)].security_margin = gthr
    mgr = pin.BroadPhaseManager_DynamicAABBTreeCollisionManager(model.model, model.geom, gd)
    data = model.model.createData()

    def broad(q):
        if pin.computeCollisions(model.model, data, mgr, q, True):
            return False
        pin.updateFramePlacements(model.model, data)
        return True

    impls["broad_phase (DynamicAABBTree, security_margin; no walls)"] = broad
    compiled = None
    if load_kernel() is not None:
        compiled = CompiledClearanceCheck(model, walls).use(thr, gthr)
        impls["compiled kernel (collision_check.py), Python call"] = compiled.check
    res: dict = {}
    print(f"validity, every arm, {len(robot) + len(ground)} pairs, margins {thr} / {gthr} m, walls "
          f"{[f for _, f in walls.frames]} (baseline = {BASELINE}'s StateValidity.is_clear, same states)")
    base_us = {k: _baseline_us(v) if rb.ours else None for k, v in sets.items()}
    for name, qs in sets.items():
        b = base_us[name]
        if b is not None:
            res[f"{name}:{BASELINE} StateValidity.is_clear"] = summary_us(b)
            print_row(f"[{name}] {BASELINE} StateValidity.is_clear", summary_us(b))
        for label, fn in impls.items():
            st = summary_us(per_state(fn, qs))
            res[f"{name}:{label}"] = st
            ratio = f"x{np.median(b) / st['median_us']:5.1f} vs {BASELINE}" if b is not None else ""
            print_row(f"[{name}] {label}"[:52], st, ratio)
        if compiled is not None:
            # as OMPL calls it: the callback of rrt_connect.py reading an OMPL state into the kernel's buffer
            fc = compiled.for_free_joints(base, idx)
            space = ob.RealVectorStateSpace(len(idx))
            states = []
            for q in qs:
                st_ = space.allocState()
                for i, v in enumerate(q[idx]):
                    st_[i] = float(v)
                states.append(st_)
            st = summary_us(per_state(_ompl_callback(fc, len(idx)), states))
            res[f"{name}:compiled kernel, OMPL callback"] = st
            ratio = f"x{np.median(b) / st['median_us']:5.1f} vs {BASELINE}" if b is not None else ""
            print_row(f"[{name}] compiled kernel, as OMPL's callback", st, ratio)
            del states, space
    # correctness of the broad phase against the exact distances (why it is not used)
    missed = 0
    for q in uniform:
        r, g = model.min_distance_all(q)
        if broad(q) and not (r.distance_m >= thr and g.distance_m >= gthr):
            missed += 1
    res["broad_phase_called_valid_but_exact_invalid"] = missed
    print(f"  broad phase: {missed} of {len(uniform)} uniform configurations called valid that the exact "
          "distances call invalid (its AABBs are not grown by the margin)")
    return res


if __name__ == "__main__":
    main()
