"""The whole-robot distance queries the planner uses agree with the per-arm ones the supervisor uses, on each
robot the suite runs on (``robot``)."""

import numpy as np


def test_min_distance_all_equals_minimum_of_per_arm_min_distance(robot):
    model, _ = robot
    rng = np.random.default_rng(41)
    for _ in range(150):
        q = model.random_q(rng)
        robot, ground = model.min_distance_all(q)
        per_arm = [model.min_distance(q, a) for a in model.arms]
        per_arm_ground = [model.min_distance(q, a, ground=True) for a in model.arms]
        assert abs(robot.distance_m - min(r.distance_m for r in per_arm)) < 1e-8
        assert abs(ground.distance_m - min(r.distance_m for r in per_arm_ground)) < 1e-8
        assert ground.body_other == "ground"


def test_is_clear_is_in_collision_negated_away_from_the_boundary(robot):
    model, _ = robot
    rng = np.random.default_rng(42)
    checked = 0
    for _ in range(300):
        q = model.random_q(rng)
        robot, ground = model.min_distance_all(q)
        if min(abs(robot.distance_m - 0.05), abs(ground.distance_m - 0.02)) < 1e-6:
            continue  # GJK tolerance at the boundary
        assert model.is_clear(q, 0.05, 0.02) == (not model.in_collision(q, 0.05, 0.02))
        checked += 1
    assert checked > 250
