"""Every configuration step of the bring-up, proven against the twin that starts from its vendor defaults.

Each test runs the master as it is and, parametrized, with the step it proves removed from the generated script
(``configuration.plan``): the behaviour holds with the step and breaks without it, in the same test run. The twin
reads only the EDS and the joint's physical facts, so a step the master skips leaves the vendor default in force.
Real time on python-can's virtual bus; bounds come from the protocol (ramps, windows, consumer times) measured on
the twin's own clock or positions, never from wall-clock deadlines tighter than a few cycles.
"""

from __future__ import annotations

import dataclasses
import math

import can
import numpy as np
import pytest
from can.interfaces.virtual import VirtualBus

from onboard.motors import configuration
from onboard.motors.config import MotorsConfig
from onboard.motors.errors import BringUpError, ConfigurationMismatch, FaultDuringBringUp, IdentityMismatch
from onboard.motors.faults import FaultReason
from onboard.motors.master import DriveMaster
from onboard.motors.urdf_limits import urdf_limits
from sim.cia402 import State as DriveState
from sim.hardware import hardware_from_config
from sim.rig import SimRig

pytestmark = pytest.mark.serial
LIMITS = urdf_limits()


def without(monkeypatch: pytest.MonkeyPatch, removed: tuple) -> None:
    """Remove steps from every drive's script: entries are an index (all its sub-indices) or (index, sub)."""
    if not removed:
        return
    real = configuration.plan

    def plan(*args, **kwargs):
        steps, held = real(*args, **kwargs)
        keep = [s for s in steps if s.index not in removed and (s.index, s.sub) not in removed]
        return keep, held

    monkeypatch.setattr(configuration, "plan", plan)


def ids(cases):
    return ["configured" if not c else "without_" + "_".join(_name(k) for k in c) for c in cases]


def _name(k) -> str:
    return f"0x{k[0]:04X}sub{k[1]}" if isinstance(k, tuple) else f"0x{k:04X}"


# ---------------------------------------------------------------------------------------------------- units

UNITS = [(), (0x6091, 0x6092)]


@pytest.mark.parametrize("removed", UNITS, ids=ids(UNITS))
def test_positions_are_reported_in_si_at_the_joint_with_the_encoder_offset(monkeypatch, removed):
    """Factor group 0x6091/0x6092 set from the gear and the chosen unit (1 urad / 1 um), the multi-turn zero
    offset and the direction applied in one place: the master reads what the twin's physics holds."""
    without(monkeypatch, removed)
    start = {"long_arm_shoulder": 0.5, "short_arm_elbow": -1.0, "long_arm_gripper": 0.04, "front_flipper": 0.3}
    with SimRig(initial_positions=start) as rig:
        try:
            fb = rig.master.bring_up()
        except FaultDuringBringUp:  # in the wrong units a drive may also trip its limits or window
            assert removed
            fb = rig.master.feedback()
        truth = rig.sim.joint_positions()
        errors = {j: abs(fb.position(j) - truth[j]) for j in start}
        if not removed:
            assert max(errors.values()) < 1e-4, errors
        else:  # GS-402 joints keep the vendor's increments; the CX-402 flipper has no factor group anyway
            assert errors["long_arm_shoulder"] > 0.01 and errors["long_arm_gripper"] > 0.001, errors


VELOCITY = [(), (0x60A9,)]


@pytest.mark.parametrize("removed", VELOCITY, ids=ids(VELOCITY))
def test_track_velocity_is_what_was_commanded_on_both_drive_types(monkeypatch, removed):
    """Left track on a GS-402 (velocity unit set to 0.01 rpm; the vendor default is rpm), right track on its
    CX-402 (0.1 rpm, read-only: read back and used). 1 rad/s commanded, measured on the twin's physics."""
    without(monkeypatch, removed)
    base = MotorsConfig()
    nodes = dict(base.nodes)
    nodes["left_track"] = dataclasses.replace(nodes["left_track"], drive="gs402", encoder_counts=131072)
    with SimRig(dataclasses.replace(base, nodes=nodes)) as rig:
        fb = rig.master.bring_up()
        v = np.zeros(len(fb.joint_names))
        v[rig.index("left_track")] = v[rig.index("right_track")] = 1.0
        fb = rig.run(0.6, lambda t, f: (None, v))
        left, right = rig.sim.drives["left_track"].dq, rig.sim.drives["right_track"].dq
        assert right == pytest.approx(1.0, abs=0.02)  # CX-402: read back, never written
        assert fb.velocities[rig.index("right_track")] == pytest.approx(1.0, abs=0.02)
        if not removed:
            assert left == pytest.approx(1.0, abs=0.02)
        else:
            assert abs(left) > 5.0  # 100x in rpm, up to the drive's speed limit


