"""self_collision.py stage alone (docs/notes/mutation.md): the measure (every pair within the watch distance, each
arm's closest robot and ground pair) against an exhaustive evaluation of every pair, is_safe's rule, the gradient
of penetrating pairs and of pairs whose two bodies move, and constraints() against the module docstring's formula
on seeded configurations and configurations of d0 / threshold that put the pairs in every regime. The
supervisor's final exact check hides a wrong collision stage (it brakes or holds instead), so the stage is
checked by itself."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pinocchio as pin
import pytest

from onboard.model.robot_model import ARMS, DistanceResult
from onboard.safety.config import SafetyConfig
from onboard.safety.self_collision import BUFFER_M, RESTORE_BELOW_D0_M, CollisionMeasure, SelfCollision
from onboard.safety.status import SupervisorStatus
from tests._loop_helpers import model_and_presets

DT = 0.005


def _codes(st: SupervisorStatus) -> set[str]:
    return {str(c) for c in st.codes}


def _configs(n: int, seed: int) -> list[np.ndarray]:
    m, p = model_and_presets()
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n):
        q = p.configuration(("folded", "extended")[k % 2], ("folded", "extended")[(k // 2) % 2])
        q = q + rng.normal(0.0, 0.25, m.nq)
        out.append(np.minimum(np.maximum(q, m.lower + 0.02), m.upper - 0.02))
    return out


def _robot_configs(robot, n: int, seed: int) -> list[np.ndarray]:
    """Seeded configurations of ``robot`` around its preset combinations (ours: :func:`_configs`, as before),
    within the joint limits, mimic joints where their lead puts them."""
    m, p = robot
    if m.urdf_path == model_and_presets()[0].urdf_path:
        return _configs(n, seed)
    from tests.robots import preset_combinations

    combos = preset_combinations(m, p)
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n):
        q = combos[k % len(combos)] + rng.normal(0.0, 0.25, m.nq)
        out.append(m.apply_mimic(np.minimum(np.maximum(q, m.lower), m.upper)))
    return out


def _safety_of(robot) -> SafetyConfig:
    from tests.robots import robot_safety

    return robot_safety(robot[0]) if robot[0].urdf_path != model_and_presets()[0].urdf_path else SafetyConfig()


def _every_pair(m, q, arm, ground):
    m.min_distance(q, arm, ground=ground)
    pairs = m.group_ground_pairs[arm] if ground else m.robot_pairs[arm]
    return m.last_pair_results(arm, list(pairs), ground=ground)


def _pair_tol(m, k: int) -> float:
    """How closely two evaluations of pair ``k`` agree: primitives 1e-9 m; a convex part (a mesh robot's hull or
    piece) GJK's 1e-6 m tolerance (the compiled kernel and Pinocchio's coal call stop at different iterates:
    0.06 um measured on Baxter's upper elbow cylinder against a torso piece)."""
    cp = m.geom.collisionPairs[k]
    objs = m.geom.geometryObjects
    convex = any("Convex" in type(objs[i].geometry).__name__ for i in (cp.first, cp.second))
    return 2e-6 if convex else 1e-9


@pytest.mark.parametrize("compiled", [None, False], ids=["default", "python"])
def test_measure_is_every_pair_within_the_watch_distance_and_each_arms_closest(compiled, robot):
    """On each robot (the compiled kernel and the Python path): the measure's near pairs and each arm's closest
    robot and ground pair are the exhaustive evaluation of every pair of that arm (ours: also a configuration
    with the short arm close to the chassis)."""
    m, p = robot
    qs = _robot_configs(robot, 12, 21)
    if m.urdf_path == model_and_presets()[0].urdf_path:
        q_close = p.configuration("folded", "folded")
        q_close[m.q_index("short_arm_shoulder")], q_close[m.q_index("short_arm_elbow")] = 0.3, 2.35
        qs = [q_close, *qs]
    base = _safety_of(robot)
    near_seen = 0
    for i, q in enumerate(qs):
        watch = (0.1, 0.3, 0.02)[i % 3]
        sc = SelfCollision(m, dataclasses.replace(base, collision_watch_m=watch), DT, compiled=compiled)
        meas = sc.measure(q)
        near_seen += len(meas.near)
        _assert_exhaustive(m, meas, q, watch, i)
    assert near_seen > 0    # some configuration had pairs within its watch distance


