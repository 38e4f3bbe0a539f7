"""Configuration-switch planner figures (issues 4 and 14), each with an A/B ratio against the code at commit
361dfbc (run in the same process tree from a ``git archive`` snapshot, on the same queries).

Blocks:

1. **Thresholds only**: a fixed seeded set of queries, half preset <-> random safe and half random safe <->
   random safe (both arms, valid start and goal), planned with the default PlannerConfig and its 2 s budget
   (the roadmap is not used: this is the search itself).
2. **Planner choice**: the first ``n_compare`` of those queries with each OMPL planner of
   ``rrt_connect.PLANNERS`` (same queries, same validity).
3. **Inside the walls, as the service plans**: starts are configurations an operator reached: random teleop
   sessions (``TeleopController`` -> ``Supervisor``, Cartesian sticks on a random arm, joint mode toward a
   preset) from every preset pair; goals are every preset pair (by name) and random reachable configurations
   (``SwitchRequest(random_seed=...)``), planned by a ``SwitchPlanner`` with the supervisor's walls and its
   roadmap (built or loaded from the cache first; its build time is printed).
4. **Unreachable goals**: the same starts to random safe configurations drawn without the reachability
   filter (how the old code drew them): how many are refused as not connected, how long that takes, the
   reasons given, and what the old code did with them.

Printed per block: success rate within the budget, median / p95 of the search and of the whole request
(checks + search + dense re-validation + timing), path length, and the number of returned paths that fail
an independent exact dense re-check at 0.5 deg or do not start at the start and end at the goal (must be 0).

    python -m bench.bench_planner            # 500 + 300 queries, about 10 minutes on 2 cores
    python -m bench.bench_planner 40 40 10   # quick: thresholds, walls, planner comparison
    ./run bench --config models/baxter/robot.toml planner   # another robot (every arm; no A/B baseline)
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

import numpy as np

from bench.robots import BenchRobot, load
from onboard.planning import PlannerConfig, PlanningError, SwitchPlanner, SwitchRequest
from onboard.planning.dense_validation import validate_dense
from onboard.planning.errors import GoalNotConnectedError
from onboard.planning.random_configuration import random_safe_configuration
from onboard.planning.rrt_connect import PLANNERS
from onboard.planning.validity import StateValidity

SEED = 20261212
BASELINE = "361dfbc"
REPO = Path(__file__).resolve().parents[1]


# ---------------------------------------------------------------------- query sets
def queries(robot: BenchRobot, planner: SwitchPlanner, n: int) -> list[tuple]:
    model, presets = robot.model, robot.presets
    rng = np.random.default_rng(SEED)
    names = robot.preset_combinations()
    base = robot.start
    out = []
    for k in range(n):
        if k % 2 == 0:  # preset <-> random, alternating direction
            p = presets.full_configuration(names[(k // 2) % len(names)])
            r = random_safe_configuration(model, planner.validity, rng, base)
            out.append(("preset-random", p, r) if (k // 2) % 2 == 0 else ("random-preset", r, p))
        else:
            a = random_safe_configuration(model, planner.validity, rng, base)
            b = random_safe_configuration(model, planner.validity, rng, base)
            out.append(("random-random", a, b))
    return out


def teleop_states(robot: BenchRobot, safety, n_states: int, seed: int = SEED,
                  dt_s: float = 0.01, snapshot_s: float = 1.0, session_s: float = 6.0) -> list[np.ndarray]:
    """Configurations an operator reaches: teleop sessions under the supervisor from every preset pair,
    a snapshot of the supervised setpoint every ``snapshot_s`` (at rest: deadman released first)."""
    from onboard.safety.supervisor import Supervisor
    from onboard.teleop.config import TeleopConfig
    from onboard.teleop.controller import TeleopController
    from onboard.teleop.operator_input import OperatorInput

    model, presets = robot.model, robot.presets
    rng = np.random.default_rng(seed)
    pairs = robot.preset_combinations()
    out: list[np.ndarray] = []
    session = 0
    while len(out) < n_states:
        start = presets.full_configuration(pairs[session % len(pairs)])
        session += 1
        sup = Supervisor(model, safety, dt_s)
        tel = TeleopController(model, presets, dataclasses.replace(TeleopConfig(), initial_arm=model.arms[0]),
                               dt_s)
        sup.seed(start)
        t, seq = 0.0, 0

        def tick(held=frozenset(), pressed=frozenset(), sup=sup, tel=tel, **axes):
            nonlocal t, seq
            t += dt_s
            seq += 1
            inp = OperatorInput(stamp_s=t, held=frozenset(held), pressed=frozenset(pressed), seq=seq, **axes)
            return sup.tick(tel.step(inp, sup.q_setpoint), inp, t, 0.1)

        if not sup.operator.arm(255, OperatorInput(stamp_s=t, seq=0)).ok:
            raise RuntimeError("the supervisor refused arming in the teleop session")
        tick()
        elapsed = 0.0
        while elapsed < session_s and len(out) < n_states:
            # one stroke: a random arm and mode, random sticks (Cartesian) or a preset button (joint mode)
            pressed = {"select_other_arm"} if rng.random() < 0.5 else set()
            mode = "mode_joint" if rng.random() < 0.25 else "mode_cartesian"
            tick(pressed=pressed | {mode})
            for _ in range(20):   # mode/arm switches wait for rest
                tick()
            axes = dict(zip("xyzr", rng.uniform(-1.0, 1.0, 4).tolist(), strict=True))
            held = {"deadman"} | ({rng.choice(["preset_folded", "preset_extended"])} if mode == "mode_joint" else set())
            for _ in range(int(snapshot_s / dt_s)):
                tick(held=held, **axes)
            for _ in range(30):   # release: the supervisor brings the arms to rest
                tick()
            elapsed += snapshot_s
            out.append(np.array(sup.q_setpoint, dtype=float))
    return out


def walled_queries(robot: BenchRobot, states: list[np.ndarray], seed: int = SEED
                   ) -> list[tuple[str, np.ndarray, dict]]:
    """Each reached state to a preset combination (cycling) or, every other one, a seeded random reachable
    one."""
    pairs = robot.preset_combinations()
    out = []
    for k, q in enumerate(states):
        if k % 2 == 0:
            out.append(("to-preset", q, {"presets": pairs[(k // 2) % len(pairs)]}))
        else:
            out.append(("to-random-reachable", q, {"random_seed": seed + k}))
    return out


# ---------------------------------------------------------------------- running
def _stats(xs: list[float]) -> dict:
    if not xs:
        return {"median": math.nan, "p95": math.nan, "max": math.nan}
    return {"median": float(np.median(xs)), "p95": float(np.percentile(xs, 95)), "max": float(np.max(xs))}


def run_block(planner: SwitchPlanner, items: list[tuple[str, np.ndarray, dict]]) -> dict:
    """Plan every (kind, start, request kwargs); figures plus the resolved goals (for the baseline)."""
    m = planner.model
    search_ms, total_ms, lengths, goals, methods = [], [], [], [], Counter()
    failures: Counter = Counter()
    refused_ms, reasons = [], Counter()
    recheck_failures = 0
    for _kind, start, req in items:
        t0 = time.perf_counter()
        try:
            path = planner.plan(start, SwitchRequest(**req))
        except GoalNotConnectedError as e:
            refused_ms.append(1e3 * (time.perf_counter() - t0))
            r = e.reason
            reasons[f"{'+'.join(r.arms) or '?'}: {r.blocker.describe() if r.blocker else '?'}"
                    + (f", separated by {r.joint}" if r.joint else "")] += 1
            goals.append(None)
            continue
        except PlanningError as e:
            failures[type(e).__name__] += 1
            goals.append(None)
            continue
        goals.append(path.goal)
        search_ms.append(1e3 * path.search_time_s)
        total_ms.append(1e3 * path.total_time_s)
        lengths.append(path.length_rad)
        methods[path.method] += 1
        oracle = StateValidity(m, path.threshold_m, path.ground_threshold_m, planner.validity.walls,
                               check=planner.validity.check)
        joins = np.allclose(path.waypoints[0], start, atol=1e-9) and np.allclose(path.waypoints[-1], path.goal,
                                                                                  atol=1e-9)
        if not joins or not validate_dense(oracle, path.waypoints, math.radians(0.5)).ok:   # exact distances
            recheck_failures += 1
    n = len(items)
    return {
        "n_queries": n,
        "success_rate": len(total_ms) / n if n else math.nan,
        "search_ms": _stats(search_ms),
        "total_ms": _stats(total_ms),
        "path_length_rad_median": float(np.median(lengths)) if lengths else math.nan,
        "methods": dict(methods),
        "dense_recheck_failures": recheck_failures,
        "failures": dict(failures),
        "refused_not_connected": len(refused_ms),
        "refused_ms": _stats(refused_ms),
        "reasons": dict(reasons.most_common(5)),
        "_goals": goals,
    }


def print_block(title: str, res: dict, base: dict | None = None) -> None:
    def ratio(key: str, sub: str = "median") -> str:
        if not base or "error" in base:
            return ""
        b, a = base[key][sub] if sub else base[key], res[key][sub] if sub else res[key]
        return f"   (A/B {BASELINE}: {b:.1f} -> x{b / a:.1f} faster)" if a and b and a == a and b == b else ""

    n = res["n_queries"]
    ok = round(res["success_rate"] * n)
    print(title)
    line = f"  success within budget        {100 * res['success_rate']:.1f} %  ({ok}/{n})"
    if base and "error" not in base:
        line += f"   ({BASELINE}: {100 * base['success_rate']:.1f} %)"
    print(line)
    s, t = res["search_ms"], res["total_ms"]
    print(f"  search median {s['median']:.1f} ms  p95 {s['p95']:.1f} ms" + ratio("search_ms"))
    print(f"  whole request median {t['median']:.1f} ms  p95 {t['p95']:.1f} ms  max {t['max']:.1f} ms"
          + ratio("total_ms") + (ratio("total_ms", "p95").replace("(A/B", "(p95 A/B") if base else ""))
    print(f"  path length median {res['path_length_rad_median']:.2f} rad; found by {res['methods']}")
    print(f"  dense re-check failures      {res['dense_recheck_failures']} (must be 0)")
    if res["refused_not_connected"]:
        r = res["refused_ms"]
        print(f"  refused as not connected     {res['refused_not_connected']}: answered in median "
              f"{r['median']:.0f} ms, max {r['max']:.0f} ms; reasons {res['reasons']}")
    if res["failures"]:
        print(f"  other failures               {res['failures']}")
    if base and "error" in base:
        print(f"  ({BASELINE} baseline failed: {base['error'][:300]})")


# ---------------------------------------------------------------------- the baseline (old code)
_BASELINE_SCRIPT = r"""
import json, math, sys, time
import numpy as np
from onboard.model import Presets, RobotModel
from onboard.planning import PlannerConfig, PlanningError, SwitchPlanner, SwitchRequest
from onboard.safety.config import SafetyConfig
z = np.load(sys.argv[1])
walls = bool(int(sys.argv[2]))
m = RobotModel(); p = Presets(m); s = SafetyConfig()
pl = (SwitchPlanner(m, p, PlannerConfig(), s.threshold_m, s.ground_threshold_m, s) if walls
      else SwitchPlanner(m, p, PlannerConfig()))
