"""Writes ``models/quadarm/quadarm.urdf``: a four-arm test robot for issue 15 item 2 (any number of arms from one
to four). Not a product: a fixed pedestal with a three-joint arm and a one-finger gripper on each side of its
top, each yawing up to 150 deg either way, so that an arm can swing over its neighbour's side and the two can
collide: the self-collision protection, the walls, the teleop's arm selection and the planner's union space are
exercised with four arms. Primitives only (boxes and cylinders), masses and inertias from their shapes so that
the twin's physics is plausible; a frame without a body gets a token inertia.

    python tools/make_quadarm.py      # then: onboard robot srdf --config models/quadarm/robot.toml -o ...
"""

from __future__ import annotations

import math
from pathlib import Path

OUT = Path(__file__).resolve().parents[1] / "models" / "quadarm" / "quadarm.urdf"
ARMS = (("front_arm", 0.0), ("left_arm", math.pi / 2), ("rear_arm", math.pi), ("right_arm", -math.pi / 2))
MOUNT_R = 0.26      # m, mount from the pedestal's axis (the pedestal's half width is 0.22)
TOP_Z = 0.5         # m, the pedestal's top
UPPER, FORE = 0.35, 0.30


def cylinder_inertia(m: float, r: float, h: float) -> tuple[float, float, float]:
    """(ixx, iyy, izz) of a solid cylinder along z."""
    side = m * (3 * r * r + h * h) / 12
    return side, side, m * r * r / 2


def box_inertia(m: float, x: float, y: float, z: float) -> tuple[float, float, float]:
    return m * (y * y + z * z) / 12, m * (x * x + z * z) / 12, m * (x * x + y * y) / 12


def inertial(m: float, xyz: str, rpy: str, i: tuple[float, float, float]) -> str:
    return (f'<inertial><origin xyz="{xyz}" rpy="{rpy}"/><mass value="{m}"/>'
            f'<inertia ixx="{i[0]:.6g}" ixy="0" ixz="0" iyy="{i[1]:.6g}" iyz="0" izz="{i[2]:.6g}"/></inertial>')


def shape(geometry: str, xyz: str, rpy: str = "0 0 0") -> str:
    o = f'<origin xyz="{xyz}" rpy="{rpy}"/>'
    g = f"<geometry>{geometry}</geometry>"
    return f"<visual>{o}{g}</visual><collision>{o}{g}</collision>"


def link(name: str, body: str = "") -> str:
    if not body:   # a frame without a body of its own: a token inertia (pybullet would give it 1 kg)
        body = ('<inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.001"/>'
                '<inertia ixx="1e-07" ixy="0" ixz="0" iyy="1e-07" iyz="0" izz="1e-07"/></inertial>')
    return f'  <link name="{name}">{body}</link>\n'


def joint(name: str, kind: str, parent: str, child: str, xyz: str = "0 0 0", rpy: str = "0 0 0",
          axis: str | None = None, limit: str | None = None, extra: str = "") -> str:
    """A URDF joint; ``extra``: more elements inside it (e.g. a ``<mimic>``)."""
    s = f'  <joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
    s += f'<origin xyz="{xyz}" rpy="{rpy}"/>'
    if axis:
        s += f'<axis xyz="{axis}"/>'
    if limit:
        s += f"<limit {limit}/>"
    return s + extra + "</joint>\n"


def arm(name: str, yaw: float) -> str:
    x, y = MOUNT_R * math.cos(yaw), MOUNT_R * math.sin(yaw)
    along = "0 1.5707963267948966 0"   # a cylinder along the link's x
    s = link(f"{name}_base")
    s += joint(f"{name}_mount", "fixed", "base_link", f"{name}_base", f"{x:.6f} {y:.6f} {TOP_Z}", f"0 0 {yaw:.12g}")
    s += link(f"{name}_turret", shape('<cylinder radius="0.05" length="0.1"/>', "0 0 0.05")
              + inertial(2.0, "0 0 0.05", "0 0 0", cylinder_inertia(2.0, 0.05, 0.1)))
    s += joint(f"{name}_yaw", "revolute", f"{name}_base", f"{name}_turret", axis="0 0 1",
               limit='lower="-2.6" upper="2.6" effort="40" velocity="1.0"')
    s += link(f"{name}_upper", shape(f'<cylinder radius="0.035" length="{UPPER}"/>', f"{UPPER / 2} 0 0", along)
              + inertial(1.5, f"{UPPER / 2} 0 0", along, cylinder_inertia(1.5, 0.035, UPPER)))
    s += joint(f"{name}_shoulder", "revolute", f"{name}_turret", f"{name}_upper", "0 0 0.1", axis="0 1 0",
               limit='lower="-1.6" upper="1.2" effort="60" velocity="1.0"')
    s += link(f"{name}_fore", shape(f'<cylinder radius="0.03" length="{FORE}"/>', f"{FORE / 2} 0 0", along)
              + inertial(1.0, f"{FORE / 2} 0 0", along, cylinder_inertia(1.0, 0.03, FORE)))
    s += joint(f"{name}_elbow", "revolute", f"{name}_upper", f"{name}_fore", f"{UPPER} 0 0", axis="0 1 0",
               limit='lower="-2.4" upper="2.4" effort="40" velocity="1.0"')
    s += link(f"{name}_hand", shape('<box size="0.05 0.08 0.05"/>', "0.025 0 0")
              + inertial(0.4, "0.025 0 0", "0 0 0", box_inertia(0.4, 0.05, 0.08, 0.05)))
    s += joint(f"{name}_wrist", "fixed", f"{name}_fore", f"{name}_hand", f"{FORE} 0 0")
    s += link(f"{name}_tool")
    s += joint(f"{name}_flange", "fixed", f"{name}_hand", f"{name}_tool", "0.09 0 0")
    s += link(f"{name}_jaw", shape('<box size="0.04 0.01 0.03"/>', "0.07 0 0")
              + inertial(0.05, "0.07 0 0", "0 0 0", box_inertia(0.05, 0.04, 0.01, 0.03)))
    s += joint(f"{name}_gripper", "prismatic", f"{name}_hand", f"{name}_jaw", "0 -0.035 0", axis="0 1 0",
               limit='lower="0" upper="0.03" effort="20" velocity="0.05"')
    return s


def urdf() -> str:
    s = '<?xml version="1.0"?>\n<!-- written by tools/make_quadarm.py: a four-arm test robot (issue 15) -->\n'
    s += '<robot name="quadarm">\n'
    s += link("world")
    s += link("base_link", shape('<box size="0.44 0.44 0.5"/>', "0 0 0.25")
              + inertial(40.0, "0 0 0.25", "0 0 0", box_inertia(40.0, 0.44, 0.44, 0.5)))
    s += joint("pedestal", "fixed", "world", "base_link")
    for name, yaw in ARMS:
        s += arm(name, yaw)
    return s + "</robot>\n"


if __name__ == "__main__":
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(urdf())
    print(f"wrote {OUT}")
