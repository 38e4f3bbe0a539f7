"""Walls apply to extra frames when configured (here the long arm's wrist), not only to the tool."""

from __future__ import annotations

import numpy as np

from onboard.safety.config import SafetyConfig
from onboard.safety.walls import Walls
from tests.test_safety_experiments import Loop, model_and_presets


def test_a_configured_wrist_frame_stops_at_the_wall_too():
    m, p = model_and_presets()
    cfg = SafetyConfig(wall_extra_frames=("long_arm_wrist1",))
    loop = Loop(p.configuration("folded", "folded"), safety=cfg)
    walls = Walls(m, cfg, loop.sup.dt_s)
    loop.run(3)
    worst, contacts = -np.inf, set()
    for _ in range(800):                       # up: the folded arm's wrist reaches the 0.65 m wall first
        out = loop.step(loop.inp(z=1.0))
        m.forward(loop.sup.q_setpoint)
        ex = walls.excess(walls.positions())
        worst = max(worst, float(ex.max()))
        contacts |= {c.split(":")[0] for c in out.status.wall_contacts}
    assert "long_arm_wrist1" in contacts
    assert worst <= 1e-3, f"a walled frame went {worst * 1e3:.2f} mm beyond its wall"
