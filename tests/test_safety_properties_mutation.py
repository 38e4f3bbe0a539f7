"""Tests written to kill the mutants that survived ``./run mutation`` (docs/notes/mutation.md lists each one and
the test here that kills it). Fast, no I/O: they run against every mutant of their module.

The expected values come from the standards and the documented contracts, not from the code under test:
CiA 402-2 v4.1 table 28 (device control commands, bits 7, 3, 2, 1, 0; x = don't care) for the drive state
machine, and the operator-input contract (``sticks_neutral``: every stick within the tolerance, 0.05 by
default, inclusive).
"""

from __future__ import annotations

import itertools
import math

import pytest

from onboard.motors import cia402
from onboard.motors.cia402 import Cia402State as S
from onboard.motors.cia402 import next_state, statusword_for
from onboard.teleop.operator_input import OperatorInput

# ---------------------------------------------------------------------------------------------- CiA 402
# CiA 402-2 table 28: command -> (bit pattern over bits 7..0 with x = don't care)
COMMANDS = {
    "shutdown": "0xxxx110",
    "switch_on": "0xxx0111",
    "enable_operation": "0xxx1111",
    "disable_voltage": "0xxxxx0x",
    "quick_stop": "0xxxx01x",
}
# figure 16 / table 27: (state, command) -> next state (transition number in the comment); anything else stays
TABLE = {
    (S.SWITCH_ON_DISABLED, "shutdown"): S.READY_TO_SWITCH_ON,          # 2
    (S.READY_TO_SWITCH_ON, "switch_on"): S.SWITCHED_ON,                # 3
    (S.READY_TO_SWITCH_ON, "enable_operation"): S.OPERATION_ENABLED,   # 3 + 4
    (S.SWITCHED_ON, "enable_operation"): S.OPERATION_ENABLED,          # 4
    (S.OPERATION_ENABLED, "switch_on"): S.SWITCHED_ON,                 # 5 (disable operation)
    (S.SWITCHED_ON, "shutdown"): S.READY_TO_SWITCH_ON,                 # 6
    (S.READY_TO_SWITCH_ON, "disable_voltage"): S.SWITCH_ON_DISABLED,   # 7
    (S.READY_TO_SWITCH_ON, "quick_stop"): S.SWITCH_ON_DISABLED,        # 7
    (S.OPERATION_ENABLED, "shutdown"): S.READY_TO_SWITCH_ON,           # 8
    (S.OPERATION_ENABLED, "disable_voltage"): S.SWITCH_ON_DISABLED,    # 9
    (S.SWITCHED_ON, "disable_voltage"): S.SWITCH_ON_DISABLED,          # 10
    (S.SWITCHED_ON, "quick_stop"): S.SWITCH_ON_DISABLED,               # 10
    (S.OPERATION_ENABLED, "quick_stop"): S.QUICK_STOP_ACTIVE,          # 11
    (S.QUICK_STOP_ACTIVE, "disable_voltage"): S.SWITCH_ON_DISABLED,    # 12
}
STATES = (S.SWITCH_ON_DISABLED, S.READY_TO_SWITCH_ON, S.SWITCHED_ON, S.OPERATION_ENABLED, S.QUICK_STOP_ACTIVE)


def _matches(cw: int, pattern: str) -> bool:
    return all(c == "x" or int(c) == (cw >> (7 - i)) & 1 for i, c in enumerate(pattern))


def _command(cw: int) -> str | None:
    """The command a controlword encodes (quick stop and disable voltage overlap: disable voltage wins, as the
    standard's note says; both lead to the same states except from OPERATION ENABLED)."""
    if _matches(cw, COMMANDS["disable_voltage"]):
        return "disable_voltage"
    for name in ("quick_stop", "shutdown", "switch_on", "enable_operation"):
        if _matches(cw, COMMANDS[name]):
            return name
    return None


# every value of bits 0..7, and the high byte's don't-care bits set in some
CONTROLWORDS = list(range(0x100)) + [0xFF00 | v for v in (0x02, 0x03, 0x06, 0x07, 0x0E, 0x0F, 0x01, 0x0B)]


@pytest.mark.parametrize("state", STATES, ids=lambda s: s.value)
def test_every_controlword_moves_the_drive_as_table_28_says(state):
    for cw in CONTROLWORDS:
        cmd = _command(cw)
        want = TABLE.get((state, cmd), state)
        got = next_state(state, cw, cw)     # no rising edge of bit 7: fault reset plays no part here
        assert got is want, f"{state.value} + controlword 0x{cw:04x} ({cmd}): {got.value}, table 28 says {want.value}"


