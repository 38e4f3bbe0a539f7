"""Faults and recovery: a drive that reboots, a clean shutdown the next start resumes from, EMCY warnings vs
errors, bus-off and error-passive error frames, SYNC from send_periodic, the txqueuelen check.

Real time on python-can's virtual bus (marked serial); deadlines are generous multiples of the protocol times.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from collections.abc import Callable

import can
import pytest

from onboard.motors.config import MotorsConfig
from onboard.motors.errors import TxQueueTooShort
from onboard.motors.faults import FaultReason
from onboard.motors.feedback import Feedback
from onboard.motors.master import DriveMaster
from onboard.motors.timing import check_txqueuelen
from sim.cia402 import State as DriveState
from sim.protocol import NmtState as DriveNmt
from sim.rig import SimRig

pytestmark = pytest.mark.serial


@pytest.mark.parametrize("clear", [True, False], ids=["consumer_cleared", "without_clearing"])
def test_clean_shutdown_clears_the_heartbeat_consumers_and_the_next_start_resumes(clear):
    """After shutdown the drives are PRE-OPERATIONAL, braked, and no longer watch the master (0x1016:1 = 0),
    so they do not time out into EMCY 0x8130 once we are gone; a new master brings them up without a fault
    reset or a power cycle. Without clearing (motors.clear_consumer_on_shutdown = false) every drive reports
    the lost heartbeat after we left."""
    cfg = dataclasses.replace(MotorsConfig(), clear_consumer_on_shutdown=clear)
    with SimRig(cfg) as rig:
        rig.master.bring_up()
        rig.run(0.2)
        rig.master.shutdown()
        t_shutdown = time.monotonic()
        time.sleep(rig.config.nodes["long_arm_elbow"].master_heartbeat_timeout_s + 0.3)
        timed_out = [
            j for j, d in rig.sim.drives.items()
            if any(e == "heartbeat consumer timeout" and t > t_shutdown for t, e in d.events)
        ]
        for j, d in rig.sim.drives.items():
            assert d.nmt is DriveNmt.PRE_OPERATIONAL and d.brake_applied, j
        if not clear:
            assert sorted(timed_out) == sorted(rig.config.joint_names)
            return
        assert timed_out == []
        assert all(d.od.get(0x1016, 1) == 0 for d in rig.sim.drives.values())
        assert all(d.state is not DriveState.FAULT for d in rig.sim.drives.values())
        rig.master = DriveMaster(rig.config)
        fb = rig.master.bring_up()  # no reset_faults, no power cycle
        assert fb.enabled and not fb.faults


def test_a_rebooted_drive_is_reconfigured_at_once_and_enabled_only_on_a_fault_reset():
    """Supply glitch on one drive: boot-up while running -> DRIVE_REBOOTED latched, every drive quick-stops;
    the master configures the rebooted drive again in the background (its vendor defaults are back), but it
    stays PRE-OPERATIONAL and disabled until the operator's fault reset. (The one-line change that drops the
    ``reconfigure_in_background`` call in monitoring.py leaves it on its vendor defaults: the last asserts
    fail.)"""
    joint = "short_arm_wrist2"
    with SimRig() as rig:
        rig.master.bring_up()
        rig.run(0.2)
        d = rig.sim.drives[joint]
        configured_decel = d.od.get(0x6085)
        rig.sim.power_cycle(joint)
        fb = rig.run(1.0, until=lambda f: any(x.reason is FaultReason.DRIVE_REBOOTED for x in f.faults))
        fault = next(x for x in fb.faults if x.reason is FaultReason.DRIVE_REBOOTED)
        assert fault.joint == joint and "reconfigured" in fault.detail
        fb = rig.run(2.0, until=lambda f: d.od.get(0x1017) == 50 and d.od.get(0x6085) == configured_decel)
        assert d.od.get(0x6085) == configured_decel and d.od.get(0x60A9) == 0xFEB44700  # configured again
        fb = rig.run(0.5)
        assert not fb.enabled and d.nmt is DriveNmt.PRE_OPERATIONAL and d.state is DriveState.SWITCH_ON_DISABLED
        rig.master.fault_reset()
        fb = rig.run(3.0, until=lambda f: f.enabled)
        assert fb.enabled and not fb.faults, ([str(f) for f in fb.faults], d.nmt, d.state, list(d.events)[-8:])
        assert d.nmt is DriveNmt.OPERATIONAL and d.state is DriveState.OPERATION_ENABLED


def test_a_tpdo_read_in_the_same_drain_as_the_boot_up_is_not_the_rebooted_drives_state():
    """The drive answers a SYNC with its TPDO (OPERATION ENABLED) and reboots before the master reads it: the
    master's next drain holds that TPDO, then the boot-up. The TPDO describes the drive before its reboot; taken
    as its state, the image kept OPERATION ENABLED through the reconfiguration, so the fault reset's NMT start
    ended the recovery at once and the drive's first real TPDO (SWITCH ON DISABLED) latched DRIVE_LEFT_ENABLED:
    the robot never enabled (a clean-clone CI failure of the test above). Lockstep places the reboot exactly
    between the TPDO and the master's drain; without ``node.tpdo_count = 0`` at the boot-up (monitoring.py)
    the last asserts fail."""
    joint = "short_arm_wrist2"
    with SimRig() as rig:
        rig.master.bring_up()
        rig.run(0.2)
        d = rig.sim.drives[joint]
        node = rig.master._nodes[rig.index(joint)]
        rig.sim.begin_lockstep()
        period, dt = rig.period_s, rig.sim.dt_s

        def cycles(n: int, until: Callable[[Feedback], bool]) -> Feedback:
            for _ in range(n):
                fb = rig.master.cycle()
                rig.sim.step_period(period)
                if until(fb):
                    return fb
                time.sleep(period)  # the reconfiguration's SDO worker runs in real time
            return fb

        try:
            assert d.state is DriveState.OPERATION_ENABLED
            rig.master.cycle()              # RPDO + SYNC out
            rig.sim.step_period(dt)         # the drive answers the SYNC with its TPDO ...
            rig.sim.power_cycle(joint)      # ... and reboots before the master has read it
            rig.sim.step_period(period - dt)
            fb = cycles(1000, lambda f: node.reconfig is not None and not node.reconfig.is_alive())
            assert [x.reason for x in fb.faults] == [FaultReason.DRIVE_REBOOTED]
            assert d.od.get(0x6085) != 0 and d.state is DriveState.SWITCH_ON_DISABLED  # configured, not started
            rig.master.fault_reset()
            fb = cycles(1000, lambda f: f.enabled or bool(f.faults))
        finally:
            rig.sim.end_lockstep()
        assert fb.enabled and not fb.faults, [str(f) for f in fb.faults]
        assert d.state is DriveState.OPERATION_ENABLED


def test_emcy_warnings_are_reported_errors_latched_for_their_drive():
    with SimRig() as rig:
        rig.master.bring_up()
        rig.run(0.1)
        rig.sim.send_emcy("long_arm_wrist3", 0x4310, enter_fault=False)  # over-temperature warning, register 0
        fb = rig.run(0.3, until=lambda f: bool(f.warnings))
        assert fb.enabled and not fb.faults
        assert fb.warnings and fb.warnings[-1].joint == "long_arm_wrist3" and "0x4310" in fb.warnings[-1].detail
        rig.sim.send_emcy("long_arm_wrist3", 0x4310)  # now an error: register bit 0, the drive faults
        fb = rig.run(0.5, until=lambda f: any(x.reason is FaultReason.EMCY for x in f.faults))
        emcy = [x for x in fb.faults if x.reason is FaultReason.EMCY]
        assert [x.joint for x in emcy] == ["long_arm_wrist3"] and not fb.enabled


def test_bus_off_is_latched_and_the_bus_reopened_error_passive_is_a_warning():
    with SimRig() as rig:
        rig.master.bring_up()
        rig.run(0.1)
        channel = rig.config.buses["arm_short_base"].channel
        intruder = can.Bus(interface="virtual", channel=channel)
        try:
            passive = bytes([0, 0x20, 0, 0, 0, 0, 0, 0])  # controller problem: TX error-passive
            intruder.send(can.Message(arbitration_id=0x004, is_error_frame=True, data=passive))
            fb = rig.run(0.2, until=lambda f: bool(f.warnings))
            assert not fb.faults and "error-passive" in fb.warnings[-1].detail
            intruder.send(can.Message(arbitration_id=0x040, is_error_frame=True, data=bytes(8)))
            fb = rig.run(0.5, until=lambda f: bool(f.faults))
            assert fb.faults[0].reason is FaultReason.BUS_OFF and fb.faults[0].bus == "arm_short_base"
            assert rig.master.counters["arm_short_base"].reopened == 1
        finally:
            intruder.shutdown()
        rig.master.fault_reset()
        fb = rig.run(3.0, until=lambda f: f.enabled)
        assert fb.enabled, [str(f) for f in fb.faults]


def test_sync_from_send_periodic_drives_the_cycle():
    """motors.sync_source = "kernel": SYNC comes from python-can's send_periodic (the SocketCAN broadcast
    manager on a real bus; a thread on the virtual one), never from cycle(); the drives follow targets."""
    sent = {"sync": 0}

    def hook(bus, direction, msg):
        if direction == "tx" and msg.arbitration_id == 0x080:
            sent["sync"] += 1

    cfg = dataclasses.replace(MotorsConfig(), sync_source="kernel")
    with SimRig(cfg, frame_hook=hook) as rig:
        fb = rig.master.bring_up()
        q = fb.positions.copy()
        i = rig.index("long_arm_wrist1")
        q[i] += 0.1
        fb = rig.run(1.0, lambda t, f: (q, None))
        assert fb.enabled, [str(f) for f in fb.faults]
        assert abs(rig.sim.joint_positions()["long_arm_wrist1"] - q[i]) < 0.005
        assert sent["sync"] == 0 and rig.master.bringup_report["sync_source"]["arm_long"] == "kernel"
        assert rig.sim.drives["long_arm_wrist1"].last_sync_s is not None


def test_txqueuelen_shorter_than_a_cycle_burst_is_refused_naming_the_fix(tmp_path):
    (tmp_path / "can1").mkdir()
    (tmp_path / "can1" / "tx_queue_len").write_text("10\n")
    with pytest.raises(TxQueueTooShort, match=r"sudo ip link set can1 txqueuelen 1000"):
        check_txqueuelen("arm_short_base", "can1", 11, sysfs=tmp_path)
    (tmp_path / "can1" / "tx_queue_len").write_text("1000\n")
    assert check_txqueuelen("arm_short_base", "can1", 11, sysfs=tmp_path) == 1000
    assert check_txqueuelen("arm_short_base", "can9", 11, sysfs=tmp_path) is None  # not a SocketCAN interface


def test_an_unreferenced_joint_is_homed_on_request_and_then_reported_in_si():
    """Flipper with an incremental encoder (referencing = "homing", method 37 on the current position, the
    joint held in a fixture at home_position): NOT_REFERENCED at bring-up, every drive stopped; home() runs
    mode 6 on it while the loop cycles, then the flipper reports the twin's position and the robot enables."""
    base = MotorsConfig()
    nodes = dict(base.nodes)
    nodes["front_flipper"] = dataclasses.replace(nodes["front_flipper"], referencing="homing", home_position=0.3)
    with SimRig(dataclasses.replace(base, nodes=nodes), initial_positions={"front_flipper": 0.3}) as rig:
        with pytest.raises(Exception, match="NOT_REFERENCED"):
            rig.master.bring_up()
        fb = rig.run(0.2)
        assert not fb.enabled and fb.referenced[rig.index("front_flipper")] is False
        assert rig.master.home() is True
        fb = rig.run(5.0, until=lambda f: f.enabled and all(f.referenced))
        assert fb.enabled and all(fb.referenced), [str(f) for f in fb.faults]
        assert fb.position("front_flipper") == pytest.approx(rig.sim.joint_positions()["front_flipper"], abs=1e-3)
        assert rig.sim.drives["front_flipper"].mode == 8 and rig.sim.drives["front_flipper"].referenced
        assert rig.master.home() is False  # nothing left to home


