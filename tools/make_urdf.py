"""Generate ``models/dualarm/dualarm.urdf``: the dual-arm tracked robot, from the dimensions below.

The URDF is committed; this script is how it was made (``python tools/make_urdf.py`` rewrites it, byte for
byte the same). Geometry is primitives only (box, cylinder, sphere): Pinocchio's urdfdom drops ``<capsule>``.
Collision shapes equal the visual shapes. Inertias are those of solid primitives of the given mass.

Frames follow REP 103: x forward, y left, z up; ``base_link`` sits on the ground (z = 0) under the chassis
centre. Both arms point straight up at q = 0; shoulder/elbow/wrist pitch joints turn about y (positive tips
the arm toward +x of its base frame), yaw joints about z, wrist rolls about the link axis.
"""

from __future__ import annotations

import math
from pathlib import Path
from xml.sax.saxutils import quoteattr

OUT = Path(__file__).resolve().parent.parent / "models" / "dualarm" / "dualarm.urdf"

COLORS = {
    "chassis": "0.42 0.45 0.30 1",
    "track": "0.12 0.12 0.12 1",
    "flipper": "0.20 0.20 0.22 1",
    "long": "0.95 0.62 0.10 1",
    "short": "0.15 0.45 0.85 1",
    "joint": "0.30 0.30 0.32 1",
    "finger": "0.75 0.75 0.78 1",
}


def fmt(*v: float) -> str:
    return " ".join(f"{x:.6g}" for x in v)


def inertia_box(m: float, x: float, y: float, z: float) -> tuple[float, float, float]:
    return (m * (y * y + z * z) / 12, m * (x * x + z * z) / 12, m * (x * x + y * y) / 12)


def inertia_cyl(m: float, r: float, h: float) -> tuple[float, float, float]:
    i = m * (3 * r * r + h * h) / 12
    return (i, i, m * r * r / 2)


class Urdf:
    def __init__(self, name: str) -> None:
        self.lines = ['<?xml version="1.0"?>', f"<robot name={quoteattr(name)}>"]
        for cname, rgba in COLORS.items():
            self.lines.append(f'  <material name="{cname}"><color rgba="{rgba}"/></material>')

    def link(self, name: str, shapes: list[tuple], mass: float, color: str) -> None:
        """shapes: (kind, xyz, rpy, dims) with kind box (dims = size xyz) / cylinder (r, h) / sphere (r,).
        The first shape carries the inertia (placed at its centre)."""
        kind, xyz, rpy, dims = shapes[0]
        if kind == "box":
            ixx, iyy, izz = inertia_box(mass, *dims)
        elif kind == "cylinder":
            ixx, iyy, izz = inertia_cyl(mass, *dims)
        else:
            ixx = iyy = izz = 0.4 * mass * dims[0] ** 2
        self.lines += [
            f'  <link name="{name}">',
            "    <inertial>",
            f'      <origin xyz="{fmt(*xyz)}" rpy="{fmt(*rpy)}"/>',
            f'      <mass value="{mass:.6g}"/>',
            f'      <inertia ixx="{ixx:.6g}" ixy="0" ixz="0" iyy="{iyy:.6g}" iyz="0" izz="{izz:.6g}"/>',
            "    </inertial>",
        ]
        for tag in ("visual", "collision"):
            for kind, xyz, rpy, dims in shapes:
                if kind == "box":
                    geom = f'<box size="{fmt(*dims)}"/>'
                elif kind == "cylinder":
                    geom = f'<cylinder radius="{dims[0]:.6g}" length="{dims[1]:.6g}"/>'
                else:
                    geom = f'<sphere radius="{dims[0]:.6g}"/>'
                mat = f'<material name="{color}"/>' if tag == "visual" else ""
                self.lines.append(
                    f'    <{tag}><origin xyz="{fmt(*xyz)}" rpy="{fmt(*rpy)}"/><geometry>{geom}</geometry>{mat}</{tag}>'
                )
        self.lines.append("  </link>")

    def empty_link(self, name: str) -> None:
        """A frame-only link (tiny inertia so pybullet does not substitute 1 kg)."""
        self.lines += [
            f'  <link name="{name}">',
            '    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.001"/>'
            '<inertia ixx="1e-07" ixy="0" ixz="0" iyy="1e-07" iyz="0" izz="1e-07"/></inertial>',
            "  </link>",
        ]

    def joint(
        self,
        name: str,
        kind: str,
        parent: str,
        child: str,
        xyz: tuple,
        rpy: tuple = (0, 0, 0),
        axis: tuple = (0, 0, 1),
        limits: tuple | None = None,
    ) -> None:
        """limits: (lower, upper, effort, velocity); lower/upper ignored for continuous joints."""
        self.lines += [
            f'  <joint name="{name}" type="{kind}">',
            f'    <parent link="{parent}"/><child link="{child}"/>',
            f'    <origin xyz="{fmt(*xyz)}" rpy="{fmt(*rpy)}"/>',
        ]
        if kind != "fixed":
            self.lines.append(f'    <axis xyz="{fmt(*axis)}"/>')
            lo, hi, effort, vel = limits
            if kind == "continuous":
                self.lines.append(f'    <limit effort="{effort:.6g}" velocity="{vel:.6g}"/>')
            else:
                self.lines.append(
                    f'    <limit lower="{lo:.6g}" upper="{hi:.6g}" effort="{effort:.6g}" velocity="{vel:.6g}"/>'
                )
            self.lines.append('    <dynamics damping="0.5" friction="0.0"/>')
        self.lines.append("  </joint>")

    def text(self) -> str:
        return "\n".join(self.lines + ["</robot>", ""])


