"""The demo's scenario (the paper's experiments), end to end and asserted step by step: ``onboard run --sim``
and the ground station as separate processes over UDP, the drives emulated on the virtual CAN bus, the MCAP
log checked by ``onboard log check``."""

from __future__ import annotations

import pytest

from onboard.demo import run_demo, scenario

pytestmark = [pytest.mark.serial, pytest.mark.timeout(1200)]  # paced to the host: up to 6x 120 s


def test_the_demo_scenario_behaves_as_expected_at_every_step(tmp_path, capsys):
    code = run_demo(tmp_path, quiet=False)
    out = capsys.readouterr().out
    summary = (tmp_path / "summary.txt").read_text()
    failed = [line for line in summary.splitlines() if " FAIL " in line]
    assert not failed, "steps that did not behave as expected:\n" + "\n".join(failed)
    for step in scenario():
        assert step.name in summary
    assert "OK: no violations" in out, "onboard log check found violations"
    assert code == 0
    for f in ("demo.mcap", "demo_plot.png", "demo_hud.png", "demo_hud_wall.png", "groundstation.json"):
        assert (tmp_path / f).stat().st_size > 0, f
