"""The product's distances against the independent oracle (``tests/oracle.py``: exhaustive
``pin.computeDistances`` on the URDF's own geometry, no capsule cover, no hulls, no SRDF pruning), on each robot
the suite runs on (``robot``: ours, Baxter as published with its meshes as triangle BVHs, the four-arm robot).

The capsule cover and the meshes' convex hulls or parts only grow the links, so :meth:`RobotModel.min_distance`
may be smaller than the oracle's distance, never larger: a configuration where it is larger means the product
misses a pair (an SRDF-disabled pair that does get close, a pruning bound that is not a bound, a stale cache) and
fails naming the pair. The oracle is built from the URDF file itself (its meshes found beside it or as
``package://``), each arm's base and tool frame from the description, and the pairs the robot's maker states
touch by design (Baxter's published SRDF: ``published_oracle_arguments``); never the SRDF's computed pairs.
"""

from __future__ import annotations

import itertools
import math

import coal
import numpy as np
import pinocchio as pin
import pytest

from onboard.model.robot_model import URDF_PATH
from onboard.record.oracle import srdf_arms
from tests.oracle import Oracle
from tests.robots import load_robot, preset_combinations, robot_fixtures, robot_safety

model, presets = robot_fixtures()   # each robot's model and presets (the ``robot`` fixture)

# per robot: ours as before; the others fewer (Baxter's meshes as BVHs cost the oracle 10 ms a configuration)
N_CONFIGS = {True: 1200, False: 400}
N_PYBULLET = {True: 200, False: 100}   # configurations for pybullet's cross-check, likewise
# the product's coal queries stop at GJK's default tolerance (1e-6 m; the duality-gap criterion lets the
# result exceed the true distance by slightly more, 1.002e-6 m seen here); the oracle runs to 1e-9 m
GJK_SLACK_M = 2e-6
# the configured ground ([robot].ground_z_m) is the URDF's lowest root point to the file's 0.1 mm
GROUND_ROUNDING_M = 1e-4
MAKERS = "touch by design (the maker's)"


def _ours(m) -> bool:
    return m.urdf_path == URDF_PATH


def oracle_arguments(m) -> dict:
    """:class:`GeometryOracle`'s arguments for ``m``: its URDF file, each arm's base and tool frame, and the link
    pairs its maker says touch by design (Baxter: its published SRDF's, as the safety tests judge it; another
    robot: its SRDF's pairs of a maker's reason, ``onboard.record.oracle.GIVEN_REASONS``; ours and the four-arm
    robot have none)."""
    arms = m.description.arms
    if m.urdf_path.parents[1].joinpath("srdf", "baxter_manipulation.srdf").exists():
        from tests.test_safety_any_robot import published_oracle_arguments

        return published_oracle_arguments(m)
    _, _, given = srdf_arms(m.srdf_path.read_text(), m.arms)
    return {"urdf_path": m.urdf_path, "arm_base_links": {a.name: a.base_frame for a in arms},
            "tool_frames": {a.name: a.tool_frame for a in arms}, "excluded_link_pairs": given}


@pytest.fixture(scope="module")
def oracle(model):
    return Oracle(model.joint_names, **oracle_arguments(model))


def _configurations(model, presets, n: int) -> list[np.ndarray]:
    """Seeded: uniform over the limits, compact (x0.3, the arms folded near the base, where pairs are close),
    and perturbed presets (every combination of the arms' presets: the working configurations)."""
    rng = np.random.default_rng(20261215)
    base = preset_combinations(model, presets)
    out = []
    for i in range(n):
        kind = i % 3
        if kind == 0:
            q = model.random_q(rng)
        elif kind == 1:
            q = model.apply_mimic(np.minimum(np.maximum(model.random_q(rng) * 0.3, model.lower), model.upper))
        else:
            q = base[i % len(base)] + rng.normal(0.0, 0.35, model.nq)
            q = model.apply_mimic(np.minimum(np.maximum(q, model.lower), model.upper))
        out.append(q)
    return out


def test_oracle_pair_rule_excludes_only_rigid_adjacent_and_the_makers_pairs(model, oracle):
    """Excluded: rigidly attached, adjacent and (Baxter) the maker's touch-by-design pairs, nothing else. Two
    arms are never adjacent or rigidly attached, so every object of one arm is measured against every object of
    another (but the maker's pairs); every object of no arm is measured against each arm; the oracle's own
    ground (the root body's lowest point) is the configured one."""
    given = {frozenset(p) for p in oracle_arguments(model)["excluded_link_pairs"]}
    reasons = {r for _, _, r in oracle.excluded}
    assert reasons <= {"rigidly attached", "adjacent"} | ({MAKERS} if given else set()), reasons
    pairs = {frozenset(p) for p in oracle.pairs}
    links = oracle.obj_link
    assert set(oracle.arms) == set(model.arms) and all(oracle.arm_objs[a] for a in model.arms)
    for a, b in itertools.combinations(model.arms, 2):
        missing = [(links[i], links[j]) for i in oracle.arm_objs[a] for j in oracle.arm_objs[b]
                   if frozenset((i, j)) not in pairs and frozenset((links[i], links[j])) not in given]
        assert not missing, f"{a} - {b}: pairs not measured: {missing[:5]}"
    on_arm = {k for a in model.arms for k in oracle.arm_objs[a]}
    off_arm = [k for k in range(len(links)) if k not in on_arm]
    assert off_arm, "no geometry outside the arms"
    for a in model.arms:
        for k in off_arm:
            assert any(frozenset((i, k)) in pairs for i in oracle.arm_objs[a]) or all(
                frozenset((links[i], links[k])) in given for i in oracle.arm_objs[a]), (a, links[k])
    assert abs(oracle.ground_z - model.ground_z_m) <= GROUND_ROUNDING_M, (oracle.ground_z, model.ground_z_m)


