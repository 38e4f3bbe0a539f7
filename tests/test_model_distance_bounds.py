"""The pruned distance queries (sphere bounds + branch and bound) give what evaluating every pair gives, on
each robot the suite runs on (``robot``: ours, and Baxter as published with its meshes as convex parts)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from tests.robots import preset_combinations


def _all_pairs(model, arm, q):
    gd = model._masked_data(model.robot_pairs[arm])
    k = int(pin.computeDistances(model.model, model.data, model.geom, gd, q))
    d = np.array([gd.distanceResults[p].min_distance for p in model.robot_pairs[arm]])
    return k, gd.distanceResults[k].min_distance, d


def test_sphere_bound_of_every_pair_is_below_its_exact_distance(robot):
    model, _ = robot
    rng = np.random.default_rng(7)
    for i in range(80):
        q = model.random_q(rng) * (0.3 if i % 2 else 1.0)   # compact and spread-out configurations
        for arm in model.arms:
            _, _, d = _all_pairs(model, arm, q)
            model.forward(q)
            lb = model.pair_lower_bounds(q)[model.robot_pairs[arm]]
            assert np.all(lb <= d + 1e-12)
            assert np.all(np.isneginf(lb[d < 0.0])), "penetrating pairs carry no bound"


def test_min_distance_returns_the_same_pair_and_distance_as_every_pair_evaluated(robot):
    model, presets = robot
    rng = np.random.default_rng(8)
    qs = [model.random_q(rng) * (0.3 if i % 2 else 1.0) for i in range(150)]
    qs += preset_combinations(model, presets)
    for q in qs:
        for arm in model.arms:
            k, d, _ = _all_pairs(model, arm, q)
            r = model.min_distance(q, arm)
            assert r.pair_index == k
            assert r.distance_m == d


def test_watched_pairs_skipped_by_the_last_query_are_evaluated_exactly(robot):
    model, presets = robot
    q = presets.full_configuration({a: presets.start(a) for a in model.arms})
    arm = model.arms[0]
    r = model.min_distance(q, arm)
    skipped = [k for k in model.robot_pairs[arm] if k not in model._evaluated[id(model._data_robot[arm])]]
    assert skipped, "the bound prunes pairs at the start presets"
    _, _, d = _all_pairs(model, arm, q)
    exact = dict(zip(model.robot_pairs[arm], d, strict=True))
    model.min_distance(q, arm)
    got = model.last_pair_results(arm, skipped[:10] + [r.pair_index])
    for res in got:
        assert res.distance_m == exact[res.pair_index]


def test_is_clear_matches_the_unpruned_collision_query(robot):
    model, _ = robot
    rng = np.random.default_rng(9)
    for _ in range(200):
        q = model.random_q(rng) * 0.6
        expected = not model.in_collision(q, 0.05, 0.02)
        pair, ground = model.min_distance_all(q)
        if min(abs(pair.distance_m - 0.05), abs(ground.distance_m - 0.02)) < 1e-6:
            continue
        assert model.is_clear(q, 0.05, 0.02) == expected


def test_near_pairs_pruned_finds_exactly_the_pairs_and_distances_of_the_exhaustive_query(robot):
    """The supervisor's watched pairs (sphere bounds, then exact distances) = every pair within the horizon by
    the collision query with the horizon as security margin."""
    model, _ = robot
    rng = np.random.default_rng(21)
    for _ in range(300):
        q = model.random_q(rng)
        for arm in model.arms:
            for h in (0.05, 0.1, 0.25):
                a = {r.pair_index: r.distance_m for r in model.near_pairs(q, arm, h)}
                b = {r.pair_index: r.distance_m for r in model.near_pairs_pruned(q, arm, h)}
                assert set(a) == set(b), (arm, h, set(a) ^ set(b))
                for k in a:
                    assert abs(a[k] - b[k]) < 1e-6
