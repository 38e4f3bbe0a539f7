"""Master and emulated drives on python-can's virtual bus: bring-up, tracking, bad frames, commands.

Timing tolerances are stated per test; the virtual bus and both threads share two CPU cores with other tests,
so deadlines include a scheduling margin of a few cycles on top of the protocol's own times.
"""

from __future__ import annotations

import math
import time

import can
import numpy as np
import pytest

from onboard.motors.cia301 import NmtState
from onboard.motors.cia402 import Cia402State
from sim.cia402 import State as DriveState
from sim.protocol import NmtState as DriveNmt
from sim.rig import SimRig

pytestmark = pytest.mark.serial  # real time on a shared host: ./run test runs these alone

OE = Cia402State.OPERATION_ENABLED


@pytest.fixture
def rig():
    with SimRig() as r:
        yield r


def test_all_nodes_come_up_operation_enabled(rig):
    fb = rig.master.bring_up(timeout_s=3.0)
    assert fb.enabled and not fb.faults
    assert len(fb.joint_names) == 18
    assert all(s is OE for s in fb.states)
    assert all(n is NmtState.OPERATIONAL for n in fb.nmt_states)
    for joint in rig.config.joint_names:
        assert rig.sim.drive_state(joint) is DriveState.OPERATION_ENABLED
        assert rig.sim.nmt_state(joint) is DriveNmt.OPERATIONAL
        assert not rig.sim.brake_applied(joint)
    assert not fb.brakes.any()
    # the configuration the master wrote over SDO is what the drives now hold
    d = rig.sim.drives["left_track"]
    assert d.mode == 9 and d.od.get(0x1017) == 50 and d.od.get(0x6007) == 3
    assert d.od.get(0x1016, 1) == (127 << 16) | round(1000 * rig.config.nodes["left_track"].master_heartbeat_timeout_s)
    assert rig.sim.drives["long_arm_elbow"].mode == 8
    # and the bring-up report lists it, per drive, with the read-back value
    rep = rig.master.bringup_report["drives"]["left_track"]
    assert rep["identity"]["device name"] == "CX-402 compact drive"
    assert {"object": "0x1017:00", "value": 50, "read_back": 50}.items() <= next(
        o for o in rep["objects"] if o["object"] == "0x1017:00"
    ).items()


def test_trajectory_is_tracked_within_20_mrad_p99(rig):
    """Smooth 0.3 rad (30 mm for grippers) raised-cosine moves on every CSP joint, 4 rad/s on the tracks.
    Tolerance: a fresh sample is within 0.02 rad (2 mm) of the target it should match (the one latched at the
    SYNC before the sample, reached by interpolation at the sample) in 99 % of the cycles and within 0.05 rad
    always (~4 mrad on a quiet machine); after settling within 2 mrad of the final target. Run in lockstep
    (SimRig.run): on this 2-core VM the real-time cycle ran 2-3x late, the targets (a function of the wall
    clock) jumped by up to 58 mrad between two cycles and the drives held between late SYNCs; in lockstep the
    figure is the drives' and the master's, not the host's."""
    fb0 = rig.master.bring_up()
    csv = np.array([rig.config.nodes[j].mode == "csv" for j in rig.master.joint_names])
    grip = np.array(["gripper" in j for j in rig.master.joint_names])
    amp = np.where(grip, 0.03, 0.3)
    q0 = fb0.positions.copy()
    sent: list[np.ndarray] = []
    errors: list[np.ndarray] = []

    def targets(t, fb):
        s = min(t, 1.0)
        q = q0 + amp * 0.5 * (1 - np.cos(math.pi * s))  # 0 -> amp in 1 s, peak speed 0.47 rad/s
        if len(sent) >= 3 and t > 0.05:
            if fb.fresh.all():  # fb is the previous cycle's: sampled at the SYNC after target sent[-3]
                errors.append(np.abs(fb.positions - sent[-3])[~csv])
        sent.append(q)
        v = np.where(csv, 4.0, 0.0)
        return q, v

    fb = rig.run(1.4, targets, lockstep=True)   # the drives' own time: a late cycle is not a lag of theirs
    assert fb.enabled, [str(f) for f in fb.faults]
    err = np.percentile(np.array(errors), 99, axis=0)
    assert np.max(errors) < 0.05
    names = [j for j, c in zip(rig.master.joint_names, csv, strict=True) if not c]
    assert np.all(err < 0.02), dict(zip(names, err.round(4), strict=True))
    final = q0 + amp
    actual = rig.sim.joint_positions()
    for i, j in enumerate(rig.master.joint_names):
        if not csv[i]:
            assert abs(actual[j] - final[i]) < 0.002, (j, actual[j], final[i])
        else:
            assert abs(fb.velocities[i] - 4.0) < 0.05, (j, fb.velocities[i])


def test_initial_configuration_is_reported_after_bring_up():
    start = {"long_arm_shoulder": 0.5, "short_arm_elbow": -1.0, "long_arm_gripper": 0.04}
    with SimRig(initial_positions=start) as r:
        fb = r.master.bring_up()
        for joint, q in start.items():
            assert fb.position(joint) == pytest.approx(q, abs=0.005)


