"""Render the robot with pybullet's TinyRenderer (no window, no GPU) to a PNG.

``python -m sim.render -o docs/robot.png`` draws the robot in the folded and the extended presets side by side.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pybullet as p

from onboard.model import ARM_JOINTS, ARMS, Presets, RobotModel
from sim.kinematics import PybulletRobot


def render(robot: PybulletRobot, width: int = 640, height: int = 480, target=(0.3, 0.0, 0.6),
           distance: float = 3.2, yaw: float = 40.0, pitch: float = -22.0) -> np.ndarray:
    view = p.computeViewMatrixFromYawPitchRoll(target, distance, yaw, pitch, 0, 2, physicsClientId=robot.client)
    proj = p.computeProjectionMatrixFOV(45, width / height, 0.05, 20, physicsClientId=robot.client)
    _, _, rgba, _, _ = p.getCameraImage(width, height, view, proj, renderer=p.ER_TINY_RENDERER,
                                        lightDirection=[1, 1, 2], shadow=1, physicsClientId=robot.client)
    return np.reshape(np.asarray(rgba, dtype=np.uint8), (height, width, 4))[:, :, :3]


def pose_values(presets: Presets, name: str) -> dict[str, float]:
    out = {}
    for arm in ARMS:
        out.update(dict(zip(ARM_JOINTS[arm], presets.get(arm, name), strict=True)))
    return out


def main(argv: list[str] | None = None) -> int:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ap = argparse.ArgumentParser(description="render the robot in its presets")
    ap.add_argument("-o", "--out", default="docs/robot.png")
    args = ap.parse_args(argv)
    model = RobotModel()
    presets = Presets(model)
    robot = PybulletRobot()
    cid = robot.client
    plane = p.createVisualShape(p.GEOM_BOX, halfExtents=[2.5, 2.5, 0.005], rgbaColor=[0.85, 0.85, 0.82, 1],
                                physicsClientId=cid)
    p.createMultiBody(0, baseVisualShapeIndex=plane, basePosition=[0, 0, -0.006], physicsClientId=cid)
    fig, axes = plt.subplots(1, 2, figsize=(12.8, 5.2))
    for ax, name in zip(axes, ("folded", "extended"), strict=True):
        robot.set_positions(pose_values(presets, name))
        ax.imshow(render(robot, 800, 600))
        ax.set_title(f"preset '{name}'")
        ax.axis("off")
    fig.suptitle("dual-arm tracked robot (models/dualarm/dualarm.urdf): long arm on the turret (orange), "
                 "short arm at the front (blue)")
    fig.tight_layout()
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=80)
    robot.close()
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
