"""CiA 402 (IEC 61800-7-201) drive state machine: states, statusword coding, controlword commands,
transitions.

Section 6.3 of CiA 402-2 v4.1 ("Finite state automaton"): the drive's power-state machine is driven by the
controlword 0x6040 and reported in the statusword 0x6041. This module holds both sides:
- :func:`state_from_statusword` (table 30, state coding) for the master,
- :func:`statusword_for` and :func:`next_state` (table 27/28, transitions 2..15): the device side as this master
  expects it, used by its own tests as a reference model (the twin in ``sim/`` has its own state machine,
  ``sim/cia402.py``, with transition 16 and the quick-stop options, so that the two cannot share a bug),
- :func:`controlword_toward_enabled` the master's walk SWITCH ON DISABLED -> ... -> OPERATION ENABLED.
"""

from __future__ import annotations

from enum import Enum

# Controlword bits (CiA 402-2 6.2.1): 0 switch on, 1 enable voltage, 2 quick stop (active low), 3 enable
# operation,
# 7 fault reset (rising edge).
CW_SWITCH_ON = 0x0001
CW_ENABLE_VOLTAGE = 0x0002
CW_QUICK_STOP_N = 0x0004
CW_ENABLE_OPERATION = 0x0008
CW_FAULT_RESET = 0x0080

# Device control commands (CiA 402-2 table 28), the bit patterns the master sends.
CMD_SHUTDOWN = 0x0006  # transitions 2, 6, 8
CMD_SWITCH_ON = 0x0007  # transition 3 (and 5: disable operation)
CMD_ENABLE_OPERATION = 0x000F  # transitions 4, 16
CMD_DISABLE_VOLTAGE = 0x0000  # transitions 7, 9, 10, 12
CMD_QUICK_STOP = 0x0002  # transitions 7, 10, 11
CMD_FAULT_RESET = 0x0080  # transition 15 on the rising edge of bit 7

# Statusword bits (CiA 402-2 6.2.2)
SW_READY_TO_SWITCH_ON = 0x0001
SW_SWITCHED_ON = 0x0002
SW_OPERATION_ENABLED = 0x0004
SW_FAULT = 0x0008
SW_VOLTAGE_ENABLED = 0x0010
SW_QUICK_STOP_N = 0x0020  # 0 = quick stop active
SW_SWITCH_ON_DISABLED = 0x0040
SW_WARNING = 0x0080
SW_REMOTE = 0x0200
SW_TARGET_REACHED = 0x0400
SW_INTERNAL_LIMIT = 0x0800
SW_FOLLOWING_ERROR = 0x2000  # CSP mode-specific bit 13


class Cia402State(Enum):
    NOT_READY_TO_SWITCH_ON = "NOT_READY_TO_SWITCH_ON"
    SWITCH_ON_DISABLED = "SWITCH_ON_DISABLED"
    READY_TO_SWITCH_ON = "READY_TO_SWITCH_ON"
    SWITCHED_ON = "SWITCHED_ON"
    OPERATION_ENABLED = "OPERATION_ENABLED"
    QUICK_STOP_ACTIVE = "QUICK_STOP_ACTIVE"
    FAULT_REACTION_ACTIVE = "FAULT_REACTION_ACTIVE"
    FAULT = "FAULT"
    UNKNOWN = "UNKNOWN"  # master side: no statusword received yet


S = Cia402State

# (mask, value, state): CiA 402-2 table 30, state coding of the statusword (x = don't care).
_CODING: tuple[tuple[int, int, Cia402State], ...] = (
    (0x4F, 0x00, S.NOT_READY_TO_SWITCH_ON),  # x0xx 0000
    (0x4F, 0x40, S.SWITCH_ON_DISABLED),  # x1xx 0000
    (0x6F, 0x21, S.READY_TO_SWITCH_ON),  # x01x 0001
    (0x6F, 0x23, S.SWITCHED_ON),  # x01x 0011
    (0x6F, 0x27, S.OPERATION_ENABLED),  # x01x 0111
    (0x6F, 0x07, S.QUICK_STOP_ACTIVE),  # x00x 0111
    (0x4F, 0x0F, S.FAULT_REACTION_ACTIVE),  # x0xx 1111
    (0x4F, 0x08, S.FAULT),  # x0xx 1000
)

