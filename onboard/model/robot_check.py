"""``onboard robot check [--config FILE] [--png FILE]``: the setup assistant's check of a robot description
(issue 15 item 4, as MoveIt's setup assistant does for its packages), before anything drives it.

It loads the description the service would load (``[model]`` paths, ``[safety]`` walls and distances,
``[motors]`` drives of the configuration) and names every problem it finds:

- the URDF or SRDF does not load;
- a ``<collision>`` element of the URDF is missing after loading (Pinocchio's URDF parser drops what it cannot
  read, e.g. ``<capsule>``, with only a message on stderr): the supervisor would not see that part;
- the description (``onboard/model/description.py``: SRDF groups and end effectors, ``[robot]``) is
  inconsistent, or differs from the arms this code still drives; an SRDF ``<disable_collisions>`` names an
  unknown link;
- a preset outside the joint limits (minus the gate's margin), closer than d0 to the robot or the ground with
  the other arm in any of its presets, or with the tool outside its walls;
- a wall box no sampled configuration puts the tool in (an unreachable box: the arm could never move);
- a joint without a drive, or a drive for a joint the model does not have.

A link drawn but not collided that moves with an arm is a warning, not a problem (a cosmetic part may lie
inside a colliding one; make sure it does: nothing protects it otherwise). Then it prints a summary (arms,
joints, tool frames, walls, presets with their clearances, pairs) and, with ``--png``, a picture: each arm's
skeleton in each preset inside its wall box. Exit status 0 when there is no problem, 1 otherwise.
"""

from __future__ import annotations

import argparse
import math
import sys
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from onboard.config import ConfigError

WALL_SAMPLES = 2000
SEED = 15


@dataclass(frozen=True)
class Problem:
    where: str   # the part of the description ("urdf", "srdf", "presets", "walls", "drives", an arm)
    what: str

    def __str__(self) -> str:
        return f"{self.where}: {self.what}"


@dataclass
class Report:
    summary: list[str]
    problems: list[Problem]


def _urdf_collisions(urdf_path: Path) -> dict[str, int]:
    """Per link: the number of ``<collision>`` elements in the URDF text."""
    root = ET.parse(urdf_path).getroot()
    return {ln.get("name"): len(ln.findall("collision")) for ln in root.findall("link")}


def _srdf(srdf_path: Path) -> ET.Element:
    return ET.parse(srdf_path).getroot()


