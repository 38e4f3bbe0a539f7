"""The bring-up script generated from the EDS and the joint configuration, without a bus, and the unit
conversions against numbers worked out by hand from the drive's documented factor group.

The hand-worked numbers are our robot's drives; the plan of every drive of each robot's drive assignment (ours,
Baxter's 17 nodes, the four-arm robot's 16: ``[motors]`` of ``models/<robot>/robot.toml``, limits from its URDF)
is checked against what CiA 402 and the configuration say it must hold (``ROBOTS``, issue 15)."""

from __future__ import annotations

import configparser
import dataclasses
import math
from fractions import Fraction
from functools import cache

import canopen
import pytest

from onboard.config import MODELS_DIR, REPO_ROOT
from onboard.motors import configuration
from onboard.motors.config import MotorsConfig
from onboard.motors.units import DriveUnits, gear_fraction, velocity_unit_scale
from onboard.motors.urdf_limits import UrdfLimit, urdf_limits
from tests.robots import ROBOTS

CFG = MotorsConfig()
LIMITS = urdf_limits()


def _od(eds: str, node_id: int) -> canopen.ObjectDictionary:
    return canopen.objectdictionary.import_od(str(MODELS_DIR / "drives" / eds), node_id)


def _read(od: canopen.ObjectDictionary) -> dict[tuple[int, int], int]:
    """What a drive fresh from the factory answers to the plan's reads: the EDS defaults (with 0x608F as
    commissioned)."""
    out = {}
    for index, sub in configuration.reads_before_plan(od):
        out[(index, sub)] = int(od.get_variable(index, sub).default)
    return out


def _steps(joint: str, eds: str, **node_changes):
    node = dataclasses.replace(CFG.nodes[joint], **node_changes)
    od = _od(eds, node.node_id)
    steps, held = configuration.plan(joint, node, CFG, od, _read(od), LIMITS[joint])
    return {(s.index, s.sub): s.value for s in steps}, held, node, od, steps


def test_gs402_joint_gets_its_factor_group_velocity_unit_and_every_stop_object():
    w, held, node, od, _ = _steps("long_arm_elbow", "gs402.eds")
    assert (w[(0x6091, 1)], w[(0x6091, 2)]) == (160, 1)
    assert (w[(0x6092, 1)], w[(0x6092, 2)]) == (6_283_185, 1)  # 1 unit = 2 pi / 6283185 rad ~ 1 urad
    assert w[(0x60A9, 0)] == 0xFEB44700  # 0.01 rpm
    assert (w[(0x60C2, 1)], w[(0x60C2, 2)]) == (5, -3) and w[(0x1006, 0)] == 5000
    assert (w[(0x605A, 0)], w[(0x605B, 0)], w[(0x605E, 0)], w[(0x6007, 0)]) == (2, 1, 2, 3)
    # 48 rad/s^2 at the joint = 48 * 160 / (2 pi) motor rev/s^2 = x 60 rpm/s = x 100 in 0.01 rpm/s
    assert w[(0x6085, 0)] == round(48.0 * 160 / (2 * math.pi) * 60 * 100)
    # URDF elbow limits +-2.6 rad in urad-ish units, plus the encoder offset scaled into them
    offset = round(533_020 * 6_283_185 / (131072 * 160))
    assert w[(0x607D, 2)] == round(2.6 * 6_283_185 / (2 * math.pi) + offset)
    assert w[(0x607D, 1)] == round(-2.6 * 6_283_185 / (2 * math.pi) + offset)
    # URDF effort 120 N m through gear 160 on a 1.27 N m rated motor: 590.6 per mille
    assert w[(0x6072, 0)] == round(1e6 * 120 / 160 / 1270)
    assert w[(0x6065, 0)] == round(0.1 * 6_283_185 / (2 * math.pi)) and w[(0x6066, 0)] == 50
    assert w[(0x1017, 0)] == 50 and w[(0x1016, 1)] == (127 << 16) | 150 and w[(0x6060, 0)] == 8


def test_cx402_joint_keeps_its_fixed_units_and_they_are_read_not_written():
    w, held, node, od, _ = _steps("front_flipper", "cx402.eds")
    assert (0x6091, 1) not in w and (0x6092, 1) not in w and (0x60A9, 0) not in w
    units = configuration.units_for(node, od, held)
    # increments: 16384 per motor rev x gear 160 per joint rev
    assert units.position_per_si == pytest.approx(16384 * 160 / (2 * math.pi))
    assert units.position_offset == 88_000
    # 0.1 rpm of the motor: 1 rad/s at the joint = 160 / (2 pi) rev/s = x 60 x 10
    assert units.velocity_per_si == pytest.approx(160 / (2 * math.pi) * 600)


