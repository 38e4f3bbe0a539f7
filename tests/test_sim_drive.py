"""The drive emulator alone (no bus, no thread): SDO server rules, PDO mapping procedure, 0x1016/0x6007."""

from __future__ import annotations

import struct

import pytest

from onboard.motors import cia402, pdo, sdo
from onboard.motors.cia402 import Cia402State
from sim.drive import DriveEmulator
from sim.physics import JointLimits

LIM = JointLimits(-2.0, 2.0, 1.0, 100.0, False)


def _drive():
    d = DriveEmulator("long_arm_elbow", 3, 1000.0, LIM)
    d.outbox.clear()
    return d


def _write(d, index, sub, fmt, value, now=0.0):
    d.handle_sdo(sdo.download_request(index, sub, struct.pack(fmt, value)), now)
    ((cob, payload),) = d.outbox
    d.outbox.clear()
    assert cob == 0x583
    return sdo.decode(payload)


@pytest.mark.parametrize(
    "index, sub, fmt, value, code",
    [
        (0x2000, 0, "<B", 1, sdo.ABORT_NO_OBJECT),
        (0x1016, 5, "<I", 1, sdo.ABORT_NO_SUBINDEX),
        (0x6041, 0, "<H", 1, sdo.ABORT_READ_ONLY),
        (0x6060, 0, "<h", 8, sdo.ABORT_LENGTH_MISMATCH),
        (0x6060, 0, "<b", 10, sdo.ABORT_INVALID_VALUE),  # CST is not supported
        (0x1A00, 0, "<B", 0, sdo.ABORT_DEVICE_STATE),  # mapping change while TPDO1 valid
        (0x1800, 1, "<I", 0x190, sdo.ABORT_INVALID_VALUE),  # new id on a valid PDO
    ],
)
def test_sdo_server_aborts_bad_requests_with_the_cia301_code(index, sub, fmt, value, code):
    r = _write(_drive(), index, sub, fmt, value)
    assert r.command == sdo.CS_ABORT and r.abort_code == code


def test_pdo_mapping_procedure_and_synchronous_tpdo():
    d = _drive()
    d.handle_nmt(bytes([0x01, 3]), 0.0)
    assert _write(d, 0x1800, 1, "<I", 0x8000_0183).command == sdo.SCS_DOWNLOAD_INITIATE
    assert _write(d, 0x1A00, 0, "<B", 0).command == sdo.SCS_DOWNLOAD_INITIATE
    assert _write(d, 0x1A00, 1, "<I", pdo.mapping_entry(0x6040, 0, 16)).abort_code == sdo.ABORT_NOT_MAPPABLE
    for k, e in enumerate(pdo.CSP_LAYOUT.tpdo):
        assert _write(d, 0x1A00, k + 1, "<I", e).command == sdo.SCS_DOWNLOAD_INITIATE
    assert _write(d, 0x1A00, 0, "<B", 3).command == sdo.SCS_DOWNLOAD_INITIATE
    assert _write(d, 0x1800, 1, "<I", 0x183).command == sdo.SCS_DOWNLOAD_INITIATE
    d.update_actual(0.5, 0.0, 0.0)
    d.handle_sync(0.001)
    frames = dict(d.outbox)
    sw, pos, torque = struct.unpack("<Hih", frames[0x183])
    assert pos == 500 and cia402.state_from_statusword(sw) is Cia402State.SWITCH_ON_DISABLED
    assert 0x283 in frames  # TPDO2 still valid with its default mapping: the master disables it at bring-up


def test_consumer_timeout_runs_abort_connection_option_quick_stop():
    d = _drive()
    _write(d, 0x1016, 1, "<I", (127 << 16) | 100)
    _write(d, 0x6007, 0, "<h", 3)
    _write(d, 0x6060, 0, "<b", 8)
    d.state = Cia402State.OPERATION_ENABLED
    d.handle_heartbeat(127, b"\x05", 1.0)
    d.tick(1.099)
    assert d.state is Cia402State.OPERATION_ENABLED
    d.tick(1.101)
    assert d.state is Cia402State.QUICK_STOP_ACTIVE and d.quick_stop_at_s == 1.101
    assert any(cob == 0x83 and payload[:2] == b"\x30\x81" for cob, payload in d.outbox)


def test_consumer_is_inactive_until_the_first_master_heartbeat():
    d = _drive()
    _write(d, 0x1016, 1, "<I", (127 << 16) | 100)
    _write(d, 0x6007, 0, "<h", 3)
    d.state = Cia402State.OPERATION_ENABLED
    d.tick(10.0)
    assert d.state is Cia402State.OPERATION_ENABLED


def test_short_rpdo_is_not_processed_and_reported_by_emcy_8210():
    d = _drive()
    d.handle_nmt(bytes([0x01, 0]), 0.0)
    d.handle_rpdo(0x203, b"", 0.0)
    assert d.pdo_length_errors == 1 and any(p[:2] == b"\x10\x82" for _, p in d.outbox)


def test_garbage_nmt_and_sdo_frames_are_counted_not_raised():
    d = _drive()
    d.handle_nmt(b"\x01", 0.0)
    d.handle_sdo(b"\x00\x01", 0.0)
    d.handle_nmt(b"\x55\x03", 0.0)
    assert d.malformed == 3
