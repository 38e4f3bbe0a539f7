"""The roadmap of the walled free space: preset switches come from it, random goals are reachable ones, a goal
in another part of the free space is refused with the arm, the blocker and the way out, and the roadmap is
cached under a key of everything it depends on."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from onboard.planning.config import PlannerConfig
from onboard.planning.dense_validation import validate_dense
from onboard.planning.errors import GoalNotConnectedError
from onboard.planning.planner import SwitchPlanner
from onboard.planning.random_configuration import random_safe_configuration
from onboard.planning.request import SwitchRequest
from onboard.planning.roadmap import Roadmap, RoadmapSettings
from onboard.planning.rrt_connect import seed_ompl
from onboard.planning.validity import StateValidity
from onboard.safety.config import SafetyConfig

seed_ompl(14)  # effective when no OMPL random number was drawn before in this process
NODES = 500


@pytest.fixture(scope="module")
def walled(model, presets, tmp_path_factory):
    s = SafetyConfig()
    pl = SwitchPlanner(model, presets, PlannerConfig(budget_s=30.0, roadmap_nodes=NODES, roadmap_cache=False),
                       s.threshold_m, s.ground_threshold_m, s)
    pl.max_states = 200_000  # the search budget that counts (the 30 s only backs it up)
    rm = pl.build_roadmap()
    return pl, rm, s


def other_part_goal(model, pl, presets, seed=4):
    rng = np.random.default_rng(seed)
    elbow = model.q_index("long_arm_elbow")
    while True:
        q = random_safe_configuration(model, pl.validity, rng, presets.configuration("folded", "folded"))
        if q[elbow] < -1.0:
            return q


def assert_safe_inside_walls(pl, path):
    oracle = StateValidity(pl.model, path.threshold_m, path.ground_threshold_m, pl.validity.walls,
                           check=pl.validity.check)
    check = validate_dense(oracle, path.waypoints, math.radians(0.5))   # exact distances and walls
    assert check.ok, check.describe()


def test_every_preset_pair_is_in_one_part_and_their_switches_come_from_the_roadmap(walled, presets):
    pl, rm, _ = walled
    pairs = [(a, b) for a in presets.names("long_arm") for b in presets.names("short_arm")]
    free = rm.free
    check = pl.validity.clear_check(0.005, 0.005).for_free_joints(pl.template(), free)
    parts = [rm.components(rm.connect(presets.configuration(*p)[free], check, 0.02, 12)) for p in pairs]
    assert set.intersection(*parts)
    for (a0, b0), (a1, b1) in zip(pairs, pairs[1:] + pairs[:1], strict=True):
        path = pl.plan(presets.configuration(a0, b0), SwitchRequest(long_arm=a1, short_arm=b1))
        assert path.method == "roadmap"
        assert np.allclose(path.waypoints[-1], presets.configuration(a1, b1))
        assert_safe_inside_walls(pl, path)


def test_random_goals_are_drawn_from_the_part_the_start_reaches_and_plan(walled, presets, model):
    pl, rm, _ = walled
    start = presets.configuration("folded", "folded")
    free = rm.free
    check = pl.validity.clear_check(0.005, 0.005).for_free_joints(start, free)
    reach = rm.components(rm.connect(start[free], check, 0.02, 12))
    for seed in range(6):
        path = pl.plan(start, SwitchRequest(random_seed=seed))
        assert rm.components(rm.connect(path.goal[free], check, 0.02, 12)) & reach
        assert_safe_inside_walls(pl, path)


def test_a_goal_in_the_other_part_is_refused_naming_the_arm_the_wall_and_the_way_out(walled, presets, model):
    pl, rm, s = walled
    goal = other_part_goal(model, pl, presets)
    with pytest.raises(GoalNotConnectedError) as e:
        pl.plan(presets.configuration("folded", "folded"), SwitchRequest(goal_q=goal))
    r = e.value.reason
    assert r.arms == ("long_arm",)
    assert r.blocker is not None and r.blocker.kind == "wall" and r.blocker.first == "long_arm_tool"
    assert r.joint == "long_arm_elbow" and r.start_range_rad[0] > r.goal_range_rad[1]
    assert "safety.long_arm_wall_lower_m" in str(e.value) and "long_arm_elbow" in str(e.value)


def test_the_same_goal_plans_once_the_walls_no_longer_separate_the_parts(walled, presets, model):
    """The refusal's way out works: with the long arm's walls wide enough for the elbow to straighten, the
    same goal is reached (no roadmap for these walls: the search alone)."""
    pl, _, s = walled
    goal = other_part_goal(model, pl, presets)
    wide = replace(s, long_arm_wall_lower_m=(-3.0, -3.0, -3.0), long_arm_wall_upper_m=(3.0, 3.0, 3.0))
    open_pl = SwitchPlanner(model, presets, replace(pl.config, roadmap_nodes=0), s.threshold_m,
                            s.ground_threshold_m, wide)
    open_pl.max_states = 400_000
    path = open_pl.plan(presets.configuration("folded", "folded"), SwitchRequest(goal_q=goal))
    assert_safe_inside_walls(open_pl, path)


def test_the_cache_returns_the_same_roadmap_and_its_key_follows_the_walls(walled, presets, model, tmp_path):
    pl, rm, s = walled
    path = tmp_path / "roadmap.npz"
    rm.save(path)
    back = Roadmap.load(path, rm.key)
    assert back is not None and np.array_equal(back.nodes, rm.nodes) and np.array_equal(back.edges, rm.edges)
    assert np.array_equal(back.component, rm.component)
    assert Roadmap.load(path, "another key") is None
    moved = replace(s, long_arm_wall_upper_m=(1.5, 0.65, 0.60))
    other = SwitchPlanner(model, presets, pl.config, s.threshold_m, s.ground_threshold_m, moved)
    assert other.roadmap_key() != pl.roadmap_key()
    assert SwitchPlanner(model, presets, pl.config, s.threshold_m, s.ground_threshold_m, s).roadmap_key() == rm.key


def test_roadmap_edges_are_clear_straight_motions_by_the_exact_distances(walled, model):
    pl, rm, s = walled
    walls = pl.validity.walls
    rng = np.random.default_rng(0)
    for k in rng.choice(len(rm.edges), size=min(40, len(rm.edges)), replace=False):
        a, b = rm.nodes[rm.edges[k]]
        for t in np.linspace(0.0, 1.0, 25):
            q = rm.template.copy()
            q[rm.free] = a + t * (b - a)
            robot, ground = model.min_distance_all(q)
            assert robot.distance_m >= s.threshold_m and ground.distance_m >= s.ground_threshold_m
            model.forward(q)
            assert np.max(walls.excess(walls.positions())) <= 0.0


def test_build_settings_are_a_budget_in_nodes(model, presets):
    s = SafetyConfig()
    pl = SwitchPlanner(model, presets, PlannerConfig(roadmap_nodes=60, roadmap_cache=False), s.threshold_m,
                       s.ground_threshold_m, s)
    pl.roadmap_settings = RoadmapSettings(nodes=60, seed=1)
    a = pl.build_roadmap()
    b = pl.build_roadmap()
    assert len(a.nodes) == 60 and np.array_equal(a.nodes, b.nodes) and np.array_equal(a.edges, b.edges)


def limited_start(model, presets, target_m):
    """Folded, the long arm's shoulder tipped forward until the closest pair is at about ``target_m``."""
    q = presets.configuration("folded", "folded")
    k = model.q_index("long_arm_shoulder")
    for a in np.linspace(q[k], q[k] + 1.2, 1200):
        q2 = q.copy()
        q2[k] = a
        if model.min_distance(q2, "long_arm").distance_m <= target_m:
            return q2
    raise AssertionError("no limited-zone start found")


