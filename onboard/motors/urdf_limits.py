"""Joint limits from the URDF, for the drives' own backstops (0x607D software position limits, 0x6072 max
torque, 0x6080 max motor speed). Read with the standard library so that the motor layer needs no model."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

from onboard.config import MODELS_DIR, default_value

DEFAULT_URDF = MODELS_DIR / default_value("model", "urdf")   # the project robot's (models/default.toml)


@dataclass(frozen=True)
class UrdfLimit:
    lower: float  # -inf for continuous joints
    upper: float
    velocity: float  # rad/s, m/s
    effort: float  # N m, N
    continuous: bool


def urdf_limits(path: str | Path = DEFAULT_URDF) -> dict[str, UrdfLimit]:
    out: dict[str, UrdfLimit] = {}
    for j in ET.parse(path).getroot().findall("joint"):
        kind = j.get("type", "")
        if kind not in ("revolute", "prismatic", "continuous"):
            continue
        attrs = dict(lim.attrib) if (lim := j.find("limit")) is not None else {}

        def get(k: str, d: float, attrs: dict[str, str] = attrs) -> float:
            return float(attrs.get(k, d))

        cont = kind == "continuous"
        out[j.get("name", "")] = UrdfLimit(
            -math.inf if cont else get("lower", 0.0),
            math.inf if cont else get("upper", 0.0),
            get("velocity", 0.0),
            get("effort", 0.0),
            cont,
        )
    return out