def _assert_exhaustive(m, meas: CollisionMeasure, q: np.ndarray, watch: float, where: object) -> None:
    """``meas`` at ``q`` is the exhaustive evaluation of every pair of every arm: each arm's closest robot and
    ground pair, and every pair within ``watch``."""
    want: dict[int, float] = {}
    for arm in m.arms:
        robot = _every_pair(m, q, arm, False)
        ground = _every_pair(m, q, arm, True)
        best_r, best_g = min(robot, key=lambda r: r.distance_m), min(ground, key=lambda r: r.distance_m)
        assert meas.robot[arm].pair_index == best_r.pair_index, (where, arm)
        assert meas.robot[arm].distance_m == pytest.approx(best_r.distance_m, abs=_pair_tol(m, best_r.pair_index))
        assert meas.ground[arm].pair_index == best_g.pair_index, (where, arm)
        assert meas.ground[arm].distance_m == pytest.approx(best_g.distance_m, abs=_pair_tol(m, best_g.pair_index))
        for r in robot + ground:
            if r.distance_m < watch:
                want[r.pair_index] = r.distance_m
    assert set(meas.near) == set(want), (where, watch)
    for k, r in meas.near.items():
        assert r.pair_index == k and r.distance_m == pytest.approx(want[k], abs=_pair_tol(m, k))
    assert meas.min_robot_m() == min(meas.robot[a].distance_m for a in m.arms)
    assert meas.min_ground_m() == min(meas.ground[a].distance_m for a in m.arms)


def test_along_joint_paths_the_coherent_measure_is_still_every_pair_and_each_arms_closest(robot):
    """The compiled measure bounds a pair from below by its last exact distance less what the joints' motion
    since can have closed (``CompiledMeasure.set_coherence``) and skips its GJK call when that proves it is not
    needed: along seeded joint paths in small steps (as the supervisor moves, 4 mrad a joint a step, into
    contact and through it), every step is still the exhaustive evaluation of every pair, and the bound did
    skip calls (the same path with it off makes more)."""
    from onboard.safety.self_collision import compiled_measure

    m, p = robot
    cm = compiled_measure(m)
    if cm is None:
        pytest.skip("no compiled kernel here")
    cfg = dataclasses.replace(_safety_of(robot), collision_watch_m=0.1)
    rng = np.random.default_rng(15)
    paths = [(q0, m.apply_mimic(rng.uniform(m.lower, m.upper))) for q0 in _robot_configs(robot, 3, 16)]
    calls = {}
    for on in (True, False):
        cm.set_coherence(on)
        try:
            sc = SelfCollision(m, cfg, DT, compiled=True)
            before, steps = cm.check.exact_queries(), 0
            for s, (q0, goal) in enumerate(paths):
                n = int(np.ceil(np.max(np.abs(goal - q0)) / 0.004))
                for k in range(n + 1):
                    q = q0 + (goal - q0) * (k / n)
                    meas = sc.measure(q)
                    steps += 1
                    if on and k % 3 == 0:
                        _assert_exhaustive(m, meas, q, 0.1, (s, k))
            calls[on] = (cm.check.exact_queries() - before) / steps
        finally:
            cm.set_coherence(True)
    assert calls[True] < calls[False], calls   # per step (Baxter: about a tenth; the primitive robots: 0.9)


@pytest.mark.parametrize("compiled", [None, False], ids=["default", "python"])
def test_a_ground_pair_exactly_at_the_watch_distance_is_not_watched(compiled, robot):
    from tests.robots import start_configuration

    m, p = robot
    base = _safety_of(robot)
    q = start_configuration(p, m)
    for arm in m.arms:
        g = SelfCollision(m, base, DT, compiled=compiled).measure(q).ground[arm]
        sc = SelfCollision(m, dataclasses.replace(base, collision_watch_m=g.distance_m), DT, compiled=compiled)
        assert g.pair_index not in sc.measure(q).near, arm
        sc = SelfCollision(m, dataclasses.replace(base, collision_watch_m=g.distance_m + 1e-9), DT,
                           compiled=compiled)
        assert g.pair_index in sc.measure(q).near, arm


