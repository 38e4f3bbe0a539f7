"""A master and a simulated robot on fresh ``virtual`` CAN channels, with a paced cycle runner.

Used by the loopback tests and ``bench/bench_can.py``: every rig gets channel names of its own, so rigs in
parallel test processes or threads never hear each other.
"""

from __future__ import annotations

import dataclasses
import time
import uuid
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import can
import numpy as np

from onboard.motors.config import MotorsConfig
from onboard.motors.feedback import Feedback
from onboard.motors.master import DriveMaster, FrameHook
from sim.hardware import JointHardware
from sim.robot import SimulatedRobot

TargetsFn = Callable[[float, Feedback], tuple[object, object]]
TOLERANT_HEARTBEAT_S = 0.4
TOLERANT_PDO_CYCLES = 60
TOLERANT_SDO_S = 1.0   # a twin sharing a loaded host (its thread starved) answered a first SDO after > 200 ms


def tolerant_motors(config: MotorsConfig) -> MotorsConfig:
    """Heartbeat consumer times (both ways) >= TOLERANT_HEARTBEAT_S, PDO timeout >= TOLERANT_PDO_CYCLES, SDO
    timeout >= TOLERANT_SDO_S."""
    nodes = {
        j: dataclasses.replace(
            n,
            heartbeat_timeout_s=max(n.heartbeat_timeout_s, TOLERANT_HEARTBEAT_S),
            master_heartbeat_timeout_s=max(n.master_heartbeat_timeout_s, TOLERANT_HEARTBEAT_S),
        )
        for j, n in config.nodes.items()
    }
    return dataclasses.replace(
        config, nodes=nodes, pdo_timeout_cycles=max(config.pdo_timeout_cycles, TOLERANT_PDO_CYCLES),
        sdo_timeout_s=max(config.sdo_timeout_s, TOLERANT_SDO_S),
    )


class SimRig:
    def __init__(
        self,
        config: MotorsConfig | None = None,
        initial_positions: Mapping[str, float] | None = None,
        frame_hook: FrameHook | None = None,
        physics_hz: float = 1000.0,
        hardware: Mapping[str, JointHardware] | None = None,
        master_buses: Mapping[str, can.BusABC] | None = None,
        tolerant: bool = True,
        urdf_path: str | None = None,
        gravity_compensated: Sequence[str] = (),
        **master_kwargs: Any,
    ) -> None:
        """``hardware``: the twin's physical facts per joint where they differ from the configuration (a
        swapped drive, another motor); ``master_buses``: the master's buses (default: opened from the config);
        ``master_kwargs``: more DriveMaster arguments (e.g. ``following_error_window_rad``). ``tolerant``: the
        heartbeat consumer times (both ways) at least ``TOLERANT_HEARTBEAT_S`` and the PDO timeout at least
        ``TOLERANT_PDO_CYCLES``, so that a test rig on a shared, loaded host survives the 150-200 ms stalls
        seen there; tests of those times read them from ``rig.config``. Benchmarks pass False. ``urdf_path``:
        another robot's description (the twin's physics and the master's URDF limits; default ours);
        ``gravity_compensated``: its joints whose gravity load is carried outside the drives (``sim/physics.py``)."""
        base = config or MotorsConfig()
        if tolerant:
            base = tolerant_motors(base)
        self.config = base.with_channels(f"rig-{uuid.uuid4().hex[:10]}")
        more = {"urdf_path": str(urdf_path)} if urdf_path is not None else {}
        self.sim = SimulatedRobot(
            self.config, initial_positions=initial_positions, physics_hz=physics_hz, hardware=hardware,
            gravity_compensated=gravity_compensated, **more
        )
        if urdf_path is not None:
            master_kwargs.setdefault("urdf_path", urdf_path)
        # the master keeps the twin's time (the wall clock unless a lockstep run held the twin back)
        master_kwargs.setdefault("clock", self.sim.clock)
        self.master = DriveMaster(self.config, buses=master_buses, frame_hook=frame_hook, **master_kwargs)
        self.period_s = self.config.cycle_period_s
        self.cycle_starts_s: list[float] = []

    def __enter__(self) -> SimRig:
        self.sim.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        try:
            self.master.shutdown()
        finally:
            self.sim.stop()

    def index(self, joint: str) -> int:
        return self.master.joint_names.index(joint)

    def run(
        self,
        duration_s: float,
        targets: TargetsFn | None = None,
        until: Callable[[Feedback], bool] | None = None,
        lockstep: bool = False,
    ) -> Feedback:
        """Cycle the master at ``cycle_hz`` for ``duration_s`` (or until ``until(feedback)``), with
        ``targets(t_since_start, last_feedback) -> (position_targets, velocity_targets)``.

        ``lockstep``: the twin (and the master, which keeps the twin's clock) advance exactly one cycle period
        per cycle, at most at the wall clock's pace: for what the drives do in their own time (a ramp, tracking)
        on a host too slow to run the cycle in real time, where a late cycle would otherwise find the drives
        holding their last target. Timeouts measured on the wall clock need the real-time run."""
        if lockstep:
            return self._run_lockstep(duration_s, targets, until)
        fb = self.master.feedback()
        t0 = time.monotonic()
        next_t = t0
        while True:
            now = time.monotonic()
            self.cycle_starts_s.append(now)
            pos, vel = targets(now - t0, fb) if targets else (None, None)
            self.sim.assist(now)  # as the service's loop does: the twin shares this interpreter's GIL
            fb = self.master.cycle(pos, vel)  # type: ignore[arg-type]
            if until is not None and until(fb):
                return fb
            if now - t0 >= duration_s:
                return fb
            next_t += self.period_s
            delay = next_t - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            else:
                next_t = time.monotonic()

    def _run_lockstep(
        self, duration_s: float, targets: TargetsFn | None, until: Callable[[Feedback], bool] | None
    ) -> Feedback:
        fb = self.master.feedback()
        t0 = self.sim.begin_lockstep()
        try:
            next_wall = time.monotonic()
            n = 0
            while True:
                t = n * self.period_s
                self.cycle_starts_s.append(t0 + t)
                pos, vel = targets(t, fb) if targets else (None, None)
                fb = self.master.cycle(pos, vel)  # type: ignore[arg-type]
                self.sim.step_period(self.period_s)
                n += 1
                if until is not None and until(fb):
                    return fb
                if t >= duration_s:
                    return fb
                next_wall += self.period_s   # never faster than real time
                delay = next_wall - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
                else:
                    next_wall = time.monotonic()
        finally:
            self.sim.end_lockstep()

    def hold_targets(self, fb: Feedback) -> np.ndarray:
        return fb.positions.copy()
