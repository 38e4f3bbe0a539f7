"""measured.py stage alone (docs/notes/mutation.md): the lever arms against their definition, and MeasuredGuard
against the contract of its module docstring (floors and the wall ceiling at the limits or where a seed found the
robot, following the measurement back; the lag window of LAG_TICKS + 1 setpoints; SETTLE_TICKS after a reset;
the exact reasons). Fast, no supervisor loop: the supervisor's own tests cover the wiring.

Every test whose subject is generic runs on each robot the suite runs on (the ``robot`` fixture, issue 15), its
expected values computed from that robot's own description (its arms, grippers, tool frames, flippers, the URDF's
joint types and ``<mimic>`` elements); our robot's exact strings are kept beside the generic checks. The flippers
exist on ours only: their test skips the others."""

from __future__ import annotations

import dataclasses
import math
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from onboard.model.robot_model import ARMS, FLIPPER_JOINTS, GRIPPER_JOINTS, URDF_PATH, containing_cylinder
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
from tests.robots import ROBOTS, load_robot, robot_safety, start_configuration

FAR = 10.0          # a distance no limit comes near


def _codes(st: SupervisorStatus) -> set[str]:
    return {str(c) for c in st.codes}


def _ours(m) -> bool:
    """Our robot (models/dualarm/dualarm.urdf): the one the exact strings were written for."""
    return m.urdf_path == URDF_PATH


def _robot_name(m) -> str:
    return next(n for n in ROBOTS if load_robot(n)[0] is m)


def _urdf_joints(m) -> dict[str, ET.Element]:
    """The robot's own <joint> elements (not a <transmission>'s), by name."""
    return {j.get("name"): j for j in ET.parse(m.urdf_path).getroot().findall("joint")}


def _prismatic(m) -> list[int]:
    """The joints the URDF says are prismatic (metres), q indices."""
    urdf = _urdf_joints(m)
    return sorted(m.q_index(n) for n in m.joint_names if urdf[n].get("type") == "prismatic")


def _mimic(m) -> dict[int, int]:
    """follower -> lead (q indices) of each URDF <mimic> joint of the model: a finger without a drive of its own."""
    urdf = _urdf_joints(m)
    return {m.q_index(n): m.q_index(urdf[n].find("mimic").get("joint")) for n in m.joint_names
            if urdf[n].find("mimic") is not None}


def _arm_chain(m, arm: str) -> list[int]:
    """The joints whose errors add up on one arm, from the description: its joints, then its gripper's."""
    a = m.description.arm(arm)
    return [m.q_index(j) for j in a.joints] + ([m.q_index(a.gripper_joint)] if a.gripper_joint else [])


