"""Injected faults and their reactions, each within a stated deadline (virtual bus, real time).

Deadlines are the protocol time (consumer time, following-error time) plus a margin of 100 ms (20 cycles) for
scheduling on a shared 2-core machine; lower bounds check that nothing fires early.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from onboard.motors.cia402 import Cia402State
from onboard.motors.errors import DriveDidNotEnable
from onboard.motors.faults import FaultReason
from sim.cia402 import State as DriveState
from sim.rig import SimRig

pytestmark = pytest.mark.serial  # real time on a shared host: ./run test runs these alone

STOPPED = (DriveState.QUICK_STOP_ACTIVE, DriveState.SWITCH_ON_DISABLED)
MARGIN_S = 0.1


@pytest.fixture
def rig():
    with SimRig() as r:
        r.master.bring_up()
        r.run(0.1)
        yield r


def _wait_fault(rig, reason, timeout_s=1.0):
    t0 = time.monotonic()
    fb = rig.run(timeout_s, until=lambda f: any(x.reason is reason for x in f.faults))
    fault = next(x for x in fb.faults if x.reason is reason)
    return fault, time.monotonic() - t0


def _all_others_quick_stopped(rig, joint, timeout_s=MARGIN_S + 0.05):
    others = [j for j in rig.config.joint_names if j != joint]
    rig.run(timeout_s, until=lambda f: all(rig.sim.drive_state(j) in STOPPED for j in others))
    return [j for j in others if rig.sim.drive_state(j) not in STOPPED]


def test_lost_node_heartbeat_is_a_fault_within_its_consumer_time_and_stops_all(rig):
    timeout = rig.config.nodes["long_arm_wrist2"].heartbeat_timeout_s
    producer = rig.config.nodes["long_arm_wrist2"].heartbeat_producer_s
    rig.sim.stop_heartbeat("long_arm_wrist2")
    fault, dt = _wait_fault(rig, FaultReason.HEARTBEAT_LOST)
    assert (fault.joint, fault.node_id, fault.bus) == ("long_arm_wrist2", 5, "arm_long")
    assert "CAN node 5 (long_arm_wrist2) on bus arm_long" in str(fault) and "check power and wiring" in str(
        fault
    )
    assert timeout - producer - 0.01 <= dt <= timeout + MARGIN_S
    assert _all_others_quick_stopped(rig, "long_arm_wrist2") == []


def test_emcy_is_decoded_latched_and_stops_all_within_100_ms_and_is_never_reset_automatically(rig):
    rig.sim.send_emcy("short_arm_wrist1", 0x2310)
    fault, dt = _wait_fault(rig, FaultReason.EMCY)
    assert fault.joint == "short_arm_wrist1" and "0x2310 (continuous over-current)" in fault.detail
    assert dt <= MARGIN_S
    assert _all_others_quick_stopped(rig, "short_arm_wrist1") == []
    fb = rig.run(0.3)
    assert not fb.enabled and fb.state("short_arm_wrist1") is Cia402State.FAULT
    assert rig.sim.drive_state("short_arm_wrist1") is DriveState.FAULT
    rig.master.fault_reset()
    fb = rig.run(2.0, until=lambda f: f.enabled)
    assert fb.enabled and not fb.faults
    assert all(rig.sim.drive_state(j) is DriveState.OPERATION_ENABLED for j in rig.config.joint_names)


def test_jammed_joint_is_a_drive_following_error_after_the_window_time_and_stops_all(rig):
    """The drive's own monitoring (0x6065 window, 0x6066 time, written from the joint's window in rad):
    EMCY 0x8611 -> FOLLOWING_ERROR latched for that joint. Timing from the twin's own clock: the fault comes
    0x6066 after the error first exceeded the window (plus at most a few 1 ms physics steps)."""
    joint = "long_arm_elbow"
    cfg = rig.config.nodes[joint]
    i = rig.index(joint)
    rig.sim.inject_following_error(joint)
    rig.run(0.02)
    q0 = rig.master.feedback().positions.copy()
    speed = 0.5  # rad/s ramp on the jammed joint

    def ramp(t, fb):
        q = q0.copy()
        q[i] += speed * t
        return q, None

    fb = rig.run(1.5, ramp, until=lambda f: any(x.reason is FaultReason.FOLLOWING_ERROR for x in f.faults))
    fault = next(x for x in fb.faults if x.reason is FaultReason.FOLLOWING_ERROR)
    assert fault.joint == joint and "0x8611" in fault.detail
    events = rig.sim.drives[joint].events
    t_window = next(t for t, e in events if e.startswith("following error"))
    t_fault = next(t for t, e in events if e == "emcy 0x8611")
    assert cfg.following_error_time_s <= t_fault - t_window <= cfg.following_error_time_s + 0.05
    window_units = rig.sim.drives[joint].od.get(0x6065)
    assert window_units == round(cfg.following_error_window * 1e6)  # 1 position unit = 1 urad on a GS-402
    assert _all_others_quick_stopped(rig, joint) == []


def test_master_stopping_makes_every_drive_quick_stop_within_its_consumer_time():
    """The drives' heartbeat consumer (0x1016) with 0x6007 = 3: quick stop, then switch-on disabled, brake."""
    with SimRig() as rig:
        rig.master.bring_up()
        rig.run(0.2)
        # the control loop stops: no more cycles, no more master heartbeat
        time.sleep(rig.config.nodes["long_arm_elbow"].master_heartbeat_timeout_s + 0.5)
        for joint in rig.config.joint_names:
            d = rig.sim.drives[joint]
            consumer_s = rig.config.nodes[joint].master_heartbeat_timeout_s
            assert d.state is DriveState.SWITCH_ON_DISABLED and d.brake_applied, joint
            t_timeout = next(t for t, e in d.events if e == "heartbeat consumer timeout")
            reaction = t_timeout - d.last_master_heartbeat_s
            assert consumer_s <= reaction <= consumer_s + 0.02, (joint, reaction)
            assert any("emcy 0x8130" in e for _, e in d.events)
            assert any(e == "state QUICK_STOP_ACTIVE" for _, e in d.events)


