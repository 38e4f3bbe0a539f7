"""The roadmap of the walled free space: preset switches come from it, random goals are reachable ones, a goal
in another part of the free space is refused with the arm, the blocker and the way out, and the roadmap is
cached under a key of everything it depends on; on each robot the suite runs on (``robot``).

Where a test needs walls that split the free space into parts (:func:`separation`): ours has them (its long
arm's elbow is bent one way or the other, and straightening it takes the tool outside its walls); the four-arm
robot's walls do not split it, so its first arm gets the largest cube around its tool at the start that does
(0.25 m: its corners are nearer to the shoulder than the tool gets with the elbow bent less than 0.96 rad, so
the elbow cannot change sides inside it); Baxter is skipped there (:data:`NOT_SEPARABLE`). The starts at d0 are
found per robot by a seeded search with the model's own distance queries (:func:`start_near_d0`)."""

from __future__ import annotations

import math
from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest

from onboard.model.collision_check import PythonClearanceCheck
from onboard.planning.config import PlannerConfig
from onboard.planning.dense_validation import WALL_TOLERANCE_M, validate_dense
from onboard.planning.errors import GoalNotConnectedError
from onboard.planning.planner import SwitchPlanner
from onboard.planning.random_configuration import random_safe_configuration
from onboard.planning.request import SwitchRequest
from onboard.planning.roadmap import Roadmap, RoadmapSettings
from onboard.planning.rrt_connect import JointBox, seed_ompl
from onboard.planning.validity import StateValidity
from onboard.safety.config import WallBox
from onboard.safety.walls import Walls
from onboard.service.service_params import params_for
from tests.robots import ROBOTS, load_robot, preset_combinations, robot_fixtures, robot_safety

model, presets = robot_fixtures()   # each robot's model and presets (the ``robot`` fixture)

seed_ompl(14)  # effective when no OMPL random number was drawn before in this process
NODES = 500
ARM_NODES = 300  # the roadmap of one arm alone that finds the walls' parts (:func:`separation`)

NOT_SEPARABLE = {
    "baxter": "Baxter's arms have seven joints: inside a box of its tool the elbow (e1, [-0.05, 2.62] rad) bends "
    "one way only and the wrist (w1) flips through a straight wrist wherever the tool reaches with one; its "
    "own walls leave one part (roadmap of 500: 499 + 1), and the parts of a 0.1 m cube around the untucked "
    "tool (the left arm's roadmap alone: 207, 51 and 40 of 300 nodes) are joined by RRT-Connect in 10-13 s: "
    "narrow passages, not separate parts, so a refusal there would be the roadmap's miss",
}
NOT_HEMMED = {
    "baxter": "Baxter's free space is open around its states at d0 (its grippers near the pedestal or the torso): "
    "at 13 starts just above d0 (100 seeded lines between random safe configurations) 5 to 12 of the 12 "
    "nearest roadmap nodes were reachable in a straight line (ours: none at 3 of 24); no hemmed-in start to "
    "find in a test's time",
}


def robot_name(model) -> str:
    return next(n for n in ROBOTS if load_robot(n)[0] is model)


@pytest.fixture(scope="module")
def safety(model):
    return robot_safety(model)


def start_q(model, presets) -> np.ndarray:
    """Each arm in its start preset, the grippers as the roadmap's template has them (closed)."""
    return presets.full_configuration({a: presets.start(a) for a in model.arms}, open_grippers=False)


def with_wall_box(s, arm, lower, upper):
    """``s`` with ``arm``'s wall box replaced: our arms' keys, another robot's ``arm_walls`` table."""
    lower, upper = tuple(float(x) for x in lower), tuple(float(x) for x in upper)
    if arm in s.arm_walls:
        return replace(s, arm_walls={**s.arm_walls, arm: WallBox(lower, upper)})
    return replace(s, **{f"{arm}_wall_lower_m": lower, f"{arm}_wall_upper_m": upper})


def walled_planner(model, presets, s):
    pl = SwitchPlanner(
        model,
        presets,
        PlannerConfig(budget_s=30.0, roadmap_nodes=NODES, roadmap_cache=False),
        s.threshold_m,
        s.ground_threshold_m,
        s,
    )
    pl.max_states = 200_000  # the search budget that counts (the 30 s only backs it up)
    return pl, pl.build_roadmap()


