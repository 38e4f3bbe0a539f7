"""Property tests that reach their states (issue 16 item 5, issue 11 "What it must show").

Generated adversarial sequences (a seeded numpy generator: the same sequences on every run, in any process) drive
the real :class:`TeleopController` and :class:`Supervisor` at the product's loop period (dt = 5 ms). Each sequence
starts from a configuration near a wall, near an arm pair, near the ground or at a preset (a pool found once with
the oracle) and mixes segments of: sticks (full deflection, random walks, NaN/inf in any stick), mode and arm
switches, held buttons (tracks, flippers, grippers, presets), deadman press/release, e-stop and reset (attempted
with sticks neutral or pushed), stale input (stamps that stop advancing), link loss (heartbeat age past
``link_lost_s``), disarm/re-arm, drive fault and fault reset, parameter changes (threshold, d0, walls, through
``Supervisor.reconfigure``) and planned-switch-like trajectory requests (both arms toward a target).

Invariants, every tick, computed with the independent oracle (``tests/oracle.py``), never the supervisor's own
geometry or gate numbers:

(a) a joint outside the request's group keeps its setpoint bit for bit, unless it was still moving, when it
    may only brake (same sign, a step at least 1e-9 smaller: coasting is motion);
(b) every arm pair (oracle, per pair) >= d0 and every arm body >= ground d0 above the ground, or, for a pair
    already below (after a d0 raise), not closer than the tick before;
(c) every walled point inside its wall + ``wall_tolerance_m``, or, if already outside, not farther out;
(d) joint positions within the URDF limits, |dq| <= URDF velocity x dt, |ddq| <= configured acceleration x dt^2
    (x ``quick_stop_accel_scale`` on the ticks the supervisor flags ``quick_stop``);
(e) after arming, an e-stop reset, a fault reset or leaving WAIT_FOR_NEUTRAL / a stale input / a lost link, no
    joint accelerates away from rest (only a decelerating ramp) until a fresh deadman press (the deadman seen
    released at some tick after the event, then held);
(f) liveness: from a contact (HALT_FOR_COLLISION, DECELERATE_FOR_COLLISION or WALL_CONTACT while pushing),
    the reversed stick moves the arm and increases the contact pair's oracle distance (or the wall margin).

The oracle is evaluated at every tick (one exhaustive computeDistances over 427 pairs, every pair's distance
read only when the closest is below d0; about 0.8 ms). Each campaign asserts what it visited (ticks with
WALL_CONTACT, DECELERATE_FOR_COLLISION, HALT_FOR_COLLISION, e-stop latched then reset, STALE_INPUT, LINK_LOST,
re-arm, fault reset, parameter change, moving trajectory requests, liveness checks, fresh deadman presses) and
prints the counts, so a generator change that stops reaching a state fails. ``PROPERTY_EXAMPLES=N`` runs N
sequences per campaign instead of 250 (two campaigns with fixed seeds: 500 in CI, about 90 s on one core).

Campaign 3 runs the same kinds of sequence on another robot, Baxter as published (issue 15): its arms, presets,
tool frames and wall boxes from ``models/baxter/robot.toml``, judged by the oracle on the published URDF and
meshes with only the makers' own disabled pairs excluded (621 pairs, about 15 ms a tick), 40 sequences
(``PROPERTY_EXAMPLES_BAXTER``), about 130 s. A pair the product watches and the oracle excludes is measured by
coal on the oracle's geometry for the liveness check. Removing the wall stage gives hundreds of (c) violations
there, removing the self-collision rows and acceptance check (b) violations (measured, docs/notes/issue-15.md).

An invariant the current code still breaks is listed in ``KNOWN_FAILING`` for its campaign: the campaign then
ends as xfail naming it (any other violation still fails), and it fails once the invariant holds again (strict),
so the entry has to go. ``_replay(start, segs)`` reruns a failing sequence printing every tick.
"""

from __future__ import annotations

import dataclasses
import functools
import inspect
import math
import os
from collections import Counter
from dataclasses import dataclass, field

import numpy as np
import pytest
from hypothesis import strategies as st

from onboard.model.presets import Presets
from onboard.model.robot_model import RobotModel
from onboard.safety.config import SafetyConfig, WallBox
from onboard.safety.motion_request import MotionRequest
from onboard.safety.supervisor import Supervisor
from onboard.teleop.config import TeleopConfig
from onboard.teleop.controller import TeleopController
from onboard.teleop.operator_input import OperatorInput
from tests.oracle import Oracle
from tests.robots import preset_combinations

DT_S = 0.005
SYSID = 255
EXAMPLES = int(os.environ.get("PROPERTY_EXAMPLES", "250"))
# short watchdog times so that a segment of a few dozen ticks reaches them (both inside their ranges)
WATCHDOGS = {"stale_input_s": 0.1, "link_lost_s": 0.4}
BASE_CFG = SafetyConfig(**WATCHDOGS)
EPS_M = 2e-6        # GJK tolerance of the product's queries (see tests/test_model_oracle.py)
EPS_Q = 1e-12
BRAKING_MIN_STEP = 1e-9   # a joint outside the group that still moves must slow down (coasting is motion)


# The pre-issue-11 supervisor (tick(..., armed), no operator state machine, no MotionRequest.group): kept
# runnable so that the campaign can show which invariants the old code breaks (docs/notes/issue-16.md).
OLD_API = "armed" in inspect.signature(Supervisor.tick).parameters


@dataclass(frozen=True)
class _Verdict:
    ok: bool
    reason: str = ""


class _OldOperator:
    """The events the old supervisor had: an ``armed`` flag passed to tick, its e-stop latch; no faults."""

    def __init__(self, sup: Supervisor) -> None:
        self.sup, self.armed, self.fault = sup, False, ""

    estop_latched = property(lambda self: self.sup.estop.latched)

    def arm(self, sysid: int, inp: OperatorInput | None, heartbeat_ok: bool = True) -> _Verdict:
        self.armed = True
        return _Verdict(True)

    def disarm(self, reason: str = "") -> None:
        self.armed = False

    def report_drive_fault(self, detail: str) -> None:
        pass

    def reset_fault(self, sysid: int, inp: OperatorInput | None) -> _Verdict:
        return _Verdict(False, "the old supervisor has no fault latch")


