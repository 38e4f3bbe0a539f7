"""``onboard model``: print a summary of the robot model (joints, limits, frames, collision pairs)."""

from __future__ import annotations

from onboard.model import ARMS, Presets, RobotModel


def main(argv: list[str] | None = None) -> int:
    model = RobotModel()
    presets = Presets(model)
    print(f"model {model.urdf_path}: {model.nq} joints in q (tracks are velocity-only), "
          f"{len(model.geom.geometryObjects)} collision objects, {len(model.disabled_pairs)} SRDF-disabled link pairs")
    print(f"{'joint':<22s}{'lower':>9s}{'upper':>9s}{'vmax':>8s}{'effort':>9s}")
    for i, name in enumerate(model.joint_names):
        print(f"{name:<22s}{model.lower[i]:9.3f}{model.upper[i]:9.3f}{model.velocity_limit[i]:8.2f}"
              f"{model.effort_limit[i]:9.1f}")
    for arm in ARMS:
        print(f"{arm}: {len(model.robot_pairs[arm])} pairs against the robot, "
              f"{len(model.group_ground_pairs[arm])} against the ground; presets: {', '.join(presets.names(arm))}")
    for name in ("folded", "extended"):
        q = presets.configuration(name, name)
        for arm in ARMS:
            r = model.min_distance(q, arm)
            tool = model.tool_position_in_arm_base(arm, q)
            print(f"  {name:<9s} {arm:<10s} tool in arm base [{tool[0]:6.3f} {tool[1]:6.3f} {tool[2]:6.3f}] m, "
                  f"closest {r.body_arm} <-> {r.body_other} {r.distance_m:.3f} m")
    return 0
