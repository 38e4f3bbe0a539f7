"""COMMAND_LONG / COMMAND_INT -> :class:`Command` for the service (https://mavlink.io/en/services/command.html).

Handled here (the service decides and answers with ``MavlinkEndpoint.ack``):

| MAV_CMD | kind | parameters |
| --- | --- | --- |
| COMPONENT_ARM_DISARM (400) | ``arm`` / ``disarm`` | param1 1 arm, 0 disarm; param2 21196 = force |
| DO_SET_MODE (176) | ``set_mode`` | param1 MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, param2 mode |
| DO_FLIGHTTERMINATION (185) | ``estop`` / ``estop_reset`` | param1 > 0.5 e-stop, else release |
| USER_1 = DUALARM_CMD_PRESET_SWITCH (31010) | ``preset`` | param1 arm (0 long 1 short 2 both), param2 |
| USER_2 = DUALARM_CMD_FAULT_RESET (31011) | ``fault_reset`` | |

The endpoint itself answers MAV_CMD_REQUEST_MESSAGE (512), REQUEST_PROTOCOL_VERSION (519) and
REQUEST_AUTOPILOT_CAPABILITIES (520); anything else is answered MAV_RESULT_UNSUPPORTED.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

from onboard.link.modes import CMD_FAULT_RESET, CMD_PRESET_SWITCH, MODE_NAMES

CMD_ARM_DISARM = 400
CMD_DO_SET_MODE = 176
CMD_FLIGHTTERMINATION = 185
CMD_REQUEST_MESSAGE = 512
CMD_REQUEST_PROTOCOL_VERSION = 519
CMD_REQUEST_AUTOPILOT_CAPABILITIES = 520
FORCE_MAGIC = 21196

SERVICE_COMMANDS = (
    CMD_ARM_DISARM, CMD_DO_SET_MODE, CMD_FLIGHTTERMINATION, CMD_PRESET_SWITCH, CMD_FAULT_RESET)
ENDPOINT_COMMANDS = (CMD_REQUEST_MESSAGE, CMD_REQUEST_PROTOCOL_VERSION, CMD_REQUEST_AUTOPILOT_CAPABILITIES)

_tokens = itertools.count(1)


class CommandRejected(ValueError):
    """The command's parameters are invalid; answered MAV_RESULT_DENIED with this reason in STATUSTEXT."""


@dataclass(frozen=True)
class Command:
    kind: str                      # arm, disarm, set_mode, estop, estop_reset, preset, fault_reset
    command_id: int                # MAV_CMD value
    source_sysid: int
    source_compid: int
    received_s: float              # time.monotonic() at arrival
    mode: int | None = None        # set_mode: custom mode (0 cartesian, 1 joint, 2 base)
    arm: int | None = None         # preset: 0 long, 1 short, 2 both
    preset: int | None = None      # preset: 0 folded, 1 extended, >= 2 index of a configured preset
    force: bool = False            # arm/disarm with param2 = 21196
    params: tuple[float, ...] = ()  # param1..param7 as received (for retry detection)
    token: int = field(default_factory=lambda: next(_tokens))


def _finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


def command_params(msg: object) -> tuple[float, ...]:
    if msg.get_type() == "COMMAND_INT":
        return (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z)
    return (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)


def retry_key(sysid: int, compid: int, command_id: int, params: tuple[float, ...]) -> tuple:
    """Same sender, command and parameters: a retry of the same command, not a new one."""
    return (sysid, compid, command_id, tuple(round(p, 6) if p == p else "nan" for p in params))


def parse_command(msg: object, now_s: float) -> Command:
    """Service command from a COMMAND_LONG/COMMAND_INT; raises :class:`CommandRejected` on bad parameters."""
    cmd = int(msg.command)
    p1, p2 = float(msg.param1), float(msg.param2)
    if not _finite(p1, p2):
        raise CommandRejected(f"command {cmd}: param1/param2 must be finite")
    common = dict(command_id=cmd, source_sysid=msg.get_srcSystem(), source_compid=msg.get_srcComponent(),
                  received_s=now_s, params=command_params(msg))
    if cmd == CMD_ARM_DISARM:
        if p1 not in (0.0, 1.0):
            raise CommandRejected(f"arm/disarm: param1 must be 0 or 1, got {p1:g}")
        return Command("arm" if p1 == 1.0 else "disarm", force=p2 == FORCE_MAGIC, **common)
    if cmd == CMD_DO_SET_MODE:
        mode = int(p2)
        if mode != p2 or mode not in MODE_NAMES:
            raise CommandRejected(f"set mode: param2 must be one of {sorted(MODE_NAMES)} "
                                  f"({', '.join(MODE_NAMES.values())}), got {p2:g}")
        return Command("set_mode", mode=mode, **common)
    if cmd == CMD_FLIGHTTERMINATION:
        return Command("estop" if p1 > 0.5 else "estop_reset", **common)
    if cmd == CMD_PRESET_SWITCH:
        arm, preset = int(p1), int(p2)
        if arm != p1 or arm not in (0, 1, 2):
            raise CommandRejected(f"preset switch: param1 (arm) must be 0 long, 1 short, 2 both, got {p1:g}")
        if preset != p2 or not 0 <= preset <= 255:
            raise CommandRejected(f"preset switch: param2 (preset) must be an integer 0..255, got {p2:g}")
        return Command("preset", arm=arm, preset=preset, **common)
    if cmd == CMD_FAULT_RESET:
        return Command("fault_reset", **common)
    raise CommandRejected(f"command {cmd} is not supported")
