"""The benchmarks run for any valid description (issue 15 item 5): ``./run bench --config FILE [names]`` runs
every benchmark that takes a robot's configuration on that robot and writes its figures beside ours, names
the ones it cannot run, and refuses a missing file. Figures are not judged here (bench/ measures them); what is
judged is that each block ran on the configured robot: its arms, its pair counts, finite medians."""

from __future__ import annotations

import json
import math

import pytest

from onboard.config import REPO_ROOT

QUADARM = str(REPO_ROOT / "models" / "quadarm" / "robot.toml")


def _finite_medians(d: dict) -> list[str]:
    return [k for k, v in d.items() if isinstance(v, dict) and "median_us" in v and math.isfinite(v["median_us"])]


def test_the_harness_writes_another_robots_figures_beside_ours_and_refuses_what_it_cannot_run(tmp_path, monkeypatch,
                                                                                              capsys):
    import bench.__main__ as harness

    monkeypatch.setattr(harness, "OUT", tmp_path / "results.json")
    assert harness.main(["--config", str(tmp_path / "missing.toml")]) == 2
    assert harness.main(["--config", QUADARM, "can"]) == 2            # the CAN master's figures are ours only
    assert "measures our robot only" in capsys.readouterr().err
    assert harness.main(["--config", QUADARM, "robot"]) == 0
    assert not (tmp_path / "results.json").exists()                   # ours untouched
    res = json.loads((tmp_path / "results-quadarm.json").read_text())
    assert res["_meta"]["config"] == QUADARM
    other = res["robot"]["other"]
    assert set(other["watched_pairs"]) == {"front_arm", "left_arm", "rear_arm", "right_arm"}
    assert set(_finite_medians(other)) == {"fk", "closest_all_arms", "tick_free", "tick_contact",
                                           "measure_coherence_off", "measure_coherence_on"}
    assert other["exact_calls_coherence_on"] <= other["exact_calls_coherence_off"]


def test_the_model_and_tick_benchmarks_measure_the_configured_robot(capsys):
    from bench import bench_model, bench_tick

    res = bench_model.main(n=30, config=QUADARM)
    assert set(res["pairs_per_arm"]) == {"front_arm", "left_arm", "rear_arm", "right_arm"}
    assert "fk_min_distance_front_arm_vs_robot" in res
    assert any(k.startswith("valid:compiled kernel") for k in res["validity"])
    assert not any("361dfbc" in k for k in res["validity"])          # no A/B: the old code knew only ours
    tick = bench_tick.main(n=30, config=QUADARM)
    assert {"tick_free_motion", "tick_in_contact", "collision_measure_python"} <= set(_finite_medians(tick))
    assert "one full tick on quadarm" in capsys.readouterr().out


@pytest.mark.timeout(300)
def test_the_planner_benchmark_plans_the_configured_robots_presets_and_reached_states(capsys):
    from bench import bench_planner

    res = bench_planner.main(4, 4, 0, config=QUADARM)
    out = capsys.readouterr().out
    assert "planner on quadarm" in out
    assert res["thresholds_only"]["n_queries"] == 4 and res["thresholds_only"]["dense_recheck_failures"] == 0
    assert res["walls_reachable"]["n_queries"] == 4 and res["walls_reachable"]["dense_recheck_failures"] == 0
    assert res["walls_reachable"]["success_rate"] == 1.0
    assert "thresholds_only_baseline" in res and not res["thresholds_only_baseline"]
