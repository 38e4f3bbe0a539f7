"""The twin's drive alone (no bus, no thread): vendor defaults from the EDS, SDO server (expedited, segmented,
aborts), PDO mapping procedure, CiA 402 transitions including 16 and the quick-stop options, the brake.

Frames are built here with ``struct`` from CiA 301, independently of both the master and the twin.

Each test runs on the drives of each robot's drive assignment (``ROBOTS``, issue 15: ``[motors]`` of ours and of
``models/<robot>/robot.toml``, built as the twin builds them, ``sim.hardware.hardware_from_config``, with the
joint's URDF limits): one drive of each kind (drive type, revolute or screw-driven, limited or continuous), on its own
node id, gear, encoder and lead; the expected values come from its EDS (read here with canopen) and its joint.
Our two drive types' differences are checked on ours."""

from __future__ import annotations

import dataclasses
import math
import struct
from functools import cache

import canopen
import pytest

from onboard.config import MODELS_DIR, REPO_ROOT
from onboard.motors.config import MotorsConfig
from onboard.motors.urdf_limits import urdf_limits
from sim.cia402 import State
from sim.drive import DriveEmulator
from sim.hardware import JointHardware, hardware_from_config
from sim.physics import JointLimits
from tests.robots import ROBOTS


@cache
def _assignment(robot: str) -> tuple[dict[str, JointHardware], dict[str, JointLimits], MotorsConfig]:
    """The twin's hardware of every configured joint of ``robot`` and the joints' URDF limits."""
    if robot == "dualarm":
        motors, urdf = MotorsConfig(), None
    else:
        from onboard.service.config import load_config

        cfg = load_config(REPO_ROOT / "models" / robot / "robot.toml")
        motors, urdf = cfg.motors, cfg.model.path(cfg.model.urdf)
    limits = urdf_limits(urdf) if urdf is not None else urdf_limits()
    hw = hardware_from_config(motors)
    return (
        hw,
        {
            j: JointLimits(lim.lower, lim.upper, lim.velocity, lim.effort, lim.continuous)
            for j, lim in limits.items()
            if j in hw
        },
        motors,
    )


def _kinds() -> list[tuple[str, str]]:
    """(robot, joint): the first joint of each kind of drive (type, revolute or screw, limited or continuous)."""
    out = []
    for robot in ROBOTS:
        hw, limits, _ = _assignment(robot)
        seen = set()
        for joint, h in hw.items():
            kind = (h.eds.name, h.lead_m > 0, limits[joint].continuous)
            if kind not in seen:
                seen.add(kind)
                out.append((robot, joint))
    return out


KINDS = _kinds()


@pytest.fixture(params=KINDS, ids=[f"{r}-{j}" for r, j in KINDS])
def hw(request) -> tuple[JointHardware, JointLimits]:
    robot, joint = request.param
    hardware, limits, _ = _assignment(robot)
    return hardware[joint], limits[joint]


@cache
def _eds(path, node_id: int) -> canopen.ObjectDictionary:
    return canopen.objectdictionary.import_od(str(path), node_id)


def _object(h: JointHardware, index: int, sub: int = 0) -> canopen.objectdictionary.ODVariable | None:
    """The drive's EDS entry of an object (canopen's reading of the file, $NODEID resolved), None if it has none."""
    return _eds(h.eds, h.node_id).get_variable(index, sub)


def _drive(h: tuple[JointHardware, JointLimits]) -> DriveEmulator:
    d = DriveEmulator(*h)
    d.outbox.clear()
    return d


def _ours(eds: str = "gs402.eds", encoder: int = 131072) -> DriveEmulator:
    """One of our drive types on node 3, gear 100 (the tests of our two types' differences)."""
    hw = JointHardware("j", "b", 3, MODELS_DIR / "drives" / eds, 100.0, encoder, 0.0, 1, 0, True)
    d = DriveEmulator(hw, JointLimits(-2.0, 2.0, 1.0, 100.0, False))
    d.outbox.clear()
    return d


def _sdo(d: DriveEmulator, payload: bytes, now: float = 0.0) -> bytes:
    d.handle_sdo(payload, now)
    frames = [p for cob, p in d.outbox if cob == 0x580 + d.hw.node_id]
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


