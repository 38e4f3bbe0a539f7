"""The bring-up script generated from the EDS and the joint configuration, without a bus, and the unit
conversions against numbers worked out by hand from the drive's documented factor group."""

from __future__ import annotations

import dataclasses
import math

import canopen
import pytest

from onboard.config import MODELS_DIR
from onboard.motors import configuration
from onboard.motors.config import MotorsConfig
from onboard.motors.units import DriveUnits, gear_fraction, velocity_unit_scale
from onboard.motors.urdf_limits import urdf_limits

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
    assert checks == {(0x1000, 0): 0x00020192, (0x1018, 1): 0xB0B, (0x1018, 2): 0x00402C02,
                      (0x1018, 3): 0x00010802, (0x1018, 4): None}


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