def _fake(k: int, d: float) -> DistanceResult:
    z = np.zeros(3)
    return DistanceResult(d, "a", "b", z, z, k)


def _pairs(m):
    robot = int(m.robot_pairs["long_arm"][0])
    ground = int(m.group_ground_pairs["long_arm"][0])
    assert not m.is_ground_pair(robot) and m.is_ground_pair(ground)
    return robot, ground


def test_is_safe_every_watched_pair_at_its_d0_or_no_closer_than_before():
    m, _ = model_and_presets()
    cfg = SafetyConfig()
    sc = SelfCollision(m, cfg, DT)
    kr, kg = _pairs(m)
    kr2 = int(m.robot_pairs["short_arm"][0])

    def safe(new: dict[int, float], old: dict[int, float]) -> bool:
        meas = CollisionMeasure({}, {}, {k: _fake(k, d) for k, d in new.items()})
        before = CollisionMeasure({}, {}, {k: _fake(k, d) for k, d in old.items()})
        return sc.is_safe(meas, before)

    assert safe({}, {}) is True
    assert safe({kr: cfg.d0_m}, {}) is True                          # at d0: fine (inclusive)
    assert safe({kr: cfg.d0_m - 1e-6}, {}) is False                  # below, not watched before
    assert safe({kg: cfg.ground_d0_m}, {}) is True                   # a ground pair has its own d0
    assert safe({kg: 0.5 * (cfg.ground_d0_m + cfg.d0_m)}, {}) is True
    assert safe({kr: 0.5 * (cfg.ground_d0_m + cfg.d0_m)}, {}) is False
    assert safe({kg: cfg.ground_d0_m - 1e-6}, {}) is False
    before = 0.01
    assert safe({kr: before}, {kr: before}) is True                  # below d0 but no closer than before
    assert safe({kr: before - 1e-9}, {kr: before}) is True           # within 1e-9 of it
    assert safe({kr: before - 2e-9}, {kr: before}) is False
    assert safe({kr: 0.005}, {kr: 0.02}) is False
    assert safe({kr: before}, {kr2: before}) is False                # another pair's history does not count
    # every pair counts, whatever the order
    assert safe({kr: 0.2, kr2: cfg.d0_m - 1e-6}, {}) is False
    assert safe({kr2: cfg.d0_m - 1e-6, kr: 0.2}, {}) is False


def test_the_gradient_of_penetrating_pairs_and_of_pairs_whose_two_bodies_move():
    """Central differences of the pair's own (signed) distance: penetrating pairs (a seeded state in collision)
    and arm-arm / arm-flipper pairs, where the other body's motion counts too."""
    m, p = model_and_presets()
    sc = SelfCollision(m, SafetyConfig(), DT)
    rng = np.random.default_rng(7)
    q_in = p.configuration("folded", "folded")
    q_in[m.q_index("short_arm_shoulder")], q_in[m.q_index("short_arm_elbow")] = 0.3, 2.6    # hand in the chassis
    checked = {"penetrating": 0, "both_move": 0}
    for q in [q_in, *_configs(12, 5)]:
        for arm in ARMS:
            for r in _every_pair(m, q, arm, False):
                parent_other = sc._parent_joint[r.geom_other]
                both = parent_other != 0
                pen = r.distance_m < -1e-4
                if not (pen or (both and r.distance_m < 0.15)):
                    continue
                pin.computeJointJacobians(m.model, m.data, q)
                g = sc.gradient(r, {})
                assert g is not None
                d = rng.normal(size=m.nq)
                d /= np.linalg.norm(d)
                eps = 1e-6

                def dist(qq, r=r, arm=arm):
                    m.min_distance(qq, arm)
                    return m.last_pair_results(arm, [r.pair_index])[0].distance_m

                fd = (dist(q + eps * d) - dist(q - eps * d)) / (2 * eps)
                # (box edges and GJK: a few percent off on non-closest pairs; a wrong term is off by the whole term)
                assert abs(fd - g @ d) <= 0.05 * np.linalg.norm(g) + 1e-5, (arm, r.pair, r.distance_m, fd, g @ d)
                checked["penetrating" if pen else "both_move"] += 1
                m.min_distance(q, arm)
    assert checked["penetrating"] >= 1 and checked["both_move"] >= 10, checked


