"""What the service tells the log and the operator: events, every tick's status, setpoints and joint states,
the MAVLink and CAN traffic (recorder hooks), and the telemetry snapshot the link streams.

Nothing here decides anything; the control loop hands it the tick's results. Writes never block (the recorder
queues them for its own thread).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence

import can
import numpy as np

from onboard.link.telemetry import NO_ARM, ArmTelemetry, RobotInfo, TelemetrySnapshot
from onboard.model import RobotModel
from onboard.planning.switch import DONE, EXECUTING, FAILED, PAUSED, PLANNING
from onboard.record import topics as T
from onboard.record.recorder import Recorder
from onboard.service import status_report as SR

MODE_NUMBER = {"cartesian": 0, "joint": 1, "base": 2}
TF_PERIOD_S = 0.05
SIGNING_RESULT = {"ok": "valid", "signed": "valid", "valid": "valid", "unsigned": "unsigned", "off": "unsigned",
                  "not_checked": "not_checked"}
PLANNER_STATE = {PLANNING: "planning", EXECUTING: "moving", PAUSED: "moving", DONE: "succeeded", FAILED: "failed"}


class Reporter:
    def __init__(self, recorder: Recorder | None, model: RobotModel) -> None:
        self.recorder, self.model = recorder, model
        self._last_codes: frozenset[str] = frozenset()
        self._last_tf_s = -math.inf
        self.reseeded = False            # set by the loop when the setpoints restarted from the measurement

    # ------------------------------------------------------------------ the log
    def event(self, level: str, message: str) -> None:
        self.record("/events", T.log_event(time.time_ns(), level, message))
        if level in ("WARNING", "ERROR", "FATAL"):
            print(f"[onboard] {level}: {message}", flush=True)

    def record(self, topic: str, msg: dict) -> None:
        if self.recorder is not None:
            self.recorder.write(topic, msg)

    def config(self, config: dict, source: str) -> None:
        self.record("/config", T.config_message(time.time_ns(), config, source=source))

    def params(self, values: dict, changed: Sequence[str] = ()) -> None:
        self.record("/params", T.params(time.time_ns(), values, list(changed)))

    def can_hook(self, bus: str, direction: str, msg: can.Message) -> None:
        if self.recorder is not None:
            self.recorder.write(T.can_topic(bus, direction), T.can_frame_from_message(time.time_ns(), bus, msg))

    def mavlink_hook(self, direction: str, msg, raw: bytes, signing: str) -> None:
        """Every packet in and out, raw bytes and decoded fields, with the signing result in the recorder's
        vocabulary (the link says ok/signed, off/unsigned, or why a signature failed)."""
        if self.recorder is None:
            return
        result = SIGNING_RESULT.get(signing, "invalid")
        try:
            msg_id, fields = msg.get_msgId(), msg.to_dict()
        except Exception:  # BAD_DATA and other undecodable input: raw bytes only
            msg_id, fields = -1, {}
        self.recorder.write(f"/mavlink/{direction}", T.mavlink_packet(
            time.time_ns(), raw, msg_id, msg.get_type(), msg.get_srcSystem(), msg.get_srcComponent(),
            msg.get_seq(), fields, result))

    # ------------------------------------------------------------------ per tick
    def tick(self, stamp_ns: int, now: float, tick: int, dt_s: float, status, source: str, mode: str, arm: str,
             armed: bool, q_setpoint: np.ndarray, track_setpoint: np.ndarray, fb) -> None:
        """/supervisor/status, /setpoints (with the group the source commanded), /joint_states, /tf at 20 Hz,
        and an event whenever the set of active codes changes."""
        m = self.model
        self.record("/supervisor/status", SR.status_message(stamp_ns, tick, status, m.arm_of_frame, mode=mode,
                                                            arm=arm, armed=armed, source=source))
        tracks = tuple(m.description.tracks)
        sp = T.setpoints(stamp_ns, tick, dt_s, m.joint_names, q_setpoint, tracks, track_setpoint[:len(tracks)],
                         source=source)
        sp["group"] = [m.joint_names[i] for i in status.group]
        if self.reseeded:
            sp["reseeded"] = True
            self.reseeded = False
        if status.quick_stop:
            sp["quick_stop"] = True  # an emergency brake of the final check: the log check applies that limit
        self.record("/setpoints", sp)
        # an unreferenced joint's reading is no joint angle: logged as unknown (null), as the telemetry sends NaN
        ref = fb.referenced if len(fb.referenced) == len(fb.joint_names) else (True,) * len(fb.joint_names)
        measured = [p if r else math.nan for p, r in zip(fb.positions, ref, strict=True)]
        self.record("/joint_states", T.joint_states(stamp_ns, fb.joint_names, measured, fb.velocities))
        if now - self._last_tf_s >= TF_PERIOD_S:
            self._last_tf_s = now
            self.record("/tf", T.frame_transforms(stamp_ns, m.link_poses(q_setpoint), m.root_link))
        codes = frozenset(status.codes)
        if codes != self._last_codes:
            added, removed = sorted(codes - self._last_codes), sorted(self._last_codes - codes)
            self.event("INFO", "safety: " + " ".join([f"+{c}" for c in added] + [f"-{c}" for c in removed]))
            self._last_codes = codes


def robot_info(model: RobotModel, presets, driven: Sequence[str] = ()) -> RobotInfo:
    """The vehicle's structure as the link reports it (DUALARM_ROBOT_INFO). The joint list: each arm's joints
    then its gripper, in the description's arm order, then the flippers, the tracks, every other joint of the
    model (e.g. a mimic finger) and every other driven joint (``driven``: the CAN master's). For the project's
    robot that is the dialect's original 18-slot order (``JOINT_NAMES``)."""
    d = model.description
    joints: list[str] = []
    arm_of: list[int] = []

    def add(names, arm: int) -> None:
        for j in names:
            if j is not None and j not in joints:
                joints.append(j)
                arm_of.append(arm)
    for i, a in enumerate(d.arms):
        add((*a.joints, a.gripper_joint), i)
    add(d.flippers, NO_ARM)
    add(d.tracks, NO_ARM)
    for j in (*model.joint_names, *driven):
        add((j,), next((i for i, a in enumerate(d.arms) if j in model.mimic and model.mimic[j][0] in
                        (*a.joints, a.gripper_joint)), NO_ARM))
    return RobotInfo(model.arms, tuple(joints), tuple(arm_of), tuple(tuple(presets.in_order(a)) for a in model.arms))


def telemetry_snapshot(model: RobotModel, q_setpoint: np.ndarray, status, fb, inp, hb_age_s: float, *, mode: str,
                       arm: str, safety_cfg, estop: bool, switch_status, master, max_tick_s: float,
                       dt_s: float, joint_names: Sequence[str] | None = None) -> TelemetrySnapshot:
    """What the link streams to the ground station (HUD), from the tick's results."""
    m = model
    m.forward(q_setpoint)
    arms = status.arms
    counters = master.counters
    loads = [bl.load for bl in master.bus_loads.values()]
    now = time.monotonic()
    referenced = fb.referenced if len(fb.referenced) == len(fb.joint_names) else (True,) * len(fb.joint_names)
    two = (tuple(m.arms[:2]) + ("", ""))[:2]

    def tool(i: int) -> tuple[float, float, float]:
        if not two[i]:
            return (math.nan, math.nan, math.nan)
        return tuple(m.frame_position(m.description.arm(two[i]).tool_frame))
    more = {"joint_names": tuple(joint_names)} if joint_names is not None else {}
    positions = {j: float(p) if r else math.nan
                 for j, p, r in zip(fb.joint_names, fb.positions, referenced, strict=True)}
    for j, (lead, k, o) in m.mimic.items():   # a mimic joint has no drive: it is where its lead puts it
        if j not in positions and lead in positions:
            positions[j] = k * positions[lead] + o
    return TelemetrySnapshot(   # an unreferenced joint's reading is not a joint angle: sent as NaN (unknown)
        **more,
        joint_positions=positions,
        joint_velocities=dict(zip(fb.joint_names, map(float, fb.velocities), strict=True)),
        # the dialect's "long" and "short" arm fields carry the description's first two arms
        long_tool_m=tool(0),
        short_tool_m=tool(1),
        selected_arm=m.arms.index(arm) if arm in m.arms else 0,
        mode=MODE_NUMBER.get(mode, 0),
        active_codes=tuple(sorted(status.codes)),
        long_walls=frozenset(SR.wall_names(status, two[0], m.arm_of_frame) if two[0] else ()),
        short_walls=frozenset(SR.wall_names(status, two[1], m.arm_of_frame) if two[1] else ()),
        min_distance_m=tuple(arms[a].distance_m if a in arms else math.nan for a in two),
        min_pair="|".join(SR.closest(status)[1] or ()),
        threshold_m=safety_cfg.threshold_m,
        collision_state=tuple(arms[a].collision_state if a in arms else 0 for a in two),
        watchdog_ok=hb_age_s < safety_cfg.link_lost_s and inp is not None
        and (now - inp.stamp_s) < safety_cfg.stale_input_s,
        input_age_s=(now - inp.stamp_s) if inp is not None else math.inf,
        estop=estop,
        deadman=inp is not None and "deadman" in inp.held,
        planner_state=PLANNER_STATE.get(switch_status.state, "idle"),
        planner_progress=float(switch_status.progress),
        can_state="fault" if fb.faults else ("ok" if fb.enabled else "degraded"),
        can_bus_load=max(loads) if loads else 0.0,
        can_error_frames=sum(c.error_frames for c in counters.values()),
        can_emcy_count=sum(1 for f in fb.faults if "EMCY" in str(f)),
        can_nodes_ok_mask=int(sum(1 << i for i, s in enumerate(fb.fresh) if s)),
        can_nodes_expected=len(fb.joint_names),
        unreferenced_joints=frozenset(j for j, r in zip(fb.joint_names, fb.referenced, strict=False) if not r),
        cpu_load=min(1.0, max_tick_s / dt_s),
        more_arms=tuple(ArmTelemetry(   # a third and fourth arm: the messages' extension fields
            tuple(m.frame_position(m.description.arm(a).tool_frame)),
            frozenset(SR.wall_names(status, a, m.arm_of_frame)),
            arms[a].distance_m if a in arms else math.nan,
            arms[a].collision_state if a in arms else 0) for a in m.arms[2:4]),
    )
