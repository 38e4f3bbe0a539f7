"""The planner's yes/no clearance checks (compiled kernel and pure-Python fallback) against the exact per-pair
distances: on thousands of seeded configurations, none is called valid that the exact path calls invalid,
and they disagree only within the slack of the threshold; on each robot the suite runs on (``robot``)."""

from __future__ import annotations

import numpy as np
import pytest

from onboard.model.collision_check import (
    SLACK_M,
    CompiledClearanceCheck,
    PythonClearanceCheck,
    motion_fractions,
)
from onboard.model.native.build import load_kernel
from onboard.safety.walls import Walls
from tests.robots import robot_fixtures, robot_safety, start_configuration

model, presets = robot_fixtures()   # each robot's model and presets (the ``robot`` fixture)

THRESHOLD_M, GROUND_M = 0.05, 0.03
GJK_TOL_M = 1e-6


def exact(model, walls, q):
    """(robot distance, ground distance, largest wall excess): the exhaustive oracle."""
    robot, ground = model.min_distance_all(q)
    excess = -np.inf
    if walls is not None:
        model.forward(q)
        excess = float(np.max(walls.excess(walls.positions())))
    return robot.distance_m, ground.distance_m, excess


def seeded_configurations(model, presets, n, seed):
    """Uniform in the limits, plus states bisected onto the clearance boundary (where a check can err)."""
    rng = np.random.default_rng(seed)
    base = start_configuration(presets, model)
    idx = model.planning_q_indices
    qs = []
    for _ in range(n):
        q = base.copy()
        q[idx] = rng.uniform(model.lower[idx], model.upper[idx])
        qs.append(q)
    near = []
    valid = [q for q in qs if min(model.min_distance_all(q)[0].distance_m - THRESHOLD_M,
                                  model.min_distance_all(q)[1].distance_m - GROUND_M) > 0][:40]
    for k, a in enumerate(valid):
        b = qs[(7 * k + 3) % len(qs)]
        lo, hi = 0.0, 1.0
        for _ in range(18):
            mid = 0.5 * (lo + hi)
            r, g = model.min_distance_all(a + mid * (b - a))
            ok = r.distance_m >= THRESHOLD_M and g.distance_m >= GROUND_M
            lo, hi = (mid, hi) if ok else (lo, mid)
        near += [a + lo * (b - a), a + hi * (b - a)]
    return qs + near


def agree_with_exact(model, walls, check, qs):
    check.set_margins(THRESHOLD_M, GROUND_M, 0.0)
    valid_exact = valid_check = 0
    for q in qs:
        d_robot, d_ground, excess = exact(model, walls, q)
        ok_exact = d_robot >= THRESHOLD_M and d_ground >= GROUND_M and excess <= 0.0
        blocker = check.check(q)
        valid_exact += ok_exact
        valid_check += blocker is None
        if blocker is None:
            assert ok_exact, f"called valid, exact: robot {d_robot:.6f} m, ground {d_ground:.6f} m, wall {excess:.6f} m"
        elif ok_exact:
            # refused a valid state: only where it is within the slack of a threshold
            assert (d_robot < THRESHOLD_M + SLACK_M + GJK_TOL_M or d_ground < GROUND_M + SLACK_M + GJK_TOL_M), \
                (blocker, d_robot, d_ground)
    return valid_exact, valid_check


@pytest.fixture(scope="module")
def configurations(model, presets):
    return seeded_configurations(model, presets, 3000, 20261215)


@pytest.fixture(scope="module")
def walls(model):
    return Walls(model, robot_safety(model), 0.005)


needs_kernel = pytest.mark.skipif(load_kernel() is None, reason="no C++ compiler: the compiled check is not built")


@needs_kernel
@pytest.mark.parametrize("with_walls", [False, True])
def test_compiled_check_never_calls_valid_what_the_exact_distances_call_invalid(model, configurations, walls,
                                                                                with_walls):
    w = walls if with_walls else None
    valid_exact, valid_check = agree_with_exact(model, w, CompiledClearanceCheck(model, w), configurations)
    assert valid_exact > (30 if with_walls else 400)   # the set holds many valid states, near-boundary ones too
    assert valid_check > 0.9 * valid_exact


