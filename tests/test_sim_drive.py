"""The twin's drive alone (no bus, no thread): vendor defaults from the EDS, SDO server (expedited, segmented,
aborts), PDO mapping procedure, CiA 402 transitions including 16 and the quick-stop options, the brake.

Frames are built here with ``struct`` from CiA 301, independently of both the master and the twin.
"""

from __future__ import annotations

import struct

import pytest

from onboard.config import MODELS_DIR
from sim.cia402 import State
from sim.drive import DriveEmulator
from sim.hardware import JointHardware
from sim.physics import JointLimits

LIM = JointLimits(-2.0, 2.0, 1.0, 100.0, False)
NODE = 3


def _drive(eds: str = "gs402.eds", encoder: int = 131072) -> DriveEmulator:
    hw = JointHardware("j", "b", NODE, MODELS_DIR / "drives" / eds, 100.0, encoder, 0.0, 1, 0, True)
    d = DriveEmulator(hw, LIM)
    d.outbox.clear()
    return d


def _sdo(d: DriveEmulator, payload: bytes, now: float = 0.0) -> bytes:
    d.handle_sdo(payload, now)
    frames = [p for cob, p in d.outbox if cob == 0x580 + NODE]
    d.outbox.clear()
    assert len(frames) == 1
    return frames[0]


def _write(d: DriveEmulator, index: int, sub: int, fmt: str, value: int) -> bytes:
    data = struct.pack(fmt, value)
    n = 4 - len(data)
    return _sdo(d, struct.pack("<BHB", 0x23 | (n << 2), index, sub) + data + bytes(n))


def _read(d: DriveEmulator, index: int, sub: int) -> bytes:
    return _sdo(d, struct.pack("<BHB", 0x40, index, sub) + bytes(4))


def _abort_code(reply: bytes) -> int | None:
    return struct.unpack_from("<I", reply, 4)[0] if reply[0] == 0x80 else None


def _ok(reply: bytes) -> bool:
    return reply[0] == 0x60


def _u32(reply: bytes) -> int:
    assert reply[0] & 0xE3 == 0x43, reply.hex()
    return struct.unpack_from("<I", reply, 4)[0]


@pytest.mark.parametrize(
    "index, sub, fmt, value, code",
    [
        (0x2FFF, 0, "<B", 1, 0x0602_0000),  # no object
        (0x1016, 9, "<I", 1, 0x0609_0011),  # no sub-index
        (0x6041, 0, "<H", 1, 0x0601_0002),  # read only
        (0x6060, 0, "<h", 8, 0x0607_0012),  # too long
        (0x6060, 0, "<b", 10, 0x0609_0030),  # CST is not supported
        (0x605A, 0, "<h", 4, 0x0609_0030),  # reserved quick stop option
        (0x1A00, 0, "<B", 0, 0x0800_0022),  # mapping change while TPDO1 valid
        (0x1800, 1, "<I", 0x4000_0190, 0x0609_0030),  # new id on a valid PDO
        (0x1800, 1, "<I", 0x8000_0183, 0x0609_0030),  # clears bit 30: this drive answers no remote frames
        (0x60A9, 0, "<I", 0x00B40301, 0x0609_0030),  # an unknown velocity unit
    ],
)
def test_sdo_server_aborts_bad_requests_with_the_cia301_code(index, sub, fmt, value, code):
    assert _abort_code(_write(_drive(), index, sub, fmt, value)) == code


def test_vendor_defaults_come_from_the_eds_and_differ_between_drive_types():
    gs, cx = _drive("gs402.eds"), _drive("cx402.eds", 16384)
    assert _u32(_read(gs, 0x60A9, 0)) == 0x00B44700  # rpm
    assert _u32(_read(cx, 0x60A9, 0)) == 0xFFB44700  # 0.1 rpm, read-only
    assert _abort_code(_write(cx, 0x60A9, 0, "<I", 0x00B44700)) == 0x0601_0002
    assert _abort_code(_read(cx, 0x6091, 1)) == 0x0602_0000  # no factor group
    assert struct.unpack_from("<h", _read(gs, 0x605A, 0), 4)[0] == 1
    assert struct.unpack_from("<h", _read(cx, 0x605A, 0), 4)[0] == 2
    assert _u32(_read(gs, 0x1800, 1)) == 0x4000_0180 + NODE
    assert _u32(_read(cx, 0x608F, 1)) == 16384  # commissioned for its motor
    assert struct.unpack_from("<B", _read(gs, 0x1800, 2), 4)[0] == 0xFF  # event-driven, not synchronous


