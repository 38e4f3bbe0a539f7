"""``onboard log check`` passes a clean synthetic run and catches every kind of planted violation."""

from __future__ import annotations

import os
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")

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
    assert rep.checked["wall"] > 0 and rep.checked["distance"] > 0 and rep.checked["acceleration"] > 0
    assert log_main(["check", str(path)]) == 0
    assert "OK: no violations" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("plant", "kind", "subject"),
    [
        ("wall", "wall", "long_arm:x:max"),
        ("distance", "distance", "short_arm"),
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