# ---------------------------------------------------------------------------------------------------- timing

INTERPOLATION = [(), (0x60C2,)]


@pytest.mark.parametrize("removed", INTERPOLATION, ids=ids(INTERPOLATION))
def test_interpolation_period_matches_the_cycle(monkeypatch, removed):
    """0x60C2 = 5 ms; the vendor default 1 ms makes the drives fault on the SYNC/period mismatch (EMCY 0xFF01)."""
    without(monkeypatch, removed)
    with SimRig() as rig:
        try:
            rig.master.bring_up()
            fb = rig.run(0.6)
        except FaultDuringBringUp:
            fb = rig.master.feedback()
        codes = [f.detail for f in fb.faults]
        if not removed:
            assert fb.enabled and not fb.faults
            assert rig.sim.drives["long_arm_elbow"].od.get(0x60C2, 1) == 5
        else:
            assert any("0xFF01" in c for c in codes), codes


class _SyncCutBus(VirtualBus):
    """The master's side of a bus whose SYNC frames stop reaching the wire while ``cut`` is set."""

    cut = False

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if self.cut and msg.arbitration_id == 0x080:
            return
        super().send(msg, timeout)


CYCLE_PERIOD = [(), (0x1006,)]


@pytest.mark.parametrize("removed", CYCLE_PERIOD, ids=ids(CYCLE_PERIOD))
def test_drives_watch_the_sync_through_0x1006(monkeypatch, removed):
    """SYNC stops, the heartbeat goes on: with 0x1006 set the drives stop themselves (EMCY 0xFF02 after 100
    periods); without it they hold silently and only the master's PDO timeout notices."""
    without(monkeypatch, removed)
    with SimRig() as rig:
        rig.master.shutdown()
        buses = {n: _SyncCutBus(channel=b.channel) for n, b in rig.config.buses.items()}
        rig.master = DriveMaster(rig.config, buses=buses)
        try:
            rig.master.bring_up()
            rig.run(0.2)
            for b in buses.values():
                b.cut = True
            rig.run(1.0)
            drive_says = [j for j, d in rig.sim.drives.items() if any(e == "emcy 0xFF02" for _, e in d.events)]
            if not removed:
                assert sorted(drive_says) == sorted(rig.config.joint_names)
            else:
                assert drive_says == []
        finally:
            rig.master.shutdown()
            for b in buses.values():
                b.shutdown()


# ---------------------------------------------------------------------------------------------------- stopping

QUICK_STOP = [(), (0x605A,), (0x6085,)]