@pytest.mark.parametrize("with_walls", [False, True])
def test_python_fallback_never_calls_valid_what_the_exact_distances_call_invalid(model, configurations, walls,
                                                                                 with_walls):
    w = walls if with_walls else None
    # every configuration, as the compiled check's test (a third of them held 59 valid states on the four-arm
    # robot, too few for the 0.9 ratio: 52; all of them 163 of 178, as the compiled check; about 6 s on Baxter)
    valid_exact, valid_check = agree_with_exact(model, w, PythonClearanceCheck(model, w), configurations)
    assert valid_check > 0.9 * valid_exact


@needs_kernel
def test_compiled_and_python_checks_name_the_same_blocker_kind(model, configurations, walls):
    a, b = CompiledClearanceCheck(model, walls), PythonClearanceCheck(model, walls)
    for c in (a, b):
        c.set_margins(THRESHOLD_M, GROUND_M, 0.0)
    seen = set()
    # the kinds the set holds: a pair, a wall, and the ground where a state is blocked by it alone (Baxter's arms
    # seldom reach the floor under its pedestal: none of these)
    def ground_alone(q) -> bool:
        d_robot, d_ground, excess = exact(model, walls, q)
        return excess <= 0.0 and d_robot >= THRESHOLD_M + SLACK_M and d_ground < GROUND_M

    kinds = {"pair", "wall"} | ({"ground"} if any(map(ground_alone, configurations[:600])) else set())
    for q in configurations[:600]:
        ba, bb = a.check(q), b.check(q)
        assert (ba is None) == (bb is None) or min(exact(model, walls, q)[:2]) < THRESHOLD_M + SLACK_M
        if ba is not None and bb is not None and ba.kind == "wall":
            assert bb.kind == "wall" and ba.first == bb.first   # walls are checked first by both
        if ba is not None:
            seen.add(ba.kind)
    assert seen == kinds


@needs_kernel
def test_motion_check_finds_a_blocked_middle_and_passes_a_clear_segment(model, presets):
    check = CompiledClearanceCheck(model)
    check.set_margins(THRESHOLD_M, GROUND_M)
    base = start_configuration(presets, model)
    free = model.planning_q_indices
    fc = check.for_free_joints(base, free)
    py = PythonClearanceCheck(model)
    py.set_margins(THRESHOLD_M, GROUND_M)
    pc = py.for_free_joints(base, free)
    rng = np.random.default_rng(5)
    blocked = clear = 0
    # segments of up to 1 rad a joint; then, where those are seldom blocked (Baxter: 1 of 60, its arms far
    # apart), segments between two independent random states (3 of 43 blocked)
    for k in range(9000):
        a = rng.uniform(model.lower[free], model.upper[free])
        b = (a + rng.uniform(-1.0, 1.0, size=len(free)) if k < 3000
             else rng.uniform(model.lower[free], model.upper[free]))
        if not (fc(a) and fc(b)):
            continue
        ok = fc.motion_ok(a, b, 0.02)
        assert ok == pc.motion_ok(a, b, 0.02)
        if not ok:
            blocked += 1
        else:
            clear += 1
            for s in np.linspace(0, 1, 41):   # an independent look at the segment, exact distances
                r, g = model.min_distance_all(fc.full(a + s * (b - a)))
                assert r.distance_m >= THRESHOLD_M - 0.01 and g.distance_m >= GROUND_M - 0.01
        if blocked >= 5 and clear >= 5:
            break
    assert blocked >= 5 and clear >= 5


def test_motion_fractions_cover_every_step_once_coarse_first():
    f = motion_fractions(1.0, 0.1)
    assert sorted(f.tolist()) == pytest.approx([k / 10 for k in range(1, 10)])
    assert f[:2].tolist() == pytest.approx([0.8, 0.4])   # strides 8, 4, 2, 1 of the 10 parts