@pytest.fixture(scope="module")
def walled(model, presets, safety):
    pl, rm = walled_planner(model, presets, safety)
    return pl, rm, safety


def arm_alone(model, s, arm, q0):
    """(roadmap, check) of ``arm`` alone inside ``s``'s walls, the other arms where ``q0`` has them."""
    idx = np.array(model.arm_q_indices[arm])
    validity = StateValidity(model, s.threshold_m, s.ground_threshold_m, Walls(model, s, 0.005))
    check = validity.clear_check(0.005, 0.005).for_free_joints(q0, idx)
    rm = Roadmap.build(
        check, model.lower[idx] + 0.02, model.upper[idx] - 0.02, [q0[idx]], RoadmapSettings(nodes=ARM_NODES), 0.02
    )
    return rm, check


def separation(model, presets, s):
    """(walls, arm, the arm's roadmap alone, its check, the start's part, another part): ``s`` if one arm's own
    walls split its free space (the arm alone: a second part of at least a tenth of the nodes besides the
    start's), else ``s`` with the first arm's box replaced by the largest cube around its tool at the start
    (half-size 0.45 m down to 0.1 m) that does."""
    q0 = start_q(model, presets)

    def split(s2, arm):
        rm, check = arm_alone(model, s2, arm, q0)
        mine = int(rm.component[0])  # the start is the first node
        others = [c for c, n in rm.component_sizes.items() if c != mine and n >= 0.1 * len(rm.nodes)]
        return (s2, arm, rm, check, mine, others[0]) if others else None

    for arm in model.arms:
        found = split(s, arm)
        if found:
            return found
    arm = model.arms[0]
    tool = model.tool_position_in_arm_base(arm, q0)
    for h in np.arange(0.45, 0.099, -0.05):
        found = split(with_wall_box(s, arm, tool - h, tool + h), arm)
        if found:
            return found
    raise AssertionError(f"no cube around {arm}'s tool splits its free space")


@pytest.fixture(scope="module")
def separated(model, presets, request):
    """(planner, roadmap, walls, arm, other-part predicate) for walls that split the free space."""
    if robot_name(model) in NOT_SEPARABLE:
        pytest.skip(NOT_SEPARABLE[robot_name(model)])
    pl, rm, s = request.getfixturevalue("walled")
    s2, arm, arm_rm, arm_check, mine, other = separation(model, presets, s)
    if s2 != s:
        pl, rm = walled_planner(model, presets, s2)
    idx = np.array(model.arm_q_indices[arm])

    def in_other_part(q):
        """``arm``'s posture in ``q`` joins its roadmap alone in the other part and not in the start's."""
        parts = arm_rm.components(arm_rm.connect(np.asarray(q)[idx], arm_check, 0.02, 12))
        return other in parts and mine not in parts

    return pl, rm, s2, arm, in_other_part


@pytest.fixture(scope="module")
def split_or_own(walled, model, request):
    """(planner, roadmap, walls): those of :func:`separated` where the robot has walls that split its free space,
    else its own (Baxter)."""
    if robot_name(model) in NOT_SEPARABLE:
        return walled
    return request.getfixturevalue("separated")[:3]


def other_part_goal(model, pl, presets, in_other_part, seed=4):
    rng = np.random.default_rng(seed)
    for _ in range(2000):
        q = random_safe_configuration(model, pl.validity, rng, start_q(model, presets))
        if in_other_part(q):
            return q
    raise AssertionError("no goal in the other part in 2000 random safe configurations")


def assert_safe_inside_walls(pl, path):
    oracle = StateValidity(
        pl.model, path.threshold_m, path.ground_threshold_m, pl.validity.walls, check=pl.validity.check
    )
    check = validate_dense(oracle, path.waypoints, math.radians(0.5))  # exact distances and walls
    assert check.ok, check.describe()


