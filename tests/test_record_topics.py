"""Every recorder topic round-trips through a real MCAP file and matches its JSON Schema."""

from __future__ import annotations

import os
import time
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")

import numpy as np
import pinocchio as pin
import pytest

from onboard.model.robot_model import SRDF_PATH, URDF_PATH
from onboard.record import topics as T
from onboard.record.reader import read_log
from onboard.record.recorder import Recorder
from onboard.record.replay_model import ReplayModel
from onboard.record.schemas import TOPICS, topic_spec
from onboard.record.synthetic import _Mavlink
from onboard.teleop.operator_input import OperatorInput

_TYPES = {"object": dict, "array": list, "string": str, "boolean": bool, "null": type(None)}


def conforms(value, schema, where="$") -> list[str]:
    """Minimal JSON Schema validation (type, required, properties, items, enum, additionalProperties
    schemas, minimum/maximum) -- enough to prove the builders and schemas agree (jsonschema is not
    installed)."""
    errs = []
    types = schema.get("type")
    if types is not None:
        types = [types] if isinstance(types, str) else types
        ok = False
        for t in types:
            if t == "number":
                ok |= isinstance(value, (int, float)) and not isinstance(value, bool)
            elif t == "integer":
                ok |= isinstance(value, int) and not isinstance(value, bool)
            else:
                ok |= isinstance(value, _TYPES[t])
        if not ok:
            return [f"{where}: {value!r} is not {types}"]
    if "enum" in schema and value not in schema["enum"]:
        errs.append(f"{where}: {value!r} not in {schema['enum']}")
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        if "minimum" in schema and value < schema["minimum"]:
            errs.append(f"{where}: {value} < {schema['minimum']}")
        if "maximum" in schema and value > schema["maximum"]:
            errs.append(f"{where}: {value} > {schema['maximum']}")
    if isinstance(value, dict):
        for r in schema.get("required", []):
            if r not in value:
                errs.append(f"{where}: missing {r}")
        props = schema.get("properties", {})
        for k, v in value.items():
            if k in props:
                errs += conforms(v, props[k], f"{where}.{k}")
            elif isinstance(schema.get("additionalProperties"), dict):
                errs += conforms(v, schema["additionalProperties"], f"{where}.{k}")
    if isinstance(value, list) and "items" in schema:
        for i, v in enumerate(value):
            errs += conforms(v, schema["items"], f"{where}[{i}]")
    return errs


def _schema_is_well_formed(schema, where="$") -> list[str]:
    errs = []
    allowed = {"object", "array", "string", "number", "integer", "boolean", "null"}
    t = schema.get("type")
    for tt in [t] if isinstance(t, str) else (t or []):
        if tt not in allowed:
            errs.append(f"{where}: bad type {tt}")
    for r in schema.get("required", []):
        if r not in schema.get("properties", {}):
            errs.append(f"{where}: required {r} not in properties")
    for k, sub in schema.get("properties", {}).items():
        errs += _schema_is_well_formed(sub, f"{where}.{k}")
    if isinstance(schema.get("items"), dict):
        errs += _schema_is_well_formed(schema["items"], f"{where}[]")
    return errs


@pytest.fixture(scope="module")
def model() -> ReplayModel:
    return ReplayModel(URDF_PATH.read_text(), SRDF_PATH.read_text() if SRDF_PATH.exists() else "")


def one_of_each(model: ReplayModel) -> dict[str, dict]:
    t = time.time_ns()
    names = model.joint_names
    q = np.linspace(-0.3, 0.3, len(names))
    mav = _Mavlink()
    import can

    return {
        "/mavlink/in": T.mavlink_packet_from_message(t, mav.manual_control(0.3), "valid", "10.0.0.2:14550"),
        "/mavlink/out": T.mavlink_packet_from_message(t, mav.heartbeat(), "unsigned"),
        "/operator/input": T.operator_input(
            t,
            OperatorInput(
                stamp_s=1.5, x=0.5, held=frozenset({"deadman"}), pressed=frozenset({"estop"}), seq=3
            ),
        ),
        "/supervisor/status": T.supervisor_status(
            t,
            7,
            ["WALL_CONTACT"],
            0.061,
            ("a", "b"),
            [T.wall_contact("long_arm", "x", "max")],
            1,
            14.2,
            arms={"long_arm": {"min_distance_m": 0.061, "pair": ("a", "b")}},
            mode="cartesian",
            armed=True,
            estop=False,
        ),
        "/setpoints": T.setpoints(
            t, 7, 0.005, names, q, ("left_track", "right_track"), (0.1, -0.1), "teleop"
        ),
        "/joint_states": T.joint_states(t, names, q, np.zeros(len(names)), np.ones(len(names))),
        "/tf": T.frame_transforms(t, model.link_poses(q), model.root_link),
        "/robot_description": T.robot_description(URDF_PATH.read_text(), "<robot/>"),
        "/can/arm/rx": T.can_frame_from_message(
            t,
            "arm",
            can.Message(arbitration_id=0x183, data=bytes(range(8)), is_extended_id=False),
            "TPDO1 node 3",
        ),
        "/can/base/tx": T.can_frame(t, "base", 0x80, b""),
        "/planner": T.planner_event(
            t,
            4,
            "path",
            joint_names=list(names[:2]),
            waypoints=[[0, 1], [1, 2]],
            success=True,
            planning_time_s=0.12,
        ),
        "/events": T.log_event(t, "ERROR", "CAN node 12 missed 3 heartbeats", name="motors"),
        "/params": T.params(t, {"SAFE_D0_M": 0.04, "BTN1_FN": "deadman"}, ["SAFE_D0_M"]),
        "/config": T.config_message(
            t, {"safety": {"d0_m": 0.04, "walls": {"long_arm": {"min_m": (0, 0, 0)}}}}
        ),
    }