ORIGIN = (0, 0, 0)
# the palm starts this far beyond the wrist-pitch sphere: with the self-collision threshold kept to the wrist
# roll link, the wrist pitch can then bend about 90 degrees (3 cm allowed only about 65 degrees)
PALM_GAP_M = 0.05
Y_AXIS = (0, 1, 0)
Z_AXIS = (0, 0, 1)
CYL_ALONG_X = (0, math.pi / 2, 0)
CYL_ALONG_Y = (math.pi / 2, 0, 0)


def arm(
    u: Urdf,
    prefix: str,
    mount_xyz: tuple,
    color: str,
    base_r: float,
    base_h: float,
    shoulder_z: float,
    upper_l: float,
    upper_r: float,
    fore_l: float,
    fore_r: float,
    wrist_l: float,
    hand: tuple,
    tool_l: float,
    yaw_limit: float,
    limits: dict,
    mass_scale: float,
    yaw_name: str,
) -> None:
    """A 6-DOF arm (yaw, shoulder pitch, elbow pitch, wrist roll-pitch-roll) with a 1-DOF parallel gripper."""
    u.empty_link(f"{prefix}_base")  # the arm base frame: walls are expressed here
    u.joint(f"{prefix}_mount", "fixed", "base_link", f"{prefix}_base", mount_xyz)
    # yaw (turret) link: a squat cylinder sitting on the mount
    u.link(f"{prefix}_{yaw_name}_link", [("cylinder", (0, 0, base_h / 2), ORIGIN, (base_r, base_h))],
           8 * mass_scale, "joint")
    u.joint(f"{prefix}_{yaw_name}", "revolute", f"{prefix}_base", f"{prefix}_{yaw_name}_link", (0, 0, 0),
            axis=Z_AXIS, limits=(-yaw_limit, yaw_limit, *limits["yaw"]))
    # shoulder: a hub across y, then the upper arm along z
    u.link(f"{prefix}_upper_arm_link", [
        ("cylinder", (0, 0, upper_l / 2), ORIGIN, (upper_r, upper_l)),
        ("cylinder", (0, 0, 0), CYL_ALONG_Y, (upper_r * 1.25, upper_r * 2.6)),
    ], 5 * mass_scale, color)
    u.joint(f"{prefix}_shoulder", "revolute", f"{prefix}_{yaw_name}_link", f"{prefix}_upper_arm_link",
            (0, 0, shoulder_z), axis=Y_AXIS, limits=limits["shoulder"])
    u.link(f"{prefix}_forearm_link", [
        ("cylinder", (0, 0, fore_l / 2), ORIGIN, (fore_r, fore_l)),
        ("cylinder", (0, 0, 0), CYL_ALONG_Y, (fore_r * 1.3, fore_r * 2.6)),
    ], 3 * mass_scale, color)
    u.joint(f"{prefix}_elbow", "revolute", f"{prefix}_upper_arm_link", f"{prefix}_forearm_link",
            (0, 0, upper_l), axis=Y_AXIS, limits=limits["elbow"])
    wr = fore_r * 0.9
    u.link(f"{prefix}_wrist1_link", [("cylinder", (0, 0, wrist_l / 2), ORIGIN, (wr, wrist_l))],
           0.8 * mass_scale, "joint")
    u.joint(f"{prefix}_wrist1", "revolute", f"{prefix}_forearm_link", f"{prefix}_wrist1_link",
            (0, 0, fore_l), axis=Z_AXIS, limits=limits["wrist1"])
    # wrist pitch: a sphere, and the roll flange (a neck along the roll axis, symmetric under wrist3) that
    # carries the palm PALM_GAP_M beyond the sphere: room for the self-collision margin against the wrist roll
    neck = ("cylinder", (0, 0, (0.9 * wr + wr + PALM_GAP_M) / 2), ORIGIN, (0.45 * wr, wr + PALM_GAP_M - 0.9 * wr))
    u.link(f"{prefix}_wrist2_link", [("sphere", (0, 0, 0), ORIGIN, (wr * 1.05,)), neck], 0.6 * mass_scale, "joint")
    u.joint(f"{prefix}_wrist2", "revolute", f"{prefix}_wrist1_link", f"{prefix}_wrist2_link",
            (0, 0, wrist_l + wr * 1.2), axis=Y_AXIS, limits=limits["wrist2"])
    hx, hy, hz = hand
    # hand: a palm box and the fixed jaw; the moving jaw is the gripper link
    wr = wr + PALM_GAP_M
    u.link(f"{prefix}_hand_link", [
        ("box", (0, 0, wr + hz / 2), ORIGIN, hand),
        ("box", (0, -hy / 2 + 0.006, wr + hz + tool_l / 2), ORIGIN, (hx * 0.8, 0.012, tool_l)),
    ], 0.8 * mass_scale, "joint")
    u.joint(f"{prefix}_wrist3", "revolute", f"{prefix}_wrist2_link", f"{prefix}_hand_link",
            (0, 0, 0), axis=Z_AXIS, limits=limits["wrist3"])
    u.link(f"{prefix}_finger_link", [("box", (0, 0, tool_l / 2), ORIGIN, (hx * 0.8, 0.012, tool_l))],
           0.1 * mass_scale, "finger")
    u.joint(f"{prefix}_gripper", "prismatic", f"{prefix}_hand_link", f"{prefix}_finger_link",
            (0, hy / 2 - 0.006, wr + hz), axis=(0, -1, 0), limits=limits["gripper"])
    u.empty_link(f"{prefix}_tool")
    u.joint(f"{prefix}_tool_joint", "fixed", f"{prefix}_hand_link", f"{prefix}_tool",
            (0, 0, wr + hz + tool_l * 0.75))