def test_touching_is_within_1e_9_m():
    m, p = model_and_presets()
    sc = SelfCollision(m, SafetyConfig(), DT)
    q = p.configuration("folded", "folded")
    r = SelfCollision(m, SafetyConfig(), DT).measure(q).robot["long_arm"]
    pin.computeJointJacobians(m.model, m.data, q)
    for gap, usable in ((0.0, False), (0.5e-9, False), (1e-9, True)):
        fake = dataclasses.replace(r, point_arm=np.zeros(3), point_other=np.array([-gap, 0.0, 0.0]), distance_m=gap)
        assert (sc.gradient(fake, {}) is not None) is usable, gap


# ------------------------------------------------------------------ constraints against the docstring


def _ref_constraints(sc, m, meas, dq, mask, restore):
    c = sc.cfg
    rows, bounds, codes = [], [], set()
    states = {a: 0 if min(meas.robot[a].distance_m - c.threshold_m,
                          meas.ground[a].distance_m - c.ground_threshold_m) > 0 else 1 for a in ARMS}
    if not mask.any():
        return rows, bounds, states, codes
    for k, r in meas.near.items():
        # the measure's own gradient where it has one (the compiled kernel's), else SelfCollision.gradient (both
        # checked against central differences: here, tests/test_model_measure.py)
        g = meas.gradients[k] if meas.gradients is not None and k in meas.gradients else sc.gradient(r, {})
        if g is None:
            continue
        g = np.where(mask, g, 0.0)
        if not g.any():
            continue
        thr, d0 = (c.ground_threshold_m, c.ground_d0_m) if m.is_ground_pair(k) else (c.threshold_m, c.d0_m)
        approach = float(-(g @ dq))
        gap_signed = r.distance_m - d0 - BUFFER_M
        gap = max(gap_signed, 0.0)
        s = min(max((r.distance_m - d0) / (thr - d0), 0.0), 1.0)
        allowed = min(s * max(approach, 0.0), math.sqrt(2.0 * c.collision_brake_accel_m_s2 * gap) * DT, gap)
        if gap_signed < 0.0 and restore:
            allowed = max(gap_signed, -BUFFER_M) if r.distance_m >= d0 else -RESTORE_BELOW_D0_M
        rows.append(-g)
        bounds.append(allowed)
        if approach > 0.0 and r.distance_m <= thr:
            for body in (r.body_arm, r.body_other):
                if body in m._link_arm:
                    states[m._link_arm[body]] = 2
        if approach > allowed + 1e-12:
            codes.add("HALT_FOR_COLLISION" if allowed <= 1e-9 else "DECELERATE_FOR_COLLISION")
    return rows, bounds, states, codes


def _check(sc, m, q, dq, mask, restore, meas=None):
    meas = meas or sc.measure(q)
    pin.computeJointJacobians(m.model, m.data, q)
    st = SupervisorStatus()
    rows, bounds, states = sc.constraints(meas, dq, mask, st, restore=restore)
    want = _ref_constraints(sc, m, meas, dq, mask, restore)
    assert len(rows) == len(want[0])
    for a, b in zip(rows, want[0], strict=True):
        assert np.allclose(a, b, rtol=0, atol=1e-12)
    assert np.allclose(bounds, want[1], rtol=0, atol=1e-15) and all(isinstance(b, float) for b in bounds)
    assert states == want[2] and _codes(st) == want[3]
    return rows, bounds, states, _codes(st)