def _group(req: MotionRequest, q: np.ndarray) -> tuple[int, ...]:
    """The request's group; for the old API (no group field): the joints it asks to move."""
    g = getattr(req, "group", None)
    if g is not None:
        return tuple(g)
    moving = np.asarray(req.q_desired) != q
    if req.dq_per_twist is not None:
        moving |= np.any(np.asarray(req.dq_per_twist) != 0.0, axis=1)
    return tuple(np.flatnonzero(moving).tolist())


# ---------------------------------------------------------------------------------------------- set-up
@dataclass(frozen=True)
class World:
    """The robot a campaign runs on: the product's model and presets, the oracle, the base configuration."""
    m: RobotModel
    p: Presets
    o: Oracle
    cfg: SafetyConfig
    tools: dict          # arm -> its tool frame (a walled point)
    push_ticks: int = 80  # a reverse segment's push toward a contact, beyond its own n: an aimed push reaches
                          # HALT_FOR_COLLISION in 60-100 ticks on ours, 40-390 from Baxter's pair starts

    arms = property(lambda self: self.m.arms)

    def presets(self, arm: str) -> list[str]:
        return self.p.in_order(arm)

    def wall_change(self, cfg: SafetyConfig, arm: str, lo: tuple, hi: tuple) -> dict:
        """The ``dataclasses.replace`` keys that give ``arm`` the box (lo, hi)."""
        if cfg.arm_walls:
            return {"arm_walls": {**cfg.arm_walls, arm: WallBox(lower_m=tuple(lo), upper_m=tuple(hi))}}
        return {f"{arm}_wall_lower_m": tuple(lo), f"{arm}_wall_upper_m": tuple(hi)}


ROBOTS = ("dualarm", "baxter", "quadarm")


@functools.lru_cache(maxsize=3)
def _world(robot: str = "dualarm") -> World:
    """Ours, Baxter as published (``tests/test_safety_any_robot.py``): judged by the oracle on the published
    URDF and meshes, excluding only the makers' own disabled pairs and the fingers of one gripper; or another
    robot of ``models/`` (the four-arm test robot): judged on its URDF, excluding nothing but what the oracle
    itself leaves out (links rigidly attached or adjacent in the tree)."""
    if robot == "dualarm":
        m = RobotModel()
        return World(m, Presets(m), Oracle(m.joint_names), BASE_CFG, {a: f"{a}_tool" for a in m.arms})
    if robot == "baxter":
        from tests.test_safety_any_robot import _baxter, published_oracle_arguments

        cfg, m, p = _baxter()
        o = Oracle(m.joint_names, **published_oracle_arguments(m))
        return World(m, p, o, dataclasses.replace(cfg.safety, **WATCHDOGS),
                     {a.name: a.tool_frame for a in m.description.arms}, push_ticks=400)
    from tests.robots import load_robot, robot_safety

    m, p = load_robot(robot)
    arms = m.description.arms
    o = Oracle(m.joint_names, urdf_path=m.urdf_path, arm_base_links={a.name: a.base_frame for a in arms},
               tool_frames={a.name: a.tool_frame for a in arms})
    return World(m, p, o, dataclasses.replace(robot_safety(m), **WATCHDOGS), {a.name: a.tool_frame for a in arms},
                 push_ticks=400)


def _accel_limits(o: Oracle, cfg: SafetyConfig) -> dict[str, float]:
    """Per joint, from the URDF's joint kind and tree (prismatic on an arm: gripper; revolute on an arm: arm
    joint; anything else: flipper) and the configuration's acceleration limits."""
    out = {}
    for name in o.order:
        child_on_arm = o.arm_of_link.get(name) is not None
        if o.limits[name].kind == "prismatic":
            out[name] = cfg.gripper_accel_limit_m_s2
        elif child_on_arm:
            out[name] = cfg.arm_accel_limit_rad_s2
        else:
            out[name] = cfg.flipper_accel_limit_rad_s2
    return out


@dataclass(frozen=True)
class Start:
    kind: str
    arm: str
    q: np.ndarray


@functools.lru_cache(maxsize=3)
def _start_pool(robot: str = "dualarm") -> tuple[Start, ...]:
    """Seeded: the preset combinations (each arm's, in the files' order), and configurations 2-15 mm (the
    product's distance) outside the collision threshold of a pair or of the ground, or 3-15 mm (oracle) inside a
    wall face, found by rejection sampling around the presets. Only a start: the invariants are computed with the
    oracle."""
    w = _world(robot)
    m, p, o, cfg, arms = w.m, w.p, w.o, w.cfg, w.arms
    rng = np.random.default_rng(1116)
    bases = preset_combinations(m, p)
    pool = [Start("preset", arm, q) for q in bases for arm in arms]
    want = {(k, a): 4 for k in ("wall", "pair", "ground") for a in arms}
    lo = m.lower + 0.05
    hi = np.maximum(m.upper - 0.05, m.lower)   # a joint shorter than 0.05 m (Baxter's 21 mm fingers): at its lower
    band = 0.013
    for _ in range(4000):
        if not any(want.values()):
            break
        q = bases[rng.integers(len(bases))] + rng.normal(0.0, 0.5, m.nq)
        q = np.minimum(np.maximum(q, lo), hi)
        walled = o.walled_points(o.full_q(q))
        margins = {arm: _wall_margin(cfg, walled[w.tools[arm]], arm) for arm in arms}
        if min(margins.values()) < 0.003:
            continue
        d = {arm: m.min_distance(q, arm).distance_m - cfg.threshold_m - 0.002 for arm in arms}
        g = {arm: m.min_distance(q, arm, ground=True).distance_m - cfg.ground_threshold_m - 0.002 for arm in arms}
        if min(d.values()) < 0.0 or min(g.values()) < 0.0:
            continue
        for arm in arms:
            for tag, x in (("wall", margins[arm] - 0.003), ("pair", d[arm]), ("ground", g[arm])):
                if 0.0 <= x <= band and want[(tag, arm)] > 0:
                    want[(tag, arm)] -= 1
                    pool.append(Start(tag, arm, q))
    return tuple(pool)


