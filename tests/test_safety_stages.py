"""Stages 1-3 and 6 of the supervisor, config validation and the status record; the operator stages, the
request check, the status record and the joint gate on each robot the suite runs on (``robot``: ours, Baxter,
the four-arm robot), each from its start preset with its own safety configuration."""

import json

import numpy as np
import pytest

from onboard.config import ConfigError, load_section
from onboard.safety.config import SafetyConfig
from onboard.safety.motion_request import MotionRequest
from tests._loop_helpers import Loop, model_and_presets
from tests.robots import preset_combinations, start_configuration


def folded():
    m, p = model_and_presets()
    return p.configuration("folded", "folded")


def started(robot) -> Loop:
    """The closed loop on ``robot`` from its start preset (ours: both arms folded)."""
    m, p = robot
    return Loop(start_configuration(p, m), robot=robot)


def test_config_refuses_inverted_wall_and_d0_not_below_threshold():
    with pytest.raises(ConfigError, match="long_arm_wall_lower_m"):
        load_section(SafetyConfig, {"long_arm_wall_lower_m": [2.0, -0.6, -0.3]}, "safety")
    with pytest.raises(ConfigError, match="d0_m"):
        load_section(SafetyConfig, {"d0_m": 0.05, "threshold_m": 0.05}, "safety")
    assert load_section(SafetyConfig, {"threshold_m": 0.06}, "safety").threshold_m == 0.06


def test_presets_are_inside_the_default_walls(robot):
    m, p = robot
    for q in preset_combinations(m, p):
        loop = Loop(q, robot=robot)
        m.forward(q)
        assert np.all(loop.sup.walls.excess(loop.sup.walls.positions()) < 0), q
    cfg = SafetyConfig()
    assert cfg.threshold_m == 0.05 and cfg.d0_m < cfg.threshold_m


def test_stale_input_holds_and_needs_neutral_sticks_to_resume(robot):
    loop = started(robot)
    loop.run(3)
    out = loop.run(30, x=1.0)
    assert "WAIT_FOR_NEUTRAL" not in out.status.codes
    q_moving = out.q_setpoint
    stale = loop.inp(x=1.0)
    for _ in range(60):                      # the same input ages past 0.3 s
        out = loop.step(stale)
    assert "STALE_INPUT" in out.status.codes
    q_held = out.q_setpoint
    out = loop.step(stale)
    assert np.array_equal(out.q_setpoint, q_held) and not np.array_equal(q_held, q_moving)
    out = loop.run(5, x=1.0)                 # fresh but pushed: still held
    assert "WAIT_FOR_NEUTRAL" in out.status.codes and np.allclose(out.q_setpoint, q_held)
    loop.run(2)                              # neutral, deadman still held: not a fresh press
    out = loop.run(20, x=1.0)
    assert "WAIT_FOR_DEADMAN" in out.status.codes and np.array_equal(out.q_setpoint, q_held)
    loop.run(1, deadman=False)               # released, then pressed again: moves
    out = loop.run(20, x=1.0)
    assert not np.allclose(out.q_setpoint, q_held)


def test_link_lost_stops_tracks_then_requests_disarm():
    loop = Loop(folded())
    loop.run(2)
    for _ in range(100):
        out = loop.step(loop.inp(held=frozenset({"track_forward"})))
    assert np.all(out.track_velocity_rad_s > 1.0)
    outs = [loop.step(loop.inp(held=frozenset({"track_forward"})), heartbeat_age_s=4.0) for _ in range(200)]
    assert "LINK_LOST" in outs[0].status.codes and not outs[0].status.request_disarm
    assert np.all(outs[-1].track_velocity_rad_s == 0) and outs[-1].status.request_disarm


def test_deadman_release_holds_the_arm(robot):
    loop = started(robot)
    loop.run(2)
    loop.run(20, x=1.0)
    outs = [loop.step(loop.inp(deadman=False, x=1.0)) for _ in range(30)]
    assert "DEADMAN_RELEASED" in outs[-1].status.codes
    assert np.array_equal(outs[-1].q_setpoint, outs[-2].q_setpoint)


def test_estop_latches_until_reset_with_neutral_sticks(robot):
    loop = started(robot)
    loop.run(2)
    loop.step(loop.inp(pressed=frozenset({"estop"})))
    out = loop.run(20, x=1.0)
    assert out.status.estop_latched and "ESTOP_LATCHED" in out.status.codes
    q = out.q_setpoint
    loop.step(loop.inp(pressed=frozenset({"estop_reset"}), x=1.0))       # refused: stick pushed
    out = loop.run(5, x=1.0)
    assert out.status.estop_latched and np.allclose(out.q_setpoint, q)
    loop.step(loop.inp(pressed=frozenset({"estop_reset"})))
    out = loop.run(30, x=1.0)                # reset never restarts: the deadman was held through it
    assert not out.status.estop_latched and np.array_equal(out.q_setpoint, q)
    assert "WAIT_FOR_DEADMAN" in out.status.codes
    loop.run(1, deadman=False)
    out = loop.run(30, x=1.0)
    assert not np.allclose(out.q_setpoint, q)


def test_non_finite_or_malformed_request_holds_with_fault_and_is_counted(robot):
    loop = started(robot)
    loop.run(3)
    q = loop.sup.q_setpoint
    bad = q.copy()
    bad[3] = np.nan
    for req in (MotionRequest("trajectory", bad), MotionRequest("trajectory", q[:5]),
                MotionRequest("warp", q),
                MotionRequest("trajectory", q, track_velocity_rad_s=np.array([np.inf, 0]))):
        out = loop.sup.tick(req, loop.inp(), loop.t, 0.1)
        assert "FAULT" in out.status.codes and np.all(np.isfinite(out.q_setpoint))
        assert np.allclose(out.q_setpoint, q)
    assert out.status.rejected_inputs == 4


def test_status_is_a_json_dict_with_the_numbers(robot):
    loop = started(robot)
    out = loop.run(3)
    d = out.status.to_dict()
    json.dumps(d)
    assert set(d["arms"]) == set(loop.model.arms)
    for a in loop.model.arms:
        assert d["arms"][a]["distance_m"] > 0.04 and d["arms"][a]["collision_state"] in (0, 1, 2)


def test_joint_gate_output_is_within_position_velocity_and_acceleration_limits(robot):
    m, p = robot
    loop = started(robot)
    gate = loop.sup.gate
    rng = np.random.default_rng(3)
    q, dq_last = start_configuration(p, m), np.zeros(m.nq)
    q = np.minimum(np.maximum(q, gate.lo), gate.hi)   # a gripper open at its limit: inside the gate's band
    for _ in range(300):
        dq = gate.limit(q, dq_last, rng.normal(0, 0.5, m.nq), None)
        assert np.all(np.abs(dq) <= gate.v_step + 1e-12)
        assert np.all(np.abs(dq - dq_last) <= gate.a_step + 1e-12)
        q, dq_last = q + dq, dq
        assert np.all(q >= gate.lo - 1e-12) and np.all(q <= gate.hi + 1e-12)
