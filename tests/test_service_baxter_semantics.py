"""The service's safety semantics on Baxter (issue 15: the whole suite on every robot), end to end: Baxter as
published (``models/baxter/robot.toml``: the URDF and meshes of example-robot-data, 17 emulated CiA 402 drives on
two virtual CAN buses), the real service with its twin in lockstep (``tests/test_service_any_robot.py`` says
why), a pymavlink operator on UDP loopback. Judged on what the twin's joints and drives did and on the log (its
CAN frames, its measured states by the independent oracle on the published URDF), not on status names:

- only what is commanded moves: the left arm pushed (Cartesian stick) toward the right arm stops at d0 or more
  by the oracle (``tests/oracle.py``), and every joint not of the left arm stays where it was;
- a reset never restarts: re-arming with a stick pushed is refused naming the sticks, a deadman held through
  arming moves nothing until a fresh press;
- the e-stop is a quick stop at every drive seen on both buses, and its reset alone brings motion back;
- every parameter of the vehicle's list (PARAM_REQUEST_LIST), set to a valid value in its range, is applied or
  refused with a reason, and the service keeps running;
- a drive that stops its heartbeat is a latched fault stop reported to the operator naming Baxter's joint, and
  so is a joint that stops following (jammed in the twin);
- a lost link (no MANUAL_CONTROL, no heartbeat) stops the pushed arm within its braking distance, then disarms;
  the operator back with the stick still pushed moves nothing;
- the log's /tf hangs every link from Baxter's own root link.

One service start serves the module (about 5 s of start-up); each test sets up the state it needs (armed or not,
the deadman released) from whatever the previous one left. Time is the service's: ticks, not wall clock.
"""

from __future__ import annotations

import time
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from pymavlink import mavutil

from onboard.config import REPO_ROOT
from onboard.record.check import SETPOINT_DISTANCE_TOL_M
from onboard.record.oracle import srdf_arms
from onboard.record.reader import read_log
from onboard.record.tools import main as log_main
from onboard.service.service_params import _value, params_for
from tests.oracle import Oracle
from tests.service_harness import Operator, ServiceRun, first_word, param_set

pytestmark = [pytest.mark.timeout(300), pytest.mark.serial]

CONFIG = REPO_ROOT / "models" / "baxter" / "robot.toml"
PUSHED, OTHER = "left_arm", "right_arm"
# A joint outside the commanded group keeps its setpoint bit for bit (checked on the setpoints too), so what its
# drive measures can differ only by the twin's own holding error: the encoder reads 2 pi / (131072 x 100) =
# 4.8e-7 rad a count (robot.toml), the gravity load of a joint that does not move does not change, the pedestal
# is fixed; measured here at most 3.3e-7 rad (and m) over the push. 2e-4 rad (our robot's bound in
# test_service_semantics.py) is 400 counts and 600 times that, 0.2 mm at the end of a 1 m arm, and 1/37 of
# what the slowest arm joint moves in a single tick at its URDF speed (1.5 rad/s x 5 ms). The fingers
# (prismatic): 2e-5 m, 1/1000 of their 20.8 mm travel.
HOLD_TOL_RAD = 2e-4
HOLD_TOL_M = 2e-5


# ---------------------------------------------------------------------------------------------- the run
@pytest.fixture(scope="module")
def run(tmp_path_factory):
    r = ServiceRun(tmp_path_factory.mktemp("baxter"), config=CONFIG, overrides={"loop": {"sim_lockstep": True}})
    try:
        r.op = Operator(r.port).connect()
        cfg = r.cfg
        urdf, srdf = cfg.model.path(cfg.model.urdf), cfg.model.path(cfg.model.srdf)
        # the oracle as `onboard log check` builds it for another robot: the arms from the SRDF's chains, the
        # pairs its makers say touch by design not measured (never the computed ones)
        bases, tools, given = srdf_arms(srdf.read_text(), cfg.robot.arms)
        r.oracle = Oracle(
            r.svc.model.joint_names, urdf_path=urdf, arm_base_links=bases, tool_frames=tools, excluded_link_pairs=given
        )
        r.mimic = _urdf_mimics(urdf.read_text())
        r.across = np.array([arms == {PUSHED, OTHER} for arms in r.oracle.pair_arms])  # left-right arm pairs
    except BaseException:
        if hasattr(r, "op"):
            r.op.close()
        r.stop()
        raise
    yield r
    r.op.close()
    assert r.stop() == 0
    # every 4th sample for walls and distances, and every sample within 2 cm of a wall or d0 (NEAR_M: in three
    # skipped ticks a tool moves at most 4 mm): the push's samples all; joint limits, velocities, accelerations
    # and the unselected joints on every sample (the oracle on Baxter's meshes takes 4-5 ms a sample: the whole
    # log, about 4000 samples per topic, took 80 s on this 2-core host, against 25-35 s with the stride)
    assert log_main(["check", "--stride", "4", str(r.log_path)]) == 0, "onboard log check found violations"


