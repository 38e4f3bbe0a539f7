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
