"""Ruckig rest-to-rest timing stays on the validated polyline and within velocity/acceleration limits."""

import numpy as np
import pytest

from onboard.planning.time_parameterization import TimeParameterizationError, parameterize


def test_trajectory_follows_each_segment_exactly_within_limits_and_at_rest_at_vertices():
    rng = np.random.default_rng(3)
    w = rng.uniform(-1.5, 1.5, size=(4, 12))
    vmax = rng.uniform(0.4, 1.5, 12)
    amax = np.full(12, 1.0)
    traj = parameterize(w, vmax, amax, 20.0)
    assert len(traj.segments) == 3
    for t in np.linspace(0.0, traj.duration_s, 1500):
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


def test_non_positive_limits_are_refused():
    with pytest.raises(TimeParameterizationError):
        parameterize(np.zeros((2, 3)) + [[0, 0, 0], [1, 1, 1]], 0.0, 1.0, 1.0)
