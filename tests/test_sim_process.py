"""The twin in its own process (``python -m sim``) on python-can's udp_multicast bus, driven by a master in
this process exactly as it would drive the robot; then the twin is killed (-9) and the master says so."""

from __future__ import annotations

import dataclasses
import os
import random
import signal
import subprocess
import sys
import time

import pytest

from onboard.motors.buses import open_buses, parse_can_spec
from onboard.motors.config import MotorsConfig
from onboard.motors.faults import FaultReason
from onboard.motors.master import DriveMaster

pytestmark = pytest.mark.serial
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_can_spec_accepts_udp_multicast_groups_with_ports():
    assert parse_can_spec("udp_multicast:239.74.163.2@43200,239.74.163.3") == (
        "udp_multicast", ["239.74.163.2@43200", "239.74.163.3"]
    )
    with pytest.raises(ValueError, match="interface must be one of socketcan, virtual, udp_multicast"):
        parse_can_spec("pcan:1")


def _run_master(master: DriveMaster, seconds: float, targets=None, until=None):
    period = master.config.cycle_period_s
    t0 = next_t = time.monotonic()
    fb = master.feedback()
    while time.monotonic() - t0 < seconds and not (until and until(fb)):
        fb = master.cycle(*(targets(time.monotonic() - t0, fb) if targets else (None, None)))
        next_t += period
        time.sleep(max(0.0, next_t - time.monotonic()))
    return fb


def test_the_twin_in_its_own_process_is_driven_over_udp_multicast_and_its_death_is_a_fault():
    port = random.randint(40_000, 49_000)
    spec = f"udp_multicast:239.74.163.2@{port},239.74.163.3@{port + 1}"
    twin = subprocess.Popen(
        [sys.executable, "-m", "sim", "--can", spec, "--duration", "60", "--status-s", "1", "--physics-hz", "500"],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )
    # a functional test across processes on a shared 2-core host: generous timeouts (timing is bench_can's job)
    base = MotorsConfig()
    slack = {"heartbeat_timeout_s": 1.5, "master_heartbeat_timeout_s": 1.5}
    cfg = dataclasses.replace(
        base,
        nodes={j: dataclasses.replace(n, **slack) for j, n in base.nodes.items()},
        pdo_timeout_cycles=400,
        bring_up_timeout_s=10.0,
    )
    buses = open_buses(spec, cfg.buses)
    # the twin's physics falls behind real time when the host is loaded: wide following-error windows
    master = DriveMaster(cfg, buses=buses, following_error_window_rad=dict.fromkeys(
        [j for j, n in cfg.nodes.items() if n.mode == "csp" and not n.prismatic], 0.5))
    try:
        lines = [twin.stdout.readline() for _ in range(2)]  # pybullet prints its build time first
        assert any(ln.startswith("sim: 18 drives") for ln in lines), lines
        fb = master.bring_up(timeout_s=10.0)
        assert fb.enabled, [str(f) for f in fb.faults]
        assert fb.position("long_arm_elbow") == pytest.approx(2.48, abs=1e-3)  # the folded preset
        i = fb.joint_names.index("long_arm_wrist1")
        q0 = fb.positions.copy()
        q = q0.copy()
        q[i] += 0.2

        def ramp(t, f):  # 0.2 rad in 1 s, then hold
            return q0 + (q - q0) * min(t, 1.0), None

        hold = (q, None)

        fb = _run_master(master, 1.0, ramp)
        # then hold the target until the joint is there (a loaded host slows the twin's physics, not its logic)
        there = lambda f: abs(f.position("long_arm_wrist1") - q[i]) < 0.01  # noqa: E731
        fb = _run_master(master, 6.0, lambda t, f: hold, until=there)
        assert fb.enabled, [str(f) for f in fb.faults]
        assert fb.position("long_arm_wrist1") == pytest.approx(q[i], abs=0.01)
        master.quick_stop("test")
        stopped = lambda f: all(s.value == "SWITCH_ON_DISABLED" for s in f.states) and f.brakes.all()  # noqa: E731
        fb = _run_master(master, 5.0, until=stopped)
        assert all(s.value == "SWITCH_ON_DISABLED" for s in fb.states) and fb.brakes.all()
        assert master.enable()
        fb = _run_master(master, 5.0, until=lambda f: f.enabled)
        assert fb.enabled
        os.kill(twin.pid, signal.SIGKILL)
        twin.wait(timeout=10)
        fb = _run_master(master, 2.5)
        lost = {f.joint for f in fb.faults if f.reason is FaultReason.HEARTBEAT_LOST}
        assert lost == set(cfg.joint_names) and not fb.enabled
    finally:
        if twin.poll() is None:
            twin.kill()
            twin.wait(timeout=10)
        master.shutdown(timeout_s=0.2)
        for b in buses.values():
            b.shutdown()


def test_udp_multicast_buses_sharing_a_port_are_refused_with_the_reason():
    """On Linux a socket bound to a port receives the datagrams of every group joined on that port: two buses
    on one port hear each other and two drives with one node id (one per bus) both answer an SDO request
    (seen: 'Node returned a value for 0x1000:00 instead' in the bring-up's identity check)."""
    cfg = MotorsConfig()
    with pytest.raises(ValueError, match="must each have their own port"):
        open_buses("udp_multicast:239.74.163.2,239.74.163.3", cfg.buses)
    with pytest.raises(ValueError, match="must each have their own port"):
        open_buses("udp_multicast:239.74.163.2@43113,239.74.163.3", cfg.buses)