search, total, ok = [], [], 0
for a, b in zip(z["starts"], z["goals"]):
    t0 = time.perf_counter()
    try:
        path = pl.plan(a, SwitchRequest(goal_q=b))
    except PlanningError:
        total.append(None); search.append(None)
        continue
    ok += 1
    search.append(1e3 * path.search_time_s); total.append(1e3 * path.total_time_s)
print(json.dumps({"search": search, "total": total}))
"""


def snapshot(commit: str = BASELINE) -> Path | None:
    """``git archive`` of the old code (onboard, models) into a temporary folder."""
    dest = Path(tempfile.gettempdir()) / f"dualarm-ab-{commit}"
    if (dest / "onboard").exists():
        return dest
    dest.mkdir(parents=True, exist_ok=True)
    try:
        archive = subprocess.run(["git", "-C", str(REPO), "archive", commit, "onboard", "models"],
                                 capture_output=True, check=True).stdout
        subprocess.run(["tar", "-x", "-C", str(dest)], input=archive, check=True)
    except (OSError, subprocess.CalledProcessError):
        return None
    return dest


def baseline(starts: list[np.ndarray], goals: list[np.ndarray], walls: bool) -> dict:
    """The old code's figures on the same (start, goal) pairs, in a subprocess."""
    root = snapshot()
    if root is None:
        return {"error": f"cannot extract {BASELINE} (not a git checkout?)"}
    with tempfile.TemporaryDirectory() as d:
        f = Path(d) / "q.npz"
        np.savez(f, starts=np.array(starts), goals=np.array(goals))
        env = dict(os.environ, PYTHONPATH=str(root))
        r = subprocess.run([sys.executable, "-c", _BASELINE_SCRIPT, str(f), str(int(walls))], cwd=str(root),
                           env=env, capture_output=True, text=True)
    if r.returncode != 0:
        return {"error": r.stderr[-1000:]}
    out = json.loads(r.stdout.strip().splitlines()[-1])
    s = [x for x in out["search"] if x is not None]
    t = [x for x in out["total"] if x is not None]
    return {"success_rate": len(t) / max(1, len(out["total"])), "search_ms": _stats(s), "total_ms": _stats(t),
            "per_query_total_ms": out["total"]}