@pytest.mark.parametrize("compiled", [None, False], ids=["default", "python"])
def test_constraints_are_the_docstrings_limit_for_every_watched_pair(compiled):
    m, p = model_and_presets()
    rng = np.random.default_rng(17)
    seen: set = set()
    arm_masks = {a: np.isin(np.arange(m.nq), m.arm_q_indices[a]) for a in ARMS}
    for _i, q in enumerate(_configs(8, 31)):
        meas0 = SelfCollision(m, dataclasses.replace(SafetyConfig(), collision_watch_m=0.15), DT).measure(q)
        dr = sorted(r.distance_m for k, r in meas0.near.items() if not m.is_ground_pair(k)) or [0.2]
        dg = sorted(r.distance_m for k, r in meas0.near.items() if m.is_ground_pair(k)) or [0.2]
        # d0 / threshold around the pairs found: some below d0, some in the buffer, in the band, beyond it
        # (every fourth: both thresholds below every pair, the paper's state 0)
        low = _i % 4 == 3
        d0 = (dr[0] - 0.02 if low else float(np.quantile(dr, rng.uniform(0.0, 0.6)))) - rng.uniform(0.0, 2 * BUFFER_M)
        gd0 = (dg[0] - 0.02 if low else float(np.quantile(dg, rng.uniform(0.0, 0.6)))) - rng.uniform(0.0, 2 * BUFFER_M)
        up = 0.01 if low else rng.uniform(0.005, 0.05)
        cfg = dataclasses.replace(SafetyConfig(), collision_watch_m=0.15, d0_m=d0, threshold_m=d0 + up,
                                  ground_d0_m=gd0, ground_threshold_m=gd0 + up,
                                  collision_brake_accel_m_s2=rng.uniform(0.5, 3.0))
        sc = SelfCollision(m, cfg, DT, compiled=compiled)
        meas = sc.measure(q)
        for j in range(4):
            mask = [arm_masks["long_arm"], arm_masks["short_arm"], np.ones(m.nq, dtype=bool),
                    rng.random(m.nq) < 0.4][j]
            dq = np.where(mask, rng.normal(0.0, 0.01, m.nq), 0.0) * rng.choice([0.01, 0.1, 1.0])
            for restore in (False, True):
                rows, bounds, states, codes = _check(sc, m, q, dq, mask, restore, meas)
                seen |= codes
                seen |= {f"state{s}" for s in states.values()}
                seen |= {"negative" for b in bounds if b < 0.0}
        rows, _, states, codes = _check(sc, m, q, np.zeros(m.nq), np.zeros(m.nq, dtype=bool), True, meas)
        assert rows == [] and codes == set()
    assert {"HALT_FOR_COLLISION", "DECELERATE_FOR_COLLISION", "state0", "state1", "state2", "negative"} <= seen, seen


def _close_pair():
    """A configuration with the short arm's hand near the chassis and its closest pair that the short arm's
    joints move (|gradient| > 0.1; its closest pair overall is a self pair that a stretched arm hardly moves)."""
    m, p = model_and_presets()
    q = p.configuration("folded", "folded")
    q[m.q_index("short_arm_shoulder")], q[m.q_index("short_arm_elbow")] = 0.3, 2.2
    sc = SelfCollision(m, dataclasses.replace(SafetyConfig(), collision_watch_m=0.3), DT)
    meas = sc.measure(q)
    pin.computeJointJacobians(m.model, m.data, q)
    mask = np.isin(np.arange(m.nq), m.arm_q_indices["short_arm"])
    best = None
    for r in sorted(meas.near.values(), key=lambda r: r.distance_m):
        g = sc.gradient(r, {})
        if not m.is_ground_pair(r.pair_index) and g is not None and np.linalg.norm(np.where(mask, g, 0.0)) > 0.1:
            best = r
            break
    assert best is not None and best.distance_m < 0.1
    return m, q, best, mask


def _close_setup(**over):
    m, q, r, mask = _close_pair()
    cfg = dataclasses.replace(SafetyConfig(), **{k: (r.distance_m if v == "d" else v) for k, v in over.items()})
    sc = SelfCollision(m, cfg, DT)
    meas = sc.measure(q)
    assert r.pair_index in meas.near
    meas = CollisionMeasure(meas.robot, meas.ground, {r.pair_index: meas.near[r.pair_index]})   # that pair alone
    pin.computeJointJacobians(m.model, m.data, q)
    g = np.where(mask, sc.gradient(meas.near[r.pair_index], {}), 0.0)
    return m, q, sc, meas, mask, r, g


