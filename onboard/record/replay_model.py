"""The robot model the log tools use, built from the URDF/SRDF recorded on ``/robot_description``.

This is the single seam between the log tools and ``onboard.model``: forward kinematics of the tool frames in
their arm base frames (where the walls are) and the minimum distance per arm (paper 4.3) are both delegated
to :class:`onboard.model.robot_model.RobotModel`, the same model the live supervisor uses, so ``log check``
recomputes exactly what the supervisor should have seen.
"""

from __future__ import annotations

import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from onboard.model.robot_model import ARMS, SRDF_PATH, URDF_PATH, RobotModel


@dataclass(frozen=True)
class ArmDistance:
    distance_m: float  # to the rest of the robot (ground excluded)
    pair: tuple[str, str]
    ground_distance_m: float  # to the ground plane


class ReplayModel:
    """FK and distances for logged joint states (see module docstring)."""

    arms = ARMS

    def __init__(self, urdf_text: str | None = None, srdf_text: str | None = None,
                 robot: Mapping[str, object] | None = None) -> None:
        """``robot``: the logged configuration's ``[robot]`` table (another robot's arms, base, meshes); None:
        ours."""
        if urdf_text is None:
            self.model = RobotModel(URDF_PATH, SRDF_PATH)
            self.source = f"{URDF_PATH} (the log has no /robot_description)"
            return
        with tempfile.TemporaryDirectory(prefix="replay-model-") as d:
            urdf = Path(d) / "robot.urdf"
            urdf.write_text(urdf_text)
            srdf: Path | None = None
            if srdf_text:
                srdf = Path(d) / "robot.srdf"
                srdf.write_text(srdf_text)
            elif urdf_text == URDF_PATH.read_text():
                srdf = SRDF_PATH
            if robot and srdf is not None and set(robot.get("arms") or ARMS) != set(ARMS):
                from onboard.config import RobotConfig, load_section
                from onboard.model.description import RobotDescription

                table = {k: v for k, v in robot.items() if k in RobotConfig.__dataclass_fields__}
                desc = RobotDescription.load(urdf, srdf, load_section(RobotConfig, table, "robot"))
                self.model = RobotModel(urdf, srdf, description=desc)
                self.arms = self.model.arms
            else:
                self.model = RobotModel(urdf, srdf)
        self.source = "the logged /robot_description" + ("" if srdf_text else " (no SRDF logged)")

    @property
    def joint_names(self) -> tuple[str, ...]:
        return self.model.joint_names

    def q(self, names: Sequence[str], positions: Sequence[float | None]) -> np.ndarray:
        """Model configuration from named positions; joints the model does not have (tracks) are ignored,
        joints missing from the message stay at 0."""
        idx = self.model._q_index  # noqa: SLF001 - name -> q index map of the model
        q = self.model.neutral()
        for n, p in zip(names, positions, strict=True):
            i = idx.get(n)
            if i is not None and p is not None:
                q[i] = p
        return q

    def tool_positions(self, q: np.ndarray) -> dict[str, np.ndarray]:
        """Tool-frame origin of each arm in its arm base frame (m)."""
        self.model.forward(q)
        return {a: self.model.tool_position_in_arm_base(a) for a in self.arms}

    def distances(self, q: np.ndarray) -> dict[str, ArmDistance]:
        out = {}
        for a in self.arms:
            r = self.model.min_distance(q, a, ground=False)
            g = self.model.min_distance(q, a, ground=True)
            out[a] = ArmDistance(r.distance_m, r.pair, g.distance_m)
        return out

    @property
    def root_link(self) -> str:
        return self.model.root_link

    def link_poses(self, q: np.ndarray) -> Mapping[str, object]:
        return self.model.link_poses(q)