def test_dont_care_bits_do_not_change_the_command():
    # quick stop with switch-on set (0x0003), disable voltage with switch-on set (0x0001), shutdown with bit 3
    assert next_state(S.OPERATION_ENABLED, 0x0003, 0x000F) is S.QUICK_STOP_ACTIVE
    assert next_state(S.OPERATION_ENABLED, 0x0001, 0x000F) is S.SWITCH_ON_DISABLED
    assert next_state(S.SWITCHED_ON, 0x000E, 0x0007) is S.READY_TO_SWITCH_ON


def test_statusword_carries_the_remote_bit_and_the_extra_bits():
    for state, extra in itertools.product((S.OPERATION_ENABLED, S.SWITCH_ON_DISABLED),
                                          (0, cia402.SW_TARGET_REACHED, cia402.SW_FOLLOWING_ERROR)):
        sw = statusword_for(state, extra)
        assert sw & cia402.SW_REMOTE
        assert sw & extra == extra
        assert sw & ~(cia402.SW_REMOTE | extra) == statusword_for(state) & ~cia402.SW_REMOTE


# ---------------------------------------------------------------------------------------------- operator input
@pytest.mark.parametrize("axis", ["x", "y", "z", "r"])
def test_any_single_stick_beyond_the_default_tolerance_is_not_neutral(axis):
    assert OperatorInput(stamp_s=0.0).sticks_neutral()
    for v in (0.06, -0.06, 0.5, -1.0):
        assert not OperatorInput(stamp_s=0.0, **{axis: v}).sticks_neutral(), (axis, v)
    assert OperatorInput(stamp_s=0.0, **{axis: 0.05}).sticks_neutral()      # the tolerance is inclusive
    assert OperatorInput(stamp_s=0.0, **{axis: -0.05}).sticks_neutral()
    assert not OperatorInput(stamp_s=0.0, **{axis: 0.2}).sticks_neutral(0.1)
    assert OperatorInput(stamp_s=0.0, **{axis: 0.1}).sticks_neutral(0.1)


@pytest.mark.parametrize("axis", ["y", "z", "r"])   # max() skipped a NaN that was not its first argument
def test_a_nan_stick_is_not_neutral(axis):
    assert not OperatorInput(stamp_s=0.0, **{axis: math.nan}).sticks_neutral()


def test_a_nan_first_stick_is_not_neutral():
    assert not OperatorInput(stamp_s=0.0, x=math.nan).sticks_neutral()


# ---------------------------------------------------------------------------------------------- operator state
# The operator state machine's contract, field by field: the verdict, its reason (shown to the operator, so it
# must say what to do), the events it logs, the owner and who latched the e-stop, and per tick the status flags
# and codes. Expected values are the documented behaviour (module docstring of operator_state.py, issue 11).
from onboard.safety.operator_state import OperatorState, quiet  # noqa: E402
from onboard.safety.status import SupervisorStatus  # noqa: E402

OWNER, OTHER = 255, 200


def _inp(seq: int, *held: str, x: float = 0.0, r: float = 0.0, pressed: tuple[str, ...] = (), stamp: float = 0.0,
         sysid: int = OWNER) -> OperatorInput:
    return OperatorInput(stamp_s=stamp, source_sysid=sysid, x=x, r=r, held=frozenset(held),
                         pressed=frozenset(pressed), seq=seq)


def _v(verdict) -> tuple[bool, str]:
    return verdict.ok, verdict.reason


def _tick(op: OperatorState, inp: OperatorInput | None, now: float = 0.0, hb: float = 0.1):
    st = SupervisorStatus()
    ok = op.step(inp, now, hb, st)
    return ok, st


def test_operator_state_starts_disarmed_unlatched_and_guarded():
    op = OperatorState(0.3, 3.0, 0.05)
    assert (op.stale_input_s, op.link_lost_s, op.neutral_tolerance) == (0.3, 3.0, 0.05)
    assert (op.armed, op.owner, op.estop_latched, op.estop_by, op.fault, op.fault_detail) == \
        (False, None, False, None, "", "")
    assert op.need_neutral is True and op.need_deadman_release is True
    assert op.events == [] and op.take_events() == []
    ok, st = _tick(op, _inp(1))
    assert not ok and list(st.codes) == ["DISARMED", "DEADMAN_RELEASED"]


def test_quiet_says_why_an_input_does_not_allow_a_start():
    assert quiet(None, 0.05) == "no operator input"
    assert quiet(_inp(1, x=0.2), 0.05) == "sticks must be neutral"
    assert quiet(_inp(1, r=-0.2), 0.05) == "sticks must be neutral"
    assert quiet(_inp(1, "track_left", "gripper_open", "deadman"), 0.05) == "release gripper_open, track_left"
    assert quiet(_inp(1, "deadman", x=0.04), 0.05) == ""