# each a function of the drive's node id and EDS: (index, sub, format, value, abort code)
BAD_REQUESTS = {
    "no object": lambda n, od: (0x2FFF, 0, "<B", 1, 0x0602_0000),
    "no sub-index": lambda n, od: (0x1016, 9, "<I", 1, 0x0609_0011),
    "read only": lambda n, od: (0x6041, 0, "<H", 1, 0x0601_0002),
    "too long": lambda n, od: (0x6060, 0, "<h", 8, 0x0607_0012),
    "CST is not supported": lambda n, od: (0x6060, 0, "<b", 10, 0x0609_0030),
    "reserved quick stop option": lambda n, od: (0x605A, 0, "<h", 4, 0x0609_0030),
    "mapping change while TPDO1 valid": lambda n, od: (0x1A00, 0, "<B", 0, 0x0800_0022),
    "new id on a valid PDO": lambda n, od: (0x1800, 1, "<I", 0x4000_0190 + n, 0x0609_0030),
    # this drive answers no remote frames: bit 30 stays set
    "clears bit 30": lambda n, od: (0x1800, 1, "<I", 0x8000_0180 + n, 0x0609_0030),
    # an unknown velocity unit; a drive whose unit is fixed (read-only) refuses any write
    "unknown velocity unit": lambda n, od: (
        0x60A9,
        0,
        "<I",
        0x00B40301,
        0x0609_0030 if od.get_variable(0x60A9).writable else 0x0601_0002,
    ),
}


def test_sdo_server_aborts_bad_requests_with_the_cia301_code(hw):
    """Each request of ``BAD_REQUESTS`` in turn on one drive (an aborted write changes nothing), then a good
    one."""
    h = hw[0]
    od = _eds(h.eds, h.node_id)
    d = _drive(hw)
    for case, request in BAD_REQUESTS.items():
        index, sub, fmt, value, code = request(h.node_id, od)
        assert _abort_code(_write(d, index, sub, fmt, value)) == code, case
    assert _ok(_write(d, 0x605A, 0, "<h", 2))


def test_vendor_defaults_come_from_the_eds(hw):
    """What the drive answers fresh: its EDS's defaults (0x608F commissioned for its motor), a factor group only
    where the EDS has one, the velocity unit writable only where the EDS says so."""
    h = hw[0]
    d = _drive(hw)
    fmt = {0x0002: "<b", 0x0003: "<h", 0x0004: "<i", 0x0005: "<B", 0x0006: "<H", 0x0007: "<I"}
    for index, sub in (
        (0x60A9, 0),
        (0x605A, 0),
        (0x1800, 1),
        (0x1800, 2),
        (0x1400, 1),
        (0x6085, 0),
        (0x2011, 0),
        (0x1017, 0),
        (0x6076, 0),
        (0x1000, 0),
        (0x1018, 1),
        (0x1018, 2),
        (0x1018, 3),
    ):
        var = _object(h, index, sub)
        reply = _read(d, index, sub)
        if var is None:
            assert _abort_code(reply) in (0x0602_0000, 0x0609_0011), hex(index)
            continue
        got = struct.unpack_from(fmt[var.data_type], reply, 4)[0]
        assert got == int(var.default), (hex(index), sub, got, var.default)
    assert _u32(_read(d, 0x608F, 1)) == h.encoder_counts  # commissioned for its motor
    other = _drive((dataclasses.replace(h, encoder_counts=2 * h.encoder_counts), hw[1]))
    assert _u32(_read(other, 0x608F, 1)) == 2 * h.encoder_counts  # a motor of another resolution: its own
    assert _u32(_read(d, 0x1800, 1)) & 0x7FF == 0x180 + h.node_id
    factor = _object(h, 0x6091, 1) is not None
    assert (_abort_code(_read(d, 0x6091, 1)) == 0x0602_0000) != factor
    unit = _object(h, 0x60A9)
    assert _abort_code(_write(d, 0x60A9, 0, "<I", 0xFEB44700)) == (None if unit.writable else 0x0601_0002)
    assert _u32(_read(d, 0x60A9, 0)) == (0xFEB44700 if unit.writable else int(unit.default))


def test_our_drive_types_vendor_defaults_differ():
    """Ours: the two drive types' EDS differ, and the twin's drives with them."""
    gs, cx = _ours("gs402.eds"), _ours("cx402.eds", 16384)
    assert _u32(_read(gs, 0x60A9, 0)) == 0x00B44700  # rpm
    assert _u32(_read(cx, 0x60A9, 0)) == 0xFFB44700  # 0.1 rpm, read-only
    assert _abort_code(_write(cx, 0x60A9, 0, "<I", 0x00B44700)) == 0x0601_0002
    assert _abort_code(_read(cx, 0x6091, 1)) == 0x0602_0000  # no factor group
    assert struct.unpack_from("<h", _read(gs, 0x605A, 0), 4)[0] == 1
    assert struct.unpack_from("<h", _read(cx, 0x605A, 0), 4)[0] == 2
    assert _u32(_read(gs, 0x1800, 1)) == 0x4000_0180 + 3
    assert _u32(_read(cx, 0x608F, 1)) == 16384  # commissioned for its motor
    assert struct.unpack_from("<B", _read(gs, 0x1800, 2), 4)[0] == 0xFF  # event-driven, not synchronous