def test_a_fault_reset_during_the_reconfiguration_starts_the_drive_once_it_is_configured():
    """The operator resets while the rebooted drive is still being configured: the drive is started and
    enabled as soon as the worker finishes (before, the reset was ignored for it: no start, no fault, the robot
    silently never enabled; ``fault_reset`` only started drives whose worker had already ended)."""
    joint = "short_arm_wrist2"
    # the enable timeout (bring_up_timeout_s) shorter than the time the worker is held after the reset: it
    # runs from the drive's start, not from the reset (it latched ENABLE_TIMEOUT in a clean-clone run here,
    # the reconfiguration having outlasted the 3 s under load)
    with SimRig(dataclasses.replace(MotorsConfig(), bring_up_timeout_s=1.0)) as rig:
        rig.master.bring_up(timeout_s=5.0)
        rig.run(0.2)
        node = rig.master._by_joint[joint]
        real = rig.master._configure_one
        release = threading.Event()

        def configure_then_wait(n):
            real(n)
            if n is node:
                release.wait(5.0)                    # the worker ends only when the test lets it

        rig.master._configure_one = configure_then_wait
        rig.sim.power_cycle(joint)
        fb = rig.run(1.0, until=lambda f: any(x.reason is FaultReason.DRIVE_REBOOTED for x in f.faults))
        rig.run(0.5)                                 # the other drives have quick-stopped
        assert node.reconfig is not None and node.reconfig.is_alive()
        rig.master.fault_reset()                     # while its worker still runs
        fb = rig.run(1.5)
        assert not fb.enabled and not fb.faults, [str(f) for f in fb.faults]   # waiting, not timed out
        release.set()
        fb = rig.run(4.0, until=lambda f: f.enabled)
        d = rig.sim.drives[joint]
        assert fb.enabled and not fb.faults, [str(f) for f in fb.faults]
        assert d.nmt is DriveNmt.OPERATIONAL and d.state is DriveState.OPERATION_ENABLED
        assert d.od.get(0x60A9) == 0xFEB44700                             # configured, not vendor defaults


