"""What a motion source asks the supervisor for, one tick at a time.

Every source of motion (Cartesian teleop, joint mode, a planned trajectory, base driving) produces a
:class:`MotionRequest`; the supervisor (``onboard/safety/supervisor.py``) is the only thing that turns it into
setpoints. A source never writes setpoints itself.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

SOURCES = ("hold", "cartesian", "joint", "trajectory", "base")


@dataclass
class MotionRequest:
    source: str                             # one of SOURCES
    q_desired: np.ndarray                   # desired joint positions this tick, RobotModel.joint_names order
    track_velocity_rad_s: np.ndarray = field(default_factory=lambda: np.zeros(2))  # left, right sprocket
    arm: str | None = None                  # the arm a teleop source moves (None: trajectory/both/none)
    # Cartesian source: requested linear tool velocity, arm base frame
    tool_velocity_m_s: np.ndarray | None = None
    condition_number: float = 1.0           # of the arm Jacobian used by a Cartesian source (1 = isotropic)
    # statuses the source itself raises (e.g. DECELERATE_FOR_SINGULARITY)
    codes: tuple[str, ...] = ()
    # Cartesian source only (added by issue 3, optional): the tool twist [v; w] (arm base frame, m/s, rad/s)
    # behind q_desired and the linear map it went through, dq = dq_per_twist @ twist (nq x 6, includes dt).
    # With them the supervisor clears the outward component of a wall push in Cartesian space (paper 4.2)
    # and re-maps: q_desired' = q_desired + dq_per_twist @ (twist' - twist). Without them: joint space only.
    tool_twist: np.ndarray | None = None
    dq_per_twist: np.ndarray | None = None
    # The joints (q indices) this source commands this tick: the selected arm, its gripper, the flippers or the
    # arms of a planned switch. The supervisor moves these only; every other joint keeps its setpoint bit for
    # bit (obstacles are never moved to make room). Empty: nothing but the tracks may move.
    group: tuple[int, ...] = ()
