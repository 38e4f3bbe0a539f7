"""pybullet physics of the robot behind the drive emulators: the URDF on a fixed base, one motor per joint.

The joints are driven with pybullet's constraint motors (POSITION_CONTROL for CSP, VELOCITY_CONTROL for CSV)
whose force is limited to the URDF ``effort`` and whose speed to the URDF ``velocity``; CSP targets are
not
clamped here (the drive's 0x607D does that; pybullet's joint limits are the mechanical end stops). A closed
holding brake is a stiff position hold; a drive without torque and with the brake open leaves the joint free.

A gravity-compensated joint (``[robot].gravity_compensated``: the robot carries its gravity load outside the
drive, by its controller's gravity model or a spring, which the URDF does not describe) gets its static gravity
torque at the current configuration (pybullet's inverse dynamics, zero speed and acceleration) added as a joint
torque every step while its drive holds torque (position or velocity control, not free, not braked); the drive's
torque limit and its reported actual torque are then the rest.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pybullet as pb

from onboard.config import MODELS_DIR, default_value

DEFAULT_URDF = MODELS_DIR / default_value("model", "urdf")   # the project robot's (models/default.toml)

# Motor loop gains of pybullet's POSITION_CONTROL (error = kp (q* - q) + kd (dq* - dq), per step); chosen
# so that
# a 1 kHz step tracks the drives' interpolated CSP setpoints within a few milliradians (see tests/test_sim_*).
POSITION_GAIN = 0.3
VELOCITY_GAIN = 1.0


@dataclass(frozen=True)
class JointLimits:
    lower: float
    upper: float
    velocity: float  # rad/s or m/s
    effort: float  # N m or N
    continuous: bool


class UnknownUrdfJoint(KeyError):
    """A configured joint is not a movable joint of the URDF."""

    def __str__(self) -> str:
        return str(self.args[0])


SOLVER_ITERATIONS = 10


class JointPhysics:
    """One pybullet DIRECT client with the robot; all calls from one thread."""

    def __init__(
        self,
        joint_names: Sequence[str],
        initial_positions: Mapping[str, float] | None = None,
        dt_s: float = 0.001,
        urdf_path: str | Path = DEFAULT_URDF,
        gravity: bool = True,
        gravity_compensated: Sequence[str] = (),
    ) -> None:
        self.client = pb.connect(pb.DIRECT)
        c = self.client
        pb.setTimeStep(dt_s, physicsClientId=c)
        pb.setGravity(0, 0, -9.81 if gravity else 0.0, physicsClientId=c)
        # the solver only resolves the joint motors (no contacts: no ground, no self-collision): 10 iterations
        # instead of pybullet's 50 take a step from 400 to 230 us here (SOLVER_ITERATIONS, bench/bench_sim.py)
        pb.setPhysicsEngineParameter(numSolverIterations=SOLVER_ITERATIONS, physicsClientId=c)
        self.robot = pb.loadURDF(str(urdf_path), useFixedBase=True, physicsClientId=c)
        by_name: dict[str, int] = {}
        info: dict[str, tuple] = {}
        for j in range(pb.getNumJoints(self.robot, physicsClientId=c)):
            ji = pb.getJointInfo(self.robot, j, physicsClientId=c)
            if ji[2] != pb.JOINT_FIXED:
                by_name[ji[1].decode()] = j
                info[ji[1].decode()] = ji
        self.joint_names = tuple(joint_names)
        missing = [n for n in self.joint_names if n not in by_name]
        if missing:
            pb.disconnect(c)
            raise UnknownUrdfJoint(
                f"joint(s) {', '.join(missing)} not movable in {urdf_path}; movable: {', '.join(by_name)}"
            )
        self.indices = [by_name[n] for n in self.joint_names]
        unknown = [n for n in gravity_compensated if n not in self.joint_names]
        if unknown:
            pb.disconnect(c)
            raise UnknownUrdfJoint(f"gravity-compensated joint(s) {', '.join(unknown)} not driven here; driven: "
                                   f"{', '.join(self.joint_names)}")
        # inverse dynamics takes every movable joint (driven or not, e.g. a mimic finger) in the URDF's order
        self._movable = sorted(by_name.values())
        self._compensated = [(self.joint_names.index(n), self._movable.index(by_name[n]))
                             for n in gravity_compensated] if gravity else []
        self.limits: list[JointLimits] = []
        for n in self.joint_names:
            ji = info[n]
            lower, upper, effort, vel = ji[8], ji[9], ji[10], ji[11]
            continuous = (
                ji[2] == pb.JOINT_REVOLUTE and lower > upper
            )  # pybullet: continuous -> lower 0, upper -1
            if continuous:
                lower, upper = -np.inf, np.inf
            self.limits.append(JointLimits(lower, upper, vel, effort, continuous))
        init = dict(initial_positions or {})
        unknown = sorted(set(init) - set(self.joint_names))
        if unknown:
            pb.disconnect(c)
            raise UnknownUrdfJoint(f"initial position for unknown joint(s) {', '.join(unknown)}")
        for k, n in enumerate(self.joint_names):
            lim = self.limits[k]
            q0 = float(np.clip(init.get(n, 0.0), lim.lower, lim.upper))
            pb.resetJointState(self.robot, self.indices[k], q0, 0.0, physicsClientId=c)
        n = len(self.joint_names)
        self.q = np.zeros(n)
        self.dq = np.zeros(n)
        self.tau = np.zeros(n)
        self._last_cmd: list[tuple | None] = [None] * n
        self.read()

    def command_position(self, k: int, q: float, dq_ff: float = 0.0, force: float | None = None) -> None:
        """Position control with the drive's torque limit ``force`` (default: the URDF effort). Targets are not
        clamped here: the drive's software limits (0x607D) do that, pybullet's joint limits are the end stops."""
        lim = self.limits[k]
        dq_ff = min(max(dq_ff, -lim.velocity), lim.velocity)
        f = lim.effort if force is None else force
        cmd = ("p", q, dq_ff, f)
        if cmd == self._last_cmd[k]:
            return
        self._last_cmd[k] = cmd
        pb.setJointMotorControl2(
            self.robot,
            self.indices[k],
            pb.POSITION_CONTROL,
            targetPosition=q,
            targetVelocity=dq_ff,
            force=f,
            maxVelocity=lim.velocity,
            positionGain=POSITION_GAIN,
            velocityGain=VELOCITY_GAIN,
            physicsClientId=self.client,
        )

    def command_velocity(self, k: int, dq: float, force: float | None = None) -> None:
        lim = self.limits[k]
        dq = min(max(dq, -lim.velocity), lim.velocity)
        f = lim.effort if force is None else force
        cmd = ("v", dq, f)
        if cmd == self._last_cmd[k]:
            return
        self._last_cmd[k] = cmd
        pb.setJointMotorControl2(
            self.robot,
            self.indices[k],
            pb.VELOCITY_CONTROL,
            targetVelocity=dq,
            force=f,
            physicsClientId=self.client,
        )

    def command_free(self, k: int) -> None:
        """No torque (power stage off, brake open): the joint moves under gravity and its own inertia."""
        self.command_velocity(k, 0.0, force=0.0)

    def command_brake(self, k: int, q: float, torque: float) -> None:
        """Holding brake closed at ``q``: a stiff hold up to the brake's torque."""
        cmd = ("b", q, torque)
        if cmd == self._last_cmd[k]:
            return
        self._last_cmd[k] = cmd
        pb.setJointMotorControl2(
            self.robot,
            self.indices[k],
            pb.POSITION_CONTROL,
            targetPosition=q,
            targetVelocity=0.0,
            force=torque,
            positionGain=1.0,
            velocityGain=1.0,
            physicsClientId=self.client,
        )

    def _compensate_gravity(self) -> None:
        c = self.client
        q = [s[0] for s in pb.getJointStates(self.robot, self._movable, physicsClientId=c)]
        zero = [0.0] * len(q)
        tau = pb.calculateInverseDynamics(self.robot, q, zero, zero, physicsClientId=c)
        for k, m in self._compensated:
            cmd = self._last_cmd[k]
            holding = cmd is not None and cmd[0] in ("p", "v") and cmd[-1] > 0.0
            # TORQUE_CONTROL adds a joint torque for the next step beside the joint's motor constraint
            pb.setJointMotorControl2(self.robot, self.indices[k], pb.TORQUE_CONTROL,
                                     force=float(tau[m]) if holding else 0.0, physicsClientId=c)

    def step(self) -> None:
        if self._compensated:
            self._compensate_gravity()
        pb.stepSimulation(physicsClientId=self.client)
        self.read()

    def advance(self) -> None:
        """One period with the current motor commands, without reading the joint states back (catch-up)."""
        if self._compensated:
            self._compensate_gravity()
        pb.stepSimulation(physicsClientId=self.client)

    def read(self) -> None:
        for k, (q, dq, _, tau) in enumerate(
            pb.getJointStates(self.robot, self.indices, physicsClientId=self.client)
        ):
            self.q[k], self.dq[k], self.tau[k] = q, dq, tau

    def close(self) -> None:
        if self.client is not None and pb.isConnected(self.client):
            pb.disconnect(self.client)
        self.client = None  # type: ignore[assignment]
