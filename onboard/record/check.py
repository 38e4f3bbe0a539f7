"""``onboard log check``: re-verify the safety invariants from the log alone, independently of the supervisor.

Invariants (limits from :mod:`onboard.record.log_config`, geometry from :mod:`onboard.record.replay_model`):

1. Joint positions within the URDF limits, on ``/joint_states`` and ``/setpoints`` (tolerance
``position_tol``).
2. Each tool frame inside its wall box in its arm base frame (paper eq. 2-4), from ``/joint_states`` via FK
   (tolerance ``wall_tol_m``: the supervisor clears the outward increment *at* the wall, so the tool may
   overshoot by one tick's step).
3. Minimum distance from each arm to the rest of the robot, recomputed with the model from ``/joint_states``,
   never below ``d0`` (paper 4.3; tolerance ``distance_tol_m``), and no arm link below the ground
   (distance < 0).
4. Joint velocity and acceleration within limits, by finite differences of ``/setpoints`` (the supervisor's
   output; ``/joint_states`` if there are no setpoints): ``v_k = (q_k - q_{k-1}) / dt_k``,
   ``a_k = (v_k - v_{k-1}) / dt_k`` with ``dt_k = (tick_k - tick_{k-1}) * period_s`` when the message carries
   ``tick`` and ``period_s`` (so loop jitter does not create false accelerations), else the timestamp
   difference. A value passes if ``|v| <= v_max * (1 + rel_tol) + abs_tol`` (same for a).
   Track velocity setpoints against the URDF track velocity limit.

Consecutive samples violating the same limit form one :class:`Violation` (start, end, worst value, count).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from onboard.record.log_config import SafetyLimits, safety_limits
from onboard.record.reader import LogFile
from onboard.record.topics import stamp_to_ns


@dataclass(frozen=True)
class CheckTolerances:
    position_tol: float = 1e-3  # rad or m beyond the URDF limit
    wall_tol_m: float = 0.005
    distance_tol_m: float = 0.001
    vel_rel_tol: float = 0.02
    vel_abs_tol: float = 1e-3  # rad/s
    acc_rel_tol: float = 0.05
    acc_abs_tol: float = 0.05  # rad/s^2
    stride: int = 1  # check every n-th joint state for walls and distance (FK cost)


@dataclass
class Violation:
    kind: str  # position, wall, distance, ground, velocity, acceleration, track_velocity
    subject: str  # joint, arm:axis:side, arm (pair)
    start_ns: int
    end_ns: int
    worst: float  # the worst value seen
    limit: float
    count: int = 1
    detail: str = ""


@dataclass
class CheckReport:
    violations: list[Violation] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    checked: dict[str, int] = field(default_factory=dict)  # invariant -> samples checked
    t0_ns: int = 0

    @property
    def ok(self) -> bool:
        return not self.violations


class _Episodes:
    """Merge consecutive failing samples of the same (kind, subject) into one violation."""

    def __init__(self) -> None:
        self.open: dict[tuple[str, str], Violation] = {}
        self.done: list[Violation] = []

    def sample(
        self,
        kind: str,
        subject: str,
        t_ns: int,
        bad: bool,
        value: float,
        limit: float,
        worse,
        detail: str = "",
    ) -> None:
        key = (kind, subject)
        v = self.open.get(key)
        if bad:
            if v is None:
                self.open[key] = Violation(kind, subject, t_ns, t_ns, value, limit, 1, detail)
            else:
                v.end_ns, v.count = t_ns, v.count + 1
                if worse(value, v.worst):
                    v.worst, v.detail = value, detail or v.detail
        elif v is not None:
            self.done.append(self.open.pop(key))

    def close(self) -> list[Violation]:
        self.done.extend(self.open.values())
        self.open.clear()
        return sorted(self.done, key=lambda v: (v.start_ns, v.kind, v.subject))


def _gt(a: float, b: float) -> bool:
    return a > b


def _lt(a: float, b: float) -> bool:
    return a < b


def _msg_time(log_time_ns: int, msg: dict[str, Any]) -> int:
    t = msg.get("timestamp")
    try:
        return stamp_to_ns(t) if isinstance(t, dict) else log_time_ns
    except (KeyError, TypeError, ValueError):
        return log_time_ns


def _joint_state_arrays(msg: dict[str, Any]) -> tuple[list[str], list[float | None]]:
    joints = msg.get("joints") or []
    return [j.get("name", "") for j in joints], [j.get("position") for j in joints]


def check_log(log: LogFile, tol: CheckTolerances | None = None, model: Any = None) -> CheckReport:
    """Run every invariant over ``log``. ``model``: a :class:`ReplayModel` (built from the log if None)."""
    tol = tol or CheckTolerances()
    rep = CheckReport()
    span = log.times_ns()
    rep.t0_ns = span[0] if span else 0
    if log.truncation:
        rep.notes.append(f"log is incomplete ({log.truncation}); checked what was readable")
    cfg_msg = log.last("/config")
    desc = log.last("/robot_description")
    urdf = desc.get("data") if desc else None
    lim: SafetyLimits = safety_limits(cfg_msg.get("config") if cfg_msg else None, urdf)
    if cfg_msg is None:
        rep.notes.append("no /config message in the log")
    rep.notes.extend(lim.notes)
    ep = _Episodes()
    states = log.topic("/joint_states")
    sps = log.topic("/setpoints")

    # 1. joint position limits
    n = 0
    for topic, rows in (("/joint_states", states), ("/setpoints", sps)):
        for t_log, msg in rows:
            t = _msg_time(t_log, msg)
            names, pos = (
                _joint_state_arrays(msg)
                if topic == "/joint_states"
                else (msg.get("joint_names", []), msg.get("positions", []))
            )
            for name, p in zip(names, pos, strict=False):
                jl = lim.joint_limits.get(name)
                if jl is None or p is None:
                    continue
                n += 1
                below, above = p < jl.lower - tol.position_tol, p > jl.upper + tol.position_tol
                ep.sample(
                    "position",
                    f"{name} ({topic})",
                    t,
                    below or above,
                    p,
                    jl.lower if below else jl.upper,
                    lambda a, b, lo=jl.lower, hi=jl.upper: max(lo - a, a - hi) > max(lo - b, b - hi),
                )
    rep.checked["position"] = n

    # 2 + 3. walls and distance from joint states, via the model
    need_model = bool(lim.walls) or lim.d0_m is not None
    if need_model and states:
        if model is None:
            from onboard.record.replay_model import ReplayModel

            model = ReplayModel(urdf, desc.get("srdf") if desc else None)
        nw = nd = 0
        for t_log, msg in states[:: max(1, tol.stride)]:
            t = _msg_time(t_log, msg)
            q = model.q(*_joint_state_arrays(msg))
            if lim.walls:
                tools = model.tool_positions(q)
                for arm, (lo, hi) in lim.walls.items():
                    p = tools.get(arm)
                    if p is None:
                        continue
                    nw += 1
                    for k, axis in enumerate("xyz"):
                        ep.sample(
                            "wall",
                            f"{arm}:{axis}:min",
                            t,
                            p[k] < lo[k] - tol.wall_tol_m,
                            float(p[k]),
                            lo[k],
                            _lt,
                        )
                        ep.sample(
                            "wall",
                            f"{arm}:{axis}:max",
                            t,
                            p[k] > hi[k] + tol.wall_tol_m,
                            float(p[k]),
                            hi[k],
                            _gt,
                        )
            if lim.d0_m is not None:
                for arm, d in model.distances(q).items():
                    nd += 1
                    ep.sample(
                        "distance",
                        arm,
                        t,
                        d.distance_m < lim.d0_m - tol.distance_tol_m,
                        d.distance_m,
                        lim.d0_m,
                        _lt,
                        detail=f"{d.pair[0]} - {d.pair[1]}",
                    )
                    ep.sample(
                        "ground",
                        arm,
                        t,
                        d.ground_distance_m < -tol.distance_tol_m,
                        d.ground_distance_m,
                        0.0,
                        _lt,
                    )
        rep.checked["wall"], rep.checked["distance"] = nw, nd
    elif need_model:
        rep.notes.append("no /joint_states in the log: walls and distance not checked")

    # 4. velocity and acceleration by finite differences
    _check_derivatives(sps if sps else states, "/setpoints" if sps else "/joint_states", lim, tol, ep, rep)
    rep.violations = ep.close()
    return rep


def _check_derivatives(
    rows: list[tuple[int, dict[str, Any]]],
    topic: str,
    lim: SafetyLimits,
    tol: CheckTolerances,
    ep: _Episodes,
    rep: CheckReport,
) -> None:
    prev_t: int | None = None
    prev_tick: int | None = None
    prev_q: dict[str, float] = {}
    prev_v: dict[str, float] = {}
    nv = na = nt = 0
    reseeds: list[float] = []
    quick_stops = 0
    t0 = rows[0][0] if rows else 0
    for t_log, msg in rows:
        t = _msg_time(t_log, msg)
        quick = bool(msg.get("quick_stop"))
        if quick:
            quick_stops += 1
        if msg.get("reseeded"):
            # the service restarted its setpoints from the measured positions (after a drive fault reset the
            # drives hold where they stopped): a new segment, no finite difference across it
            prev_t, prev_tick, prev_q, prev_v = None, None, {}, {}
            reseeds.append((t_log - t0) * 1e-9)
        if topic == "/setpoints":
            names, pos = msg.get("joint_names", []), msg.get("positions", [])
            tick, period = msg.get("tick"), msg.get("period_s")
            for name, v in zip(msg.get("track_names", []), msg.get("track_velocities", []), strict=False):
                jl = lim.joint_limits.get(name)
                if jl is None or v is None or not math.isfinite(jl.velocity):
                    continue
                nt += 1
                bound = jl.velocity * (1 + tol.vel_rel_tol) + tol.vel_abs_tol
                ep.sample(
                    "track_velocity", name, t, abs(v) > bound, v, jl.velocity, lambda a, b: abs(a) > abs(b)
                )
        else:
            names, pos = _joint_state_arrays(msg)
            tick, period = None, None
        if prev_t is None:
            dt = None
        elif tick is not None and prev_tick is not None and isinstance(period, (int, float)) and period > 0:
            dt = (tick - prev_tick) * period
        else:
            dt = (t - prev_t) * 1e-9
        q = {n: p for n, p in zip(names, pos, strict=False) if p is not None}
        v_now: dict[str, float] = {}
        if dt is not None and dt > 0:
            for name, p in q.items():
                if name not in prev_q:
                    continue
                v = (p - prev_q[name]) / dt
                v_now[name] = v
                jl = lim.joint_limits.get(name)
                if jl is not None and math.isfinite(jl.velocity):
                    nv += 1
                    bound = jl.velocity * (1 + tol.vel_rel_tol) + tol.vel_abs_tol
                    ep.sample(
                        "velocity",
                        f"{name} ({topic})",
                        t,
                        abs(v) > bound,
                        v,
                        jl.velocity,
                        lambda a, b: abs(a) > abs(b),
                    )
                amax = lim.max_accel.get(name)
                if amax is not None and quick:
                    amax *= lim.quick_stop_accel_scale
                if amax is not None and name in prev_v:
                    na += 1
                    a = (v - prev_v[name]) / dt
                    bound = amax * (1 + tol.acc_rel_tol) + tol.acc_abs_tol
                    ep.sample(
                        "acceleration",
                        f"{name} ({topic})",
                        t,
                        abs(a) > bound,
                        a,
                        amax,
                        lambda x, y: abs(x) > abs(y),
                    )
        prev_t, prev_tick, prev_q, prev_v = t, tick, q, v_now
    rep.checked["velocity"], rep.checked["acceleration"], rep.checked["track_velocity"] = nv, na, nt
    if quick_stops:
        rep.notes.append(f"{quick_stops} tick(s) braked at the quick-stop deceleration "
                         f"(x{lim.quick_stop_accel_scale:g} the acceleration limits): checked against that limit")
    if reseeds:
        rep.notes.append(f"{len(reseeds)} setpoint re-seed(s) from measured positions (drive fault reset) at "
                         + ", ".join(f"t={x:.3f} s" for x in reseeds) + ": derivatives restart there")


def format_report(rep: CheckReport) -> str:
    lines = []
    for note in rep.notes:
        lines.append(f"note: {note}")
    checked = ", ".join(f"{k} {v}" for k, v in rep.checked.items())
    lines.append(f"checked samples: {checked}")
    for v in rep.violations:
        t0 = (v.start_ns - rep.t0_ns) * 1e-9
        t1 = (v.end_ns - rep.t0_ns) * 1e-9
        when = f"t={t0:.3f} s" if v.count == 1 else f"t={t0:.3f}..{t1:.3f} s ({v.count} samples)"
        extra = f" [{v.detail}]" if v.detail else ""
        lines.append(
            f"VIOLATION {v.kind} {v.subject} at {when}: worst {v.worst:.6g}, limit {v.limit:.6g}{extra}"
        )
    lines.append("OK: no violations" if rep.ok else f"FAILED: {len(rep.violations)} violation(s)")
    return "\n".join(lines)
