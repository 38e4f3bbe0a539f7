"""``onboard log check``: re-verify the safety invariants from the log alone, independently of the supervisor.

Limits come from :mod:`onboard.record.log_config` and the logged ``/config``; geometry from the independent
oracle :mod:`onboard.record.oracle` (exhaustive distances on the URDF's own collision geometry, no capsules, no
SRDF pruning), never from ``onboard.model``, so a bug in the supervisor's geometry cannot hide itself here.

1. Joint positions within the URDF limits, on ``/joint_states`` and ``/setpoints`` (tolerance
   ``position_tol``).
2. Walls (paper eq. 2-4): each walled point (tool frames, plus ``safety.wall_extra_frames``) inside its arm's
   box in the arm base frame, on the setpoints (tolerance ``safety.wall_tolerance_m``, default 0.5 mm, the
   supervisor's own) and on the measured states (``safety.measured_wall_tolerance_m``, default 5 mm).
3. Distances (paper 4.3): every arm pair >= ``safety.d0_m`` and every arm body >= ``safety.ground_d0_m`` above
   the ground (0 if not logged: nothing below the ground), on the setpoints (tolerance 2e-6 m, the product's
   GJK tolerance: the capsule cover makes the supervisor's distances smaller than the oracle's, never larger)
   and on the measured states (tolerance ``safety.measured_distance_tolerance_m``, default 5 mm). A setpoint
   pair already below d0 (e.g. after d0 was raised) passes while it does not get closer.
4. Unselected joints: a ``/setpoints`` message carries ``group`` (the joints the motion source commanded that
   tick); every other joint keeps its previous setpoint exactly, or, if it was still moving, only brakes (same
   direction, a step smaller by at least ``BRAKING_MIN_STEP``; coasting counts as motion). Logs without
   ``group`` skip this check and say so.
5. Joint velocity and acceleration within limits, by finite differences of ``/setpoints`` (the supervisor's
   output; ``/joint_states`` if there are no setpoints): ``v_k = (q_k - q_{k-1}) / dt_k``,
   ``a_k = (v_k - v_{k-1}) / dt_k`` with ``dt_k = (tick_k - tick_{k-1}) * period_s`` when the message carries
   ``tick`` and ``period_s`` (so loop jitter does not create false accelerations), else the timestamp
   difference. A value passes if ``|v| <= v_max * (1 + rel_tol) + abs_tol`` (same for a).
   Track velocity setpoints against the URDF track velocity limit.

Every setpoint and every joint state is evaluated (``stride`` > 1: every n-th, plus every sample within 2 cm of
a distance or wall limit); the report says how many samples each check saw.
Consecutive samples violating the same limit form one :class:`Violation` (start, end, worst value, count).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from onboard.record.log_config import SafetyLimits, safety_limits
from onboard.record.reader import LogFile
from onboard.record.topics import stamp_to_ns

SETPOINT_DISTANCE_TOL_M = 2e-6   # the product's GJK tolerance (tests/test_model_oracle.py)
# a joint outside the group that is still moving must slow down by at least this much per tick (the supervisor
# brakes it at its acceleration limit, >= 2.5e-5 per tick at 200 Hz); coasting at constant speed is motion
BRAKING_MIN_STEP = 1e-9
NEAR_M = 0.02                    # with stride > 1, samples this close to a limit are evaluated anyway


@dataclass(frozen=True)
class CheckTolerances:
    position_tol: float = 1e-3  # rad or m beyond the URDF limit
    wall_tol_m: float | None = None       # measured states; None: safety.measured_wall_tolerance_m (5 mm)
    distance_tol_m: float | None = None   # measured states; None: safety.measured_distance_tolerance_m (5 mm)
    vel_rel_tol: float = 0.02
    vel_abs_tol: float = 1e-3  # rad/s
    acc_rel_tol: float = 0.05
    acc_abs_tol: float = 0.05  # rad/s^2
    stride: int = 1  # evaluate every n-th sample for walls and distance (plus every sample near a limit)


@dataclass
class Violation:
    kind: str  # position, wall, distance, ground, group, velocity, acceleration, track_velocity
    subject: str  # joint (topic), frame:axis:side (topic), arm (topic)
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

    # 2 + 3. walls and distances, with the independent oracle, on the setpoints and on the measured states
    safety = _safety_section(cfg_msg)
    if (lim.walls or lim.d0_m is not None) and (states or sps):
        config = cfg_msg.get("config") if cfg_msg else None
        robot = config.get("robot") if isinstance(config, dict) else None
        _check_geometry(urdf, desc.get("srdf") if desc else None, robot, safety, lim, tol, ep, rep, sps, states)
    elif lim.walls or lim.d0_m is not None:
        rep.notes.append("no /setpoints or /joint_states in the log: walls and distance not checked")

    # 4. joints outside the tick's group did not move
    _check_group(sps, ep, rep)

    # 5. velocity and acceleration by finite differences
    _check_derivatives(sps if sps else states, "/setpoints" if sps else "/joint_states", lim, tol, ep, rep)
    rep.violations = ep.close()
    return rep


def _safety_section(cfg_msg: dict[str, Any] | None) -> dict[str, Any]:
    config = cfg_msg.get("config") if cfg_msg else None
    safety = config.get("safety") if isinstance(config, dict) else None
    return safety if isinstance(safety, dict) else {}


def _number(safety: dict[str, Any], key: str, default: float | None) -> float | None:
    v = safety.get(key)
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else default


def _check_geometry(
    urdf: str | None,
    srdf: str | None,
    robot: dict[str, Any] | None,
    safety: dict[str, Any],
    lim: SafetyLimits,
    tol: CheckTolerances,
    ep: _Episodes,
    rep: CheckReport,
    sps: list[tuple[int, dict[str, Any]]],
    states: list[tuple[int, dict[str, Any]]],
) -> None:
    from onboard.record.oracle import GeometryOracle, project_arms, srdf_arms

    arms = list(robot.get("arms") or ()) if isinstance(robot, dict) else []
    kw: dict[str, Any] = {}
    if srdf and arms and set(arms) != set(project_arms()[0]):   # another robot: its arms from the logged SRDF
        bases, tools, given = srdf_arms(srdf, arms)
        kw = {"arm_base_links": bases, "tool_frames": tools, "excluded_link_pairs": given}
        rep.notes.append(f"arms {', '.join(bases)} from the logged SRDF; {len(given)} pairs its makers say touch "
                         "by design not measured")
    try:
        oracle = GeometryOracle(urdf, **kw)
    except (ValueError, RuntimeError) as e:   # e.g. a mesh the log names that is not on this computer
        rep.notes.append(f"walls and distances not checked: the logged URDF's geometry does not load here ({e})")
        return
    if urdf is None:
        rep.notes.append("no /robot_description in the log: geometry from models/dualarm/dualarm.urdf")
    d0 = lim.d0_m
    ground_d0 = _number(safety, "ground_d0_m", None)
    if d0 is not None and ground_d0 is None:
        ground_d0 = 0.0
        rep.notes.append("no safety.ground_d0_m in the logged /config: ground checked at 0 (nothing below it)")
    extra = [f for f in safety.get("wall_extra_frames", []) or [] if isinstance(f, str) and f in oracle.frame_id]
    measured_dist_tol = (tol.distance_tol_m if tol.distance_tol_m is not None
                         else _number(safety, "measured_distance_tolerance_m", 0.005))
    measured_wall_tol = (tol.wall_tol_m if tol.wall_tol_m is not None
                         else _number(safety, "measured_wall_tolerance_m", 0.005))
    sp_wall_tol = _number(safety, "wall_tolerance_m", 0.0005) + 1e-6
    stride = max(1, tol.stride)
    for topic, rows, dist_tol, wall_tol in (
        ("/setpoints", sps, SETPOINT_DISTANCE_TOL_M, sp_wall_tol),
        ("/joint_states", states, measured_dist_tol, measured_wall_tol),
    ):
        nw = nd = unknown = 0
        near = True   # the previous evaluated sample was close to a limit
        prev_pairs: list[float] | None = None    # every pair, when the previous sample had one below d0
        for k, (t_log, msg) in enumerate(rows):
            if stride > 1 and not near and k % stride:
                continue
            if msg.get("reseeded"):
                prev_pairs = None
            t = _msg_time(t_log, msg)
            names, pos = (_joint_state_arrays(msg) if topic == "/joint_states"
                          else (msg.get("joint_names", []), msg.get("positions", [])))
            if any(p is None and n in oracle.limits for n, p in zip(names, pos, strict=False)):
                unknown += 1   # a joint of the model without a position (unreferenced): no geometry to check
                continue
            q = oracle.q(names=names, positions=pos)
            margin = math.inf
            if lim.walls:
                pts = oracle.walled_points(q, extra)
                for frame, p in pts.items():
                    arm = oracle.arm_of_link[frame]
                    box = lim.walls.get(arm)
                    if box is None:
                        continue
                    lo, hi = box
                    nw += 1
                    for i, axis in enumerate("xyz"):
                        margin = min(margin, p[i] - lo[i], hi[i] - p[i])
                        ep.sample("wall", f"{frame}:{axis}:min ({topic})", t, p[i] < lo[i] - wall_tol,
                                  float(p[i]), lo[i], _lt)
                        ep.sample("wall", f"{frame}:{axis}:max ({topic})", t, p[i] > hi[i] + wall_tol,
                                  float(p[i]), hi[i], _gt)
            if d0 is not None:
                d_min, _ = oracle.closest_pair(q)
                per_arm = {a: (math.inf, ("", "")) for a in oracle.arms}
                pairs = None
                if not d_min >= d0 - dist_tol:   # read every pair only when one is below the limit
                    pairs = oracle.distance_array().tolist()
                    for kk, d in enumerate(pairs):
                        li, lj = oracle.pair_links(kk)
                        if topic == "/setpoints" and prev_pairs is not None and d >= prev_pairs[kk] - dist_tol:
                            continue   # already below before, not closer now
                        for a in oracle.pair_arms[kk]:
                            if not d >= per_arm[a][0]:
                                per_arm[a] = (d, (li, lj) if oracle.arm_of_link.get(li) == a else (lj, li))
                ground = oracle.ground_distances(None)
                margin = min(margin, d_min - d0, min(g.distance_m for g in ground.values()) - (ground_d0 or 0.0))
                for a in oracle.arms:
                    nd += 1
                    d, pair = per_arm[a]
                    ep.sample("distance", f"{a} ({topic})", t, not d >= d0 - dist_tol, d, d0, _lt,
                              detail=f"{pair[0]} - {pair[1]}")
                    g = ground[a]
                    ep.sample("ground", f"{a} ({topic})", t, not g.distance_m >= ground_d0 - dist_tol,
                              g.distance_m, ground_d0, _lt, detail=g.pair[0])
                prev_pairs = pairs
            near = margin < NEAR_M
        rep.checked[f"wall {topic}"], rep.checked[f"distance {topic}"] = nw, nd
        if unknown:
            rep.notes.append(f"{unknown} {topic} sample(s) with a joint position unknown (null: e.g. a joint not yet "
                             "referenced) not checked for walls and distances")
    rep.notes.append(
        f"geometry by the independent oracle ({len(oracle.pairs)} pairs, URDF geometry): setpoints within "
        f"{SETPOINT_DISTANCE_TOL_M:g} m of d0 and {sp_wall_tol:g} m of the walls, measured states within "
        f"{measured_dist_tol:g} m / {measured_wall_tol:g} m"
        + (f"; every {stride}-th sample plus those within {NEAR_M:g} m of a limit" if stride > 1 else
           "; every sample"))


def _check_group(sps: list[tuple[int, dict[str, Any]]], ep: _Episodes, rep: CheckReport) -> None:
    """Joints outside ``group`` keep their setpoint exactly, or brake (same sign, a smaller step)."""
    n = 0
    prev_q: dict[str, float] = {}
    prev_step: dict[str, float] = {}
    have = False
    for t_log, msg in sps:
        t = _msg_time(t_log, msg)
        q = {nm: p for nm, p in zip(msg.get("joint_names", []), msg.get("positions", []), strict=False)
             if p is not None}
        if msg.get("reseeded"):
            prev_q, prev_step = {}, {}
        group = msg.get("group")
        step = {nm: p - prev_q[nm] for nm, p in q.items() if nm in prev_q}
        if isinstance(group, list):
            have = True
            inside = set(group)
            for nm, dq in step.items():
                if nm in inside:
                    continue
                n += 1
                last = prev_step.get(nm, 0.0)
                braking = dq * last >= 0.0 and abs(dq) <= abs(last) - BRAKING_MIN_STEP
                ep.sample("group", nm, t, dq != 0.0 and not braking, dq, 0.0, lambda a, b: abs(a) > abs(b),
                          detail=f"moved outside the group {sorted(inside)} (source {msg.get('source', '')})")
        prev_q, prev_step = q, step
    rep.checked["group"] = n
    if sps and not have:
        rep.notes.append("no group in /setpoints (logged before issue 11): unselected-joint check skipped")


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