def test_pdo_cob_ids_keep_bit_30_and_pdos_2_to_4_are_switched_off():
    w, held, node, od, steps = _steps("long_arm_elbow", "gs402.eds")
    comm = [s for s in steps if s.index == 0x1800 and s.sub == 1]
    assert [s.value for s in comm] == [0xC000_0183, 0x4000_0183]  # invalid while mapped, then valid; bit 30 kept
    assert [s.value for s in steps if s.index == 0x1400 and s.sub == 1] == [0x8000_0203, 0x203]
    assert w[(0x1801, 1)] == 0xC000_0283 and w[(0x1401, 1)] == 0x8000_0303  # PDO 2 off
    assert (0x1802, 1) not in w  # PDO 3 is off by default already
    mapping = [s.value for s in steps if s.index == 0x1A00]
    assert mapping == [0, 0x60410010, 0x60640020, 0x60770010, 3]


def test_following_error_window_override_and_csv_switch_monitoring_off():
    node = CFG.nodes["long_arm_wrist1"]
    od = _od("gs402.eds", node.node_id)
    steps, _ = configuration.plan("long_arm_wrist1", node, CFG, od, _read(od), LIMITS["long_arm_wrist1"], 0.02)
    assert {(s.index, s.sub): s.value for s in steps}[(0x6065, 0)] == round(0.02 * 6_283_185 / (2 * math.pi))
    w, *_ = _steps("left_track", "cx402.eds")
    assert w[(0x6065, 0)] == 0xFFFFFFFF and (w[(0x607D, 1)], w[(0x607D, 2)]) == (-(2**31), 2**31 - 1)
    assert w[(0x6060, 0)] == 9


def test_identity_checks_come_from_the_eds_device_info():
    od = _od("cx402.eds", 8)
    checks = {(c.index, c.sub): c.expected for c in configuration.identity_checks(od, CFG.nodes["front_flipper"], True)}
    assert checks == {
        (0x1000, 0): 0x00020192,
        (0x1018, 1): 0xB0B,
        (0x1018, 2): 0x00402C02,
        (0x1018, 3): 0x00010802,
        (0x1018, 4): None,
    }


def test_units_round_trip_and_direction():
    node = dataclasses.replace(CFG.nodes["long_arm_shoulder"])  # direction -1
    u = DriveUnits.from_drive(node, (131072, 1), 0xFEB44700, 1270, (160, 1), (6_283_185, 1))
    for q in (-1.9, 0.0, 0.7):
        assert u.position_si(u.position_user(q)) == pytest.approx(q, abs=2e-6)
    assert u.position_per_si < 0 and u.velocity_per_si < 0
    assert u.position_user(0.0) == round(-877_301 * 6_283_185 / (131072 * 160))
    assert velocity_unit_scale(0x00B44700) == 60 and velocity_unit_scale(0xFFB44700) == 600
    assert velocity_unit_scale(0x00B40300) == 1
    assert gear_fraction(160.0) == (160, 1) and gear_fraction(12.5) == (25, 2)
    with pytest.raises(ValueError):
        velocity_unit_scale(0x00B50300)
    grip = CFG.nodes["long_arm_gripper"]
    g = DriveUnits.from_drive(grip, (131072, 1), 0xFEB44700, 1270, (1, 1), (2000, 1))
    assert g.position_per_si == pytest.approx(1e6)  # 1 um per unit: 2000 units per 2 mm screw revolution


# ---------------------------------------------------------------------------------------------- every robot


@cache
def _assignment(name: str) -> tuple[MotorsConfig, dict[str, UrdfLimit]]:
    """The robot's drive assignment (``[motors]``: ours the defaults, another robot its file's) and its URDF's
    joint limits."""
    if name == "dualarm":
        return MotorsConfig(), urdf_limits()
    from onboard.service.config import load_config

    cfg = load_config(REPO_ROOT / "models" / name / "robot.toml")
    return cfg.motors, urdf_limits(cfg.model.path(cfg.model.urdf))


@cache
def _eds_od(eds: str, node_id: int) -> canopen.ObjectDictionary:
    return canopen.objectdictionary.import_od(str(MODELS_DIR / eds), node_id)


def _drive_od(motors: MotorsConfig, joint: str) -> canopen.ObjectDictionary:
    node = motors.nodes[joint]
    return _eds_od(motors.drive_types[node.drive].eds, node.node_id)


def _factory(od: canopen.ObjectDictionary, node) -> dict[tuple[int, int], int]:
    """What the drive answers to the plan's reads fresh from the factory: its EDS defaults, 0x608F as
    commissioned for its motor."""
    out = {k: int(od.get_variable(*k).default) for k in configuration.reads_before_plan(od)}
    out[(0x608F, 1)], out[(0x608F, 2)] = node.encoder_counts, 1
    return out


