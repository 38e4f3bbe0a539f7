"""Property tests over long adversarial input sequences (hypothesis, derandomized): whatever the operator
does (full-stick pushes into walls, toward the other arm, the flippers and the ground, through singularities,
random mode/arm switches and presets, deadman and e-stop toggling, NaN injections), every tick's output keeps
the tool frames in their boxes (+1 mm), the minimum distance recomputed from the setpoints >= d0 (ground:
ground d0), and the joint position, velocity and acceleration limits."""

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from onboard.safety.config import SafetyConfig
from onboard.safety.motion_request import MotionRequest
from tests._loop_helpers import Loop, model_and_presets

EDGES = ["mode_cartesian", "mode_joint", "mode_base", "select_other_arm", "preset_folded", "preset_extended",
         "estop", "estop_reset"]
HELD = ["track_forward", "track_left", "flipper_front_up", "flipper_front_down", "flipper_rear_up",
        "gripper_open", "gripper_close"]
axis = st.sampled_from([-1.0, -0.5, 0.0, 0.5, 1.0])
segment = st.tuples(axis, axis, axis, axis, st.integers(20, 120), st.sampled_from([None] + EDGES),
                    st.sampled_from([None] + HELD), st.booleans(), st.integers(0, 30))


@settings(max_examples=8, deadline=None, derandomize=True, suppress_health_check=list(HealthCheck))
@given(st.sampled_from(["folded", "extended"]), st.sampled_from(["folded", "extended"]),
       st.lists(segment, min_size=12, max_size=20))
def test_invariants_hold_over_adversarial_sequences(long_preset, short_preset, segments):
    m, p = model_and_presets()
    cfg = SafetyConfig()
    loop = Loop(p.configuration(long_preset, short_preset), dt_s=0.01, safety=cfg)
    sup = loop.sup
    gate = sup.gate
    q_prev, dq_prev = sup.q_setpoint, np.zeros(m.nq)
    ticks = 0
    for x, y, z, r, n, edge, held, deadman, nan_at in segments:
        for k in range(n):
            pressed = frozenset({edge}) if (edge and k == 0) else frozenset()
            inp = loop.inp(deadman=deadman or k % 7 != 0, held=frozenset({held}) if held else frozenset(),
                           pressed=pressed, x=x, y=y, z=z, r=r)
            if k == nan_at:
                bad = sup.q_setpoint
                bad[2] = np.nan
                out = sup.tick(MotionRequest("trajectory", bad), inp, loop.t, 0.1, True)
                assert "FAULT" in out.status.codes
            else:
                out = loop.step(inp)
            q = out.q_setpoint
            dq = q - q_prev
            ticks += 1
            assert np.all(np.abs(dq) <= gate.v_step + 1e-9), "velocity limit"
            assert np.all(np.abs(dq - dq_prev) <= gate.a_step + 1e-9), "acceleration limit"
            assert np.all(q >= m.lower) and np.all(q <= m.upper), "position limit"
            for arm in ("long_arm", "short_arm"):
                assert m.min_distance(q, arm).distance_m >= cfg.d0_m - 1e-9
                assert m.min_distance(q, arm, ground=True).distance_m >= cfg.ground_d0_m - 1e-9
                lo, hi = cfg.wall_box(arm)
                pt = m.tool_position_in_arm_base(arm, q)
                assert np.all(pt <= np.array(hi) + 1e-3) and np.all(pt >= np.array(lo) - 1e-3)
            q_prev, dq_prev = q, dq
    assert ticks >= 240
