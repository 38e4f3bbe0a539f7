"""What stock clients expect of a vehicle: message intervals, REQUEST_MESSAGE of streamed messages,
SYS_STATUS, a paced PARAM_VALUE burst, PARAM_ERROR."""

import math
import os
import time

import pytest

os.environ.setdefault("MAVLINK20", "1")

from test_link_util import RawGcs, make_endpoint, wait_for  # noqa: E402

from onboard.link import constants as C  # noqa: E402
from onboard.link.telemetry import TelemetrySnapshot  # noqa: E402


@pytest.fixture
def ep(tmp_path):
    e = make_endpoint(tmp_path, telemetry_rate_hz=10.0)
    e.start()
    yield e
    e.stop()


@pytest.fixture
def gcs(ep):
    g = RawGcs(ep.local_address[1])
    g.heartbeat()
    g.wait("HEARTBEAT")
    yield g
    g.close()


def _count(gcs, mtype, seconds):
    gcs.backlog.clear()
    return sum(m.get_type() == mtype for m in gcs.poll(seconds))


def test_set_message_interval_changes_stops_and_restores_a_stream(ep, gcs):
    ep.send_telemetry(TelemetrySnapshot())
    d = gcs.d
    safety = d.MAVLINK_MSG_ID_DUALARM_SAFETY_STATUS
    gcs.command(C.MAV_CMD_SET_MESSAGE_INTERVAL, safety, 500_000)          # 2 Hz
    assert gcs.wait("COMMAND_ACK", pred=lambda m: m.command == 511).result == C.MAV_RESULT_ACCEPTED
    n = _count(gcs, "DUALARM_SAFETY_STATUS", 1.5)
    assert 1 <= n <= 5                                                    # 2 Hz, not the default 10 Hz
    gcs.command(C.MAV_CMD_GET_MESSAGE_INTERVAL, safety)
    assert gcs.wait("MESSAGE_INTERVAL").interval_us == 500_000
    gcs.command(C.MAV_CMD_SET_MESSAGE_INTERVAL, safety, -1)               # stop it
    gcs.wait("COMMAND_ACK", pred=lambda m: m.command == 511)
    time.sleep(0.2)
    assert _count(gcs, "DUALARM_SAFETY_STATUS", 0.6) == 0
    assert _count(gcs, "DUALARM_JOINT_STATE", 0.5) >= 2                   # the others go on
    gcs.command(C.MAV_CMD_SET_MESSAGE_INTERVAL, safety, 0)                # default again
    gcs.wait("COMMAND_ACK", pred=lambda m: m.command == 511)
    assert _count(gcs, "DUALARM_SAFETY_STATUS", 1.0) >= 5


@pytest.mark.parametrize("msg_id,interval", [(math.nan, 1e5), (9999, 1e5), (1, math.nan), (1, -5.0)])
def test_set_message_interval_with_bad_params_is_denied(ep, gcs, msg_id, interval):
    gcs.command(C.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, interval)
    assert gcs.wait("COMMAND_ACK", pred=lambda m: m.command == 511).result == C.MAV_RESULT_DENIED
    assert ep.alive()


def test_request_message_answers_any_streamed_message_and_sys_status_before_telemetry(ep, gcs):
    d = gcs.d
    gcs.command(C.MAV_CMD_REQUEST_MESSAGE, d.MAVLINK_MSG_ID_SYS_STATUS)   # no snapshot from the service yet
    assert gcs.wait("COMMAND_ACK", pred=lambda m: m.command == 512).result == C.MAV_RESULT_ACCEPTED
    assert gcs.wait("SYS_STATUS")
    ep.send_telemetry(TelemetrySnapshot(joint_positions={"long_arm_elbow": 0.25}))
    for name in ("DUALARM_JOINT_STATE", "DUALARM_TOOL_STATE", "DUALARM_SAFETY_STATUS", "DUALARM_SYSTEM_STATUS"):
        gcs.command(C.MAV_CMD_REQUEST_MESSAGE, getattr(d, f"MAVLINK_MSG_ID_{name}"))
        assert gcs.wait("COMMAND_ACK", pred=lambda m: m.command == 512).result == C.MAV_RESULT_ACCEPTED
        assert gcs.wait(name)
    gcs.command(C.MAV_CMD_REQUEST_MESSAGE, d.MAVLINK_MSG_ID_GPS_RAW_INT)  # a valid id we do not produce
    assert gcs.wait("COMMAND_ACK", pred=lambda m: m.command == 512).result == C.MAV_RESULT_UNSUPPORTED


def test_sys_status_is_streamed_before_the_service_reports(ep, gcs):
    assert _count(gcs, "SYS_STATUS", 1.0) >= 3


def test_param_request_list_is_paced_not_one_burst(tmp_path):
    sent = []
    e = make_endpoint(tmp_path, param_rate_hz=200.0)
    e.packet_hook = lambda d, msg, raw, sig: sent.append(time.monotonic()) if (
        d == "out" and msg.get_type() == "PARAM_VALUE") else None
    e.start()
    g = RawGcs(e.local_address[1])
    try:
        g.heartbeat()
        g.wait("HEARTBEAT")
        g.send(g.d.MAVLink_param_request_list_message(1, 1))
        n = len(e.params)
        assert wait_for(lambda: len(sent) >= n, timeout_s=5)
        got = {m.param_id for m in g.poll(0.3) + g.received if m.get_type() == "PARAM_VALUE"}
        assert len(got) == n
        assert sent[-1] - sent[0] >= 0.5 * (n - 10) / 200.0            # 200/s: not all within one loop turn
    finally:
        g.close()
        e.stop()


def test_refused_param_set_and_read_get_param_error(ep, gcs):
    d = gcs.d
    gcs.send(d.MAVLink_param_set_message(1, 1, b"NO_SUCH", 1.0, 9))
    assert gcs.wait("PARAM_ERROR").error == d.MAV_PARAM_ERROR_DOES_NOT_EXIST
    gcs.send(d.MAVLink_param_set_message(1, 1, b"BTN0_FN", 999.0, 9))
    err = gcs.wait("PARAM_ERROR")
    assert err.param_id == "BTN0_FN" and err.error == d.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE
    assert gcs.wait("PARAM_VALUE", pred=lambda m: m.param_id == "BTN0_FN").param_value != 999.0
    gcs.send(d.MAVLink_param_request_read_message(1, 1, b"", 10_000))
    assert gcs.wait("PARAM_ERROR").error == d.MAV_PARAM_ERROR_DOES_NOT_EXIST
