"""joint_gate.py stage alone (docs/notes/mutation.md): its limits from the URDF and the configuration, and box() /
limit() against a scalar, joint-by-joint reading of the module docstring, on seeded random states (inside and
outside the band, slow and fast, the quick-stop scale) and at the exact boundaries of its reports. The supervisor's
final check hides a wrong gate (it brakes or holds instead), so the gate is checked by itself."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from onboard.model.robot_model import FLIPPER_JOINTS, GRIPPER_JOINTS
from onboard.safety.config import SafetyConfig
from onboard.safety.joint_gate import JointGate
from onboard.safety.status import SupervisorStatus
from tests._loop_helpers import model_and_presets

DT = 0.005
CFG = dataclasses.replace(SafetyConfig(), joint_margin_rad=0.03, velocity_scale=0.8, arm_accel_limit_rad_s2=7.0,
                          flipper_accel_limit_rad_s2=3.0, gripper_accel_limit_m_s2=0.9)


def _gate(cfg=CFG, robot=None):
    m = model_and_presets()[0] if robot is None else robot[0]
    return JointGate(m, cfg, DT), m


def _codes(st: SupervisorStatus) -> set[str]:
    return {str(c) for c in st.codes}


def test_the_gate_limits_come_from_the_urdf_and_the_configuration(robot):
    """On each robot the suite runs on: which joints are prismatic and which mimic another read from the URDF
    itself, the grippers and flippers from the robot's description (ours: the names the code was written for)."""
    import xml.etree.ElementTree as ET

    g, m = _gate(robot=robot)
    # the robot's own joints (a <transmission>'s <joint> elements are not: Baxter has one per joint)
    urdf = {j.get("name"): j for j in ET.parse(m.urdf_path).getroot().findall("joint")}
    prismatic = {m.q_index(n) for n in m.joint_names if urdf[n].get("type") == "prismatic"}
    mimic = {m.q_index(n): m.q_index(urdf[n].find("mimic").get("joint")) for n in m.joint_names
             if urdf[n].find("mimic") is not None}
    desc = m.description
    grippers = {m.q_index(a.gripper_joint) for a in desc.arms if a.gripper_joint}
    flippers = {m.q_index(n) for n in desc.flippers}
    if m.urdf_path == model_and_presets()[0].urdf_path:
        assert grippers == {m.q_index(n) for n in GRIPPER_JOINTS.values()} == prismatic
        assert flippers == {m.q_index(n) for n in FLIPPER_JOINTS} and not mimic

    def accel(i: int) -> float:
        return (CFG.gripper_accel_limit_m_s2 if i in grippers else CFG.flipper_accel_limit_rad_s2 if i in flippers
                else accel(mimic[i]) if i in mimic else CFG.arm_accel_limit_rad_s2)
    for i in range(m.nq):
        margin = 1e-3 if i in prismatic else CFG.joint_margin_rad          # prismatic: 1 mm
        assert g.lo[i] == pytest.approx(m.lower[i] + margin, abs=1e-15)
        assert g.hi[i] == pytest.approx(m.upper[i] - margin, abs=1e-15)
        a = accel(i)
        assert g.accel[i] == a
        assert g.a_step[i] == pytest.approx(a * DT * DT, rel=1e-15)
        assert g.v_step[i] == pytest.approx(m.velocity_limit[i] * CFG.velocity_scale * DT, rel=1e-15)
    assert g.dt_s == DT


def _ref_pos(g, i, q):
    """The position part of the step box of joint i: toward a limit at distance d at most min(d, sqrt(a d) dt)."""
    d_up, d_dn = max(g.hi[i] - q, 0.0), max(q - g.lo[i], 0.0)
    return -min(d_dn, math.sqrt(g.accel[i] * d_dn) * DT), min(d_up, math.sqrt(g.accel[i] * d_up) * DT)