def test_bring_up_can_hold_unreferenced_joints_instead_of_refusing_so_the_operator_can_home_them():
    """``bring_up(allow_unreferenced=True)``: when NOT_REFERENCED is the only fault it returns (the service
    starts and shows the joint) with every drive held out of OPERATION ENABLED on the twin; any other fault
    still raises. ``home()`` then enables the robot."""
    base = MotorsConfig()
    nodes = dict(base.nodes)
    nodes["front_flipper"] = dataclasses.replace(nodes["front_flipper"], referencing="homing", home_position=0.3)
    with SimRig(dataclasses.replace(base, nodes=nodes), initial_positions={"front_flipper": 0.3}) as rig:
        fb = rig.master.bring_up(allow_unreferenced=True)
        assert not fb.enabled and [f.reason.value for f in fb.faults] == ["NOT_REFERENCED"]
        assert [j for j, r in zip(fb.joint_names, fb.referenced, strict=True) if not r] == ["front_flipper"]
        assert all(fb.fresh), "returned before every drive had reported its actual values"
        fb = rig.run(0.3)
        enabled = [j for j in fb.joint_names if rig.sim.drives[j].state.value == "OPERATION_ENABLED"]
        assert enabled == [], f"drives enabled with an unreferenced joint: {enabled}"
        assert rig.master.home() is True
        fb = rig.run(5.0, until=lambda f: f.enabled and all(f.referenced))
        assert fb.enabled and all(fb.referenced), [str(f) for f in fb.faults]