def test_segmented_upload_of_the_device_name_with_toggling_segments():
    d = _drive()
    head = _read(d, 0x1008, 0)
    assert head[0] == 0x41 and struct.unpack_from("<I", head, 4)[0] == len(b"GS-402 servo drive")
    text, toggle = b"", 0
    while True:
        seg = _sdo(d, bytes([0x60 | (toggle << 4)]) + bytes(7))
        assert seg[0] >> 5 == 0 and (seg[0] >> 4) & 1 == toggle
        n = (seg[0] >> 1) & 7
        text += seg[1 : 8 - n]
        if seg[0] & 1:
            break
        toggle ^= 1
    assert text == b"GS-402 servo drive"


def test_segmented_download_writes_the_object_after_the_last_segment():
    d = _drive()
    assert _sdo(d, struct.pack("<BHBI", 0x21, 0x6085, 0, 4))[0] == 0x60
    reply = _sdo(d, bytes([0x00 | (3 << 1) | 1]) + struct.pack("<I", 12345) + bytes(3))
    assert reply[0] == 0x20
    assert _u32(_read(d, 0x6085, 0)) == 12345


def _enable(d: DriveEmulator, now: float = 0.0) -> None:
    d.handle_nmt(bytes([0x01, NODE]), now)
    _write(d, 0x6060, 0, "<b", 8)
    for cw in (0x06, 0x07, 0x0F):
        _write(d, 0x6040, 0, "<H", cw)
    assert d.state is State.OPERATION_ENABLED and not d.brake_applied


def _run(d: DriveEmulator, t0: float, t1: float, dq: float = 0.0) -> float:
    t = t0
    while t < t1:
        d.tick(t)
        d.update_actual(d.q + dq * d.dt_s, dq, 0.0)
        t += d.dt_s
    return t


def test_quick_stop_option_2_ramps_on_0x6085_then_switch_on_disabled_with_the_brake():
    d = _drive()
    _write(d, 0x605A, 0, "<h", 2)
    _enable(d)
    d.update_actual(0.0, 1.0, 0.0)  # moving at 1 rad/s
    _write(d, 0x60A9, 0, "<I", 0x00B44700)
    decel_rad = 10.0  # rad/s^2 -> rpm/s of the motor: x gear 100 x 60 / 2 pi
    _write(d, 0x6085, 0, "<I", round(decel_rad * 100 * 60 / (2 * 3.141592653589793)))
    _write(d, 0x6040, 0, "<H", 0x02)  # quick stop
    assert d.state is State.QUICK_STOP_ACTIVE and d.phase == "ramp"
    t = _run(d, 0.0, 0.095)
    assert d.state is State.QUICK_STOP_ACTIVE and d.demand_v > 0  # 1 rad/s at 10 rad/s^2: 100 ms
    t = _run(d, t, 0.115)
    assert d.demand_v == 0.0 and d.phase == "closing" and not d.brake_applied
    _run(d, t, 0.115 + 0.060)  # brake closing delay 0x2011 = 50 ms
    assert d.state is State.SWITCH_ON_DISABLED and d.brake_applied


def test_transition_16_only_with_quick_stop_options_5_to_8():
    d = _drive()
    _write(d, 0x605A, 0, "<h", 6)  # quick stop ramp, stay in QUICK STOP ACTIVE
    _enable(d)
    _write(d, 0x6040, 0, "<H", 0x02)
    _run(d, 0.0, 0.5)
    assert d.state is State.QUICK_STOP_ACTIVE and not d.brake_applied  # holds with torque
    _write(d, 0x6040, 0, "<H", 0x0F)
    assert d.state is State.OPERATION_ENABLED  # transition 16
    e = _drive()
    _write(e, 0x605A, 0, "<h", 2)
    _enable(e)
    _write(e, 0x6040, 0, "<H", 0x02)
    _write(e, 0x6040, 0, "<H", 0x0F)
    assert e.state is State.QUICK_STOP_ACTIVE  # no transition 16 with option 2


def test_shutdown_option_0_cuts_the_torque_before_the_brake_closes_option_1_holds_until_it_has():
    for option, phase in ((0, "coast"), (1, "ramp")):
        d = _drive()
        _write(d, 0x605B, 0, "<h", option)
        _enable(d)
        _write(d, 0x6040, 0, "<H", 0x06)  # shutdown (transition 8)
        assert d.state is State.READY_TO_SWITCH_ON and d.phase == phase
        cmd = d.motor_command(0.0)[0]
        assert cmd == ("free" if option == 0 else "pos")
        _run(d, 0.0, 0.2)
        assert d.brake_applied and d.motor_command(0.2)[0] == "brake"