def _urdf_mimics(urdf_text: str) -> dict[str, tuple[str, float, float]]:
    """mimic joint -> (the joint it follows, multiplier, offset), from the URDF's XML (not onboard.model): the
    twin drives the first finger of each gripper, the oracle needs the second too."""
    out = {}
    for j in ET.fromstring(urdf_text).findall("joint"):
        m = j.find("mimic")
        if m is not None:
            out[j.get("name")] = (m.get("joint"), float(m.get("multiplier", "1")), float(m.get("offset", "0")))
    return out


def twin(r: ServiceRun) -> dict[str, float]:
    """The twin's measured joints (its drives' encoders, through pybullet): the 17 driven joints."""
    return dict(r.svc.sim_robot.joint_positions())


def oracle_q(r: ServiceRun, joints: dict[str, float]) -> np.ndarray:
    """The oracle's configuration of named joint positions, each URDF mimic joint set from its leader."""
    values = dict(joints)
    for name, (leader, mult, off) in r.mimic.items():
        if leader in values:
            lim = r.oracle.limits[name]
            values[name] = min(max(mult * values[leader] + off, lim.lower), lim.upper)
    return r.oracle.q(values=values)


def between_arms(r: ServiceRun, q: np.ndarray) -> tuple[float, float, tuple[str, str]]:
    """(smallest distance of a pushed-arm link to an other-arm link, smallest of every pair, that pair), by the
    oracle at ``q`` (one exhaustive computeDistances)."""
    every, k = r.oracle.closest_pair(q)
    return float(r.oracle.distance_array()[r.across].min()), every, r.oracle.pair_links(k)


def ticks(r: ServiceRun, n: int, what: str, min_s: float = 0.1) -> None:
    """Wait ``n`` of the service's ticks, and at least ``min_s`` of wall clock so that the operator's 50 Hz
    MANUAL_CONTROL carries what it holds now (the input comes in wall-clock packets, the robot acts in ticks)."""
    t0, k0 = time.monotonic(), r.svc.stats.ticks
    r.wait_for(lambda: r.svc.stats.ticks >= k0 + n and time.monotonic() - t0 >= min_s, 5.0 + n * r.svc.dt_s, what)


def moved(
    before: dict[str, float], after: dict[str, float], joints, tol_rad: float = HOLD_TOL_RAD, tol_m: float = HOLD_TOL_M
) -> dict[str, float]:
    """The joints of ``joints`` that moved by more than their tolerance (the grippers' fingers in m)."""
    out = {}
    for j in joints:
        tol = tol_m if "finger" in j else tol_rad
        if abs(after[j] - before[j]) > tol:
            out[j] = after[j] - before[j]
    return out


def arm_joints(r: ServiceRun, arm: str) -> list[str]:
    m = r.svc.model
    return [m.joint_names[i] for i in m.arm_q_indices[arm]]


def release_all(r: ServiceRun) -> None:
    r.op.neutral()
    r.op.held.clear()
    ticks(r, 20, "the sticks neutral, nothing held")


