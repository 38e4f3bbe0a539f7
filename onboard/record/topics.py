"""Builders of every recorder message: the service calls these so every writer produces the same shapes.

Each returns a fresh plain ``dict`` matching :mod:`onboard.record.schemas` (floats, ints, strings,
lists), ready
for :meth:`Recorder.write`. Times are ``stamp_ns`` (Unix epoch nanoseconds, ``time.time_ns()``); the builders
turn them into Foxglove ``{sec, nsec}``. Nothing here does I/O or keeps state.
"""

from __future__ import annotations

import base64
import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np

from onboard.record.schemas import LOG_LEVELS, SIGNING_RESULTS

TOPIC_MAVLINK_IN = "/mavlink/in"
TOPIC_MAVLINK_OUT = "/mavlink/out"
TOPIC_OPERATOR_INPUT = "/operator/input"
TOPIC_SUPERVISOR_STATUS = "/supervisor/status"
TOPIC_SETPOINTS = "/setpoints"
TOPIC_JOINT_STATES = "/joint_states"
TOPIC_TF = "/tf"
TOPIC_ROBOT_DESCRIPTION = "/robot_description"
TOPIC_PLANNER = "/planner"
TOPIC_EVENTS = "/events"
TOPIC_PARAMS = "/params"
TOPIC_CONFIG = "/config"
TOPIC_RECORDER_STATS = "/recorder/stats"


def can_topic(bus: str, direction: str) -> str:
    """``/can/<bus>/rx`` or ``/can/<bus>/tx``."""
    if direction not in ("rx", "tx"):
        raise ValueError(f"CAN direction {direction!r}: use 'rx' or 'tx'")
    return f"/can/{bus}/{direction}"


def stamp(stamp_ns: int) -> dict[str, int]:
    """Unix nanoseconds -> Foxglove time ``{sec, nsec}``."""
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    return {"sec": sec, "nsec": nsec}


def stamp_to_ns(t: Mapping[str, int]) -> int:
    return int(t["sec"]) * 1_000_000_000 + int(t["nsec"])


def _f(x: Any) -> float | None:
    """A finite float, or None (JSON has no NaN/inf; a non-finite value is recorded as null)."""
    v = float(x)
    return v if math.isfinite(v) else None


def _floats(xs: Iterable[Any]) -> list[float | None]:
    return [_f(x) for x in xs]


# ---------------------------------------------------------------- MAVLink
def mavlink_packet(
    stamp_ns: int,
    raw: bytes,
    msg_id: int,
    msg_name: str,
    sysid: int,
    compid: int,
    seq: int,
    fields: Mapping[str, Any],
    signing: str,
    peer: str = "",
) -> dict[str, Any]:
    """One packet for ``/mavlink/in`` or ``/mavlink/out``. ``signing`` is one of
    ``unsigned``, ``valid``, ``invalid``, ``not_checked`` (MAVLink 2 message signing, mavlink.io/en/guide/
    message_signing.html)."""
    if signing not in SIGNING_RESULTS:
        raise ValueError(f"signing result {signing!r}: use one of {', '.join(SIGNING_RESULTS)}")
    return {
        "timestamp": stamp(stamp_ns),
        "msg_id": int(msg_id),
        "msg_name": str(msg_name),
        "sysid": int(sysid),
        "compid": int(compid),
        "seq": int(seq),
        "length": len(raw),
        "raw_b64": base64.b64encode(bytes(raw)).decode("ascii"),
        "fields": {k: _jsonable(v) for k, v in fields.items() if k != "mavpackettype"},
        "signing": signing,
        "peer": peer,
    }


def mavlink_packet_from_message(stamp_ns: int, msg: Any, signing: str, peer: str = "") -> dict[str, Any]:
    """Same, from a pymavlink ``MAVLink_message`` (uses get_msgbuf, get_msgId, get_type, get_srcSystem,
    get_srcComponent, get_seq, to_dict)."""
    return mavlink_packet(
        stamp_ns,
        bytes(msg.get_msgbuf()),
        msg.get_msgId(),
        msg.get_type(),
        msg.get_srcSystem(),
        msg.get_srcComponent(),
        msg.get_seq(),
        msg.to_dict(),
        signing,
        peer,
    )


def _jsonable(v: Any) -> Any:
    if isinstance(v, (bytes, bytearray)):
        return base64.b64encode(bytes(v)).decode("ascii")
    if isinstance(v, float):
        return _f(v)
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, np.generic):
        return _jsonable(v.item())
    return v


# ---------------------------------------------------------------- operator and supervisor
def operator_input(stamp_ns: int, inp: Any) -> dict[str, Any]:
    """From an ``onboard.teleop.operator_input.OperatorInput``."""
    return {
        "timestamp": stamp(stamp_ns),
        "stamp_s": float(inp.stamp_s),
        "source_sysid": int(inp.source_sysid),
        "x": float(inp.x),
        "y": float(inp.y),
        "z": float(inp.z),
        "r": float(inp.r),
        "held": sorted(inp.held),
        "pressed": sorted(inp.pressed),
        "invalid_axes": sorted(inp.invalid_axes),
        "seq": int(inp.seq),
    }


