"""Teleop and safety settings as MAVLink parameters (the standard parameter protocol, via ``onboard.link``).

Each parameter maps to one configuration key; ranges come from the key's ``rng()`` metadata, so the parameter
protocol refuses exactly what the configuration loader refuses. Cross-field rules (``d0 < threshold``, wall
``min < max``) are parameter cross-checks. Accepted changes are applied between ticks with
:func:`apply_changes`, which re-validates the whole section.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from onboard.config import ConfigError, load_section, to_dict
from onboard.link.params import ParamStore
from onboard.safety.config import OWN_ARMS

# name (<= 16 chars) -> (section, key, index into a vector key or None)
PARAMS: dict[str, tuple[str, str, int | None]] = {
    "SAF_STALE_S": ("safety", "stale_input_s", None),
    "SAF_LINKLOST_S": ("safety", "link_lost_s", None),
    "SAF_THRESH_M": ("safety", "threshold_m", None),
    "SAF_D0_M": ("safety", "d0_m", None),
    "SAF_GND_THR_M": ("safety", "ground_threshold_m", None),
    "SAF_GND_D0_M": ("safety", "ground_d0_m", None),
    "SAF_JMARGIN": ("safety", "joint_margin_rad", None),
    "SAF_VSCALE": ("safety", "velocity_scale", None),
    "TEL_SPEED_M_S": ("teleop", "max_tool_speed_m_s", None),
    "TEL_YAW_RATE": ("teleop", "max_tool_yaw_rate_rad_s", None),
    "TEL_DEADBAND": ("teleop", "deadband", None),
    "TEL_BASE_SPD": ("teleop", "max_base_speed_m_s", None),
    "TEL_TURN_RATE": ("teleop", "max_turn_rate_rad_s", None),
    "TEL_JOINT_TOL": ("teleop", "joint_tolerance_rad", None),
}
_BASE = dict(PARAMS)   # the parameters every robot has
OWN_WALL_TAGS = {a: a[0].upper() for a in OWN_ARMS}   # our robot's wall parameters: WALL_L_XMIN, WALL_S_XMIN, ...
for _arm, _tag in OWN_WALL_TAGS.items():
    for _i, _axis in enumerate("XYZ"):
        PARAMS[f"WALL_{_tag}_{_axis}MIN"] = ("safety", f"{_arm}_wall_lower_m", _i)
        PARAMS[f"WALL_{_tag}_{_axis}MAX"] = ("safety", f"{_arm}_wall_upper_m", _i)


def params_for(cfg: Any) -> dict[str, tuple[str, str, int | None]]:
    """The parameters of ``cfg``'s robot: ours (:data:`PARAMS`), or for another description the common ones
    and each arm's wall box as ``WALL_<n>_XMIN`` ... ``WALL_<n>_ZMAX``, ``n`` the arm's index in
    ``[robot].arms`` (its DUALARM_ARM number), on the key ``safety.arm_walls.<arm>.lower_m / upper_m``."""
    arms = tuple(cfg.robot.arms)
    if set(arms) <= set(OWN_WALL_TAGS):
        return PARAMS
    out = dict(_BASE)
    for n, arm in enumerate(arms):
        for i, axis in enumerate("XYZ"):
            out[f"WALL_{n}_{axis}MIN"] = ("safety", f"arm_walls.{arm}.lower_m", i)
            out[f"WALL_{n}_{axis}MAX"] = ("safety", f"arm_walls.{arm}.upper_m", i)
    return out


def _wall_pairs(table: dict[str, tuple[str, str, int | None]]) -> list[tuple[str, str]]:
    return [(name, name[:-3] + "MAX") for name in table if name.startswith("WALL_") and name.endswith("MIN")]


def _value(section: Any, key: str) -> Any:
    """``key`` of a section; a dotted key reaches into a table of sections (``arm_walls.<arm>.lower_m``)."""
    head, _, rest = key.partition(".")
    value = getattr(section, head)
    while rest:
        name, _, rest = rest.partition(".")
        value = value[name] if isinstance(value, dict) else getattr(value, name)
    return value


def _range(section: Any, key: str) -> tuple[float | None, float | None]:
    """The ``rng()`` range of ``key`` (of the innermost dataclass a dotted key reaches)."""
    parts = key.split(".")
    owner = section
    for name in parts[:-1]:
        owner = owner[name] if isinstance(owner, dict) else getattr(owner, name)
    return _field(owner, parts[-1]).metadata.get("range", (None, None))


def _field(cfg_section: Any, key: str) -> dataclasses.Field:
    return {f.name: f for f in dataclasses.fields(cfg_section)}[key]


def register_service_params(store: ParamStore, cfg: Any) -> None:
    table = params_for(cfg)
    for name, (section, key, idx) in table.items():
        sec = getattr(cfg, section)
        value = _value(sec, key) if idx is None else _value(sec, key)[idx]
        lo, hi = _range(sec, key)
        store.register(name, float(value), ptype=float, minimum=lo, maximum=hi,
                       description=f"{section}.{key}" + ("" if idx is None else f"[{idx}]"))

    def pair(a: str, b: str, what: str):
        def check(v: dict) -> str:
            return "" if v[a] < v[b] else f"{what}: {a} = {v[a]:g} must be below {b} = {v[b]:g}"
        return check

    store.add_check(["SAF_D0_M", "SAF_THRESH_M"], pair("SAF_D0_M", "SAF_THRESH_M", "d0 >= threshold"))
    store.add_check(["SAF_GND_D0_M", "SAF_GND_THR_M"],
                    pair("SAF_GND_D0_M", "SAF_GND_THR_M", "ground d0 >= ground threshold"))
    for lo, hi in _wall_pairs(table):
        store.add_check([lo, hi], pair(lo, hi, "wall min > max"))
    # every rule of the whole configuration (e.g. the thresholds below collision_watch_m), on the proposed
    # values: a PARAM_SET is accepted only if the configuration it makes loads like a file would
    store.add_check(list(table), lambda values: configuration_problem(cfg, values))


def configuration_problem(cfg: Any, values: dict[str, float]) -> str:
    """"" if ``cfg`` with the parameter ``values`` applied is a valid configuration, else why not."""
    try:
        table = params_for(cfg)
        new = apply_changes(cfg, {k: v for k, v in values.items() if k in table})
        new.safety.validate()
    except ConfigError as e:
        return str(e)
    return ""


def apply_changes(cfg: Any, changes: dict[str, float]) -> Any:
    """A new configuration with the parameter changes applied (validated like a file); raises ConfigError."""
    sections: dict[str, dict[str, Any]] = {}
    table = params_for(cfg)
    for name, value in changes.items():
        if name not in table:
            continue  # button functions etc. belong to the link
        section, key, idx = table[name]
        d = sections.setdefault(section, to_dict(getattr(cfg, section)))
        *path, last = key.split(".")
        for part in path:   # a dotted key: the table of sections it names (arm_walls.<arm>)
            d = d[part]
        if idx is None:
            d[last] = value
        else:
            vec = list(d[last])
            vec[idx] = value
            d[last] = vec
    out = cfg
    for section, d in sections.items():
        cls = type(getattr(cfg, section))
        out = dataclasses.replace(out, **{section: load_section(cls, d, section)})
    return out