def test_segmented_upload_of_the_device_name_with_toggling_segments(hw):
    d = _drive(hw)
    name = _object(hw[0], 0x1008).default.encode()
    assert len(name) > 7  # more than one segment
    head = _read(d, 0x1008, 0)
    assert head[0] == 0x41 and struct.unpack_from("<I", head, 4)[0] == len(name)
    text, toggle = b"", 0
    while True:
        seg = _sdo(d, bytes([0x60 | (toggle << 4)]) + bytes(7))
        assert seg[0] >> 5 == 0 and (seg[0] >> 4) & 1 == toggle
        n = (seg[0] >> 1) & 7
        text += seg[1 : 8 - n]
        if seg[0] & 1:
            break
        toggle ^= 1
    assert text == name


def test_segmented_download_writes_the_object_after_the_last_segment(hw):
    d = _drive(hw)
    assert _sdo(d, struct.pack("<BHBI", 0x21, 0x6085, 0, 4))[0] == 0x60
    reply = _sdo(d, bytes([0x00 | (3 << 1) | 1]) + struct.pack("<I", 12345) + bytes(3))
    assert reply[0] == 0x20
    assert _u32(_read(d, 0x6085, 0)) == 12345


def _enable(d: DriveEmulator, now: float = 0.0) -> None:
    d.handle_nmt(bytes([0x01, d.hw.node_id]), now)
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


def _velocity_units_per_joint(d: DriveEmulator) -> float:
    """The drive's velocity units (0x60A9, read over SDO) per rad/s (m/s) of its joint: motor turns per minute or
    second times 10^-prefix, the motor turning gear x (1 / 2 pi per rad, or 1 / lead per m)."""
    unit = _u32(_read(d, 0x60A9, 0))
    prefix = struct.unpack("b", bytes([unit >> 24]))[0]
    per_min = (unit >> 8) & 0xFF == 0x47
    turns = 1.0 / d.hw.lead_m if d.hw.lead_m > 0 else 1.0 / (2.0 * math.pi)
    return d.hw.gear_ratio * turns * (60.0 if per_min else 1.0) / 10.0**prefix


def test_quick_stop_option_2_ramps_on_0x6085_then_switch_on_disabled_with_the_brake(hw):
    """Moving at half its URDF speed (at most 1 rad/s), 0x6085 set for a 100 ms ramp in the drive's own velocity
    units (rpm where it takes them): the ramp, then the brake's closing delay 0x2011 (its EDS default), then
    SWITCH ON DISABLED."""
    d = _drive(hw)
    _write(d, 0x605A, 0, "<h", 2)
    _enable(d)
    v0 = min(1.0, 0.5 * hw[1].velocity)
    d.update_actual(0.0, v0, 0.0)
    if _object(d.hw, 0x60A9).writable:
        assert _ok(_write(d, 0x60A9, 0, "<I", 0x00B44700))
    decel = v0 / 0.1
    assert _ok(_write(d, 0x6085, 0, "<I", round(decel * _velocity_units_per_joint(d))))
    _write(d, 0x6040, 0, "<H", 0x02)  # quick stop
    assert d.state is State.QUICK_STOP_ACTIVE and d.phase == "ramp"
    t = _run(d, 0.0, 0.095)
    assert d.state is State.QUICK_STOP_ACTIVE and d.demand_v > 0  # v0 at v0 / 0.1 s: 100 ms
    t = _run(d, t, 0.115)
    assert d.demand_v == 0.0 and d.phase == "closing" and not d.brake_applied
    delay = struct.unpack_from("<H", _read(d, 0x2011, 0), 4)[0] / 1000.0
    assert delay == int(_object(d.hw, 0x2011).default) / 1000.0 > 0.02
    t = _run(d, t, 0.100 + delay - 0.01)  # the brake closes for its delay after the ramp
    assert d.state is State.QUICK_STOP_ACTIVE and not d.brake_applied
    _run(d, t, 0.115 + delay + 0.01)
    assert d.state is State.SWITCH_ON_DISABLED and d.brake_applied


def test_transition_16_only_with_quick_stop_options_5_to_8(hw):
    d = _drive(hw)
    _write(d, 0x605A, 0, "<h", 6)  # quick stop ramp, stay in QUICK STOP ACTIVE
    _enable(d)
    _write(d, 0x6040, 0, "<H", 0x02)
    _run(d, 0.0, 0.5)
    assert d.state is State.QUICK_STOP_ACTIVE and not d.brake_applied  # holds with torque
    _write(d, 0x6040, 0, "<H", 0x0F)
    assert d.state is State.OPERATION_ENABLED  # transition 16
    e = _drive(hw)
    _write(e, 0x605A, 0, "<h", 2)
    _enable(e)
    _write(e, 0x6040, 0, "<H", 0x02)
    _write(e, 0x6040, 0, "<H", 0x0F)
    assert e.state is State.QUICK_STOP_ACTIVE  # no transition 16 with option 2


