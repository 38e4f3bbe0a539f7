"""The product's distances against the independent oracle (``tests/oracle.py``: exhaustive
``pin.computeDistances`` on the URDF's own cylinders, boxes and spheres, no capsule cover, no SRDF pruning).

The capsule cover only grows the arm links, so :meth:`RobotModel.min_distance` may be smaller than the oracle's
distance, never larger: a configuration where it is larger means the product misses a pair (an SRDF-disabled
pair that does get close, a pruning bound that is not a bound, a stale cache) and fails naming the pair.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from onboard.model.robot_model import ARMS
from onboard.record.oracle import DEFAULT_URDF
from onboard.safety.config import SafetyConfig
from tests.oracle import Oracle

N_CONFIGS = 1200
# the product's coal queries stop at GJK's default tolerance (1e-6 m; the duality-gap criterion lets the
# result exceed the true distance by slightly more, 1.002e-6 m seen here); the oracle runs to 1e-9 m
GJK_SLACK_M = 2e-6


@pytest.fixture(scope="module")
def oracle(model):
    return Oracle(model.joint_names)


def _configurations(model, presets, n: int) -> list[np.ndarray]:
    """Seeded: uniform over the limits, compact (x0.3, the arms folded near the base, where pairs are close),
    and perturbed presets (the working configurations)."""
    rng = np.random.default_rng(20261215)
    base = [presets.configuration(a, b) for a in ("folded", "extended") for b in ("folded", "extended")]
    out = []
    for i in range(n):
        kind = i % 3
        if kind == 0:
            q = model.random_q(rng)
        elif kind == 1:
            q = model.random_q(rng) * 0.3
        else:
            q = base[i % len(base)] + rng.normal(0.0, 0.35, model.nq)
            q = np.minimum(np.maximum(q, model.lower), model.upper)
        out.append(q)
    return out


def test_oracle_pair_rule_excludes_only_rigid_and_adjacent_pairs(oracle):
    reasons = {r for _, _, r in oracle.excluded}
    assert reasons <= {"rigidly attached", "adjacent"}
    # the arms meet the base, tracks, flippers and each other in the oracle's pair list
    links = {(li, lj) for d, li, lj, _ in oracle.pair_distances(oracle.q())}
    assert ("long_arm_forearm_link", "short_arm_hand_link") in links or \
           ("short_arm_hand_link", "long_arm_forearm_link") in links
    assert any("flippers" in li or "flippers" in lj for li, lj in links)
    assert oracle.ground_z == 0.0     # the track modules' undersides


def test_product_distance_never_exceeds_the_oracle_at_seeded_configurations(model, presets, oracle):
    """Per arm: ours <= the oracle's minimum + GJK_SLACK_M. Where ours is larger, every oracle pair closer than
    ours must be one the product does not evaluate (an SRDF-disabled pair) *and* at or above the collision
    threshold (a pair there never constrains motion, so skipping it hides nothing); otherwise the
    configuration fails naming the pair."""
    product_pairs = {frozenset(pl) for pl in model.pair_links}
    threshold = SafetyConfig().threshold_m
    gaps = {a: [] for a in ARMS}
    ground_gaps = {a: [] for a in ARMS}
    skipped: dict[tuple[str, str], float] = {}
    failures = []
    for q in _configurations(model, presets, N_CONFIGS):
        fq = oracle.full_q(q)
        pairs, gref = oracle.pair_distances(fq), oracle.ground_distances(fq)
        for arm in ARMS:
            ours = model.min_distance(q, arm)
            mine = [(d, li, lj) for d, li, lj, arms in pairs if arm in arms]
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
            if not (g_ours.distance_m <= gref[arm].distance_m + GJK_SLACK_M):
                failures.append(f"{arm} ground at q={np.round(q, 4).tolist()}: ours {g_ours.distance_m:.6f} m "
                                f"({g_ours.body_arm}), oracle {gref[arm].distance_m:.6f} m ({gref[arm].pair[0]})")
            else:
                ground_gaps[arm].append(gref[arm].distance_m - g_ours.distance_m)
    for arm in ARMS:
        g, gg = np.array(gaps[arm]), np.array(ground_gaps[arm])
        print(f"\n{arm}: {len(g)} separated configurations, product below the oracle (same pairs) by mean "
              f"{1e3 * g.mean():.2f} mm, median {1e3 * np.median(g):.2f} mm, max {1e3 * g.max():.2f} mm; "
              f"ground: mean {1e3 * gg.mean():.3f} mm, max {1e3 * gg.max():.3f} mm")
    for (li, lj), d in sorted(skipped.items(), key=lambda kv: kv[1]):
        print(f"pair the product skips (SRDF) that was the closest: {li} - {lj}, smallest {1e3 * d:.2f} mm")
    assert not failures, f"{len(failures)} product distance(s) above the oracle:\n" + "\n".join(failures[:20])


def test_walled_points_and_limits_match_the_urdf(model, presets, oracle):
    rng = np.random.default_rng(3)
    for _ in range(50):
        q = model.random_q(rng)
        pts = oracle.walled_points(oracle.full_q(q))
        for arm in ARMS:
            assert np.allclose(pts[f"{arm}_tool"], model.tool_position_in_arm_base(arm, q), atol=1e-12)
    for i, name in enumerate(model.joint_names):
        lim = oracle.limits[name]
        assert (lim.lower, lim.upper) == (model.lower[i], model.upper[i])
        assert math.isclose(lim.velocity, model.velocity_limit[i])


def test_oracle_agrees_with_pybullet_closest_points_on_the_same_urdf(model, presets, oracle):
    """A second engine (Bullet, its own URDF loader and GJK/EPA) on the same file: per link pair, at 200 seeded
    configurations, every pair the oracle puts within 0.3 m is within 3 mm of pybullet's getClosestPoints
    (Bullet inflates its convex shapes by a collision margin: cylinder pairs come out 2.0 mm closer, boxes up to
    1.3 mm farther). A wrong placement, axis or size in either would be centimetres."""
    import pybullet as pb

    cid = pb.connect(pb.DIRECT)
    try:
        rid = pb.loadURDF(str(DEFAULT_URDF), useFixedBase=True, physicsClientId=cid)
        index = {pb.getBodyInfo(rid, physicsClientId=cid)[0].decode(): -1}
        joint = {}
        for i in range(pb.getNumJoints(rid, physicsClientId=cid)):
            info = pb.getJointInfo(rid, i, physicsClientId=cid)
            index[info[12].decode()], joint[info[1].decode()] = i, i
        rng = np.random.default_rng(17)
        worst, n = 0.0, 0
        for k in range(200):
            q = presets.configuration(("folded", "extended")[k % 2], ("folded", "extended")[(k // 2) % 2])
            q = np.minimum(np.maximum(q + rng.normal(0.0, 0.3, model.nq), model.lower), model.upper)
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
                assert abs(err) <= 0.003, f"{li} - {lj}: pybullet {d + err:.4f} m, oracle {d:.4f} m at q={q}"
                worst, n = max(worst, abs(err)), n + 1
        print(f"\npybullet vs oracle: {n} link pairs, largest difference {1e3 * worst:.2f} mm")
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