@pytest.mark.parametrize("removed", QUICK_STOP, ids=ids(QUICK_STOP))
def test_quick_stop_ramps_at_the_configured_deceleration_then_brakes(monkeypatch, removed):
    """Moving at 0.5 rad/s, quick_stop(): the drive's position demand stops within v0^2 / 2a of the configured
    deceleration (v0 its speed when the ramp began; +10 %), the joint follows it, then SWITCH ON DISABLED
    with the brake applied. Measured in the twin's own time, so a slow host does not change the figure.
    Without 0x605A the vendor's option 1 ramps on the gentler 0x6084 (a / 4); without 0x6085 the vendor's
    deceleration is 6x lower."""
    without(monkeypatch, removed)
    joint = "long_arm_elbow"
    with SimRig() as rig:
        fb = rig.master.bring_up()
        i = rig.index(joint)
        q0 = fb.positions.copy()
        # lockstep: the quick stop must find the drive moving; a cycle late by more than the interpolation
        # period (seen: every cycle of a clean-clone run here) finds it holding its last target, v0 ~ 0
        rig.run(0.4, lambda t, f: (q0 + np.eye(len(q0))[i] * 0.5 * t, None), lockstep=True)
        rig.master.quick_stop("test e-stop")
        done = lambda f: f.state(joint).value == "SWITCH_ON_DISABLED" and f.brake(joint)  # noqa: E731
        fb = rig.run(6.0, until=lambda f: done(f) or "q1" in rig.sim.drives[joint].last_ramp, lockstep=True)
        d = rig.sim.drives[joint]
        ramp = dict(d.last_ramp)
        a = rig.config.nodes[joint].quick_stop_decel
        ideal = ramp["v0"] ** 2 / (2 * a)
        travel = abs(ramp.get("q1", d.demand_q) - ramp["q0"])  # so far, if the ramp has not ended
        if removed:
            assert travel > 2.0 * ideal, (ramp, ideal)
            return
        assert "q1" in ramp, (ramp, list(d.events)[-8:], [str(f) for f in fb.faults])
        fb = rig.run(3.0, until=done, lockstep=True)
        assert fb.state(joint).value == "SWITCH_ON_DISABLED" and fb.brake(joint)
        assert d.state is DriveState.SWITCH_ON_DISABLED and rig.sim.brake_applied(joint)
        assert abs(rig.sim.joint_positions()[joint] - ramp["q1"]) < 0.02
        assert ramp["v0"] > 0.05 and travel <= 1.1 * ideal + 1e-3, (ramp, ideal)


GRAVITY_START = {"long_arm_shoulder": 1.2, "short_arm_shoulder": 1.2}
SHUTDOWN = [(), (0x605B,)]


def _sag(rig, act) -> dict[str, float]:
    rig.run(0.3)
    q0 = rig.sim.joint_positions()
    act()
    worst = dict.fromkeys(GRAVITY_START, 0.0)

    def watch(t, f):
        q = rig.sim.joint_positions()
        for j in worst:
            worst[j] = max(worst[j], abs(q[j] - q0[j]))
        return None, None

    rig.run(0.4, watch)
    return worst


@pytest.mark.parametrize("removed", SHUTDOWN, ids=ids(SHUTDOWN))
def test_disable_holds_a_gravity_loaded_arm_until_the_brake_has_closed(monkeypatch, removed):
    """0x605B = 1: the drive keeps the torque until its brake is closed. The vendor default 0 cuts the torque
    at once and the arm drops for the brake's closing delay (~20-40 mrad here)."""
    without(monkeypatch, removed)
    with SimRig(initial_positions=GRAVITY_START) as rig:
        rig.master.bring_up()
        sag = _sag(rig, rig.master.disable)
        assert all(rig.sim.brake_applied(j) for j in GRAVITY_START)
        if not removed:
            assert max(sag.values()) < 0.002, sag
        else:
            assert max(sag.values()) > 0.005, sag


FAULT_REACTION = [(), (0x605E,)]


@pytest.mark.parametrize("removed", FAULT_REACTION, ids=ids(FAULT_REACTION))
def test_a_drive_fault_holds_a_gravity_loaded_arm(monkeypatch, removed):
    """0x605E = 2: a faulting drive stops on the quick-stop ramp and closes its brake under torque; the vendor
    default 0 lets the arm drop for the brake's closing delay."""
    without(monkeypatch, removed)
    with SimRig(initial_positions=GRAVITY_START) as rig:
        rig.master.bring_up()

        def fault() -> None:
            for j in GRAVITY_START:
                rig.sim.send_emcy(j, 0x2310)

        sag = _sag(rig, fault)
        assert all(rig.sim.drive_state(j) is DriveState.FAULT for j in GRAVITY_START)
        if not removed:
            assert max(sag.values()) < 0.002, sag
        else:
            assert max(sag.values()) > 0.005, sag


# ---------------------------------------------------------------------------------------------------- limits

SOFT_LIMITS = [(), (0x607D,)]


