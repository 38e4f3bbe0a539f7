"""``onboard log check`` passes a clean synthetic run and catches every kind of planted violation."""

from __future__ import annotations

import os
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")

import numpy as np
import pytest

from onboard.record.check import check_log
from onboard.record.reader import read_log
from onboard.record.recorder import Recorder
from onboard.record.synthetic import write_synthetic_run
from onboard.record.tools import main as log_main


def _run(path: Path, plant: str | None, duration_s: float = 2.0) -> Path:
    with Recorder(path) as rec:
        write_synthetic_run(rec, duration_s=duration_s, plant=plant, t0_ns=1_700_000_000_000_000_000)
    return path


def test_clean_synthetic_run_passes_check_with_exit_code_0(tmp_path: Path, capsys) -> None:
    path = _run(tmp_path / "clean.mcap", None)
    rep = check_log(read_log(path))
    assert rep.ok, rep.violations
    for topic in ("/setpoints", "/joint_states"):
        assert rep.checked[f"wall {topic}"] > 0 and rep.checked[f"distance {topic}"] > 0
    assert rep.checked["acceleration"] > 0
    assert log_main(["check", str(path)]) == 0
    assert "OK: no violations" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("plant", "kind", "subject"),
    [
        ("wall", "wall", "long_arm_tool:x:max (/joint_states)"),
        ("distance", "distance", "short_arm (/joint_states)"),
        ("position", "position", "short_arm_wrist2 (/joint_states)"),
        ("velocity", "velocity", "long_arm_wrist1 (/setpoints)"),
        ("acceleration", "acceleration", "long_arm_wrist1 (/setpoints)"),
    ],
)
def test_planted_violation_is_reported_with_its_time_and_exit_code_1(
    tmp_path: Path, capsys, plant: str, kind: str, subject: str
) -> None:
    path = _run(tmp_path / f"{plant}.mcap", plant)
    rep = check_log(read_log(path))
    hits = [v for v in rep.violations if v.kind == kind and v.subject == subject]
    assert hits, [(v.kind, v.subject) for v in rep.violations]
    t_s = (hits[0].start_ns - rep.t0_ns) * 1e-9
    assert 0.85 <= t_s <= 0.95  # the plant window starts at 45 % of a 2 s run
    assert log_main(["check", str(path)]) == 1
    out = capsys.readouterr().out
    assert f"VIOLATION {kind} {subject} at t=" in out


def test_acceleration_plant_alone_does_not_trip_the_velocity_check(tmp_path: Path) -> None:
    rep = check_log(read_log(_run(tmp_path / "acc.mcap", "acceleration")))
    assert {v.kind for v in rep.violations} == {"acceleration"}


def test_check_without_config_says_what_it_skipped_instead_of_passing_silently(tmp_path: Path) -> None:
    with Recorder(tmp_path / "bare.mcap") as rec:
        from onboard.record import topics as T

        rec.write("/joint_states", T.joint_states(1, ["short_arm_wrist2"], [3.0]), 1)
    rep = check_log(read_log(tmp_path / "bare.mcap"))
    assert any("no /config" in n for n in rep.notes)
    assert any("walls not checked" in n or "walls, distance" in n for n in rep.notes)
    assert rep.checked.get("wall /joint_states", 0) == 0


def test_log_tools_reject_a_file_that_is_not_mcap_with_exit_code_2(tmp_path: Path) -> None:
    bad = tmp_path / "not.mcap"
    bad.write_bytes(b"hello world, not an mcap file")
    assert log_main(["info", str(bad)]) == 2
    assert log_main(["check", str(tmp_path / "missing.mcap")]) == 2
    assert log_main(["frobnicate", str(bad)]) == 2


