"""The demo paces its scripted operator by the service's measured loop rate (onboard/demo.py): a host that runs
the 200 Hz loop k times slower moves the arms k times slower (every tick steps by the nominal period), so the
script's times are stretched by k (and a margin) instead of judging a slowed robot by a real-time script."""

from __future__ import annotations

import pytest

from onboard.demo import loop_pace, scaled, scenario


def test_the_pace_is_nominal_ticks_over_ticks_run_between_the_first_and_last_overrun_report():
    lines = [(10.0, "[onboard] INFO: something\n"),
             (11.0, "[onboard] WARNING: control loop: 70 overruns in 70 ticks, worst tick 30 ms\n"),
             (12.0, "[onboard] WARNING: control loop: 140 overruns in 140 ticks, worst tick 30 ms\n"),
             (14.0, "[onboard] WARNING: control loop: 280 overruns in 280 ticks, worst tick 31 ms\n")]
    assert loop_pace(lines, 200.0) == pytest.approx(200.0 * 3.0 / 210.0)


def test_a_loop_that_keeps_its_rate_reports_nothing_and_gets_no_pace():
    assert loop_pace([(1.0, "onboard: ready in 3.1 s\n")], 200.0) is None
    assert loop_pace([(1.0, "control loop: 3 overruns in 200 ticks\n")], 200.0) is None   # one report


def test_a_pace_is_never_below_real_time():
    lines = [(0.0, "control loop: 1 overruns in 100 ticks"), (1.0, "control loop: 2 overruns in 400 ticks")]
    assert loop_pace(lines, 200.0) == 1.0


def test_scaling_stretches_every_window_script_entry_and_press():
    steps = scenario()
    slow = scaled(steps, 2.5)
    assert [s.name for s in slow] == [s.name for s in steps]
    for a, b in zip(steps, slow, strict=True):
        assert b.at_s == pytest.approx(2.5 * a.at_s, abs=1e-3) and b.until_s == pytest.approx(2.5 * a.until_s, abs=1e-3)
        assert [e["at_s"] for e in b.script] == pytest.approx([2.5 * e["at_s"] for e in a.script], abs=1e-3)
        assert all(e["press_s"] == pytest.approx(0.25) for e in b.script if "press" in e)
        assert b.expect == a.expect and b.check == a.check
    assert scaled(steps, 1.0) is steps


def test_another_robots_demo_steps_come_from_its_description():
    """``./run demo --config models/baxter/robot.toml``: the wall is moved 10 cm ahead of the first arm's tool at
    its start preset (and put back), the stick drives that tool along the line to the other arm's tool (in the
    arm's base frame; stick y is right), the switches name the arms' own presets by number, every step in order."""
    import numpy as np

    from onboard.config import REPO_ROOT
    from onboard.demo import generic_scenario
    from onboard.model.presets import Presets
    from onboard.model.robot_model import RobotModel
    from onboard.service.config import load_config

    cfg = load_config(REPO_ROOT / "models/baxter/robot.toml")
    steps = generic_scenario(cfg)
    m = RobotModel.from_config(cfg)
    p = Presets(m, cfg.model.path(cfg.model.presets))
    m.forward(p.full_configuration({a: p.start(a) for a in m.arms}))
    left, right = m.description.arm("left_arm"), m.description.arm("right_arm")
    base = m.data.oMf[m.frame_ids[left.base_frame]].inverse()
    tool = base.act(m.data.oMf[m.frame_ids[left.tool_frame]].translation)
    other = base.act(m.data.oMf[m.frame_ids[right.tool_frame]].translation)
    wall = next(s for s in steps if s.check == "wall")
    assert wall.params["WALL_0_XMAX"] == pytest.approx(tool[0] + 0.10, abs=1e-3)
    assert wall.script[0]["command"] == f"param WALL_0_XMAX {wall.params['WALL_0_XMAX']}"
    assert any(e.get("command") == "param WALL_0_XMAX 1.35" for s in steps for e in s.script)   # put back
    toward = next(s for s in steps if s.check == "collision").script[0]["sticks"]
    v = np.array([toward["x"], -toward["y"], toward["z"]])
    d = other - tool
    assert np.dot(v, d) / (np.linalg.norm(v) * np.linalg.norm(d)) > 0.999
    switches = [e["command"] for s in steps if s.check.startswith("switch") for e in s.script if "command" in e]
    assert [(c["arm"], c["preset"]) for c in switches] == [("all", 1), ("all", "random"), ("all", 0), ("all", 1)]
    assert "neutral" in steps[5].name and "untucked" in steps[7].name
    assert all(a.until_s <= b.at_s + 1e-9 for a, b in zip(steps, steps[1:], strict=False))
