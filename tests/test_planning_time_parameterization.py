"""Ruckig rest-to-rest timing stays on the validated polyline and within velocity/acceleration limits; on each
robot the suite runs on (``robot``), the planner's own trajectories keep within that robot's scaled limits."""

import numpy as np
import pytest

from onboard.planning import PlannerConfig, SwitchPlanner, SwitchRequest
from onboard.planning.random_configuration import random_safe_configuration
from onboard.planning.time_parameterization import TimeParameterizationError, parameterize
from tests.robots import start_configuration


def assert_follows_each_segment_within_limits(traj, w, vmax, amax, samples=1500):
    for t in np.linspace(0.0, traj.duration_s, samples):
        p, v, a = traj.sample(t)
        i = traj.segment_at(t)
        qa, qb = w[i], w[i + 1]
        d = qb - qa
        s = float((p - qa) @ d / (d @ d))
        assert -1e-9 <= s <= 1 + 1e-9
        assert np.max(np.abs(p - (qa + s * d))) < 1e-12  # exactly on the segment
        assert np.all(np.abs(v) <= vmax + 1e-9)
        assert np.all(np.abs(a) <= amax + 1e-9)
    for t in list(traj.segment_start_s) + [traj.duration_s]:
        _, v, a = traj.sample(t)
        assert np.max(np.abs(v)) < 1e-9 and np.max(np.abs(a)) < 1e-9
    assert np.allclose(traj.position(traj.duration_s), w[-1], atol=1e-12)
    assert np.allclose(traj.position(0.0), w[0], atol=1e-12)


def test_trajectory_follows_each_segment_exactly_within_limits_and_at_rest_at_vertices():
    rng = np.random.default_rng(3)
    w = rng.uniform(-1.5, 1.5, size=(4, 12))
    vmax = rng.uniform(0.4, 1.5, 12)
    amax = np.full(12, 1.0)
    traj = parameterize(w, vmax, amax, 20.0)
    assert len(traj.segments) == 3
    assert_follows_each_segment_within_limits(traj, w, vmax, amax)


def test_non_positive_limits_are_refused():
    with pytest.raises(TimeParameterizationError):
        parameterize(np.zeros((2, 3)) + [[0, 0, 0], [1, 1, 1]], 0.0, 1.0, 1.0)


def test_planned_switches_keep_the_robots_scaled_limits(robot):
    """Every arm from its start preset to its second one, and to a seeded random safe configuration: the
    trajectory the planner returns runs on its waypoints within velocity_scaling x the robot's URDF velocity
    limits and acceleration_scaling x the acceleration limit, and it is time-optimal enough that some joint
    reaches one of them."""
    model, presets = robot
    cfg = PlannerConfig(budget_s=30.0)
    pl = SwitchPlanner(model, presets, cfg)
    pl.max_states = 200_000
    vmax = cfg.velocity_scaling * model.velocity_limit
    amax = np.full(model.nq, cfg.acceleration_scaling * cfg.acceleration_limit_rad_s2)
    start = start_configuration(presets, model)
    second = {a: next(n for n in presets.in_order(a) if n != presets.start(a)) for a in model.arms}
    q_random = random_safe_configuration(model, pl.validity, np.random.default_rng(8), start)
    for request in (SwitchRequest(presets=second), SwitchRequest(goal_q=q_random)):
        path = pl.plan(start, request)
        traj = path.trajectory
        assert np.array_equal(traj.waypoints, path.waypoints)
        assert_follows_each_segment_within_limits(traj, path.waypoints, vmax, amax, 600)
        peak = max(
            max(np.max(np.abs(v) / vmax), np.max(np.abs(a) / amax))
            for v, a in (traj.sample(t)[1:] for t in np.linspace(0.0, traj.duration_s, 600))
        )
        assert peak > 0.98