def test_plot_writes_a_png(tmp_path: Path) -> None:
    path = _run(tmp_path / "p.mcap", "wall", duration_s=1.0)
    out = tmp_path / "p.png"
    assert log_main(["plot", str(path), "-o", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


# ---------------------------------------------------------------------------------------------------------------
# The independent checks (issue 16 item 2, issue 11): logs written by the real recorder from configurations chosen
# with the oracle, one check violated at a time, on the setpoints or on the measured states.

TRACKS = ("left_track", "right_track")
T0_NS = 1_700_000_000_000_000_000
PERIOD_S = 0.005


@pytest.fixture(scope="module")
def world():
    from onboard.model import Presets, RobotModel
    from onboard.record.oracle import GeometryOracle

    m = RobotModel()
    return m, Presets(m), GeometryOracle()


def _safety(**over):
    s = {"walls": {"long_arm": {"min_m": [-0.9, -0.65, -0.35], "max_m": [1.5, 0.65, 0.65]},
                   "short_arm": {"min_m": [-0.2, -0.5, -0.35], "max_m": [0.9, 0.5, 0.6]}},
         "threshold_m": 0.05, "d0_m": 0.04, "ground_d0_m": 0.02, "wall_tolerance_m": 0.0005,
         "measured_distance_tolerance_m": 0.005, "measured_wall_tolerance_m": 0.005}
    s.update(over)
    return s


def _write(path: Path, names, setpoints, measured=None, groups=None, safety=None) -> Path:
    """One /setpoints and one /joint_states per tick, URDF on /robot_description (no SRDF), /config."""
    from onboard.model.robot_model import URDF_PATH
    from onboard.record import topics as T

    measured = setpoints if measured is None else measured
    with Recorder(path) as rec:
        rec.write(T.TOPIC_ROBOT_DESCRIPTION, T.robot_description(URDF_PATH.read_text(), ""), T0_NS)
        rec.write(T.TOPIC_CONFIG, T.config_message(T0_NS, {"safety": safety or _safety()}, "test"), T0_NS)
        for k, (qs, qm) in enumerate(zip(setpoints, measured, strict=True)):
            t = T0_NS + int(k * PERIOD_S * 1e9)
            sp = T.setpoints(t, k, PERIOD_S, names, list(map(float, qs)), TRACKS, [0.0, 0.0], "cartesian")
            if groups is not None:
                sp["group"] = list(groups[k])
            rec.write(T.TOPIC_SETPOINTS, sp, t)
            rec.write(T.TOPIC_JOINT_STATES, T.joint_states(t, names, list(map(float, qm))), t)
    return path


def _ramp(q0: np.ndarray, q1: np.ndarray, n: int) -> list[np.ndarray]:
    """Smooth (cosine) joint-space move from q0 to q1 in n ticks."""
    s = 0.5 - 0.5 * np.cos(np.linspace(0.0, np.pi, n))
    return [q0 + (q1 - q0) * x for x in s]


def _elbow_at_distance(world, target_m: float) -> np.ndarray:
    """The synthetic 'distance' move (short arm shoulder 0.3, elbow toward 2.6: hand toward the chassis),
    bisected with the oracle to the elbow angle where the short arm's distance is ``target_m``."""
    m, p, o = world
    base = p.configuration("folded", "folded")
    base[m.q_index("short_arm_shoulder")] = 0.3
    i = m.q_index("short_arm_elbow")
    lo, hi = 0.5, 2.6

    def dist(e):
        q = base.copy()
        q[i] = e
        return o.arm_distances(o.q(names=m.joint_names, positions=list(q)))["short_arm"].distance_m

    assert dist(lo) > target_m > dist(hi)
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if dist(mid) > target_m else (lo, mid)
    q = base.copy()
    q[i] = lo
    return q


def _group_of(m, arm):
    return [m.joint_names[i] for i in m.arm_q_indices[arm]]


def test_clean_run_passes_every_independent_check(tmp_path, world):
    m, p, _ = world
    q0 = p.configuration("folded", "folded")
    q1 = _elbow_at_distance(world, 0.0405)          # ends 0.5 mm above d0
    sps = _ramp(q0, q1, 120)
    rep = check_log(read_log(_write(tmp_path / "ok.mcap", m.joint_names, sps,
                                    groups=[_group_of(m, "short_arm")] * len(sps))))
    assert rep.ok, rep.violations
    assert rep.checked["distance /setpoints"] == 2 * len(sps) == rep.checked["distance /joint_states"]
    assert rep.checked["wall /setpoints"] == 2 * len(sps)
    assert rep.checked["group"] > 0
    assert any("independent oracle" in n for n in rep.notes)


def test_setpoints_below_d0_fail_on_both_topics(tmp_path, world):
    m, p, _ = world
    sps = _ramp(p.configuration("folded", "folded"), _elbow_at_distance(world, 0.039), 120)   # 1 mm below d0
    rep = check_log(read_log(_write(tmp_path / "d.mcap", m.joint_names, sps)))
    subjects = {(v.kind, v.subject) for v in rep.violations}
    assert ("distance", "short_arm (/setpoints)") in subjects
    assert ("distance", "short_arm (/joint_states)") not in subjects   # within the 5 mm measured tolerance
    v = next(v for v in rep.violations if v.subject == "short_arm (/setpoints)")
    assert 0.0389 < v.worst < 0.0391 and "short_arm" in v.detail


def test_measured_below_d0_minus_tolerance_fails_while_setpoints_pass(tmp_path, world):
    m, p, _ = world
    q0 = p.configuration("folded", "folded")
    sps = _ramp(q0, _elbow_at_distance(world, 0.0402), 120)
    meas = _ramp(q0, _elbow_at_distance(world, 0.034), 120)    # the drive overshoots: 6 mm below d0
    rep = check_log(read_log(_write(tmp_path / "m.mcap", m.joint_names, sps, meas)))
    assert {(v.kind, v.subject) for v in rep.violations} == {("distance", "short_arm (/joint_states)")}
    meas_ok = _ramp(q0, _elbow_at_distance(world, 0.036), 120)   # 4 mm below d0: inside the tolerance
    assert check_log(read_log(_write(tmp_path / "m2.mcap", m.joint_names, sps, meas_ok))).ok
    # the tolerance is the logged one
    tight = _write(tmp_path / "m3.mcap", m.joint_names, sps, meas_ok,
                   safety=_safety(measured_distance_tolerance_m=0.002))
    assert {v.subject for v in check_log(read_log(tight)).violations} == {"short_arm (/joint_states)"}


def test_a_pair_already_below_d0_passes_while_it_does_not_get_closer(tmp_path, world):
    m, p, _ = world
    q_low = _elbow_at_distance(world, 0.039)
    hold = [q_low] * 20
    rep = check_log(read_log(_write(tmp_path / "h.mcap", m.joint_names, hold)))
    # the first sample is below d0 (reported once), holding there is not a new violation
    assert [(v.kind, v.subject, v.count) for v in rep.violations] == [("distance", "short_arm (/setpoints)", 1)]
    closer = hold + _ramp(q_low, _elbow_at_distance(world, 0.0385), 20)
    rep = check_log(read_log(_write(tmp_path / "c.mcap", m.joint_names, closer)))
    hits = [v for v in rep.violations if v.subject == "short_arm (/setpoints)"]
    assert len(hits) == 2 and hits[1].start_ns > hits[0].end_ns and 0.0384 < hits[1].worst < 0.0386


def test_walls_on_setpoints_and_measured_states_with_their_own_tolerances(tmp_path, world):
    m, p, o = world
    q = p.configuration("folded", "folded")
    x = o.walled_points(o.q(names=m.joint_names, positions=list(q)))["long_arm_tool"][0]
    walls = _safety()["walls"]
    walls["long_arm"] = {"min_m": [-0.9, -0.65, -0.35], "max_m": [x - 0.001, 0.65, 0.65]}   # tool 1 mm out
    rep = check_log(read_log(_write(tmp_path / "w.mcap", m.joint_names, [q] * 10, safety=_safety(walls=walls))))
    assert {(v.kind, v.subject) for v in rep.violations} == {("wall", "long_arm_tool:x:max (/setpoints)")}
    walls["long_arm"]["max_m"][0] = x + 0.001                                        # setpoints inside
    q_out = q.copy()
    x_out = x
    while x_out < x + 0.007:                                                           # measured 7 mm ahead
        q_out[m.q_index("long_arm_elbow")] -= 0.002
        x_out = o.walled_points(o.q(names=m.joint_names, positions=list(q_out)))["long_arm_tool"][0]
    rep = check_log(read_log(_write(tmp_path / "w2.mcap", m.joint_names, [q] * 10, [q_out] * 10,
                                    safety=_safety(walls=walls))))
    assert {(v.kind, v.subject) for v in rep.violations} == {("wall", "long_arm_tool:x:max (/joint_states)")}


def test_a_measured_sample_with_an_unknown_joint_is_not_placed_at_zero_but_counted_as_unchecked(tmp_path, world):
    """The service logs an unreferenced joint's position as unknown (null: no joint angle before homing). The
    checker cannot place that arm, so it checks no walls or distances on such a sample and says how many it
    left; placed at 0 instead (as before), the four-arm robot's stowed elbow read 140 mm outside its wall."""
    m, p, o = world
    q = p.configuration("folded", "folded")
    x = o.walled_points(o.q(names=m.joint_names, positions=list(q)))["long_arm_tool"][0]
    walls = _safety()["walls"]
    walls["long_arm"] = {"min_m": [-0.9, -0.65, -0.35], "max_m": [x + 0.001, 0.65, 0.65]}   # folded: 1 mm inside
    unknown = q.copy()
    unknown[m.q_index("long_arm_elbow")] = np.nan     # at 0 the folded long arm's tool is far out of that box
    rep = check_log(read_log(_write(tmp_path / "u.mcap", m.joint_names, [q] * 10, [unknown] * 4 + [q] * 6,
                                    safety=_safety(walls=walls))))
    assert rep.ok, rep.violations
    assert rep.checked["wall /joint_states"] == 6 * rep.checked["wall /setpoints"] // 10
    assert any("4 /joint_states sample(s) with a joint position unknown" in n for n in rep.notes), rep.notes


def test_ground_below_ground_d0_fails(tmp_path, world):
    m, p, o = world
    q = p.configuration("folded", "folded")
    g = o.ground_distances(o.q(names=m.joint_names, positions=list(q)))["long_arm"].distance_m
    rep = check_log(read_log(_write(tmp_path / "g.mcap", m.joint_names, [q] * 5,
                                    safety=_safety(ground_d0_m=g + 0.001, d0_m=0.04))))
    assert ("ground", "long_arm (/setpoints)") in {(v.kind, v.subject) for v in rep.violations}


def test_a_joint_outside_the_group_that_moves_fails_and_braking_passes(tmp_path, world):
    m, p, _ = world
    q0 = p.configuration("folded", "folded")
    f = m.q_index("front_flipper")
    grp = _group_of(m, "long_arm")
    sps = [q0.copy() for _ in range(20)]
    for k in range(10, 20):
        sps[k][f] = q0[f] + 1e-4 * (k - 9)          # the flipper creeps (constant speed) outside the group
    rep = check_log(read_log(_write(tmp_path / "grp.mcap", m.joint_names, sps, groups=[grp] * 20)))
    hits = [v for v in rep.violations if v.kind == "group"]
    assert [v.subject for v in hits] == ["front_flipper"] and hits[0].count == 10
    # braking outside the group is allowed: the flipper was the group, then decelerates to rest outside it
    steps = [3e-4, 2e-4, 1e-4, 0.0, 0.0]
    sps2, q = [], q0.copy()
    for s in [1e-4, 2e-4, 3e-4, 4e-4] + steps:
        q = q.copy()
        q[f] += s
        sps2.append(q)
    groups = [grp + ["front_flipper"]] * 4 + [grp] * len(steps)
    assert check_log(read_log(_write(tmp_path / "brake.mcap", m.joint_names, sps2, groups=groups))).ok
    # without a group in the log the check says it was skipped
    rep = check_log(read_log(_write(tmp_path / "nogrp.mcap", m.joint_names, sps)))
    assert rep.ok and any("no group in /setpoints" in n and "skipped" in n for n in rep.notes)


def test_check_distances_are_the_oracles_not_the_supervisors(tmp_path, world):
    """At a configuration where the product's capsule cover is below d0 but the URDF's own cylinders are not,
    the log passes: the checker does not share the supervisor's geometry."""
    m, p, o = world
    q = np.array([0.1738, -0.7201, 0.6621, 1.9394, -0.6349, 0.8267, -1.0541, 0.08, -0.3273, -1.2001, 0.9098,
                  1.6063, 1.2113, -0.0363, -0.0183, 0.0])     # found by a seeded search, see the docstring
    ours = min(m.min_distance(q, a).distance_m for a in ("long_arm", "short_arm"))
    theirs = min(d.distance_m for d in o.arm_distances(o.q(names=m.joint_names, positions=list(q))).values())
    assert ours < 0.035 and theirs > 0.045
    assert check_log(read_log(_write(tmp_path / "cap.mcap", m.joint_names, [q] * 3, safety=_safety(
        walls={}, ground_d0_m=-1.0)))).violations == []