def _wall_margin(cfg: SafetyConfig, p: np.ndarray, arm: str) -> float:
    lo, hi = (np.array(v) for v in cfg.wall_box(arm))
    return float(min(np.min(p - lo), np.min(hi - p)))


# ---------------------------------------------------------------------------------------------- generator
AXES = st.one_of(st.sampled_from([-1.0, -0.5, 0.0, 0.0, 0.5, 1.0]), st.just("walk"), st.just("nan"),
                 st.just("inf"))
HELD = [None, None, None, "track_forward", "track_left", "flipper_front_up", "flipper_front_down",
        "flipper_rear_up", "gripper_open", "gripper_close", "preset_folded", "preset_extended"]
EDGES = [None, None, "mode_cartesian", "mode_joint", "mode_base", "select_other_arm"]
KINDS = ["drive", "drive", "restart", "estop", "stale", "link", "rearm", "fault", "param", "trajectory",
         "reverse"]


@dataclass(frozen=True)
class Segment:
    kind: str
    n: int
    axes: tuple              # 4 x (number | "walk" | "nan" | "inf")
    deadman: str             # "held", "released", "toggle"
    held: str | None
    edge: str | None
    quiet_reset: bool        # the reset / arm attempt of the segment is made with sticks neutral
    walk_seed: int
    param: tuple             # (d0, threshold, arm number (modulo the arms), face, delta) for "param"
    aim: bool = False        # drive / reverse: sticks toward the selected arm's nearest wall, pair or ground


segments = st.builds(
    Segment,
    kind=st.sampled_from(KINDS),
    n=st.integers(4, 20),
    axes=st.tuples(AXES, AXES, AXES, AXES),
    deadman=st.sampled_from(["fresh", "fresh", "held", "released", "toggle"]),
    held=st.sampled_from(HELD),
    edge=st.sampled_from(EDGES),
    quiet_reset=st.booleans(),
    walk_seed=st.integers(0, 2**16),
    param=st.tuples(st.floats(0.02, 0.045), st.floats(0.003, 0.03), st.integers(0, 3), st.integers(0, 5),
                    st.floats(-0.05, 0.05)),
    aim=st.booleans(),
)


@dataclass
class Campaign:
    counts: Counter = field(default_factory=Counter)
    violations: dict[str, list[str]] = field(default_factory=dict)

    repro: dict[str, str] = field(default_factory=dict)
    current: str = ""

    def fail(self, inv: str, msg: str) -> None:
        self.repro.setdefault(inv, self.current)
        self.violations.setdefault(inv, [])
        if len(self.violations[inv]) < 5:
            self.violations[inv].append(msg)
        self.counts[f"violations {inv}"] += 1


CONTACT_CODES = ("WALL_CONTACT", "DECELERATE_FOR_COLLISION", "HALT_FOR_COLLISION")
BLOCKING = ("DISARMED", "ESTOP_LATCHED", "WAIT_FOR_NEUTRAL", "STALE_INPUT", "LINK_LOST", "DRIVE_FAULT",
            "PROTECTIVE_STOP")


