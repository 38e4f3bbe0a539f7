"""COMMAND_LONG / COMMAND_INT -> :class:`Command` for the service (https://mavlink.io/en/services/command.html).

Handled here (the service decides and answers with ``MavlinkEndpoint.ack``):

| MAV_CMD | kind | parameters |
| --- | --- | --- |
| COMPONENT_ARM_DISARM (400) | ``arm`` / ``disarm`` | param1 1 arm, 0 disarm; param2 21196 = force |
| ARM_DISARM (400) param1 0, param2 21196 | ``estop`` (detail ``kill``) | MAVSDK ``kill()``, QGC emergency stop |
| DO_SET_MODE (176) | ``set_mode`` | param1 MAV_MODE_FLAG_CUSTOM_MODE_ENABLED (or NaN), param2 mode |
| DO_FLIGHTTERMINATION (185) | ``estop`` / ``estop_reset`` | param1 > 0.5 e-stop, else release |
| USER_1 = DUALARM_CMD_PRESET_SWITCH (31010) | ``preset`` | param1 arm (0 long 1 short 2 both), param2 |
| USER_2 = DUALARM_CMD_FAULT_RESET (31011) | ``fault_reset`` | |
| USER_3 = DUALARM_CMD_HOME (31012) | ``home`` | param1 joint index (DUALARM_JOINT_STATE order); NaN or -1: all |
| COMMAND_CANCEL (message #80) of a running command | ``cancel`` | ``cancels`` = the running command |

NaN means "not given" (command protocol: a reserved or unused parameter may be NaN; MAVSDK sends NaN in
every parameter it does not use). So a parameter this table does not name is never looked at, and an
optional one (DO_SET_MODE param1, the force flag) reads NaN as its default. A required parameter must be
finite and valid, or the command is answered MAV_RESULT_DENIED (invalid parameters: a retry cannot work).

The endpoint itself answers MAV_CMD_REQUEST_MESSAGE (512), SET/GET_MESSAGE_INTERVAL (511/510),
REQUEST_PROTOCOL_VERSION (519) and REQUEST_AUTOPILOT_CAPABILITIES (520); anything else is answered
MAV_RESULT_UNSUPPORTED.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

from onboard.link.constants import (
    ARM_DISARM_FORCE_MAGIC,
    MAV_CMD_COMPONENT_ARM_DISARM,
    MAV_CMD_DO_FLIGHTTERMINATION,
    MAV_CMD_DO_SET_MODE,
    MAV_CMD_GET_MESSAGE_INTERVAL,
    MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
    MAV_CMD_REQUEST_MESSAGE,
    MAV_CMD_REQUEST_PROTOCOL_VERSION,
    MAV_CMD_SET_MESSAGE_INTERVAL,
)
from onboard.link.modes import CMD_FAULT_RESET, CMD_HOME, CMD_PRESET_SWITCH, MODE_NAMES
from onboard.link.telemetry import JOINT_NAMES

CMD_ARM_DISARM = MAV_CMD_COMPONENT_ARM_DISARM
CMD_DO_SET_MODE = MAV_CMD_DO_SET_MODE
CMD_FLIGHTTERMINATION = MAV_CMD_DO_FLIGHTTERMINATION
CMD_REQUEST_MESSAGE = MAV_CMD_REQUEST_MESSAGE
CMD_REQUEST_PROTOCOL_VERSION = MAV_CMD_REQUEST_PROTOCOL_VERSION
CMD_REQUEST_AUTOPILOT_CAPABILITIES = MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES
CMD_SET_MESSAGE_INTERVAL = MAV_CMD_SET_MESSAGE_INTERVAL
CMD_GET_MESSAGE_INTERVAL = MAV_CMD_GET_MESSAGE_INTERVAL
FORCE_MAGIC = ARM_DISARM_FORCE_MAGIC

SERVICE_COMMANDS = (
    CMD_ARM_DISARM, CMD_DO_SET_MODE, CMD_FLIGHTTERMINATION, CMD_PRESET_SWITCH, CMD_FAULT_RESET, CMD_HOME)
ENDPOINT_COMMANDS = (CMD_REQUEST_MESSAGE, CMD_REQUEST_PROTOCOL_VERSION, CMD_REQUEST_AUTOPILOT_CAPABILITIES,
                     CMD_SET_MESSAGE_INTERVAL, CMD_GET_MESSAGE_INTERVAL)
CANCELLABLE_COMMANDS = (CMD_PRESET_SWITCH,)

_tokens = itertools.count(1)


class CommandRejected(ValueError):
    """The command's parameters are invalid; answered MAV_RESULT_DENIED with this reason in STATUSTEXT."""