def test_a_start_just_above_d0_gets_reachable_random_goals_and_paths(walled, model, presets):
    pl, rm, s = walled
    q0 = limited_start(model, presets, s.d0_m + 2e-4)
    d = model.min_distance_all(q0)[0].distance_m
    assert s.d0_m < d < s.d0_m + 5e-4
    for seed in range(4):
        path = pl.plan(q0, SwitchRequest(random_seed=seed))
        assert np.array_equal(path.waypoints[0], q0)
        assert_safe_inside_walls(pl, path)


# reached by a teleop session of bench/bench_planner.py (start 145 of 300): the long arm's upper arm 0.0401 m
# from the short arm's yaw link, just above d0, no roadmap node in a straight line from it
HEMMED_IN = [0.0, 0.323475513757, 1.636682101651, 0.088563238373, -0.449701108868, 1.461166584378, 0.24672024833,
             0.0, 0.0, 0.049227019632, 1.124180365066, 0.318558427467, -0.521576226459, 0.950967664558,
             0.091912690034, 0.0]


def test_a_start_hemmed_in_at_d0_joins_the_roadmap_through_a_short_search(walled, model, presets):
    pl, rm, s = walled
    q0 = np.array(HEMMED_IN)
    assert s.d0_m < model.min_distance_all(q0)[0].distance_m < s.d0_m + 2e-4
    path = pl.plan(q0, SwitchRequest(random_seed=20261357))
    assert path.method == "roadmap" and np.array_equal(path.waypoints[0], q0)
    assert_safe_inside_walls(pl, path)


def test_join_searches_to_the_nearest_nodes_when_no_straight_motion_reaches_one(walled, model, presets):
    pl, rm, s = walled
    from onboard.planning.rrt_connect import JointBox

    q0 = presets.configuration("extended", "extended")
    free = rm.free
    check = pl.validity.clear_check(0.005, 0.005).for_free_joints(q0, free)
    box = JointBox(free, model.lower[free], model.upper[free])
    x0 = q0[free] + 1e-3   # not a node itself
    assert rm.join(x0, check, 0.02, 0)[0] == []   # no straight motion tried
    nodes, path = rm.join(x0, check, 0.02, 0, box, search_s=10.0)
    assert len(nodes) == 1 and np.allclose(path[0], x0) and np.allclose(path[-1], rm.nodes[nodes[0]])
    for a, b in zip(path[:-1], path[1:], strict=True):
        assert check.motion_ok(a, b, 0.02)


def test_with_a_closed_gripper_and_a_raised_flipper_switches_still_come_from_the_roadmap(walled, model, presets):
    """Other grippers and flippers than the roadmap's: its paths are proposals, re-checked with the real values."""
    pl, rm, s = walled
    q0 = presets.configuration("folded", "folded")
    q0[model.q_index("long_arm_gripper")] = 0.04
    q0[model.q_index("front_flipper")] = 0.5
    assert not rm.matches(q0)
    path = pl.plan(q0, SwitchRequest(long_arm="extended", short_arm="extended"))
    assert path.method == "roadmap"
    assert np.all(path.waypoints[:, model.q_index("long_arm_gripper")] == 0.04)
    assert np.all(path.waypoints[:, model.q_index("front_flipper")] == 0.5)
    assert_safe_inside_walls(pl, path)
