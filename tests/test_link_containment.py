"""No packet can take the link's I/O thread down; the service can see the thread and restart it."""

import logging
import math
import os

import pytest

os.environ.setdefault("MAVLINK20", "1")

from test_link_util import RawGcs, make_endpoint, wait_for  # noqa: E402

from onboard.link import constants as C  # noqa: E402


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, 1e30, -1.0, 2.5])
def test_request_message_with_a_bad_message_id_is_denied_and_the_link_lives(ep, gcs, bad):
    gcs.command(C.MAV_CMD_REQUEST_MESSAGE, bad)
    ack = gcs.wait("COMMAND_ACK", pred=lambda m: m.command == C.MAV_CMD_REQUEST_MESSAGE)
    assert ack.result == C.MAV_RESULT_DENIED
    assert ep.alive()
    gcs.command(C.MAV_CMD_REQUEST_MESSAGE, C.MAVLINK_MSG_ID_AUTOPILOT_VERSION)   # still served
    assert gcs.wait("AUTOPILOT_VERSION")
    gcs.manual(x=300)
    assert wait_for(ep.take_input).x == 0.3


def test_a_handler_that_raises_is_counted_logged_with_its_bytes_answered_and_dropped(ep, gcs, caplog):
    def buggy_validator(value):            # a layer's validator with a bug: raises instead of returning a reason
        if value == 2.0:
            raise ZeroDivisionError("bug in a validator")
        return ""

    ep.params.register("BUG_PARAM", 1.0, minimum=0.0, maximum=10.0, validator=buggy_validator)
    with caplog.at_level(logging.WARNING, logger="onboard.link"):
        raw = gcs.send(gcs.d.MAVLink_param_set_message(1, 1, b"BUG_PARAM", 2.0, 9))
        err = gcs.wait("PARAM_ERROR")
        assert err.param_id == "BUG_PARAM" and err.error != 0
        assert gcs.wait("PARAM_VALUE", pred=lambda m: m.param_id == "BUG_PARAM").param_value == 1.0
    assert ep.counters.handler_errors == 1 and ep.alive()
    assert any(raw.hex() in r.getMessage() and "ZeroDivisionError" in r.getMessage() for r in caplog.records)
    assert ep.params.get("BUG_PARAM") == 1.0
    gcs.manual(x=100)
    assert wait_for(ep.take_input).x == 0.1


def test_alive_restart_keeps_params_counters_and_port_and_serves_again(tmp_path):
    e = make_endpoint(tmp_path)
    assert not e.alive()                   # not started
    e.start()
    g = RawGcs(e.local_address[1])
    try:
        assert wait_for(e.alive)
        g.heartbeat()
        g.manual(x=200)
        assert wait_for(e.take_input).x == 0.2
        port, before = e.local_address[1], e.counters.valid_inputs
        e.params.set("BTN15_FN", 3)
        e.restart()
        assert wait_for(e.alive) and e.local_address[1] == port
        assert e.counters.valid_inputs == before and e.params.get("BTN15_FN") == 3
        g.heartbeat()
        g.manual(x=-200)
        assert wait_for(lambda: (i := e.take_input()) is not None and i.x == -0.2)
        assert g.wait("HEARTBEAT")
    finally:
        g.close()
        e.stop()
    assert not e.alive()
