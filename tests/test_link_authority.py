"""Commands as stock clients send them (NaN in unused parameters), e-stop from any station, cancel, ACK codes,
and late MANUAL_CONTROL without signing."""

import math
import os

import pytest

os.environ.setdefault("MAVLINK20", "1")

from test_link_util import RawGcs, wait_for  # noqa: E402

from onboard.link import constants as C  # noqa: E402
from onboard.link.button_map import bit_of  # noqa: E402

NAN = math.nan


@pytest.fixture
def other(ep):
    g = RawGcs(ep.local_address[1], sysid=200)
    g.heartbeat()
    yield g
    g.close()


def test_arm_disarm_with_nan_in_unused_params_as_mavsdk_sends_them(ep, gcs):
    gcs.command(400, 1.0, NAN, NAN, NAN, NAN, NAN, NAN)              # MAVSDK Action.arm()
    (arm,) = wait_for(ep.take_commands)
    assert (arm.kind, arm.force) == ("arm", False)
    gcs.command(400, 1.0, C.ARM_DISARM_FORCE_MAGIC, NAN, NAN, NAN, NAN, NAN)   # arm_force()
    (forced,) = wait_for(ep.take_commands)
    assert (forced.kind, forced.force) == ("arm", True)
    gcs.command(400, 0.0, NAN, NAN, NAN, NAN, NAN, NAN)              # disarm()
    (disarm,) = wait_for(ep.take_commands)
    assert (disarm.kind, disarm.force) == ("disarm", False)


@pytest.mark.parametrize("cmd,params", [
    (400, (NAN,)),                            # arm/disarm needs param1
    (400, (0.5,)),
    (176, (1.0, NAN)),                        # set mode needs the mode
    (C.DUALARM_CMD_PRESET_SWITCH, (NAN, 1.0)),
    (C.DUALARM_CMD_PRESET_SWITCH, (0.0, math.inf)),
])
def test_a_required_parameter_that_is_nan_or_invalid_is_denied(ep, gcs, cmd, params):
    gcs.command(cmd, *params)
    assert gcs.wait("COMMAND_ACK", pred=lambda m: m.command == cmd).result == C.MAV_RESULT_DENIED
    assert ep.take_commands() == [] and ep.alive()


def test_kill_from_any_station_is_an_estop_command(ep, gcs, other):
    ep.set_armed(True, 255)
    other.command(400, 0.0, C.ARM_DISARM_FORCE_MAGIC, NAN, NAN, NAN, NAN, NAN)   # MAVSDK kill() / QGC
    (cmd,) = wait_for(ep.take_commands)
    assert (cmd.kind, cmd.source_sysid) == ("estop", 200) and "kill" in cmd.detail
    gcs.command(400, 0.0, C.ARM_DISARM_FORCE_MAGIC)                              # the owner's kill too
    (cmd,) = wait_for(ep.take_commands)
    assert (cmd.kind, cmd.source_sysid) == ("estop", 255)


def test_a_non_owner_forced_arm_never_reaches_the_service_while_owned(ep, gcs, other):
    """A forced arm from a non-owner must never take over an armed robot: refused (not now) while owned."""
    ep.set_armed(True, 255)
    other.command(400, 1.0, C.ARM_DISARM_FORCE_MAGIC, NAN, NAN, NAN, NAN, NAN)
    ack = other.wait("COMMAND_ACK", pred=lambda m: m.command == 400)
    assert ack.result == C.MAV_RESULT_TEMPORARILY_REJECTED and ep.take_commands() == []


def test_gamepad_estop_of_a_non_owner_becomes_one_estop_command_per_press(ep, gcs, other):
    ep.set_armed(True, 255)
    guide = 1 << bit_of("GUIDE")                       # default function: estop
    other.manual(x=900)
    other.manual(x=900, buttons=guide)                 # rising edge
    other.manual(x=900, buttons=guide)                 # held: no second command
    wait_for(lambda: ep.counters.input_not_owner >= 3)
    cmds = wait_for(ep.take_commands)
    assert [(c.kind, c.source_sysid) for c in cmds] == [("estop", 200)] and "button" in cmds[0].detail
    assert ep.take_input() is None                     # the stranger's sticks never drive
    other.manual(buttons=0)
    other.manual(buttons=guide)                        # a new press: a new command
    assert [c.kind for c in wait_for(ep.take_commands)] == ["estop"]


def test_commands_refused_for_authority_are_temporarily_rejected(ep, gcs, other):
    ep.set_armed(True, 255)
    other.command(176, 1.0, 1.0)
    ack = other.wait("COMMAND_ACK", pred=lambda m: m.command == 176)
    assert ack.result == C.MAV_RESULT_TEMPORARILY_REJECTED


def test_command_cancel_of_a_running_preset_switch_is_delivered_and_answered_cancelled(ep, gcs, other):
    gcs.command(C.DUALARM_CMD_PRESET_SWITCH, 0, 1)
    (switch,) = wait_for(ep.take_commands)
    ep.ack(switch, C.MAV_RESULT_IN_PROGRESS, progress=0.1)
    gcs.wait("COMMAND_ACK", pred=lambda m: m.result == C.MAV_RESULT_IN_PROGRESS)
    gcs.send(gcs.d.MAVLink_command_cancel_message(1, 1, C.DUALARM_CMD_PRESET_SWITCH))
    (cancel,) = wait_for(ep.take_commands)
    assert (cancel.kind, cancel.command_id, cancel.source_sysid) == ("cancel", C.DUALARM_CMD_PRESET_SWITCH, 255)
    assert cancel.cancels is switch
    ep.ack_cancelled(cancel, text="switch cancelled")
    ack = gcs.wait("COMMAND_ACK", pred=lambda m: m.result == C.MAV_RESULT_CANCELLED)
    assert ack.command == C.DUALARM_CMD_PRESET_SWITCH
    gcs.send(gcs.d.MAVLink_command_cancel_message(1, 1, C.DUALARM_CMD_PRESET_SWITCH))   # nothing running
    gcs.poll(0.2)
    assert ep.take_commands() == []


def test_late_manual_control_without_signing_is_rejected_and_gives_no_second_edge(ep, gcs):
    a = 1 << bit_of("A")
    pressed = gcs.manual(buttons=a)
    gcs.manual(buttons=0)
    wait_for(lambda: ep.counters.valid_inputs >= 2)
    assert ep.take_input().pressed == {"mode_cartesian"}
    gcs.send_raw(pressed)                              # the first packet again, late (or replayed)
    wait_for(lambda: ep.counters.late_input >= 1)
    assert ep.take_input().pressed == frozenset() and ep.counters.valid_inputs == 2
    gcs.manual(buttons=a)                              # a genuine new press still counts
    assert wait_for(lambda: (i := ep.take_input()) is not None and i.pressed == {"mode_cartesian"})
