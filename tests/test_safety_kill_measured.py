"""measured.py stage alone (docs/notes/mutation.md): the lever arms against their definition, and MeasuredGuard
against the contract of its module docstring (floors and the wall ceiling at the limits or where a seed found the
robot, following the measurement back; the lag window of LAG_TICKS + 1 setpoints; SETTLE_TICKS after a reset;
the exact reasons). Fast, no supervisor loop: the supervisor's own tests cover the wiring."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from onboard.model.robot_model import ARMS, FLIPPER_JOINTS, GRIPPER_JOINTS, containing_cylinder
from onboard.safety.config import SafetyConfig
from onboard.safety.measured import (
    LAG_TICKS,
    MAX_AGE_TICKS,
    SETTLE_TICKS,
    SLACK_M,
    MeasuredGuard,
    displacement_weights,
    following_error_bounds,
    lever_arms,
)
from onboard.safety.status import SupervisorStatus
from tests._loop_helpers import model_and_presets

FAR = 10.0          # a distance no limit comes near


def _codes(st: SupervisorStatus) -> set[str]:
    return {str(c) for c in st.codes}


def _reference_lever_arms(m) -> np.ndarray:
    """Per joint k: the largest (reach of a geometry moved by k) + (lengths of the joint placements between k and
    that geometry's joint), the reach being |placement| + the containing cylinder's half diagonal."""
    pm = m.model
    out = np.zeros(m.nq)
    for g in m.geom.geometryObjects:
        if g.parentJoint == 0:
            continue                                    # static: moved by no joint
        _, H, rho = containing_cylinder(g.geometry)
        reach = float(np.linalg.norm(g.placement.translation)) + math.hypot(H, rho)
        chain = []                                      # the joint of g, then its ancestors up to the root
        k = g.parentJoint
        while k != 0:
            chain.append(k)
            k = pm.parents[k]
        for pos, k in enumerate(chain):
            below = sum(float(np.linalg.norm(pm.jointPlacements[i].translation)) for i in chain[:pos])
            idx = pm.joints[k].idx_q
            out[idx] = max(out[idx], below + reach)
    return out


def test_lever_arms_are_the_chain_lengths_plus_the_geometry_reach():
    m, p = model_and_presets()
    L = lever_arms(m)
    assert np.allclose(L, _reference_lever_arms(m), rtol=0, atol=1e-12)
    assert np.all(L > 0.05)                             # every joint moves some geometry
    # an upper bound: no geometry origin moved by a joint is farther from that joint's origin, at any pose
    import pinocchio as pin

    rng = np.random.default_rng(5)
    pm = m.model
    data, gdata = pm.createData(), pin.GeometryData(m.geom)
    for _ in range(20):
        q = m.lower + rng.random(m.nq) * (m.upper - m.lower)
        pin.forwardKinematics(pm, data, q)
        pin.updateGeometryPlacements(pm, data, m.geom, gdata)
        for gi, g in enumerate(m.geom.geometryObjects):
            k = g.parentJoint
            while k != 0:
                d = np.linalg.norm(gdata.oMg[gi].translation - data.oMi[k].translation)
                assert d <= L[pm.joints[k].idx_q] + 1e-9
                k = pm.parents[k]
    w = displacement_weights(m)
    grippers = [m.q_index(GRIPPER_JOINTS[a]) for a in ARMS]
    others = [i for i in range(m.nq) if i not in grippers]
    assert np.all(w[grippers] == 1.0)                   # prismatic: one metre per metre
    assert np.array_equal(w[others], np.maximum(L[others], 1e-3))
    cfg = dataclasses.replace(SafetyConfig(), measured_distance_tolerance_m=0.004)
    assert np.array_equal(following_error_bounds(m, cfg), 0.004 / w)


def _guard(**over) -> tuple[MeasuredGuard, object]:
    m, p = model_and_presets()
    cfg = dataclasses.replace(SafetyConfig(), **over)
    return MeasuredGuard(m, cfg), m


def _check(g, q, robot=FAR, ground=FAR, excess=-1.0, pair="a|b", frame="long_arm_tool"):
    st = SupervisorStatus()
    why = g.check(np.asarray(q, dtype=float), robot, ground, pair, excess, frame, st)
    return why, _codes(st)


def test_a_fresh_guard_uses_the_configured_limits_inclusive():
    g, m = _guard()
    c = g.cfg
    robot, ground, wall = c.d0_m - c.measured_distance_tolerance_m, c.ground_d0_m - c.measured_distance_tolerance_m, \
        c.measured_wall_tolerance_m
    assert g.limits() == (robot, ground, wall)
    q = np.zeros(m.nq)
    g.note_setpoint(q)                                  # a fresh guard records setpoints too
    assert _check(g, q, robot=robot, ground=ground, excess=wall) == ("", set())      # at the limits: fine
    why, codes = _check(g, q, robot=robot - 1e-4)
    assert codes == {"MEASURED_TOO_CLOSE"} and why.startswith("measured distance ")
    why, codes = _check(g, q, ground=ground - 1e-4)
    assert codes == {"MEASURED_TOO_CLOSE"} and why.startswith("measured ground distance ")
    why, codes = _check(g, q, excess=wall + 1e-4)
    assert codes == {"MEASURED_OUTSIDE_WALL"} and why.startswith("measured long_arm_tool ")
    # between the limit and d0 (not below d0 + tol, not below d0 alone)
    assert _check(g, q, robot=c.d0_m - 0.5 * c.measured_distance_tolerance_m) == ("", set())
    assert _check(g, q, ground=c.ground_d0_m - 0.5 * c.measured_distance_tolerance_m) == ("", set())


def test_every_reason_at_once_with_its_numbers():
    # large limits (the guard does not validate the configuration) so that a wrong unit factor shows in .1f
    g, m = _guard(d0_m=0.5, ground_d0_m=0.4, measured_distance_tolerance_m=0.01, measured_wall_tolerance_m=0.2)
    why, codes = _check(g, np.zeros(m.nq), robot=0.3, ground=0.25, excess=0.35, pair="x_link|y_link",
                        frame="short_arm_tool")
    assert codes == {"MEASURED_TOO_CLOSE", "MEASURED_OUTSIDE_WALL"}
    assert why == ("measured distance 300.0 mm (x_link|y_link) below 490.0 mm; "
                   "measured ground distance 250.0 mm below 390.0 mm; "
                   "measured short_arm_tool 350.0 mm outside its wall")


def test_after_a_reset_from_beyond_the_limits_only_getting_worse_trips_and_the_floors_follow_back():
    g, m = _guard()
    robot, ground, wall = g.limits()
    q = np.zeros(m.nq)
    g.reset(q, 0.010, 0.008, 0.030)                     # seeded 10 mm apart, 8 mm off the ground, 30 mm out
    seeded = {"robot": 0.010, "ground": 0.008, "excess": 0.030}
    assert _check(g, q, robot=0.010 - 0.5 * SLACK_M, ground=0.008 - 0.5 * SLACK_M,
                  excess=0.030 + 0.5 * SLACK_M) == ("", set())
    why, codes = _check(g, q, **dict(seeded, robot=0.010 - 1.5 * SLACK_M))
    assert codes == {"MEASURED_TOO_CLOSE"} and why == "measured distance 8.5 mm (a|b) below 9.0 mm"
    why, codes = _check(g, q, **dict(seeded, ground=0.008 - 1.5 * SLACK_M))
    assert codes == {"MEASURED_TOO_CLOSE"} and why == "measured ground distance 6.5 mm below 7.0 mm"
    why, codes = _check(g, q, **dict(seeded, excess=0.030 + 1.5 * SLACK_M))
    assert codes == {"MEASURED_OUTSIDE_WALL"} and why == "measured long_arm_tool 31.5 mm outside its wall"
    # backing away: the floors rise with the measurement (to the limits at most), the ceiling comes down
    assert _check(g, q, robot=0.020, ground=0.015, excess=0.012) == ("", set())
    why, codes = _check(g, q, robot=0.020 - 1.5 * SLACK_M, ground=0.015 - 1.5 * SLACK_M,
                        excess=0.012 + 1.5 * SLACK_M)
    assert why == ("measured distance 18.5 mm (a|b) below 19.0 mm; measured ground distance 13.5 mm below "
                   "14.0 mm; measured long_arm_tool 13.5 mm outside its wall")
    assert _check(g, q, robot=FAR, ground=FAR, excess=-1.0) == ("", set())     # clear: the plain limits again
    assert _check(g, q, robot=robot, ground=ground, excess=wall) == ("", set())
    assert _check(g, q, robot=robot - 1e-4)[1] == {"MEASURED_TOO_CLOSE"}
    assert _check(g, q, ground=ground - 1e-4)[1] == {"MEASURED_TOO_CLOSE"}
    assert _check(g, q, excess=wall + 1e-4)[1] == {"MEASURED_OUTSIDE_WALL"}


def test_a_reset_from_a_fine_state_keeps_the_plain_limits():
    g, m = _guard()
    robot, ground, wall = g.limits()
    q = np.zeros(m.nq)
    g.reset(q, FAR, FAR, -1.0)
    assert _check(g, q, robot=robot, ground=ground, excess=wall) == ("", set())
    assert _check(g, q, robot=robot - 1e-4)[1] == {"MEASURED_TOO_CLOSE"}
    assert _check(g, q, ground=ground - 1e-4)[1] == {"MEASURED_TOO_CLOSE"}
    assert _check(g, q, excess=wall + 1e-4)[1] == {"MEASURED_OUTSIDE_WALL"}


def _flipper(m) -> int:
    return m.q_index(FLIPPER_JOINTS[0])


def test_the_following_error_check_waits_settle_ticks_after_each_reset():
    g, m = _guard()
    q0 = np.zeros(m.nq)
    far = q0.copy()
    far[_flipper(m)] = 0.5                              # 0.5 rad off: far beyond the bound
    for _ in range(2):                                  # after the first reset and after a second one
        g.reset(q0, FAR, FAR, -1.0)
        for _ in range(SETTLE_TICKS):
            assert _check(g, far) == ("", set())
        why, codes = _check(g, far)
        assert codes == {"FOLLOWING_ERROR"}, why
    g2, _ = _guard()                                    # a fresh guard waits too, and has no setpoints yet
    for _ in range(SETTLE_TICKS + 3):
        assert _check(g2, far) == ("", set())


def _settled(g, q0):
    g.reset(q0, FAR, FAR, -1.0)
    for _ in range(SETTLE_TICKS):
        _check(g, q0)


def test_a_following_error_is_the_error_beyond_the_last_setpoints_range_weighted_by_the_lever_arm():
    g, m = _guard()
    w = displacement_weights(m)
    tol = g.cfg.measured_distance_tolerance_m
    j = m.q_index("long_arm_elbow")
    q0 = np.zeros(m.nq)
    _settled(g, q0)
    step = 0.5 * tol / w[j]                             # half the budget per setpoint step
    n = LAG_TICKS + 6
    for k in range(1, n + 1):
        qk = q0.copy()
        qk[j] = k * step
        g.note_setpoint(qk)
    # the window holds the last LAG_TICKS + 1 setpoints: k = n - LAG_TICKS .. n
    lo, hi = (n - LAG_TICKS) * step, n * step
    for v in (lo, hi, 0.5 * (lo + hi), lo - 1.9 * step, hi + 1.9 * step):   # within, or < the budget beyond
        qm = q0.copy()
        qm[j] = v
        assert _check(g, qm) == ("", set()), v
    qm = q0.copy()
    qm[j] = lo - 2.4 * step                             # 1.2 x the budget below the window
    why, codes = _check(g, qm)
    assert codes == {"FOLLOWING_ERROR"}
    err = 2.4 * step
    assert why == (f"following error moves long_arm by up to {err * w[j] * 1e3:.1f} mm "
                   f"(most: long_arm_elbow {err:.4f})")
    qm[j] = hi + 2.4 * step
    assert _check(g, qm)[1] == {"FOLLOWING_ERROR"}
    # a window one setpoint too short or too long moves lo by one step: 1.0 and 3.0 steps below lo tell
    qm[j] = lo - 1.0 * step + 1e-12
    assert _check(g, qm) == ("", set())


def test_the_lag_window_is_exactly_lag_ticks_plus_one_setpoints():
    g, m = _guard()
    w = displacement_weights(m)
    tol = g.cfg.measured_distance_tolerance_m
    j = _flipper(m)
    q0 = np.zeros(m.nq)
    _settled(g, q0)
    step = 4.0 * tol / w[j]                             # each step alone is 4 x the budget
    n = LAG_TICKS + 10
    for k in range(1, n + 1):
        qk = q0.copy()
        qk[j] = k * step
        g.note_setpoint(qk)
    oldest = n - LAG_TICKS                              # the oldest setpoint still in the window
    qm = q0.copy()
    qm[j] = oldest * step
    assert _check(g, qm) == ("", set())
    qm[j] = (oldest - 1) * step                         # the one before it has left the window
    assert _check(g, qm)[1] == {"FOLLOWING_ERROR"}
    qm[j] = 0.0                                         # the reset's setpoint has left it too
    assert _check(g, qm)[1] == {"FOLLOWING_ERROR"}


def test_errors_add_up_along_an_arm_with_its_gripper_and_the_first_chain_over_budget_is_named():
    g, m = _guard()
    w = displacement_weights(m)
    tol = g.cfg.measured_distance_tolerance_m
    q0 = np.zeros(m.nq)
    _settled(g, q0)
    g.note_setpoint(q0)
    arm = m.arm_q_indices["short_arm"]
    grip = m.q_index(GRIPPER_JOINTS["short_arm"])
    qm = q0.copy()
    shares = [0.2, 0.25, 0.3]                           # 0.75 of the budget on three arm joints ...
    for i, s in zip(arm[:3], shares, strict=True):
        qm[i] = s * tol / w[i]
    assert _check(g, qm) == ("", set())
    qm[grip] = -0.35 * tol / w[grip]                    # ... + 0.35 on the gripper (below the window): 1.1
    why, codes = _check(g, qm)
    assert codes == {"FOLLOWING_ERROR"}
    err = np.abs(qm)
    total = float(np.sum(err[list(arm) + [grip]] * w[list(arm) + [grip]]))
    assert why == (f"following error moves short_arm by up to {total * 1e3:.1f} mm "
                   f"(most: short_arm_gripper {err[grip]:.4f})")
    # both flippers over budget: the first chain over it is named, once
    qf = q0.copy()
    for f in FLIPPER_JOINTS:
        qf[m.q_index(f)] = 3.0 * tol / w[m.q_index(f)]
    why, codes = _check(g, qf)
    assert codes == {"FOLLOWING_ERROR"} and why.count("following error") == 1
    assert why.startswith("following error moves front by up to ") and "(most: front_flipper " in why
    # the long arm alone: its chain, named by the arm
    ql = q0.copy()
    ql[m.q_index("long_arm_wrist3")] = 2.0 * tol / w[m.q_index("long_arm_wrist3")]
    why, codes = _check(g, ql)
    assert codes == {"FOLLOWING_ERROR"} and why.startswith("following error moves long_arm by up to ")


def test_a_following_error_of_exactly_the_budget_is_allowed():
    m, _ = model_and_presets()
    w = displacement_weights(m)
    j = _flipper(m)
    e = 0.003
    g, _ = _guard(measured_distance_tolerance_m=float(e * w[j]))   # the budget is exactly e * L_j
    q0 = np.zeros(m.nq)
    _settled(g, q0)
    qm = q0.copy()
    qm[j] = e
    assert _check(g, qm) == ("", set())
    qm[j] = e * (1 + 1e-9)
    assert _check(g, qm)[1] == {"FOLLOWING_ERROR"}
    qm[j] = -e                                          # below the window alike
    assert _check(g, qm) == ("", set())
    qm[j] = -e * (1 + 1e-9)
    assert _check(g, qm)[1] == {"FOLLOWING_ERROR"}


@pytest.mark.parametrize("off", [1e-4, 1e-3])
def test_the_reason_for_a_following_error_is_a_string_even_for_tiny_excess(off):
    g, m = _guard()
    w = displacement_weights(m)
    j = _flipper(m)
    q0 = np.zeros(m.nq)
    _settled(g, q0)
    qm = q0.copy()
    qm[j] = g.cfg.measured_distance_tolerance_m / w[j] + off
    why, codes = _check(g, qm)
    assert isinstance(why, str) and why and codes == {"FOLLOWING_ERROR"}


def test_the_guard_publishes_the_drives_following_error_windows():
    g, m = _guard(measured_distance_tolerance_m=0.003)
    assert np.array_equal(g.bounds, following_error_bounds(m, g.cfg))
    assert np.array_equal(g.weights, displacement_weights(m))


def test_each_joint_is_measured_against_its_own_setpoint_range():
    """The window is per joint: a joint above its own setpoints is off even when another joint's setpoints went
    higher (and below its own even when another's went lower)."""
    g, m = _guard()
    w = displacement_weights(m)
    tol = g.cfg.measured_distance_tolerance_m
    a, b = m.q_index("long_arm_shoulder"), _flipper(m)
    q0 = np.zeros(m.nq)
    _settled(g, q0)
    q1 = q0.copy()
    q1[a] = 0.5
    g.note_setpoint(q1)
    for sign in (1.0, -1.0):
        qm = q1.copy()
        qm[b] = sign * 2.0 * tol / w[b]
        why, codes = _check(g, qm)
        assert codes == {"FOLLOWING_ERROR"} and "(most: front_flipper " in why


def test_the_following_error_reason_gives_the_displacement_in_mm():
    g, m = _guard(measured_distance_tolerance_m=0.3)
    w = displacement_weights(m)
    j = _flipper(m)
    q0 = np.zeros(m.nq)
    _settled(g, q0)
    qm = q0.copy()
    qm[j] = 0.45 / w[j]                                 # 450 mm at the lever arm
    why, codes = _check(g, qm)
    assert codes == {"FOLLOWING_ERROR"}
    assert why == f"following error moves front by up to 450.0 mm (most: front_flipper {qm[j]:.4f})"


def _ramp(g, m, j, step, n):
    """n setpoints with joint j at step, 2 step, ..., n step (after a settled reset at zero)."""
    q0 = np.zeros(m.nq)
    _settled(g, q0)
    for k in range(1, n + 1):
        qk = q0.copy()
        qk[j] = k * step
        g.note_setpoint(qk)
    return q0


def _check_aged(g, q, age):
    st = SupervisorStatus()
    why = g.check(np.asarray(q, dtype=float), FAR, FAR, "a|b", -1.0, "long_arm_tool", st, age)
    return why, _codes(st)


def test_an_old_reading_is_judged_against_the_setpoints_of_its_time_window_moved_back_by_its_age():
    """A drive whose TPDOs stopped arriving for a ticks still reads where it was a ticks ago: the window of the
    LAG_TICKS + 1 setpoints it can have followed ends a ticks back (a stale reading on a moving joint is not a
    divergence); the joints of fresh drives keep the plain window in the same check."""
    g, m = _guard()
    w = displacement_weights(m)
    j = _flipper(m)
    step = 4.0 * g.cfg.measured_distance_tolerance_m / w[j]  # each step alone is 4 x the budget
    n = LAG_TICKS + MAX_AGE_TICKS + 10
    q0 = _ramp(g, m, j, step, n)
    for a in (0, 1, 7, MAX_AGE_TICKS):
        age = np.zeros(m.nq)
        age[j] = a
        newest, oldest = n - a, n - a - LAG_TICKS             # the setpoints the reading can have seen
        qm = q0.copy()
        for v in (newest, oldest, 0.5 * (newest + oldest)):
            qm[j] = v * step
            assert _check_aged(g, qm, age) == ("", set()), (a, v)
        qm[j] = (oldest - 1) * step                           # older than its window
        assert _check_aged(g, qm, age)[1] == {"FOLLOWING_ERROR"}, a
        if a:
            qm[j] = (newest + 1) * step                       # a setpoint sent after the reading was taken
            assert _check_aged(g, qm, age)[1] == {"FOLLOWING_ERROR"}, a
            qm[j] = oldest * step                             # the same reading, said to be fresh
            assert _check_aged(g, qm, np.zeros(m.nq))[1] == {"FOLLOWING_ERROR"}, a
            assert _check(g, qm)[1] == {"FOLLOWING_ERROR"}, a  # no ages given: all fresh


def test_the_window_moves_back_at_most_max_age_ticks_and_bad_ages_count_as_fresh():
    g, m = _guard()
    w = displacement_weights(m)
    j = _flipper(m)
    step = 4.0 * g.cfg.measured_distance_tolerance_m / w[j]
    n = LAG_TICKS + MAX_AGE_TICKS + 30
    q0 = _ramp(g, m, j, step, n)
    qm = q0.copy()
    qm[j] = (n - MAX_AGE_TICKS - LAG_TICKS) * step             # the oldest setpoint the clipped window holds
    for a in (MAX_AGE_TICKS, MAX_AGE_TICKS + 1, 1e9, np.inf):
        age = np.zeros(m.nq)
        age[j] = a
        assert _check_aged(g, qm, age) == ("", set()), a
        qm2 = qm.copy()
        qm2[j] -= step                                         # one older: out of even the oldest window
        assert _check_aged(g, qm2, age)[1] == {"FOLLOWING_ERROR"}, a
    for bad in (np.nan, -5.0, -np.inf):                        # no age to go by: the plain (fresh) window
        age = np.zeros(m.nq)
        age[j] = bad
        assert _check_aged(g, qm, age)[1] == {"FOLLOWING_ERROR"}, bad
        qm3 = q0.copy()
        qm3[j] = (n - LAG_TICKS) * step
        assert _check_aged(g, qm3, age) == ("", set()), bad


def test_the_history_keeps_the_setpoints_the_oldest_window_needs_and_no_more():
    g, m = _guard()
    j = _flipper(m)
    _ramp(g, m, j, 0.01, LAG_TICKS + MAX_AGE_TICKS + 50)
    assert g.history_length == LAG_TICKS + MAX_AGE_TICKS + 1


def _reference_range(noted: list[np.ndarray], age) -> tuple[np.ndarray, np.ndarray]:
    """The docstring's window, computed from the plain list of setpoints since the last reset (the reset's
    first): per joint, the LAG_TICKS + 1 setpoints ending a ticks before the newest, a = the age clipped to
    [0, MAX_AGE_TICKS] (NaN and negative: 0) and to the oldest setpoint held (at most HISTORY are held)."""
    held = noted[-(LAG_TICKS + MAX_AGE_TICKS + 1):][::-1]             # newest first
    nq = len(held[0])
    lo, hi = np.empty(nq), np.empty(nq)
    for j in range(nq):
        x = 0.0 if age is None else float(age[j])
        a = int(min(x, MAX_AGE_TICKS)) if x > 0 else 0
        a = min(a, len(held) - 1)
        col = [h[j] for h in held[a:a + LAG_TICKS + 1]]
        lo[j], hi[j] = min(col), max(col)
    return lo, hi


def test_the_setpoint_window_of_every_joint_matches_the_docstring_for_any_history_and_ages():
    """Seeded scenarios: a reset anywhere, 0 to 3 x HISTORY setpoints (every joint moving its own way), ages equal
    for all joints or mixed, fresh, old, beyond MAX_AGE_TICKS, older than the history, fractional, NaN, negative,
    infinite; the guard's window per joint against the reference above."""
    g, m = _guard()
    rng = np.random.default_rng(11)
    specials = [0.0, 1.0, 2.0, 0.5, LAG_TICKS, MAX_AGE_TICKS, MAX_AGE_TICKS + 3, 1e9, np.inf, -np.inf, -5.0,
                np.nan]
    for scenario in range(300):
        q = rng.normal(size=m.nq)
        g.reset(q, FAR, FAR, -1.0)
        noted = [q.copy()]
        for _ in range(int(rng.integers(0, 3 * (LAG_TICKS + MAX_AGE_TICKS + 1)))):
            q = q + rng.normal(scale=0.01, size=m.nq) * (1 + np.arange(m.nq))
            g.note_setpoint(q)
            noted.append(q.copy())
        kind = scenario % 4
        if kind == 0:
            age = None
        elif kind == 1:                                                # every reading equally old
            age = np.full(m.nq, specials[int(rng.integers(len(specials)))])
        elif kind == 2:                                                # a few different ages
            age = rng.choice(np.array([0.0, 1.0, 3.0, 7.0, MAX_AGE_TICKS]), size=m.nq)
        else:                                                          # anything, per joint
            age = np.array([specials[int(k)] for k in rng.integers(len(specials), size=m.nq)])
        lo, hi = g._setpoint_range(age)
        rlo, rhi = _reference_range(noted, age)
        assert np.array_equal(lo, rlo) and np.array_equal(hi, rhi), (scenario, len(noted), age)
        assert g.history_length == min(len(noted), LAG_TICKS + MAX_AGE_TICKS + 1)


def test_a_reset_alone_is_the_window_whatever_the_age_and_a_reading_off_it_is_a_following_error():
    g, m = _guard()
    j = _flipper(m)
    q0 = np.full(m.nq, 0.5)
    g.reset(q0, FAR, FAR, -1.0)
    for _ in range(SETTLE_TICKS):
        _check(g, q0)
    for age in (None, np.zeros(m.nq), np.full(m.nq, 5.0), np.full(m.nq, 1e9)):
        assert _check_aged(g, q0, age) == ("", set())
        qm = q0.copy()
        qm[j] = 0.0                                                    # where a fresh ring's rows are
        assert _check_aged(g, qm, age)[1] == {"FOLLOWING_ERROR"}