def ensure_armed(r: ServiceRun) -> None:
    """Armed (by us), nothing latched, the deadman released: the next ``hold("LB")`` is a fresh press."""
    svc = r.svc
    release_all(r)
    op = svc.supervisor.operator
    if op.estop_latched:
        r.op.press("BACK")
        r.wait_for(lambda: not op.estop_latched, 3.0, "the e-stop reset")
    if op.fault or svc.master.faults:
        assert r.op.command(31011)[-1].result == 0, r.op.statustexts()[-3:]
        r.wait_for(lambda: not op.fault and not svc.master.faults, 3.0, "the faults reset")
    r.wait_for(lambda: svc.master.feedback().enabled, 10.0, "every drive enabled")
    if not svc.armed:
        assert r.op.arm() == 0, r.op.statustexts()[-3:]
        r.wait_for(lambda: svc.armed, 3.0, "armed")
    ticks(r, 20, "settled")


def ensure_disarmed(r: ServiceRun) -> None:
    release_all(r)
    if r.svc.armed:
        assert r.op.disarm() == 0
        r.wait_for(lambda: not r.svc.armed, 3.0, "disarmed")


def fresh_deadman(r: ServiceRun) -> None:
    r.op.release("LB")
    ticks(r, 20, "the deadman released")
    r.op.hold("LB")
    ticks(r, 10, "the deadman pressed")


def log_since(r: ServiceRun, t_ns: int, topics: set[str]) -> dict[str, list[tuple[int, dict]]]:
    """The run's log (read while it is written: up to its last complete chunk, closed every 0.25 s) from
    ``t_ns`` (time.time_ns, the recorder's log time) on, per topic."""
    flush = r.cfg.record.flush_interval_s
    ticks(r, 10, "the recorder's flush", min_s=2 * flush + 0.2)
    log = read_log(r.log_path, topics=topics | {"/config"})
    out = {t: [(k, m) for k, m in log.topic(t) if k >= t_ns] for t in topics}
    out["/config"] = log.topic("/config")
    return out


