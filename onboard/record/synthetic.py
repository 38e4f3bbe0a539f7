"""A synthetic run written through the real :class:`Recorder`: every topic, realistic rates, optional planted
violations. Used by the tests, the benchmark and the example plot; also a crash-test subject::

    python -m onboard.record.synthetic OUT.mcap --duration 5            # simulated time, as fast as possible
    python -m onboard.record.synthetic OUT.mcap --realtime --duration 60 # 200 Hz wall clock until done/killed

Motion: each arm joint follows ``c + A sin(2 pi f t + phi)`` (A = 0.2 rad, f = 0.2 Hz: |v| <= 0.25 rad/s,
|a| <= 0.32 rad/s^2, far inside the limits); link poses, tool positions and distances come from
:class:`onboard.record.replay_model.ReplayModel`. The logged ``/config`` sets walls 5 cm outside the tool's
swept box, so a clean run passes ``log check``. ``plant`` injects one excursion into the measured
``/joint_states`` (``wall``, ``distance``, ``position``) or the commanded ``/setpoints`` (``velocity``,
``acceleration``) for a window in the middle of the run.
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
import time
from typing import Any

import numpy as np

from onboard.record import topics as T
from onboard.record.config import RecordConfig
from onboard.record.recorder import Recorder
from onboard.record.replay_model import ReplayModel

PLANTS = ("wall", "distance", "position", "velocity", "acceleration")
# The project robot's motion, per arm of its description in order: arm i's joint k (base to tip) is centred at
# ARM_CENTER_RAD[i][k] (unlisted: 0) and swings; its gripper is held at GRIPPER_M[i]; the other joints stay at 0
ARM_CENTER_RAD = ({1: 0.5, 2: 0.9, 4: 0.4}, {1: 0.4, 2: 0.8, 4: 0.3})
GRIPPER_M = (0.04, 0.03)
AMPLITUDE_RAD = 0.2
FREQ_HZ = 0.2
THRESHOLD_M = 0.05
D0_M = 0.04
MAX_ACCEL_RAD_S2 = 2.0
WALL_MARGIN_M = 0.05


def _arm_joint(model: ReplayModel, arm: int, k: int) -> int:
    """Index in ``model.joint_names`` of arm ``arm``'s joint ``k`` (the description's order, base to tip)."""
    return model.joint_names.index(model.model.description.arms[arm].joints[k])


def joint_positions(model: ReplayModel, t_s: float) -> np.ndarray:
    names = model.joint_names
    q = np.zeros(len(names))
    for i, arm in enumerate(model.model.description.arms):
        for k, j in enumerate(arm.joints):
            q[names.index(j)] = ARM_CENTER_RAD[i].get(k, 0.0)
            q[names.index(j)] += AMPLITUDE_RAD * math.sin(2 * math.pi * FREQ_HZ * t_s + 0.7 * names.index(j))
        if arm.gripper_joint is not None:
            q[names.index(arm.gripper_joint)] = GRIPPER_M[i]
    return q


def synthetic_config(model: ReplayModel, duration_s: float, rate_hz: float) -> dict[str, Any]:
    """Walls: the tool's swept box over the run plus ``WALL_MARGIN_M`` on every side."""
    pts: dict[str, list[np.ndarray]] = {a: [] for a in model.arms}
    for t in np.arange(0.0, duration_s + 1.0 / rate_hz, 0.05):
        for a, p in model.tool_positions(joint_positions(model, float(t))).items():
            pts[a].append(p)
    walls = {
        a: {
            "min_m": (np.min(v, axis=0) - WALL_MARGIN_M).round(4).tolist(),
            "max_m": (np.max(v, axis=0) + WALL_MARGIN_M).round(4).tolist(),
        }
        for a, v in pts.items()
    }
    return {
        "safety": {
            "walls": walls,
            "threshold_m": THRESHOLD_M,
            "d0_m": D0_M,
            "max_joint_accel_rad_s2": MAX_ACCEL_RAD_S2,
        },
        "service": {"rate_hz": rate_hz},
        "record": {"flush_interval_s": RecordConfig().flush_interval_s},
    }


def _plant_measured(plant: str | None, model: ReplayModel, q: np.ndarray) -> np.ndarray:
    q = q.copy()
    if plant == "wall":
        q[_arm_joint(model, 0, 1)] += 0.6  # the first arm's shoulder: its tool swings ~0.7 m forward, out of its box
    elif plant == "distance":   # the second arm's shoulder and elbow: its hand ~1 cm from the chassis
        q[_arm_joint(model, 1, 1)], q[_arm_joint(model, 1, 2)] = 0.3, 2.6
    elif plant == "position":   # the second arm's fifth joint 0.15 rad past its URDF upper limit
        i = _arm_joint(model, 1, 4)
        q[i] = model.model.upper[i] + 0.15
    return q