def _velocity_scale(code: int) -> float:
    """Velocity units per motor revolution per second of a 0x60A9 value (CiA 402-2 / DS 303-2: bits 31..24 the
    signed decimal prefix, bits 15..8 per minute 0x47 or per second 0x03), worked out here."""
    prefix = code >> 24
    prefix -= 256 if prefix > 127 else 0
    return {0x47: 60.0, 0x03: 1.0}[(code >> 8) & 0xFF] * 10.0**-prefix


def _expected(
    joint: str, motors: MotorsConfig, od: canopen.ObjectDictionary, read: dict, limit: UrdfLimit
) -> tuple[dict[tuple[int, int], int], tuple[float, float, float]]:
    """Every object the plan must leave in the drive but the PDOs', from the configuration, the URDF and the
    EDS: positions in urad (um) where the drive has a factor group (0x6092 feed 2 pi 1e6 per shaft turn, or the
    lead in um), else in encoder increments; velocities in 0.01 rpm of the motor where 0x60A9 is writable, else
    in the drive's own unit. And (position units per rad or m, position units at the joint's zero, velocity
    units per rad/s or m/s)."""
    n = motors.nodes[joint]
    turns = 1.0 / n.lead_m if n.lead_m > 0 else 1.0 / (2.0 * math.pi)  # joint (screw) turns per rad (m)
    res = read[(0x608F, 1)] / read[(0x608F, 2)]
    factor = 0x6092 in od and od[0x6092][1].writable
    out: dict[tuple[int, int], int] = {}
    if factor:
        g = Fraction(n.gear_ratio).limit_denominator(1000)
        feed = round(n.lead_m * 1e6) if n.lead_m > 0 else round(2e6 * math.pi)
        out |= {(0x6091, 1): g.numerator, (0x6091, 2): g.denominator, (0x6092, 1): feed, (0x6092, 2): 1}
        per_si = n.direction * feed * turns  # 1e6 per rad (m), to the rounding
        offset = round(n.zero_offset_counts * feed / (res * n.gear_ratio))
    else:
        per_si = n.direction * turns * n.gear_ratio * res
        offset = n.zero_offset_counts
    if n.referencing == "homing":
        offset = 0
    writable_unit = 0x60A9 in od and od[0x60A9].writable
    if writable_unit:
        out[(0x60A9, 0)] = 0xFEB44700
    v_per_si = abs(turns * n.gear_ratio * _velocity_scale(0xFEB44700 if writable_unit else read[(0x60A9, 0)]))
    period = 1.0 / motors.cycle_hz
    out |= {
        (0x60C2, 1): round(period * 1e3),
        (0x60C2, 2): -3,
        (0x1006, 0): round(period * 1e6),
        (0x6085, 0): max(1, round(v_per_si * n.quick_stop_decel)),
        (0x6084, 0): max(1, round(v_per_si * n.quick_stop_decel / 4)),
        (0x605A, 0): 2,
        (0x605B, 0): 1,
        (0x605E, 0): 2,
        (0x6007, 0): 3,
    }
    if 0x605C in od:
        out[(0x605C, 0)] = 1
    if limit.continuous or n.mode == "csv":
        out[(0x607D, 1)], out[(0x607D, 2)] = -(2**31), 2**31 - 1
    else:
        ends = sorted(round(per_si * x + offset) for x in (limit.lower, limit.upper))
        out[(0x607D, 1)], out[(0x607D, 2)] = ends
    motor_nm = limit.effort / (n.gear_ratio * 2.0 * math.pi * turns)  # N m at the motor
    out[(0x6072, 0)] = max(1, min(0xFFFF, round(1e6 * motor_nm / read[(0x6076, 0)])))
    if 0x6080 in od and od[0x6080].writable and limit.velocity > 0:
        out[(0x6080, 0)] = math.ceil(limit.velocity * turns * n.gear_ratio * 60.0 * 1.1)
    out[(0x6065, 0)] = max(1, round(abs(per_si) * n.following_error_window)) if n.mode == "csp" else 0xFFFFFFFF
    out[(0x6066, 0)] = round(n.following_error_time_s * 1e3)
    if n.referencing == "homing":
        out[(0x6098, 0)], out[(0x607C, 0)] = n.homing_method, round(per_si * n.home_position)
    out[(0x1017, 0)] = round(n.heartbeat_producer_s * 1e3)
    out[(0x1016, 1)] = (motors.master_node_id << 16) | round(n.master_heartbeat_timeout_s * 1e3)
    out[(0x6060, 0)] = {"csp": 8, "csv": 9}[n.mode]
    return out, (per_si, float(offset), n.direction * v_per_si)


