"""The robot description as data (issue 15 item 1, first part): what the code needs to know of a robot beyond
its URDF, read the MoveIt way from the SRDF, plus a ``[robot]`` table for what the SRDF cannot say.

From the SRDF:

- each teleoperated arm is a ``<group>`` with a ``<chain base_link=... tip_link=.../>``: its joints are the
  actuated joints (revolute, continuous, prismatic) of the URDF chain from the chain's base link to its tip
  link, in order; its base frame is the base link (where its walls are), its tool frame the tip link;
- its gripper is the ``<end_effector parent_group="ARM" group="G">`` whose group ``G`` lists the gripper's
  ``<joint>`` (none: an arm without a gripper);
- ``<group_state name="N" group="ARM">`` with a ``<joint name value>`` for each arm joint is a preset
  (optional: ``models/dualarm/presets.toml`` otherwise).

From ``[robot]`` (``onboard.config.RobotConfig``): ``arms`` (which groups are teleoperated arms, in order; empty:
every group with a chain), ``base`` (``tracked``, ``wheeled`` or ``fixed``), ``flippers`` and ``tracks`` (joints
of the URDF), ``ground_z_m`` (the ground plane's height in the URDF's root frame).

Every inconsistency raises :class:`DescriptionError` naming the file, the element and what is wrong. Pure: reads
two files, no Pinocchio.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from onboard.config import ConfigError

ACTUATED = ("revolute", "continuous", "prismatic")
BASE_KINDS = ("tracked", "wheeled", "fixed")


class DescriptionError(ConfigError):
    """The URDF, SRDF and ``[robot]`` table do not describe a robot this code can drive; the message says why."""


@dataclass(frozen=True)
class ArmDescription:
    name: str                      # the SRDF group
    joints: tuple[str, ...]        # actuated joints, base to tip
    base_frame: str                # the chain's base link: the arm's walls are in this frame
    tool_frame: str                # the chain's tip_link
    gripper_joint: str | None      # the end effector's joint, None without one


@dataclass(frozen=True)
class RobotDescription:
    arms: tuple[ArmDescription, ...]
    base: str = "fixed"
    flippers: tuple[str, ...] = ()
    tracks: tuple[str, ...] = ()
    presets: Mapping[str, Mapping[str, tuple[float, ...]]] = field(default_factory=dict)   # arm -> name -> values
    ground_z_m: float = 0.0        # the ground plane's height in the URDF's root frame
    capsules: bool = True          # elongated cylinders as capsules (robot_model.py)
    decompose_meshes: tuple[str, ...] = ()   # links whose meshes are cut into convex parts (meshes.py)
    mesh_parts: str = ""           # where those parts are kept (relative to models/; "": the user's cache)
    gravity_compensated: tuple[str, ...] = ()   # joints whose gravity load is carried outside the drives

    @property
    def arm_names(self) -> tuple[str, ...]:
        return tuple(a.name for a in self.arms)

    def arm(self, name: str) -> ArmDescription:
        for a in self.arms:
            if a.name == name:
                return a
        raise KeyError(f"no arm {name!r}; arms are {', '.join(self.arm_names)}")

    @classmethod
    def load(cls, urdf_path: str | Path, srdf_path: str | Path, robot: object | None = None) -> RobotDescription:
        """``robot``: a ``RobotConfig`` (or anything with ``arms``, ``base``, ``flippers``, ``tracks``)."""
        urdf_path, srdf_path = Path(urdf_path), Path(srdf_path)
        try:
            urdf = ET.parse(urdf_path).getroot()
            srdf = ET.parse(srdf_path).getroot()
        except (OSError, ET.ParseError) as e:
            raise DescriptionError(f"robot description: {e}") from e
        links = {ln.get("name") for ln in urdf.findall("link")}
        joints = {j.get("name"): j for j in urdf.findall("joint")}
        parent_joint = {j.find("child").get("link"): j for j in joints.values() if j.find("child") is not None}
        groups = {g.get("name"): g for g in srdf.iter("group")}
        s = srdf_path.name

        def chain(group: str, g: ET.Element) -> tuple[tuple[str, ...], str, str]:
            c = g.find("chain")
            base, tip = c.get("base_link"), c.get("tip_link")
            for what, link in (("base_link", base), ("tip_link", tip)):
                if link not in links:
                    raise DescriptionError(f"{s}: group {group}: {what} {link!r} is not a link of {urdf_path.name}")
            out, link = [], tip
            while link != base:
                j = parent_joint.get(link)
                if j is None:
                    raise DescriptionError(f"{s}: group {group}: {base} is not an ancestor of {tip} in "
                                           f"{urdf_path.name}")
                if j.get("type") in ACTUATED:
                    out.append(j.get("name"))
                link = j.find("parent").get("link")
            if not out:
                raise DescriptionError(f"{s}: group {group}: no actuated joint between {base} and {tip}")
            return tuple(reversed(out)), base, tip

        wanted = list(getattr(robot, "arms", ()) or ())
        if not wanted:
            wanted = [n for n, g in groups.items() if g.find("chain") is not None]
        if not 1 <= len(wanted) <= 4:
            raise DescriptionError(f"{s}: {len(wanted)} arms ({', '.join(wanted) or 'none'}); 1 to 4 are supported")
        grippers: dict[str, str] = {}
        for ee in srdf.iter("end_effector"):
            arm, grp = ee.get("parent_group"), ee.get("group")
            if grp not in groups:
                raise DescriptionError(f"{s}: end_effector {ee.get('name')}: group {grp!r} is not defined")
            gj = [j.get("name") for j in groups[grp].findall("joint")]
            if len(gj) != 1 or gj[0] not in joints:
                raise DescriptionError(f"{s}: end_effector {ee.get('name')}: group {grp} must list one joint of "
                                       f"{urdf_path.name}, has {gj}")
            grippers[arm] = gj[0]
        arms = []
        for name in wanted:
            g = groups.get(name)
            if g is None:
                raise DescriptionError(f"{s}: [robot].arms names {name!r}, which is not an SRDF group")
            if g.find("chain") is None:
                raise DescriptionError(f"{s}: group {name} has no <chain base_link=... tip_link=...>")
            js, base, tip = chain(name, g)
            arms.append(ArmDescription(name, js, base, tip, grippers.get(name)))
        presets: dict[str, dict[str, tuple[float, ...]]] = {}
        for gs in srdf.iter("group_state"):
            arm = gs.get("group")
            if arm not in wanted:
                continue
            values = {j.get("name"): float(j.get("value")) for j in gs.findall("joint")}
            a = arms[wanted.index(arm)]
            missing = [j for j in a.joints if j not in values]
            if missing:
                raise DescriptionError(f"{s}: group_state {gs.get('name')} of {arm} lacks {', '.join(missing)}")
            presets.setdefault(arm, {})[gs.get("name")] = tuple(values[j] for j in a.joints)
        base = str(getattr(robot, "base", "fixed"))
        if base not in BASE_KINDS:
            raise DescriptionError(f"[robot].base = {base!r}: one of {', '.join(BASE_KINDS)}")
        extra: dict[str, Sequence[str]] = {k: tuple(getattr(robot, k, ()) or ())
                                           for k in ("flippers", "tracks", "gravity_compensated")}
        for k, names in extra.items():
            for j in names:
                if j not in joints:
                    raise DescriptionError(f"[robot].{k}: {j!r} is not a joint of {urdf_path.name}")
                if k == "gravity_compensated" and joints[j].get("type") not in ACTUATED:
                    raise DescriptionError(f"[robot].{k}: {j!r} is a {joints[j].get('type')} joint of "
                                           f"{urdf_path.name}: only a moving joint carries a load")
        if base == "tracked" and not extra["tracks"]:
            raise DescriptionError("[robot].base = \"tracked\" needs its two track joints in [robot].tracks")
        decompose = tuple(getattr(robot, "decompose_meshes", ()) or ())
        for link in decompose:
            if link not in links:
                raise DescriptionError(f"[robot].decompose_meshes: {link!r} is not a link of {urdf_path.name}")
        return cls(tuple(arms), base, tuple(extra["flippers"]), tuple(extra["tracks"]), presets,
                   float(getattr(robot, "ground_z_m", 0.0)), bool(getattr(robot, "capsules", True)), decompose,
                   str(getattr(robot, "mesh_parts", "") or ""), tuple(extra["gravity_compensated"]))