# ---------------------------------------------------------------------------------------------- 1. the push
def test_the_left_arm_pushed_toward_the_right_arm_stops_at_d0_by_the_oracle_and_nothing_else_moves(run):
    svc, op, o = run.svc, run.op, run.oracle
    ensure_armed(run)
    d0, threshold = svc.cfg.safety.d0_m, svc.cfg.safety.threshold_m
    q_start = oracle_q(run, twin(run))
    across0, _, _ = between_arms(run, q_start)
    assert across0 > threshold + 0.02, f"the arms start {across0 * 1000:.0f} mm apart: no approach to test"
    # the direction per geometry: from the left gripper to the right gripper in the left arm's base frame (where
    # its Cartesian stick acts: x forward, y right, i.e. the frame's -y, z up), by the oracle on the twin's joints
    base = o.arm_base[PUSHED]
    to_other = o.frame_in(q_start, o.tool_frames[OTHER], base) - o.frame_in(q_start, o.tool_frames[PUSHED], base)
    assert np.linalg.norm(to_other) < 0.6, to_other
    u = to_other / np.abs(to_other).max()
    push = {"x": float(u[0]), "y": float(-u[1]), "z": float(u[2])}
    fresh_deadman(run)
    before, sp_before = twin(run), svc.q_setpoint.copy()
    t0_ns = time.time_ns()
    samples: list[tuple[float, float, tuple[str, str]]] = []

    def sample() -> float:
        samples.append(between_arms(run, oracle_q(run, twin(run))))
        return samples[-1][0]

    op.stick(**push)
    run.wait_for(lambda: sample() < threshold, 15.0, "the left arm inside the threshold of the right arm")
    k0 = svc.stats.ticks
    run.wait_for(lambda: (sample(), svc.stats.ticks > k0 + 200)[1], 10.0, "1 s more pushing at the contact")
    op.neutral()
    op.release("LB")
    ticks(run, 60, "the left arm at rest")
    sample()
    after, sp_after = twin(run), svc.q_setpoint.copy()
    t1_ns = time.time_ns()
    # the stop was the supervisor's, not a fault: every drive still enabled, nothing latched
    assert not svc.master.faults and not svc.supervisor.operator.fault, (svc.master.faults, run.codes())
    assert all(str(svc.sim_robot.drive_state(j)).endswith("OPERATION_ENABLED") for j in svc.master.joint_names)
    left = arm_joints(run, PUSHED)
    assert moved(before, after, left, tol_rad=0.05), "the left arm hardly moved: the push tested nothing"
    others = [j for j in svc.master.joint_names if j not in left]
    assert len(others) == 10  # head, the whole right arm, both grippers
    assert not moved(before, after, others), f"joints outside the left arm moved: {moved(before, after, others)}"
    print(f"largest drift outside the left arm: {max(abs(after[j] - before[j]) for j in others):.2e}")
    m = svc.model
    idx = [i for i, j in enumerate(m.joint_names) if j not in left]
    assert np.array_equal(sp_after[idx], sp_before[idx]), "setpoints outside the left arm changed"
    # the oracle on the twin's measured joints: it came to the right arm and stopped at d0 (a measured state
    # may lag its setpoint by the logged measured-state tolerance)
    log = log_since(run, t0_ns, {"/joint_states", "/setpoints"})
    logged = log["/config"][-1][1]["config"]["safety"]
    assert logged["d0_m"] == pytest.approx(d0)
    tol = logged["measured_distance_tolerance_m"]
    closest = min(samples)
    assert closest[0] < threshold, f"closest {closest[0] * 1000:.1f} mm: it never came near the right arm"
    assert closest[0] >= d0 - tol, f"the twin's left arm {closest[0] * 1000:.1f} mm from the right arm, below d0"
    assert min(s[1] for s in samples) >= d0 - tol, f"a pair below d0 on the twin: {min(samples, key=lambda s: s[1])}"
    # ... and on the log: every measured state and every setpoint of the push, by the oracle
    states = [(k, m) for k, m in log["/joint_states"] if k <= t1_ns]
    sps = [(k, m) for k, m in log["/setpoints"] if k <= t1_ns]
    assert len(states) > 100 and len(sps) > 100, (len(states), len(sps))
    logged_states = [
        between_arms(run, oracle_q(run, {j["name"]: j["position"] for j in m["joints"]})) for _, m in states
    ]
    assert min(s[0] for s in logged_states) < threshold, "the log's measured states never came near the right arm"
    worst = min(logged_states, key=lambda s: s[1])
    assert worst[1] >= d0 - tol, f"a logged measured state {worst[1] * 1000:.1f} mm from a collision: {worst}"
    worst_sp = min(between_arms(run, o.q(names=m["joint_names"], positions=m["positions"]))[1] for _, m in sps)
    assert worst_sp >= d0 - SETPOINT_DISTANCE_TOL_M, f"a setpoint {worst_sp * 1000:.2f} mm from a collision"
    # back away (always allowed): the arms apart again for the tests that follow
    fresh_deadman(run)
    op.stick(**{a: -v for a, v in push.items()})
    run.wait_for(lambda: sample() > threshold + 0.02, 10.0, "the left arm backed away from the right arm")
    op.neutral()
    op.release("LB")
    ticks(run, 40, "at rest")


# ---------------------------------------------------------------------------------------------- 2. the re-arm
def test_a_rearm_with_a_stick_pushed_is_refused_naming_the_stick_and_a_held_deadman_does_not_restart(run):
    svc, op = run.svc, run.op
    ensure_disarmed(run)
    joints = list(svc.master.joint_names)
    op.hold("LB")
    op.stick(z=1.0)
    ticks(run, 20, "the stick pushed")
    before = twin(run)
    since = len(op.received)
    assert op.arm() != 0, "arming with a stick pushed was accepted"
    run.wait_for(
        lambda: any(
            "sticks must be neutral" in t
            for _, m in op.received[since:]
            if m.get_type() == "STATUSTEXT"
            for t in [m.text]
        ),
        3.0,
        "the refusal naming the sticks",
    )
    assert not svc.armed
    op.neutral()
    ticks(run, 20, "sticks neutral")
    assert op.arm() == 0  # neutral, the deadman still held
    run.wait_for(lambda: svc.armed, 3.0, "armed")
    op.stick(z=1.0)
    ticks(run, 200, "1 s of stick with the deadman held through arming")
    assert not moved(before, twin(run), joints), "the robot moved after arming with the deadman held through it"
    op.neutral()
    fresh_deadman(run)
    op.stick(z=1.0)
    ticks(run, 100, "0.5 s of stick after a fresh press")
    op.neutral()
    ticks(run, 20, "stopped")
    up = twin(run)
    assert moved(before, up, arm_joints(run, PUSHED), tol_rad=0.01), f"a fresh press did not move: {run.codes()}"
    op.stick(z=-1.0)  # and back down
    ticks(run, 100, "0.5 s of stick down")
    op.neutral()
    op.release("LB")
    ticks(run, 20, "at rest")