@pytest.mark.parametrize("removed", SOFT_LIMITS, ids=ids(SOFT_LIMITS))
def test_software_position_limits_from_the_urdf_clamp_targets_at_the_drive(monkeypatch, removed):
    """A target 0.3 rad past the URDF limit: the drive clamps its demand to the limit and says so (statusword
    bit 11, internal limit active). The vendor's limits are the whole int32 range."""
    without(monkeypatch, removed)
    joint = "long_arm_elbow"
    upper = LIMITS[joint].upper
    with SimRig(initial_positions={joint: upper - 0.1}) as rig:
        fb = rig.master.bring_up()
        i = rig.index(joint)
        q = fb.positions.copy()
        q[i] = upper + 0.3
        demand, bit11 = [], []

        def push(t, f):
            demand.append(rig.sim.drives[joint].demand_q)
            bit11.append(bool(f.statuswords[i] & (1 << 11)))
            return q, None

        rig.run(0.6, push)
        if not removed:
            assert max(demand) <= upper + 1e-4 and any(bit11)
        else:
            assert max(demand) > upper + 0.1 and not any(bit11)


FOLLOWING = [(), (0x6065,), (0x6066,)]


@pytest.mark.parametrize("removed", FOLLOWING, ids=ids(FOLLOWING))
def test_following_error_window_and_time_are_the_joints(monkeypatch, removed):
    """A jammed joint ramped at 0.5 rad/s: the drive latches a following error 0x6066 after the error left the
    0x6065 window (given in rad, here 0.05 rad through ``following_error_window_rad``). Vendor defaults: GS-402
    window off (0xFFFFFFFF), time 1000 ms. The rig runs in lockstep with the twin: the 50-100 ms bound is the
    drive's time, which a real-time run on a loaded host stretched (142 and 172 ms in two clean-clone runs of the
    serial part, passing alone)."""
    without(monkeypatch, removed)
    joint = "long_arm_elbow"
    with SimRig(following_error_window_rad={joint: 0.05}) as rig:
        fb = rig.master.bring_up()
        assert rig.sim.drives[joint].od.get(0x6065) == (50_000 if 0x6065 not in removed else 0xFFFFFFFF)
        i = rig.index(joint)
        q0 = fb.positions.copy()
        rig.sim.inject_following_error(joint)
        fb = rig.run(1.5, lambda t, f: (q0 + np.eye(len(q0))[i] * 0.5 * t, None),
                     until=lambda f: any(x.reason is FaultReason.FOLLOWING_ERROR for x in f.faults), lockstep=True)
        latched = [f for f in fb.faults if f.reason is FaultReason.FOLLOWING_ERROR]
        events = rig.sim.drives[joint].events
        t_window = next((t for t, e in events if e.startswith("following error")), None)
        t_fault = next((t for t, e in events if e == "emcy 0x8611"), None)
        if not removed:
            assert latched and latched[0].joint == joint
            assert 0.05 <= t_fault - t_window <= 0.1
        elif removed == (0x6065,):
            assert not latched and t_window is None
        else:
            assert not latched or t_fault - t_window > 0.5


TORQUE = [(), (0x6072,)]


@pytest.mark.parametrize("removed", TORQUE, ids=ids(TORQUE))
def test_max_torque_is_the_urdf_effort_at_the_joint(monkeypatch, removed):
    """0x6072 (per mille of the rated torque 0x6076) from the URDF effort through the gear: the twin's torque
    limit at the joint is the URDF's. The vendor's 300 % (250 % on a CX-402) is several times more."""
    without(monkeypatch, removed)
    with SimRig() as rig:
        rig.master.bring_up()
        for j in ("long_arm_shoulder", "long_arm_wrist2", "long_arm_gripper", "front_flipper"):
            force = rig.sim.drives[j].peak_force()
            if not removed:
                assert force == pytest.approx(LIMITS[j].effort, rel=0.01), j
            else:
                assert force > 1.5 * LIMITS[j].effort, j


# ---------------------------------------------------------------------------------------------------- heartbeats

CONSUMER = [(), (0x1016,), (0x6007,)]