_STATUSWORD: dict[Cia402State, int] = {
    S.NOT_READY_TO_SWITCH_ON: 0x0000,
    S.SWITCH_ON_DISABLED: 0x0040,
    S.READY_TO_SWITCH_ON: 0x0021,
    S.SWITCHED_ON: 0x0023 | SW_VOLTAGE_ENABLED,
    S.OPERATION_ENABLED: 0x0027 | SW_VOLTAGE_ENABLED,
    S.QUICK_STOP_ACTIVE: 0x0007 | SW_VOLTAGE_ENABLED,
    S.FAULT_REACTION_ACTIVE: 0x000F,
    S.FAULT: 0x0008,
}


def state_from_statusword(statusword: int) -> Cia402State:
    """Decode the power state from a statusword (CiA 402-2 table 30); UNKNOWN for a reserved pattern."""
    for mask, value, state in _CODING:
        if statusword & mask == value:
            return state
    return S.UNKNOWN


def statusword_for(state: Cia402State, extra_bits: int = 0) -> int:
    """Statusword a drive reports in ``state`` (remote bit 9 set: the drive obeys the CAN controlword)."""
    return _STATUSWORD[state] | SW_REMOTE | extra_bits


def _is(cw: int, mask: int, value: int) -> bool:
    return cw & mask == value


def next_state(state: Cia402State, controlword: int, previous_controlword: int) -> Cia402State:
    """Device-side transition for a received controlword (CiA 402-2 table 28 command coding, figure 16).

    Implemented: 2 shutdown, 3 switch on, 3+4 switch on + enable operation, 4 enable operation, 5 disable
    operation, 6/8 shutdown, 7/9/10/12 disable voltage, 7/10/11 quick stop, 15 fault reset (rising edge of
    bit 7).
    Not implemented on purpose: 16 (QUICK STOP ACTIVE -> OPERATION ENABLED): a drive that quick-stopped stays
    stopped until the master walks it through SWITCH ON DISABLED again (quick stop option code 6 behaviour
    with
    re-enable only via disable voltage), so a stale "enable" controlword can never restart motion.
    Transitions 1 (automatic), 13 (internal fault) and 14 (fault reaction done) are the drive's own.
    """
    cw = controlword
    disable_voltage = _is(cw, 0x0082, 0x0000)  # 0xxx xx0x
    quick_stop = _is(cw, 0x0086, 0x0002)  # 0xxx x01x
    shutdown = _is(cw, 0x0087, 0x0006)  # 0xxx x110
    switch_on = _is(cw, 0x008F, 0x0007)  # 0xxx 0111
    enable_op = _is(cw, 0x008F, 0x000F)  # 0xxx 1111
    if state is S.FAULT:
        if cw & CW_FAULT_RESET and not previous_controlword & CW_FAULT_RESET:
            return S.SWITCH_ON_DISABLED  # 15
        return state
    if state is S.SWITCH_ON_DISABLED:
        return S.READY_TO_SWITCH_ON if shutdown else state  # 2
    if state is S.READY_TO_SWITCH_ON:
        if disable_voltage or quick_stop:
            return S.SWITCH_ON_DISABLED  # 7
        if switch_on:
            return S.SWITCHED_ON  # 3
        if enable_op:
            return S.OPERATION_ENABLED  # 3 + 4
        return state
    if state is S.SWITCHED_ON:
        if disable_voltage or quick_stop:
            return S.SWITCH_ON_DISABLED  # 10
        if shutdown:
            return S.READY_TO_SWITCH_ON  # 6
        if enable_op:
            return S.OPERATION_ENABLED  # 4
        return state
    if state is S.OPERATION_ENABLED:
        if disable_voltage:
            return S.SWITCH_ON_DISABLED  # 9
        if quick_stop:
            return S.QUICK_STOP_ACTIVE  # 11
        if shutdown:
            return S.READY_TO_SWITCH_ON  # 8
        if switch_on:
            return S.SWITCHED_ON  # 5
        return state
    if state is S.QUICK_STOP_ACTIVE:
        return S.SWITCH_ON_DISABLED if disable_voltage else state  # 12
    return state


def controlword_toward_enabled(state: Cia402State) -> int:
    """The master's next controlword on the way to OPERATION ENABLED (one transition per cycle).

    QUICK STOP ACTIVE is left through disable voltage (12); FAULT needs an explicit reset, so this returns
    disable voltage there (the reset edge is the caller's decision, never automatic).
    """
    if state is S.SWITCH_ON_DISABLED:
        return CMD_SHUTDOWN
    if state is S.READY_TO_SWITCH_ON:
        return CMD_SWITCH_ON
    if state in (S.SWITCHED_ON, S.OPERATION_ENABLED):
        return CMD_ENABLE_OPERATION
    return CMD_DISABLE_VOLTAGE
