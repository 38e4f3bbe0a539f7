"""Operator actions by name -> COMMAND_LONG (command id, params), per onboard/link/commands.py."""

from __future__ import annotations

from collections.abc import Callable, Mapping

from onboard.link.commands import CMD_ARM_DISARM, CMD_DO_SET_MODE, CMD_FLIGHTTERMINATION
from onboard.link.modes import (
    ARM_ALL,
    ARM_BOTH,
    CMD_FAULT_RESET,
    CMD_HOME,
    CMD_PRESET_SWITCH,
    MODE_BY_NAME,
    MODE_NAMES,
    PRESET_NAMES,
    PRESET_RANDOM,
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


class AnyName(dict):
    """For checking a script before a vehicle has described itself: every joint, arm and preset name is taken
    (as 0); the names are looked up when the step is sent."""

    def __contains__(self, key: object) -> bool:
        return isinstance(key, str)

    def __getitem__(self, key: object) -> int:
        return 0


def _vehicle_names(vehicle: object | None) -> tuple[dict[str, int], dict[str, int], Callable[[int], dict]]:
    """(joint index, arm index, preset index of an arm) by name: the vehicle's (a ``HudState`` that has heard
    its DUALARM_ROBOT_INFO), else the project robot's."""
    if isinstance(vehicle, AnyName):
        return vehicle, vehicle, lambda arm: vehicle
    if vehicle is None:
        return JOINT_INDEX, ARM_BY_NAME, lambda arm: PRESET_BY_NAME
    arms = {n: i for i, n in enumerate(vehicle.arm_names)}
    if len(arms) == 2:
        arms["both"] = ARM_BOTH
    arms["all"] = ARM_ALL
    if tuple(vehicle.arm_names) == ("long_arm", "short_arm"):
        arms |= ARM_BY_NAME

    def presets(arm: int) -> dict[str, int]:
        index = 0 if arm in (ARM_BOTH, ARM_ALL) and arm >= len(vehicle.arm_names) else arm
        return {n: i for i, n in enumerate(vehicle.preset_names(index))} | {"random": PRESET_RANDOM}
    return {n: i for i, n in enumerate(vehicle.joint_names)}, arms, presets


def param_action(action: str | Mapping[str, object]) -> tuple[str, float] | None:
    """``"param NAME VALUE"`` or ``{name = "param", id = "WALL_0_XMAX", value = 0.5}``: a PARAM_SET (the
    vehicle checks it and echoes what it took); None for any other action."""
    if isinstance(action, str):
        parts = action.split()
        if parts[:1] != ["param"]:
            return None
        if len(parts) != 3:
            raise UnknownActionError(f"{action!r}: use 'param NAME VALUE'")
        pid, raw = parts[1], parts[2]
    else:
        if action.get("name") != "param":
            return None
        pid, raw = action.get("id"), action.get("value")
    if not isinstance(pid, str) or not 0 < len(pid.encode()) <= 16:
        raise UnknownActionError(f"param id {pid!r}: a parameter name of 1 to 16 characters")
    try:
        value = float(raw)   # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise UnknownActionError(f"param {pid}: value {raw!r} is not a number") from None
    if value != value or value in (float("inf"), float("-inf")):
        raise UnknownActionError(f"param {pid}: value {raw!r} is not finite")
    return pid, value


def _spec(action: str | Mapping[str, object]) -> dict[str, object]:
    """An action as a table (a string's words: ``mode M``, ``home J``, ``preset A P``)."""
    if not isinstance(action, str):
        return dict(action)
    parts = action.split()
    spec: dict[str, object] = {"name": parts[0]} if parts else {"name": ""}
    if parts[:1] == ["mode"] and len(parts) == 2:
        spec["mode"] = parts[1]
    if parts[:1] == ["home"] and len(parts) == 2:
        spec["joint"] = parts[1]
    if parts[:1] == ["preset"] and len(parts) == 3:
        spec["arm"], spec["preset"] = parts[1], parts[2]
    return spec


def names_needed(action: str | Mapping[str, object]) -> bool:
    """Whether ``action`` names a joint, an arm or a preset (not by number): those names are the vehicle's, so
    it is sent once the vehicle has named itself (``GcsLink.command``)."""
    spec = _spec(action)
    keys = {"preset": ("arm", "preset"), "home": ("joint",)}.get(str(spec.get("name")), ())
    return any(isinstance(spec.get(k), str) and not str(spec.get(k)).lstrip("-").isdigit() for k in keys)


def action_command(action: str | Mapping[str, object], vehicle: object | None = None
                   ) -> tuple[str, int, tuple[float, ...]]:
    """``"arm"``, ``"disarm"``, ``"estop"``, ``"estop_reset"``, ``"fault_reset"``, ``"home [joint]"``,
    ``"mode joint"`` or a table ``{name = "mode", mode = "joint"}`` /
    ``{name = "preset", arm = "long", preset = "extended"}``. Joint, arm and preset names are the vehicle's
    (``vehicle``: the ``HudState`` that heard its DUALARM_ROBOT_INFO; None: the project robot's names)."""
    joint_index, arm_index, preset_index = _vehicle_names(vehicle)
    spec = _spec(action)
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
        return f"home {joint}", CMD_HOME, (float(_index(joint, joint_index, "joint")),)
    if name == "mode":
        mode = _index(spec.get("mode"), MODE_BY_NAME, "mode")
        params = (float(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(mode))
        return f"mode {MODE_NAMES.get(mode, mode)}", CMD_DO_SET_MODE, params
    if name == "preset":
        arm = _index(spec.get("arm", 0), arm_index, "arm")
        preset = _index(spec.get("preset"), preset_index(arm), "preset")
        params = (float(arm), float(preset))
        if "seed" in spec:  # param3: seed of a random safe configuration (preset "random")
            params += (float(_index(spec["seed"], {}, "seed")),)
        names = vehicle.arm_names if vehicle is not None and not isinstance(vehicle, AnyName) else ("long_arm",
                                                                                                   "short_arm")
        shown = names[arm] if arm < len(names) else {ARM_BOTH: "both", ARM_ALL: "all"}.get(arm, arm)
        return f"preset {shown} {preset}", CMD_PRESET_SWITCH, params
    raise UnknownActionError(f"unknown action {name!r}; use arm, disarm, estop, estop_reset, fault_reset, "
                             "home [joint], mode <cartesian|joint|base>, preset <long|short|both> <folded|extended|N>")
