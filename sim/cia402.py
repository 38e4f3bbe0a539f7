"""The twin's CiA 402 device state machine (CiA 402-2 v4.1, 6.3 "Finite state automaton"), device side.

States are coded in the statusword as in table 30; commands are decoded from the controlword as in table 28.
Transitions implemented: 1 (init done), 2..12 on commands, 13 (fault), 14 (fault reaction done, by the drive),
15 (fault reset, rising edge of bit 7) and 16 (QUICK STOP ACTIVE -> OPERATION ENABLED on "enable operation",
allowed only with quick stop option code 5..8, i.e. when the drive stays in QUICK STOP ACTIVE after the ramp).

What the power stage does on each transition that leaves OPERATION ENABLED (the option codes 0x605A,
0x605B, 0x605C, 0x605E) is the drive's business (``sim/drive.py``); this module only names the states and
decodes the commands.
"""

from __future__ import annotations

from enum import Enum


class State(Enum):
    NOT_READY_TO_SWITCH_ON = "NOT_READY_TO_SWITCH_ON"
    SWITCH_ON_DISABLED = "SWITCH_ON_DISABLED"
    READY_TO_SWITCH_ON = "READY_TO_SWITCH_ON"
    SWITCHED_ON = "SWITCHED_ON"
    OPERATION_ENABLED = "OPERATION_ENABLED"
    QUICK_STOP_ACTIVE = "QUICK_STOP_ACTIVE"
    FAULT_REACTION_ACTIVE = "FAULT_REACTION_ACTIVE"
    FAULT = "FAULT"


class Command(Enum):
    """Device control commands (table 28) plus NONE for a pattern that commands nothing."""

    SHUTDOWN = "shutdown"
    SWITCH_ON = "switch on"
    ENABLE_OPERATION = "enable operation"
    DISABLE_VOLTAGE = "disable voltage"
    QUICK_STOP = "quick stop"
    DISABLE_OPERATION = "disable operation"
    NONE = "none"


# statusword bits 0..6 per state (table 30); bit 4 "voltage enabled" and bit 5 "quick stop" where they are set
_SW = {
    State.NOT_READY_TO_SWITCH_ON: 0b0000000,
    State.SWITCH_ON_DISABLED: 0b1000000,
    State.READY_TO_SWITCH_ON: 0b0100001,
    State.SWITCHED_ON: 0b0110011,
    State.OPERATION_ENABLED: 0b0110111,
    State.QUICK_STOP_ACTIVE: 0b0010111,
    State.FAULT_REACTION_ACTIVE: 0b0011111,
    State.FAULT: 0b0001000,
}
SW_WARNING = 1 << 7
SW_REMOTE = 1 << 9
SW_TARGET_REACHED = 1 << 10
SW_INTERNAL_LIMIT = 1 << 11
SW_OP_SPECIFIC_12 = 1 << 12  # CSP/CSV: drive follows the command value; homing: homing attained
SW_OP_SPECIFIC_13 = 1 << 13  # CSP: following error; homing: homing error
SW_BRAKE_APPLIED = 1 << 14  # manufacturer-specific (both twin EDS): holding brake applied

CW_FAULT_RESET = 1 << 7
CW_HOMING_START = 1 << 4  # homing mode: operation mode specific bit 4, rising edge starts homing


def statusword(state: State) -> int:
    return _SW[state] | SW_REMOTE


def decode(controlword: int) -> Command:
    """Table 28 command coding; bit 7 (fault reset) is handled by :func:`next_state` as an edge."""
    low = controlword & 0x0F
    if controlword & CW_FAULT_RESET:
        return Command.NONE  # with bit 7 set the drive looks at the reset edge only
    if low & 0b0010 == 0:
        return Command.DISABLE_VOLTAGE  # xxxx xx0x
    if low & 0b0110 == 0b0010:
        return Command.QUICK_STOP  # xxxx x01x
    if low & 0b0111 == 0b0110:
        return Command.SHUTDOWN  # xxxx x110
    if low == 0b0111:
        return Command.SWITCH_ON
    if low == 0b1111:
        return Command.ENABLE_OPERATION
    return Command.NONE


_S = State
# (state, command) -> (new state, transition number) of CiA 402-2 figure 12, built once (a dict built on every
# call hashed 28 enum members per drive and SYNC: the twin's largest cost after physics)
_TRANSITIONS: dict[tuple[State, Command], tuple[State, int]] = {
    (_S.SWITCH_ON_DISABLED, Command.SHUTDOWN): (_S.READY_TO_SWITCH_ON, 2),
    (_S.READY_TO_SWITCH_ON, Command.SWITCH_ON): (_S.SWITCHED_ON, 3),
    (_S.READY_TO_SWITCH_ON, Command.ENABLE_OPERATION): (_S.OPERATION_ENABLED, 34),  # 3 then 4
    (_S.SWITCHED_ON, Command.ENABLE_OPERATION): (_S.OPERATION_ENABLED, 4),
    (_S.OPERATION_ENABLED, Command.SWITCH_ON): (_S.SWITCHED_ON, 5),
    (_S.SWITCHED_ON, Command.SHUTDOWN): (_S.READY_TO_SWITCH_ON, 6),
    (_S.READY_TO_SWITCH_ON, Command.DISABLE_VOLTAGE): (_S.SWITCH_ON_DISABLED, 7),
    (_S.READY_TO_SWITCH_ON, Command.QUICK_STOP): (_S.SWITCH_ON_DISABLED, 7),
    (_S.OPERATION_ENABLED, Command.SHUTDOWN): (_S.READY_TO_SWITCH_ON, 8),
    (_S.OPERATION_ENABLED, Command.DISABLE_VOLTAGE): (_S.SWITCH_ON_DISABLED, 9),
    (_S.SWITCHED_ON, Command.DISABLE_VOLTAGE): (_S.SWITCH_ON_DISABLED, 10),
    (_S.SWITCHED_ON, Command.QUICK_STOP): (_S.SWITCH_ON_DISABLED, 10),
    (_S.OPERATION_ENABLED, Command.QUICK_STOP): (_S.QUICK_STOP_ACTIVE, 11),
    (_S.QUICK_STOP_ACTIVE, Command.DISABLE_VOLTAGE): (_S.SWITCH_ON_DISABLED, 12),
}


def next_state(state: State, controlword: int, previous: int, quick_stop_option: int) -> tuple[State, int | None]:
    """(new state, transition number or None) for a received controlword; the drive decides the power stage."""
    if state is State.FAULT:
        if controlword & CW_FAULT_RESET and not previous & CW_FAULT_RESET:
            return State.SWITCH_ON_DISABLED, 15
        return state, None
    if state in (State.FAULT_REACTION_ACTIVE, State.NOT_READY_TO_SWITCH_ON):
        return state, None
    cmd = decode(controlword)
    s = State
    hit = _TRANSITIONS.get((state, cmd))
    if hit is not None:
        return hit
    if state is s.QUICK_STOP_ACTIVE and cmd is Command.ENABLE_OPERATION and 5 <= quick_stop_option <= 8:
        return s.OPERATION_ENABLED, 16
    return state, None