def test_malformed_unknown_and_out_of_order_frames_are_counted_and_survived(rig):
    rig.master.bring_up()
    intruder = can.Bus(interface="virtual", channel=rig.config.buses["arm_long"].channel)
    try:
        bad = [
            can.Message(arbitration_id=0x181, data=b"\x01\x02", is_extended_id=False),  # TPDO too short
            can.Message(arbitration_id=0x701, data=b"\x05\x00", is_extended_id=False),  # heartbeat 2 bytes
            can.Message(arbitration_id=0x702, data=b"\x33", is_extended_id=False),  # no such NMT state
            can.Message(arbitration_id=0x083, data=b"\x00", is_extended_id=False),  # EMCY 1 byte
            can.Message(arbitration_id=0x181, is_remote_frame=True, dlc=8, is_extended_id=False),
            can.Message(arbitration_id=0x181, data=bytes(8), is_extended_id=True),  # 29-bit id
            can.Message(arbitration_id=0x1F5, data=bytes(8), is_extended_id=False),  # unknown id
            can.Message(arbitration_id=0x585, data=bytes(8), is_extended_id=False),  # unasked SDO answer
        ]
        before = rig.master.counters["arm_long"]
        malformed0, unknown0, ooo0 = before.malformed, before.unknown, before.out_of_order
        rig.run(0.05)
        for m in bad:
            intruder.send(m)
        fb = rig.run(0.2)
        c = rig.master.counters["arm_long"]
        assert c.malformed - malformed0 == 6
        assert c.unknown - unknown0 == 1
        assert c.out_of_order - ooo0 >= 1
        assert fb.enabled and not fb.faults
    finally:
        intruder.shutdown()


def test_non_finite_targets_are_rejected_and_counted_and_the_joint_holds(rig):
    fb = rig.master.bring_up()
    i = rig.index("long_arm_elbow")
    q0 = fb.positions.copy()
    q = q0.copy()
    q[i] = float("nan")
    fb = rig.run(0.2, lambda t, f: (q, None))
    assert rig.master.counters["arm_long"].rejected_targets > 0
    assert fb.enabled
    assert abs(fb.positions[i] - q0[i]) < 0.005
    with pytest.raises(KeyError, match="no_such_joint"):
        rig.master.cycle({"no_such_joint": 0.0})


def test_quick_stop_ends_every_drive_switch_on_disabled_with_its_brake_and_enable_resumes(rig):
    """Stop category 1: quick stop ramp, then SWITCH ON DISABLED with the brake applied (0x605A = 2), seen
    in the master's feedback (statusword) and in the twin itself; never undone automatically."""
    rig.master.bring_up()
    rig.master.quick_stop("operator e-stop")
    sod = Cia402State.SWITCH_ON_DISABLED
    fb = rig.run(2.0, until=lambda f: all(s is sod for s in f.states) and f.brakes.all())
    assert all(s is sod for s in fb.states) and fb.brakes.all()
    assert fb.quick_stop_commanded and fb.faults[0].reason.value == "QUICK_STOP_COMMANDED"
    for j in rig.config.joint_names:
        d = rig.sim.drives[j]
        assert d.state is DriveState.SWITCH_ON_DISABLED and d.brake_applied, j
        states = [e for _, e in d.events if e.startswith("state")]
        assert states[-2:] == ["state QUICK_STOP_ACTIVE", "state SWITCH_ON_DISABLED"], (j, states[-3:])
    fb = rig.run(0.2)  # never reset automatically
    assert not fb.enabled and all(s is sod for s in fb.states)
    assert rig.master.enable()  # the e-stop reset: no drive fault involved
    fb = rig.run(2.0, until=lambda f: f.enabled)
    assert fb.enabled and not fb.faults and not fb.brakes.any()


def test_enable_refuses_while_a_drive_fault_is_latched(rig):
    rig.master.bring_up()
    rig.master.quick_stop()
    rig.sim.send_emcy("long_arm_wrist1", 0x2310)
    rig.run(1.0, until=lambda f: any(x.reason.value == "EMCY" for x in f.faults))
    assert rig.master.enable() is False
    fb = rig.run(0.3)
    assert not fb.enabled and fb.faults
    rig.master.fault_reset()
    fb = rig.run(2.0, until=lambda f: f.enabled)
    assert fb.enabled


def test_disable_switches_power_off_and_enable_walks_back(rig):
    rig.master.bring_up()
    rig.master.disable()
    fb = rig.run(1.0, until=lambda f: all(s is Cia402State.READY_TO_SWITCH_ON for s in f.states))
    assert all(s is Cia402State.READY_TO_SWITCH_ON for s in fb.states) and not fb.faults
    rig.master.enable()
    fb = rig.run(1.0, until=lambda f: f.enabled)
    assert fb.enabled


def test_frame_hook_sees_every_frame_and_its_errors_do_not_reach_the_loop():
    seen = {"rx": 0, "tx": 0}

    def hook(bus, direction, msg):
        seen[direction] += 1
        raise RuntimeError("recorder broke")

    with SimRig(frame_hook=hook) as r:
        r.master.bring_up()
        fb = r.run(0.2)
        assert fb.enabled
        total = {d: sum(getattr(c, f"{d}_frames") for c in r.master.counters.values()) for d in ("rx", "tx")}
        assert seen == total and r.master.hook_errors == seen["rx"] + seen["tx"]


def test_shutdown_leaves_drives_pre_operational_and_disabled(rig):
    rig.master.bring_up()
    rig.run(0.1)
    rig.master.shutdown()
    time.sleep(0.05)
    for j in rig.config.joint_names:
        assert rig.sim.nmt_state(j) is DriveNmt.PRE_OPERATIONAL
        assert rig.sim.drive_state(j) is not DriveState.OPERATION_ENABLED
        assert rig.sim.brake_applied(j)
