"""The paper's experiments 5.1 (virtual wall) and 5.2 (self-collision) as closed-loop tests,
teleop -> supervisor."""

import numpy as np

from onboard.safety.config import SafetyConfig
from tests._loop_helpers import Loop, model_and_presets


def tool(loop, arm="long_arm"):
    return loop.model.tool_position_in_arm_base(arm, loop.sup.q_setpoint)


def test_5_1_tool_stops_at_the_wall_without_oscillation_and_leaves_on_command():
    m, p = model_and_presets()
    q0 = p.configuration("folded", "folded")
    x_wall = 0.55                        # 0.22 m ahead of the folded tool, before the arms come close
    cfg = SafetyConfig(long_arm_wall_upper_m=(x_wall, 0.65, 0.65))
    loop = Loop(q0, dt_s=0.01, safety=cfg)
    loop.run(3)
    xs, codes = [], set()
    for _ in range(250):                 # 2.5 s pushed outward (+x) at full stick
        out = loop.step(loop.inp(x=1.0))
        xs.append(tool(loop)[0])
        codes |= set(out.status.codes)
    xs = np.array(xs)
    assert xs.max() <= x_wall + 1e-3, "the tool never crosses the wall by more than 1 mm"
    assert xs[-1] >= x_wall - 2e-3, "it reached the wall"
    last = np.array([tool(loop)])
    for _ in range(50):                  # stick still pushed: steady within 1 mm
        loop.step(loop.inp(x=1.0))
        last = np.vstack([last, tool(loop)])
    assert np.ptp(last, axis=0).max() <= 1e-3
    assert "WALL_CONTACT" in codes and any(c.startswith("long_arm_tool:x+") for c in out.status.wall_contacts)
    loop.run(3)
    x_before = tool(loop)[0]
    loop.run(30, x=-1.0)                 # pulled back: it moves away at once
    assert tool(loop)[0] < x_before - 0.02


def test_5_1_motion_along_the_wall_stays_free():
    m, p = model_and_presets()
    cfg = SafetyConfig(long_arm_wall_upper_m=(0.55, 0.65, 0.65))
    loop = Loop(p.configuration("folded", "folded"), safety=cfg)
    loop.run(3)
    loop.run(200, x=1.0)
    z0 = tool(loop)[2]
    loop.run(40, x=1.0, z=-1.0)           # pushing out and down: slides down the wall
    assert tool(loop)[2] < z0 - 0.03 and tool(loop)[0] <= 0.55 + 1e-3


def test_5_2_long_arm_toward_the_short_arm_stops_near_threshold_then_moves_away():
    m, p = model_and_presets()
    cfg = SafetyConfig()
    loop = Loop(p.configuration("folded", "folded"), safety=cfg)
    loop.run(3)

    def closest():
        return m.min_distance(loop.sup.q_setpoint, "long_arm")

    d, states = [], set()
    for _ in range(600):                 # forward: the upper arm sweeps toward the short arm's forearm
        out = loop.step(loop.inp(x=1.0))
        r = closest()
        d.append(r.distance_m)
        if r.distance_m <= cfg.threshold_m and r.body_other.startswith("short_arm"):
            break
    else:
        raise AssertionError("the long arm never came within the threshold of the short arm")
    limited = []
    for _ in range(20):                  # the stick stays pushed: approach scaled down, never below d0
        out = loop.step(loop.inp(x=1.0))
        d.append(closest().distance_m)
        states.add(out.status.arms["long_arm"].collision_state)
        limited.append({"DECELERATE_FOR_COLLISION", "HALT_FOR_COLLISION"} & set(out.status.codes))
    assert min(d) >= cfg.d0_m - 1e-9
    assert all(limited), "approaching motion was scaled down while inside the threshold"
    assert 2 in states, "paper state 2 (operator input while limited) was reported while pushing"
    loop.run(3)
    d_stop = closest().distance_m
    loop.run(60, x=-1.0)                 # pulled back: it moves away from the short arm
    assert closest().distance_m > d_stop + 0.005


def test_5_2_long_arm_toward_the_ground_and_flipper_stops_at_d0():
    m, p = model_and_presets()
    cfg = SafetyConfig()
    loop = Loop(p.configuration("extended", "folded"), safety=cfg)
    loop.run(3)
    dg, dr = [], []
    for _ in range(300):                 # straight down from the extended preset
        loop.step(loop.inp(z=-1.0))
        q = loop.sup.q_setpoint
        dg.append(m.min_distance(q, "long_arm", ground=True).distance_m)
        dr.append(m.min_distance(q, "long_arm").distance_m)
    assert min(dg) >= cfg.ground_d0_m - 1e-9 and min(dr) >= cfg.d0_m - 1e-9
    assert min(dg[-1] - cfg.ground_threshold_m, dr[-1] - cfg.threshold_m) <= 0.0
    loop.run(3)
    z = tool(loop)[2]
    loop.run(40, z=1.0)
    assert tool(loop)[2] > z + 0.02