# ---------------------------------------------------------------------------------------------- 3. the e-stop
def test_the_estop_is_a_quick_stop_at_every_drive_seen_on_both_buses_and_its_reset_alone_brings_motion_back(run):
    svc, op, tw = run.svc, run.op, run.svc.sim_robot
    ensure_armed(run)
    joints = list(svc.master.joint_names)
    fresh_deadman(run)
    op.stick(z=1.0)
    ticks(run, 60, "the left arm moving up")
    t0_ns = time.time_ns()
    op.press("GUIDE")  # the e-stop while the arm moves
    run.wait_for(
        lambda: all(not str(tw.drive_state(j)).endswith("OPERATION_ENABLED") for j in joints),
        5.0,
        "every drive out of OPERATION ENABLED",
    )
    run.wait_for(lambda: all(tw.brake_applied(j) for j in joints), 5.0, "every holding brake applied")
    op.neutral()
    assert svc.supervisor.operator.estop_latched
    assert not svc.supervisor.operator.fault, "the commanded quick stop is reported as a drive fault"
    stopped = twin(run)
    ticks(run, 100, "0.5 s latched")
    assert not moved(stopped, twin(run), joints), "a joint moved while the e-stop is latched"
    # the e-stop reset alone (no fault reset), the deadman released and pressed again
    op.release("LB")
    ticks(run, 20, "deadman released")
    op.press("BACK")
    run.wait_for(lambda: svc.master.feedback().enabled, 10.0, "every drive enabled after the e-stop reset")
    assert not svc.master.faults
    ticks(run, 40, "settled after the reset")
    before = twin(run)
    op.hold("LB")
    op.stick(z=-1.0)
    ticks(run, 120, "0.6 s of stick after the reset")
    op.neutral()
    op.release("LB")
    ticks(run, 20, "stopped")
    assert moved(before, twin(run), arm_joints(run, PUSHED), tol_rad=0.01), f"no motion after the reset: {run.codes()}"
    # on the bus, every drive of both buses: the master's quick-stop controlword (CiA 402: bits 0..3 = x 0 1 x)
    # in the RPDO1 to it, then its statusword (TPDO1) QUICK STOP ACTIVE (x00x 0111), then SWITCH ON DISABLED
    # (x1xx 0000) with bit 14, the brake
    buses = svc.cfg.motors.buses
    log = log_since(run, t0_ns, {f"/can/{b}/{d}" for b in buses for d in ("tx", "rx")})
    seen = {}
    for name, node in svc.cfg.motors.nodes.items():
        tx = [first_word(m) for _, m in log[f"/can/{node.bus}/tx"] if m["arbitration_id"] == 0x200 + node.node_id]
        sws = [first_word(m) for _, m in log[f"/can/{node.bus}/rx"] if m["arbitration_id"] == 0x180 + node.node_id]
        seen[name] = (
            any(cw is not None and cw & 0x06 == 0x02 for cw in tx),
            any(sw is not None and sw & 0x6F == 0x07 for sw in sws),
            any(sw is not None and sw & 0x4F == 0x40 and sw & (1 << 14) for sw in sws),
        )
    assert len(seen) == 17 and {n.bus for n in svc.cfg.motors.nodes.values()} == set(buses) == {"left", "right"}
    missing = {n: s for n, s in seen.items() if not all(s)}
    assert not missing, f"(quick-stop controlword, QUICK STOP ACTIVE, SWITCH ON DISABLED braked) missing: {missing}"