def wall_contact(arm: str, axis: str, side: str) -> dict[str, str]:
    """One active wall: ``axis`` in x/y/z of the arm base frame, ``side`` min or max (paper eq. 2-4)."""
    if axis not in ("x", "y", "z") or side not in ("min", "max"):
        raise ValueError(f"wall contact {axis}/{side}: axis is x, y or z and side is min or max")
    return {"arm": arm, "axis": axis, "side": side}


def supervisor_status(
    stamp_ns: int,
    tick: int,
    active_codes: Iterable[str],
    min_distance_m: float | None,
    pair: Sequence[str] | None,
    wall_contacts: Iterable[Mapping[str, str]],
    collision_state: int,
    condition_number: float | None = None,
    arms: Mapping[str, Mapping[str, Any]] | None = None,
    **extra: Any,
) -> dict[str, Any]:
    """The supervisor's status for this tick. ``arms`` maps an arm to ``{min_distance_m, pair,
    collision_state}``; ``extra`` adds fields such as ``mode``, ``armed``, ``estop`` (plain JSON values)."""
    out: dict[str, Any] = {
        "timestamp": stamp(stamp_ns),
        "tick": int(tick),
        "active_codes": list(active_codes),
        "min_distance_m": None if min_distance_m is None else _f(min_distance_m),
        "pair": None if pair is None else [str(p) for p in pair],
        "wall_contacts": [dict(w) for w in wall_contacts],
        "collision_state": int(collision_state),
        "condition_number": None if condition_number is None else _f(condition_number),
    }
    if arms is not None:
        out["arms"] = {
            a: {
                "min_distance_m": None if v.get("min_distance_m") is None else _f(v["min_distance_m"]),
                "pair": None if v.get("pair") is None else [str(p) for p in v["pair"]],
                **({"collision_state": int(v["collision_state"])} if "collision_state" in v else {}),
            }
            for a, v in arms.items()
        }
    out.update({k: _jsonable(v) for k, v in extra.items()})
    return out


def setpoints(
    stamp_ns: int,
    tick: int,
    period_s: float,
    joint_names: Sequence[str],
    positions: Sequence[float],
    track_names: Sequence[str] = (),
    track_velocities: Sequence[float] = (),
    source: str = "",
) -> dict[str, Any]:
    """Position setpoints (rad, m) of the CSP joints and velocity setpoints (rad/s) of the CSV tracks."""
    if len(joint_names) != len(positions) or len(track_names) != len(track_velocities):
        raise ValueError(
            f"setpoints: {len(joint_names)} joint names for {len(positions)} positions, "
            f"{len(track_names)} track names for {len(track_velocities)} velocities"
        )
    return {
        "timestamp": stamp(stamp_ns),
        "tick": int(tick),
        "period_s": float(period_s),
        "joint_names": list(joint_names),
        "positions": _floats(positions),
        "track_names": list(track_names),
        "track_velocities": _floats(track_velocities),
        "source": source,
    }


def joint_states(
    stamp_ns: int,
    names: Sequence[str],
    positions: Sequence[float],
    velocities: Sequence[float] | None = None,
    efforts: Sequence[float] | None = None,
) -> dict[str, Any]:
    """``foxglove.JointStates``: measured positions (rad, m), velocities, efforts (N m, N) per joint."""
    joints = []
    for i, n in enumerate(names):
        j: dict[str, Any] = {"name": n, "position": _f(positions[i])}
        if velocities is not None:
            j["velocity"] = _f(velocities[i])
        if efforts is not None:
            j["effort"] = _f(efforts[i])
        joints.append(j)
    return {"timestamp": stamp(stamp_ns), "joints": joints}


