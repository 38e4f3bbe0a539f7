"""Writes ``models/onearm/onearm.urdf``: a one-arm test robot for issue 15 item 2 (any number of arms from one to
four). Not a product: a wheeled chassis (two driven wheels, two ball casters) with one six-joint arm mounted on
its deck near the front (yaw, shoulder, elbow, then a pitch-yaw-roll wrist whose singularity, the roll axis on
the pitch axis, is at a wrist yaw of 90 deg, beyond the joint's limits; the yaw turns past +-pi so that the arm
can stow turned back over the deck) and a two-jaw gripper (a prismatic jaw, the other jaw a ``<mimic>`` of it).
The arm can fold back over the chassis, reach the ground ahead of it and out past its wall, so that the
self-collision protection against its own base, the ground protection and the walls are exercised with one arm.
Primitives only (boxes, cylinders, spheres), masses and inertias from their shapes so that the twin's physics is
plausible; a frame without a body gets a token inertia. base_link's origin is on the wheels' axle, 0.11 m above
the floor ([robot].ground_z_m = -0.11); the casters are part of the chassis (rigid), so that the lowest point of
the root body is on the floor, as the oracle takes it.

    python tools/make_onearm.py      # then: onboard robot srdf --config models/onearm/robot.toml -o ...
"""

from __future__ import annotations

from pathlib import Path

try:   # the URDF writer: imported as tools.make_onearm (tests), or run as a script from tools/
    from tools.make_quadarm import box_inertia, cylinder_inertia, inertial, joint, link, shape
except ImportError:
    from make_quadarm import box_inertia, cylinder_inertia, inertial, joint, link, shape

OUT = Path(__file__).resolve().parents[1] / "models" / "onearm" / "onearm.urdf"
# base_link's origin is on the wheels' axle, so the floor is at z = -WHEEL_R in it ([robot].ground_z_m)
CHASSIS = (0.8, 0.44, 0.2)  # m, the chassis box (x, y, z)
WHEEL_R, WHEEL_W, WHEEL_Y = 0.11, 0.06, 0.27  # the driven wheels' radius, width and distance from the axis
FLOOR = -WHEEL_R
CHASSIS_Z = FLOOR + 0.12  # m, its underside, 0.12 m above the floor
CASTER_R, CASTER_X = 0.06, 0.32  # the ball casters' radius and distance ahead / behind
MOUNT = (0.22, 0.0, CHASSIS_Z + CHASSIS[2])  # the arm's base frame on the chassis top
TURRET_H, UPPER, FORE = 0.12, 0.40, 0.35  # m: the shoulder's height above the mount, the two link lengths
WRIST1 = 0.12  # m from the wrist pitch axis to the wrist yaw axis (the roll axis crosses it)
HAND_X, JAW_X, TOOL_X = 0.07, 0.135, 0.16  # m beyond the yaw axis: the hand box, the jaws, the tool frame
ALONG_X = "0 1.5707963267948966 0"  # a cylinder along its link's x
ALONG_Y = "1.5707963267948966 0 0"  # a cylinder along its link's y


def sphere_inertia(m: float, r: float) -> tuple[float, float, float]:
    i = 2 * m * r * r / 5
    return i, i, i


def base() -> str:
    cx, cy, cz = CHASSIS
    zc = round(CHASSIS_Z + cz / 2, 9)
    body = shape(f'<box size="{cx} {cy} {cz}"/>', f"0 0 {zc}")
    for x in (CASTER_X, -CASTER_X):  # ball casters under the chassis, rigidly part of it
        body += shape(f'<sphere radius="{CASTER_R}"/>', f"{x} 0 {FLOOR + CASTER_R:g}")
    body += inertial(30.0, f"0 0 {zc}", "0 0 0", box_inertia(30.0, cx, cy, cz))
    s = link("base_link", body)
    for side, y in (("left", WHEEL_Y), ("right", -WHEEL_Y)):
        s += link(
            f"{side}_wheel_link",
            shape(f'<cylinder radius="{WHEEL_R}" length="{WHEEL_W}"/>', "0 0 0", ALONG_Y)
            + inertial(1.5, "0 0 0", ALONG_Y, cylinder_inertia(1.5, WHEEL_R, WHEEL_W)),
        )
        s += joint(
            f"{side}_wheel",
            "continuous",
            "base_link",
            f"{side}_wheel_link",
            f"0 {y} 0",
            axis="0 1 0",
            limit='effort="30" velocity="12"',
        )
    return s