def test_arm_verdicts_reasons_owner_and_events():
    op = OperatorState(0.3, 3.0, 0.05)
    assert _v(op.arm(OWNER, _inp(1, x=0.5))) == (False, "cannot arm: sticks must be neutral")
    assert op.arm(OWNER, _inp(1, "flipper_front_up")).reason == "cannot arm: release flipper_front_up"
    assert _v(op.arm(OWNER, _inp(1), heartbeat_ok=False)) == (False, f"cannot arm: no HEARTBEAT from sysid {OWNER}")
    assert _v(op.arm(OWNER, _inp(1), drive_fault=True)) == (False, "cannot arm: DRIVE_FAULT latched ()")
    assert not op.armed and op.owner is None and op.take_events() == []
    op.need_neutral = op.need_deadman_release = False
    v = op.arm(OWNER, _inp(1))
    assert (v.ok, v.reason, bool(v)) == (True, "armed", True)
    assert op.armed and op.owner == OWNER and op.need_neutral and op.need_deadman_release
    assert op.take_events() == [f"armed by sysid {OWNER}"] and op.events == []
    assert _v(op.arm(OWNER, _inp(2, x=1.0))) == (True, "already armed")
    assert _v(op.arm(OTHER, _inp(2))) == (False, f"robot is owned by sysid {OWNER}")
    assert op.take_events() == []
    op2 = OperatorState(0.3, 3.0, 0.05)
    assert _v(op2.arm(OTHER, None)) == (True, "armed") and op2.owner == OTHER    # no input yet may arm


def test_arm_is_refused_while_a_latch_is_set_and_names_it():
    op = OperatorState(0.3, 3.0, 0.05)
    op.trigger_estop(OTHER)
    assert _v(op.arm(OWNER, _inp(1))) == (False, "cannot arm: E-STOP latched (reset it first)")
    op = OperatorState(0.3, 3.0, 0.05)
    op.report_drive_fault("node 12 overcurrent")
    assert _v(op.arm(OWNER, _inp(1))) == (False, "cannot arm: DRIVE_FAULT latched (node 12 overcurrent)")
    op.report_fault("PROTECTIVE_STOP", "second")
    assert (op.fault, op.fault_detail) == ("DRIVE_FAULT", "node 12 overcurrent")     # the first latch stays
    assert op.take_events() == ["DRIVE_FAULT: node 12 overcurrent"]
    assert not op.armed


def test_disarm_logs_only_when_armed_and_guards_the_restart():
    op = OperatorState(0.3, 3.0, 0.05)
    op.disarm("nothing")
    assert op.take_events() == []
    op.arm(OWNER, _inp(1))
    op.take_events()
    op.need_neutral = op.need_deadman_release = False
    op.disarm("link lost")
    assert (op.armed, op.owner, op.need_neutral, op.need_deadman_release) == (False, None, True, True)
    assert op.take_events() == ["disarmed: link lost"]
    op.arm(OWNER, _inp(2))
    op.take_events()
    op.disarm()
    assert op.take_events() == ["disarmed"]


def test_estop_trigger_and_reset_verdicts_and_events():
    op = OperatorState(0.3, 3.0, 0.05)
    assert _v(op.reset_estop(OWNER, _inp(1))) == (True, "E-STOP not latched")
    op.arm(OWNER, _inp(1))
    op.take_events()
    op.need_neutral = op.need_deadman_release = False
    op.trigger_estop(OTHER)
    assert (op.estop_latched, op.estop_by, op.need_neutral, op.need_deadman_release) == (True, OTHER, True, True)
    assert op.events == [f"E-STOP by sysid {OTHER}"]                              # logged at the first press
    op.trigger_estop(OTHER)
    assert op.take_events() == [f"E-STOP by sysid {OTHER}"]                       # once
    assert _v(op.reset_estop(OTHER, _inp(2))) == (False, f"E-STOP reset refused: robot is owned by sysid {OWNER}")
    assert _v(op.reset_estop(OWNER, _inp(2, x=0.3))) == (False, "E-STOP reset refused: sticks must be neutral")
    assert _v(op.reset_estop(OWNER, _inp(2, "gripper_close"))) == (False, "E-STOP reset refused: release gripper_close")
    assert _v(op.reset_estop(OWNER, None)) == (False, "E-STOP reset refused: no operator input")
    assert op.estop_latched and op.take_events() == []
    op.need_neutral = op.need_deadman_release = False
    assert _v(op.reset_estop(OWNER, _inp(3))) == (True, "E-STOP reset")
    assert (op.estop_latched, op.estop_by, op.need_neutral, op.need_deadman_release) == (False, None, True, True)
    assert op.take_events() == [f"E-STOP reset by sysid {OWNER}"]
    dis = OperatorState(0.3, 3.0, 0.05)                          # disarmed: anyone may reset
    dis.trigger_estop(None)
    assert _v(dis.reset_estop(OTHER, _inp(1))) == (True, "E-STOP reset")