def _ref_limit(g, q, dq_last, dq, scale=1.0, infeasible=None):
    out, codes = np.empty_like(dq), set()
    for i in range(len(dq)):
        p_lo, p_hi = _ref_pos(g, i, q[i])
        v = g.v_step[i]
        lo, hi = max(p_lo, -v), min(p_hi, v)                       # position and velocity
        a = g.a_step[i] * scale
        a_lo, a_hi = dq_last[i] - a, dq_last[i] + a                # acceleration
        lo2, hi2 = max(lo, a_lo), min(hi, a_hi)
        if lo2 <= hi2:
            x = min(max(dq[i], lo2), hi2)
        else:                                                       # position and velocity take precedence
            x = min(max(min(max(dq[i], a_lo), a_hi), lo), hi)
            codes.add("ACCELERATION_LIMITED")
            if infeasible is not None:
                infeasible.append(i)
        out[i] = x
        if abs(x - dq[i]) > 1e-12:
            if dq[i] > p_hi or dq[i] < p_lo:
                codes.add("JOINT_BOUND")
            if abs(dq[i]) > v:
                codes.add("VELOCITY_LIMITED")
            if dq[i] > a_hi or dq[i] < a_lo:
                codes.add("ACCELERATION_LIMITED")
    return out, codes


def _states(g, m, rng, n):
    """Seeded states: anywhere in (and a bit beyond) the band, often near a limit; slow and fast; requests
    small and large."""
    for k in range(n):
        span = g.hi - g.lo
        if k % 3 == 0:
            q = g.lo - 0.02 * span + rng.random(m.nq) * 1.04 * span
        else:                                                       # within a few steps of a limit
            near = rng.random(m.nq) * 3.0 * g.v_step
            q = np.where(rng.random(m.nq) < 0.5, g.hi - near, g.lo + near)
        dq_last = (rng.random(m.nq) * 2.0 - 1.0) * g.v_step * (1.0 if k % 2 else 0.2)
        dq = (rng.random(m.nq) * 2.0 - 1.0) * g.v_step * rng.choice([0.3, 1.0, 3.0])
        yield q, dq_last, dq


@pytest.mark.parametrize("scale", [None, 2.0, 6.0])
def test_limit_is_the_docstring_joint_by_joint_with_its_codes(scale, robot):
    g, m = _gate(robot=robot)
    rng = np.random.default_rng(11 if scale is None else int(scale * 10))
    seen = set()
    for q, dq_last, dq in _states(g, m, rng, 300):
        st = SupervisorStatus()
        got = g.limit(q, dq_last, dq, st) if scale is None else g.limit(q, dq_last, dq, st, scale)
        infeasible: list[int] = []
        want, codes = _ref_limit(g, q, dq_last, dq, 1.0 if scale is None else scale, infeasible)
        assert np.allclose(got, want, rtol=0, atol=1e-15)
        assert _codes(st) == codes
        seen |= codes
        # per joint: both branches of the box (the box exists; it does not and position and velocity win)
        if infeasible:
            seen.add("infeasible")
        if len(infeasible) < m.nq:
            seen.add("feasible")
        assert np.array_equal(g.limit(q, dq_last, dq, None, *(() if scale is None else (scale,))), got)
    assert {"JOINT_BOUND", "VELOCITY_LIMITED", "ACCELERATION_LIMITED", "infeasible", "feasible"} <= seen


def test_box_is_the_step_box_of_limit(robot):
    g, m = _gate(robot=robot)
    rng = np.random.default_rng(12)
    for q, dq_last, _ in _states(g, m, rng, 300):
        lo, hi = g.box(q, dq_last)
        for i in range(m.nq):
            p_lo, p_hi = _ref_pos(g, i, q[i])
            want_lo = max(max(p_lo, -g.v_step[i]), dq_last[i] - g.a_step[i])
            want_hi = min(min(p_hi, g.v_step[i]), dq_last[i] + g.a_step[i])
            assert lo[i] == pytest.approx(want_lo, abs=1e-15) and hi[i] == pytest.approx(want_hi, abs=1e-15)