@pytest.mark.parametrize("removed", CONSUMER, ids=ids(CONSUMER))
def test_drives_stop_on_their_own_when_the_master_stops(monkeypatch, removed):
    """The control loop stops: within the consumer time (0x1016) every drive quick-stops (0x6007 = 3) and ends
    SWITCH ON DISABLED with the brake. Without 0x1016 no drive notices the heartbeat (only later the missing
    SYNC, 0x1006, as a fault); without 0x6007 the vendor's option 1 makes the heartbeat loss a fault."""
    import time

    without(monkeypatch, removed)
    with SimRig() as rig:
        rig.master.bring_up()
        rig.run(0.1)
        time.sleep(rig.config.nodes["long_arm_elbow"].master_heartbeat_timeout_s + 0.5)
        states = {j: rig.sim.drive_state(j) for j in rig.config.joint_names}
        noticed = {
            j for j, d in rig.sim.drives.items() if any(e == "heartbeat consumer timeout" for _, e in d.events)
        }
        if not removed:
            assert set(states.values()) == {DriveState.SWITCH_ON_DISABLED} and noticed == set(states)
            assert all(rig.sim.brake_applied(j) for j in states)
        elif removed == (0x1016,):
            assert noticed == set()
        else:
            assert set(states.values()) == {DriveState.FAULT} and noticed == set(states)


PRODUCER = [(), (0x1017,)]


@pytest.mark.parametrize("removed", PRODUCER, ids=ids(PRODUCER))
def test_drives_produce_the_heartbeat_the_master_watches(monkeypatch, removed):
    without(monkeypatch, removed)
    with SimRig() as rig:
        try:
            rig.master.bring_up()
            fb = rig.run(0.5)
        except FaultDuringBringUp:
            fb = rig.master.feedback()
        lost = [f for f in rig.master.faults if f.reason is FaultReason.HEARTBEAT_LOST]
        assert (not lost and fb.enabled) if not removed else len(lost) == len(rig.config.joint_names)


# ---------------------------------------------------------------------------------------------------- PDOs, mode

PDO_TYPE = [(), ((0x1800, 2),), ((0x1400, 2),)]


@pytest.mark.parametrize("removed", PDO_TYPE, ids=ids(PDO_TYPE))
def test_pdos_are_synchronous(monkeypatch, removed):
    """Transmission type 1 on TPDO1 and RPDO1. The vendor's 255 (event-driven) sends a TPDO only when its data
    changes (a still drive goes silent: PDO timeout) and applies an RPDO on arrival, not at the SYNC."""
    without(monkeypatch, removed)
    with SimRig() as rig:
        rig.master.bring_up()
        if removed == ((0x1800, 2),):   # the PDO timeout counts cycles (60 on the tolerant rig): a slowed
            fb = rig.run(3.0, until=lambda f: any(x.reason is FaultReason.PDO_TIMEOUT for x in f.faults))
        else:                           # host runs fewer of them in 0.4 s (failed so once, passing in CI)
            fb = rig.run(0.4)
        d = rig.sim.drives["long_arm_elbow"]
        ttypes = (d.od.get(0x1800, 2), d.od.get(0x1400, 2))
        if not removed:
            assert fb.enabled and not fb.faults and ttypes == (1, 1)
        elif removed == ((0x1800, 2),):
            assert any(f.reason is FaultReason.PDO_TIMEOUT for f in fb.faults)
        else:
            assert ttypes == (1, 255) and d.rpdos[0].ttype == 255


MODE = [(), (0x6060,)]


@pytest.mark.parametrize("removed", MODE, ids=ids(MODE))
def test_mode_of_operation_is_set_and_read_back(monkeypatch, removed):
    without(monkeypatch, removed)
    with SimRig() as rig:
        if not removed:
            rig.master.bring_up()
            assert rig.sim.drives["left_track"].mode == 9 and rig.sim.drives["long_arm_elbow"].mode == 8
        else:
            with pytest.raises(ConfigurationMismatch, match=r"0x6061 modes of operation display is 0"):
                rig.master.bring_up()


