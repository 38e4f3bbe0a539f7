"""Configuration-switch planner figures (issue 4): a fixed seeded set of queries, half preset <-> random safe
and half random safe <-> random safe (both arms, valid start and goal), each planned with the default
PlannerConfig and its 2 s budget.

Printed: success rate within the budget, median / p95 of the planning time (RRT-Connect + shortcutting) and of
the whole request (checks + search + dense re-validation + timing), median path length in joint space, RRT
attempts, and the number of returned paths that fail an independent dense re-check at 0.5 deg (must be 0).

    python -m bench.bench_planner            # 500 queries, a few minutes on 2 cores
    python -m bench.bench_planner 40         # quick run
"""

from __future__ import annotations

import math
import sys

import numpy as np

from onboard.model import Presets, RobotModel
from onboard.planning import PlannerConfig, PlanningError, SwitchPlanner, SwitchRequest
from onboard.planning.dense_validation import validate_dense
from onboard.planning.random_configuration import random_safe_configuration

SEED = 20261212


def queries(model: RobotModel, presets: Presets, planner: SwitchPlanner, n: int) -> list[tuple]:
    rng = np.random.default_rng(SEED)
    names = [(a, b) for a in presets.names("long_arm") for b in presets.names("short_arm")]
    base = presets.configuration("folded", "folded")
    out = []
    for k in range(n):
        if k % 2 == 0:  # preset <-> random, alternating direction
            p = presets.configuration(*names[(k // 2) % len(names)])
            r = random_safe_configuration(model, planner.validity, rng, base)
            out.append(("preset-random", p, r) if (k // 2) % 2 == 0 else ("random-preset", r, p))
        else:
            a = random_safe_configuration(model, planner.validity, rng, base)
            b = random_safe_configuration(model, planner.validity, rng, base)
            out.append(("random-random", a, b))
    return out


def main(n_queries: int = 500, config: PlannerConfig | None = None, n_walls: int = 100) -> dict:
    """The issue's figures (500 queries, thresholds only), then ``n_walls`` queries with the supervisor's
    workspace walls in the validity as well (how the service plans), as a second block."""
    res = run(n_queries, config)
    if n_walls:
        from onboard.safety.config import SafetyConfig

        print()
        res["with_walls"] = run(n_walls, config, SafetyConfig())
    return res


def run(n_queries: int, config: PlannerConfig | None = None, safety=None) -> dict:
    model = RobotModel()
    presets = Presets(model)
    config = config or PlannerConfig()
    if safety is None:
        planner = SwitchPlanner(model, presets, config)
    else:
        planner = SwitchPlanner(model, presets, config, safety.threshold_m, safety.ground_threshold_m, safety)
    qs = queries(model, presets, planner, n_queries)
    search_ms, total_ms, lengths, attempts, durations = [], [], [], [], []
    failures: list[str] = []
    recheck_failures = 0
    for _kind, start, goal in qs:
        try:
            path = planner.plan(start, SwitchRequest(goal_q=goal))
        except PlanningError as e:
            failures.append(f"{type(e).__name__}: {e}")
            continue
        search_ms.append(1e3 * path.search_time_s)
        total_ms.append(1e3 * path.total_time_s)
        lengths.append(path.length_rad)
        attempts.append(path.attempts)
        durations.append(path.trajectory.duration_s)
        if not validate_dense(planner.validity, path.waypoints, math.radians(0.5)).ok:
            recheck_failures += 1
    ok = len(total_ms)
    res = {
        "n_queries": n_queries,
        "success_rate": ok / n_queries,
        "search_ms_median": float(np.median(search_ms)) if ok else math.nan,
        "search_ms_p95": float(np.percentile(search_ms, 95)) if ok else math.nan,
        "total_ms_median": float(np.median(total_ms)) if ok else math.nan,
        "total_ms_p95": float(np.percentile(total_ms, 95)) if ok else math.nan,
        "total_ms_max": float(np.max(total_ms)) if ok else math.nan,
        "path_length_rad_median": float(np.median(lengths)) if ok else math.nan,
        "trajectory_duration_s_median": float(np.median(durations)) if ok else math.nan,
        "attempts_max": int(max(attempts)) if ok else 0,
        "paths_needing_a_second_attempt": int(sum(a > 1 for a in attempts)),
        "dense_recheck_failures": recheck_failures,
        "failures": failures[:5],
    }
    walls = "with the supervisor's walls" if safety is not None else "thresholds only"
    print(
        f"planner ({walls}): {n_queries} queries (preset<->random and random<->random, seed {SEED}), budget "
        f"{config.budget_s} s, motion check {config.motion_check_step_rad} rad, "
        f"pad {config.clearance_pad_m} m"
    )
    print(f"  success within budget        {100 * res['success_rate']:.1f} %  ({ok}/{n_queries})")
    print(
        f"  planning (RRT-Connect+short) median {res['search_ms_median']:.1f} ms   "
        f"p95 {res['search_ms_p95']:.1f} ms"
    )
    print(
        f"  whole request (+dense check) median {res['total_ms_median']:.1f} ms   "
        f"p95 {res['total_ms_p95']:.1f} ms"
        f"   max {res['total_ms_max']:.1f} ms"
    )
    print(f"  path length median           {res['path_length_rad_median']:.2f} rad (joint-space L2)")
    print(f"  trajectory duration median   {res['trajectory_duration_s_median']:.2f} s")
    print(
        f"  paths needing a 2nd attempt  {res['paths_needing_a_second_attempt']} "
        f"(max attempts {res['attempts_max']})"
    )
    print(f"  dense re-check failures      {recheck_failures} (must be 0)")
    for f in failures[:5]:
        print(f"  failure: {f}")
    return res


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 500)
