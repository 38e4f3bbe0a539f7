"""The supervisor's collision measure has two paths, the compiled kernel (one call per configuration) and the
Python one (``RobotModel`` queries + ``SelfCollision.gradient``): both must give the same measure, the same
constraint rows and, through whole supervisor runs into contact, the same setpoints and codes. The Python path
is what runs where no compiler exists (``DUALARM_PURE_PYTHON=1``).

On each robot the suite runs on (``robot``: ours, Baxter as published, the four-arm robot; issue 15), with its own
safety configuration; the run into contact is found on each from the model's distance query at the start
preset: an arm's tool driven straight at the nearest point of another arm (of the rest of the robot where no
such run reaches a contact), along it, and back. Ours keeps the paper's 5.2 run (the long arm pushed forward
into the short arm).
"""

from __future__ import annotations

import itertools
from collections.abc import Callable

import numpy as np
import pinocchio as pin
import pytest

from onboard.model.native.build import load_kernel
from onboard.model.presets import Presets
from onboard.model.robot_model import RobotModel
from onboard.safety.config import SafetyConfig
from onboard.safety.self_collision import SelfCollision
from onboard.safety.status import SupervisorStatus
from onboard.safety.supervisor import Supervisor
from onboard.teleop.config import TeleopConfig
from onboard.teleop.controller import TeleopController
from onboard.teleop.operator_input import OperatorInput
from tests.robots import robot_safety, start_configuration

pytestmark = pytest.mark.skipif(load_kernel() is None, reason="no C++ compiler: the kernel is not built")

DT = 0.005
CONTACT = {"HALT_FOR_COLLISION", "DECELERATE_FOR_COLLISION"}


@pytest.fixture(scope="module")
def world():
    """Ours, for the paper's run."""
    m = RobotModel()
    return m, Presets(m)


def _tolerances(m: RobotModel) -> tuple[float, float, float]:
    """(distance, witness point, constraint row) agreement of the two paths: primitives to 1e-9 / 1e-7 / 1e-9;
    a mesh robot's convex parts to GJK's 1e-6 m tolerance, where two nearly parallel faces have no unique
    witness points (``tests/test_model_measure.py``; measured on Baxter, 150 configurations: distances within
    0.5 um, points 0.09 mm, rows 1.6e-3)."""
    convex = any("Convex" in type(o.geometry).__name__ for o in m.geom.geometryObjects)
    return (2e-6, 5e-4, 3e-2) if convex else (1e-9, 1e-7, 1e-9)


def _same_rows(Ra: np.ndarray, ba: np.ndarray, Rb: np.ndarray, bb: np.ndarray, tol: float) -> bool:
    """The same constraint rows and bounds: in the same order, or (pairs that tie, in another order) each row of
    one matched by its own row of the other."""
    if np.allclose(Ra, Rb, atol=tol) and np.allclose(ba, bb, atol=tol):
        return True
    free = list(range(len(Rb)))
    for row, bound in zip(Ra, ba, strict=True):
        hit = next((j for j in free if np.allclose(row, Rb[j], atol=tol) and abs(bound - bb[j]) <= tol), None)
        if hit is None:
            return False
        free.remove(hit)
    return True