@pytest.mark.parametrize("name", ROBOTS)
def test_every_drive_of_the_robots_assignment_is_configured_as_its_joint_and_cia402_say(name):
    """Per drive: its units, stops, URDF limits, following-error window, heartbeats and mode, and nothing else
    than these and the PDOs written; the units the master then converts with are those it configured."""
    motors, limits = _assignment(name)
    assert set(motors.joint_names) <= set(limits), "a drive for a joint the URDF lacks"
    kinds = set()
    for joint in motors.joint_names:
        n = motors.nodes[joint]
        od = _drive_od(motors, joint)
        read = _factory(od, n)
        steps, held = configuration.plan(joint, n, motors, od, read, limits[joint])
        want, (per_si, offset, v_per_si) = _expected(joint, motors, od, read, limits[joint])
        written = {(s.index, s.sub): s.value for s in steps if not 0x1400 <= s.index < 0x1C00}
        assert written == want, (
            joint,
            {k: (written.get(k), want.get(k)) for k in set(written) | set(want) if written.get(k) != want.get(k)},
        )
        for k, v in want.items():
            assert held[k] == v, (joint, k)
        u = configuration.units_for(n, od, held)
        assert (u.position_per_si, u.position_offset, u.velocity_per_si) == pytest.approx(
            (per_si, offset, v_per_si), rel=1e-12
        ), joint
        kinds.add((n.drive, n.lead_m > 0, n.mode))
    assert ("gs402", False, "csp") in kinds and ("gs402", True, "csp") in kinds  # every robot: arms, grippers


@pytest.mark.parametrize("name", ROBOTS)
def test_every_drive_of_the_robots_assignment_maps_pdo_1_on_its_node_id_and_switches_2_to_4_off(name):
    """CiA 301 7.2.2.2 on each node: PDO 1 invalid (bit 30 as the drive has it) while mapped, synchronous,
    the mode's entries, then valid on the predefined COB-ID of its own node id; every other valid PDO off."""
    motors, limits = _assignment(name)
    mappings = {
        "csp": ([0x60400010, 0x607A0020], [0x60410010, 0x60640020, 0x60770010]),
        "csv": ([0x60400010, 0x60FF0020], [0x60410010, 0x606C0020, 0x60770010]),
    }
    ids = set()
    for joint in motors.joint_names:
        n = motors.nodes[joint]
        od = _drive_od(motors, joint)
        read = _factory(od, n)
        steps, _ = configuration.plan(joint, n, motors, od, read, limits[joint])
        for comm, mapping, base, entries in (
            (0x1400, 0x1600, 0x200, mappings[n.mode][0]),
            (0x1800, 0x1A00, 0x180, mappings[n.mode][1]),
        ):
            rtr = read[(comm, 1)] & (1 << 30)
            seq = [(s.index, s.sub, s.value) for s in steps if s.index in (comm, mapping)]
            assert seq == [
                (comm, 1, rtr | 0x8000_0000 | (read[(comm, 1)] & 0x7FF)),
                (comm, 2, 1),
                (mapping, 0, 0),
                *[(mapping, k + 1, e) for k, e in enumerate(entries)],
                (mapping, 0, len(entries)),
                (comm, 1, rtr | (base + n.node_id)),
            ], joint
            for k in (1, 2, 3):
                off = [s.value for s in steps if (s.index, s.sub) == (comm + k, 1)]
                was = read[(comm + k, 1)]
                assert off == ([] if was & 0x8000_0000 else [was | 0x8000_0000]), (joint, hex(comm + k))
        ids.add((n.bus, n.node_id))
    assert len(ids) == len(motors.joint_names)  # one node id per bus and drive: no two share a COB-ID


@cache
def _eds_text(eds: str) -> configparser.ConfigParser:
    out = configparser.ConfigParser()
    out.read(MODELS_DIR / eds)
    return out


@pytest.mark.parametrize("name", ROBOTS)
def test_every_drive_of_the_robots_assignment_is_identified_by_its_eds_device_info(name):
    """0x1000 and 0x1018 against the drive type's EDS (read here with configparser), the serial where given."""
    motors, _ = _assignment(name)
    for joint in motors.joint_names:
        n = motors.nodes[joint]
        eds = _eds_text(motors.drive_types[n.drive].eds)
        info = eds["DeviceInfo"]
        check_rev = motors.drive_types[n.drive].check_revision
        checks = {
            (c.index, c.sub): c.expected for c in configuration.identity_checks(_drive_od(motors, joint), n, check_rev)
        }
        assert checks == {
            (0x1000, 0): int(eds["1000"]["DefaultValue"], 0),
            (0x1018, 1): int(info["VendorNumber"], 0),
            (0x1018, 2): int(info["ProductNumber"], 0),
            (0x1018, 3): int(info["RevisionNumber"], 0) if check_rev else None,
            (0x1018, 4): n.serial_number or None,
        }, joint
