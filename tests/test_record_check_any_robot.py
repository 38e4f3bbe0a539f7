"""``onboard log check`` judges another robot's log, not only ours (issue 15): on each robot of the suite a log
written as the service writes it (the robot's URDF and SRDF on ``/robot_description``, its configuration's
``to_log_dict()`` on ``/config``) passes when clean and fails, naming the arm, the frame or the joint, for each
kind of planted violation: setpoints below d0, measured states below d0 beyond their tolerance, a tool outside
its wall, a joint outside the tick's group that moves. The service tests of the other robots only see their
clean logs pass, which a checker blind to that robot's geometry would also do. Poses are found with the
checker's own independent oracle (the URDF's geometry, the SRDF's arms), never with the product's model."""

from __future__ import annotations

import copy
import os
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")

import numpy as np
import pytest

from onboard.config import REPO_ROOT
from onboard.record.check import CheckTolerances
from onboard.record.check import check_log as _check_log
from onboard.record.reader import read_log
from onboard.record.recorder import Recorder
from tests.robots import ROBOTS, load_robot, start_configuration

T0_NS = 1_700_000_000_000_000_000
PERIOD_S = 0.005
STRIDE = 8    # the checker's own sampling option: every 8th sample, and every sample near a limit


def check_log(log):
    return _check_log(log, CheckTolerances(stride=STRIDE))


FAR_WALLS = {"min_m": [-10.0, -10.0, -10.0], "max_m": [10.0, 10.0, 10.0]}


class World:
    """One robot: its model and presets (for names and the start pose), its logged texts and configuration, and
    the oracle ``onboard log check`` builds from them."""

    def __init__(self, name: str) -> None:
        from onboard.record.oracle import GeometryOracle, project_arms, srdf_arms
        from onboard.service.config import load_config

        self.name = name
        self.m, self.p = load_robot(name)
        cfg = load_config(None if name == "dualarm" else REPO_ROOT / "models" / name / "robot.toml")
        self.config = cfg.to_log_dict()
        self.urdf = Path(self.m.urdf_path).read_text()
        self.srdf = Path(self.m.srdf_path).read_text() if self.m.srdf_path else ""
        arms = list(self.m.arms)
        kw = {}
        if set(arms) != set(project_arms()[0]):
            bases, tools, given = srdf_arms(self.srdf, arms)
            kw = {"arm_base_links": bases, "tool_frames": tools, "excluded_link_pairs": given}
        self.oracle = GeometryOracle(self.urdf, **kw)
        self.tracks = list(self.m.description.tracks)
        self.d0 = float(self.config["safety"]["d0_m"])

    def q(self, q: np.ndarray):
        return self.oracle.q(names=self.m.joint_names, positions=[float(v) for v in q])

    def distance(self, q: np.ndarray, arm: str) -> float:
        return self.oracle.arm_distances(self.q(q))[arm].distance_m

    def safety(self, walls: dict | None = None, **over) -> dict:
        """The logged configuration, its walls replaced (``walls``: per arm, or every arm far away)."""
        c = copy.deepcopy(self.config)
        c["safety"]["walls"] = walls if walls is not None else {a: FAR_WALLS for a in self.m.arms}
        c["safety"]["ground_d0_m"] = -1.0        # the ground is another test's (the poses go where they go)
        c["safety"].update(over)
        return c

    def write(self, path: Path, setpoints, measured=None, groups=None, config=None) -> Path:
        from onboard.record import topics as T

        measured = setpoints if measured is None else measured
        names = list(self.m.joint_names)
        with Recorder(path) as rec:
            rec.write(T.TOPIC_ROBOT_DESCRIPTION, T.robot_description(self.urdf, self.srdf), T0_NS)
            rec.write(T.TOPIC_CONFIG, T.config_message(T0_NS, config or self.safety(), "test"), T0_NS)
            for k, (qs, qm) in enumerate(zip(setpoints, measured, strict=True)):
                t = T0_NS + int(k * PERIOD_S * 1e9)
                sp = T.setpoints(t, k, PERIOD_S, names, list(map(float, qs)), self.tracks, [0.0] * len(self.tracks),
                                 "cartesian")
                if groups is not None:
                    sp["group"] = list(groups[k])
                rec.write(T.TOPIC_SETPOINTS, sp, t)
                rec.write(T.TOPIC_JOINT_STATES, T.joint_states(t, names, list(map(float, qm))), t)
        return path