def test_tpdo_cob_ids_keep_the_devices_rtr_bit():
    """The drives answer no remote frames and refuse a COB-ID without bit 30 (the one-line change that writes
    ``base + node_id`` without ``keep`` in ``configuration.plan`` makes bring-up fail with abort 0x06090030)."""
    with SimRig() as rig:
        rig.master.bring_up()
        for j, d in rig.sim.drives.items():
            assert d.od.get(0x1800, 1) == 0x4000_0180 + d.node_id, j
            assert d.od.get(0x1801, 1) & 0x8000_0000, j  # TPDO2 switched off


# ---------------------------------------------------------------------------------------------------- checks


@pytest.mark.parametrize("checked", [True, False], ids=["identity_checked", "without_identity_check"])
def test_a_swapped_drive_stops_bring_up_before_anything_is_written(monkeypatch, checked):
    """The twin has a CX-402 where the configuration expects a GS-402 (a swapped cable): 0x1018 differs,
    bring-up stops naming bus, node, joint, object and both values, and the drive still has its defaults."""
    if not checked:
        monkeypatch.setattr(configuration, "identity_checks", lambda *a, **k: [])
    base = MotorsConfig()
    hw = hardware_from_config(base)
    cx = hw["front_flipper"].eds
    swapped = {"short_arm_yaw": dataclasses.replace(hw["short_arm_yaw"], eds=cx)}
    with SimRig(hardware=swapped) as rig:
        with pytest.raises(BringUpError) as info:
            rig.master.bring_up()
        e = info.value
        d = rig.sim.drives["short_arm_yaw"]
        if checked:
            assert isinstance(e, IdentityMismatch)
            assert (e.bus, e.node_id, e.joint, e.obj) == ("arm_short_base", 1, "short_arm_yaw", "0x1018:01")
            assert (e.expected, e.actual) == (0x4D2, 0xB0B)
            assert "CAN node 1 (short_arm_yaw) on bus arm_short_base" in str(e) and "0x00000B0B" in str(e)
            assert d.od.get(0x1017) == 0 and d.od.get(0x6060) == 0  # nothing written
        else:
            assert not isinstance(e, IdentityMismatch)


def test_a_value_the_drive_does_not_keep_is_named_with_both_values():
    """Read back after every write (the one-line change that skips the read-back in ``bringup.py`` lets this
    bring-up succeed with a deceleration the drive does not have)."""
    with SimRig() as rig:
        rig.sim.store_other_value("long_arm_wrist1", 0x6085, 0, 1234)
        with pytest.raises(ConfigurationMismatch) as info:
            rig.master.bring_up()
        e = info.value
        assert (e.joint, e.node_id, e.bus, e.obj, e.actual) == ("long_arm_wrist1", 4, "arm_long", "0x6085:00", 1234)
        qs = rig.config.nodes["long_arm_wrist1"].quick_stop_decel   # rad/s^2 at the joint, x gear 50 in 0.01 rpm/s
        assert e.expected == round(qs * 50 * 100 * 60 / (2 * math.pi))
        assert "wrote" in str(e) and "reports 1234" in str(e)


REFERENCED = [True, False]


@pytest.mark.parametrize("checked", REFERENCED, ids=["referencing_checked", "without_referencing_check"])
def test_an_unreferenced_joint_is_a_named_fault(monkeypatch, checked):
    if not checked:
        real = configuration.reads_before_plan
        monkeypatch.setattr(
            configuration, "reads_before_plan", lambda od: [k for k in real(od) if k != (0x2010, 0)]
        )
    base = MotorsConfig()
    hw = hardware_from_config(base)
    lost = {"front_flipper": dataclasses.replace(hw["front_flipper"], absolute=False)}
    with SimRig(hardware=lost) as rig:
        if checked:
            with pytest.raises(FaultDuringBringUp, match=r"front_flipper.*NOT_REFERENCED"):
                rig.master.bring_up()
            assert rig.master.faults[0].reason is FaultReason.NOT_REFERENCED
            assert rig.master.bringup_report["drives"]["front_flipper"]["referenced"] is False
        else:
            assert rig.master.bring_up().enabled
