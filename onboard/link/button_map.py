"""Button bit -> function, through ArduSub-style ``BTNn_FN`` parameters.

Bits follow SDL's game-controller button order (SDL_GameControllerButton): 0 A, 1 B, 2 X, 3 Y, 4 BACK,
5 GUIDE, 6 START, 7 left stick, 8 right stick, 9 LB, 10 RB, 11-14 d-pad up/down/left/right, 15 MISC1;
bits 16 and 17 (in MANUAL_CONTROL ``buttons2``) carry the left and right trigger pulled past half way.
The value of ``BTNn_FN`` is the index of the function in ``onboard.teleop.operator_input.BUTTON_FUNCTIONS``
(0 = none).
"""

from __future__ import annotations

from onboard.link.params import ParamStore
from onboard.teleop.operator_input import BUTTON_FUNCTIONS

N_BUTTONS = 32                       # buttons (bits 0-15) + buttons2 (bits 16-31)

BUTTON_NAMES = ("A", "B", "X", "Y", "BACK", "GUIDE", "START", "LSTICK", "RSTICK", "LB", "RB",
                "DPAD_UP", "DPAD_DOWN", "DPAD_LEFT", "DPAD_RIGHT", "MISC1", "LT", "RT")

DEFAULT_FUNCTIONS: dict[str, str] = {
    "A": "mode_cartesian", "B": "mode_joint", "X": "preset_folded", "Y": "preset_extended",
    "BACK": "estop_reset", "GUIDE": "estop", "START": "arm_toggle", "LSTICK": "mode_base",
    "RSTICK": "fault_reset", "LB": "deadman", "RB": "select_other_arm",
    "DPAD_UP": "track_forward", "DPAD_DOWN": "track_backward", "DPAD_LEFT": "track_left",
    "DPAD_RIGHT": "track_right", "LT": "gripper_close", "RT": "gripper_open",
}


def bit_of(button: str) -> int:
    """Bit index of an SDL button name (``"LB"`` -> 9)."""
    try:
        return BUTTON_NAMES.index(button.upper())
    except ValueError:
        raise ValueError(f"unknown button {button!r}; known: {', '.join(BUTTON_NAMES)}") from None


def param_name(bit: int) -> str:
    return f"BTN{bit}_FN"


def register_button_params(store: ParamStore) -> None:
    for bit in range(N_BUTTONS):
        button = BUTTON_NAMES[bit] if bit < len(BUTTON_NAMES) else f"bit {bit}"
        fn = DEFAULT_FUNCTIONS.get(button, "none")
        store.register(param_name(bit), BUTTON_FUNCTIONS.index(fn), ptype=int, minimum=0,
                       maximum=len(BUTTON_FUNCTIONS) - 1,
                       description=f"function of button {button}: index in {'/'.join(BUTTON_FUNCTIONS)}")


def functions_from_store(store: ParamStore) -> tuple[str, ...]:
    """Function name of each of the 32 bits, as the parameters say now."""
    return tuple(BUTTON_FUNCTIONS[int(store.get(param_name(bit)))] for bit in range(N_BUTTONS))


def default_functions() -> tuple[str, ...]:
    return tuple(DEFAULT_FUNCTIONS.get(BUTTON_NAMES[b] if b < len(BUTTON_NAMES) else "", "none")
                 for b in range(N_BUTTONS))


def functions_of_bits(bits: int, functions: tuple[str, ...]) -> frozenset[str]:
    return frozenset(functions[b] for b in range(N_BUTTONS) if bits >> b & 1 and functions[b] != "none")