def test_fault_reset_verdicts_and_events():
    op = OperatorState(0.3, 3.0, 0.05)
    op.arm(OWNER, _inp(1))
    op.report_drive_fault("node 3 following error")
    op.take_events()
    assert _v(op.reset_fault(OTHER, _inp(2))) == (False, f"fault reset refused: robot is owned by sysid {OWNER}")
    assert _v(op.reset_fault(OWNER, _inp(2, x=-0.3))) == (False, "fault reset refused: sticks must be neutral")
    assert op.fault == "DRIVE_FAULT" and op.take_events() == []
    op.need_neutral = op.need_deadman_release = False
    assert _v(op.reset_fault(OWNER, _inp(3))) == (True, "fault reset")
    assert (op.fault, op.fault_detail, op.need_neutral, op.need_deadman_release) == ("", "", True, True)
    assert op.take_events() == [f"fault reset by sysid {OWNER} (DRIVE_FAULT)"]
    assert _v(op.reset_fault(OWNER, _inp(4))) == (True, "fault reset")
    assert op.take_events() == [f"fault reset by sysid {OWNER}"]


def test_step_flags_codes_and_boundaries():
    op = OperatorState(0.3, 3.0, 0.05)
    op.arm(OWNER, _inp(1))
    ok, st = _tick(op, _inp(2), now=0.3, hb=3.0)             # age exactly at the limits: not stale, not lost
    assert ok is False and list(st.codes) == ["DEADMAN_RELEASED"]
    assert (st.watchdog_stale, st.link_lost, st.estop_latched, st.deadman_held) == (False, False, False, False)
    assert op.need_neutral is False and op.need_deadman_release is False   # quiet and released on a live link
    ok, st = _tick(op, _inp(3, "deadman"), now=0.3, hb=3.0)
    assert ok is True and list(st.codes) == [] and st.deadman_held
    ok, st = _tick(op, _inp(4, "deadman"), now=0.30001 + 0.3, hb=0.1)   # stale by 10 us
    assert ok is False and list(st.codes) == ["STALE_INPUT"] and st.watchdog_stale and op.need_neutral
    ok, st = _tick(op, _inp(5, "deadman", stamp=1.0), now=1.0, hb=3.00001)
    assert ok is False and list(st.codes) == ["LINK_LOST"] and st.link_lost and not st.watchdog_stale
    ok, st = _tick(op, _inp(6, "deadman", stamp=math.nan), now=1.0, hb=math.nan)
    assert ok is False and list(st.codes) == ["STALE_INPUT", "LINK_LOST"]
    ok, st = _tick(op, None, now=1.0)
    assert ok is False and list(st.codes) == ["STALE_INPUT", "DEADMAN_RELEASED"] and not st.deadman_held
    ok, st = _tick(op, _inp(7, "deadman", x=0.5, stamp=1.0), now=1.0)
    assert ok is False and list(st.codes) == ["WAIT_FOR_NEUTRAL"]
    ok, st = _tick(op, _inp(8, "deadman", stamp=1.0), now=1.0)
    assert ok is False and list(st.codes) == ["WAIT_FOR_DEADMAN"] and op.need_neutral is False
    ok, st = _tick(op, _inp(9, stamp=1.0), now=1.0)
    assert ok is False and list(st.codes) == ["DEADMAN_RELEASED"] and op.need_deadman_release is False
    ok, st = _tick(op, _inp(10, "deadman", stamp=1.0), now=1.0)
    assert ok is True


