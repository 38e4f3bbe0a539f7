"""The twin keeps the wall clock's time (sim/robot.py): an iteration that comes late steps the physics once per
period it owes (up to _MAX_CATCH_UP), so a starved twin's joints are where real drives would be, not behind
their own targets; a longer stall is counted, with the time given up. Physics time + time given up = clock
time is the invariant (a loaded host stalls the process beyond the catch-up now and then). Real-time: serial."""

from __future__ import annotations

import time

import can
import pytest

from onboard.motors.config import MotorsConfig
from sim import robot as sim_robot
from sim.robot import SimulatedRobot

pytestmark = pytest.mark.serial


def _clock_s(r: SimulatedRobot, steps0: int = 0, lost0: float = 0.0) -> float:
    """The physics time stepped plus the time given up in stalls since (steps0, lost0): the clock's time."""
    return (r.physics_steps - steps0) * r.dt_s + r.lost_s - lost0


@pytest.fixture
def twin():
    cfg = MotorsConfig()
    buses = {n: can.Bus(interface="virtual", channel=f"rt-{n}-{time.monotonic_ns()}") for n in cfg.buses}
    r = SimulatedRobot(cfg, buses=buses, realtime=True, physics_hz=1000.0)
    yield r
    r.stop()
    for b in buses.values():
        b.shutdown()


def _starve(r: SimulatedRobot, extra_s: float) -> None:
    """Every iteration takes ``extra_s`` longer (the GIL held elsewhere, a loaded host)."""
    inner = r._iteration

    def slow(now: float, steps: int = 1) -> None:
        time.sleep(extra_s)
        inner(now, steps)

    r._iteration = slow


def test_a_starved_twin_steps_its_physics_as_often_as_the_clock_says(twin):
    _starve(twin, 0.004)                               # at most ~250 iterations a second instead of 1000
    t0 = time.monotonic()
    twin.start()
    time.sleep(1.0)
    twin.stop()
    elapsed = time.monotonic() - t0
    assert twin.steps < 0.4 * elapsed * 1000           # starved: far fewer iterations than periods
    # the physics kept the clock's time (without the catch-up it is twin.steps periods)
    assert _clock_s(twin) == pytest.approx(elapsed, rel=0.1)
    assert twin.lost_s <= 0.1 * elapsed            # stalls beyond the catch-up are rare, not the rule


def test_a_stall_longer_than_the_catch_up_is_counted_and_the_time_given_up(twin):
    inner = twin._iteration
    stalled = {"done": False}

    def stall_once(now: float, steps: int = 1) -> None:
        if not stalled["done"] and twin.steps == 50:
            stalled["done"] = True
            time.sleep(0.2)                            # 200 ms: 150 periods more than _MAX_CATCH_UP
        inner(now, steps)

    twin._iteration = stall_once
    twin.start()
    time.sleep(0.6)
    twin.stop()
    assert stalled["done"]
    assert twin.overruns >= 1
    given_up = 0.2 - sim_robot._MAX_CATCH_UP * twin.dt_s
    assert twin.lost_s == pytest.approx(given_up, abs=0.03)


def test_assist_runs_the_iteration_when_the_twins_thread_is_starved_and_not_otherwise(twin, monkeypatch):
    """The service's loop calls assist() every tick: while the twin's thread oversleeps (the GIL given to others
    for 200 ms at a time) the loop runs the iterations and the physics keeps the clock's time; while the
    thread runs, assist() does nothing; after stop() it does nothing."""
    real_sleep = time.sleep
    assert not twin.assist()                            # not started
    twin.start()
    real_sleep(0.2)
    assert not twin.assist(after_s=0.5)                 # the thread ran within the last 0.5 s
    monkeypatch.setattr(sim_robot.time, "sleep", lambda s: real_sleep(0.2))
    real_sleep(0.25)                                    # the thread is now in its 200 ms sleeps
    t0, p0, l0 = time.monotonic(), twin.physics_steps, twin.lost_s
    ran = 0
    while time.monotonic() - t0 < 1.0:
        ran += twin.assist()
        real_sleep(0.005)
    elapsed = time.monotonic() - t0
    assert ran > 50 and twin.assists >= ran
    assert _clock_s(twin, p0, l0) == pytest.approx(elapsed, rel=0.15)
    monkeypatch.setattr(sim_robot.time, "sleep", real_sleep)
    twin.stop()
    assert not twin.assist()