# ---------------------------------------------------------------------- main
def main(n_queries: int = 500, n_walls: int = 300, n_compare: int = 100, ab: bool = True,
         config: str | None = None) -> dict:
    robot = load(config)
    model, presets = robot.model, robot.presets
    ab = ab and robot.ours          # the old code knew only our robot
    config = PlannerConfig()
    res: dict = {}

    # 1. thresholds only
    planner = SwitchPlanner(model, presets, config)
    qs = queries(robot, planner, max(n_queries, n_compare))
    items = [(k, a, {"goal_q": b}) for k, a, b in qs]
    if n_queries:
        r1 = run_block(planner, items[:n_queries])
        b1 = baseline([a for _, a, _ in qs[:n_queries]], [b for _, _, b in qs[:n_queries]], walls=False) if ab \
            else None
        print_block(f"planner on {robot.name}, thresholds only: {n_queries} queries (seed {SEED}), "
                    f"budget {config.budget_s} s, {config.algorithm}, "
                    f"validity: {type(planner.validity.check).__name__}", r1, b1)
        res["thresholds_only"] = {k: v for k, v in r1.items() if not k.startswith("_")}
        res["thresholds_only_baseline"] = {k: v for k, v in (b1 or {}).items() if k != "per_query_total_ms"}

    # 2. planner choice
    if n_compare:
        print(f"\nplanner choice: the first {n_compare} of those queries, each OMPL planner, same validity")
        res["planner_choice"] = {}
        for alg in PLANNERS:
            pl = SwitchPlanner(model, presets, PlannerConfig(algorithm=alg))
            r = run_block(pl, items[:n_compare])
            res["planner_choice"][alg] = {k: v for k, v in r.items() if not k.startswith("_")}
            print(f"  {alg:<11s} success {100 * r['success_rate']:5.1f} %   search median "
                  f"{r['search_ms']['median']:7.1f} ms  p95 {r['search_ms']['p95']:7.1f} ms   request p95 "
                  f"{r['total_ms']['p95']:7.1f} ms   path {r['path_length_rad_median']:.2f} rad   "
                  f"dense re-check failures {r['dense_recheck_failures']}")

    if not n_walls:
        return res
    # 3. inside the walls, as the service plans
    safety = robot.safety
    wp = SwitchPlanner(model, presets, config, safety.threshold_m, safety.ground_threshold_m, safety)
    t0 = time.perf_counter()
    rm = wp.build_roadmap()
    load_s = time.perf_counter() - t0
    print(f"\nroadmap of the walled free space: {len(rm.nodes)} nodes, {len(rm.edges)} edges, {rm.n_components} "
          f"components (largest {sorted(rm.component_sizes.values())[-2:]}), built in {rm.build_s:.1f} s "
          f"from {rm.samples} samples; this start-up took {load_s:.2f} s (cache: a load)")
    t0 = time.perf_counter()
    states = teleop_states(robot, safety, n_walls)
    print(f"{len(states)} reachable starts from teleop sessions under the supervisor "
          f"({time.perf_counter() - t0:.0f} s)")
    witems = walled_queries(robot, states)
    r3 = run_block(wp, witems)
    ok3 = [(it[1], g) for it, g in zip(witems, r3["_goals"], strict=True) if g is not None]
    b3 = baseline([a for a, _ in ok3], [g for _, g in ok3], walls=True) if ab and ok3 else None
    print_block(f"planner inside the walls, as the service plans: {len(witems)} queries from reached states to "
                "presets and random reachable configurations (A/B: the old code on the same start/goal pairs)",
                r3, b3)
    res["walls_reachable"] = {k: v for k, v in r3.items() if not k.startswith("_")}
    res["walls_reachable_baseline"] = {k: v for k, v in (b3 or {}).items() if k != "per_query_total_ms"}

    # 4. goals drawn without the reachability filter
    rng = np.random.default_rng(SEED + 1)
    n4 = min(len(states), max(10, n_walls // 3))
    goals4 = [random_safe_configuration(model, wp.validity, rng, states[k]) for k in range(n4)]
    items4 = [("to-random-unfiltered", states[k], {"goal_q": goals4[k]}) for k in range(n4)]
    r4 = run_block(wp, items4)
    b4 = baseline([states[k] for k in range(n4)], goals4, walls=True) if ab else None
    print_block(f"\nunfiltered random safe goals from the same starts ({n4}): refused ones are the infeasible", r4, b4)
    if b4 and "error" not in b4:
        refused = [k for k, g in enumerate(r4["_goals"]) if g is None]
        old = [b4["per_query_total_ms"][k] for k in refused]
        solved = [x for x in old if x is not None]
        print(f"  the old code on the {len(refused)} refused: solved {len(solved)}, the rest failed after the "
              f"full {config.budget_s} s budget (x{1 + config.retries} with the switch's retry)")
        res["walls_unfiltered_refused_solved_by_baseline"] = len(solved)
    res["walls_unfiltered"] = {k: v for k, v in r4.items() if not k.startswith("_")}
    res["walls_unfiltered_baseline"] = {k: v for k, v in (b4 or {}).items() if k != "per_query_total_ms"}
    return res


if __name__ == "__main__":
    args = [int(a) for a in sys.argv[1:]]
    main(*args)
