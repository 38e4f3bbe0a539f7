"""The operator state machine (onboard/safety/operator_state.py) as a transition table: every event from every
state, and the rule that a reset never restarts (neutral sticks, no motion button, then a fresh deadman press)."""

from __future__ import annotations

import math

import pytest

from onboard.safety.operator_state import OperatorState, quiet
from onboard.safety.status import SupervisorStatus
from onboard.teleop.operator_input import MOTION_FUNCTIONS, OperatorInput

OWNER, OTHER = 255, 200


class Clock:
    def __init__(self) -> None:
        self.t, self.seq = 0.0, 0

    def inp(self, *held: str, x: float = 0.0, pressed: tuple[str, ...] = (), sysid: int = OWNER) -> OperatorInput:
        self.seq += 1
        return OperatorInput(stamp_s=self.t, source_sysid=sysid, x=x, held=frozenset(held),
                             pressed=frozenset(pressed), seq=self.seq)


def step(op: OperatorState, c: Clock, inp: OperatorInput | None, hb_age: float = 0.1) -> tuple[bool, list[str]]:
    c.t += 0.005
    st = SupervisorStatus()
    return op.step(inp, c.t, hb_age, st), list(st.codes)


def armed() -> tuple[OperatorState, Clock]:
    op, c = OperatorState(0.3, 3.0, 0.05), Clock()
    assert op.arm(OWNER, c.inp()).ok
    step(op, c, c.inp())                       # neutral, deadman up
    ok, _ = step(op, c, c.inp("deadman"))      # fresh press
    assert ok
    return op, c


@pytest.mark.parametrize("button", sorted(MOTION_FUNCTIONS))
def test_arming_is_refused_with_any_motion_button_held(button):
    op, c = OperatorState(0.3, 3.0, 0.05), Clock()
    v = op.arm(OWNER, c.inp(button))
    assert not v.ok and button in v.reason and not op.armed


def test_arming_is_refused_with_a_stick_pushed_or_an_estop_or_fault_latched_or_no_heartbeat():
    op, c = OperatorState(0.3, 3.0, 0.05), Clock()
    assert not op.arm(OWNER, c.inp(x=0.5)).ok
    assert not op.arm(OWNER, c.inp(), heartbeat_ok=False).ok
    assert not op.arm(OWNER, c.inp(), drive_fault=True).ok
    op.trigger_estop(OTHER)
    assert "E-STOP" in op.arm(OWNER, c.inp()).reason
    assert op.reset_estop(OWNER, c.inp()).ok
    op.report_fault("PROTECTIVE_STOP", "measured too close")
    assert "PROTECTIVE_STOP" in op.arm(OWNER, c.inp()).reason
    assert op.reset_fault(OWNER, c.inp()).ok
    assert op.arm(OWNER, c.inp()).ok and op.owner == OWNER


def test_after_arming_the_deadman_held_through_it_does_not_count():
    op, c = OperatorState(0.3, 3.0, 0.05), Clock()
    assert op.arm(OWNER, c.inp("deadman")).ok
    for _ in range(10):
        ok, codes = step(op, c, c.inp("deadman"))
        assert not ok and "WAIT_FOR_DEADMAN" in codes
    step(op, c, c.inp())
    assert step(op, c, c.inp("deadman"))[0]


@pytest.mark.parametrize("event", ["estop_reset", "fault_reset", "stale_input", "link_lost", "rearm"])
def test_no_reset_restarts_motion_without_neutral_and_a_fresh_deadman_press(event):
    op, c = armed()
    pushed = c.inp("deadman", "track_forward", x=1.0)
    if event == "estop_reset":
        op.trigger_estop(OWNER)
        assert not op.reset_estop(OWNER, pushed).ok          # pushed: refused
        assert op.reset_estop(OWNER, c.inp("deadman")).ok
    elif event == "fault_reset":
        op.report_drive_fault("node 12 EMCY")
        assert not step(op, c, c.inp("deadman"))[0]
        assert not op.reset_fault(OWNER, pushed).ok
        assert op.reset_fault(OWNER, c.inp("deadman")).ok
    elif event == "stale_input":
        stale = c.inp("deadman")
        for _ in range(80):
            step(op, c, stale)
    elif event == "link_lost":
        step(op, c, c.inp("deadman"), hb_age=5.0)
    else:
        op.disarm("test")
        assert op.arm(OWNER, c.inp("deadman")).ok
    # pushed, deadman held all along: nothing
    for _ in range(5):
        assert not step(op, c, c.inp("deadman", x=1.0))[0]
    # neutral with the deadman still held: still nothing (not a fresh press)
    ok, codes = step(op, c, c.inp("deadman"))
    assert not ok and "WAIT_FOR_DEADMAN" in codes
    step(op, c, c.inp())
    assert step(op, c, c.inp("deadman"))[0]


def test_anyone_may_stop_only_the_owner_resets_or_drives():
    op, c = armed()
    op.trigger_estop(OTHER)
    assert op.estop_latched and op.estop_by == OTHER
    assert not op.reset_estop(OTHER, c.inp()).ok
    assert op.reset_estop(OWNER, c.inp()).ok
    assert not op.may_command(OTHER) and op.may_command(OWNER)
    assert "owned" in op.arm(OTHER, c.inp()).reason
    op.disarm("done")
    assert op.may_command(OTHER) and op.arm(OTHER, c.inp()).ok and op.owner == OTHER


def test_estop_edges_in_the_input_latch_and_reset():
    op, c = armed()
    ok, codes = step(op, c, c.inp("deadman", pressed=("estop",)))
    assert not ok and "ESTOP_LATCHED" in codes and op.estop_latched
    step(op, c, c.inp(x=1.0, pressed=("estop_reset",)))
    assert op.estop_latched                                   # refused: stick pushed
    step(op, c, c.inp(pressed=("estop_reset",)))
    assert not op.estop_latched


def test_every_reason_is_reported_together():
    op, c = OperatorState(0.3, 3.0, 0.05), Clock()
    op.trigger_estop(1)
    op.report_drive_fault("x")
    ok, codes = step(op, c, None, hb_age=math.nan)
    assert not ok
    assert {"STALE_INPUT", "LINK_LOST", "DISARMED", "ESTOP_LATCHED", "DRIVE_FAULT", "DEADMAN_RELEASED"} <= set(codes)


def test_quiet_names_what_must_be_released():
    c = Clock()
    assert quiet(None, 0.05) == "no operator input"
    assert "neutral" in quiet(c.inp(x=0.2), 0.05)
    assert "gripper_close" in quiet(c.inp("gripper_close"), 0.05)
    assert quiet(c.inp("deadman"), 0.05) == ""


def test_a_quiet_input_while_the_link_is_lost_does_not_clear_the_restart_guard():
    # found by the property campaign: the guard was cleared on the very tick the link was lost (the input was
    # fresh and quiet), so the first input after the link returned moved at once, sticks pushed
    op, c = armed()
    for _ in range(5):
        step(op, c, c.inp(), hb_age=5.0)                  # lost link, quiet input, deadman up
    ok, codes = step(op, c, c.inp("deadman", "gripper_open", x=1.0))   # link back, pushed and held
    assert not ok and "WAIT_FOR_NEUTRAL" in codes
