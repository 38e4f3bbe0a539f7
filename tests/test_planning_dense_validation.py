"""Dense re-validation checks every 0.5 deg and catches a segment whose end points are clear but whose middle
is not; on each robot the suite runs on (``robot``)."""

import math

import numpy as np

from onboard.planning.dense_validation import densify, segment_steps, validate_dense
from onboard.planning.validity import StateValidity
from tests.robots import start_configuration


def test_densify_never_moves_a_joint_more_than_the_step():
    rng = np.random.default_rng(1)
    step = math.radians(0.5)
    w = rng.uniform(-2, 2, size=(5, 12))
    d = densify(w, step)
    assert np.max(np.abs(np.diff(d, axis=0))) <= step + 1e-12
    assert np.allclose(d[0], w[0]) and np.allclose(d[-1], w[-1])
    assert len(d) == 1 + sum(segment_steps(a, b, step) for a, b in zip(w[:-1], w[1:], strict=True))


def test_segment_with_clear_ends_and_a_colliding_middle_is_rejected(robot):
    model, presets = robot
    validity = StateValidity(model)
    rng = np.random.default_rng(7)
    base = start_configuration(presets, model)
    idx = model.planning_q_indices
    found = None
    for k in range(40_000):   # 0.6 rad segments; then between independent states (a robot whose arms seldom meet)
        a, b = base.copy(), base.copy()
        a[idx] = rng.uniform(model.lower[idx], model.upper[idx])
        b[idx] = (a[idx] + rng.uniform(-0.6, 0.6, size=len(idx)) if k < 20_000
                  else rng.uniform(model.lower[idx], model.upper[idx]))
        if not (model.within_limits(b) and validity.violation(a) is None and validity.violation(b) is None):
            continue
        if validity.violation(0.5 * (a + b)) is not None:
            found = (a, b)
            break
    assert found is not None
    a, b = found
    check = validate_dense(validity, np.array(found), math.radians(0.5))
    assert not check.ok and check.bad_segment == 0
    # the state it names lies strictly inside the segment, and the pair and distance it reports are the exact
    # closest pair there (an independent evaluation), below that pair's threshold
    s = float((check.bad_q - a) @ (b - a) / ((b - a) @ (b - a)))
    assert 0.0 < s < 1.0 and np.allclose(check.bad_q, a + s * (b - a), atol=1e-12)
    robot, ground = model.min_distance_all(check.bad_q)
    exact = robot if robot.distance_m < 0.05 else ground
    assert exact.distance_m < (0.02 if exact.body_other == "ground" else 0.05)
    assert check.bad_pair == exact.pair and abs(check.bad_distance_m - exact.distance_m) < 1e-9
    assert "below the threshold" in check.describe()


def test_clear_path_reports_its_closest_distances(robot):
    model, presets = robot
    validity = StateValidity(model)
    q = start_configuration(presets, model)
    check = validate_dense(validity, np.array([q, q]), math.radians(0.5))
    robot, ground = model.min_distance_all(q)
    assert check.ok and check.n_states == 2
    assert abs(check.min_robot_distance_m - robot.distance_m) < 1e-8