# ---------------------------------------------------------------------------------------------- 5. a drive fault
def test_a_drive_that_stops_its_heartbeat_is_a_latched_fault_stop_reported_naming_baxters_joint(run):
    svc, op, tw = run.svc, run.op, run.svc.sim_robot
    ensure_armed(run)
    joints = list(svc.master.joint_names)
    joint = "left_e1"
    fresh_deadman(run)
    op.stick(z=1.0)
    ticks(run, 40, "the left arm moving up")
    here = twin(run)
    ticks(run, 10, "moving")
    assert moved(here, twin(run), arm_joints(run, PUSHED), tol_rad=1e-4), "the arm is not moving"
    since = len(op.received)
    tw.stop_heartbeat(joint)
    run.wait_for(lambda: bool(svc.master.faults), 3.0, "a latched drive fault")
    assert joint in str(svc.master.faults[0]), svc.master.faults
    ticks(run, 60, "braking")  # the setpoints brake within the acceleration limits, then hold
    stopped = twin(run)
    ticks(run, 100, "0.5 s with the fault latched")
    assert not moved(stopped, twin(run), joints), "a joint moved while a drive fault is latched"
    run.wait_for(
        lambda: any(joint in m.text for _, m in op.received[since:] if m.get_type() == "STATUSTEXT"),
        3.0,
        f"a STATUSTEXT naming {joint}",
    )
    assert svc.supervisor.operator.fault == "DRIVE_FAULT"
    # never reset by itself: the node back, the fault stays until an explicit reset (MAV_CMD_USER_2)
    op.neutral()
    tw.stop_heartbeat(joint, stopped=False)
    ticks(run, 100, "the node's heartbeat back")
    assert svc.master.faults, "the fault cleared without a command"
    assert op.command(31011)[-1].result == 0, op.statustexts()[-3:]
    run.wait_for(lambda: not svc.master.faults, 3.0, "the faults cleared by the reset command")
    run.wait_for(lambda: svc.master.feedback().enabled, 10.0, "every drive enabled after the reset")
    ticks(run, 40, "settled")
    # a reset never restarts: the deadman held through it does not count, a fresh press does
    before = twin(run)
    op.stick(z=-1.0)
    ticks(run, 100, "0.5 s of stick, the deadman held through the reset")
    assert not moved(before, twin(run), joints), "the arm moved after a fault reset without a fresh press"
    op.neutral()
    fresh_deadman(run)
    op.stick(z=-1.0)
    ticks(run, 100, "0.5 s of stick after a fresh press")
    op.neutral()
    op.release("LB")
    ticks(run, 20, "stopped")
    assert moved(before, twin(run), arm_joints(run, PUSHED), tol_rad=0.01), f"no motion after the reset: {run.codes()}"


# ---------------------------------------------------------------------------------------------- 4. parameters


def _refusal_named(op: Operator, name: str, since: int, timeout_s: float = 3.0) -> bool:
    """A PARAM_ERROR for ``name``, or a STATUSTEXT with the reason, after message ``since`` (the link
    summarises repeated refusals at its STATUSTEXT rate: the text may name only "refused")."""
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        for _, m in op.received[since:]:
            if m.get_type() == "PARAM_ERROR" and getattr(m, "param_id", "") == name:
                return True
            if m.get_type() == "STATUSTEXT" and (name in m.text or "refused" in m.text):
                return True
        time.sleep(0.05)
    return False


def _param_list(op: Operator) -> dict[str, object]:
    """The vehicle's parameter list: PARAM_REQUEST_LIST, then PARAM_REQUEST_READ by index for any missed."""
    since = len(op.received)
    op.conn.mav.param_request_list_send(1, 1)
    got: dict[int, object] = {}
    count = None
    t_end = time.monotonic() + 20.0
    asked = time.monotonic()
    while time.monotonic() < t_end:
        for _, m in op.received[since:]:
            if m.get_type() == "PARAM_VALUE" and m.param_index < 0xFFFF:
                got[m.param_index] = m
                count = m.param_count
        if count is not None and len(got) >= count:
            break
        if count is not None and time.monotonic() - asked > 2.0:
            for i in range(count):
                if i not in got:
                    op.conn.mav.param_request_read_send(1, 1, b"", i)
            asked = time.monotonic()
        time.sleep(0.02)
    assert count is not None and len(got) == count, f"{len(got)} of {count} parameters listed"
    return {m.param_id: m for m in got.values()}