def check(cfg) -> Report:
    """Check the description of ``cfg`` (a :class:`onboard.service.config.ServiceConfig`): its own arms (the
    description's groups), whatever robot it is."""
    from onboard.model.presets import Presets
    from onboard.model.robot_model import RobotModel

    problems: list[Problem] = []
    summary: list[str] = []
    try:
        urdf, srdf, presets_path = (cfg.model.path(cfg.model.urdf), cfg.model.path(cfg.model.srdf),
                                    cfg.model.path(cfg.model.presets))
    except ConfigError as e:
        return Report(summary, [Problem("model", str(e))])
    for kind, path in (("urdf", urdf), ("srdf", srdf)):
        if not path.exists():
            problems.append(Problem(kind, f"{path} does not exist"))
    if problems:
        return Report(summary, problems)
    # the description (SRDF groups, end effectors, [robot])
    root = _srdf(srdf)
    urdf_links = set(_urdf_collisions(urdf))
    from onboard.model.description import DescriptionError, RobotDescription

    for dc in root.iter("disable_collisions"):
        for attr in ("link1", "link2"):
            if dc.get(attr) not in urdf_links:
                problems.append(Problem("srdf", f"<disable_collisions> names {dc.get(attr)!r}, not a link of "
                                                f"{urdf.name}"))
    try:
        desc = RobotDescription.load(urdf, srdf, cfg.robot)
    except DescriptionError as e:
        problems.append(Problem("srdf", str(e)))
        summary.append("the model was not loaded: its description is inconsistent (below)")
        return Report(summary, problems)
    if not presets_path.exists() and not desc.presets:
        problems.append(Problem("presets", f"{presets_path} does not exist and the SRDF has no group_state"))
        return Report(summary, problems)
    arms = desc.arm_names
    try:
        model = RobotModel(urdf, srdf, description=desc)
    except Exception as e:  # noqa: BLE001 - named, not raised: the check reports every problem it can
        return Report(summary, [Problem("urdf", f"{urdf.name} does not load: {type(e).__name__}: {e}")])
    summary.append(f"model {urdf.name} + {srdf.name}: {model.nq} joints in q, "
                   f"{len(model.geom.geometryObjects)} collision objects, {len(model.geom.collisionPairs)} pairs "
                   f"({len(model.disabled_pairs)} link pairs disabled by the SRDF); base {desc.base}, ground at "
                   f"z = {desc.ground_z_m} m")
    for name, cov in sorted(model.mesh_covers.items()):
        if name in model.mesh_parts_source:
            parts = [c for n, c in model.mesh_covers.items() if n == name or n.startswith(f"{name}p")]
            summary.append(f"  mesh {name}: cut into {len(parts)} convex parts ({model.mesh_parts_source[name]}), "
                           f"hulls of {min(c.hull_vertices for c in parts)}-{max(c.hull_vertices for c in parts)} "
                           "vertices, each holding the mesh triangles nearest it")
        elif not any(name.startswith(f"{src}p") for src in model.mesh_parts_source):
            summary.append(f"  mesh {name}: {cov.mesh_vertices} vertices -> convex hull of {cov.hull_vertices}"
                           + (f" (simplified, margin {1e3 * cov.margin_m:.1f} mm)" if cov.margin_m > 0 else ""))

    # collision elements the parser dropped
    loaded: dict[str, int] = {}
    for link in model.geom_link:
        loaded[link] = loaded.get(link, 0) + 1
    for link, n in sorted(_urdf_collisions(urdf).items()):
        if n > loaded.get(link, 0):
            problems.append(Problem("urdf", f"link {link}: {n} <collision> element(s) in the URDF, "
                                            f"{loaded.get(link, 0)} after loading (the parser drops shapes it "
                                            "cannot read, e.g. <capsule>: use box, cylinder or sphere)"))

    # each arm: joints, frames, pairs; links drawn on the arm but not collided
    pm = model.model
    for arm in arms:
        a = desc.arm(arm)
        drawn = sorted(ln for ln in model.visual_only_links if model.arm_of_link(ln) == arm)
        summary.append(f"{arm}: joints {', '.join(a.joints)}; base frame {a.base_frame}, tool frame "
                       f"{a.tool_frame}; gripper {a.gripper_joint or 'none'}; {len(model.robot_pairs[arm])} pairs "
                       f"against the robot, {len(model.group_ground_pairs[arm])} against the ground")
        if drawn:
            summary.append(f"  warning: {', '.join(drawn)} move with {arm}, drawn but not collided (no "
                           "<collision>): make sure each lies inside a link that collides")
    other = sorted(set(pm.names[1:]) - {j for a in desc.arms for j in (*a.joints, a.gripper_joint) if j}
                   - set(desc.tracks) - set(desc.flippers) - set(model.mimic))
    for j, (lead, k, off) in sorted(model.mimic.items()):
        summary.append(f"joint {j} mimics {lead} (x {k:g} + {off:g})")
    if other:
        summary.append(f"joints of no arm, held at their neutral value: {', '.join(other)}")

    # presets
    presets = None
    try:
        presets = Presets(model, presets_path)
    except Exception as e:  # noqa: BLE001
        problems.append(Problem("presets", f"{presets_path.name}: {e}"))
    sc = cfg.safety
    walls = None
    try:
        from onboard.safety.walls import Walls

        walls = Walls(model, sc, 0.005)
    except Exception as e:  # noqa: BLE001
        problems.append(Problem("walls", f"the wall configuration does not load: {e}"))
    if presets is not None:
        margin = sc.joint_margin_rad
        for arm in arms:
            idx = model.arm_q_indices[arm]
            joints = desc.arm(arm).joints
            for name in presets.names(arm):
                v = presets.get(arm, name)
                lo, hi = model.lower[idx] + margin, model.upper[idx] - margin
                for j in np.flatnonzero((v < lo) | (v > hi)).tolist():
                    problems.append(Problem("presets", f"{arm}.{name}: {joints[j]} = {v[j]:.3f} within "
                                                       f"{margin} rad of its limit (the joint gate holds it there)"))
        for arm in arms:
            for name in presets.names(arm):
                worst = (math.inf, "", math.inf, "")
                # the other arms in each of their presets (every combination: at most 4 arms)
                combos = [{}]
                for o in arms:
                    if o != arm:
                        combos = [{**c, o: n} for c in combos for n in presets.names(o)]
                for names in combos:
                    q = presets.full_configuration({arm: name, **names})
                    r = model.min_distance(q, arm)
                    g = model.min_distance(q, arm, ground=True)
                    if r.distance_m < worst[0]:
                        worst = (r.distance_m, f"{r.body_arm} - {r.body_other}", worst[2], worst[3])
                    if g.distance_m < worst[2]:
                        worst = (worst[0], worst[1], g.distance_m, g.body_arm)
                    if walls is not None:
                        model.forward(q)
                        ex = walls.excess(walls.positions())
                        for i, (wa, frame) in enumerate(walls.frames):
                            if wa == arm and ex[i] > sc.wall_tolerance_m:
                                problems.append(Problem("presets", f"{arm}.{name}: {frame} {1e3 * ex[i]:.0f} mm "
                                                                   f"outside the {arm} walls"))
                if worst[0] < sc.d0_m:
                    problems.append(Problem("presets", f"{arm}.{name}: {worst[1]} {1e3 * worst[0]:.1f} mm apart, "
                                                       f"below d0 = {1e3 * sc.d0_m:.0f} mm"))
                if worst[2] < sc.ground_d0_m:
                    problems.append(Problem("presets", f"{arm}.{name}: {worst[3]} {1e3 * worst[2]:.1f} mm above "
                                                       f"the ground, below {1e3 * sc.ground_d0_m:.0f} mm"))
                summary.append(f"  preset {arm}.{name}: closest {worst[1]} {1e3 * worst[0]:.0f} mm, ground "
                               f"{1e3 * worst[2]:.0f} mm (worst over the other arms' presets)")

    # wall boxes the tool can reach
    if walls is not None:
        rng = np.random.default_rng(SEED)
        inside = {arm: 0 for arm in arms}
        tool_rows = {a: i for i, (a, f) in enumerate(walls.frames) if f == desc.arm(a).tool_frame}
        for _ in range(WALL_SAMPLES):
            model.forward(model.random_q(rng))
            ex = walls.excess(walls.positions())
            for arm, i in tool_rows.items():
                inside[arm] += int(ex[i] <= 0.0)
        for arm in arms:
            lo, hi = sc.wall_box(arm)
            a = desc.arm(arm)
            share = inside[arm] / WALL_SAMPLES
            summary.append(f"{arm} walls (in {a.base_frame}): x [{lo[0]}, {hi[0]}], y [{lo[1]}, {hi[1]}], "
                           f"z [{lo[2]}, {hi[2]}] m; the tool is inside in {100 * share:.1f} % of "
                           f"{WALL_SAMPLES} random configurations")
            if inside[arm] == 0:
                problems.append(Problem("walls", f"{arm}: no sampled configuration puts {a.tool_frame} inside its "
                                                 "wall box: the box is out of reach (check its frame and extent)"))

    # drives
    drives = set(cfg.motors.nodes)
    known = (set(model.joint_names) | set(desc.tracks)) - set(model.mimic)   # a mimic joint: its lead's drive
    if drives & known:
        for j in sorted(known - drives):
            problems.append(Problem("drives", f"joint {j} has no drive in [motors.nodes]"))
        for j in sorted(drives - known):
            problems.append(Problem("drives", f"[motors.nodes] {j} is not a joint of {urdf.name}"))
        summary.append(f"drives: {len(drives)} on buses {', '.join(sorted(cfg.motors.buses))}")
    else:
        problems.append(Problem("drives", f"no [motors.nodes] entry names a joint of {urdf.name}"))
    # what the layers above the model drive today
    if len(arms) > 2:   # reported in the status messages' extension fields; the HUD draws every arm
        summary.append(f"link: {', '.join(arms[2:])} reported in the status messages' extension fields; the "
                       "HUD draws every arm's walls and distance")
    return Report(summary, list(dict.fromkeys(problems)))   # each once (a preset is met with every other's)