def test_drive_refusing_to_enable_fails_bring_up_naming_node_joint_and_state():
    with SimRig() as rig:
        rig.sim.refuse_enable("rear_flipper")
        # a timeout long enough for the other 17 drives to enable on a loaded host (0.5 s named the turret,
        # still UNKNOWN, in CI); how soon it gives up is not asserted here (no wall-clock bounds in tests)
        with pytest.raises(DriveDidNotEnable) as info:
            rig.master.bring_up(timeout_s=3.0)
        e = info.value
        assert (e.joint, e.node_id, e.bus, e.state) == (
            "rear_flipper",
            9,
            "arm_short_base",
            "SWITCH_ON_DISABLED",
        )
        assert "CAN node 9 (rear_flipper) on bus arm_short_base stuck in SWITCH_ON_DISABLED" in str(e)


def test_each_bring_up_phase_has_its_own_timeout():
    """A configuration that uses its whole budget (18 drives take 1.6-1.9 s here quiet, 2.4-3.4 s on a loaded
    host) leaves the enabling its own ``timeout_s``: with one deadline for the whole bring-up the drives were
    named "stuck in SWITCH_ON_DISABLED" when the configuration had eaten the time."""
    with SimRig() as rig:
        m = rig.master
        real = m._configure

        def configure_until_its_deadline(nodes, deadline):
            real(nodes, deadline)
            while m._clock() < deadline + 0.05:   # the rest of the phase's budget and a little more
                m._poll()

        m._configure = configure_until_its_deadline
        fb = m.bring_up(timeout_s=4.0)
        assert fb.enabled
        assert m.bringup_phases_s["configuration"] >= 4.0
        assert set(m.bringup_phases_s) == {"boot-up", "configuration", "enabling"}


def test_silent_node_fails_bring_up_naming_it():
    from onboard.motors.errors import NodeNotResponding
    from onboard.motors.master import DriveMaster

    with SimRig() as rig:
        cfg = rig.config
        nodes = dict(cfg.nodes)
        import dataclasses

        nodes["right_track"] = dataclasses.replace(nodes["right_track"], node_id=42)  # nobody answers as 42
        master = DriveMaster(dataclasses.replace(cfg, nodes=nodes))
        try:
            with pytest.raises(NodeNotResponding, match=r"CAN node 42 \(right_track\)"):
                master.bring_up(timeout_s=0.3)
        finally:
            master.shutdown()


def test_feedback_positions_are_finite_throughout_a_fault(rig):
    rig.sim.send_emcy("front_flipper", 0x4310)
    fb = rig.run(0.2)
    assert np.all(np.isfinite(fb.positions)) and not fb.enabled
