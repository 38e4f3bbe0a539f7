"""Measured-state protection (onboard/safety/measured.py): the drives' measured configuration is guarded every
tick, not only the setpoints; each condition latches PROTECTIVE_STOP and stops the arms. The following-error
tests run on each robot the suite runs on (``robot``), from its start preset with its safety configuration."""

from __future__ import annotations

import numpy as np

from onboard.safety.config import SafetyConfig
from onboard.safety.measured import SETTLE_TICKS, displacement_weights, following_error_bounds, lever_arms
from tests._loop_helpers import Loop, model_and_presets
from tests.robots import start_configuration


def folded_loop(robot=None, **cfg) -> Loop:
    """Ours folded, or ``robot`` from its start preset; the measured state settled on the setpoints."""
    if robot is None:
        m, p = model_and_presets()
        loop = Loop(p.configuration("folded", "folded"), dt_s=0.005, safety=SafetyConfig(**cfg) if cfg else None)
    else:
        loop = Loop(start_configuration(robot[1], robot[0]), dt_s=0.005, robot=robot)
    for _ in range(SETTLE_TICKS + 2):
        loop.step(loop.inp(), q_measured=loop.sup.q_setpoint)
    return loop


def test_the_following_error_window_uses_the_whole_tolerance_for_one_joint_alone(robot):
    m = robot[0]
    cfg = SafetyConfig()
    L = lever_arms(m)
    for arm in m.arms:
        idx = m.arm_q_indices[arm]
        assert np.all(np.diff(L[idx]) <= 1e-9), f"{arm}: lever arms shrink along the chain (its base first)"
    if m.urdf_path == model_and_presets()[0].urdf_path:
        assert 1.0 < L[m.arm_q_indices["long_arm"][0]] < 3.0
    e = following_error_bounds(m, cfg)
    assert np.allclose(e * displacement_weights(m), cfg.measured_distance_tolerance_m)


def test_a_measurement_that_lags_along_the_path_is_not_a_following_error(robot):
    loop = folded_loop(robot)
    history = []
    for _ in range(60):                                   # moving; the "drive" reports 3 ticks late
        out = loop.step(loop.inp(x=1.0), q_measured=history[-3] if len(history) >= 3 else loop.sup.q_setpoint)
        history.append(out.q_setpoint)
        assert "FOLLOWING_ERROR" not in out.status.codes and "PROTECTIVE_STOP" not in out.status.codes


def test_a_reading_the_drives_have_not_refreshed_is_judged_by_its_age_not_taken_for_a_divergence(robot):
    """Drives that lag 15 ticks and whose TPDOs arrive every 11th tick only (a loaded bus or host): the held
    reading is up to 25 ticks behind the newest setpoint, beyond the LAG_TICKS window; told its age, the
    supervisor moves the window back and sees a drive following; not told, it stops the arms."""
    def run(with_age: bool) -> set[str]:
        loop = folded_loop(robot)
        history = [loop.sup.q_setpoint] * 40
        seen: set[str] = set()
        for t in range(120):
            age = t % 11
            reading = history[len(history) - 1 - age - 15]     # sampled age ticks ago from a 15-tick lag
            ages = np.full(loop.sup.model.nq, float(age))
            out = loop.step(loop.inp(x=1.0), q_measured=reading, measured_age_ticks=ages if with_age else None)
            history.append(out.q_setpoint)
            seen |= set(out.status.codes)
        return seen

    assert not {"FOLLOWING_ERROR", "PROTECTIVE_STOP"} & run(with_age=True)
    assert {"FOLLOWING_ERROR", "PROTECTIVE_STOP"} <= run(with_age=False)


def test_a_joint_off_its_setpoints_by_more_than_the_tolerance_is_a_protective_stop(robot):
    m = robot[0]
    loop = folded_loop(robot)
    e = following_error_bounds(m, loop.sup.cfg)
    i = int(m.arm_q_indices[m.arms[0]][1])
    q = loop.sup.q_setpoint
    q[i] += 0.5 * e[i]                                    # half the budget: fine
    assert "FOLLOWING_ERROR" not in loop.step(loop.inp(), q_measured=q).status.codes
    q[i] += 0.8 * e[i]                                    # 1.3 x the budget
    out = loop.step(loop.inp(), q_measured=q)
    assert {"FOLLOWING_ERROR", "PROTECTIVE_STOP"} <= set(out.status.codes)
    assert loop.sup.operator.fault == "PROTECTIVE_STOP"
    out = loop.run(20, x=1.0)                             # latched: nothing moves
    assert "PROTECTIVE_STOP" in out.status.codes


def test_a_measured_pair_below_d0_minus_the_tolerance_is_a_protective_stop():
    loop = folded_loop(d0_m=0.04, measured_distance_tolerance_m=0.005)
    sup = loop.sup
    # a measured configuration with the long arm's closest pair at d0 - 6 mm: drive the setpoint model there by
    # searching along the push that the supervisor stops at d0
    m, _ = model_and_presets()
    probe = Loop(sup.q_setpoint, dt_s=0.005, safety=SafetyConfig(d0_m=0.005, threshold_m=0.01))
    q_close = None
    for _ in range(1500):
        probe.step(probe.inp(x=1.0))
        d = min(m.min_distance(probe.sup.q_setpoint, a).distance_m for a in ("long_arm", "short_arm"))
        if d < 0.034:
            q_close = probe.sup.q_setpoint
            break
    assert q_close is not None, "the probe never came within 34 mm"
    q_meas = sup.q_setpoint + np.clip(q_close - sup.q_setpoint, -1e-9, 1e-9)   # a tiny step: no following error
    assert "MEASURED_TOO_CLOSE" not in loop.step(loop.inp(), q_measured=q_meas).status.codes
    out = loop.sup.tick(loop.tel.step(loop.inp(), sup.q_setpoint), loop.inp(), loop.t + 0.005, 0.1,
                        q_measured=q_close)
    assert "MEASURED_TOO_CLOSE" in out.status.codes and loop.sup.operator.fault == "PROTECTIVE_STOP"


def test_a_measured_tool_outside_its_wall_is_a_protective_stop():
    m, p = model_and_presets()
    loop = folded_loop()
    q = loop.sup.q_setpoint
    x_tool = m.tool_position_in_arm_base("long_arm", q)[0]
    # walls that put the measured (= set) tool 10 mm outside would be refused as a start; instead move the
    # measurement: the setpoint stays, the "drive" reports the tool beyond the x+ wall set 20 mm ahead
    cfg = SafetyConfig(long_arm_wall_upper_m=(x_tool + 0.02, 0.65, 0.65))
    loop.sup.reconfigure(cfg)
    for _ in range(SETTLE_TICKS + 2):
        loop.step(loop.inp(), q_measured=loop.sup.q_setpoint)
    probe = Loop(q, dt_s=0.005)
    q_out = None
    for _ in range(400):
        probe.step(probe.inp(x=1.0))
        if m.tool_position_in_arm_base("long_arm", probe.sup.q_setpoint)[0] > x_tool + 0.03:
            q_out = probe.sup.q_setpoint
            break
    assert q_out is not None
    out = loop.sup.tick(loop.tel.step(loop.inp(), loop.sup.q_setpoint), loop.inp(), loop.t + 0.005, 0.1,
                        q_measured=q_out)
    assert "MEASURED_OUTSIDE_WALL" in out.status.codes and loop.sup.operator.fault == "PROTECTIVE_STOP"
