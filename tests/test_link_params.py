import json
import math

import pytest

from onboard.link.button_map import (
    BUTTON_NAMES,
    bit_of,
    default_functions,
    functions_from_store,
    register_button_params,
)
from onboard.link.params import ParamRegistrationError, ParamStore
from onboard.teleop.operator_input import BUTTON_FUNCTIONS


def walls_store(path=None) -> ParamStore:
    s = ParamStore(path)
    s.register("WALL_L_XMIN", -0.5, minimum=-3.0, maximum=3.0)
    s.register("WALL_L_XMAX", 1.9, minimum=-3.0, maximum=3.0)
    s.add_check(("WALL_L_XMIN", "WALL_L_XMAX"),
                lambda v: None if v["WALL_L_XMIN"] < v["WALL_L_XMAX"] else "wall x min must be below x max")
    s.register("SC_THRESH", 0.05, minimum=0.01, maximum=0.5)
    s.register("SC_D0", 0.045, minimum=0.0, maximum=0.5)
    s.add_check(("SC_D0", "SC_THRESH"),
                lambda v: None if v["SC_D0"] < v["SC_THRESH"] else "d0 must be < threshold")
    s.register("WD_TIMEOUT_MS", 300, minimum=50, maximum=5000)
    return s


def test_out_of_range_value_is_refused_and_old_value_kept():
    s = walls_store()
    r = s.set("SC_THRESH", 0.9)
    assert not r.accepted and r.value == 0.05 and "out of range" in r.reason
    assert s.get("SC_THRESH") == 0.05 and s.take_changes() == {}


def test_cross_checks_refuse_walls_min_above_max_and_d0_not_below_threshold():
    s = walls_store()
    assert not s.set("WALL_L_XMIN", 2.0).accepted
    r = s.set("SC_D0", 0.05)
    assert not r.accepted and "d0" in r.reason
    assert s.set("SC_THRESH", 0.08).accepted and s.set("SC_D0", 0.07).accepted


def test_integer_parameter_refuses_fractions_and_non_numbers():
    s = walls_store()
    assert not s.set("WD_TIMEOUT_MS", 120.5).accepted
    assert not s.set("WD_TIMEOUT_MS", "200").accepted
    assert not s.set("SC_D0", math.nan).accepted
    assert s.set("WD_TIMEOUT_MS", 200.0).accepted and s.get("WD_TIMEOUT_MS") == 200
    assert isinstance(s.get("WD_TIMEOUT_MS"), int)


def test_take_changes_hands_over_each_accepted_change_once():
    s = walls_store()
    s.set("SC_THRESH", 0.06)
    s.set("SC_THRESH", 0.07)
    s.set("WALL_L_XMAX", 2.0)
    assert s.take_changes() == {"SC_THRESH": 0.07, "WALL_L_XMAX": 2.0}
    assert s.take_changes() == {}


def test_accepted_changes_persist_atomically_and_reload(tmp_path):
    path = tmp_path / "params.json"
    s = walls_store(path)
    s.set("SC_THRESH", 0.1)
    assert json.loads(path.read_text())["SC_THRESH"] == 0.1
    assert not list(tmp_path.glob("*.tmp"))
    s2 = walls_store(path)
    assert s2.get("SC_THRESH") == 0.1


def test_the_file_keeps_what_an_operator_set_not_the_defaults_so_a_later_configuration_takes_effect(tmp_path):
    """The file holds the values an operator set (this run's and the file's own), never the defaults: a file of
    every value froze the configuration of its first PARAM_SET (a wall box edited in the robot's TOML stayed
    where it had been). A default changed afterwards takes effect; a value the operator set is kept and
    reported as overriding the configuration."""
    path = tmp_path / "params.json"
    s = walls_store(path)
    assert s.set("SC_THRESH", 0.1).accepted
    assert json.loads(path.read_text()) == {"SC_THRESH": 0.1}
    s2 = ParamStore(path)                       # a later configuration: other defaults
    s2.register("SC_THRESH", 0.05, minimum=0.0, maximum=1.0)
    s2.register("WALL_L_XMAX", 1.5, minimum=-10.0, maximum=10.0)
    assert s2.get("SC_THRESH") == 0.1 and s2.get("WALL_L_XMAX") == 1.5
    assert s2.persisted_overrides() == {"SC_THRESH": (0.1, 0.05)}
    assert s2.set("WALL_L_XMAX", 1.2).accepted
    assert json.loads(path.read_text()) == {"SC_THRESH": 0.1, "WALL_L_XMAX": 1.2}


