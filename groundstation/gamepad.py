"""Operator input devices: a gamepad through SDL2's game-controller API (via pygame), or the keyboard.

SDL's game-controller layer maps common pads (Xbox, PlayStation, Switch Pro, most X-input pads) to one layout,
whose button order is the bit order of MANUAL_CONTROL.buttons here (see onboard/link/button_map.py). A mapping
file (SDL gamecontrollerdb lines ``GUID,name,a:b0,b:b1,...``) adds or overrides mappings; ``groundstation
joysticks`` prints each pad's GUID. The paper's Betop BTP-2185T2 works as an X-input pad in its X mode; in
DirectInput mode give it a mapping line with its GUID.

Sticks -> axes: left stick up = x forward, left stick right = y right, right stick up = z up, right stick
right = r clockwise; each shaped by deadband + expo (groundstation/shaping.py). Triggers past half way set
bits 16 (LT) and 17 (RT).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from groundstation.shaping import shape
from onboard.link.button_map import BUTTON_NAMES, bit_of

SDL_BUTTONS = 15            # SDL_CONTROLLER_BUTTON_A .. DPAD_RIGHT (bits 0..14)
TRIGGER_THRESHOLD = 0.5


@dataclass(frozen=True)
class StickShaping:
    deadband: float = 0.08
    expo: float = 0.3


@dataclass(frozen=True)
class InputFrame:
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    r: float = 0.0
    buttons: int = 0

    def held_names(self) -> list[str]:
        return [BUTTON_NAMES[b] for b in range(len(BUTTON_NAMES)) if self.buttons >> b & 1]


def read_mapping_file(path: str | Path) -> list[str]:
    lines = []
    for line in Path(path).read_text().splitlines():
        line = line.strip()
        if line and not line.startswith("#"):
            if line.count(",") < 2:
                raise ValueError(f"{path}: {line!r} is not an SDL mapping (GUID,name,a:b0,...)")
            lines.append(line.rstrip(",") + ",")
    return lines


class GamepadInput:
    """The first SDL game controller, or None from :meth:`open` when there is none."""

    def __init__(self, controller: object, shaping: StickShaping) -> None:
        self.controller = controller
        self.shaping = shaping
        self.name = controller.name

    @classmethod
    def open(cls, shaping: StickShaping, mapping_file: str | Path | None = None) -> GamepadInput | None:
        import pygame
        from pygame._sdl2 import controller

        pygame.joystick.init()
        controller.init()
        mappings = read_mapping_file(mapping_file) if mapping_file else []
        for i in range(pygame.joystick.get_count()):
            guid = pygame.joystick.Joystick(i).get_guid()
            line = next((m for m in mappings if m.split(",", 1)[0] == guid), None)
            if controller.is_controller(i) or line:
                pad = controller.Controller(i)
                if line:
                    pad.set_mapping(line)
                return cls(pad, shaping)
        return None

    def read(self) -> InputFrame:
        import pygame

        c = self.controller

        def axis(a: int) -> float:
            return max(-1.0, c.get_axis(a) / 32767.0)

        s = self.shaping
        x = shape(-axis(pygame.CONTROLLER_AXIS_LEFTY), s.deadband, s.expo)
        y = shape(axis(pygame.CONTROLLER_AXIS_LEFTX), s.deadband, s.expo)
        z = shape(-axis(pygame.CONTROLLER_AXIS_RIGHTY), s.deadband, s.expo)
        r = shape(axis(pygame.CONTROLLER_AXIS_RIGHTX), s.deadband, s.expo)
        bits = sum(1 << b for b in range(SDL_BUTTONS) if c.get_button(b))
        if axis(pygame.CONTROLLER_AXIS_TRIGGERLEFT) > TRIGGER_THRESHOLD:
            bits |= 1 << bit_of("LT")
        if axis(pygame.CONTROLLER_AXIS_TRIGGERRIGHT) > TRIGGER_THRESHOLD:
            bits |= 1 << bit_of("RT")
        return InputFrame(x, y, z, r, bits)


# keyboard fallback: key name -> axis (sign) or button
KEY_AXES = {"w": ("x", 1.0), "s": ("x", -1.0), "d": ("y", 1.0), "a": ("y", -1.0),
            "r": ("z", 1.0), "f": ("z", -1.0), "e": ("r", 1.0), "q": ("r", -1.0)}
KEY_BUTTONS = {"space": "LB", "1": "A", "2": "B", "3": "X", "4": "Y", "escape": "GUIDE",
               "backspace": "BACK", "return": "START", "tab": "RB", "up": "DPAD_UP", "down": "DPAD_DOWN",
               "left": "DPAD_LEFT", "right": "DPAD_RIGHT", "z": "LT", "c": "RT", "l": "LSTICK", "k": "RSTICK"}
KEYBOARD_HELP = ("keys: W/S fwd/back  A/D left/right  R/F up/down  Q/E yaw  SPACE deadman(LB)  "
                 "1-4 A/B/X/Y  TAB RB  RETURN start  ESC e-stop  BACKSPACE reset  arrows d-pad")


class KeyboardInput:
    """Full deflection while a key is down (needs the HUD window to have focus)."""

    name = "keyboard"

    def read(self) -> InputFrame:
        import pygame

        pressed = pygame.key.get_pressed()
        axes = {"x": 0.0, "y": 0.0, "z": 0.0, "r": 0.0}
        for key, (ax, sign) in KEY_AXES.items():
            if pressed[pygame.key.key_code(key)]:
                axes[ax] += sign
        bits = 0
        for key, button in KEY_BUTTONS.items():
            if pressed[pygame.key.key_code(key)]:
                bits |= 1 << bit_of(button)
        return InputFrame(buttons=bits, **{k: max(-1.0, min(1.0, v)) for k, v in axes.items()})