def test_every_preset_pair_is_in_one_part_and_their_switches_come_from_the_roadmap(walled, model, presets):
    pl, rm, _ = walled
    names: list[dict[str, str]] = [{}]  # every combination of the arms' presets, as preset_combinations's
    for a in model.arms:
        names = [{**c, a: n} for c in names for n in presets.names(a)]
    combos = preset_combinations(model, presets, by_name=True)
    assert all(np.array_equal(presets.full_configuration(c), q) for c, q in zip(names, combos, strict=True))
    free = rm.free
    check = pl.validity.clear_check(0.005, 0.005).for_free_joints(pl.template(), free)
    parts = [rm.components(rm.connect(q[free], check, 0.02, 12)) for q in combos]
    assert set.intersection(*parts)
    for q0, q1, goal in zip(combos, combos[1:] + combos[:1], names[1:] + names[:1], strict=True):
        path = pl.plan(q0, SwitchRequest(presets=goal))
        assert path.method == "roadmap"
        assert np.allclose(path.waypoints[-1], q1)
        assert_safe_inside_walls(pl, path)


def test_random_goals_are_drawn_from_the_part_the_start_reaches_and_plan(split_or_own, presets, model):
    """Inside walls that split the free space (Baxter: its own), so that a goal from another part would be
    refused."""
    pl, rm, _ = split_or_own
    start = start_q(model, presets)
    free = rm.free
    check = pl.validity.clear_check(0.005, 0.005).for_free_joints(start, free)
    reach = rm.components(rm.connect(start[free], check, 0.02, 12))
    for seed in range(6):
        path = pl.plan(start, SwitchRequest(random_seed=seed))
        assert rm.components(rm.connect(path.goal[free], check, 0.02, 12)) & reach
        assert_safe_inside_walls(pl, path)


def test_a_goal_in_the_other_part_is_refused_naming_the_arm_the_wall_and_the_way_out(separated, presets, model):
    pl, rm, s, arm, in_other_part = separated
    goal = other_part_goal(model, pl, presets, in_other_part)
    with pytest.raises(GoalNotConnectedError) as e:
        pl.plan(start_q(model, presets), SwitchRequest(goal_q=goal))
    r = e.value.reason
    tool = model.description.arm(arm).tool_frame
    assert r.arms == (arm,)
    assert r.blocker is not None and r.blocker.kind == "wall" and r.blocker.first == tool
    # the joint that separates the parts is the arm's, its ranges in the two parts apart, the goal's value nearer
    # to the goal's
    joints = [model.joint_names[i] for i in model.arm_q_indices[arm]]
    assert r.joint in joints, (r.joint, joints)
    assert r.start_range_rad[0] > r.goal_range_rad[1] or r.goal_range_rad[0] > r.start_range_rad[1]
    g = goal[model.q_index(r.joint)]
    assert abs(g - np.mean(r.goal_range_rad)) < abs(g - np.mean(r.start_range_rad))
    assert r.joint in str(e.value) and f"widen the {arm} walls" in str(e.value)


def wall_keys(model, arm) -> set[str]:
    """The configuration keys of ``arm``'s wall box, as the service's parameter table gives them."""
    table = params_for(SimpleNamespace(robot=SimpleNamespace(arms=model.arms)))
    return {f"{sec}.{key}" for name, (sec, key, _) in table.items() if name.startswith("WALL_") and arm in key}


def test_the_refusal_names_the_keys_of_the_arms_walls(separated, presets, model):
    pl, rm, s, arm, in_other_part = separated
    goal = other_part_goal(model, pl, presets, in_other_part)
    with pytest.raises(GoalNotConnectedError) as e:
        pl.plan(start_q(model, presets), SwitchRequest(goal_q=goal))
    keys = wall_keys(model, arm)
    assert len(keys) == 2 and all(k in e.value.reason.resolution for k in keys), (keys, e.value.reason.resolution)


def test_the_same_goal_plans_once_the_walls_no_longer_separate_the_parts(separated, presets, model):
    """The refusal's way out works: with the arm's walls wide enough for it to pass from one part to the other,
    the same goal is reached (no roadmap for these walls: the search alone)."""
    pl, _, s, arm, in_other_part = separated
    goal = other_part_goal(model, pl, presets, in_other_part)
    wide = with_wall_box(s, arm, (-3.0, -3.0, -3.0), (3.0, 3.0, 3.0))
    open_pl = SwitchPlanner(
        model, presets, replace(pl.config, roadmap_nodes=0), s.threshold_m, s.ground_threshold_m, wide
    )
    open_pl.max_states = 400_000
    path = open_pl.plan(start_q(model, presets), SwitchRequest(goal_q=goal))
    assert_safe_inside_walls(open_pl, path)


