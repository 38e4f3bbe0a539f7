"""Scripted operator sessions (``groundstation --script FILE``): a timed sequence in TOML or JSON.

    duration_s = 6.0            # optional; default: last step + 1 s, then wait for pending commands
    [[step]]
    at_s = 0.0
    sticks = { x = 0.0, y = 0.0, z = 0.0, r = 0.0 }   # held from this step on, in [-1, 1]
    hold = ["LB"]                                     # buttons held from this step on (SDL names)
    [[step]]
    at_s = 0.5
    command = "arm"             # or { name = "preset", arm = "long", preset = "extended" }, "param WALL_0_XMAX 0.5"
    [[step]]
    at_s = 1.0
    press = ["A"]                                     # down for ``press_s`` (default 0.1 s), then up

JSON: the same keys, ``{"duration_s": 6, "step": [{"at_s": 0, ...}]}``. Sticks are the values sent (no
deadband/expo: a script says what the operator means).
"""

from __future__ import annotations

import json
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from groundstation.actions import AnyName, action_command, param_action
from groundstation.gamepad import InputFrame
from onboard.link.button_map import bit_of


class ScriptError(ValueError):
    """The script file is malformed; the message names the step and key."""


@dataclass(frozen=True)
class Step:
    at_s: float
    sticks: dict[str, float] | None = None
    hold: tuple[str, ...] | None = None
    press: tuple[str, ...] = ()
    press_s: float = 0.1
    command: object | None = None


@dataclass
class Script:
    steps: list[Step]
    duration_s: float
    _next: int = 0
    _sticks: dict[str, float] = field(default_factory=lambda: dict.fromkeys("xyzr", 0.0))
    _hold: int = 0
    _presses: list[tuple[float, int]] = field(default_factory=list)

    def advance(self, t_s: float) -> tuple[InputFrame, list[object]]:
        """Input frame at script time ``t_s`` and the commands whose step became due."""
        commands = []
        while self._next < len(self.steps) and self.steps[self._next].at_s <= t_s:
            step = self.steps[self._next]
            self._next += 1
            if step.sticks is not None:
                self._sticks.update(step.sticks)
            if step.hold is not None:
                self._hold = _bits(step.hold)
            if step.press:
                self._presses.append((step.at_s + step.press_s, _bits(step.press)))
            if step.command is not None:
                commands.append(step.command)
        self._presses = [(end, b) for end, b in self._presses if end > t_s]
        bits = self._hold
        for _, b in self._presses:
            bits |= b
        return InputFrame(buttons=bits, **self._sticks), commands

    def finished(self, t_s: float) -> bool:
        return t_s >= self.duration_s


def _bits(names: tuple[str, ...]) -> int:
    return sum(1 << bit_of(n) for n in names)


def load_script(path: str | Path) -> Script:
    path = Path(path)
    try:
        text = path.read_text()
        data = json.loads(text) if path.suffix == ".json" else tomllib.loads(text)
    except (OSError, ValueError) as e:
        raise ScriptError(f"cannot read script {path}: {e}") from e
    return parse_script(data, str(path))


def parse_script(data: dict, where: str = "script") -> Script:
    raw_steps = data.get("step", [])
    if not isinstance(raw_steps, list):
        raise ScriptError(f"{where}: 'step' must be a list of tables")
    steps = []
    for i, s in enumerate(raw_steps):
        w = f"{where}: step {i}"
        if not isinstance(s, dict) or "at_s" not in s:
            raise ScriptError(f"{w}: needs at_s")
        unknown = set(s) - {"at_s", "sticks", "hold", "press", "press_s", "command"}
        if unknown:
            raise ScriptError(f"{w}: unknown key(s) {', '.join(sorted(unknown))}")
        sticks = s.get("sticks")
        if sticks is not None:
            if not isinstance(sticks, dict) or set(sticks) - set("xyzr"):
                raise ScriptError(f"{w}: sticks must be a table of x, y, z, r")
            for k, v in sticks.items():
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not -1.0 <= v <= 1.0:
                    raise ScriptError(f"{w}: sticks.{k} = {v!r} must be a number in [-1, 1]")
            sticks = {k: float(v) for k, v in sticks.items()}
        try:
            hold = tuple(s["hold"]) if "hold" in s else None
            press = tuple(s.get("press", ()))
            _bits(hold or ())
            _bits(press)
            if "command" in s:
                if param_action(s["command"]) is None:
                    action_command(s["command"], AnyName())   # names are the vehicle's: looked up when sent
        except (ValueError, TypeError) as e:
            raise ScriptError(f"{w}: {e}") from e
        steps.append(Step(float(s["at_s"]), sticks, hold, press, float(s.get("press_s", 0.1)),
                          s.get("command")))
    steps.sort(key=lambda st: st.at_s)
    last = steps[-1].at_s if steps else 0.0
    return Script(steps, float(data.get("duration_s", last + 1.0)))
