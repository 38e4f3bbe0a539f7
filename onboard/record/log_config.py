"""The safety limits the log tools check against, read from the logged ``/config`` message and URDF.

Keys read from ``/config`` (``config`` field, TOML sections as nested objects; the service logs the effective
configuration in this shape):

- ``safety.walls.<arm>.min_m`` and ``safety.walls.<arm>.max_m``: ``[x, y, z]`` bounds of the tool frame in the
  arm base frame (paper eq. 2-4: ``a <= x-x0 <= b``, ``c <= y-y0 <= d``, ``e <= z-z0 <= f``). Also accepted:
  ``lower_m``/``upper_m``, or the paper's ``a, b, c, d, e, f``.
- ``safety.threshold_m`` (self-collision threshold, paper 4.3: 0.05 m) and ``safety.d0_m`` (the
fine-adjustment
  distance just below it: the minimum distance must never go below it).
- optional ``safety.max_joint_vel_rad_s`` and ``safety.max_joint_accel_rad_s2``: a number for every joint or a
  table joint -> number. Velocities default to the URDF ``<limit velocity>``; without accelerations the
  acceleration check is skipped (and says so).

Joint position and velocity limits come from the URDF on ``/robot_description`` (the one the run used).
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from typing import Any


@dataclass(frozen=True)
class JointLimit:
    lower: float  # rad or m; -inf for continuous joints
    upper: float
    velocity: float  # rad/s or m/s


@dataclass
class SafetyLimits:
    walls: dict[str, tuple[tuple[float, float, float], tuple[float, float, float]]] = field(
        default_factory=dict
    )
    threshold_m: float | None = None
    d0_m: float | None = None
    joint_limits: dict[str, JointLimit] = field(default_factory=dict)
    max_accel: dict[str, float] = field(default_factory=dict)
    quick_stop_accel_scale: float = 1.0  # ticks logged with quick_stop: the emergency brake's limit
    notes: list[str] = field(default_factory=list)


def urdf_joint_limits(urdf_text: str) -> dict[str, JointLimit]:
    """Position and velocity limits of every moving joint of a URDF (continuous joints: unbounded
    position)."""
    root = ET.fromstring(urdf_text)
    out = {}
    for j in root.findall("joint"):
        kind = j.get("type")
        if kind in ("fixed", "floating", "planar"):
            continue
        lim = j.find("limit")
        vel = float(lim.get("velocity", "inf")) if lim is not None else math.inf
        if kind == "continuous" or lim is None:
            out[j.get("name")] = JointLimit(-math.inf, math.inf, vel)
        else:
            out[j.get("name")] = JointLimit(float(lim.get("lower", "0")), float(lim.get("upper", "0")), vel)
    return out


def _xyz(v: Any, where: str) -> tuple[float, float, float]:
    if not isinstance(v, (list, tuple)) or len(v) != 3 or not all(isinstance(x, (int, float)) for x in v):
        raise ValueError(f"{where} = {v!r}: expected [x, y, z] in metres")
    return (float(v[0]), float(v[1]), float(v[2]))


def _wall(arm: str, w: Any) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    where = f"safety.walls.{arm}"
    if not isinstance(w, dict):
        raise ValueError(f"{where}: expected a table with min_m and max_m")
    for lo_key, hi_key in (("min_m", "max_m"), ("lower_m", "upper_m"), ("min", "max")):
        if lo_key in w and hi_key in w:
            lo, hi = _xyz(w[lo_key], f"{where}.{lo_key}"), _xyz(w[hi_key], f"{where}.{hi_key}")
            break
    else:
        if all(k in w for k in "abcdef"):
            lo = (float(w["a"]), float(w["c"]), float(w["e"]))
            hi = (float(w["b"]), float(w["d"]), float(w["f"]))
        else:
            raise ValueError(f"{where}: has keys {sorted(w)}; expected min_m and max_m ([x, y, z])")
    if any(a > b for a, b in zip(lo, hi, strict=True)):
        raise ValueError(f"{where}: min {lo} is above max {hi}")
    return lo, hi


def _per_joint(v: Any, joints: list[str], where: str) -> dict[str, float]:
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        return {j: float(v) for j in joints}
    if isinstance(v, dict):
        return {str(k): float(x) for k, x in v.items()}
    raise ValueError(f"{where} = {v!r}: expected a number or a table joint -> number")


def safety_limits(config: dict[str, Any] | None, urdf_text: str | None) -> SafetyLimits:
    """Everything the checks need; what is missing is listed in ``notes`` (the check that needs it
    is skipped)."""
    lim = SafetyLimits()
    if urdf_text:
        lim.joint_limits = urdf_joint_limits(urdf_text)
    else:
        lim.notes.append("no /robot_description in the log: joint limits not checked")
    safety = (config or {}).get("safety") if isinstance(config, dict) else None
    if not isinstance(safety, dict):
        lim.notes.append(
            "no safety section in the logged /config: walls, distance and acceleration not checked"
        )
        return lim
    walls = safety.get("walls")
    if isinstance(walls, dict):
        for arm, w in walls.items():
            try:
                lim.walls[arm] = _wall(arm, w)
            except ValueError as e:
                lim.notes.append(f"walls of {arm} not checked: {e}")
    else:
        lim.notes.append("no safety.walls in the logged /config: walls not checked")
    for key in ("threshold_m", "d0_m"):
        v = safety.get(key)
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            setattr(lim, key, float(v))
    if lim.d0_m is None:
        lim.notes.append("no safety.d0_m in the logged /config: minimum distance not checked")
    qs = safety.get("quick_stop_accel_scale")
    if isinstance(qs, (int, float)) and not isinstance(qs, bool) and qs >= 1.0:
        lim.quick_stop_accel_scale = float(qs)
    joints = list(lim.joint_limits)
    try:
        if "max_joint_vel_rad_s" in safety:
            for j, v in _per_joint(
                safety["max_joint_vel_rad_s"], joints, "safety.max_joint_vel_rad_s"
            ).items():
                old = lim.joint_limits.get(j)
                if old is not None:
                    lim.joint_limits[j] = JointLimit(old.lower, old.upper, min(old.velocity, v))
        if "max_joint_accel_rad_s2" in safety:
            lim.max_accel = _per_joint(
                safety["max_joint_accel_rad_s2"], joints, "safety.max_joint_accel_rad_s2"
            )
    except ValueError as e:
        lim.notes.append(f"joint velocity/acceleration limits not read: {e}")
    if not lim.max_accel:
        lim.notes.append("no safety.max_joint_accel_rad_s2 in the logged /config: accelerations not checked")
    return lim