def test_step_takes_each_inputs_edges_once_and_reports_every_latch():
    op = OperatorState(0.3, 3.0, 0.05)
    op.arm(OWNER, _inp(1))
    stop = _inp(2, pressed=("estop",), sysid=OTHER)
    ok, st = _tick(op, stop)
    assert ok is False and op.estop_latched and op.estop_by == OTHER and st.estop_latched
    assert list(st.codes) == ["ESTOP_LATCHED", "DEADMAN_RELEASED", "WAIT_FOR_NEUTRAL"]
    assert op.reset_estop(OWNER, _inp(3)).ok
    _tick(op, stop)                                     # the same input again: its edge was taken
    assert not op.estop_latched
    _tick(op, _inp(21, pressed=("estop",)))
    _tick(op, _inp(22))                                 # new quiet inputs without the reset edge: still latched
    _tick(op, _inp(23, "deadman"))
    assert op.estop_latched
    assert op.reset_estop(OWNER, _inp(24)).ok
    ok, st = _tick(op, _inp(4, pressed=("estop_reset",)))
    assert not op.estop_latched                         # a reset edge with nothing latched does nothing
    _tick(op, _inp(5, pressed=("estop",)))
    _tick(op, _inp(6, x=0.4, pressed=("estop_reset",)))
    assert op.estop_latched                             # refused: stick pushed
    _tick(op, _inp(7, pressed=("estop_reset",)))
    assert not op.estop_latched
    op.report_fault("PROTECTIVE_STOP", "measured distance below d0 - 5 mm")
    ok, st = _tick(op, _inp(8, "deadman"))
    assert ok is False and "PROTECTIVE_STOP" in list(st.codes)
    op.disarm()
    ok, st = _tick(op, _inp(9, "deadman"))
    assert ok is False and list(st.codes) == ["DISARMED", "PROTECTIVE_STOP"]   # no WAIT_FOR_NEUTRAL disarmed


# ---------------------------------------------------------------------------------------------- projection
# The supervisor's final check hides a wrong projection (it brakes or holds instead), so the projection is
# checked alone against an exact reference: for m <= 4 constraints, every subset S is tried as the active set
# (equality projection dq0 - A_S^T lam with A_S A_S^T lam = A_S dq0 - b_S), and the candidate that is feasible
# with lam >= 0 is the unique minimiser (KKT conditions of a strictly convex QP, Nocedal & Wright 16.1).
import numpy as np  # noqa: E402

from onboard.safety.projection import project_onto_halfspaces  # noqa: E402


def _reference_projection(dq0: np.ndarray, A: np.ndarray, b: np.ndarray) -> np.ndarray:
    best = None
    for r in range(len(b) + 1):
        for subset in itertools.combinations(range(len(b)), r):
            act = list(subset)
            if act:
                As = A[act]
                lam = np.linalg.lstsq(As @ As.T, As @ dq0 - b[act], rcond=None)[0]
                if np.any(lam < -1e-12):
                    continue
                x = dq0 - As.T @ lam
            else:
                x = dq0
            if np.all(A @ x <= b + 1e-9) and (best is None or np.sum((x - dq0) ** 2) < np.sum((best - dq0) ** 2)):
                best = x
    return best


def test_projection_is_the_euclidean_projection_onto_the_halfspaces():
    rng = np.random.default_rng(2026)
    n_active = 0
    for _ in range(1500):
        n, m = int(rng.integers(2, 7)), int(rng.integers(1, 5))
        A = rng.normal(size=(m, n))
        b = rng.normal(scale=0.5, size=m) + 0.2        # the origin (hold) is feasible, as in the supervisor
        b = np.maximum(b, 0.0)
        dq0 = rng.normal(size=n) * 2.0
        got = project_onto_halfspaces(dq0, A, b)
        want = _reference_projection(dq0, A, b)
        assert np.all(A @ got <= b + 1e-9), "infeasible result"
        assert np.allclose(got, want, atol=1e-8), (A, b, dq0, got, want)
        n_active += int(np.any(A @ dq0 > b))
    assert n_active > 1000


def test_projection_leaves_a_feasible_step_alone_and_handles_no_constraints():
    dq0 = np.array([0.3, -0.2, 0.1])
    assert project_onto_halfspaces(dq0, np.zeros((0, 3)), np.zeros(0)) is dq0
    A, b = np.array([[1.0, 0.0, 0.0]]), np.array([0.3])          # exactly on the boundary: unchanged
    assert np.array_equal(project_onto_halfspaces(dq0, A, b), dq0)
    A, b = np.array([[1.0, 0.0, 0.0]]), np.array([0.1])          # one wall: only the outward part goes
    assert np.allclose(project_onto_halfspaces(dq0, A, b), [0.1, -0.2, 0.1], atol=1e-12)
    A, b = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]), np.array([0.1, 0.05])   # a corner: both clipped
    assert np.allclose(project_onto_halfspaces(dq0, A, b), [0.1, -0.05, 0.1], atol=1e-12)


# ---------------------------------------------------------------------------------------------- configuration
from onboard.config import ConfigError  # noqa: E402
from onboard.safety.config import SafetyConfig  # noqa: E402