def test_at_the_boundaries_of_the_reports():
    g, m = _gate()
    i = m.q_index("long_arm_elbow")
    z = np.zeros(m.nq)
    q = 0.5 * (g.lo + g.hi)
    q[i] = g.hi[i]                                      # at the upper limit: nothing more upward

    def run(q, dq_last, dq):
        st = SupervisorStatus()
        return g.limit(q, dq_last, dq, st), _codes(st)

    # arriving at the limit with exactly one acceleration step of speed: the box is the single point 0, feasible
    dl = z.copy()
    dl[i] = g.a_step[i]
    out, codes = run(q, dl, z)
    assert out[i] == 0.0 and codes == set()
    # ... and with another joint clipped by velocity alone, the report is that alone
    k = m.q_index("short_arm_elbow")
    dl[k] = g.v_step[k]
    d2 = z.copy()
    d2[k] = g.v_step[k] + 0.5 * g.a_step[k]
    out, codes = run(q, dl, d2)
    assert out[i] == 0.0 and out[k] == g.v_step[k] and codes == {"VELOCITY_LIMITED"}
    # faster than the velocity limit (a seeded or reconfigured state): the three cannot all hold; the velocity
    # limit wins and the acceleration limit is reported even for a request inside the acceleration box
    q2 = 0.5 * (g.lo + g.hi)
    fast = z.copy()
    fast[i] = -(g.v_step[i] + 3.0 * g.a_step[i])
    d3 = z.copy()
    d3[i] = -(g.v_step[i] + 2.5 * g.a_step[i])
    out, codes = run(q2, fast, d3)
    assert out[i] == -g.v_step[i] and codes == {"VELOCITY_LIMITED", "ACCELERATION_LIMITED"}
    d3[i] = g.v_step[i]                                 # the output is exactly minus the request: still a clip
    out, codes = run(q2, fast, d3)
    assert out[i] == -g.v_step[i] and codes == {"ACCELERATION_LIMITED"}
    # within 1e-12 of the bound: not a clip, not reported
    d = z.copy()
    d[i] = 1e-12
    out, codes = run(q, z, d)
    assert out[i] == 0.0 and codes == set()
    d[i] = 2e-12
    assert run(q, z, d)[1] == {"JOINT_BOUND"}
    # free joint (mid band), clipped by acceleration only, the request exactly at the velocity limit
    q2 = 0.5 * (g.lo + g.hi)
    d = z.copy()
    d[i] = g.v_step[i]
    out, codes = run(q2, z, d)
    assert out[i] == pytest.approx(g.a_step[i]) and codes == {"ACCELERATION_LIMITED"}
    # ... exactly at the position bound near the limit, clipped by acceleration only
    q3 = q2.copy()
    q3[i] = g.hi[i] - 0.01
    p_hi = min(g.hi[i] - q3[i], math.sqrt(g.accel[i] * (g.hi[i] - q3[i])) * DT)
    assert g.a_step[i] < p_hi < g.v_step[i]
    d = z.copy()
    d[i] = float(np.minimum(np.maximum(g.hi - q3, 0.0), np.sqrt(g.accel * np.maximum(g.hi - q3, 0.0)) * DT)[i])
    out, codes = run(q3, z, d)
    assert codes == {"ACCELERATION_LIMITED"}
    q4 = q2.copy()
    q4[i] = g.lo[i] + 0.01
    d[i] = float(-np.minimum(np.maximum(q4 - g.lo, 0.0), np.sqrt(g.accel * np.maximum(q4 - g.lo, 0.0)) * DT)[i])
    out, codes = run(q4, z, d)
    assert codes == {"ACCELERATION_LIMITED"}
    # exactly at the acceleration bound, clipped by velocity only (moving at nearly full speed)
    dl = z.copy()
    dl[i] = g.v_step[i] - 0.5 * g.a_step[i]
    d = z.copy()
    d[i] = dl[i] + g.a_step[i]
    out, codes = run(q2, dl, d)
    assert out[i] == pytest.approx(g.v_step[i]) and codes == {"VELOCITY_LIMITED"}
    dl[i], d[i] = -dl[i], -dl[i] - g.a_step[i]
    out, codes = run(q2, dl, d)
    assert out[i] == pytest.approx(-g.v_step[i]) and codes == {"VELOCITY_LIMITED"}
    # a joint within the band, not moving, not asked to: untouched, no codes, whatever the scale
    for scale in (1.0, 6.0):
        st = SupervisorStatus()
        assert np.array_equal(g.limit(q2, z, z, st, scale), z) and _codes(st) == set()
