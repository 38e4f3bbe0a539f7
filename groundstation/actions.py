"""Operator actions by name -> COMMAND_LONG (command id, params), per onboard/link/commands.py."""

from __future__ import annotations

from collections.abc import Mapping

from onboard.link.commands import CMD_ARM_DISARM, CMD_DO_SET_MODE, CMD_FLIGHTTERMINATION
from onboard.link.modes import (
    ARM_NAMES,
    CMD_FAULT_RESET,
    CMD_HOME,
    CMD_PRESET_SWITCH,
    MODE_BY_NAME,
    MODE_NAMES,
    PRESET_NAMES,
)
from onboard.link.telemetry import JOINT_NAMES

MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
ARM_BY_NAME = {"long": 0, "long_arm": 0, "short": 1, "short_arm": 1, "both": 2}
PRESET_BY_NAME = {v: k for k, v in PRESET_NAMES.items()}
JOINT_INDEX = {n: i for i, n in enumerate(JOINT_NAMES)}


class UnknownActionError(ValueError):
    """The script or key names an action that does not exist; the message lists the ones that do."""


def _index(value: object, by_name: Mapping[str, int], what: str) -> int:
    if isinstance(value, bool):
        raise UnknownActionError(f"{what} {value!r}: use a name or an integer")
    if isinstance(value, int):
        return value
    if isinstance(value, str) and value in by_name:
        return by_name[value]
    raise UnknownActionError(f"{what} {value!r}: use one of {', '.join(sorted(by_name))} or an integer")


def action_command(action: str | Mapping[str, object]) -> tuple[str, int, tuple[float, ...]]:
    """``"arm"``, ``"disarm"``, ``"estop"``, ``"estop_reset"``, ``"fault_reset"``, ``"home [joint]"``,
    ``"mode joint"`` or a table ``{name = "mode", mode = "joint"}`` /
    ``{name = "preset", arm = "long", preset = "extended"}``."""
    if isinstance(action, str):
        parts = action.split()
        spec: dict[str, object] = {"name": parts[0]} if parts else {"name": ""}
        if parts[:1] == ["mode"] and len(parts) == 2:
            spec["mode"] = parts[1]
        if parts[:1] == ["home"] and len(parts) == 2:
            spec["joint"] = parts[1]
        if parts[:1] == ["preset"] and len(parts) == 3:
            spec["arm"], spec["preset"] = parts[1], parts[2]
    else:
        spec = dict(action)
    name = spec.get("name")
    if name == "arm":
        return "arm", CMD_ARM_DISARM, (1.0,)
    if name == "disarm":
        return "disarm", CMD_ARM_DISARM, (0.0,)
    if name == "estop":
        return "estop", CMD_FLIGHTTERMINATION, (1.0,)
    if name == "estop_reset":
        return "estop_reset", CMD_FLIGHTTERMINATION, (0.0,)
    if name == "fault_reset":
        return "fault_reset", CMD_FAULT_RESET, ()
    if name == "home":   # every unreferenced joint, or {name = "home", joint = N} (DUALARM_JOINT_STATE index)
        joint = spec.get("joint")
        if joint is None:
            return "home", CMD_HOME, (-1.0,)
        return f"home {joint}", CMD_HOME, (float(_index(joint, JOINT_INDEX, "joint")),)
    if name == "mode":
        mode = _index(spec.get("mode"), MODE_BY_NAME, "mode")
        params = (float(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(mode))
        return f"mode {MODE_NAMES.get(mode, mode)}", CMD_DO_SET_MODE, params
    if name == "preset":
        arm = _index(spec.get("arm", "long"), ARM_BY_NAME, "arm")
        preset = _index(spec.get("preset"), PRESET_BY_NAME, "preset")
        params = (float(arm), float(preset))
        if "seed" in spec:  # param3: seed of a random safe configuration (preset "random")
            params += (float(_index(spec["seed"], {}, "seed")),)
        return f"preset {ARM_NAMES.get(arm, arm)} {preset}", CMD_PRESET_SWITCH, params
    raise UnknownActionError(f"unknown action {name!r}; use arm, disarm, estop, estop_reset, fault_reset, "
                             "home [joint], mode <cartesian|joint|base>, preset <long|short|both> <folded|extended|N>")