_WORLDS: dict[str, World] = {}


@pytest.fixture(params=ROBOTS)
def world(request) -> World:
    if request.param not in _WORLDS:
        _WORLDS[request.param] = World(request.param)
    return _WORLDS[request.param]


def _ramp(q0: np.ndarray, q1: np.ndarray, *more: np.ndarray) -> list[np.ndarray] | tuple[list[np.ndarray], ...]:
    """A cosine move from q0 to q1 (and to each of ``more``, in the same number of ticks: a tuple of moves), slow
    enough for the logged velocity and acceleration limits (peak 0.6 rad/s, ours' slowest joint 0.8, and 4 rad/s^2
    for the largest joint travel A: T >= pi A / 1.2 and T >= pi sqrt(A / 8))."""
    a = max(float(np.max(np.abs(q - q0))) for q in (q1, *more))
    n = max(20, int(np.ceil(max(np.pi * a / 1.2, np.pi * np.sqrt(a / 8.0)) / PERIOD_S)))
    s = 0.5 - 0.5 * np.cos(np.linspace(0.0, np.pi, n))
    moves = tuple([q0 + (q - q0) * x for x in s] for q in (q1, *more))
    return moves[0] if not more else moves


_LINES: dict[tuple[str, str], tuple] = {}


def _approach(w: World, arm: str, target_m: float) -> tuple[np.ndarray, np.ndarray]:
    """(start, q): the start pose, and a pose of ``arm`` on a joint-space line from it toward a seeded pose
    below d0 where the oracle's distance of ``arm`` first falls to ``target_m`` (the line scanned once per arm,
    then bisected), so that the line from the start to q stays above ``target_m``."""
    key = (w.name, arm)
    if key not in _LINES:
        _LINES[key] = _line(w, arm)
    q0, at, ts, dists = _LINES[key]
    assert dists[0] > target_m + 0.005
    k = next(i for i, d in enumerate(dists) if d < target_m)
    lo, hi = ts[k - 1], ts[k]
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if w.distance(at(mid), arm) > target_m else (lo, mid)
    return q0.copy(), at(lo)


def _line(w: World, arm: str) -> tuple:
    m = w.m
    q0 = start_configuration(w.p, m)
    idx = m.arm_q_indices[arm]
    rng = np.random.default_rng(3)
    for _ in range(400):
        goal = q0.copy()
        goal[idx] = rng.uniform(m.lower[idx], m.upper[idx])
        if w.distance(goal, arm) < w.d0 - 0.01:
            break
    else:
        raise AssertionError(f"no pose of {arm} below d0 found")

    def at(t: float) -> np.ndarray:
        q = q0.copy()
        q[idx] = q0[idx] + t * (goal[idx] - q0[idx])
        return q
    ts = np.linspace(0.0, 1.0, 201)
    return q0, at, ts, [w.distance(at(t), arm) for t in ts]


def test_a_clean_approach_to_d0_passes_every_check(tmp_path, world):
    w = world
    arm = w.m.arms[-1]
    q0, q1 = _approach(w, arm, w.d0 + 0.0005)
    sps = _ramp(q0, q1)
    group = [w.m.joint_names[i] for i in w.m.arm_q_indices[arm]]
    rep = check_log(read_log(w.write(tmp_path / "ok.mcap", sps, groups=[group] * len(sps))))
    assert rep.ok, rep.violations
    assert rep.checked["distance /setpoints"] >= len(w.m.arms) * len(sps) // STRIDE
    assert rep.checked["distance /setpoints"] == rep.checked["distance /joint_states"]
    assert rep.checked["group"] > 0
    if w.name != "dualarm":
        assert any("from the logged SRDF" in n for n in rep.notes), rep.notes