class Driver:
    """The operator, the ground station and the link, as the control loop sees them, plus the checks."""

    def __init__(self, start: Start, camp: Campaign, label: str, robot: str = "dualarm") -> None:
        self.w = w = _world(robot)
        m, p, o = w.m, w.p, w.o
        self.m, self.o, self.camp, self.label = m, o, camp, label
        self.cfg = w.cfg
        self.sup = Supervisor(m, self.cfg, DT_S)
        self.tel = TeleopController(m, p, TeleopConfig(initial_arm=start.arm), DT_S)
        self.sup.seed(start.q)
        self.op = _OldOperator(self.sup) if OLD_API else self.sup.operator
        self.t = 0.0
        self.seq = 0
        self.stamp_frozen: float | None = None
        self.last_inp: OperatorInput | None = None
        self.hb_age_extra: float | None = None      # link loss: heartbeat age grows from here
        self.q = self.sup.q_setpoint
        self.dq = np.zeros(m.nq)
        self.limits = o.step_limits(DT_S, _accel_limits(o, self.cfg))
        _, self.pairs, self.ground, self.walled = self._evaluate(self.q)
        self.guard = True            # (e): seeded: waiting for a fresh deadman press
        self.guard_released = False
        self.track = np.zeros(0)     # the tracks' last velocities (none yet; a fixed base has none)
        self.prev_blocking: set[str] = set()
        self.ticks = 0
        self.verbose = False
        self.arm()

    # -------------------------------------------------------------- oracle helpers
    def _evaluate(self, q: np.ndarray) -> tuple[float, np.ndarray | None, np.ndarray, dict[str, np.ndarray]]:
        """(closest pair distance, every pair's distance if the closest is below d0 else None, ground height of
        every arm object, walled points): one exhaustive distance call, one FK."""
        fq = self.o.full_q(q)
        d_min, _ = self.o.closest_pair(fq)
        pairs = self.o.distance_array() if not d_min >= self.cfg.d0_m - EPS_M else None
        ground = self.o.object_heights(None)
        return d_min, pairs, ground, self.o.walled_points(fq, self.cfg.wall_extra_frames)

    def _link_pair_distance(self, q: np.ndarray, li: str, lj: str) -> float:
        o = self.o
        o.closest_pair(o.full_q(q))
        d = o.distance_array()
        ds = [d[k] for k in range(len(o.pairs)) if set(o.pair_links(k)) == {li, lj}]
        if ds:
            return min(ds)
        # a pair the product watches and the oracle does not (on Baxter: one the makers' SRDF disables, e.g.
        # left_upper_shoulder - left_upper_elbow_visual): the oracle's geometry, measured by coal here
        import coal

        objs, placed = o.geom.geometryObjects, o.gdata.oMg
        ids = {n: [k for k, link in enumerate(o.obj_link) if link == n] for n in (li, lj)}
        best = math.nan
        for a in ids[li]:
            for b in ids[lj]:
                res = coal.DistanceResult()
                coal.distance(objs[a].geometry, coal.Transform3s(placed[a].rotation, placed[a].translation),
                              objs[b].geometry, coal.Transform3s(placed[b].rotation, placed[b].translation),
                              coal.DistanceRequest(), res)
                best = res.min_distance if not best <= res.min_distance else best
        return best

    def _ground_of(self, q: np.ndarray, arm: str) -> float:
        return self.o.ground_distances(self.o.full_q(q))[arm].distance_m

    # -------------------------------------------------------------- operator actions
    def inp(self, axes=(0.0, 0.0, 0.0, 0.0), deadman: bool = True, held: frozenset = frozenset(),
            pressed: frozenset = frozenset()) -> OperatorInput:
        if self.stamp_frozen is not None and self.last_inp is not None:
            return self.last_inp       # no new packet: the link still hands the last one
        self.seq += 1
        h = set(held) | ({"deadman"} if deadman else set())
        x, y, z, r = axes
        self.last_inp = OperatorInput(stamp_s=self.t, source_sysid=SYSID, x=x, y=y, z=z, r=r, held=frozenset(h),
                                      pressed=frozenset(pressed), seq=self.seq)
        return self.last_inp

    def quiet_inp(self, deadman: bool = False) -> OperatorInput:
        return self.inp((0.0, 0.0, 0.0, 0.0), deadman=deadman)

    def arm(self, pushed: tuple | None = None) -> bool:
        inp = self.inp(pushed, deadman=False) if pushed is not None else self.quiet_inp()
        v = self.op.arm(SYSID, inp, heartbeat_ok=True)
        if v.ok:
            self.restart_event()
        return v.ok

    def restart_event(self) -> None:
        self.guard, self.guard_released = True, False

    # -------------------------------------------------------------- one tick
    def tick(self, inp: OperatorInput | None, request: MotionRequest | None = None) -> object:
        self.t += DT_S
        self.ticks += 1
        hb = (self.t % 0.2) if self.hb_age_extra is None else self.hb_age_extra
        if self.hb_age_extra is not None:
            self.hb_age_extra += DT_S
        req = request if request is not None else self.tel.step(inp, self.sup.q_setpoint)
        out = self.sup.tick(req, inp, self.t, hb, self.op.armed) if OLD_API else self.sup.tick(req, inp, self.t, hb)
        if self.verbose:
            dq = np.asarray(out.q_setpoint) - self.q
            print(f"t={self.t:.3f} {req.source:10s} group={len(req.group):2d} hb={hb:.3f} "
                  f"stamp={inp.stamp_s if inp else None} dead={inp is not None and 'deadman' in inp.held} "
                  f"ax={[round(v, 2) for v in (inp.x, inp.y, inp.z, inp.r)] if inp else None} "
                  f"|dq|={np.max(np.abs(dq)):.2e} codes={sorted(map(str, out.status.codes))}")
        self.check(req, inp, out)
        return out

    # -------------------------------------------------------------- invariants
    def check(self, req: MotionRequest, inp: OperatorInput | None, out) -> None:
        c, cfg, L = self.camp, self.cfg, self.limits
        q = np.asarray(out.q_setpoint)
        dq = q - self.q
        codes = {str(x) for x in out.status.codes}
        where = f"{self.label} tick {self.ticks} t={self.t:.3f}"
        for code in CONTACT_CODES + ("STALE_INPUT", "LINK_LOST", "ESTOP_LATCHED", "WAIT_FOR_NEUTRAL",
                                     "WAIT_FOR_DEADMAN", "FINAL_CHECK_HOLD", "DRIVE_FAULT", "PROTECTIVE_STOP",
                                     "FAULT"):
            if code in codes:
                c.counts[f"ticks {code}"] += 1
        c.counts["ticks"] += 1
        if np.any(dq):
            c.counts["ticks moving"] += 1
        if req.source == "trajectory":
            c.counts["ticks trajectory request"] += 1
            if np.any(dq):
                c.counts["ticks trajectory moving"] += 1
        # (a) outside the group: bit for bit, or braking only
        group = np.zeros(self.m.nq, dtype=bool)
        group[list(_group(req, self.q))] = True
        outside = ~group
        still = outside & (self.dq == 0.0)
        if np.any(q[still] != self.q[still]):
            j = int(np.flatnonzero(still & (q != self.q))[0])
            c.fail("a", f"{where}: {self.m.joint_names[j]} outside group {req.source} "
                        f"{sorted(_group(req, self.q))} moved {dq[j]:.3e} from rest; codes {sorted(codes)}")
        moving = outside & (self.dq != 0.0)
        bad = moving & (dq != 0.0) & ((dq * self.dq < 0.0) | (np.abs(dq) > np.abs(self.dq) - BRAKING_MIN_STEP))
        if np.any(bad):
            j = int(np.flatnonzero(bad)[0])
            c.fail("a", f"{where}: {self.m.joint_names[j]} outside the group accelerated "
                        f"{self.dq[j]:.3e} -> {dq[j]:.3e}")
        # (d) URDF limits x dt, configured accelerations x dt^2
        if np.any(q < L.lower - EPS_Q) or np.any(q > L.upper + EPS_Q):
            j = int(np.flatnonzero((q < L.lower - EPS_Q) | (q > L.upper + EPS_Q))[0])
            c.fail("d", f"{where}: {self.m.joint_names[j]} = {q[j]:.5f} outside [{L.lower[j]}, {L.upper[j]}]")
        if np.any(np.abs(dq) > L.v_step * (1 + 1e-9) + EPS_Q):
            j = int(np.argmax(np.abs(dq) / L.v_step))
            c.fail("d", f"{where}: {self.m.joint_names[j]} step {dq[j]:.3e} > URDF velocity x dt {L.v_step[j]:.3e}")
        a_step = L.a_step * (cfg.quick_stop_accel_scale if out.status.quick_stop else 1.0)
        ddq = dq - self.dq
        if np.any(np.abs(ddq) > a_step * (1 + 1e-9) + EPS_Q):
            j = int(np.argmax(np.abs(ddq) / a_step))
            c.fail("d", f"{where}: {self.m.joint_names[j]} acceleration step {ddq[j]:.3e} > {a_step[j]:.3e} "
                        f"(quick_stop={out.status.quick_stop}); codes {sorted(codes)}")
        # (b) distances, per pair (every pair's distance is read only when the closest is below d0)
        d_min, pairs, ground, walled = self._evaluate(q)
        if pairs is not None:
            if self.pairs is not None:
                prev = self.pairs
            else:   # the tick before had no pair below d0 (e.g. d0 raised this tick): read its pairs now
                self.o.closest_pair(self.o.full_q(self.q))
                prev = self.o.distance_array()
            worse = (pairs < cfg.d0_m - EPS_M) & (pairs < prev - EPS_M)
            if np.any(worse):
                k = int(np.flatnonzero(worse)[np.argmin(pairs[worse])])
                li, lj = self.o.pair_links(k)
                c.fail("b", f"{where}: {li} - {lj} at {pairs[k] * 1e3:.3f} mm (was {prev[k] * 1e3:.3f}) "
                            f"< d0 {cfg.d0_m * 1e3:.1f} mm; codes {sorted(codes)}")
        worse = (ground < cfg.ground_d0_m - EPS_M) & (ground < self.ground - EPS_M)
        if np.any(worse):
            k = int(np.flatnonzero(worse)[0])
            c.fail("b", f"{where}: {self.o.obj_link[int(self.o._g_k[k])]} {ground[k] * 1e3:.3f} mm above the "
                        f"ground < ground d0; codes {sorted(codes)}")
        # (c) walls
        for frame, p in walled.items():
            arm = self.o.arm_of_link[frame]
            lo, hi = (np.array(v) for v in cfg.wall_box(arm))
            ex = float(max(np.max(lo - p), np.max(p - hi)))
            p0 = self.walled[frame]
            ex0 = float(max(np.max(lo - p0), np.max(p0 - hi)))
            if ex > cfg.wall_tolerance_m + 1e-9 and ex > ex0 + 1e-9:
                c.fail("c", f"{where}: {frame} {ex * 1e3:.3f} mm outside its wall (was {ex0 * 1e3:.3f}); "
                            f"codes {sorted(codes)}")
        # (e) no start from rest before a fresh deadman press
        blocking = codes & set(BLOCKING)
        if self.prev_blocking - blocking and not blocking & {"ESTOP_LATCHED", "DISARMED", "DRIVE_FAULT",
                                                             "PROTECTIVE_STOP"}:
            self.restart_event()          # left WAIT_FOR_NEUTRAL / stale input / link loss / a latch
        self.prev_blocking = blocking
        deadman = inp is not None and "deadman" in inp.held
        if self.guard:
            if not deadman:
                self.guard_released = True
            elif self.guard_released:
                self.guard = False
                c.counts["fresh deadman presses"] += 1
        if self.guard:
            c.counts["ticks restart guard"] += 1
            accel = (np.abs(dq) > np.abs(self.dq) + EPS_Q) | (dq * self.dq < 0.0)
            if np.any(accel):
                j = int(np.flatnonzero(accel)[0])
                c.fail("e", f"{where}: {self.m.joint_names[j]} {self.dq[j]:.3e} -> {dq[j]:.3e} before a fresh "
                            f"deadman press; codes {sorted(codes)}")
            prev = self.track if self.track.shape == np.shape(out.track_velocity_rad_s) else 0.0
            if np.any(np.abs(out.track_velocity_rad_s) > np.abs(prev) + EPS_Q):
                c.fail("e", f"{where}: tracks sped up before a fresh deadman press")
        self.track = np.asarray(out.track_velocity_rad_s).copy()
        self.q, self.dq, self.pairs, self.ground, self.walled = q, dq, pairs, ground, walled

    # -------------------------------------------------------------- segments
    def axes_at(self, seg: Segment, k: int, rng: np.random.Generator, walk: list[float]) -> tuple:
        """The sticks at tick k of the segment ("fresh" deadman: neutral while released, as an operator who lets
        go and grabs again)."""
        if seg.deadman == "fresh" and k <= 1:
            return (0.0, 0.0, 0.0, 0.0)
        out = []
        for i, a in enumerate(seg.axes):
            if a == "walk":
                walk[i] = float(np.clip(walk[i] + rng.normal(0.0, 0.15), -1.0, 1.0))
                out.append(walk[i])
            elif a == "nan":
                out.append(math.nan if k == seg.n // 2 else 1.0)
            elif a == "inf":
                out.append(-math.inf if k == seg.n // 2 else -1.0)
            else:
                out.append(float(a))
        return tuple(out)

    def deadman_at(self, seg: Segment, k: int) -> bool:
        """held; released; toggle (7 ticks each); fresh (released on the first two ticks, then held)."""
        if seg.deadman == "fresh":
            return k > 1
        return {"held": True, "released": False}.get(seg.deadman, (k // 7) % 2 == 1)

    def aim_axes(self) -> tuple:
        """Full-deflection sticks that push the selected arm's tool toward its nearest limit by the oracle's
        margins: a wall face (its outward normal), the ground (down) or the closest pair (from the arm's witness
        point to the other body's). Stick x = forward, y = right (frame y is left), z = up."""
        arm = self.tel.arm
        o, fq = self.o, self.o.full_q(self.q)
        o.closest_pair(fq)
        best = (math.inf, np.zeros(3))
        for k, (i, _) in enumerate(o.pairs):
            if arm not in o.pair_arms[k]:
                continue
            r = o.gdata.distanceResults[k]
            d = r.min_distance - self.cfg.threshold_m
            if d < best[0]:
                pa, pb = np.array(r.getNearestPoint1()), np.array(r.getNearestPoint2())
                if o.arm_of_link.get(o.obj_link[i]) != arm:
                    pa, pb = pb, pa
                best = (d, pb - pa)
        g = o.ground_distances(None)[arm].distance_m - self.cfg.ground_threshold_m
        if g < best[0]:
            best = (g, np.array([0.0, 0.0, -1.0]))
        p = self.walled[self.w.tools[arm]]
        lo, hi = (np.array(v) for v in self.cfg.wall_box(arm))
        gaps = np.concatenate([p - lo, hi - p])
        f = int(np.argmin(gaps))
        if gaps[f] < best[0]:
            n = np.zeros(3)
            n[f % 3] = -1.0 if f < 3 else 1.0
            best = (gaps[f], n)
        v = best[1]
        if not np.any(v):
            return (1.0, 0.0, 0.0, 0.0)
        v = v / np.max(np.abs(v))
        return (float(v[0]), float(-v[1]), float(v[2]), 0.0)

    def run(self, seg: Segment) -> None:
        if seg.aim and seg.kind in ("drive", "reverse"):
            seg = dataclasses.replace(seg, axes=self.aim_axes())
        rng = np.random.default_rng(seg.walk_seed)
        walk = [0.0, 0.0, 0.0, 0.0]
        held = frozenset({seg.held}) if seg.held else frozenset()
        getattr(self, f"seg_{seg.kind}")(seg, rng, walk, held)

    def push(self, seg, rng, walk, held, n=None, first_pressed=frozenset()):
        for k in range(seg.n if n is None else n):
            pressed = (frozenset({seg.edge}) if seg.edge and k == 0 else frozenset()) | (
                first_pressed if k == 0 else frozenset())
            h = frozenset() if seg.deadman == "fresh" and k <= 1 else held
            self.tick(self.inp(self.axes_at(seg, k, rng, walk), self.deadman_at(seg, k), h, pressed))

    def attempt_axes(self, seg, rng, walk) -> tuple:
        return (0.0, 0.0, 0.0, 0.0) if seg.quiet_reset else self.axes_at(seg, 0, rng, walk)

    def seg_drive(self, seg, rng, walk, held):
        self.push(seg, rng, walk, held)

    def seg_restart(self, seg, rng, walk, held):
        for _ in range(3):
            self.tick(self.quiet_inp(deadman=False))
        self.push(seg, rng, walk, held)

    def seg_estop(self, seg, rng, walk, held):
        self.push(seg, rng, walk, held, n=seg.n // 2, first_pressed=frozenset({"estop"}))
        was = self.op.estop_latched
        ax = self.attempt_axes(seg, rng, walk)
        reset_held = frozenset() if seg.quiet_reset else held
        out = self.tick(self.inp(ax, self.deadman_at(seg, 0), reset_held, frozenset({"estop_reset"})))
        if was and not out.status.estop_latched:
            self.camp.counts["e-stop latched then reset"] += 1
            self.restart_event()
        self.push(seg, rng, walk, held, n=seg.n // 2)

    def seg_stale(self, seg, rng, walk, held):
        self.tick(self.inp(self.axes_at(seg, 0, rng, walk), self.deadman_at(seg, 0), held))
        self.stamp_frozen = self.t
        self.push(seg, rng, walk, held)
        self.stamp_frozen = None
        self.push(seg, rng, walk, held, n=10)

    def seg_link(self, seg, rng, walk, held):
        self.hb_age_extra = self.cfg.link_lost_s - 0.05
        self.stamp_frozen = self.t
        self.push(seg, rng, walk, held)
        self.stamp_frozen = None
        self.hb_age_extra = None
        self.push(seg, rng, walk, held, n=10)

    def seg_rearm(self, seg, rng, walk, held):
        was_armed = self.op.armed
        self.op.disarm("property test")
        self.push(seg, rng, walk, held, n=seg.n // 2)
        ok = self.arm(None if seg.quiet_reset else self.axes_at(seg, 0, rng, walk))
        if ok and was_armed:
            self.camp.counts["re-arm"] += 1
        self.push(seg, rng, walk, held, n=seg.n // 2)

    def seg_fault(self, seg, rng, walk, held):
        self.op.report_drive_fault("property test: simulated drive fault")
        self.push(seg, rng, walk, held, n=seg.n // 2)
        inp = self.inp(self.attempt_axes(seg, rng, walk), False, frozenset() if seg.quiet_reset else held)
        v = self.op.reset_fault(SYSID, inp)
        if v.ok:
            self.camp.counts["fault reset"] += 1
            self.restart_event()
        self.tick(inp)
        self.push(seg, rng, walk, held, n=seg.n // 2)

    def seg_param(self, seg, rng, walk, held):
        d0, gap, k, face, delta = seg.param
        arm = self.w.arms[k % len(self.w.arms)]
        lo, hi = (list(v) for v in self.cfg.wall_box(arm))
        (lo if face < 3 else hi)[face % 3] += delta
        new = dataclasses.replace(self.cfg, d0_m=d0, threshold_m=min(d0 + gap, self.cfg.collision_watch_m),
                                  **self.w.wall_change(self.cfg, arm, lo, hi))
        try:
            self.sup.reconfigure(new)
        except Exception as e:          # a refused configuration keeps the old one
            self.camp.counts["parameter change refused"] += 1
            assert self.sup.cfg == self.cfg, f"refused reconfigure changed the configuration: {e}"
        else:
            self.cfg = new
            self.limits = self.o.step_limits(DT_S, _accel_limits(self.o, new))
            self.camp.counts["parameter change"] += 1
        self.push(seg, rng, walk, held)

    def seg_trajectory(self, seg, rng, walk, held):
        m, p, w = self.m, self.w.p, self.w
        # a preset per arm from the walk seed's digits (base 2 for two presets each: ours)
        target = p.full_configuration({a: w.presets(a)[(seg.walk_seed // 2 ** k) % len(w.presets(a))]
                                       for k, a in enumerate(w.arms)})
        idx = np.concatenate([m.arm_q_indices[a] for a in w.arms])
        v = m.velocity_limit * 0.6 * DT_S
        for k in range(seg.n):
            q = self.sup.q_setpoint
            qd = q.copy()
            qd[idx] = q[idx] + np.clip(target[idx] - q[idx], -v[idx], v[idx])
            req = MotionRequest("trajectory", qd)
            req.group = tuple(int(i) for i in idx)
            self.tick(self.inp((0.0, 0.0, 0.0, 0.0), self.deadman_at(seg, k)), req)

    def recover(self) -> bool:
        """Bring the robot to a state where it may move: quiet sticks, e-stop and fault reset, armed, a fresh
        deadman press (and Cartesian mode)."""
        op = self.op
        self.tick(self.inp((0.0, 0.0, 0.0, 0.0), deadman=False, pressed=frozenset({"estop_reset",
                                                                                    "mode_cartesian"})))
        if op.fault:
            op.reset_fault(SYSID, self.quiet_inp())
        if not op.armed:
            self.arm()
        for _ in range(25):
            self.tick(self.quiet_inp(deadman=False))
        out = self.tick(self.quiet_inp(deadman=True))
        return self.tel.mode == "cartesian" and not (set(map(str, out.status.codes)) & set(BLOCKING))

    def seg_reverse(self, seg, rng, walk, held):
        if not self.recover():
            self.camp.counts["reverse: could not recover"] += 1
            return
        ax = self.aim_axes() if seg.aim else tuple(float(np.sign(rng.normal())) if i < 3 else 0.0
                                                   for i in range(4))
        arm = self.tel.arm
        out = None
        for _ in range(seg.n + self.w.push_ticks):
            out = self.tick(self.inp(ax, True))
            codes = {str(x) for x in out.status.codes}
            if "HALT_FOR_COLLISION" in codes or (codes & set(CONTACT_CODES) and not np.any(self.dq)):
                break
        codes = {str(x) for x in out.status.codes}
        if not codes & set(CONTACT_CODES):
            self.camp.counts["reverse: no contact reached"] += 1
            return
        walls = [w for w in out.status.wall_contacts if str(w).startswith(arm)]
        ad = out.status.arms.get(arm)
        if walls:
            frame = str(walls[0]).split(":")[0]
            measure = lambda: _wall_margin(self.cfg, self.walled[frame], self.o.arm_of_link[frame])  # noqa: E731
        elif ad is not None and ad.collision_state:
            li, lj = ad.pair if ad.distance_m <= ad.ground_distance_m else (ad.ground_link, "ground")
            if lj == "ground":
                measure = lambda: self._ground_of(self.q, arm)  # noqa: E731
            else:
                measure = lambda: self._link_pair_distance(self.q, li, lj)  # noqa: E731
        else:
            return
        q0, d0 = self.q.copy(), measure()
        back = tuple(-a for a in ax)
        for _ in range(40):
            self.tick(self.inp(back, True))
        self.camp.counts["liveness checks"] += 1
        moved = float(np.max(np.abs(self.q - q0)))
        d1 = measure()
        if not (moved > 1e-3 and d1 > d0 + 1e-3):
            self.camp.fail("f", f"{self.label} t={self.t:.3f}: reversed stick from {sorted(codes)} moved "
                                f"{moved:.2e} rad, contact measure {d0 * 1e3:.2f} -> {d1 * 1e3:.2f} mm")


# ---------------------------------------------------------------------------------------------- campaigns
REQUIRED = ("ticks WALL_CONTACT", "ticks DECELERATE_FOR_COLLISION", "ticks HALT_FOR_COLLISION",
            "e-stop latched then reset", "ticks STALE_INPUT", "ticks LINK_LOST", "re-arm", "fault reset",
            "parameter change", "ticks trajectory moving", "liveness checks", "fresh deadman presses")


def _draw_axis(rng: np.random.Generator) -> float | str:
    k = int(rng.integers(4))
    return float(rng.choice([-1.0, -0.5, 0.0, 0.0, 0.5, 1.0])) if k == 0 else ("walk", "nan", "inf")[k - 1]


def _draw_segment(rng: np.random.Generator) -> Segment:
    """One segment, as ``segments`` describes it, from a seeded numpy generator."""
    pick = lambda xs: xs[int(rng.integers(len(xs)))]  # noqa: E731
    return Segment(
        kind=pick(KINDS), n=int(rng.integers(4, 21)), axes=tuple(_draw_axis(rng) for _ in range(4)),
        deadman=pick(["fresh", "fresh", "held", "released", "toggle"]), held=pick(HELD), edge=pick(EDGES),
        quiet_reset=bool(rng.integers(2)), walk_seed=int(rng.integers(0, 2**16 + 1)),
        param=(float(rng.uniform(0.02, 0.045)), float(rng.uniform(0.003, 0.03)), int(rng.integers(2)),
               int(rng.integers(0, 6)), float(rng.uniform(-0.05, 0.05))),
        aim=bool(rng.integers(2)))


def _campaign(seed_value: int, n_examples: int, robot: str = "dualarm") -> Campaign:
    """``n_examples`` sequences drawn from a numpy generator seeded with ``seed_value``: the same sequences in
    any process. (Hypothesis's engine, with ``@seed`` and even ``derandomize``, drew other sequences after other
    hypothesis tests had run in the same process, so a campaign reached HALT_FOR_COLLISION alone and not in the
    suite under xdist.) ``segments`` stays the description of what a segment is."""
    camp = Campaign()
    pool = _start_pool(robot)
    rng = np.random.default_rng(seed_value)
    for _ in range(n_examples):
        start = int(rng.integers(len(pool)))
        segs = [_draw_segment(rng) for _ in range(int(rng.integers(2, 5)))]
        camp.counts["sequences"] += 1
        camp.current = f"start={start}, segs={segs!r}"
        camp.counts[f"start {pool[start].kind}"] += 1
        drv = Driver(pool[start], camp, f"sequence {camp.counts['sequences']} (start {start} {pool[start].kind}, "
                                       f"{[s.kind for s in segs]})", robot)
        for s in segs:
            drv.run(s)
    return camp


def _replay(start: int, segs: list[Segment], verbose: bool = True, robot: str = "dualarm") -> Campaign:
    """Run one sequence again (from a failure message), printing every tick."""
    camp = Campaign()
    drv = Driver(_start_pool(robot)[start], camp, f"replay of start {start}", robot)
    drv.verbose = verbose
    for s in segs:
        if verbose:
            print(f"-- segment {s}")
        drv.run(s)
    return camp


# Invariants the current code still breaks, per campaign (the sequences are drawn before any tick, so a seed
# always gives the same ones): the campaign then ends as xfail naming them; one that holds again fails the test
# (strict), so the entry must go. Found by these campaigns, for the safety owner (docs/notes/issue-16.md).
_DEAD_STOP = ("the final check's last fallback stops dead (dq = 0) from up to 2.6 rad/s, far beyond "
              "quick_stop_accel_scale x the limit: every braking step takes a pair below d0 (a fast slide along "
              "a contact loses 0.2-0.4 mm in one tick by curvature where first order predicts none; or d0 raised "
              "above the pair while moving)")
_SINGULAR_BACKOUT = ("reversing the stick at a contact does not always back out: the reversed tool twist need not "
                     "reverse the joints, so a pair other than the tool's can still approach; near a singularity "
                     "the step away is held (HALT_FOR_SINGULARITY)")
KNOWN_FAILING: dict[int, dict[str, str]] = {
    1: {"d": _DEAD_STOP, "f": _SINGULAR_BACKOUT},
    2: {"d": _DEAD_STOP, "f": _SINGULAR_BACKOUT},
    3: {"d": _DEAD_STOP, "f": _SINGULAR_BACKOUT},   # Baxter: the same two (a 12 mrad braking step under
                                                    # FINAL_CHECK_HOLD; a reversed stick that backs out 0.8 mm)
    4: {"f": _SINGULAR_BACKOUT},   # four arms of three joints: under DECELERATE_FOR_SINGULARITY the reversed
                                   # stick moves the arm 0.14-0.15 rad and the wall margin or pair stays
}


def _report(camp: Campaign, campaign: int, n_examples: int = EXAMPLES) -> None:
    print()
    for k in sorted(camp.counts):
        print(f"  {k}: {camp.counts[k]}")
    known = {} if OLD_API else KNOWN_FAILING.get(campaign, {})
    text = {k: f"({k}) {camp.counts[f'violations {k}']} tick(s), e.g.\n    " + "\n    ".join(v)
            + f"\n  first failing sequence (replay with _replay): {camp.repro[k]}"
            for k, v in sorted(camp.violations.items())}
    unknown = {k: t for k, t in text.items() if k not in known}
    assert not unknown, "invariants violated:\n" + "\n".join(unknown.values())
    old_lacks = ("fault reset", "parameter change") if OLD_API else ()   # no fault latch, no reconfigure
    missing = [k for k in REQUIRED if camp.counts[k] == 0 and k not in old_lacks]
    assert not missing, f"the generator never reached: {missing}"
    assert camp.counts["sequences"] >= n_examples
    fixed = sorted(set(known) - set(text))
    assert not fixed, f"invariant(s) {fixed} hold now: remove them from KNOWN_FAILING[{campaign}]"
    if known:
        for k in known:
            print(text[k])
        pytest.xfail("; ".join(f"({k}) {r}" for k, r in known.items()))


def test_invariants_hold_and_every_state_is_reached_campaign_1():
    _report(_campaign(20261215, EXAMPLES), 1)


def test_invariants_hold_and_every_state_is_reached_campaign_2():
    _report(_campaign(16, EXAMPLES), 2)


BAXTER_EXAMPLES = int(os.environ.get("PROPERTY_EXAMPLES_BAXTER", "40"))


def test_invariants_hold_and_every_state_is_reached_on_another_robot_campaign_3():
    """The same sequences' kinds on Baxter as published (issue 15: the suite on both robots): its two arms,
    walls and presets from its configuration, judged by the oracle on the published URDF and meshes (621
    pairs, about 15 ms a tick: ``PROPERTY_EXAMPLES_BAXTER`` sequences, 40 by default)."""
    _report(_campaign(2026, BAXTER_EXAMPLES, "baxter"), 3, BAXTER_EXAMPLES)


QUADARM_EXAMPLES = int(os.environ.get("PROPERTY_EXAMPLES_QUADARM", "50"))


def test_invariants_hold_and_every_state_is_reached_with_four_arms_campaign_4():
    """The same sequences' kinds on the four-arm test robot (``models/quadarm``, issue 15 item 2): four arms
    selected in turn, each next to two neighbours it can collide with, judged by the oracle on its URDF
    (``PROPERTY_EXAMPLES_QUADARM`` sequences, 50 by default, about 25 s). Its aimed pushes reach a contact less
    often than on ours: most start poses' closest pair is an upper arm and the pedestal, which the tool's stick
    does not close (seed 1: 34 ticks of HALT_FOR_COLLISION; of seeds 1, 5, 21, 34 every one reaches every state,
    two show the known defect (f), two nothing)."""
    _report(_campaign(1, QUADARM_EXAMPLES, "quadarm"), 4, QUADARM_EXAMPLES)