def test_every_topic_round_trips_through_an_mcap_file_unchanged(tmp_path: Path, model: ReplayModel) -> None:
    msgs = one_of_each(model)
    assert set(TOPICS) - {"/recorder/stats"} <= set(msgs), "a topic has no round-trip case"
    with Recorder(tmp_path / "rt.mcap") as rec:
        for topic, m in msgs.items():
            assert rec.write(topic, m, 1_000 + len(topic))
    log = read_log(tmp_path / "rt.mcap")
    assert log.complete and not log.bad_messages
    for topic, m in msgs.items():
        [(t, back)] = log.topic(topic)
        assert t == 1_000 + len(topic)
        assert back == __import__("json").loads(__import__("json").dumps(m)), topic
        assert log.schema_names[topic] == topic_spec(topic).schema_name


def test_every_message_conforms_to_its_json_schema_and_schemas_are_well_formed(model: ReplayModel) -> None:
    for topic, m in one_of_each(model).items():
        schema = topic_spec(topic).schema
        assert _schema_is_well_formed(schema) == [], topic
        assert conforms(m, schema) == [], topic
    assert conforms({"timestamp": {"sec": 1}, "joints": []}, topic_spec("/joint_states").schema) != []


def test_foxglove_topics_use_the_well_known_schema_names() -> None:
    assert topic_spec("/tf").schema_name == "foxglove.FrameTransforms"
    assert topic_spec("/events").schema_name == "foxglove.Log"
    assert topic_spec("/joint_states").schema_name == "foxglove.JointStates"
    assert topic_spec("/can/vcan0/tx") is not None and topic_spec("/can/x/y") is None


def test_logged_urdf_loads_in_pinocchio_and_tf_covers_every_link(tmp_path: Path, model: ReplayModel) -> None:
    msgs = one_of_each(model)
    with Recorder(tmp_path / "d.mcap") as rec:
        rec.write("/robot_description", msgs["/robot_description"])
    urdf_file = tmp_path / "logged.urdf"
    urdf_file.write_text(read_log(tmp_path / "d.mcap").last("/robot_description")["data"])
    m, collision, visual = pin.buildModelsFromUrdf(str(urdf_file))
    assert m.nq > 0 and collision.ngeoms > 0 and visual.ngeoms > 0
    links = {f.name for f in m.frames if f.type == pin.FrameType.BODY} - {"base_link", "universe"}
    children = {tr["child_frame_id"] for tr in msgs["/tf"]["transforms"]}
    assert children == links
    for tr in msgs["/tf"]["transforms"]:
        r = tr["rotation"]
        assert abs(r["x"] ** 2 + r["y"] ** 2 + r["z"] ** 2 + r["w"] ** 2 - 1) < 1e-9


def test_tf_quaternions_reproduce_pinocchio_link_rotations(model: ReplayModel) -> None:
    q = np.linspace(-1.0, 1.0, len(model.joint_names))
    poses = model.link_poses(q)
    msg = T.frame_transforms(0, poses, model.root_link)
    for tr in msg["transforms"]:
        r = tr["rotation"]
        quat = pin.Quaternion(r["w"], r["x"], r["y"], r["z"])
        assert np.allclose(quat.toRotationMatrix(), poses[tr["child_frame_id"]].rotation, atol=1e-9)


def test_non_finite_numbers_are_recorded_as_null_not_invalid_json() -> None:
    m = T.supervisor_status(0, 1, [], float("nan"), None, [], 0, float("inf"))
    assert m["min_distance_m"] is None and m["condition_number"] is None