def test_fault_reset_is_a_rising_edge_and_ends_switch_on_disabled():
    d = _drive()
    _enable(d)
    d.inject_emcy(0x2310, 0.0)
    _run(d, 0.0, 0.2)
    assert d.state is State.FAULT and d.brake_applied
    _write(d, 0x6040, 0, "<H", 0x80)
    assert d.state is State.SWITCH_ON_DISABLED
    d.inject_emcy(0x2310, 0.3)
    _run(d, 0.3, 0.5)
    _write(d, 0x6040, 0, "<H", 0x80)  # bit 7 still set: no edge
    assert d.state is State.FAULT


def test_consumer_timeout_runs_abort_connection_option_quick_stop():
    d = _drive()
    _write(d, 0x1016, 1, "<I", (127 << 16) | 100)
    _write(d, 0x6007, 0, "<h", 3)
    _enable(d)
    d.handle_heartbeat(127, b"\x05", 1.0)
    d.tick(1.099)
    assert d.state is State.OPERATION_ENABLED
    d.tick(1.101)
    assert d.state is State.QUICK_STOP_ACTIVE
    assert any(cob == 0x80 + NODE and payload[:2] == b"\x30\x81" for cob, payload in d.outbox)


def test_consumer_is_inactive_until_the_first_master_heartbeat():
    d = _drive()
    _write(d, 0x1016, 1, "<I", (127 << 16) | 100)
    _enable(d)
    d.tick(10.0)
    assert d.state is State.OPERATION_ENABLED


def test_short_rpdo_is_not_processed_and_reported_by_emcy_8210():
    d = _drive()
    d.handle_nmt(bytes([0x01, 0]), 0.0)
    d.handle_rpdo(0x200 + NODE, b"", 0.0)
    assert d.pdo_length_errors == 1 and any(p[:2] == b"\x10\x82" for _, p in d.outbox)


def test_garbage_nmt_and_sdo_frames_are_counted_not_raised():
    d = _drive()
    d.handle_nmt(b"\x01", 0.0)
    d.handle_sdo(b"\x00\x01", 0.0)
    d.handle_nmt(b"\x55\x03", 0.0)
    assert d.malformed == 3


def _sync_pdos(d: DriveEmulator) -> None:
    """RPDO1 (controlword) latched at SYNC and TPDO1 (statusword) sent on every SYNC, then OPERATIONAL."""
    for comm, cob in ((0x1400, 0x200 + NODE), (0x1800, 0x4000_0000 | (0x180 + NODE))):  # TPDO: no RTR (bit 30)
        assert _ok(_write(d, comm, 1, "<I", 0x8000_0000 | cob))   # invalid while changing
        assert _ok(_write(d, comm, 2, "<B", 1))                    # synchronous, every SYNC
        assert _ok(_write(d, comm, 1, "<I", cob))
    _write(d, 0x6060, 0, "<b", 8)                                 # CSP
    d.handle_nmt(bytes([0x01, NODE]), 0.0)
    d.outbox.clear()


def _tpdo1(d: DriveEmulator) -> list[int]:
    out = [struct.unpack_from("<H", data)[0] for cob, data in d.outbox if cob == 0x180 + NODE]
    d.outbox.clear()
    return out


def test_syncs_drained_together_latch_every_rpdo_in_order_and_only_the_last_answers():
    """sim/robot.py answers only the last SYNC of a drained batch (respond=False for the others): each earlier
    SYNC still latches its RPDO, so a controlword sequence spread over three late cycles enables the drive, and
    exactly one TPDO (the newest state) goes out instead of three copies of the same sample."""
    d = _drive()
    _sync_pdos(d)
    t = 0.0
    for k, cw in enumerate((0x06, 0x07, 0x0F)):                  # shutdown, switch on, enable operation
        d.handle_rpdo(0x200 + NODE, struct.pack("<H", cw), t)
        d.handle_sync(t, respond=k == 2)
        if k < 2:
            assert _tpdo1(d) == [], k                             # latched, not answered
        t += 0.005
    assert d.state is State.OPERATION_ENABLED
    sw = _tpdo1(d)
    assert len(sw) == 1 and sw[0] & 0x6F == 0x27                 # OPERATION ENABLED in the one answer
    d.handle_sync(t)                                              # a SYNC alone answers as always
    assert len(_tpdo1(d)) == 1