def test_every_listed_parameter_set_to_a_valid_value_is_applied_or_refused_and_the_service_keeps_running(run):
    svc, op = run.svc, run.op
    ensure_disarmed(run)
    store = svc.params
    listed = _param_list(op)
    assert set(listed) == set(store.names())
    walls = [n for n in listed if n.startswith("WALL_")]
    assert sorted(walls) == sorted(f"WALL_{a}_{x}{e}" for a in (0, 1) for x in "XYZ" for e in ("MIN", "MAX"))
    table = params_for(svc.cfg)
    applied, refused = [], []
    for name, pv_listed in listed.items():
        spec = store.spec(name)
        cur = store.get(name)
        assert pv_listed.param_value == pytest.approx(cur, abs=1e-6), name
        if spec.ptype is int:
            ptype = mavutil.mavlink.MAV_PARAM_TYPE_INT32
            candidates = [cur + 1 if spec.maximum is None or cur + 1 <= spec.maximum else cur - 1]
        else:
            ptype = mavutil.mavlink.MAV_PARAM_TYPE_REAL32
            lo = spec.minimum if spec.minimum is not None else cur - 1.0
            hi = spec.maximum if spec.maximum is not None else cur + 1.0
            candidates = [cur + 0.25 * (hi - cur), cur - 0.25 * (cur - lo)]
        for v in candidates:
            assert spec.minimum is None or v >= spec.minimum
            assert spec.maximum is None or v <= spec.maximum
            before = store.get(name)
            since = len(op.received)
            pv = param_set(op, name, v, ptype)
            assert pv is not None, f"no PARAM_VALUE for {name}"
            assert run.thread.is_alive(), f"PARAM_SET {name}={v} stopped the service: {run.error!r}"
            if store.get(name) == before and abs(v - before) > 1e-9:
                # refused: the reply carries the old value and a PARAM_ERROR or STATUSTEXT the reason
                assert abs(pv.param_value - before) < 1e-6, (name, v, pv.param_value)
                assert _refusal_named(op, name, since), f"{name}: refused without PARAM_ERROR or STATUSTEXT"
                refused.append((name, v))
                continue  # nothing changed: nothing to put back
            assert abs(pv.param_value - v) < 1e-5 * max(1.0, abs(v)), f"{name}: {pv.param_value} != {v}"
            applied.append((name, v))
            if name in table:  # applied to the configuration every layer runs on
                section, key, i = table[name]

                def in_force(section=section, key=key, i=i, v=v) -> bool:
                    got = _value(getattr(svc.cfg, section), key)
                    return abs((got if i is None else got[i]) - v) < 1e-5 * max(1.0, abs(v))

                run.wait_for(in_force, 2.0, f"{name} = {v} applied")
                assert svc.supervisor.cfg == svc.cfg.safety, name
                run.wait_for(
                    lambda: svc.switch.planner.safety == svc.cfg.safety, 5.0, f"{name} = {v} reached the planner"
                )
            back = param_set(op, name, cur, ptype)  # back, so the run's log is judged by the walls it had
            assert back is not None and abs(back.param_value - cur) < 1e-5 * max(1.0, abs(cur)), name
    print(f"{len(applied)} sets applied, {len(refused)} refused: {refused}")
    assert applied and refused
    ticks(run, 40, "running on")
    assert run.thread.is_alive() and not svc.supervisor.operator.fault and not svc.master.faults, run.codes()
    assert all(store.get(n) == pytest.approx(listed[n].param_value, abs=1e-6) for n in listed)


