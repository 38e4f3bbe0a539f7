"""CiA 402 state machine: statusword coding, device transitions, the master's walk to OPERATION ENABLED."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from onboard.motors import cia402
from onboard.motors.cia402 import Cia402State as S
from onboard.motors.cia402 import next_state, state_from_statusword, statusword_for


@pytest.mark.parametrize("state", [s for s in S if s is not S.UNKNOWN])
def test_every_state_round_trips_through_its_statusword(state):
    assert state_from_statusword(statusword_for(state)) is state


def test_master_walk_reaches_operation_enabled_in_three_controlwords():
    state, prev, steps = S.SWITCH_ON_DISABLED, 0, 0
    while state is not S.OPERATION_ENABLED:
        cw = cia402.controlword_toward_enabled(state)
        state, prev = next_state(state, cw, prev), cw
        steps += 1
    assert steps == 3


def test_quick_stop_is_left_only_through_disable_voltage_never_by_enable_operation():
    qs = next_state(S.OPERATION_ENABLED, cia402.CMD_QUICK_STOP, cia402.CMD_ENABLE_OPERATION)
    assert qs is S.QUICK_STOP_ACTIVE
    assert next_state(qs, cia402.CMD_ENABLE_OPERATION, cia402.CMD_QUICK_STOP) is S.QUICK_STOP_ACTIVE
    assert next_state(qs, cia402.CMD_DISABLE_VOLTAGE, cia402.CMD_QUICK_STOP) is S.SWITCH_ON_DISABLED


def test_fault_reset_needs_a_rising_edge_of_bit_7():
    assert next_state(S.FAULT, cia402.CMD_FAULT_RESET, 0) is S.SWITCH_ON_DISABLED
    assert next_state(S.FAULT, cia402.CMD_FAULT_RESET, cia402.CMD_FAULT_RESET) is S.FAULT
    assert next_state(S.FAULT, cia402.CMD_ENABLE_OPERATION, 0) is S.FAULT


@given(st.integers(0, 0xFFFF), st.integers(0, 0xFFFF))
def test_no_controlword_enables_a_drive_from_fault_or_switch_on_disabled_in_one_step(cw, prev):
    assert next_state(S.FAULT, cw, prev) in (S.FAULT, S.SWITCH_ON_DISABLED)
    assert next_state(S.SWITCH_ON_DISABLED, cw, prev) in (S.SWITCH_ON_DISABLED, S.READY_TO_SWITCH_ON)