def picture(cfg, out: Path) -> Path:
    """Each arm's skeleton (its joints' origins, base to tool) in every preset, inside its wall box (root frame
    axes; the ground plane drawn at its height). Matplotlib, no display needed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from onboard.model.description import RobotDescription
    from onboard.model.presets import Presets
    from onboard.model.robot_model import RobotModel

    urdf, srdf = cfg.model.path(cfg.model.urdf), cfg.model.path(cfg.model.srdf)
    desc = RobotDescription.load(urdf, srdf, cfg.robot)
    model = RobotModel(urdf, srdf, description=desc)
    presets = Presets(model, cfg.model.path(cfg.model.presets))
    palette = ("tab:orange", "tab:blue", "tab:green", "tab:purple")
    colors = {a: palette[i] for i, a in enumerate(model.arms)}
    names = sorted(set.intersection(*(set(presets.names(a)) for a in model.arms)))
    fig = plt.figure(figsize=(6.0 * len(names), 5.6))
    pm = model.model
    for n, name in enumerate(names):
        ax = fig.add_subplot(1, len(names), n + 1, projection="3d")
        q = presets.full_configuration({a: name for a in model.arms})
        model.forward(q)
        for arm in model.arms:
            a = desc.arm(arm)
            base = model.data.oMf[model.frame_ids[a.base_frame]]
            pts = [np.array(base.translation)]
            pts += [np.array(model.data.oMi[pm.getJointId(j)].translation) for j in a.joints]
            pts.append(np.array(model.data.oMf[model.frame_ids[a.tool_frame]].translation))
            p = np.array(pts)
            ax.plot(p[:, 0], p[:, 1], p[:, 2], "-o", color=colors[arm], lw=2.5, ms=3, label=arm)
            lo, hi = (np.array(v, dtype=float) for v in cfg.safety.wall_box(arm))
            corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
            world = corners @ np.asarray(base.rotation).T + np.asarray(base.translation)
            for i in range(8):
                for j in range(i + 1, 8):
                    if np.sum(corners[i] != corners[j]) == 1:   # an edge of the box
                        e = world[[i, j]]
                        ax.plot(e[:, 0], e[:, 1], e[:, 2], color=colors[arm], lw=0.7, alpha=0.6)
        g = np.array([[-1.0, -1.0], [2.0, -1.0], [2.0, 1.0], [-1.0, 1.0], [-1.0, -1.0]])
        ax.plot(g[:, 0], g[:, 1], np.full(5, model.ground_z_m), color="0.5", lw=0.8)
        ax.set_title(f"preset '{name}' (walls: thin boxes)")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_zlabel("z (m)")
        ax.set_box_aspect((3, 2, 1.6))
        ax.legend(loc="upper left")
    fig.suptitle(f"onboard robot check: {cfg.model.urdf} - arm skeletons and wall boxes")
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=80)
    plt.close(fig)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="onboard robot", description="check a robot description before driving it")
    sub = ap.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("check", help="validate the description and print a summary")
    c.add_argument("--config", help="TOML configuration (default: models/default.toml)")
    c.add_argument("--png", help="also draw the arms in their presets inside their walls")
    from onboard.model import srdf_pairs as sp

    g = sub.add_parser("srdf", help="compute the collision pairs to disable (adjacent / always / rigid / never)")
    g.add_argument("--config", help="TOML configuration naming the URDF and SRDF (default: models/default.toml)")
    g.add_argument("-o", "--out", help="write the SRDF here (default: print it); the configured SRDF is the input")
    g.add_argument("--samples", type=int, default=sp.DEFAULT_SAMPLES)
    g.add_argument("--seed", type=int, default=sp.DEFAULT_SEED)
    g.add_argument("--never-margin", type=float, default=sp.DEFAULT_NEVER_MARGIN_M,
                   help="a pair never closer than this (m) in the samples is disabled")
    g.add_argument("--check", action="store_true", help="exit 1 if --out (or the configured SRDF) differs")
    args = ap.parse_args(argv)
    from onboard.config import ConfigError
    from onboard.service.config import load_config

    try:
        cfg = load_config(args.config)
    except (ConfigError, OSError) as e:
        print(f"1 problem(s):\n  - configuration: {e}")
        return 1
    if args.cmd == "srdf":
        try:
            return sp.srdf_main(cfg.model.path(cfg.model.urdf), cfg.model.path(cfg.model.srdf),
                                Path(args.out) if args.out else None, args.samples, args.seed,
                                args.never_margin, args.check)
        except sp.SrdfPairsError as e:
            print(f"onboard robot srdf: {e}", file=sys.stderr)
            return 1
    report = check(cfg)
    for line in report.summary:
        print(line)
    if args.png and not any(p.where in ("urdf", "presets") and "does not" in p.what for p in report.problems):
        print(f"picture: {picture(cfg, Path(args.png))}")
    if report.problems:
        print(f"{len(report.problems)} problem(s):")
        for p in report.problems:
            print(f"  - {p}")
        return 1
    print("no problems")
    return 0