def test_the_cache_returns_the_same_roadmap_and_its_key_follows_the_walls(walled, presets, model, tmp_path):
    pl, rm, s = walled
    path = tmp_path / "roadmap.npz"
    rm.save(path)
    back = Roadmap.load(path, rm.key)
    assert back is not None and np.array_equal(back.nodes, rm.nodes) and np.array_equal(back.edges, rm.edges)
    assert np.array_equal(back.component, rm.component)
    assert Roadmap.load(path, "another key") is None
    for arm in model.arms:  # any arm's wall moved by 5 cm gives another key
        lo, hi = s.wall_box(arm)
        moved = with_wall_box(s, arm, lo, (hi[0], hi[1], hi[2] - 0.05))
        other = SwitchPlanner(model, presets, pl.config, s.threshold_m, s.ground_threshold_m, moved)
        assert other.roadmap_key() != pl.roadmap_key(), arm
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


def test_build_settings_are_a_budget_in_nodes(model, presets, safety):
    s = safety
    pl = SwitchPlanner(
        model, presets, PlannerConfig(roadmap_nodes=30, roadmap_cache=False), s.threshold_m, s.ground_threshold_m, s
    )
    pl.roadmap_settings = RoadmapSettings(nodes=30, seed=1)
    a = pl.build_roadmap()
    b = pl.build_roadmap()
    assert len(a.nodes) == 30 and np.array_equal(a.nodes, b.nodes) and np.array_equal(a.edges, b.edges)


def test_a_build_beside_planning_with_the_pure_python_check_is_this_robots_roadmap(model, presets, safety):
    """Without the compiled kernel, a build beside planning (``separate``: the switch's roadmap thread, when the
    child process could not build) gets a model of its own: this robot's, with its pairs."""
    s = safety
    pl = SwitchPlanner(
        model, presets, PlannerConfig(roadmap_nodes=20, roadmap_cache=False), s.threshold_m, s.ground_threshold_m, s
    )
    walls = pl.validity.walls
    pl.validity = StateValidity(
        model, s.threshold_m, s.ground_threshold_m, walls, check=PythonClearanceCheck(model, walls)
    )
    pl.roadmap_settings = RoadmapSettings(nodes=20, seed=1)
    rm = pl.build_roadmap(separate=True, use_cache=False)
    assert rm is not None and len(rm.nodes) == 20
    for x in rm.nodes:  # clear by this robot's exact distances (its own pairs)
        q = rm.template.copy()
        q[rm.free] = x
        robot, ground = model.min_distance_all(q)
        assert robot.distance_m >= s.threshold_m and ground.distance_m >= s.ground_threshold_m


def start_near_d0(model, pl, presets, target_m, seed=0, accept=lambda q: True, tries=400):
    """A start whose closest robot pair is just above ``target_m`` (by less than 5e-5 m): seeded straight lines
    between two random safe configurations (inside the walls), bisected where the model's own distance
    (``min_distance_all``) first falls to ``target_m``; kept with the ground clear, 5 mm inside the walls and
    ``accept``ed."""
    rng = np.random.default_rng(seed)
    base = start_q(model, presets)

    def dist(q):
        return model.min_distance_all(q)[0].distance_m

    for _ in range(tries):
        a, b = (random_safe_configuration(model, pl.validity, rng, base) for _ in range(2))
        ts = np.linspace(0.0, 1.0, 51)
        k = next((k for k in range(1, len(ts)) if dist(a + ts[k] * (b - a)) < target_m), None)
        if k is None:
            continue
        lo, hi = ts[k - 1], ts[k]
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if dist(a + mid * (b - a)) >= target_m else (lo, mid)
        q = a + lo * (b - a)
        if not target_m <= dist(q) < target_m + 5e-5:
            continue
        if model.min_distance_all(q)[1].distance_m < pl.validity.ground_threshold_m:
            continue
        if pl.validity.wall_excess(q)[0] > -0.005 or not accept(q):
            continue
        return q
    raise AssertionError(f"no start at {target_m} m found in {tries} lines")