def _dq_with_approach(g, target):
    """A step on one joint (0 < |g_j| < 1, so every float product is reachable) whose approach -(g . dq) is
    exactly ``target``."""
    j = int(np.argmax(np.abs(g) * (np.abs(g) < 1.0)))
    assert 0.0 < abs(g[j]) < 1.0
    t = -target / g[j]
    for _ in range(200):
        a = float(-(g * np.eye(len(g))[j] * t).sum())
        if a == target:
            break
        t = np.nextafter(t, np.inf if ((a < target) == (-g[j] > 0)) else -np.inf)
    dq = np.zeros(len(g))
    dq[j] = t
    assert float(-(g @ dq)) == target
    return dq


def test_the_paper_state_at_the_threshold_and_with_no_request():
    # the arm's closest pair exactly at the threshold: limited (state 1); approaching it: 2; not moving: 1
    m, q, sc, meas, mask, r, g = _close_setup(threshold_m="d", d0_m=0.005, collision_watch_m=0.2,
                                              ground_d0_m=0.0005, ground_threshold_m=0.001)
    meas = CollisionMeasure(dict(meas.robot, short_arm=meas.near[r.pair_index]), meas.ground, meas.near)
    assert meas.ground["short_arm"].distance_m > 0.001
    rows, bounds, states, codes = _check(sc, m, q, np.zeros(m.nq), mask, False, meas)
    assert states["short_arm"] == 1
    dq = -1e-4 * g / np.linalg.norm(g)                   # straight toward the pair
    rows, bounds, states, codes = _check(sc, m, q, dq, mask, False, meas)
    assert states["short_arm"] == 2
    dq = 1e-4 * g / np.linalg.norm(g)                    # away: 1
    assert _check(sc, m, q, dq, mask, False, meas)[2]["short_arm"] == 1


def test_inside_the_buffer_a_request_gives_the_margin_back_and_below_d0_separates_slowly():
    # at d0 exactly: inside the buffer (the whole buffer to give back)
    m, q, sc, meas, mask, r, g = _close_setup(d0_m="d", threshold_m=0.2, collision_watch_m=0.25)
    k = 0
    st = SupervisorStatus()
    rows, bounds, _ = sc.constraints(meas, np.zeros(m.nq), mask, st)          # default: no restore
    assert bounds[k] == 0.0
    rows, bounds, _, _ = _check(sc, m, q, np.zeros(m.nq), mask, True, meas)
    assert bounds[k] == -BUFFER_M
    # just below d0: RESTORE_BELOW_D0_M a tick
    m, q, sc, meas, mask, r, g = _close_setup(d0_m=r.distance_m + 1e-6, threshold_m=0.2, collision_watch_m=0.25)
    rows, bounds, _, _ = _check(sc, m, q, np.zeros(m.nq), mask, True, meas)
    assert bounds == [-RESTORE_BELOW_D0_M]


def test_a_request_at_exactly_the_allowed_approach_is_not_reported():
    # beyond the threshold (s = 1), braking: allowed = min(brake, gap); approach = allowed (+ 1e-12): no code
    m, q, sc, meas, mask, r, g = _close_setup(d0_m=0.001, threshold_m=0.002, collision_watch_m=0.3)
    k = 0
    gap = r.distance_m - 0.001 - BUFFER_M
    allowed = min(math.sqrt(2.0 * sc.cfg.collision_brake_accel_m_s2 * gap) * DT, gap)
    for target in (allowed, allowed + 1e-12):
        dq = _dq_with_approach(g, target)
        rows, bounds, states, codes = _check(sc, m, q, dq, mask, False, meas)
        assert bounds[k] == allowed and "DECELERATE_FOR_COLLISION" not in codes, target
    dq = _dq_with_approach(g, allowed + 1e-9)
    assert "DECELERATE_FOR_COLLISION" in _check(sc, m, q, dq, mask, False, meas)[3]


def test_report_gives_each_arm_its_closest_pairs_and_state():
    m, p = model_and_presets()
    sc = SelfCollision(m, SafetyConfig(), DT)
    meas = sc.measure(p.configuration("folded", "folded"))
    st = SupervisorStatus()
    SelfCollision.report(meas, {"long_arm": 2}, st)
    for arm in ARMS:
        a, r, g = st.arms[arm], meas.robot[arm], meas.ground[arm]
        assert (a.distance_m, a.pair, a.ground_distance_m, a.ground_link) == (r.distance_m, r.pair, g.distance_m,
                                                                               g.body_arm)
    assert st.arms["long_arm"].collision_state == 2 and st.arms["short_arm"].collision_state == 0