def test_both_paths_measure_the_same_pairs_in_the_same_order_with_the_same_rows(robot):
    m, presets = robot
    cfg = robot_safety(m)
    tol_d, tol_p, tol_row = _tolerances(m)
    fast, slow = SelfCollision(m, cfg, 0.005, compiled=True), SelfCollision(m, cfg, 0.005, compiled=False)
    rng = np.random.default_rng(7)
    base = start_configuration(presets, m)
    rows_compared = 0
    for i in range(150):
        q = m.random_q(rng) if i % 2 else np.clip(base + rng.normal(0.0, 0.25, m.nq), m.lower, m.upper)
        a, b = fast.measure(q), slow.measure(q)
        assert set(a.near) == set(b.near), "watched pairs differ"
        # the same order, but for pairs whose distances tie (a mimic finger's two jaws: equal but for the last
        # bits, which the two paths compute differently)
        assert all(
            x == y or abs(a.near[x].distance_m - a.near[y].distance_m) <= max(1e-12, tol_d)
            for x, y in zip(a.near, b.near, strict=True)
        ), "watched pairs in another order"
        for k in a.near:
            ra, rb = a.near[k], b.near[k]
            assert (ra.body_arm, ra.body_other) == (rb.body_arm, rb.body_other)
            assert ra.distance_m == pytest.approx(rb.distance_m, abs=tol_d)
            tol = tol_p if ra.distance_m >= 0 else max(1e-4, tol_p)
            assert np.allclose(ra.point_arm, rb.point_arm, atol=tol)
        assert set(a.robot) == set(b.robot) == set(a.ground) == set(b.ground) == set(m.arms)
        for arm in m.arms:
            assert a.robot[arm].pair == b.robot[arm].pair or a.robot[arm].distance_m == pytest.approx(
                b.robot[arm].distance_m, abs=max(1e-12, tol_d)
            )
            assert a.robot[arm].distance_m == pytest.approx(b.robot[arm].distance_m, abs=tol_d)
            assert a.ground[arm].distance_m == pytest.approx(b.ground[arm].distance_m, abs=tol_d)
        m.forward(q)
        pin.computeJointJacobians(m.model, m.data)
        dq = rng.normal(0.0, 0.01, m.nq)
        group = np.ones(m.nq, dtype=bool)
        ra_, ba, sa = fast.constraints(a, dq, group, SupervisorStatus())
        rb_, bb, sb = slow.constraints(b, dq, group, SupervisorStatus())
        assert len(ra_) == len(rb_) and sa == sb
        if min(r.distance_m for r in a.near.values()) > 0.0 if a.near else True:
            assert _same_rows(
                np.array(ra_).reshape(-1, m.nq), np.array(ba), np.array(rb_).reshape(-1, m.nq), np.array(bb), tol_row
            )
            rows_compared += len(ra_)
    assert rows_compared > 250


Sticks = Callable[[int, set[str]], "np.ndarray | None"]


def _push(
    m: RobotModel, presets: Presets, compiled: bool, arm: str, sticks: Sticks, cfg: SafetyConfig | None = None
) -> tuple[list[tuple[np.ndarray, tuple]], list[np.ndarray]]:
    """``arm`` driven by the Cartesian stick (x, y, z) ``sticks(tick, codes seen so far)`` gives, from the start
    preset, until it gives None: (each tick's setpoint and codes, the sticks given)."""
    sup = Supervisor(m, cfg or SafetyConfig(), DT, compiled=compiled)
    assert (sup.collision._compiled is not None) == compiled
    tel = TeleopController(m, presets, TeleopConfig(initial_arm=arm), DT)
    sup.seed(start_configuration(presets, m))
    assert sup.operator.arm(255, OperatorInput(stamp_s=0.0)).ok
    out, given, seen = [], [], set()
    for k in itertools.count():
        s = sticks(k, seen)
        if s is None:
            return out, given
        given.append(s)
        t = (k + 1) * DT
        inp = OperatorInput(
            stamp_s=t,
            x=float(s[0]),
            y=float(s[1]),
            z=float(s[2]),
            held=frozenset({"deadman"}) if k > 1 else frozenset(),
            seq=k,
        )
        res = sup.tick(tel.step(inp, sup.q_setpoint), inp, t, 0.1)
        out.append((res.q_setpoint, tuple(sorted(map(str, res.status.codes)))))
        seen |= set(out[-1][1])


def _paper_5_2(k: int, _seen: set[str], ticks: int = 800) -> np.ndarray | None:
    """Ours: the long arm pushed forward into the short arm (paper 5.2), then sideways along it, then back."""
    if k >= ticks:
        return None
    x, y = (1.0, 0.0) if k < ticks // 2 else ((0.3, 0.8) if k < 3 * ticks // 4 else (-1.0, 0.0))
    return np.array([x, y, 0.0]) if k > 3 else np.zeros(3)


def _into_contact(toward: np.ndarray, longest: int = 600, after: int = 60) -> Sticks:
    """``toward`` until ``after`` ticks past the first collision code (at most ``longest``), then along the
    obstacle (0.3 toward + 0.8 across) for half as long, then back for half as long."""
    e = np.eye(3)[int(np.argmin(np.abs(toward)))]  # the axis least along it: across it
    across = e - (e @ toward) / (toward @ toward) * toward
    across /= np.abs(across).max()
    slide = 0.3 * toward + 0.8 * across
    contact = end = None

    def sticks(k: int, seen: set[str]) -> np.ndarray | None:
        nonlocal contact, end
        if k <= 3:
            return np.zeros(3)
        if contact is None and CONTACT & seen:
            contact = k
        if end is None and k < min(longest, (contact or longest) + after):
            return toward
        end = k if end is None else end
        return slide if k < end + end // 2 else (-toward if k < 2 * end else None)

    return sticks