def test_a_homing_error_reported_by_the_drive_fails_the_homing_at_once_naming_it():
    """Statusword bit 13 in homing mode is the drive's "homing error" (here: a method the twin does not have):
    NOT_REFERENCED is latched again with that reason within a second of cycles, not after the 10 s timeout,
    and the robot stays disabled."""
    base = MotorsConfig()
    nodes = dict(base.nodes)
    nodes["front_flipper"] = dataclasses.replace(nodes["front_flipper"], referencing="homing", homing_method=1)
    with SimRig(dataclasses.replace(base, nodes=nodes)) as rig:
        rig.master.bring_up(allow_unreferenced=True)
        assert rig.master.home() is True
        fb = rig.run(1.0, until=lambda f: any("homing error" in str(x) for x in f.faults))
        faults = [str(f) for f in fb.faults]
        assert any("NOT_REFERENCED" in f and "homing error (statusword bit 13) for method 1" in f for f in faults), \
            faults
        assert not fb.enabled and not fb.referenced[rig.index("front_flipper")]


def test_a_homing_outcome_is_latched_by_the_cycle_so_no_feedback_is_enabled_with_the_fault():
    """The homing worker leaves its outcome on the drive image and the next cycle latches it: a worker that
    latched NOT_REFERENCED itself, between the cycle's enable check and its copy of the fault list, gave one
    feedback that was enabled with the fault in it (a clean-clone CI run on a loaded host failed the test
    above so). Every latch is recorded with the thread that made it: all are the cycle's, the homing error
    among them, and no feedback is enabled with a fault."""
    base = MotorsConfig()
    nodes = dict(base.nodes)
    nodes["front_flipper"] = dataclasses.replace(nodes["front_flipper"], referencing="homing", homing_method=1)
    with SimRig(dataclasses.replace(base, nodes=nodes)) as rig:
        rig.master.bring_up(allow_unreferenced=True)
        latch = rig.master._latch
        by_thread: list[tuple[str, str]] = []

        def recording_latch(reason, node, detail, now, bus=None):
            by_thread.append((threading.current_thread().name, detail))
            latch(reason, node, detail, now, bus)

        rig.master._latch = recording_latch  # type: ignore[method-assign]
        assert rig.master.home() is True
        seen: list = []
        fb = rig.run(2.0, until=lambda f: seen.append(f) or any("homing error" in str(x) for x in f.faults))
        assert any("homing error" in d for _, d in by_thread), by_thread
        assert {t for t, _ in by_thread} == {threading.current_thread().name}, by_thread
        assert not fb.enabled
        assert not any(f.enabled and f.faults for f in seen), "a feedback was enabled with a fault latched"
