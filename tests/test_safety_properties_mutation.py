"""Tests written to kill the mutants that survived ``./run mutation`` (docs/notes/mutation.md lists each one and
the test here that kills it). Fast, no I/O: they run against every mutant of their module.

The expected values come from the standards and the documented contracts, not from the code under test:
CiA 402-2 v4.1 table 28 (device control commands, bits 7, 3, 2, 1, 0; x = don't care) for the drive state
machine, and the operator-input contract (``sticks_neutral``: every stick within the tolerance, 0.05 by
default, inclusive).
"""

from __future__ import annotations

import itertools
import math

import pytest

from onboard.motors import cia402
from onboard.motors.cia402 import Cia402State as S
from onboard.motors.cia402 import next_state, statusword_for
from onboard.teleop.operator_input import OperatorInput

# ---------------------------------------------------------------------------------------------- CiA 402
# CiA 402-2 table 28: command -> (bit pattern over bits 7..0 with x = don't care)
COMMANDS = {
    "shutdown": "0xxxx110",
    "switch_on": "0xxx0111",
    "enable_operation": "0xxx1111",
    "disable_voltage": "0xxxxx0x",
    "quick_stop": "0xxxx01x",
}
# figure 16 / table 27: (state, command) -> next state (transition number in the comment); anything else stays
TABLE = {
    (S.SWITCH_ON_DISABLED, "shutdown"): S.READY_TO_SWITCH_ON,          # 2
    (S.READY_TO_SWITCH_ON, "switch_on"): S.SWITCHED_ON,                # 3
    (S.READY_TO_SWITCH_ON, "enable_operation"): S.OPERATION_ENABLED,   # 3 + 4
    (S.SWITCHED_ON, "enable_operation"): S.OPERATION_ENABLED,          # 4
    (S.OPERATION_ENABLED, "switch_on"): S.SWITCHED_ON,                 # 5 (disable operation)
    (S.SWITCHED_ON, "shutdown"): S.READY_TO_SWITCH_ON,                 # 6
    (S.READY_TO_SWITCH_ON, "disable_voltage"): S.SWITCH_ON_DISABLED,   # 7
    (S.READY_TO_SWITCH_ON, "quick_stop"): S.SWITCH_ON_DISABLED,        # 7
    (S.OPERATION_ENABLED, "shutdown"): S.READY_TO_SWITCH_ON,           # 8
    (S.OPERATION_ENABLED, "disable_voltage"): S.SWITCH_ON_DISABLED,    # 9
    (S.SWITCHED_ON, "disable_voltage"): S.SWITCH_ON_DISABLED,          # 10
    (S.SWITCHED_ON, "quick_stop"): S.SWITCH_ON_DISABLED,               # 10
    (S.OPERATION_ENABLED, "quick_stop"): S.QUICK_STOP_ACTIVE,          # 11
    (S.QUICK_STOP_ACTIVE, "disable_voltage"): S.SWITCH_ON_DISABLED,    # 12
}
STATES = (S.SWITCH_ON_DISABLED, S.READY_TO_SWITCH_ON, S.SWITCHED_ON, S.OPERATION_ENABLED, S.QUICK_STOP_ACTIVE)


def _matches(cw: int, pattern: str) -> bool:
    return all(c == "x" or int(c) == (cw >> (7 - i)) & 1 for i, c in enumerate(pattern))


def _command(cw: int) -> str | None:
    """The command a controlword encodes (quick stop and disable voltage overlap: disable voltage wins, as the
    standard's note says; both lead to the same states except from OPERATION ENABLED)."""
    if _matches(cw, COMMANDS["disable_voltage"]):
        return "disable_voltage"
    for name in ("quick_stop", "shutdown", "switch_on", "enable_operation"):
        if _matches(cw, COMMANDS[name]):
            return name
    return None


# every value of bits 0..7, and the high byte's don't-care bits set in some
CONTROLWORDS = list(range(0x100)) + [0xFF00 | v for v in (0x02, 0x03, 0x06, 0x07, 0x0E, 0x0F, 0x01, 0x0B)]


@pytest.mark.parametrize("state", STATES, ids=lambda s: s.value)
def test_every_controlword_moves_the_drive_as_table_28_says(state):
    for cw in CONTROLWORDS:
        cmd = _command(cw)
        want = TABLE.get((state, cmd), state)
        got = next_state(state, cw, cw)     # no rising edge of bit 7: fault reset plays no part here
        assert got is want, f"{state.value} + controlword 0x{cw:04x} ({cmd}): {got.value}, table 28 says {want.value}"


def test_dont_care_bits_do_not_change_the_command():
    # quick stop with switch-on set (0x0003), disable voltage with switch-on set (0x0001), shutdown with bit 3
    assert next_state(S.OPERATION_ENABLED, 0x0003, 0x000F) is S.QUICK_STOP_ACTIVE
    assert next_state(S.OPERATION_ENABLED, 0x0001, 0x000F) is S.SWITCH_ON_DISABLED
    assert next_state(S.SWITCHED_ON, 0x000E, 0x0007) is S.READY_TO_SWITCH_ON


def test_statusword_carries_the_remote_bit_and_the_extra_bits():
    for state, extra in itertools.product((S.OPERATION_ENABLED, S.SWITCH_ON_DISABLED),
                                          (0, cia402.SW_TARGET_REACHED, cia402.SW_FOLLOWING_ERROR)):
        sw = statusword_for(state, extra)
        assert sw & cia402.SW_REMOTE
        assert sw & extra == extra
        assert sw & ~(cia402.SW_REMOTE | extra) == statusword_for(state) & ~cia402.SW_REMOTE


# ---------------------------------------------------------------------------------------------- operator input
@pytest.mark.parametrize("axis", ["x", "y", "z", "r"])
def test_any_single_stick_beyond_the_default_tolerance_is_not_neutral(axis):
    assert OperatorInput(stamp_s=0.0).sticks_neutral()
    for v in (0.06, -0.06, 0.5, -1.0):
        assert not OperatorInput(stamp_s=0.0, **{axis: v}).sticks_neutral(), (axis, v)
    assert OperatorInput(stamp_s=0.0, **{axis: 0.05}).sticks_neutral()      # the tolerance is inclusive
    assert OperatorInput(stamp_s=0.0, **{axis: -0.05}).sticks_neutral()
    assert not OperatorInput(stamp_s=0.0, **{axis: 0.2}).sticks_neutral(0.1)
    assert OperatorInput(stamp_s=0.0, **{axis: 0.1}).sticks_neutral(0.1)


@pytest.mark.xfail(strict=True, reason="operator_input.py: max() skips a NaN that is not the first argument "
                   "(nan > m is False), so a NaN in y, z or r counts as neutral (arm() / resets accept it)")
@pytest.mark.parametrize("axis", ["y", "z", "r"])
def test_a_nan_stick_is_not_neutral(axis):
    assert not OperatorInput(stamp_s=0.0, **{axis: math.nan}).sticks_neutral()


def test_a_nan_first_stick_is_not_neutral():
    assert not OperatorInput(stamp_s=0.0, x=math.nan).sticks_neutral()
