"""``onboard log plot FILE -o OUT.png``: the run at a glance (matplotlib, Agg backend, no display needed).

Panels: (1) joint positions over time, one panel per arm (flippers with the short arm); (2) tool position
x/y/z in each arm base frame (FK of ``/joint_states``) against that arm's walls from ``/config`` (dashed);
(3) minimum distance per arm from ``/supervisor/status`` against the threshold and ``d0``; (4) the safety
status timeline: one row per active code seen, plus the collision state.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from onboard.record.log_config import safety_limits  # noqa: E402
from onboard.record.reader import LogFile  # noqa: E402

MAX_FK_POINTS = 3000
AXIS_COLORS = {"x": "tab:red", "y": "tab:green", "z": "tab:blue"}


def _t(log: LogFile, t_ns: int) -> float:
    span = log.times_ns()
    return (t_ns - (span[0] if span else 0)) * 1e-9


def _segments(ts: np.ndarray, on: np.ndarray) -> list[tuple[float, float]]:
    """(start, width) of each run of True in ``on`` (for broken_barh)."""
    out = []
    i, n = 0, len(on)
    step = float(np.median(np.diff(ts))) if n > 1 else 0.005
    while i < n:
        if on[i]:
            j = i
            while j + 1 < n and on[j + 1]:
                j += 1
            out.append((ts[i], ts[j] - ts[i] + step))
            i = j + 1
        else:
            i += 1
    return out


def plot_log(log: LogFile, out: str | Path, model: Any = None) -> Path:
    out = Path(out)
    cfg_msg, desc = log.last("/config"), log.last("/robot_description")
    lim = safety_limits(cfg_msg.get("config") if cfg_msg else None, desc.get("data") if desc else None)
    states = log.topic("/joint_states")
    status = log.topic("/supervisor/status")
    fig, ax = plt.subplots(4, 2, figsize=(15, 13), gridspec_kw={"height_ratios": [1.2, 1.2, 1.0, 0.8]})
    fig.suptitle(
        f"{log.path.name}" + ("" if log.complete else f"  [INCOMPLETE: {log.truncation}]"), fontsize=11
    )

    # 1. joint positions
    if states:
        ts = np.array([_t(log, t) for t, _ in states])
        names = [j["name"] for j in states[0][1]["joints"]]
        pos = np.array(
            [
                [j.get("position") if j.get("position") is not None else np.nan for j in m["joints"]]
                for _, m in states
            ],
            dtype=float,
        )
        if model is None and desc is not None:
            from onboard.record.replay_model import ReplayModel

            config = cfg_msg.get("config") if cfg_msg else None
            model = ReplayModel(desc.get("data"), desc.get("srdf"),
                                config.get("robot") if isinstance(config, dict) else None)
        # each of the first two arms' joints and gripper; the base's flippers with the last
        from onboard.model.robot_model import DEFAULT_DESCRIPTION

        d = model.model.description if model is not None else DEFAULT_DESCRIPTION
        columns = [(a.name, (*a.joints, a.gripper_joint)) for a in d.arms[:2]]
        if columns and d.flippers:
            columns[-1] = (f"{columns[-1][0]} + flippers", (*columns[-1][1], *d.flippers))
        for col, (title, joints) in enumerate(columns):
            a = ax[0, col]
            prefix = title.split(" ")[0] + "_"
            for i, n in enumerate(names):
                if n in joints:
                    a.plot(ts, pos[:, i], lw=1, label=n.replace(prefix, ""))
            a.set_title(f"joint positions: {title.replace('_', ' ')} (rad, gripper m)")
            a.legend(fontsize=7, ncol=4, loc="upper right")
            a.grid(alpha=0.3)
    # 2. tool positions against the walls
    if states and model is not None:
        stride = max(1, len(states) // MAX_FK_POINTS)
        sub = states[::stride]
        ts2 = np.array([_t(log, t) for t, _ in sub])
        tools = {a: [] for a in model.arms}
        for _, m in sub:
            q = model.q([j["name"] for j in m["joints"]], [j.get("position") for j in m["joints"]])
            for a, p in model.tool_positions(q).items():
                tools[a].append(p)
        for col, arm in enumerate(model.arms[:2]):
            a = ax[1, col]
            p = np.array(tools[arm])
            for k, axis in enumerate("xyz"):
                c = AXIS_COLORS[axis]
                a.plot(ts2, p[:, k], color=c, lw=1.2, label=f"tool {axis}")
                if arm in lim.walls:
                    lo, hi = lim.walls[arm]
                    a.axhline(lo[k], color=c, ls="--", lw=0.8)
                    a.axhline(hi[k], color=c, ls=":", lw=0.8)
                    outside = (p[:, k] < lo[k]) | (p[:, k] > hi[k])
                    if outside.any():
                        a.plot(ts2[outside], p[outside, k], "x", color="black", ms=4)
            a.set_title(
                f"{arm} tool in arm base frame (m); walls: -- min, : max, x outside"
                + ("" if arm in lim.walls else " (no walls logged)")
            )
            a.legend(fontsize=7, loc="upper right")
            a.grid(alpha=0.3)
    # 3. minimum distance against threshold and d0
    a = ax[2, 0]
    gs = a.get_gridspec()
    ax[2, 0].remove()
    ax[2, 1].remove()
    a = fig.add_subplot(gs[2, :])
    if status:
        ts3 = np.array([_t(log, t) for t, _ in status])
        arms = sorted({k for _, m in status for k in (m.get("arms") or {})})
        if arms:
            for arm in arms:
                d = [((m.get("arms") or {}).get(arm) or {}).get("min_distance_m") for _, m in status]
                a.plot(ts3, np.array([np.nan if v is None else v for v in d], float), lw=1.2, label=arm)
        else:
            d = [m.get("min_distance_m") for _, m in status]
            a.plot(
                ts3, np.array([np.nan if v is None else v for v in d], float), lw=1.2, label="min distance"
            )
    if lim.threshold_m is not None:
        a.axhline(lim.threshold_m, color="orange", ls="--", label=f"threshold {lim.threshold_m:g} m")
    if lim.d0_m is not None:
        a.axhline(lim.d0_m, color="red", ls="--", label=f"d0 {lim.d0_m:g} m")
    a.axhline(0.0, color="black", lw=0.6)
    a.set_ylim(bottom=min(-0.02, a.get_ylim()[0]), top=min(a.get_ylim()[1], 0.5))
    a.set_title("minimum distance to the rest of the robot (m), logged by the supervisor")
    a.legend(fontsize=8, loc="upper right")
    a.grid(alpha=0.3)
    # 4. status timeline
    ax[3, 0].remove()
    ax[3, 1].remove()
    a = fig.add_subplot(gs[3, :], sharex=None)
    if status:
        ts4 = np.array([_t(log, t) for t, _ in status])
        codes = sorted({c for _, m in status for c in (m.get("active_codes") or [])})
        rows = ["collision state 1", "collision state 2"] + codes
        for r, name in enumerate(rows):
            if name.startswith("collision state"):
                s = int(name[-1])
                on = np.array([m.get("collision_state") == s for _, m in status])
                color = "orange" if s == 1 else "red"
            else:
                on = np.array([name in (m.get("active_codes") or []) for _, m in status])
                color = "tab:purple"
            a.broken_barh(_segments(ts4, on), (r - 0.4, 0.8), color=color)
        a.set_yticks(range(len(rows)), rows, fontsize=8)
        a.set_ylim(-0.6, len(rows) - 0.4)
        a.set_xlim(ts4[0], ts4[-1])
    a.set_title("safety status timeline")
    a.set_xlabel("time since start of log (s)")
    a.grid(alpha=0.3, axis="x")
    for r in ax[:2].ravel():
        r.set_xlabel("time (s)")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=90)
    plt.close(fig)
    return out