def test_our_oracle_meets_the_flippers_and_stands_on_the_tracks():
    """Ours only (its names): the arms meet each other and the flippers, the ground is the track modules'
    undersides at 0."""
    m, _ = load_robot("dualarm")
    oracle = Oracle(m.joint_names, **oracle_arguments(m))
    links = {(li, lj) for d, li, lj, _ in oracle.pair_distances(oracle.q())}
    assert ("long_arm_forearm_link", "short_arm_hand_link") in links or \
           ("short_arm_hand_link", "long_arm_forearm_link") in links
    assert any("flippers" in li or "flippers" in lj for li, lj in links)
    assert oracle.ground_z == 0.0


def test_product_distance_never_exceeds_the_oracle_at_seeded_configurations(model, presets, oracle):
    """Per arm: ours <= the oracle's minimum + GJK_SLACK_M. Where ours is larger, every oracle pair closer than
    ours must be one the product does not evaluate (an SRDF-disabled pair) *and* at or above the collision
    threshold (a pair there never constrains motion, so skipping it hides nothing); otherwise the
    configuration fails naming the pair. The ground likewise, with the configured ground's rounding (Baxter's
    floor is configured 0.018 mm below its pedestal's lowest vertex)."""
    product_pairs = {frozenset(pl) for pl in model.pair_links}
    threshold = robot_safety(model).threshold_m
    ground_slack = GJK_SLACK_M + max(0.0, oracle.ground_z - model.ground_z_m)
    arms = model.arms
    gaps = {a: [] for a in arms}
    ground_gaps = {a: [] for a in arms}
    skipped: dict[tuple[str, str], float] = {}
    failures = []
    for q in _configurations(model, presets, N_CONFIGS[_ours(model)]):
        fq = oracle.full_q(q)
        pairs, gref = oracle.pair_distances(fq), oracle.ground_distances(fq)
        for arm in arms:
            ours = model.min_distance(q, arm)
            mine = [(d, li, lj) for d, li, lj, pa in pairs if arm in pa]
            theirs = min(mine)
            if theirs[0] < 0.0:     # penetrating in the oracle: the cover (a superset) penetrates as well
                if not ours.distance_m <= GJK_SLACK_M:
                    failures.append(f"{arm} at q={np.round(q, 4).tolist()}: oracle penetrates "
                                    f"({theirs[1]} - {theirs[2]}, {theirs[0]:.6f} m), ours {ours.distance_m:.6f} m")
                continue
            closer = [(d, li, lj) for d, li, lj in mine if d + GJK_SLACK_M < ours.distance_m]
            for d, li, lj in closer:
                if frozenset((li, lj)) not in product_pairs and d >= threshold - GJK_SLACK_M:
                    skipped[(li, lj)] = min(d, skipped.get((li, lj), math.inf))
                else:
                    failures.append(f"{arm} at q={np.round(q, 4).tolist()}: ours {ours.distance_m:.6f} m "
                                    f"({ours.pair[0]} - {ours.pair[1]}), oracle pair {li} - {lj} at {d:.6f} m")
            evaluated = [d for d, li, lj in mine if frozenset((li, lj)) in product_pairs]
            gaps[arm].append(min(evaluated) - ours.distance_m)
            g_ours = model.min_distance(q, arm, ground=True)
            if not (g_ours.distance_m <= gref[arm].distance_m + ground_slack):
                failures.append(f"{arm} ground at q={np.round(q, 4).tolist()}: ours {g_ours.distance_m:.6f} m "
                                f"({g_ours.body_arm}), oracle {gref[arm].distance_m:.6f} m ({gref[arm].pair[0]})")
            else:
                ground_gaps[arm].append(gref[arm].distance_m - g_ours.distance_m)
    for arm in arms:
        g, gg = np.array(gaps[arm]), np.array(ground_gaps[arm])
        assert len(g) > 0 and len(gg) > 0, f"{arm}: no separated configuration compared"
        print(f"\n{arm}: {len(g)} separated configurations, product below the oracle (same pairs) by mean "
              f"{1e3 * g.mean():.2f} mm, median {1e3 * np.median(g):.2f} mm, max {1e3 * g.max():.2f} mm; "
              f"ground: mean {1e3 * gg.mean():.3f} mm, max {1e3 * gg.max():.3f} mm")
    for (li, lj), d in sorted(skipped.items(), key=lambda kv: kv[1]):
        print(f"pair the product skips (SRDF) that was the closest: {li} - {lj}, smallest {1e3 * d:.2f} mm")
    assert not failures, f"{len(failures)} product distance(s) above the oracle:\n" + "\n".join(failures[:20])


