"""Commands that load OMPL end with their own output only: no nanobind "leaked instances" report (the
service freezes its heap with gc.freeze), and no fatal error when the process exits while a switch is still
planning in its thread."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def run(code: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)], cwd=REPO, capture_output=True, text=True,
                          timeout=120)


def test_no_leak_report_after_a_plan_with_a_frozen_heap():
    r = run("""
        import gc
        from onboard.model import Presets, RobotModel
        from onboard.planning import SwitchPlanner, SwitchRequest
        m = RobotModel(); p = Presets(m)
        SwitchPlanner(m, p).plan(p.configuration("folded", "folded"), SwitchRequest(presets={"long_arm": "extended"}))
        gc.collect(); gc.freeze()   # as the service does after start-up
        print("planned")
    """)
    assert r.returncode == 0 and "planned" in r.stdout, r.stderr[-2000:]
    assert "leaked" not in r.stderr, r.stderr[-2000:]


def test_exit_while_a_switch_is_planning_is_clean():
    r = run("""
        import numpy as np
        from onboard.model import Presets, RobotModel
        from onboard.planning import ConfigurationSwitch, PlannerConfig, SwitchRequest
        from onboard.planning.random_configuration import random_safe_configuration
        from onboard.planning.validity import StateValidity
        from onboard.safety.config import SafetyConfig
        from onboard.safety.walls import Walls
        m = RobotModel(); p = Presets(m); s = SafetyConfig()
        v = StateValidity(m, s.threshold_m, s.ground_threshold_m, Walls(m, s, 0.005))
        rng = np.random.default_rng(3)
        while True:   # the long arm's elbow bent the other way: no path inside the walls, the search runs on
            goal = random_safe_configuration(m, v, rng, p.configuration("folded", "folded"))
            if goal[m.q_index("long_arm_elbow")] < -1.0:
                break
        sw = ConfigurationSwitch(m, p, PlannerConfig(budget_s=20.0, retries=0, roadmap_nodes=0), s.threshold_m,
                                 s.ground_threshold_m, planner_model=RobotModel(), safety=s)
        sw.request(p.configuration("folded", "folded"), SwitchRequest(goal_q=goal))
        assert sw.status().state == "planning"
        print("exiting while planning")
    """)
    assert r.returncode == 0 and "exiting while planning" in r.stdout, r.stderr[-2000:]
    assert "Fatal Python error" not in r.stderr and "leaked" not in r.stderr, r.stderr[-2000:]