def build() -> str:
    u = Urdf("dualarm")
    # --- tracked base: chassis, two track modules (with a drive sprocket each), front and rear flipper pairs
    u.link("base_link", [("box", (0, 0, 0.19), ORIGIN, (0.80, 0.34, 0.22))], 60.0, "chassis")
    for side, y in (("left", 0.22), ("right", -0.22)):
        u.link(f"{side}_track_module", [("box", (0, 0, 0), ORIGIN, (1.0, 0.10, 0.22))], 15.0, "track")
        u.joint(f"{side}_track_mount", "fixed", "base_link", f"{side}_track_module", (0, y, 0.11))
        u.link(f"{side}_sprocket_link", [("cylinder", (0, 0, 0), CYL_ALONG_Y, (0.09, 0.104))], 2.0, "joint")
        u.joint(f"{side}_track", "continuous", f"{side}_track_module", f"{side}_sprocket_link", (0.40, 0, 0),
                axis=Y_AXIS, limits=(0, 0, 120.0, 25.0))
    for end, x, yaw in (("front", 0.45, 0.0), ("rear", -0.45, math.pi)):
        shapes = [("box", (0.17, s * 0.31, 0), ORIGIN, (0.34, 0.06, 0.10)) for s in (1, -1)]
        shapes.append(("cylinder", (0, 0, 0), CYL_ALONG_Y, (0.055, 0.68)))
        u.link(f"{end}_flippers_link", shapes, 6.0, "flipper")
        u.joint(f"{end}_flipper", "revolute", "base_link", f"{end}_flippers_link", (x, 0, 0.11), (0, 0, yaw),
                axis=Y_AXIS, limits=(-1.75, 1.75, 150.0, 1.0))
    # --- long arm on a turret at the top rear of the base (reach ~1.55 m from the shoulder)
    arm(u, "long_arm", (-0.15, 0, 0.30), "long", base_r=0.12, base_h=0.12, shoulder_z=0.16,
        upper_l=0.75, upper_r=0.045, fore_l=0.52, fore_r=0.038, wrist_l=0.10, hand=(0.08, 0.12, 0.05),
        tool_l=0.10, yaw_limit=math.pi, mass_scale=1.0, yaw_name="turret",
        limits={"yaw": (150.0, 1.0), "shoulder": (-2.0, 2.0, 200.0, 0.8), "elbow": (-2.6, 2.6, 120.0, 1.0),
                "wrist1": (-math.pi, math.pi, 30.0, 2.0), "wrist2": (-2.0, 2.0, 30.0, 2.0),
                "wrist3": (-math.pi, math.pi, 20.0, 2.5), "gripper": (0.0, 0.08, 60.0, 0.1)})
    # --- short dexterous arm at the front (reach ~0.62 m from the shoulder)
    arm(u, "short_arm", (0.28, 0, 0.30), "short", base_r=0.07, base_h=0.08, shoulder_z=0.12,
        upper_l=0.25, upper_r=0.032, fore_l=0.19, fore_r=0.028, wrist_l=0.08, hand=(0.06, 0.09, 0.06),
        tool_l=0.08, yaw_limit=2.8, mass_scale=0.4, yaw_name="yaw",
        limits={"yaw": (40.0, 1.5), "shoulder": (-2.2, 2.2, 60.0, 1.5), "elbow": (-2.6, 2.6, 40.0, 1.8),
                "wrist1": (-math.pi, math.pi, 10.0, 2.5), "wrist2": (-2.1, 2.1, 10.0, 2.5),
                "wrist3": (-math.pi, math.pi, 8.0, 3.0), "gripper": (0.0, 0.06, 30.0, 0.1)})
    return u.text()


def main() -> None:
    OUT.write_text(build())
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