# ---------------------------------------------------------------------------------------------- 6. the log's tree
def test_the_logged_tf_hangs_every_link_from_baxters_own_root_link(run):
    """/tf names the parent its poses are in: Baxter's root link (``base``, read from the logged URDF), not our
    robot's ``base_link`` (which Baxter has not: Foxglove would draw no Baxter at all), and every other link of
    the URDF is a child."""
    got = log_since(run, 0, {"/tf", "/robot_description"})
    root = ET.fromstring(got["/robot_description"][-1][1]["data"])
    links = {e.get("name") for e in root.findall("link")}
    tops = links - {j.find("child").get("link") for j in root.findall("joint")}
    assert len(tops) == 1
    tf = got["/tf"][-1][1]["transforms"]
    assert {t["parent_frame_id"] for t in tf} == tops
    assert {t["child_frame_id"] for t in tf} == links - tops


# ---------------------------------------------------------------------------------------------- 7. more faults
def test_a_joint_that_stops_following_is_a_latched_fault_stop_naming_it(run):
    svc, op, tw = run.svc, run.op, run.svc.sim_robot
    ensure_armed(run)
    joints, joint = list(svc.master.joint_names), "left_s1"
    since = len(op.received)
    tw.inject_following_error(joint)   # jammed where it is; its encoder stays honest
    try:
        fresh_deadman(run)
        op.stick(z=1.0)
        run.wait_for(lambda: bool(svc.master.faults), 5.0, "a following-error fault")
        assert any(joint in str(f) for f in svc.master.faults), svc.master.faults
        op.neutral()
        ticks(run, 60, "braking")
        stopped = twin(run)
        ticks(run, 100, "0.5 s with the fault latched")
        assert not moved(stopped, twin(run), joints), "a joint moved while the following error is latched"
        run.wait_for(lambda: any(joint in t for t in op.whole_statustexts(since)), 3.0, f"a STATUSTEXT naming {joint}")
    finally:
        tw.inject_following_error(joint, jammed=False)
        op.neutral()
    ensure_armed(run)   # the reset brings it back (the next test starts from there)


def test_a_lost_link_stops_the_pushed_arm_within_its_braking_distance_then_disarms(run):
    svc, op = run.svc, run.op
    ensure_armed(run)
    joints, pushed = list(svc.master.joint_names), arm_joints(run, PUSHED)
    fresh_deadman(run)
    op.stick(z=1.0)
    ticks(run, 40, "the left arm moving up")
    here = twin(run)
    ticks(run, 10, "moving")
    assert moved(here, twin(run), pushed, tol_rad=1e-4), "the arm is not moving"
    op.sending = op.heartbeats = False   # the radio gone: no MANUAL_CONTROL, no HEARTBEAT, the stick still pushed
    try:
        run.wait_for(lambda: "STALE_INPUT" in run.codes(), 3.0, "STALE_INPUT")
        q_stale = twin(run)
        ticks(run, 100, "braking")
        rest = twin(run)
        ticks(run, 60, "held")
        assert not moved(rest, twin(run), joints), "a joint moved after the stop on stale input"
        # no farther than braking from the fastest the joint may go, plus that speed for 100 ms (the ticks between
        # the stale input's report and the reading above; test_service_faults.py's bound on our robot)
        m, sc = svc.model, svc.cfg.safety
        for j in pushed:
            v = m.velocity_limit[m.q_index(j)] * sc.velocity_scale
            reach = v * v / (2 * sc.arm_accel_limit_rad_s2) + v * 0.1
            assert abs(rest[j] - q_stale[j]) <= reach, (j, rest[j] - q_stale[j], reach)
        run.wait_for(lambda: not svc.armed, 5.0 + 3 * sc.link_lost_s, "disarmed after the link's loss")
        run.wait_for(lambda: {"LINK_LOST", "DISARMED"} <= set(run.codes()), 3.0, "LINK_LOST and DISARMED")
    finally:
        op.sending = op.heartbeats = True
    # the operator back, the stick and the deadman still held: nothing moves until armed again
    before = twin(run)
    ticks(run, 100, "0.5 s of the returned operator's pushed stick")
    assert not moved(before, twin(run), joints), "the arm moved on the returned link without arming"
    op.neutral()