class _Mavlink:
    """Real MAVLink 2 bytes (pymavlink common dialect) for /mavlink/in and /mavlink/out."""

    def __init__(self) -> None:
        import os

        os.environ.setdefault("MAVLINK20", "1")
        from pymavlink.dialects.v20 import common

        class _Sink:
            def write(self, b: bytes) -> None:
                pass

        self.gcs = common.MAVLink(_Sink(), srcSystem=255, srcComponent=190)
        self.veh = common.MAVLink(_Sink(), srcSystem=1, srcComponent=1)
        self.common = common

    def manual_control(self, t: float) -> Any:
        m = self.gcs.manual_control_encode(1, int(500 * math.sin(t)), 0, 500, 0, 1)
        m.pack(self.gcs)
        return m

    def heartbeat(self) -> Any:
        c = self.common
        m = self.veh.heartbeat_encode(
            c.MAV_TYPE_GROUND_ROVER,
            c.MAV_AUTOPILOT_GENERIC,
            c.MAV_MODE_FLAG_SAFETY_ARMED,
            0,
            c.MAV_STATE_ACTIVE,
        )
        m.pack(self.veh)
        return m


def write_synthetic_run(
    rec: Recorder,
    duration_s: float = 5.0,
    rate_hz: float = 200.0,
    plant: str | None = None,
    realtime: bool = False,
    t0_ns: int | None = None,
    tf_every: int = 4,
    stop: Any = None,
) -> int:
    """Write a run; returns the number of ticks. ``stop()`` (if given) ends a realtime run early."""
    if plant is not None and plant not in PLANTS:
        raise ValueError(f"plant {plant!r}: use one of {', '.join(PLANTS)}")
    model = ReplayModel(_urdf_text(), _srdf_text())
    names = model.joint_names
    period = 1.0 / rate_hz
    n_ticks = int(round(duration_s * rate_hz))
    t0 = time.time_ns() if t0_ns is None else t0_ns
    cfg = synthetic_config(model, duration_s, rate_hz)
    rec.write(T.TOPIC_ROBOT_DESCRIPTION, T.robot_description(_urdf_text(), _srdf_text()), t0)
    rec.write(T.TOPIC_CONFIG, T.config_message(t0, cfg, "synthetic"), t0)
    rec.write(T.TOPIC_PARAMS, T.params(t0, {"SAFE_THRESH_M": THRESHOLD_M, "SAFE_D0_M": D0_M}), t0)
    rec.write(T.TOPIC_EVENTS, T.log_event(t0, "INFO", "synthetic run started", name="synthetic"), t0)
    mav = _Mavlink()
    plant_window = (int(n_ticks * 0.45), int(n_ticks * 0.55))
    prev_codes: tuple[str, ...] = ()
    start_mono = time.monotonic()
    q_cmd = joint_positions(model, 0.0)
    tracks = model.model.description.tracks
    accel_offset = 0.0
    for k in range(n_ticks):
        if realtime:
            target = start_mono + k * period
            delay = target - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            t_ns = time.time_ns()
            if stop is not None and stop():
                break
        else:
            t_ns = t0 + int(k * period * 1e9)
        ts = k * period
        q_cmd = joint_positions(model, ts)
        in_window = plant_window[0] <= k < plant_window[1]
        if plant == "velocity" and k == plant_window[0]:
            q_cmd = q_cmd.copy()
            q_cmd[_arm_joint(model, 0, 3)] += 0.05  # the first arm's fourth joint: 10 rad/s for one tick
        if plant == "acceleration" and k >= plant_window[0]:
            accel_offset += 0.3 * period  # +0.3 rad/s step at one tick
            q_cmd = q_cmd.copy()
            q_cmd[_arm_joint(model, 0, 3)] += accel_offset
        q_meas = _plant_measured(plant if in_window else None, model, q_cmd)
        tools = model.tool_positions(q_meas)
        dist = model.distances(q_meas)
        arm_min = min(dist, key=lambda a: dist[a].distance_m)
        contacts = []
        for arm, p in tools.items():
            w = cfg["safety"]["walls"][arm]
            for i, axis in enumerate("xyz"):
                if p[i] <= w["min_m"][i] + 0.01:
                    contacts.append(T.wall_contact(arm, axis, "min"))
                if p[i] >= w["max_m"][i] - 0.01:
                    contacts.append(T.wall_contact(arm, axis, "max"))
        d = dist[arm_min].distance_m
        cstate = 0 if d >= THRESHOLD_M else 1
        codes = tuple(
            sorted(({"WALL_CONTACT"} if contacts else set()) | ({"NEAR_COLLISION"} if cstate else set()))
        )
        rec.write(
            T.TOPIC_SUPERVISOR_STATUS,
            T.supervisor_status(
                t_ns,
                k,
                codes,
                d,
                dist[arm_min].pair,
                contacts,
                cstate,
                condition_number=12.0 + math.sin(ts),
                arms={a: {"min_distance_m": v.distance_m, "pair": v.pair} for a, v in dist.items()},
                mode="cartesian",
                armed=True,
                estop=False,
            ),
            t_ns,
        )
        if codes != prev_codes:
            rec.write(
                T.TOPIC_EVENTS,
                T.log_event(
                    t_ns,
                    "WARNING" if codes else "INFO",
                    f"status {', '.join(codes) or 'OK'}",
                    name="supervisor",
                ),
                t_ns,
            )
            prev_codes = codes
        tv = [0.5 * math.sin(ts), 0.5 * math.sin(ts)]
        rec.write(T.TOPIC_SETPOINTS, T.setpoints(t_ns, k, period, names, q_cmd, tracks, tv, "teleop"), t_ns)
        rec.write(
            T.TOPIC_JOINT_STATES,
            T.joint_states(t_ns, names + tracks, list(q_meas) + [0.0] * len(tracks), list(np.zeros(len(names))) + tv),
            t_ns,
        )
        if k % tf_every == 0:
            rec.write(T.TOPIC_TF, T.frame_transforms(t_ns, model.link_poses(q_meas), model.root_link), t_ns)
        if k % 4 == 0:
            from onboard.teleop.operator_input import OperatorInput

            inp = OperatorInput(stamp_s=ts, x=0.5 * math.sin(ts), held=frozenset({"deadman"}), seq=k // 4)
            rec.write(T.TOPIC_OPERATOR_INPUT, T.operator_input(t_ns, inp), t_ns)
            rec.write(
                T.TOPIC_MAVLINK_IN,
                T.mavlink_packet_from_message(t_ns, mav.manual_control(ts), "unsigned", "127.0.0.1:14550"),
                t_ns,
            )
        if k % int(rate_hz) == 0:
            rec.write(
                T.TOPIC_MAVLINK_OUT, T.mavlink_packet_from_message(t_ns, mav.heartbeat(), "unsigned"), t_ns
            )
            rec.write(T.TOPIC_PLANNER, T.planner_event(t_ns, k, "request", goal="folded"), t_ns)
        rec.write(T.can_topic("arm", "tx"), T.can_frame(t_ns, "arm", 0x80, b""), t_ns)  # SYNC
        rec.write(
            T.can_topic("arm", "rx"),
            T.can_frame(t_ns, "arm", 0x183, bytes(8), description="TPDO1 node 3"),
            t_ns,
        )
    rec.write(T.TOPIC_EVENTS, T.log_event(t_ns, "INFO", "synthetic run finished", name="synthetic"), t_ns)
    return n_ticks


def _urdf_text() -> str:
    from onboard.model.robot_model import URDF_PATH

    return URDF_PATH.read_text()


def _srdf_text() -> str:
    from onboard.model.robot_model import SRDF_PATH

    return SRDF_PATH.read_text() if SRDF_PATH.exists() else ""


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m onboard.record.synthetic", description=__doc__.split("\n")[0])
    p.add_argument("out")
    p.add_argument("--duration", type=float, default=5.0)
    p.add_argument("--rate", type=float, default=200.0)
    p.add_argument("--plant", choices=PLANTS)
    p.add_argument("--realtime", action="store_true")
    p.add_argument("--flush-interval", type=float, default=RecordConfig().flush_interval_s)
    a = p.parse_args(argv)
    stopping = {"flag": False}

    def on_signal(signum: int, frame: Any) -> None:
        stopping["flag"] = True

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    rec = Recorder(a.out, RecordConfig(flush_interval_s=a.flush_interval)).start()
    print("started", flush=True)
    write_synthetic_run(rec, a.duration, a.rate, a.plant, realtime=a.realtime, stop=lambda: stopping["flag"])
    st = rec.close()
    print(f"closed: written {st.written}, dropped {st.dropped}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