def test_walled_points_and_limits_match_the_urdf(model, oracle):
    """Each arm's tool in its base frame (the description's frames) as Pinocchio computes it on the URDF file,
    and every joint's position and velocity limits as the URDF's XML gives them."""
    rng = np.random.default_rng(3)
    tools = {a.name: a.tool_frame for a in model.description.arms}
    for _ in range(50):
        q = model.random_q(rng)
        pts = oracle.walled_points(oracle.full_q(q))
        assert set(pts) == set(tools.values())
        for arm in model.arms:
            assert np.allclose(pts[tools[arm]], model.tool_position_in_arm_base(arm, q), atol=1e-12)
    for i, name in enumerate(model.joint_names):
        lim = oracle.limits[name]
        assert (lim.lower, lim.upper) == (model.lower[i], model.upper[i])
        assert math.isclose(lim.velocity, model.velocity_limit[i])


def test_oracle_agrees_with_pybullet_closest_points_on_the_same_urdf(model, presets, oracle):
    """A second engine (Bullet, its own URDF loader and GJK/EPA) on the same file: per link pair, at seeded
    configurations around the presets (200 on ours, 100 on the others), every pair the oracle puts within 0.3 m
    is within 3 mm of pybullet's getClosestPoints (Bullet inflates its convex shapes by a collision margin:
    cylinder pairs come out 2.0 mm closer, boxes up to 1.4 mm farther). A wrong placement, axis or size in
    either would be centimetres. A mesh (Baxter's torso and pedestal) is its convex hull in Bullet, which
    contains it: there pybullet is never more than 3 mm farther than the oracle (the concave torso's hull is up
    to 17 cm closer)."""
    import pybullet as pb

    meshes = {oracle.obj_link[k] for k, g in enumerate(oracle.geom.geometryObjects)
              if isinstance(g.geometry, coal.BVHModelBase)}
    cid = pb.connect(pb.DIRECT)
    try:
        rid = pb.loadURDF(str(model.urdf_path), useFixedBase=True, physicsClientId=cid)
        index = {pb.getBodyInfo(rid, physicsClientId=cid)[0].decode(): -1}
        joint = {}
        for i in range(pb.getNumJoints(rid, physicsClientId=cid)):
            info = pb.getJointInfo(rid, i, physicsClientId=cid)
            index[info[12].decode()], joint[info[1].decode()] = i, i
        rng = np.random.default_rng(17)
        base = preset_combinations(model, presets)
        worst, n, n_mesh = 0.0, 0, 0
        for k in range(N_PYBULLET[_ours(model)]):
            q = base[k % len(base)] + rng.normal(0.0, 0.3, model.nq)
            q = np.minimum(np.maximum(q, model.lower), model.upper)
            for name, v in zip(model.joint_names, q, strict=True):
                pb.resetJointState(rid, joint[name], float(v), physicsClientId=cid)
            per_link: dict[frozenset, float] = {}
            for d, li, lj, _ in oracle.pair_distances(oracle.full_q(q)):
                key = frozenset((li, lj))
                per_link[key] = min(per_link.get(key, math.inf), d)
            for key, d in per_link.items():
                if not 0.0 <= d <= 0.3:
                    continue
                li, lj = tuple(key)
                pts = pb.getClosestPoints(rid, rid, 0.5, index[li], index[lj], physicsClientId=cid)
                assert pts, f"pybullet finds nothing within 0.5 m for {li} - {lj} (oracle {d:.4f} m)"
                err = min(c[8] for c in pts) - d
                if key & meshes:
                    assert err <= 0.003, f"{li} - {lj} (a mesh): pybullet {d + err:.4f} m, oracle {d:.4f} m at q={q}"
                    n_mesh += 1
                    continue
                assert abs(err) <= 0.003, f"{li} - {lj}: pybullet {d + err:.4f} m, oracle {d:.4f} m at q={q}"
                worst, n = max(worst, abs(err)), n + 1
        assert n > 500, f"only {n} primitive link pairs within 0.3 m compared"
        print(f"\npybullet vs oracle: {n} link pairs of primitives, largest difference {1e3 * worst:.2f} mm; "
              f"{n_mesh} with a mesh")
    finally:
        pb.disconnect(cid)


def test_vectorised_ground_heights_match_the_closed_form_per_object(model, oracle):
    from onboard.record.oracle import _lowest_point_z

    rng = np.random.default_rng(4)
    for _ in range(50):
        fq = oracle.full_q(model.random_q(rng))
        z = oracle.object_heights(fq)
        pin.updateGeometryPlacements(oracle.model, oracle.data, oracle.geom, oracle.gdata, fq)
        objs = oracle.geom.geometryObjects
        ref = [_lowest_point_z(objs[int(k)].geometry, oracle.gdata.oMg[int(k)]) - oracle.ground_z
               for k in oracle._g_k]
        assert np.allclose(z, ref, atol=1e-12)