# ---------------------------------------------------------------- transforms
def quaternion_xyzw(rotation: Any) -> tuple[float, float, float, float]:
    """Unit quaternion (x, y, z, w) of a 3x3 rotation matrix (Shepperd's method, w >= 0)."""
    m = np.asarray(rotation, dtype=float)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        w, x, y, z = 0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        w, x, y, z = (m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        w, x, y, z = (m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        w, x, y, z = (m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if w < 0:
        n = -n
    return (x / n, y / n, z / n, w / n)


def _pose_parts(pose: Any) -> tuple[Sequence[float], tuple[float, float, float, float]]:
    """(translation, quaternion xyzw) of a pin.SE3-like object (``.translation``, ``.rotation``), a 4x4
    homogeneous matrix, or a ``(xyz, quat_xyzw)`` pair."""
    if hasattr(pose, "translation") and hasattr(pose, "rotation"):
        return np.asarray(pose.translation, dtype=float), quaternion_xyzw(pose.rotation)
    if isinstance(pose, tuple) and len(pose) == 2:
        xyz, q = pose
        return np.asarray(xyz, dtype=float), tuple(float(v) for v in q)  # type: ignore[return-value]
    m = np.asarray(pose, dtype=float)
    if m.shape != (4, 4):
        raise ValueError(f"pose of shape {m.shape}: give a pin.SE3, a 4x4 matrix or (xyz, quat_xyzw)")
    return m[:3, 3], quaternion_xyzw(m[:3, :3])


def frame_transforms(
    stamp_ns: int, link_poses: Mapping[str, Any], parent_frame: str
) -> dict[str, Any]:
    """``foxglove.FrameTransforms`` with one transform ``parent_frame -> link`` per link pose given in
    ``parent_frame`` coordinates (the model's root link, ``RobotModel.root_link``; the frame itself is skipped).
    With the URDF on ``/robot_description`` this is what Foxglove's 3D panel needs to draw the robot moving."""
    t = stamp(stamp_ns)
    out = []
    for name, pose in link_poses.items():
        if name == parent_frame:
            continue
        xyz, (qx, qy, qz, qw) = _pose_parts(pose)
        out.append(
            {
                "timestamp": t,
                "parent_frame_id": parent_frame,
                "child_frame_id": name,
                "translation": {"x": float(xyz[0]), "y": float(xyz[1]), "z": float(xyz[2])},
                "rotation": {"x": qx, "y": qy, "z": qz, "w": qw},
            }
        )
    return {"transforms": out}


# ---------------------------------------------------------------- the rest
def robot_description(urdf_text: str, srdf_text: str = "") -> dict[str, Any]:
    return {"data": urdf_text, "srdf": srdf_text}


def can_frame(
    stamp_ns: int,
    bus: str,
    arbitration_id: int,
    data: bytes,
    is_extended_id: bool = False,
    is_remote_frame: bool = False,
    is_error_frame: bool = False,
    description: str = "",
    dlc: int | None = None,
) -> dict[str, Any]:
    return {
        "timestamp": stamp(stamp_ns),
        "bus": bus,
        "arbitration_id": int(arbitration_id),
        "is_extended_id": bool(is_extended_id),
        "is_remote_frame": bool(is_remote_frame),
        "is_error_frame": bool(is_error_frame),
        "dlc": len(data) if dlc is None else int(dlc),
        "data_hex": bytes(data).hex(),
        "description": description,
    }


def can_frame_from_message(stamp_ns: int, bus: str, msg: Any, description: str = "") -> dict[str, Any]:
    """From a python-can ``can.Message``."""
    return can_frame(
        stamp_ns,
        bus,
        msg.arbitration_id,
        bytes(msg.data),
        msg.is_extended_id,
        msg.is_remote_frame,
        msg.is_error_frame,
        description,
        msg.dlc,
    )


def planner_event(stamp_ns: int, request_id: int, kind: str, **fields: Any) -> dict[str, Any]:
    """``kind`` is request, result, path or cancel; ``fields`` e.g. goal, success, message, planning_time_s,
    path_duration_s, joint_names, waypoints (list of lists of rad)."""
    if kind not in ("request", "result", "path", "cancel"):
        raise ValueError(f"planner event kind {kind!r}: use request, result, path or cancel")
    out = {"timestamp": stamp(stamp_ns), "request_id": int(request_id), "kind": kind}
    for k, v in fields.items():
        out[k] = np.asarray(v, dtype=float).tolist() if k == "waypoints" else _jsonable(v)
    return out


def log_event(
    stamp_ns: int, level: str | int, message: str, name: str = "onboard", file: str = "", line: int = 0
) -> dict[str, Any]:
    """``foxglove.Log`` for ``/events``; ``level`` DEBUG, INFO, WARNING, ERROR, FATAL (or 0..5)."""
    lv = LOG_LEVELS.get(level.upper()) if isinstance(level, str) else int(level)
    if lv is None or lv not in LOG_LEVELS.values():
        raise ValueError(f"log level {level!r}: use one of {', '.join(LOG_LEVELS)}")
    return {
        "timestamp": stamp(stamp_ns),
        "level": lv,
        "message": str(message),
        "name": name,
        "file": file,
        "line": int(line),
    }


def params(
    stamp_ns: int, values: Mapping[str, float | int | str], changed: Iterable[str] = ()
) -> dict[str, Any]:
    return {
        "timestamp": stamp(stamp_ns),
        "values": {k: _jsonable(v) for k, v in values.items()},
        "changed": list(changed),
    }


def config_message(stamp_ns: int, config: Mapping[str, Any], source: str = "") -> dict[str, Any]:
    """The effective configuration, TOML sections as nested objects. The log tools read (see
    ``onboard.record.log_config``): ``safety.walls.<arm>.min_m`` / ``max_m`` ([x, y, z] in the arm base
    frame), ``safety.threshold_m``, ``safety.d0_m`` and optionally ``safety.max_joint_accel_rad_s2`` (a number
    or a table joint -> number) and ``safety.max_joint_vel_rad_s`` (same)."""
    return {"timestamp": stamp(stamp_ns), "config": _jsonable_tree(config), "source": source}


def _jsonable_tree(v: Any) -> Any:
    if isinstance(v, Mapping):
        return {str(k): _jsonable_tree(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable_tree(x) for x in v]
    return _jsonable(v)