def test_safety_config_validation_boundaries_and_messages():
    import dataclasses

    ok = SafetyConfig()
    ok.validate()
    cases = [
        ({"long_arm_wall_lower_m": (-0.9, -0.65, 0.65)}, "safety.long_arm_wall_lower_m[2] = 0.65 (z) must be below"),
        ({"short_arm_wall_upper_m": (-0.2, 0.5, 0.6)}, "safety.short_arm_wall_lower_m[0] = -0.2 (x) must be below"),
        ({"d0_m": 0.05}, "safety.d0_m = 0.05: must be below safety.threshold_m = 0.05"),
        ({"ground_d0_m": 0.03}, "safety.ground_d0_m = 0.03: must be below safety.ground_threshold_m = 0.03"),
        ({"collision_watch_m": 0.049}, "safety.collision_watch_m = 0.049: must be >= the thresholds"),
        ({"wall_extra_frames": ("base_link",)}, "safety.wall_extra_frames: 'base_link' is not a frame of long_arm"),
    ]
    for change, message in cases:
        with pytest.raises(ConfigError) as e:
            dataclasses.replace(ok, **change).validate()
        assert message in str(e.value), (change, str(e.value))
    # equality is allowed where the rule says ">=": the watch distance at the largest threshold
    dataclasses.replace(ok, collision_watch_m=0.05).validate()
    dataclasses.replace(ok, wall_extra_frames=("long_arm_wrist1", "short_arm_wrist1")).validate()


# ---------------------------------------------------------------------------------------------- status
from onboard.safety.status import ArmDistance  # noqa: E402


def test_supervisor_status_to_dict_is_the_logged_shape():
    """The keys of /supervisor/status (onboard/record/schemas.py, the HUD and log tools read them)."""
    st = SupervisorStatus(source="cartesian", condition_number=12.5, watchdog_stale=True, link_lost=True,
                          deadman_held=True, estop_latched=True, request_disarm=True, quick_stop=True,
                          rejected_inputs=3, group=(1, 2), measured_min_distance_m=0.041, detail="why")
    st.add("WALL_CONTACT")
    st.add("WALL_CONTACT")
    st.wall_contacts.append("long_arm_tool:x+")
    st.arms["long_arm"] = ArmDistance(0.05, ("a", "b"), 0.2, "c", 1)
    assert st.to_dict() == {
        "codes": ["WALL_CONTACT"], "source": "cartesian",
        "arms": {"long_arm": {"distance_m": 0.05, "pair": ["a", "b"], "ground_distance_m": 0.2,
                              "ground_link": "c", "collision_state": 1}},
        "wall_contacts": ["long_arm_tool:x+"], "condition_number": 12.5, "watchdog_stale": True,
        "link_lost": True, "deadman_held": True, "estop_latched": True, "request_disarm": True,
        "quick_stop": True, "rejected_inputs": 3, "group": [1, 2], "measured_min_distance_m": 0.041,
        "detail": "why"}
    empty = SupervisorStatus().to_dict()
    assert empty["codes"] == ["NO_WARNING"] and empty["measured_min_distance_m"] is None
    assert empty["source"] == "hold" and empty["group"] == [] and empty["arms"] == {}


# ---------------------------------------------------------------------------------------------- supervisor
def test_supervisor_refuses_a_loop_period_that_is_not_a_positive_finite_number():
    from onboard.model import RobotModel
    from onboard.safety.supervisor import Supervisor

    m = RobotModel()
    for bad in (0.0, -0.005, math.inf, math.nan):
        with pytest.raises(ValueError, match="loop period dt_s"):
            Supervisor(m, SafetyConfig(), bad)
    assert Supervisor(m, SafetyConfig(), 0.005).dt_s == 0.005


def _armed_supervisor(q0=None):
    from tests._loop_helpers import Loop, model_and_presets

    _, p = model_and_presets()
    loop = Loop(p.configuration("folded", "folded") if q0 is None else q0, dt_s=0.005)
    return loop


def _request_tick(loop, req, q_measured=None):
    loop.t += loop.dt
    return loop.sup.tick(req, loop.inp(), loop.t, 0.1, q_measured)


def test_malformed_requests_are_refused_with_the_reason():
    from onboard.safety.motion_request import MotionRequest

    loop = _armed_supervisor()
    m, q = loop.model, loop.sup.q_setpoint
    cases = [
        (MotionRequest("joint", q, group=(-1,)), f"joint indices must be in 0..{m.nq - 1}"),
        (MotionRequest("joint", q, group=(m.nq,)), f"joint indices must be in 0..{m.nq - 1}"),
        (MotionRequest("joint", np.where(np.arange(m.nq) == 3, np.nan, q), group=(3,)),
         "non-finite value in the request"),
        (MotionRequest("joint", ["a"] * m.nq, group=(3,)), "request arrays are not numeric"),
        (MotionRequest("cartesian", q, group=(1,), tool_twist=np.zeros(6)),
         "tool_twist / dq_per_twist malformed or non-finite"),
        (MotionRequest("cartesian", q, group=(1,), dq_per_twist=np.zeros((m.nq, 6))),
         "tool_twist / dq_per_twist malformed or non-finite"),
    ]
    for req, why in cases:
        n0 = loop.sup.rejected_inputs
        out = _request_tick(loop, req)
        assert "FAULT" in list(out.status.codes) and out.status.detail.endswith(why), (req.group, out.status.detail)
        assert loop.sup.rejected_inputs == n0 + 1
        assert np.array_equal(out.q_setpoint, q)
    # the first and the last joint are valid group members
    out = _request_tick(loop, MotionRequest("joint", q, group=(0, m.nq - 1)))
    assert "FAULT" not in list(out.status.codes)