def arm() -> str:
    s = link("arm_base")
    s += joint("arm_mount", "fixed", "base_link", "arm_base", " ".join(f"{v:.9g}" for v in MOUNT))
    s += link(
        "arm_turret",
        shape(f'<cylinder radius="0.07" length="{TURRET_H}"/>', f"0 0 {TURRET_H / 2}")
        + inertial(2.5, f"0 0 {TURRET_H / 2}", "0 0 0", cylinder_inertia(2.5, 0.07, TURRET_H)),
    )
    s += joint(
        "arm_yaw",
        "revolute",
        "arm_base",
        "arm_turret",
        axis="0 0 1",
        limit='lower="-3.25" upper="3.25" effort="60" velocity="1.0"',
    )
    s += link(
        "arm_upper",
        shape(f'<cylinder radius="0.045" length="{UPPER}"/>', f"{UPPER / 2} 0 0", ALONG_X)
        + inertial(2.0, f"{UPPER / 2} 0 0", ALONG_X, cylinder_inertia(2.0, 0.045, UPPER)),
    )
    s += joint(
        "arm_shoulder",
        "revolute",
        "arm_turret",
        "arm_upper",
        f"0 0 {TURRET_H}",
        axis="0 1 0",
        limit='lower="-2.2" upper="1.4" effort="120" velocity="1.0"',
    )
    # the forearm's cylinder stops short of the wrist ball, so that its capsule (robot_model.py) does too
    s += link(
        "arm_fore",
        shape(f'<cylinder radius="0.035" length="{FORE - 0.05}"/>', f"{FORE / 2} 0 0", ALONG_X)
        + inertial(1.4, f"{FORE / 2} 0 0", ALONG_X, cylinder_inertia(1.4, 0.035, FORE - 0.05)),
    )
    s += joint(
        "arm_elbow",
        "revolute",
        "arm_upper",
        "arm_fore",
        f"{UPPER} 0 0",
        axis="0 1 0",
        limit='lower="-2.6" upper="2.6" effort="60" velocity="1.0"',
    )
    # the wrist: a ball on the pitch axis, a ball on the yaw axis WRIST1 beyond it (the roll axis crosses it),
    # so that links two joints apart stay beyond the self-collision threshold but near the wrist pitch's limits
    s += link(
        "arm_wrist1",
        shape('<sphere radius="0.045"/>', "0 0 0") + inertial(0.5, "0 0 0", "0 0 0", sphere_inertia(0.5, 0.045)),
    )
    s += joint(
        "arm_wrist_pitch",
        "revolute",
        "arm_fore",
        "arm_wrist1",
        f"{FORE} 0 0",
        axis="0 1 0",
        limit='lower="-1.75" upper="1.75" effort="20" velocity="1.5"',
    )
    s += link(
        "arm_wrist2",
        shape('<sphere radius="0.035"/>', "0 0 0") + inertial(0.3, "0 0 0", "0 0 0", sphere_inertia(0.3, 0.035)),
    )
    s += joint(
        "arm_wrist_yaw",
        "revolute",
        "arm_wrist1",
        "arm_wrist2",
        f"{WRIST1} 0 0",
        axis="0 0 1",
        limit='lower="-1.3" upper="1.3" effort="20" velocity="1.5"',
    )
    s += link(
        "arm_hand",
        shape('<box size="0.06 0.05 0.1"/>', f"{HAND_X} 0 0")
        + inertial(0.5, f"{HAND_X} 0 0", "0 0 0", box_inertia(0.5, 0.06, 0.05, 0.1)),
    )
    s += joint(
        "arm_wrist_roll",
        "revolute",
        "arm_wrist2",
        "arm_hand",
        axis="1 0 0",
        limit='lower="-2.9" upper="2.9" effort="10" velocity="1.5"',
    )
    s += link("arm_tool")
    s += joint("arm_flange", "fixed", "arm_hand", "arm_tool", f"{TOOL_X} 0 0")
    for side, z, ax in (("upper", 0.04, "0 0 -1"), ("lower", -0.04, "0 0 1")):  # the jaws close along z
        s += link(
            f"arm_jaw_{side}",
            shape('<box size="0.07 0.03 0.01"/>', "0 0 0")
            + inertial(0.05, "0 0 0", "0 0 0", box_inertia(0.05, 0.07, 0.03, 0.01)),
        )
        mimic = '<mimic joint="arm_gripper" multiplier="1" offset="0"/>' if side == "lower" else ""
        s += joint(
            "arm_gripper" if side == "upper" else "arm_gripper_mimic",
            "prismatic",
            "arm_hand",
            f"arm_jaw_{side}",
            f"{JAW_X} 0 {z}",
            axis=ax,
            limit='lower="0" upper="0.03" effort="20" velocity="0.05"',
            extra=mimic,
        )
    return s


def urdf() -> str:
    s = '<?xml version="1.0"?>\n<!-- written by tools/make_onearm.py: a one-arm test robot (issue 15) -->\n'
    s += '<robot name="onearm">\n'
    s += base()
    s += arm()
    return s + "</robot>\n"


if __name__ == "__main__":
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(urdf())
    print(f"wrote {OUT}")
