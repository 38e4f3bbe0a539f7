"""The robot in pybullet (DIRECT): the same URDF the onboard model loads, for physics, rendering and
cross-checking kinematics against Pinocchio."""

from __future__ import annotations

import numpy as np
import pybullet as p

from onboard.model.robot_model import URDF_PATH


class PybulletRobot:
    """A fixed-base pybullet instance of ``models/dualarm/dualarm.urdf`` on its own DIRECT connection."""

    def __init__(self, urdf_path=URDF_PATH, client: int | None = None) -> None:
        self.client = p.connect(p.DIRECT) if client is None else client
        self._own_client = client is None
        self.body = p.loadURDF(str(urdf_path), useFixedBase=True, physicsClientId=self.client,
                               flags=p.URDF_USE_INERTIA_FROM_FILE)
        self.joint_index: dict[str, int] = {}
        self.link_index: dict[str, int] = {}
        for i in range(p.getNumJoints(self.body, physicsClientId=self.client)):
            info = p.getJointInfo(self.body, i, physicsClientId=self.client)
            self.joint_index[info[1].decode()] = i
            self.link_index[info[12].decode()] = i

    def set_positions(self, values: dict[str, float]) -> None:
        """Teleport joints (no dynamics): for kinematics checks and rendering."""
        for name, v in values.items():
            p.resetJointState(self.body, self.joint_index[name], float(v), physicsClientId=self.client)

    def link_pose(self, link: str) -> tuple[np.ndarray, np.ndarray]:
        """World position and quaternion (x, y, z, w) of a link frame (the URDF link origin)."""
        st = p.getLinkState(self.body, self.link_index[link], computeForwardKinematics=True,
                            physicsClientId=self.client)
        return np.array(st[4]), np.array(st[5])

    def close(self) -> None:
        if self._own_client:
            p.disconnect(self.client)