def test_a_missing_or_non_finite_measurement_is_a_protective_stop_naming_it():
    loop = _armed_supervisor()
    m, q = loop.model, loop.sup.q_setpoint
    why = "measured joint positions missing or non-finite"
    for bad in (np.full(m.nq, np.nan), q[:-1]):
        loop2 = _armed_supervisor()
        out = loop2.step(loop2.inp(), q_measured=bad)
        assert "FAULT" in list(out.status.codes) and out.status.detail == why
        assert (loop2.sup.operator.fault, loop2.sup.operator.fault_detail) == ("PROTECTIVE_STOP", why)
    out = loop.step(loop.inp(), q_measured=q)
    assert out.status.measured_min_distance_m == min(m.min_distance(q, a).distance_m for a in ("long_arm",
                                                                                               "short_arm"))
    assert isinstance(out.status.measured_min_distance_m, float)


def test_a_measured_pair_below_its_floor_names_the_pair_in_the_stop():
    loop = _armed_supervisor()
    m = loop.model
    q = loop.sup.q_setpoint
    q_bad = q.copy()
    q_bad[m.q_index("short_arm_shoulder")], q_bad[m.q_index("short_arm_elbow")] = 0.3, 2.6   # hand at the chassis
    out = loop.step(loop.inp(), q_measured=q_bad)
    det = loop.sup.operator.fault_detail
    assert loop.sup.operator.fault == "PROTECTIVE_STOP" and out.status.detail == det
    import re

    assert re.search(r"measured distance -?[0-9.]+ mm \(short_arm_[a-z0-9_]+_link\|[a-z_]+\) below", det), det


def test_from_a_seeded_state_below_d0_the_arm_may_still_move_away():
    """Liveness from a state that already violates d0 (is_safe compares with the previous measure)."""
    from tests._loop_helpers import model_and_presets

    m, p = model_and_presets()
    q0 = p.configuration("folded", "folded")
    q0[m.q_index("short_arm_shoulder")], q0[m.q_index("short_arm_elbow")] = 0.3, 2.35
    d_start = m.min_distance(q0, "short_arm").distance_m
    assert 0.0 < d_start < SafetyConfig().d0_m
    loop = _armed_supervisor(q0)
    loop.tel.state.arm = "short_arm"
    from onboard.safety.motion_request import MotionRequest

    idx = m.q_index("short_arm_yaw")
    y0 = q0[idx]
    for _ in range(60):
        qd = loop.sup.q_setpoint
        qd[idx] += 0.004                                   # yaw away from the right track module
        out = _request_tick(loop, MotionRequest("joint", qd, group=(idx,)))
    assert loop.sup.q_setpoint[idx] > y0 + 0.02
    assert m.min_distance(loop.sup.q_setpoint, "short_arm").distance_m > d_start
    assert "FAULT" not in list(out.status.codes)