def test_shutdown_option_0_cuts_the_torque_before_the_brake_closes_option_1_holds_until_it_has(hw):
    for option, phase in ((0, "coast"), (1, "ramp")):
        d = _drive(hw)
        _write(d, 0x605B, 0, "<h", option)
        _enable(d)
        _write(d, 0x6040, 0, "<H", 0x06)  # shutdown (transition 8)
        assert d.state is State.READY_TO_SWITCH_ON and d.phase == phase
        cmd = d.motor_command(0.0)[0]
        assert cmd == ("free" if option == 0 else "pos")
        _run(d, 0.0, 0.2)
        assert d.brake_applied and d.motor_command(0.2)[0] == "brake"


def test_fault_reset_is_a_rising_edge_and_ends_switch_on_disabled(hw):
    d = _drive(hw)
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


def test_consumer_timeout_runs_abort_connection_option_quick_stop(hw):
    d = _drive(hw)
    _write(d, 0x1016, 1, "<I", (127 << 16) | 100)
    _write(d, 0x6007, 0, "<h", 3)
    _enable(d)
    d.handle_heartbeat(127, b"\x05", 1.0)
    d.tick(1.099)
    assert d.state is State.OPERATION_ENABLED
    d.tick(1.101)
    assert d.state is State.QUICK_STOP_ACTIVE
    assert any(cob == 0x80 + d.hw.node_id and payload[:2] == b"\x30\x81" for cob, payload in d.outbox)


def test_consumer_is_inactive_until_the_first_master_heartbeat(hw):
    d = _drive(hw)
    _write(d, 0x1016, 1, "<I", (127 << 16) | 100)
    _enable(d)
    d.tick(10.0)
    assert d.state is State.OPERATION_ENABLED


def test_short_rpdo_is_not_processed_and_reported_by_emcy_8210(hw):
    d = _drive(hw)
    d.handle_nmt(bytes([0x01, 0]), 0.0)
    d.handle_rpdo(0x200 + d.hw.node_id, b"", 0.0)
    assert d.pdo_length_errors == 1 and any(p[:2] == b"\x10\x82" for _, p in d.outbox)


def test_garbage_nmt_and_sdo_frames_are_counted_not_raised(hw):
    d = _drive(hw)
    d.handle_nmt(b"\x01", 0.0)
    d.handle_sdo(b"\x00\x01", 0.0)
    d.handle_nmt(bytes([0x55, d.hw.node_id]), 0.0)
    assert d.malformed == 3


def _sync_pdos(d: DriveEmulator) -> None:
    """RPDO1 (controlword) latched at SYNC and TPDO1 (statusword) sent on every SYNC, then OPERATIONAL."""
    node = d.hw.node_id
    for comm, cob in ((0x1400, 0x200 + node), (0x1800, 0x4000_0000 | (0x180 + node))):  # TPDO: no RTR (bit 30)
        assert _ok(_write(d, comm, 1, "<I", 0x8000_0000 | cob))  # invalid while changing
        assert _ok(_write(d, comm, 2, "<B", 1))  # synchronous, every SYNC
        assert _ok(_write(d, comm, 1, "<I", cob))
    _write(d, 0x6060, 0, "<b", 8)  # CSP
    d.handle_nmt(bytes([0x01, node]), 0.0)
    d.outbox.clear()


def _tpdo1(d: DriveEmulator) -> list[int]:
    out = [struct.unpack_from("<H", data)[0] for cob, data in d.outbox if cob == 0x180 + d.hw.node_id]
    d.outbox.clear()
    return out


def test_syncs_drained_together_latch_every_rpdo_in_order_and_only_the_last_answers(hw):
    """sim/robot.py answers only the last SYNC of a drained batch (respond=False for the others): each earlier
    SYNC still latches its RPDO, so a controlword sequence spread over three late cycles enables the drive, and
    exactly one TPDO (the newest state) goes out instead of three copies of the same sample."""
    d = _drive(hw)
    _sync_pdos(d)
    t = 0.0
    for k, cw in enumerate((0x06, 0x07, 0x0F)):  # shutdown, switch on, enable operation
        d.handle_rpdo(0x200 + d.hw.node_id, struct.pack("<H", cw), t)
        d.handle_sync(t, respond=k == 2)
        if k < 2:
            assert _tpdo1(d) == [], k  # latched, not answered
        t += 0.005
    assert d.state is State.OPERATION_ENABLED
    sw = _tpdo1(d)
    assert len(sw) == 1 and sw[0] & 0x6F == 0x27  # OPERATION ENABLED in the one answer
    d.handle_sync(t)  # a SYNC alone answers as always
    assert len(_tpdo1(d)) == 1