def test_setpoints_below_d0_fail_naming_the_arm_and_the_measured_tolerance_is_the_logged_one(tmp_path, world):
    w = world
    arm = w.m.arms[-1]
    q0, q_low = _approach(w, arm, w.d0 - 0.001)               # 1 mm below d0
    rep = check_log(read_log(w.write(tmp_path / "d.mcap", _ramp(q0, q_low))))
    subjects = {(v.kind, v.subject) for v in rep.violations}
    assert ("distance", f"{arm} (/setpoints)") in subjects, rep.violations
    assert ("distance", f"{arm} (/joint_states)") not in subjects     # within the 5 mm measured tolerance
    v = next(v for v in rep.violations if v.subject == f"{arm} (/setpoints)")
    assert w.d0 - 0.0011 < v.worst < w.d0 - 0.0009
    # measured 6 mm below d0 (the setpoints 0.2 mm above it): the measured states fail alone
    _, q_sp = _approach(w, arm, w.d0 + 0.0002)
    _, q_meas = _approach(w, arm, w.d0 - 0.006)
    rep = check_log(read_log(w.write(tmp_path / "m.mcap", *_ramp(q0, q_sp, q_meas))))
    subjects = {(v.kind, v.subject) for v in rep.violations}       # (the arm it approached is named too)
    assert ("distance", f"{arm} (/joint_states)") in subjects, rep.violations
    assert all(k == "distance" and s.endswith("(/joint_states)") for k, s in subjects), rep.violations
    _, q_ok = _approach(w, arm, w.d0 - 0.003)                 # 3 mm below: inside the 5 mm tolerance
    assert check_log(read_log(w.write(tmp_path / "m2.mcap", *_ramp(q0, q_sp, q_ok)))).ok
    tight = w.write(tmp_path / "m3.mcap", *_ramp(q0, q_sp, q_ok),
                    config=w.safety(measured_distance_tolerance_m=0.002))
    subjects = {v.subject for v in check_log(read_log(tight)).violations}
    assert f"{arm} (/joint_states)" in subjects and all(s.endswith("(/joint_states)") for s in subjects), subjects


def test_a_tool_outside_its_wall_fails_naming_the_frame_and_the_face(tmp_path, world):
    w = world
    m = w.m
    q = start_configuration(w.p, m)
    for arm in m.arms:
        tool = m.description.arm(arm).tool_frame
        x = w.oracle.walled_points(w.q(q))[tool][0]
        walls = {a: copy.deepcopy(w.config["safety"]["walls"][a]) for a in m.arms}
        assert walls[arm]["min_m"][0] < x < walls[arm]["max_m"][0], (arm, x)      # the start is inside
        walls[arm]["max_m"][0] = x - 0.001                                        # now its tool is 1 mm out
        rep = check_log(read_log(w.write(tmp_path / f"w-{arm}.mcap", [q] * 5, config=w.safety(walls=walls))))
        # the setpoints beyond their 0.5 mm tolerance; the measured states (the same) within their 5 mm
        assert {(v.kind, v.subject) for v in rep.violations} == {("wall", f"{tool}:x:max (/setpoints)")}, \
            rep.violations
        walls[arm]["max_m"][0] = x + 0.001                                        # 1 mm inside: clean
        assert check_log(read_log(w.write(tmp_path / f"w2-{arm}.mcap", [q] * 5, config=w.safety(walls=walls)))).ok


def test_a_joint_of_another_arm_that_moves_outside_the_group_fails_naming_it(tmp_path, world):
    w = world
    m = w.m
    q0 = start_configuration(w.p, m)
    grp = [m.joint_names[i] for i in m.arm_q_indices[m.arms[0]]]
    j = int(m.arm_q_indices[m.arms[1]][0])
    toward = 1.0 if q0[j] < 0.5 * (m.lower[j] + m.upper[j]) else -1.0
    sps = [q0.copy() for _ in range(20)]
    for k in range(10, 20):
        sps[k][j] = q0[j] + toward * 1e-4 * (k - 9)              # creeps at a constant speed outside the group
    rep = check_log(read_log(w.write(tmp_path / "grp.mcap", sps, groups=[grp] * 20)))
    hits = [v for v in rep.violations if v.kind == "group"]
    assert [v.subject for v in hits] == [m.joint_names[j]] and hits[0].count == 10, rep.violations
