"""Parameters that cannot break the loop (issue 11 item 6): a PARAM_SET is checked against the whole
configuration it makes; a corrupt parameter file is kept and reported; persisted values reach the supervisor."""

from __future__ import annotations

import json

import pytest

from onboard.link.params import ParamStore
from onboard.service.config import load_config
from onboard.service.service_params import PARAMS, apply_changes, configuration_problem, register_service_params


def store(path=None) -> tuple[ParamStore, object]:
    cfg = load_config()
    s = ParamStore(path=path)
    register_service_params(s, cfg)
    return s, cfg


def test_a_value_in_its_own_range_that_breaks_a_cross_rule_is_refused_and_the_old_one_kept():
    s, cfg = store()
    # 0.2 m is inside SAF_THRESH_M's own range but above collision_watch_m (0.1 m)
    r = s.set("SAF_THRESH_M", 0.2)
    assert not r.accepted and "collision_watch_m" in r.reason and s.get("SAF_THRESH_M") == 0.05
    assert configuration_problem(cfg, {"SAF_THRESH_M": 0.2})
    assert not s.take_changes()


def test_every_parameter_set_to_a_valid_value_yields_a_configuration_that_loads():
    s, cfg = store()
    for name in PARAMS:
        spec = s.spec(name)
        v = s.get(name)
        hi = spec.maximum if spec.maximum is not None else v + 1.0
        r = s.set(name, v + 0.1 * (hi - v))
        if r.accepted:
            apply_changes(cfg, s.values()).safety.validate()
        else:
            assert r.reason, f"{name} refused without a reason"
        s.set(name, v)


def test_a_corrupt_parameter_file_is_kept_under_a_new_name_and_reported(tmp_path):
    path = tmp_path / "params.json"
    path.write_text("{not json")
    s, _ = store(path)
    assert s.get("SAF_THRESH_M") == 0.05
    kept = tmp_path / "params.json.corrupt-0"
    assert kept.read_text() == "{not json" and "kept as" in s.last_load_error
    assert s.set("SAF_THRESH_M", 0.06).accepted           # persisting again does not touch the kept file
    assert kept.read_text() == "{not json" and json.loads(path.read_text())["SAF_THRESH_M"] == 0.06


def test_persisted_values_are_part_of_the_configuration(tmp_path):
    path = tmp_path / "params.json"
    path.write_text(json.dumps({"SAF_THRESH_M": 0.07, "SAF_D0_M": 0.06}))
    s, cfg = store(path)
    new = apply_changes(cfg, {k: v for k, v in s.values().items() if k in PARAMS})
    assert new.safety.threshold_m == 0.07 and new.safety.d0_m == 0.06


def test_another_robots_wall_boxes_are_parameters_by_arm_number_and_reach_its_supervisor():
    """A description with its own arms (Baxter): each arm's box is WALL_<n>_* (n its DUALARM_ARM number) on
    ``safety.arm_walls.<arm>``; our WALL_L_* / WALL_S_* do not exist there; a box turned inside out is refused,
    a valid change makes a configuration whose walls the supervisor builds."""
    from onboard.config import REPO_ROOT
    from onboard.model.robot_model import RobotModel
    from onboard.safety.supervisor import Supervisor

    cfg = load_config(REPO_ROOT / "models/baxter/robot.toml")
    s = ParamStore()
    register_service_params(s, cfg)
    walls = sorted(n for n in s.names() if n.startswith("WALL_"))
    assert walls == sorted(f"WALL_{n}_{a}{b}" for n in (0, 1) for a in "XYZ" for b in ("MIN", "MAX"))
    assert s.get("WALL_1_YMIN") == -1.2 and s.get("WALL_0_XMAX") == 1.35   # models/baxter/robot.toml
    r = s.set("WALL_1_ZMIN", 0.9)
    assert not r.accepted and "WALL_1_ZMAX" in r.reason and s.get("WALL_1_ZMIN") == -0.9
    assert s.set("WALL_0_XMAX", 0.5).accepted
    new = apply_changes(cfg, s.take_changes())
    assert new.safety.wall_box("left_arm")[1] == (0.5, 1.2, 0.8)
    assert new.safety.wall_box("right_arm") == cfg.safety.wall_box("right_arm")
    sup = Supervisor(RobotModel.from_config(cfg), new.safety, 0.005)
    assert sup.walls.upper["left_arm"][0] == 0.5


@pytest.mark.serial
@pytest.mark.timeout(120)
def test_a_persisted_value_that_overrides_the_configuration_is_named_at_start_and_in_force(tmp_path):
    """The real service started with a parameter file an operator left (the wall the demo moved): the value is
    in force in the supervisor, and the start-up event names it with the configuration's value, as a WARNING
    (it was an INFO "persisted parameters applied", naming nothing: an engineer who edited the wall box in the
    robot's TOML could not tell why it had no effect)."""
    from onboard.record.reader import read_log
    from tests.service_harness import ServiceRun

    (tmp_path / "params.json").write_text(json.dumps({"WALL_L_XMAX": 1.2}))
    run = ServiceRun(tmp_path)
    try:
        assert run.svc.supervisor.cfg.long_arm_wall_upper_m[0] == pytest.approx(1.2)
    finally:
        assert run.stop() == 0
    warnings = [m["message"] for _, m in read_log(run.log_path).topic("/events") if m["level"] == 3]
    assert any("override the configuration" in w and "WALL_L_XMAX = 1.2 (configuration 1.5)" in w
               for w in warnings), warnings
