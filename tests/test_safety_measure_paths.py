"""The supervisor's collision measure has two paths, the compiled kernel (one call per configuration) and the
Python one (``RobotModel`` queries + ``SelfCollision.gradient``): both must give the same measure, the same
constraint rows and, through whole supervisor runs into contact, the same setpoints and codes. The Python path
is what runs where no compiler exists (``DUALARM_PURE_PYTHON=1``).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from onboard.model.native.build import load_kernel
from onboard.model.presets import Presets
from onboard.model.robot_model import ARMS, RobotModel
from onboard.safety.config import SafetyConfig
from onboard.safety.self_collision import SelfCollision
from onboard.safety.status import SupervisorStatus
from onboard.safety.supervisor import Supervisor
from onboard.teleop.config import TeleopConfig
from onboard.teleop.controller import TeleopController
from onboard.teleop.operator_input import OperatorInput

pytestmark = pytest.mark.skipif(load_kernel() is None, reason="no C++ compiler: the kernel is not built")


@pytest.fixture(scope="module")
def world():
    m = RobotModel()
    return m, Presets(m)


def test_both_paths_measure_the_same_pairs_in_the_same_order_with_the_same_rows(world):
    m, presets = world
    cfg = SafetyConfig()
    fast, slow = SelfCollision(m, cfg, 0.005, compiled=True), SelfCollision(m, cfg, 0.005, compiled=False)
    rng = np.random.default_rng(7)
    base = presets.configuration("folded", "folded")
    rows_compared = 0
    for i in range(150):
        q = m.random_q(rng) if i % 2 else np.clip(base + rng.normal(0.0, 0.25, m.nq), m.lower, m.upper)
        a, b = fast.measure(q), slow.measure(q)
        assert list(a.near) == list(b.near), "watched pairs or their order differ"
        for k in a.near:
            ra, rb = a.near[k], b.near[k]
            assert (ra.body_arm, ra.body_other) == (rb.body_arm, rb.body_other)
            assert ra.distance_m == pytest.approx(rb.distance_m, abs=1e-9)
            tol = 1e-7 if ra.distance_m >= 0 else 1e-4
            assert np.allclose(ra.point_arm, rb.point_arm, atol=tol)
        for arm in ARMS:
            assert a.robot[arm].pair == b.robot[arm].pair or \
                a.robot[arm].distance_m == pytest.approx(b.robot[arm].distance_m, abs=1e-12)
            assert a.robot[arm].distance_m == pytest.approx(b.robot[arm].distance_m, abs=1e-9)
            assert a.ground[arm].distance_m == pytest.approx(b.ground[arm].distance_m, abs=1e-9)
        m.forward(q)
        pin.computeJointJacobians(m.model, m.data)
        dq = rng.normal(0.0, 0.01, m.nq)
        group = np.ones(m.nq, dtype=bool)
        ra_, ba, sa = fast.constraints(a, dq, group, SupervisorStatus())
        rb_, bb, sb = slow.constraints(b, dq, group, SupervisorStatus())
        assert len(ra_) == len(rb_) and sa == sb
        if min(r.distance_m for r in a.near.values()) > 0.0 if a.near else True:
            assert np.allclose(np.array(ra_).reshape(-1, m.nq), np.array(rb_).reshape(-1, m.nq), atol=1e-9)
            assert np.allclose(ba, bb, atol=1e-9)
            rows_compared += len(ra_)
    assert rows_compared > 250


def _push(m: RobotModel, presets: Presets, compiled: bool, ticks: int) -> list[tuple[np.ndarray, tuple]]:
    """The long arm pushed forward into the short arm (paper 5.2), then sideways along it, then back."""
    dt = 0.005
    sup = Supervisor(m, SafetyConfig(), dt, compiled=compiled)
    assert (sup.collision._compiled is not None) == compiled
    tel = TeleopController(m, presets, TeleopConfig(), dt)
    sup.seed(presets.configuration("folded", "folded"))
    assert sup.operator.arm(255, OperatorInput(stamp_s=0.0)).ok
    out = []
    for k in range(ticks):
        t = (k + 1) * dt
        x, y = (1.0, 0.0) if k < ticks // 2 else ((0.3, 0.8) if k < 3 * ticks // 4 else (-1.0, 0.0))
        inp = OperatorInput(stamp_s=t, x=x if k > 3 else 0.0, y=y if k > 3 else 0.0,
                            held=frozenset({"deadman"}) if k > 1 else frozenset(), seq=k)
        res = sup.tick(tel.step(inp, sup.q_setpoint), inp, t, 0.1)
        out.append((res.q_setpoint, tuple(sorted(map(str, res.status.codes)))))
    return out


def test_supervisor_runs_into_contact_give_the_same_setpoints_and_codes_on_both_paths(world):
    m, presets = world
    fast, slow = _push(m, presets, True, 800), _push(m, presets, False, 800)
    codes = set()
    for k, ((qa, ca), (qb, cb)) in enumerate(zip(fast, slow, strict=True)):
        assert ca == cb, f"tick {k}: codes {ca} vs {cb}"
        assert np.allclose(qa, qb, atol=1e-9), f"tick {k}: setpoints differ by {np.max(np.abs(qa - qb)):.2e}"
        codes |= set(ca)
    assert {"HALT_FOR_COLLISION", "DECELERATE_FOR_COLLISION"} & codes, f"the run never reached a contact: {codes}"
    assert np.max(np.abs(fast[-1][0] - fast[0][0])) > 0.1, "the arm did not move"