def test_assist_waits_for_an_iteration_in_progress_instead_of_skipping_it(twin):
    """A loop that finds the twin's thread in the middle of an iteration (the thread starved of the GIL while it
    holds the iteration lock) waits for it with ``wait_s`` and then runs its own: a loaded demo once skipped the
    twin for 155 ms this way, its physics lost the time and a following error stopped the arm. Without
    ``wait_s`` the call skips and counts it."""
    import threading

    twin.start()
    time.sleep(0.1)
    held = threading.Event()

    def iterating(hold_s: float) -> None:     # the twin's thread, mid-iteration, gets the CPU back after hold_s
        with twin._iter_lock:
            held.set()
            time.sleep(hold_s)

    for wait_s, hold_s, runs in ((0.0, 0.05, False), (0.2, 0.03, True), (0.01, 0.1, False)):
        held.clear()
        t = threading.Thread(target=iterating, args=(hold_s,))
        t.start()
        held.wait(1.0)
        a0, k0, s0 = twin.assists, twin.assist_skips, twin.physics_steps
        assert twin.assist(after_s=0.0, wait_s=wait_s) is runs
        assert (twin.assists - a0, twin.assist_skips - k0) == ((1, 0) if runs else (0, 1))
        if runs:   # it ran the physics the clock owed once the lock was free (the held time included)
            assert twin.physics_steps - s0 >= round(0.8 * hold_s / twin.dt_s)
        t.join()


def test_with_a_backup_time_the_thread_only_runs_when_nobody_else_has():
    """backup_after_s (set by the service's loop while it drives the twin with assist every tick): the twin's
    thread runs an iteration only when none ran for that long, and the physics still keeps the clock's time."""
    cfg = MotorsConfig()
    buses = {n: can.Bus(interface="virtual", channel=f"rt3-{n}-{time.monotonic_ns()}") for n in cfg.buses}
    r = SimulatedRobot(cfg, buses=buses, realtime=True, physics_hz=1000.0)
    try:
        r.backup_after_s = 0.05
        r.start()
        t0, s0, p0, l0 = time.monotonic(), r.steps, r.physics_steps, r.lost_s
        time.sleep(1.0)                                   # nobody assists: the thread every 50 ms
        el = time.monotonic() - t0
        assert 10 <= r.steps - s0 <= 1.2 * el / 0.05 + 2
        assert _clock_s(r, p0, l0) == pytest.approx(el, rel=0.1)
        t0, s0, a0 = time.monotonic(), r.steps, r.assists
        while time.monotonic() - t0 < 0.5:                # the "loop" drives it every 5 ms
            r.assist(after_s=0.0)
            time.sleep(0.005)
        assert r.assists - a0 >= 50
        assert r.steps - s0 - (r.assists - a0) <= 2       # the thread did (almost) nothing meanwhile
    finally:
        r.stop()
        for b in buses.values():
            b.shutdown()


def test_lockstep_periods_that_are_not_whole_physics_steps_keep_the_twins_time():
    """A 5 ms loop period on 500 Hz physics is 2.5 steps: the remainder is carried, so 200 periods are 1 s of
    twin time and 500 physics steps (rounding each period alone stepped 2, 4 ms a tick: the twin fell behind the
    loop by a fifth)."""
    cfg = MotorsConfig()
    buses = {n: can.Bus(interface="virtual", channel=f"ls-{n}-{time.monotonic_ns()}") for n in cfg.buses}
    r = SimulatedRobot(cfg, buses=buses, realtime=True, physics_hz=500.0)
    try:
        t0, steps0 = r.begin_lockstep(), r.physics_steps
        for _ in range(200):
            r.step_period(0.005)
        assert r.clock() - t0 == pytest.approx(1.0, abs=r.dt_s)
        assert r.physics_steps - steps0 == pytest.approx(500, abs=1)
        r.end_lockstep()
    finally:
        r.stop()
        for b in buses.values():
            b.shutdown()