def test_invalid_persisted_values_fall_back_to_defaults(tmp_path):
    path = tmp_path / "params.json"
    path.write_text(json.dumps({"SC_THRESH": 7.0, "SC_D0": 0.3, "WALL_L_XMIN": 1.0, "WALL_L_XMAX": 0.0}))
    s = walls_store(path)
    assert s.get("SC_THRESH") == 0.05 and s.get("WALL_L_XMIN") == -0.5 and s.get("WALL_L_XMAX") == 1.9
    assert s.counters.persisted_ignored >= 2


def test_corrupt_param_file_is_ignored(tmp_path):
    path = tmp_path / "params.json"
    path.write_text("{not json")
    assert walls_store(path).get("SC_THRESH") == 0.05


@pytest.mark.parametrize("name", ["", "lowercase", "A" * 17, "BAD-NAME"])
def test_bad_parameter_names_are_refused_at_registration(name):
    with pytest.raises(ParamRegistrationError):
        ParamStore().register(name, 1.0)


def test_duplicate_and_out_of_range_default_are_refused_at_registration():
    s = ParamStore()
    s.register("X", 1.0)
    with pytest.raises(ParamRegistrationError):
        s.register("X", 1.0)
    with pytest.raises(ParamRegistrationError):
        s.register("Y", 5.0, minimum=0.0, maximum=1.0)


def test_button_parameters_default_to_the_issue_layout():
    s = ParamStore()
    register_button_params(s)
    fns = functions_from_store(s)
    assert fns == default_functions()
    expect = {"LB": "deadman", "GUIDE": "estop", "BACK": "estop_reset", "START": "arm_toggle",
              "A": "mode_cartesian", "B": "mode_joint", "X": "preset_folded", "Y": "preset_extended",
              "RB": "select_other_arm", "DPAD_UP": "track_forward", "DPAD_DOWN": "track_backward",
              "DPAD_LEFT": "track_left", "DPAD_RIGHT": "track_right"}
    for button, fn in expect.items():
        assert fns[bit_of(button)] == fn
        assert s.get(f"BTN{bit_of(button)}_FN") == BUTTON_FUNCTIONS.index(fn)
    assert len(BUTTON_NAMES) <= 32 and not s.set("BTN0_FN", len(BUTTON_FUNCTIONS)).accepted


def test_param_values_travel_as_real32_and_int_sets_are_understood_c_cast_or_bytewise(tmp_path):
    """MAVSDK reads and writes INT32 bytewise for a generic autopilot, MAVProxy C-cast: REAL32 on the wire is
    the same in both, and a PARAM_SET of either integer encoding is decoded."""
    import os
    import struct

    os.environ.setdefault("MAVLINK20", "1")
    from test_link_util import RawGcs, make_endpoint

    e = make_endpoint(tmp_path)
    e.start()
    g = RawGcs(e.local_address[1])
    try:
        d = g.d
        g.send(d.MAVLink_param_request_read_message(1, 1, b"BTN12_FN", -1))
        pv = g.wait("PARAM_VALUE")
        assert pv.param_type == d.MAV_PARAM_TYPE_REAL32 and pv.param_value == e.params.get("BTN12_FN")
        g.send(d.MAVLink_param_set_message(1, 1, b"BTN15_FN", 3.0, d.MAV_PARAM_TYPE_INT32))           # C-cast
        assert g.wait("PARAM_VALUE", pred=lambda m: m.param_id == "BTN15_FN").param_value == 3.0
        bytewise = struct.unpack("<f", struct.pack("<i", 4))[0]                                         # 5.6e-45
        g.send(d.MAVLink_param_set_message(1, 1, b"BTN15_FN", bytewise, d.MAV_PARAM_TYPE_INT32))
        assert g.wait("PARAM_VALUE", pred=lambda m: m.param_id == "BTN15_FN" and m.param_value == 4.0)
        assert e.params.get("BTN15_FN") == 4
        g.send(d.MAVLink_param_set_message(1, 1, b"BTN15_FN", 2.5, d.MAV_PARAM_TYPE_REAL32))            # not an int
        assert g.wait("PARAM_ERROR").param_id == "BTN15_FN" and e.params.get("BTN15_FN") == 4
    finally:
        g.close()
        e.stop()
