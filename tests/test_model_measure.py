"""The compiled collision measure (``CompiledMeasure``, ``vk_measure``: issue 14 item 2) against the Python path
the supervisor uses today (``RobotModel.near_pairs_pruned`` / ``min_distance`` / ``last_pair_results`` and
``SelfCollision.gradient``), on 1,000 seeded configurations, and its gradient against central finite differences of
coal's exact distance (an oracle that shares no Jacobian code with either); on each robot the suite runs on
(``robot``: ours, and Baxter as published, whose meshes the kernel measures as convex parts).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from onboard.model.collision_check import CompiledMeasure
from onboard.model.native.build import load_kernel
from onboard.model.presets import Presets
from onboard.model.robot_model import RobotModel
from onboard.safety.config import SafetyConfig
from onboard.safety.self_collision import SelfCollision
from tests.robots import preset_combinations

pytestmark = pytest.mark.skipif(load_kernel() is None, reason="no C++ compiler: the kernel is not built")

HORIZON_M = SafetyConfig().collision_watch_m


@pytest.fixture(scope="module")
def model(robot) -> RobotModel:
    return robot[0]


@pytest.fixture(scope="module")
def presets(robot) -> Presets:
    return robot[1]


@pytest.fixture(scope="module")
def measure(model) -> CompiledMeasure:
    return CompiledMeasure(model)


def _configurations(model: RobotModel, presets: Presets, n: int) -> list[np.ndarray]:
    """Half uniform in the joint limits, half around the presets (arms folded and near each other)."""
    rng = np.random.default_rng(20261218)
    base = preset_combinations(model, presets, by_name=True)
    out = [model.random_q(rng) for _ in range(n // 2)]
    out += [np.clip(base[k % len(base)] + rng.normal(0.0, 0.3, model.nq), model.lower, model.upper)
            for k in range(n - n // 2)]
    return out


def _python_near(model: RobotModel, q: np.ndarray, horizon: float) -> dict:
    near = {}
    for arm in model.arms:
        for r in model.near_pairs_pruned(q, arm, horizon):
            near.setdefault(r.pair_index, r)
        model.min_distance(q, arm, ground=True)
        for r in model.last_pair_results(arm, list(model.group_ground_pairs[arm]), ground=True):
            if r.distance_m < horizon:
                near.setdefault(r.pair_index, r)
    return near


def _tolerances(model: RobotModel) -> tuple[float, float, float]:
    """(distance, witness point, gradient) agreement of two GJK runs on this robot's shapes. Primitives: to
    1e-9 / 1e-7 / 1e-9. Convex parts (a mesh robot): GJK stops within its 1e-6 m tolerance (measured on Baxter,
    300 configurations: distances within 0.9 um), and two faces nearly parallel have no unique witness points:
    0.27 mm apart, gradients within 0.018 (each a valid one: the next test checks them against finite
    differences)."""
    convex = any("Convex" in type(o.geometry).__name__ for o in model.geom.geometryObjects)
    return (2e-6, 5e-4, 3e-2) if convex else (1e-9, 1e-7, 1e-9)


def test_compiled_measure_finds_the_same_pairs_distances_points_and_gradients_as_the_python_path(model, presets,
                                                                                                 measure):
    sc = SelfCollision(model, SafetyConfig(), 0.005)
    tol_d, tol_pt, tol_gr = _tolerances(model)
    compared = with_gradient = 0
    for q in _configurations(model, presets, 1000):
        near, closest = measure.measure(q, HORIZON_M)
        got = {e.pair_index: e for e in near}
        want = _python_near(model, q, HORIZON_M)
        # a pair within 1e-7 m of the horizon may fall on either side (GJK tolerance)
        differ = {k for k in set(got) ^ set(want)
                  if abs((got[k] if k in got else want[k]).distance_m - HORIZON_M) > max(1e-7, tol_d)}
        assert not differ, f"pairs within {HORIZON_M} m differ at q={q.tolist()}: {sorted(differ)}"
        model.forward(q)
        pin.computeJointJacobians(model.model, model.data)
        cache: dict = {}
        for k in set(got) & set(want):
            e, r = got[k], want[k]
            assert e.distance_m == pytest.approx(r.distance_m, abs=tol_d)
            p = model.geom.collisionPairs[k]
            first_is_arm = r.geom_arm == p.first
            pa, po = (e.point_first, e.point_second) if first_is_arm else (e.point_second, e.point_first)
            # penetrating pairs (random configurations in collision): EPA's witness points agree to its tolerance
            tol_p, tol_g = (tol_pt, tol_gr) if e.distance_m >= 0.0 else (max(1e-4, tol_pt), max(1e-3, tol_gr))
            assert np.allclose(pa, r.point_arm, atol=tol_p) and np.allclose(po, r.point_other, atol=tol_p)
            g = sc.gradient(r, cache)
            assert (g is None) == (e.gradient is None)
            if g is not None:
                assert np.allclose(e.gradient, g, atol=tol_g), (k, e.gradient, g)
                with_gradient += 1
            compared += 1
        for arm in model.arms:
            for ground in (False, True):
                assert closest[(arm, ground)].distance_m == pytest.approx(
                    model.min_distance(q, arm, ground=ground).distance_m, abs=tol_d)
    assert compared > 5000 and with_gradient > 5000, (compared, with_gradient)


def test_compiled_gradient_is_the_derivative_of_the_exact_distance(model, presets, measure):
    """Central differences (h = 1e-5 rad) of coal's distance of the pair (GJK at tolerance 1e-12), moved by one
    joint at a time."""
    gd = pin.GeometryData(model.geom)
    for req in gd.distanceRequests:
        req.gjk_tolerance = 1e-12
    checked = 0
    for q in _configurations(model, presets, 60):
        near, _ = measure.measure(q, HORIZON_M)
        for e in near[:4]:
            if e.gradient is None or e.distance_m < 1e-3:
                continue
            h = 1e-5
            fd = np.zeros(model.nq)
            for j in range(model.nq):
                d = []
                for s in (h, -h):
                    qq = q.copy()
                    qq[j] += s
                    pin.updateGeometryPlacements(model.model, model.data, model.geom, gd, qq)
                    d.append(pin.computeDistance(model.geom, gd, e.pair_index).min_distance)
                fd[j] = (d[0] - d[1]) / (2 * h)
            # a wrong joint or a sign is off by ~0.1
            assert np.allclose(e.gradient, fd, atol=1e-3), (e.pair_index, e.gradient, fd)
            checked += 1
    assert checked >= 50


def test_non_finite_configuration_is_left_to_the_caller(model, measure):
    q = np.zeros(model.nq)
    q[3] = np.nan
    assert measure.measure(q, HORIZON_M) is None
