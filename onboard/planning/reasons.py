"""Why a switch cannot be planned inside the walls, and what the operator can do (issue 14 item 4).

Asked only when the roadmap joined start and goal to different components (``planner.py``, step 2) and a
short search found no passage either. Three findings, each cheap (a few hundred clearance checks):

- **which arm**: the goal with only one arm moved to its goal joints (the other where it is now) is joined
  to the roadmap; an arm whose own move leaves the start's components is the one that cannot get there;
- **what blocks the way**: the straight joint path from start to goal, checked every motion step; the
  blocker met most often (a walled frame outside its walls, or a pair closer than its threshold) and the
  share of the path it blocks;
- **what separates the parts**: a planning joint whose values in the start's component and in the goal's
  component barely overlap (5th-95th percentiles apart; on this robot: the long arm's elbow, bent one way or
  the other, which would have to straighten, and that takes the tool outside its walls).

The resolution follows from the blocker: a wall can be widened for the switch (the arm's wall keys,
``SafetyConfig.wall_keys``, also MAVLink parameters) or the goal chosen on the same side of the separating joint;
a pair can be moved apart first.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

import numpy as np

from onboard.model.collision_check import Blocker, FreeJointCheck
from onboard.model.robot_model import RobotModel


@dataclass(frozen=True)
class DisconnectionReason:
    text: str  # the whole explanation, for the operator (COMMAND_ACK / STATUSTEXT)
    arms: tuple[str, ...]  # the arms whose own move to the goal leaves the start's part of the free space
    blocker: Blocker | None  # what blocks the straight joint path most often
    blocked_fraction: float  # share of the straight path's states that are blocked
    joint: str | None  # a joint whose range separates the two parts
    start_range_rad: tuple[float, float] | None  # that joint's range in the start's part
    goal_range_rad: tuple[float, float] | None
    resolution: str


def _separating_joint(model: RobotModel, rm, s_comp: set[int], g_comp: set[int]) -> tuple[int, tuple, tuple] | None:
    """(free index, start range, goal range) of the joint with the widest gap between the two parts, ranges
    from the 5th to the 95th percentile of the parts' nodes (the parts' boundary is not one joint's value)."""
    a = np.isin(rm.component, list(s_comp))
    b = np.isin(rm.component, list(g_comp))
    if not a.any() or not b.any():
        return None
    best = None
    for j in range(rm.nodes.shape[1]):
        lo_a, hi_a = np.percentile(rm.nodes[a, j], [5, 95])
        lo_b, hi_b = np.percentile(rm.nodes[b, j], [5, 95])
        gap = max(lo_b - hi_a, lo_a - hi_b)
        if gap > 0 and (best is None or gap > best[0]):
            best = (gap, j, (float(lo_a), float(hi_a)), (float(lo_b), float(hi_b)))
    return None if best is None else best[1:]


def disconnection_reason(model: RobotModel, validity, q_start: np.ndarray, goal: np.ndarray, rm, answer,
                         check: FreeJointCheck, step_rad: float, tries: int) -> DisconnectionReason:
    free = list(rm.free)
    xs, xg = np.asarray(q_start)[free], np.asarray(goal)[free]
    s_comp = rm.components(answer.start_nodes)
    g_comp = rm.components(answer.goal_nodes)
    arms = []
    for arm in model.arms:
        pos = [free.index(int(i)) for i in model.arm_q_indices[arm]]
        if np.allclose(xs[pos], xg[pos]):
            continue
        x = xs.copy()
        x[pos] = xg[pos]
        if not check(x):
            continue  # this arm at its goal with the other one where it is: not valid, says nothing
        if not rm.components(rm.connect(x, check, step_rad, tries)) & s_comp:
            arms.append(arm)
    n = max(2, int(np.ceil(np.linalg.norm(xg - xs) / step_rad)))
    counts: Counter = Counter()
    for s in np.linspace(0.0, 1.0, n + 1)[1:-1]:
        b = check.blocker(xs + s * (xg - xs))
        if b is not None:
            counts[b] += 1
    blocker, hits = counts.most_common(1)[0] if counts else (None, 0)
    fraction = hits / max(1, n - 1)
    def largest(comps: set[int]) -> set[int]:
        return {max(comps, key=lambda c: rm.component_sizes[c])} if comps else set()

    sep = _separating_joint(model, rm, largest(s_comp), largest(g_comp))
    joint = model.joint_names[free[sep[0]]] if sep else None
    parts = [f"the goal is in another part of the walled free space than the current configuration (roadmap of "
             f"{len(rm.nodes)} configurations in {rm.n_components} parts)"]
    if arms:
        parts.append(f"{' and '.join(arms)} cannot get from its current posture to its goal posture")
    if joint is not None:
        parts.append(f"{joint} is mostly in [{sep[1][0]:.2f}, {sep[1][1]:.2f}] rad in the current part and in "
                     f"[{sep[2][0]:.2f}, {sep[2][1]:.2f}] rad in the goal's")
    if blocker is not None:
        parts.append(f"the direct joint path is blocked by {blocker.describe()} over {100 * fraction:.0f} % of it")
    if blocker is not None and blocker.kind == "wall":
        arm = blocker.second
        lo_key, hi_key = validity.walls.cfg.wall_keys(arm)   # a wall blocks: the validity has walls
        resolution = (f"widen the {arm} walls ({lo_key} / {hi_key}) for this "
                      "switch, or choose a goal in the current part"
                      + (f" (with {joint} on the same side as now)" if joint else "")
                      + ", e.g. a preset or a random reachable configuration")
    elif blocker is not None:
        resolution = (f"move {blocker.first} away from {blocker.second} in joint mode first, or choose another "
                      "goal")
    else:
        resolution = "choose a goal in the current part of the free space (a preset or a random reachable one)"
    text = "; ".join(parts) + ". To resolve: " + resolution
    return DisconnectionReason(text, tuple(arms), blocker, fraction, joint, sep[1] if sep else None,
                               sep[2] if sep else None, resolution)