def test_a_ground_pair_always_has_the_vertical_normal_even_touching():
    m, p = model_and_presets()
    sc = SelfCollision(m, SafetyConfig(), DT)
    q = p.configuration("folded", "folded")
    g_r = sc.measure(q).ground["long_arm"]
    pin.computeJointJacobians(m.model, m.data, q)
    want = sc._normal_gradient(g_r.geom_arm, g_r.point_arm, np.array([0.0, 0.0, 1.0]), {})
    assert np.allclose(sc.gradient(g_r, {}), want, rtol=0, atol=1e-12)
    touching = dataclasses.replace(g_r, point_other=np.array(g_r.point_arm), distance_m=0.0)
    assert np.allclose(sc.gradient(touching, {}), want, rtol=0, atol=1e-12)


def test_the_paper_state_counts_the_ground_threshold_too():
    m, p = model_and_presets()
    q = p.configuration("folded", "folded")
    meas = SelfCollision(m, SafetyConfig(), DT).measure(q)
    for arm in ARMS:
        d_r, d_g = meas.robot[arm].distance_m, meas.ground[arm].distance_m
        # far from the robot's threshold, within the ground's: limited
        cfg = dataclasses.replace(SafetyConfig(), d0_m=0.0005, threshold_m=0.001, ground_d0_m=0.0005,
                                  ground_threshold_m=d_g + 0.01)
        assert d_r > 0.001
        states = SelfCollision(m, cfg, DT).constraints(meas, np.zeros(m.nq), np.zeros(m.nq, dtype=bool),
                                                        SupervisorStatus())[2]
        assert states[arm] == 1
        cfg = dataclasses.replace(cfg, ground_threshold_m=0.5 * d_g)
        states = SelfCollision(m, cfg, DT).constraints(meas, np.zeros(m.nq), np.zeros(m.nq, dtype=bool),
                                                        SupervisorStatus())[2]
        assert states[arm] == 0


def test_a_touching_pair_without_a_normal_does_not_hide_the_others():
    m, q, sc, meas, mask, r, g = _close_setup(d0_m=0.001, threshold_m=0.002, collision_watch_m=0.3)
    k2 = next(int(k) for k in m.robot_pairs["short_arm"] if int(k) != r.pair_index)
    touching = dataclasses.replace(r, point_other=np.array(r.point_arm), distance_m=0.0, pair_index=k2)
    both = CollisionMeasure(meas.robot, meas.ground, {k2: touching, r.pair_index: meas.near[r.pair_index]})
    rows, bounds, _ = sc.constraints(both, np.zeros(m.nq), mask, SupervisorStatus())
    assert len(rows) == 1 and np.allclose(rows[0], -g)


def test_very_close_to_d0_the_remaining_gap_bounds_the_step():
    # gap below 2 a dt^2 (75 um at 1.5 m/s^2): the gap itself is the smaller limit
    m, q, r, mask = _close_pair()
    d0 = r.distance_m - BUFFER_M - 3e-5
    m, q, sc, meas, mask, r, g = _close_setup(d0_m=d0, threshold_m=d0 + 1e-6, collision_watch_m=0.3)
    gap = r.distance_m - d0 - BUFFER_M
    assert 0.0 < gap < math.sqrt(2.0 * sc.cfg.collision_brake_accel_m_s2 * gap) * DT
    dq = -1e-3 * g / np.linalg.norm(g)
    rows, bounds, states, codes = _check(sc, m, q, dq, mask, False, meas)
    assert bounds == [gap] and codes == {"DECELERATE_FOR_COLLISION"}


