import pytest
from hypothesis import given
from hypothesis import strategies as st

from groundstation.actions import UnknownActionError, action_command
from groundstation.command_sender import CommandSender
from groundstation.script import ScriptError, parse_script
from groundstation.shaping import deadband, expo, shape
from onboard.link.button_map import bit_of


def test_deadband_zeroes_the_centre_and_rescales_to_full_travel():
    assert deadband(0.05, 0.1) == 0.0 and deadband(-0.1, 0.1) == 0.0
    assert deadband(1.0, 0.1) == 1.0 and deadband(-1.0, 0.1) == -1.0
    assert deadband(0.55, 0.1) == pytest.approx(0.5)


@given(st.floats(-1, 1), st.floats(0, 0.5), st.floats(0, 1))
def test_shaping_is_odd_bounded_and_keeps_the_ends(v, band, amount):
    out = shape(v, band, amount)
    assert -1.0 <= out <= 1.0
    assert shape(-v, band, amount) == pytest.approx(-out)
    assert shape(1.0, band, amount) == pytest.approx(1.0)


@given(st.floats(-1, 1), st.floats(-1, 1), st.floats(0, 1))
def test_expo_is_monotonic(a, b, amount):
    lo, hi = sorted((a, b))
    assert expo(lo, amount) <= expo(hi, amount) + 1e-12


def test_expo_softens_the_centre_as_in_qgc():
    assert expo(0.5, 0.0) == 0.5
    assert expo(0.5, 0.5) == pytest.approx(0.5 * 0.125 + 0.5 * 0.5)     # -e*v^3 + (1+e)*v, e = -0.5


def test_actions_map_to_the_documented_commands():
    assert action_command("arm")[1:] == (400, (1.0,))
    assert action_command("mode joint")[1:] == (176, (1.0, 1.0))
    assert action_command({"name": "preset", "arm": "short", "preset": "extended"})[1:] == (31010, (1.0, 1.0))
    assert action_command("estop")[1:] == (185, (1.0,))
    assert action_command("home")[1:] == (31012, (-1.0,))
    assert action_command("home front_flipper")[1:] == (31012, (14.0,))
    assert action_command({"name": "home", "joint": 0})[1:] == (31012, (0.0,))
    with pytest.raises(UnknownActionError):
        action_command("home front_wheel")
    with pytest.raises(UnknownActionError):
        action_command("launch")
    with pytest.raises(UnknownActionError):
        action_command({"name": "mode", "mode": "sideways"})


def test_commands_are_retried_with_rising_confirmation_until_acked():
    s = CommandSender(retry_interval_s=0.5, max_tries=3)
    cmd = s.submit("arm", 400, (1.0,), 0.0)
    assert [c for _, c in s.due(0.0)] == [0] and s.due(0.2) == []
    assert [c for _, c in s.due(0.5)] == [1]
    s.on_ack(400, 0, 0, 0.6)
    assert cmd.state == "done" and cmd.result == 0 and s.due(5.0) == [] and s.idle()


def test_command_times_out_after_max_tries_and_in_progress_stops_retries():
    s = CommandSender(retry_interval_s=0.5, max_tries=2, in_progress_timeout_s=5.0)
    lost = s.submit("arm", 400, (1.0,), 0.0)
    for t in (0.0, 0.5, 1.0):
        s.due(t)
    assert lost.state == "timeout" and lost.tries == 2
    preset = s.submit("preset", 31010, (0.0, 1.0), 10.0)
    s.due(10.0)
    s.on_ack(31010, 5, 30, 10.1)
    assert s.due(11.0) == [] and preset.state == "in_progress" and preset.progress == 30
    s.on_ack(31010, 0, 0, 12.0)
    assert preset.state == "done" and [a[1] for a in preset.acks] == [5, 0]


def test_script_holds_sticks_and_buttons_and_presses_for_a_moment():
    sc = parse_script({"step": [
        {"at_s": 0.0, "sticks": {"x": 0.5}, "hold": ["LB"]},
        {"at_s": 1.0, "press": ["A"], "command": "arm"},
        {"at_s": 2.0, "hold": []},
    ]})
    f, cmds = sc.advance(0.5)
    assert f.x == 0.5 and f.buttons == 1 << bit_of("LB") and cmds == []
    f, cmds = sc.advance(1.05)
    assert f.buttons == (1 << bit_of("LB")) | (1 << bit_of("A")) and cmds == ["arm"]
    f, _ = sc.advance(1.2)
    assert f.buttons == 1 << bit_of("LB")
    f, _ = sc.advance(2.5)
    assert f.buttons == 0 and f.x == 0.5 and not sc.finished(2.5) and sc.finished(3.0)


@pytest.mark.parametrize("bad", [
    {"step": [{"sticks": {"x": 0}}]},
    {"step": [{"at_s": 0, "sticks": {"x": 2.0}}]},
    {"step": [{"at_s": 0, "hold": ["TURBO"]}]},
    {"step": [{"at_s": 0, "command": "selfdestruct"}]},
    {"step": [{"at_s": 0, "jump": True}]},
])
def test_malformed_scripts_are_refused_with_the_step_named(bad):
    with pytest.raises(ScriptError, match="step 0"):
        parse_script(bad)