def _approaches(m: RobotModel, q: np.ndarray) -> list[tuple[float, str, np.ndarray]]:
    """Every (arm, watched pair of it with another arm or the rest of the robot) at ``q``, those of two arms
    first (the paper's 5.2: the arms approach each other), each soonest first: the time the arm's tool takes to
    the pair's point on the other body at the teleop's tool speed, the arm, and the Cartesian stick that moves
    the tool straight there (its y is the arm base frame's -y, ``TeleopController``)."""
    speed = TeleopConfig().max_tool_speed_m_s
    out = []
    for arm in m.arms:
        a = m.description.arm(arm)
        m.min_distance(q, arm)
        pairs = [k for k in m.robot_pairs[arm] if len({m.arm_of_link(x) for x in m.pair_links[k]}) == 2]
        results = m.last_pair_results(arm, pairs)
        m.forward(q)
        base = m.data.oMf[m.frame_ids[a.base_frame]]
        tool = m.data.oMf[m.frame_ids[a.tool_frame]].translation
        for r in results:
            v = base.rotation.T @ (r.point_other - tool)
            two_arms = None not in {m.arm_of_link(x) for x in m.pair_links[r.pair_index]}
            out.append(
                (not two_arms, float(np.linalg.norm(v)) / speed, arm, np.array([v[0], -v[1], v[2]]) / np.abs(v).max())
            )
    return [x[1:] for x in sorted(out, key=lambda x: x[:2])]


def test_supervisor_runs_into_contact_give_the_same_setpoints_and_codes_on_both_paths(robot):
    """On each robot: the first of the soonest approaches (``_approaches``, at most three tried) whose run on the
    compiled path reaches a collision code is replayed on the Python path; every tick's setpoint and codes
    agree."""
    m, presets = robot
    cfg = robot_safety(m)
    tol = _tolerances(m)[0]
    tried = []
    for _, arm, toward in _approaches(m, start_configuration(presets, m))[:3]:
        fast, sticks = _push(m, presets, True, arm, _into_contact(toward), cfg)
        codes = set().union(*(c for _, c in fast))
        tried.append((arm, toward.round(2).tolist(), len(fast), sorted(codes)))
        if CONTACT & codes:
            break
    else:
        pytest.fail(f"no run reached a contact: {tried}")
    slow, _ = _push(m, presets, False, arm, lambda k, _: sticks[k] if k < len(sticks) else None, cfg)
    assert len(slow) == len(fast)
    for k, ((qa, ca), (qb, cb)) in enumerate(zip(fast, slow, strict=True)):
        assert ca == cb, f"tick {k}: codes {ca} vs {cb}"
        assert np.allclose(qa, qb, atol=tol), f"tick {k}: setpoints differ by {np.max(np.abs(qa - qb)):.2e}"
    assert np.max(np.abs(fast[len(fast) // 2][0] - fast[0][0])) > 0.05, "the arm did not move"


def test_our_long_arm_pushed_into_the_short_arm_gives_the_same_setpoints_and_codes_on_both_paths(world):
    """Ours: the paper's 5.2 run."""
    m, presets = world
    fast, _ = _push(m, presets, True, "long_arm", _paper_5_2)
    slow, _ = _push(m, presets, False, "long_arm", _paper_5_2)
    codes = set()
    for k, ((qa, ca), (qb, cb)) in enumerate(zip(fast, slow, strict=True)):
        assert ca == cb, f"tick {k}: codes {ca} vs {cb}"
        assert np.allclose(qa, qb, atol=1e-9), f"tick {k}: setpoints differ by {np.max(np.abs(qa - qb)):.2e}"
        codes |= set(ca)
    assert CONTACT & codes, f"the run never reached a contact: {codes}"
    assert np.max(np.abs(fast[-1][0] - fast[0][0])) > 0.1, "the arm did not move"