def test_an_allowed_approach_of_exactly_1e_9_m_is_a_halt():
    m, q, r0, mask = _close_pair()
    d0, thr = r0.distance_m - 0.01, r0.distance_m + 0.01               # s = 0.5, far from d0
    m, q, sc, meas, mask, r, g = _close_setup(d0_m=d0, threshold_m=thr, collision_watch_m=0.3)
    s = min(max((r.distance_m - d0) / (thr - d0), 0.0), 1.0)
    a = 1e-9 / s
    for _ in range(200):
        if s * a == 1e-9:
            break
        a = np.nextafter(a, np.inf if s * a < 1e-9 else -np.inf)
    assert s * a == 1e-9
    rows, bounds, states, codes = _check(sc, m, q, _dq_with_approach(g, float(a)), mask, False, meas)
    assert bounds == [1e-9] and codes == {"HALT_FOR_COLLISION"}


def _kernel_or_skip(m):
    from onboard.safety.self_collision import compiled_measure

    if compiled_measure(m) is None:
        pytest.skip("the compiled kernel is not built here")


def test_the_compiled_measure_carries_each_watched_pairs_gradient(robot):
    m, p = robot
    _kernel_or_skip(m)
    base = _safety_of(robot)
    for q in _robot_configs(robot, 4, 41):
        sc = SelfCollision(m, dataclasses.replace(base, collision_watch_m=0.15), DT, compiled=True)
        meas = sc.measure(q)
        assert meas.gradients is not None and set(meas.gradients) == set(meas.near)
        pin.computeJointJacobians(m.model, m.data, q)
        for k, r in meas.near.items():
            g_py = sc.gradient(r, {})
            if g_py is None:
                assert meas.gradients[k] is None
            else:
                assert np.allclose(meas.gradients[k], g_py, rtol=0, atol=1e-9)
    assert SelfCollision(m, base, DT, compiled=False).measure(q).gradients is None


def test_dualarm_pure_python_switches_the_kernel_off():
    import os

    from onboard.safety.self_collision import compiled_measure

    m, _ = model_and_presets()
    _kernel_or_skip(m)
    old = os.environ.get("DUALARM_PURE_PYTHON")
    try:
        for value, off in (("1", True), ("true", True), ("yes", True), ("0", False), ("", False)):
            os.environ["DUALARM_PURE_PYTHON"] = value
            assert (compiled_measure(m) is None) is off, value
        del os.environ["DUALARM_PURE_PYTHON"]
        assert compiled_measure(m) is not None
    finally:
        if old is None:
            os.environ.pop("DUALARM_PURE_PYTHON", None)
        else:
            os.environ["DUALARM_PURE_PYTHON"] = old


@pytest.mark.parametrize("compiled", [None, False], ids=["default", "python"])
def test_a_robot_pair_exactly_at_the_watch_distance_is_not_watched(compiled):
    # the arm's closest robot pair (which the measure reports as the arm's closest whatever the watch distance)
    m, q, _, _ = _close_pair()
    sc0 = SelfCollision(m, dataclasses.replace(SafetyConfig(), collision_watch_m=0.3), DT, compiled=compiled)
    r = sc0.measure(q).robot["short_arm"]
    d = r.distance_m
    sc = SelfCollision(m, dataclasses.replace(SafetyConfig(), collision_watch_m=d), DT, compiled=compiled)
    meas = sc.measure(q)
    assert r.pair_index not in meas.near and meas.robot["short_arm"].pair_index == r.pair_index
    sc = SelfCollision(m, dataclasses.replace(SafetyConfig(), collision_watch_m=d + 1e-9), DT, compiled=compiled)
    assert r.pair_index in sc.measure(q).near


def test_asking_for_the_kernel_where_it_is_off_says_so():
    import os

    m, _ = model_and_presets()
    old = os.environ.get("DUALARM_PURE_PYTHON")
    os.environ["DUALARM_PURE_PYTHON"] = "1"
    try:
        with pytest.raises(RuntimeError, match=r"^the compiled collision measure is not available \(kernel not "
                                               r"built\)$"):
            SelfCollision(m, SafetyConfig(), DT, compiled=True)
        assert SelfCollision(m, SafetyConfig(), DT)._compiled is None        # the default falls back
    finally:
        if old is None:
            os.environ.pop("DUALARM_PURE_PYTHON", None)
        else:
            os.environ["DUALARM_PURE_PYTHON"] = old