def _subjects(m) -> list[int]:
    """One joint of each kind the robot has, for the tests of the window and the ages: its first flipper (ours),
    the middle joint of its last arm and that arm's gripper."""
    last = m.description.arms[-1]
    out = [m.q_index(f) for f in m.description.flippers[:1]]
    out.append(m.q_index(last.joints[len(last.joints) // 2]))
    if last.gripper_joint:
        out.append(m.q_index(last.gripper_joint))
    return out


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


def test_lever_arms_are_the_chain_lengths_plus_the_geometry_reach(robot):
    """On each robot; the joints weighing one metre per metre are the URDF's prismatic ones (ours and the
    quadarm's grippers; Baxter's two fingers of each gripper, the mimic one too)."""
    m, _ = robot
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
    prismatic = _prismatic(m)
    if _ours(m):
        assert prismatic == sorted(m.q_index(GRIPPER_JOINTS[a]) for a in ARMS)
    assert {m.q_index(a.gripper_joint) for a in m.description.arms if a.gripper_joint} <= set(prismatic)
    others = [i for i in range(m.nq) if i not in prismatic]
    assert prismatic and np.all(w[prismatic] == 1.0)    # prismatic: one metre per metre
    assert np.array_equal(w[others], np.maximum(L[others], 1e-3))
    cfg = dataclasses.replace(robot_safety(m), measured_distance_tolerance_m=0.004)
    assert np.array_equal(following_error_bounds(m, cfg), 0.004 / w)


def _guard(robot=None, **over) -> tuple[MeasuredGuard, object]:
    """A guard of ``robot`` (its own safety configuration; ours without), ``over`` replaced."""
    m = model_and_presets()[0] if robot is None else robot[0]
    base = SafetyConfig() if robot is None else robot_safety(m)
    return MeasuredGuard(m, dataclasses.replace(base, **over)), m


def _check(g, q, robot=FAR, ground=FAR, excess=-1.0, pair="a|b", frame=None):
    """One check; ``frame`` (the walled frame) by default the first arm's tool frame."""
    st = SupervisorStatus()
    frame = frame or g.model.description.arms[0].tool_frame
    why = g.check(np.asarray(q, dtype=float), robot, ground, pair, excess, frame, st)
    return why, _codes(st)


def test_a_fresh_guard_uses_the_configured_limits_inclusive(robot):
    g, m = _guard(robot)
    c = g.cfg
    r_lim, g_lim, w_lim = c.d0_m - c.measured_distance_tolerance_m, \
        c.ground_d0_m - c.measured_distance_tolerance_m, c.measured_wall_tolerance_m
    assert g.limits() == (r_lim, g_lim, w_lim)
    q = np.zeros(m.nq)
    g.note_setpoint(q)                                  # a fresh guard records setpoints too
    assert _check(g, q, robot=r_lim, ground=g_lim, excess=w_lim) == ("", set())      # at the limits: fine
    why, codes = _check(g, q, robot=r_lim - 1e-4)
    assert codes == {"MEASURED_TOO_CLOSE"} and why.startswith("measured distance ")
    why, codes = _check(g, q, ground=g_lim - 1e-4)
    assert codes == {"MEASURED_TOO_CLOSE"} and why.startswith("measured ground distance ")
    for arm in m.arms:                                  # each arm's walled tool frame, named as the caller gives it
        frame = m.description.arm(arm).tool_frame
        assert m.arm_of_frame(frame) == arm
        why, codes = _check(g, q, excess=w_lim + 1e-4, frame=frame)
        assert codes == {"MEASURED_OUTSIDE_WALL"} and why.startswith(f"measured {frame} "), why
    if _ours(m):
        why, codes = _check(g, q, excess=w_lim + 1e-4)
        assert codes == {"MEASURED_OUTSIDE_WALL"} and why.startswith("measured long_arm_tool ")
    # between the limit and d0 (not below d0 + tol, not below d0 alone)
    assert _check(g, q, robot=c.d0_m - 0.5 * c.measured_distance_tolerance_m) == ("", set())
    assert _check(g, q, ground=c.ground_d0_m - 0.5 * c.measured_distance_tolerance_m) == ("", set())


def test_every_reason_at_once_with_its_numbers(robot):
    # large limits (the guard does not validate the configuration) so that a wrong unit factor shows in .1f
    g, m = _guard(robot, d0_m=0.5, ground_d0_m=0.4, measured_distance_tolerance_m=0.01,
                  measured_wall_tolerance_m=0.2)
    first, last = m.description.arms[0], m.description.arms[-1]
    pair, frame = f"{first.tool_frame}|{last.tool_frame}", last.tool_frame     # the robot's own names
    why, codes = _check(g, np.zeros(m.nq), robot=0.3, ground=0.25, excess=0.35, pair=pair, frame=frame)
    assert codes == {"MEASURED_TOO_CLOSE", "MEASURED_OUTSIDE_WALL"}
    assert why == (f"measured distance 300.0 mm ({pair}) below 490.0 mm; "
                   "measured ground distance 250.0 mm below 390.0 mm; "
                   f"measured {frame} 350.0 mm outside its wall")
    if _ours(m):
        why, _ = _check(g, np.zeros(m.nq), robot=0.3, ground=0.25, excess=0.35, pair="x_link|y_link",
                        frame="short_arm_tool")
        assert why == ("measured distance 300.0 mm (x_link|y_link) below 490.0 mm; "
                       "measured ground distance 250.0 mm below 390.0 mm; "
                       "measured short_arm_tool 350.0 mm outside its wall")


def test_after_a_reset_from_beyond_the_limits_only_getting_worse_trips_and_the_floors_follow_back(robot):
    g, m = _guard(robot)
    r_lim, g_lim, w_lim = g.limits()
    # the numbers below need the robot's limits beyond the seeded state and the backed-away one
    assert r_lim >= 0.020 and g_lim >= 0.015 and w_lim <= 0.012, g.limits()
    frame = m.description.arms[0].tool_frame            # the default of _check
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
    assert codes == {"MEASURED_OUTSIDE_WALL"} and why == f"measured {frame} 31.5 mm outside its wall"
    if _ours(m):
        assert why == "measured long_arm_tool 31.5 mm outside its wall"
    # backing away: the floors rise with the measurement (to the limits at most), the ceiling comes down
    assert _check(g, q, robot=0.020, ground=0.015, excess=0.012) == ("", set())
    why, codes = _check(g, q, robot=0.020 - 1.5 * SLACK_M, ground=0.015 - 1.5 * SLACK_M,
                        excess=0.012 + 1.5 * SLACK_M)
    assert why == ("measured distance 18.5 mm (a|b) below 19.0 mm; measured ground distance 13.5 mm below "
                   f"14.0 mm; measured {frame} 13.5 mm outside its wall")
    assert _check(g, q, robot=FAR, ground=FAR, excess=-1.0) == ("", set())     # clear: the plain limits again
    assert _check(g, q, robot=r_lim, ground=g_lim, excess=w_lim) == ("", set())
    assert _check(g, q, robot=r_lim - 1e-4)[1] == {"MEASURED_TOO_CLOSE"}
    assert _check(g, q, ground=g_lim - 1e-4)[1] == {"MEASURED_TOO_CLOSE"}
    assert _check(g, q, excess=w_lim + 1e-4)[1] == {"MEASURED_OUTSIDE_WALL"}


def test_a_reset_from_a_fine_state_keeps_the_plain_limits(robot):
    g, m = _guard(robot)
    r_lim, g_lim, w_lim = g.limits()
    q = np.zeros(m.nq)
    g.reset(q, FAR, FAR, -1.0)
    assert _check(g, q, robot=r_lim, ground=g_lim, excess=w_lim) == ("", set())
    assert _check(g, q, robot=r_lim - 1e-4)[1] == {"MEASURED_TOO_CLOSE"}
    assert _check(g, q, ground=g_lim - 1e-4)[1] == {"MEASURED_TOO_CLOSE"}
    assert _check(g, q, excess=w_lim + 1e-4)[1] == {"MEASURED_OUTSIDE_WALL"}


def test_the_following_error_check_waits_settle_ticks_after_each_reset(robot):
    m = robot[0]
    for j in _subjects(m):
        g, _ = _guard(robot)
        q0 = np.zeros(m.nq)
        far = q0.copy()
        far[j] = 0.5                                    # 0.5 rad (m) off: far beyond the bound
        assert far[j] > 10.0 * g.bounds[j]
        for _ in range(2):                              # after the first reset and after a second one
            g.reset(q0, FAR, FAR, -1.0)
            for _ in range(SETTLE_TICKS):
                assert _check(g, far) == ("", set())
            why, codes = _check(g, far)
            assert codes == {"FOLLOWING_ERROR"} and f"(most: {m.joint_names[j]} " in why, why
        g2, _ = _guard(robot)                           # a fresh guard waits too, and has no setpoints yet
        for _ in range(SETTLE_TICKS + 3):
            assert _check(g2, far) == ("", set())
        g3, _ = _guard(robot)                           # a fresh guard given setpoints (no reset) waits as long
        g3.note_setpoint(q0)
        for _ in range(SETTLE_TICKS):
            assert _check(g3, far) == ("", set())
        assert _check(g3, far)[1] == {"FOLLOWING_ERROR"}


def _settled(g, q0):
    g.reset(q0, FAR, FAR, -1.0)
    for _ in range(SETTLE_TICKS):
        _check(g, q0)


def test_a_following_error_is_the_error_beyond_the_last_setpoints_range_weighted_by_the_lever_arm(robot):
    """Every joint of every arm, its gripper's too (ours: the exact reason for long_arm_elbow)."""
    m = robot[0]
    w = displacement_weights(m)
    for arm in m.arms:
        for j in _arm_chain(m, arm):
            g, _ = _guard(robot)
            tol = g.cfg.measured_distance_tolerance_m
            name = m.joint_names[j]
            q0 = np.zeros(m.nq)
            _settled(g, q0)
            step = 0.5 * tol / w[j]                     # half the budget per setpoint step
            n = LAG_TICKS + 6
            for k in range(1, n + 1):
                qk = q0.copy()
                qk[j] = k * step
                g.note_setpoint(qk)
            # the window holds the last LAG_TICKS + 1 setpoints: k = n - LAG_TICKS .. n
            lo, hi = (n - LAG_TICKS) * step, n * step
            for v in (lo, hi, 0.5 * (lo + hi), lo - 1.9 * step, hi + 1.9 * step):   # within, or < the budget
                qm = q0.copy()
                qm[j] = v
                assert _check(g, qm) == ("", set()), (name, v)
            qm = q0.copy()
            qm[j] = lo - 2.4 * step                     # 1.2 x the budget below the window
            why, codes = _check(g, qm)
            assert codes == {"FOLLOWING_ERROR"}, name
            err = 2.4 * step
            assert why.startswith("following error moves ") and why.endswith(
                f" by up to {err * w[j] * 1e3:.1f} mm (most: {name} {err:.4f})"), why
            if _ours(m) and name == "long_arm_elbow":
                assert why == (f"following error moves long_arm by up to {err * w[j] * 1e3:.1f} mm "
                               f"(most: long_arm_elbow {err:.4f})")
            qm[j] = hi + 2.4 * step
            assert _check(g, qm)[1] == {"FOLLOWING_ERROR"}, name
            # a window one setpoint too short or too long moves lo by one step: 1.0 and 3.0 steps below lo tell
            qm[j] = lo - 1.0 * step + 1e-12
            assert _check(g, qm) == ("", set()), name


def test_the_lag_window_is_exactly_lag_ticks_plus_one_setpoints(robot):
    m = robot[0]
    w = displacement_weights(m)
    for j in _subjects(m):
        g, _ = _guard(robot)
        tol = g.cfg.measured_distance_tolerance_m
        q0 = np.zeros(m.nq)
        _settled(g, q0)
        step = 4.0 * tol / w[j]                         # each step alone is 4 x the budget
        n = LAG_TICKS + 10
        for k in range(1, n + 1):
            qk = q0.copy()
            qk[j] = k * step
            g.note_setpoint(qk)
        oldest = n - LAG_TICKS                          # the oldest setpoint still in the window
        qm = q0.copy()
        qm[j] = oldest * step
        assert _check(g, qm) == ("", set()), j
        qm[j] = (oldest - 1) * step                     # the one before it has left the window
        assert _check(g, qm)[1] == {"FOLLOWING_ERROR"}, j
        qm[j] = 0.0                                     # the reset's setpoint has left it too
        assert _check(g, qm)[1] == {"FOLLOWING_ERROR"}, j


def test_errors_add_up_along_an_arm_with_its_gripper_and_the_first_chain_over_budget_is_named(robot):
    """Each arm of the description with its gripper is one chain; two arms' errors do not add up; with every arm
    over budget the first arm's chain (the description's order) is the one reported, once."""
    g, m = _guard(robot)
    w = displacement_weights(m)
    tol = g.cfg.measured_distance_tolerance_m
    q0 = np.zeros(m.nq)
    _settled(g, q0)
    g.note_setpoint(q0)
    desc = m.description
    assert all(a.gripper_joint for a in desc.arms)      # every arm of the three robots has one
    for a in desc.arms:
        arm = [m.q_index(j) for j in a.joints]
        grip = m.q_index(a.gripper_joint)
        qm = q0.copy()
        shares = [0.2, 0.25, 0.3]                       # 0.75 of the budget on three arm joints ...
        for i, s in zip(arm[:3], shares, strict=True):
            qm[i] = s * tol / w[i]
        assert _check(g, qm) == ("", set()), a.name
        qm[grip] = -0.35 * tol / w[grip]                # ... + 0.35 on the gripper (below the window): 1.1
        why, codes = _check(g, qm)
        assert codes == {"FOLLOWING_ERROR"}, a.name
        err = np.abs(qm)
        total = float(np.sum(err[arm + [grip]] * w[arm + [grip]]))
        assert why.startswith("following error moves ") and why.endswith(
            f" by up to {total * 1e3:.1f} mm (most: {a.gripper_joint} {err[grip]:.4f})"), why
        if _ours(m) and a.name == "short_arm":
            assert why == (f"following error moves short_arm by up to {total * 1e3:.1f} mm "
                           f"(most: short_arm_gripper {err[grip]:.4f})")
    # the joint named is the one moving the arm most (error x lever arm), not the largest error: 0.7 of the
    # budget on the base joint (long lever, small angle), 0.5 on the tip joint (short lever, larger angle)
    for a in desc.arms:
        base, tip = m.q_index(a.joints[0]), m.q_index(a.joints[-1])
        qm = q0.copy()
        qm[base], qm[tip] = 0.7 * tol / w[base], 0.5 * tol / w[tip]
        assert qm[base] < qm[tip], a.name
        why, codes = _check(g, qm)
        assert codes == {"FOLLOWING_ERROR"} and why.endswith(
            f" by up to {1.2 * tol * 1e3:.1f} mm (most: {a.joints[0]} {qm[base]:.4f})"), why
    # two arms' errors do not add up: 0.6 of the budget on the first arm's base joint, 0.6 on the last arm's tip
    first, last = m.arm_q_indices[m.arms[0]], m.arm_q_indices[m.arms[-1]]
    q2 = q0.copy()
    q2[first[0]] = 0.6 * tol / w[first[0]]
    q2[last[-1]] = 0.6 * tol / w[last[-1]]
    assert _check(g, q2) == ("", set())
    # every arm over budget: the first chain over it is named, once
    qa = q0.copy()
    for arm in m.arms:
        j = m.arm_q_indices[arm][-1]
        qa[j] = (3.0 if arm == m.arms[0] else 2.0) * tol / w[j]
    why, codes = _check(g, qa)
    assert codes == {"FOLLOWING_ERROR"} and why.count("following error") == 1
    assert f"(most: {desc.arms[0].joints[-1]} " in why, why
    # each arm alone: its chain
    for a in desc.arms:
        ql = q0.copy()
        j = m.q_index(a.joints[-1])
        ql[j] = 2.0 * tol / w[j]
        why, codes = _check(g, ql)
        assert codes == {"FOLLOWING_ERROR"} and why.endswith(
            f" by up to {2.0 * tol * 1e3:.1f} mm (most: {a.joints[-1]} {ql[j]:.4f})"), why
        if _ours(m) and a.name == "long_arm":
            assert why.startswith("following error moves long_arm by up to ")


def test_a_following_error_names_the_arm_whose_chain_is_over_budget(robot):
    """The reason names the body the error moves: for an arm's chain (its joints and its gripper) the arm."""
    m = robot[0]
    g, _ = _guard(robot)
    w = displacement_weights(m)
    tol = g.cfg.measured_distance_tolerance_m
    q0 = np.zeros(m.nq)
    _settled(g, q0)
    wrong = {}
    for arm in m.arms:
        for j in _arm_chain(m, arm):
            qm = q0.copy()
            qm[j] = 2.0 * tol / w[j]
            why, codes = _check(g, qm)
            assert codes == {"FOLLOWING_ERROR"}, m.joint_names[j]
            if not why.startswith(f"following error moves {arm} by up to "):
                wrong[m.joint_names[j]] = why
    assert not wrong, wrong


def test_each_flipper_is_a_chain_of_its_own_and_the_first_over_budget_is_named(robot):
    m = robot[0]
    if not m.description.flippers:
        pytest.skip(f"{_robot_name(m)} has no flippers ([robot].flippers is empty)")
    g, _ = _guard(robot)
    w = displacement_weights(m)
    tol = g.cfg.measured_distance_tolerance_m
    q0 = np.zeros(m.nq)
    _settled(g, q0)
    flippers = [m.q_index(f) for f in m.description.flippers]
    # a flipper's error adds neither to an arm's nor to another flipper's: 0.6 of the budget on each
    qs = q0.copy()
    for j in [*flippers, m.arm_q_indices[m.arms[0]][0]]:
        qs[j] = 0.6 * tol / w[j]
    assert _check(g, qs) == ("", set())
    # every flipper over budget: the first chain over it is named, once
    qf = q0.copy()
    for j in flippers:
        qf[j] = 3.0 * tol / w[j]
    why, codes = _check(g, qf)
    assert codes == {"FOLLOWING_ERROR"} and why.count("following error") == 1
    assert f"(most: {m.description.flippers[0]} " in why, why
    if _ours(m):
        assert tuple(m.description.flippers) == FLIPPER_JOINTS
        assert why.startswith("following error moves front_flipper by up to ") and "(most: front_flipper " in why


def test_a_mimic_finger_adds_nothing_to_its_arm_and_its_lead_counts_once(robot):
    """Baxter's second finger of each gripper mimics the first (URDF <mimic>; it has no drive: its reading is
    where its lead puts it). The lead's error counts once, in its arm's chain, at one metre per metre (the two
    fingers move opposite ways, each point of a finger by the lead's error alone); the follower's reading adds
    nothing, so that a gripper's error counted through both fingers does not use twice its budget."""
    m, p = robot
    mimic = _mimic(m)
    if not mimic:
        pytest.skip(f"{_robot_name(m)} has no <mimic> joint (each gripper is one driven joint)")
    g, _ = _guard(robot)
    w = displacement_weights(m)
    tol = g.cfg.measured_distance_tolerance_m
    q0 = start_configuration(p, m)
    assert np.array_equal(m.apply_mimic(q0.copy()), q0)
    _settled(g, q0)
    grippers = {m.q_index(a.gripper_joint): a for a in m.description.arms if a.gripper_joint}
    for f, lead in mimic.items():
        assert lead in grippers, m.joint_names[f]      # Baxter's: the driven finger is its arm's gripper
        arm = grippers[lead]
        assert w[f] == w[lead] == 1.0
        qm = q0.copy()
        qm[f] += 0.5                                    # the follower alone far off: not a drive's error
        assert _check(g, qm) == ("", set()), m.joint_names[f]
        qm = q0.copy()
        qm[lead] += 0.6 * tol                           # both fingers off as the mimic puts them: 0.6, once
        m.apply_mimic(qm)
        assert qm[f] != q0[f]
        assert _check(g, qm) == ("", set()), m.joint_names[f]
        qm[lead] = q0[lead] + 1.2 * tol                 # 1.2 on the lead: over, named by it
        m.apply_mimic(qm)
        why, codes = _check(g, qm)
        assert codes == {"FOLLOWING_ERROR"} and why.endswith(
            f" by up to {1.2 * tol * 1e3:.1f} mm (most: {arm.gripper_joint} {1.2 * tol:.4f})"), why
        qm = q0.copy()                                  # 0.5 on an arm joint + 0.6 on the lead: over, its arm's
        j = m.q_index(arm.joints[0])
        qm[j] += 0.5 * tol / w[j]
        qm[lead] += 0.6 * tol
        m.apply_mimic(qm)
        why, codes = _check(g, qm)
        assert codes == {"FOLLOWING_ERROR"} and f"(most: {arm.gripper_joint} " in why, why


def test_a_joint_of_no_arm_held_by_its_drive_is_guarded_too(robot):
    """FOLLOWING_ERROR is about "the measured joints" (measured.py's docstring): a driven joint of no arm, no
    gripper and no flipper (Baxter's head_pan: held where the service started it, its drive reporting) is one
    too, alone on its chain. A mimic follower is not (it has no drive)."""
    m = robot[0]
    desc = m.description
    covered = {i for a in m.arms for i in _arm_chain(m, a)} | {m.q_index(f) for f in desc.flippers}
    held = [i for i in range(m.nq) if i not in covered and i not in _mimic(m)]
    if not held:
        pytest.skip(f"every joint of {_robot_name(m)} is an arm's, a gripper's, a flipper's or a mimic finger")
    g, _ = _guard(robot)
    w = displacement_weights(m)
    tol = g.cfg.measured_distance_tolerance_m
    q0 = np.zeros(m.nq)
    _settled(g, q0)
    unguarded = []
    for j in held:
        qm = q0.copy()
        qm[j] = 2.0 * tol / w[j]                        # twice the budget
        why, codes = _check(g, qm)
        if codes != {"FOLLOWING_ERROR"} or f"(most: {m.joint_names[j]} " not in why:
            unguarded.append(m.joint_names[j])
    assert not unguarded, unguarded


def test_a_following_error_of_exactly_the_budget_is_allowed(robot):
    m = robot[0]
    w = displacement_weights(m)
    e = 0.003
    for j in _subjects(m):
        g, _ = _guard(robot, measured_distance_tolerance_m=float(e * w[j]))   # the budget is exactly e * L_j
        q0 = np.zeros(m.nq)
        _settled(g, q0)
        qm = q0.copy()
        qm[j] = e
        assert _check(g, qm) == ("", set()), j
        qm[j] = e * (1 + 1e-9)
        assert _check(g, qm)[1] == {"FOLLOWING_ERROR"}, j
        qm[j] = -e                                      # below the window alike
        assert _check(g, qm) == ("", set()), j
        qm[j] = -e * (1 + 1e-9)
        assert _check(g, qm)[1] == {"FOLLOWING_ERROR"}, j


@pytest.mark.parametrize("off", [1e-4, 1e-3])
def test_the_reason_for_a_following_error_is_a_string_even_for_tiny_excess(off, robot):
    m = robot[0]
    w = displacement_weights(m)
    for j in _subjects(m):
        g, _ = _guard(robot)
        q0 = np.zeros(m.nq)
        _settled(g, q0)
        qm = q0.copy()
        qm[j] = g.cfg.measured_distance_tolerance_m / w[j] + off
        why, codes = _check(g, qm)
        assert isinstance(why, str) and why and codes == {"FOLLOWING_ERROR"}, j


def test_the_guard_publishes_the_drives_following_error_windows(robot):
    g, m = _guard(robot, measured_distance_tolerance_m=0.003)
    assert np.array_equal(g.bounds, following_error_bounds(m, g.cfg))
    assert np.array_equal(g.weights, displacement_weights(m))


def test_each_joint_is_measured_against_its_own_setpoint_range(robot):
    """The window is per joint: a joint above its own setpoints is off even when another joint's setpoints went
    higher (and below its own even when another's went lower)."""
    m = robot[0]
    w = displacement_weights(m)
    first, last = m.arm_q_indices[m.arms[0]], m.arm_q_indices[m.arms[-1]]
    cases = [(int(first[1]), int(first[2]), int(last[-1]))]   # (goes higher, goes lower, measured off)
    if _ours(m):
        cases.append((m.q_index("long_arm_shoulder"), m.q_index("long_arm_elbow"), m.q_index(FLIPPER_JOINTS[0])))
    for a, c, b in cases:
        g, _ = _guard(robot)
        tol = g.cfg.measured_distance_tolerance_m
        q0 = np.zeros(m.nq)
        _settled(g, q0)
        q1 = q0.copy()
        q1[a], q1[c] = 0.5, -0.5
        g.note_setpoint(q1)
        for sign in (1.0, -1.0):
            qm = q1.copy()
            qm[b] = sign * 2.0 * tol / w[b]
            assert abs(qm[b]) < 0.5
            why, codes = _check(g, qm)
            assert codes == {"FOLLOWING_ERROR"} and f"(most: {m.joint_names[b]} " in why, why


def test_the_following_error_reason_gives_the_displacement_in_mm(robot):
    m = robot[0]
    w = displacement_weights(m)
    for j in _subjects(m):
        g, _ = _guard(robot, measured_distance_tolerance_m=0.3)
        q0 = np.zeros(m.nq)
        _settled(g, q0)
        qm = q0.copy()
        qm[j] = 0.45 / w[j]                             # 450 mm at the lever arm
        why, codes = _check(g, qm)
        assert codes == {"FOLLOWING_ERROR"}
        assert why.startswith("following error moves ") and why.endswith(
            f" by up to 450.0 mm (most: {m.joint_names[j]} {qm[j]:.4f})"), why
        if _ours(m) and m.joint_names[j] == "front_flipper":
            assert why == f"following error moves front_flipper by up to 450.0 mm (most: front_flipper {qm[j]:.4f})"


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
    why = g.check(np.asarray(q, dtype=float), FAR, FAR, "a|b", -1.0, g.model.description.arms[0].tool_frame, st,
                  age)
    return why, _codes(st)


def test_an_old_reading_is_judged_against_the_setpoints_of_its_time_window_moved_back_by_its_age(robot):
    """A drive whose TPDOs stopped arriving for a ticks still reads where it was a ticks ago: the window of the
    LAG_TICKS + 1 setpoints it can have followed ends a ticks back (a stale reading on a moving joint is not a
    divergence); the joints of fresh drives keep the plain window in the same check."""
    m = robot[0]
    w = displacement_weights(m)
    for j in _subjects(m):
        g, _ = _guard(robot)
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
                assert _check_aged(g, qm, age) == ("", set()), (j, a, v)
            qm[j] = (oldest - 1) * step                           # older than its window
            assert _check_aged(g, qm, age)[1] == {"FOLLOWING_ERROR"}, (j, a)
            if a:
                qm[j] = (newest + 1) * step                       # a setpoint sent after the reading was taken
                assert _check_aged(g, qm, age)[1] == {"FOLLOWING_ERROR"}, (j, a)
                qm[j] = oldest * step                             # the same reading, said to be fresh
                assert _check_aged(g, qm, np.zeros(m.nq))[1] == {"FOLLOWING_ERROR"}, (j, a)
                assert _check(g, qm)[1] == {"FOLLOWING_ERROR"}, (j, a)  # no ages given: all fresh


def test_the_window_moves_back_at_most_max_age_ticks_and_bad_ages_count_as_fresh(robot):
    m = robot[0]
    w = displacement_weights(m)
    for j in _subjects(m):
        g, _ = _guard(robot)
        step = 4.0 * g.cfg.measured_distance_tolerance_m / w[j]
        n = LAG_TICKS + MAX_AGE_TICKS + 30
        q0 = _ramp(g, m, j, step, n)
        qm = q0.copy()
        qm[j] = (n - MAX_AGE_TICKS - LAG_TICKS) * step             # the oldest setpoint the clipped window holds
        for a in (MAX_AGE_TICKS, MAX_AGE_TICKS + 1, 1e9, np.inf):
            age = np.zeros(m.nq)
            age[j] = a
            assert _check_aged(g, qm, age) == ("", set()), (j, a)
            qn = q0.copy()
            qn[j] = (n - MAX_AGE_TICKS) * step                     # ... and its newest
            assert _check_aged(g, qn, age) == ("", set()), (j, a)
            qn[j] += step                                          # sent after even the oldest reading's time
            assert _check_aged(g, qn, age)[1] == {"FOLLOWING_ERROR"}, (j, a)
            qm2 = qm.copy()
            qm2[j] -= step                                         # one older: out of even the oldest window
            assert _check_aged(g, qm2, age)[1] == {"FOLLOWING_ERROR"}, (j, a)
        for bad in (np.nan, -5.0, -np.inf):                        # no age to go by: the plain (fresh) window
            age = np.zeros(m.nq)
            age[j] = bad
            assert _check_aged(g, qm, age)[1] == {"FOLLOWING_ERROR"}, (j, bad)
            qm3 = q0.copy()
            qm3[j] = (n - LAG_TICKS) * step
            assert _check_aged(g, qm3, age) == ("", set()), (j, bad)


def test_the_history_keeps_the_setpoints_the_oldest_window_needs_and_no_more(robot):
    g, m = _guard(robot)
    j = _subjects(m)[0]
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


def test_the_setpoint_window_of_every_joint_matches_the_docstring_for_any_history_and_ages(robot):
    """Seeded scenarios: a reset anywhere, 0 to 3 x HISTORY setpoints (every joint moving its own way), ages equal
    for all joints or mixed, fresh, old, beyond MAX_AGE_TICKS, older than the history, fractional, NaN, negative,
    infinite; the guard's window per joint against the reference above."""
    g, m = _guard(robot)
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


def test_a_reset_alone_is_the_window_whatever_the_age_and_a_reading_off_it_is_a_following_error(robot):
    m = robot[0]
    for j in _subjects(m):
        g, _ = _guard(robot)
        q0 = np.full(m.nq, 0.5)
        g.reset(q0, FAR, FAR, -1.0)
        for _ in range(SETTLE_TICKS):
            _check(g, q0)
        for age in (None, np.zeros(m.nq), np.full(m.nq, 5.0), np.full(m.nq, 1e9)):
            assert _check_aged(g, q0, age) == ("", set()), j
            qm = q0.copy()
            qm[j] = 0.0                                                # where a fresh ring's rows are
            assert _check_aged(g, qm, age)[1] == {"FOLLOWING_ERROR"}, j


def test_an_arm_without_a_gripper_is_a_chain_of_its_arm_joints_alone():
    """A description may give an arm no gripper: its chain is its arm joints (integer indices: the empty
    gripper list made the chain a float array and ``check`` raised IndexError once the settle period was
    over), and a joint it leaves out (here the four-arm robot's front jaw, now of no arm) is guarded alone."""
    from onboard.model.robot_model import RobotModel
    from tests.robots import load_robot

    m0, _ = load_robot("quadarm")
    d = m0.description
    desc = dataclasses.replace(d, arms=(dataclasses.replace(d.arms[0], gripper_joint=None), *d.arms[1:]))
    m = RobotModel(m0.urdf_path, m0.srdf_path, description=desc)
    g = MeasuredGuard(m, robot_safety(m0))
    tol = g.cfg.measured_distance_tolerance_m
    w = displacement_weights(m)
    q0 = np.zeros(m.nq)
    _settled(g, q0)
    assert _check(g, q0) == ("", set())
    for joint, chain in ((d.arms[0].joints[-1], "front_arm"), (d.arms[0].gripper_joint, d.arms[0].gripper_joint)):
        j = m.q_index(joint)
        qm = q0.copy()
        qm[j] = 2.0 * tol / w[j]
        why, codes = _check(g, qm)
        assert codes == {"FOLLOWING_ERROR"} and why.startswith(f"following error moves {chain} by up to "), why