def test_supervisor_lifecycle_errors_say_what_to_do():
    import dataclasses

    from onboard.model import RobotModel
    from onboard.safety.motion_request import MotionRequest
    from onboard.safety.supervisor import Supervisor, SupervisorNotSeededError

    m = RobotModel()
    sup = Supervisor(m, SafetyConfig(), 0.005)
    with pytest.raises(SupervisorNotSeededError, match=r"^call Supervisor\.seed\(q_measured\) before tick\(\)$"):
        sup.tick(MotionRequest("hold", np.zeros(m.nq)), None, 0.0, 0.1)
    sup.reconfigure(dataclasses.replace(SafetyConfig(), d0_m=0.03))     # before a seed: nothing to re-measure
    assert sup.cfg.d0_m == 0.03
    for bad in (np.zeros(m.nq - 1), np.full(m.nq, np.nan)):
        with pytest.raises(ValueError, match=rf"^seed: expected {m.nq} finite joint positions, got "):
            sup.seed(bad)
    with pytest.raises(ValueError, match="could not convert"):      # not numbers: refused as such
        sup.seed(["x"] * m.nq)
    sup.seed(np.zeros(m.nq))
    with pytest.raises(ConfigError, match=r"^safety\.d0_m = 0\.06: must be below"):
        sup.reconfigure(dataclasses.replace(SafetyConfig(), d0_m=0.06))
    assert sup.cfg.d0_m == 0.03                                            # the old configuration stays
    with pytest.raises(ConfigError, match=r"^safety: .*long_arm_no_such_frame"):   # a stage's own refusal
        sup.reconfigure(dataclasses.replace(SafetyConfig(), wall_extra_frames=("long_arm_no_such_frame",)))
    assert sup.cfg.wall_extra_frames == ()
    out = sup.tick(object(), None, 0.0, 0.1)                               # not a MotionRequest
    assert out.status.source == "hold" and out.status.detail == "not a MotionRequest"
    bad_map = MotionRequest("cartesian", sup.q_setpoint, group=(1,), tool_twist=np.zeros(6),
                            dq_per_twist=np.zeros((m.nq, 5)))
    assert sup.tick(bad_map, None, 0.0, 0.1).status.detail == "tool_twist / dq_per_twist malformed or non-finite"
    nan_map = MotionRequest("cartesian", sup.q_setpoint, group=(1,), tool_twist=np.zeros(6),
                            dq_per_twist=np.full((m.nq, 6), np.nan))
    assert sup.tick(nan_map, None, 0.0, 0.1).status.detail == "tool_twist / dq_per_twist malformed or non-finite"


def test_collision_gradient_is_the_derivative_of_the_pair_distance():
    """SelfCollision.gradient (n^T (J_arm - J_other) at the witness points) against central differences of the
    same pair's exact distance: the final check hides a wrong gradient (it brakes instead), so it is checked
    alone. Robot pairs and ground pairs, every joint direction at once (random unit directions)."""
    import pinocchio as pin

    from onboard.model.robot_model import ARMS as _ARMS
    from onboard.safety.self_collision import SelfCollision
    from tests._loop_helpers import model_and_presets

    m, p = model_and_presets()
    sc = SelfCollision(m, SafetyConfig(), 0.005)
    rng = np.random.default_rng(99)
    checked = 0
    for k in range(60):
        q = p.configuration(("folded", "extended")[k % 2], "folded") + rng.normal(0.0, 0.3, m.nq)
        q = np.minimum(np.maximum(q, m.lower + 0.05), m.upper - 0.05)
        for arm in _ARMS:
            for ground in (False, True):
                r = m.min_distance(q, arm, ground=ground)
                if r.distance_m < 0.005:
                    continue
                pin.computeJointJacobians(m.model, m.data, q)
                g = sc.gradient(r, {})
                if g is None:
                    continue
                d = rng.normal(size=m.nq)
                d /= np.linalg.norm(d)
                eps = 1e-6

                def dist(qq, r=r, arm=arm, ground=ground):
                    m.min_distance(qq, arm, ground=ground)
                    return m.last_pair_results(arm, [r.pair_index], ground=ground)[0].distance_m

                fd = (dist(q + eps * d) - dist(q - eps * d)) / (2 * eps)
                assert abs(fd - g @ d) <= 2e-3 * np.linalg.norm(g) + 1e-5, (arm, ground, r.pair, fd, g @ d)
                checked += 1
    assert checked > 150


def test_wall_braking_step_is_the_papers_stop_at_the_wall_law():
    """walls.py: toward a face at distance dist the step is min(d, sqrt(2 a d) dt), d = dist - WALL_BUFFER_M
    (stop WALL_BUFFER_M inside), 0 inside the buffer; with a requested motion inside the buffer the margin is
    given back (a negative step, at most the buffer)."""
    from onboard.safety.walls import WALL_BUFFER_M, Walls
    from tests._loop_helpers import model_and_presets

    m, _ = model_and_presets()
    cfg = SafetyConfig()
    dt = 0.005
    w = Walls(m, cfg, dt)
    dist = np.array([1.0, 0.05, 0.003, WALL_BUFFER_M + 1e-6, WALL_BUFFER_M, 0.5 * WALL_BUFFER_M, -0.001])
    d = np.maximum(dist - WALL_BUFFER_M, 0.0)
    want = np.minimum(d, np.sqrt(2.0 * cfg.wall_brake_accel_m_s2 * d) * dt)
    assert np.allclose(w._allowed_step(dist), want, rtol=0, atol=1e-15)
    signed = dist - WALL_BUFFER_M
    want_r = np.where(signed < 0.0, np.maximum(signed, -WALL_BUFFER_M), want)
    got_r = w._allowed_step(dist, restore=True)
    assert np.allclose(got_r, want_r, rtol=0, atol=1e-15)
    assert got_r[4] == 0.0 and got_r[5] == -0.5 * WALL_BUFFER_M and got_r[6] == -WALL_BUFFER_M