@dataclass(frozen=True)
class Command:
    kind: str                      # arm, disarm, set_mode, estop, estop_reset, preset, fault_reset, home, cancel
    command_id: int                # MAV_CMD value (cancel: the id of the command to cancel)
    source_sysid: int
    source_compid: int
    received_s: float              # time.monotonic() at arrival
    mode: int | None = None        # set_mode: custom mode (0 cartesian, 1 joint, 2 base)
    arm: int | None = None         # preset: 0 long, 1 short, 2 both
    preset: int | None = None      # preset: 0 folded, 1 extended, >= 2 index of a configured preset
    force: bool = False            # arm/disarm with param2 = 21196
    joint: str | None = None       # home: the joint to reference (None: every unreferenced one)
    params: tuple[float, ...] = ()  # param1..param7 as received (for retry detection)
    token: int = field(default_factory=lambda: next(_tokens))
    detail: str = ""               # where it came from when that matters (estop: "kill", "gamepad button")
    cancels: Command | None = None  # cancel: the running command it asks to stop


def given(value: float) -> bool:
    """A parameter is given unless it is NaN (the command protocol's "not used")."""
    return not math.isnan(value)


def command_params(msg: object) -> tuple[float, ...]:
    if msg.get_type() == "COMMAND_INT":
        return (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z)
    return (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)


def retry_key(sysid: int, compid: int, command_id: int, params: tuple[float, ...]) -> tuple:
    """Same sender, command and parameters: a retry of the same command, not a new one."""
    return (sysid, compid, command_id, tuple(round(p, 6) if math.isfinite(p) else repr(p) for p in params))


def required_int(name: str, value: float, allowed: range | tuple[int, ...] | dict) -> int:
    """A required integer parameter: finite, integral and in ``allowed``, else :class:`CommandRejected`."""
    if not math.isfinite(value) or value != math.floor(value) or int(value) not in allowed:
        shown = "NaN (not given)" if math.isnan(value) else f"{value:g}"
        raise CommandRejected(f"{name} must be one of {_describe(allowed)}, got {shown}")
    return int(value)


def _describe(allowed: range | tuple[int, ...] | dict) -> str:
    if isinstance(allowed, range):
        return f"{allowed.start}..{allowed.stop - 1}"
    return "/".join(str(v) for v in allowed)


def parse_command(msg: object, now_s: float, joints: Sequence[str] = JOINT_NAMES, arms: int = 2) -> Command:
    """Service command from a COMMAND_LONG/COMMAND_INT; raises :class:`CommandRejected` on bad parameters.
    ``joints``: the vehicle's joint list (DUALARM_JOINT_STATE order, ``RobotInfo.joints``); ``arms``: how many
    arms it has (DUALARM_ARM: 0..arms-1, 2 both arms of two, 255 every arm)."""
    cmd = int(msg.command)
    p1, p2 = float(msg.param1), float(msg.param2)
    common = dict(command_id=cmd, source_sysid=msg.get_srcSystem(), source_compid=msg.get_srcComponent(),
                  received_s=now_s, params=command_params(msg))
    if cmd == CMD_ARM_DISARM:
        arm = required_int("arm/disarm: param1 (1 arm, 0 disarm)", p1, (0, 1))
        force = p2 == FORCE_MAGIC                  # optional: NaN or anything else is "not forced"
        if arm == 0 and force:                     # MAVSDK kill(), QGroundControl's emergency stop
            return Command("estop", force=True, detail="kill (COMPONENT_ARM_DISARM 0 with 21196)", **common)
        return Command("arm" if arm == 1 else "disarm", force=force, **common)
    if cmd == CMD_DO_SET_MODE:
        mode = required_int("set mode: param2 (custom mode)", p2, MODE_NAMES)
        return Command("set_mode", mode=mode, **common)
    if cmd == CMD_FLIGHTTERMINATION:
        if not math.isfinite(p1):
            raise CommandRejected("flight termination: param1 must be 1 (e-stop) or 0 (release), "
                                  f"got {p1:g}")
        return Command("estop" if p1 > 0.5 else "estop_reset", detail="DO_FLIGHTTERMINATION", **common)
    if cmd == CMD_PRESET_SWITCH:
        arm = required_int(f"preset switch: param1 (arm: 0..{arms - 1}{', 2 both' if arms == 2 else ''}, 255 all)",
                           p1, (*range(3 if arms == 2 else arms), 255))
        preset = required_int("preset switch: param2 (preset)", p2, range(256))
        return Command("preset", arm=arm, preset=preset, **common)
    if cmd == CMD_FAULT_RESET:
        return Command("fault_reset", **common)
    if cmd == CMD_HOME:
        if not given(p1) or p1 == -1:
            return Command("home", **common)
        index = required_int(f"home: param1 (joint index 0..{len(joints) - 1}, or NaN / -1 for all)", p1,
                             range(len(joints)))
        return Command("home", joint=joints[index], **common)
    raise CommandRejected(f"command {cmd} is not supported")


def cancel_command(running: Command, sysid: int, compid: int, now_s: float) -> Command:
    """COMMAND_CANCEL of ``running`` from (``sysid``, ``compid``)."""
    return Command("cancel", running.command_id, sysid, compid, now_s, detail="COMMAND_CANCEL", cancels=running)


def button_estop(sysid: int, compid: int, now_s: float) -> Command:
    """The e-stop button's rising edge on the gamepad of a station that does not own the robot."""
    return Command("estop", 0, sysid, compid, now_s, detail="gamepad button (MANUAL_CONTROL) of a non-owner")