def test_a_start_just_above_d0_gets_reachable_random_goals_and_paths(walled, model, presets):
    pl, rm, s = walled
    q0 = start_near_d0(model, pl, presets, s.d0_m + 2e-4)
    d = model.min_distance_all(q0)[0].distance_m
    assert s.d0_m < d < s.d0_m + 5e-4
    for seed in range(4):
        path = pl.plan(q0, SwitchRequest(random_seed=seed))
        assert np.array_equal(path.waypoints[0], q0)
        assert_safe_inside_walls(pl, path)


def hemmed_in(pl, rm):
    """True for a start that reaches no roadmap node in a straight line, even with no pad at all, and whose
    nearest nodes (those the join's search tries) are in one part (whichever the search reaches, the random
    goal drawn from that part is in the part the plan's own join reaches)."""

    def test(q):
        x = q[rm.free]
        check = pl.start_validity(q).clear_check(0.0, -WALL_TOLERANCE_M - 1e-4).for_free_joints(q, rm.free)
        nearest = np.argsort(np.linalg.norm(rm.nodes - x, axis=1))[:3]
        return (
            rm.connect(x, check, pl.config.motion_check_step_rad, pl.roadmap_settings.connect_tries) == []
            and len(rm.components(nearest.tolist())) == 1
        )

    return test


def test_a_start_hemmed_in_at_d0_joins_the_roadmap_through_a_short_search(walled, model, presets, monkeypatch):
    """The join's search is bounded by wall-clock time alone (``JOIN_SEARCH_S``, 0.15 s: ``Roadmap.join`` is given
    no state budget): 2 s here, so that a loaded machine does not make it fail (the random goal would then be
    drawn from the whole free space, and the plan's own join search could still fail)."""
    import onboard.planning.planner as planner_module

    if robot_name(model) in NOT_HEMMED:
        pytest.skip(NOT_HEMMED[robot_name(model)])
    monkeypatch.setattr(planner_module, "JOIN_SEARCH_S", 2.0)
    pl, rm, s = walled
    q0 = start_near_d0(model, pl, presets, s.d0_m + 1e-4, seed=1, accept=hemmed_in(pl, rm))
    assert s.d0_m < model.min_distance_all(q0)[0].distance_m < s.d0_m + 2e-4
    path = pl.plan(q0, SwitchRequest(random_seed=20261357))
    assert path.method == "roadmap" and np.array_equal(path.waypoints[0], q0)
    assert_safe_inside_walls(pl, path)


def test_join_searches_to_the_nearest_nodes_when_no_straight_motion_reaches_one(walled, model, presets):
    pl, rm, s = walled
    q0 = start_q(model, presets)
    free = rm.free
    check = pl.validity.clear_check(0.005, 0.005).for_free_joints(q0, free)
    box = JointBox(free, model.lower[free], model.upper[free])
    x0 = q0[free] + 1e-3  # not a node itself
    assert rm.join(x0, check, 0.02, 0)[0] == []  # no straight motion tried
    nodes, path = rm.join(x0, check, 0.02, 0, box, search_s=10.0)
    assert len(nodes) == 1 and np.allclose(path[0], x0) and np.allclose(path[-1], rm.nodes[nodes[0]])
    for a, b in zip(path[:-1], path[1:], strict=True):
        assert check.motion_ok(a, b, 0.02)


def test_with_other_grippers_and_other_joints_than_the_roadmaps_switches_still_come_from_it(walled, model, presets):
    """Other grippers (and flippers, head) than the roadmap's: its paths are proposals, re-checked with the real
    values. Every joint the planner does not move is a quarter of its range away from the template."""
    pl, rm, s = walled
    fixed = [i for i in range(model.nq) if i not in set(rm.free.tolist())]
    followers = {i for i, _, _, _ in model.mimic_indices}
    q0 = start_q(model, presets)
    for i in fixed:
        if i not in followers:
            step = 0.25 * (model.upper[i] - model.lower[i])
            q0[i] += step if q0[i] + step <= model.upper[i] else -step
    model.apply_mimic(q0)
    assert not rm.matches(q0) and pl.validity.violation(q0) is None
    goal = {a: next(n for n in presets.in_order(a) if n != presets.start(a)) for a in model.arms}
    path = pl.plan(q0, SwitchRequest(presets=goal))
    assert path.method == "roadmap"
    for i in fixed:
        assert np.all(path.waypoints[:, i] == q0[i]), model.joint_names[i]
    assert_safe_inside_walls(pl, path)
