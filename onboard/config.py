"""Configuration as data: TOML validated once at load into typed, frozen dataclasses.

Each layer owns the dataclass of its own section (``onboard/<layer>/config.py``); this module holds the one
generic loader they all use, so every bad key or value gets the same kind of error, naming the key and the
allowed range, e.g. ``safety.threshold_m = -1.0: must be in [0.001, 0.5]``.

Ranges and choices are declared next to the field with :func:`rng` and :func:`choice`::

    @dataclass(frozen=True)
    class TeleopConfig:
        max_speed_m_s: float = field(default=0.25, metadata=rng(0.0, 2.0))
"""

from __future__ import annotations

import dataclasses
import functools
import math
import tomllib
import types
import typing
from pathlib import Path
from typing import Any, TypeVar

REPO_ROOT = Path(__file__).resolve().parent.parent
MODELS_DIR = REPO_ROOT / "models"
DEFAULT_CONFIG_PATH = MODELS_DIR / "default.toml"

T = TypeVar("T")


class ConfigError(ValueError):
    """A configuration key or value is wrong; the message names the key and what is allowed."""


def rng(lo: float | None = None, hi: float | None = None) -> dict[str, Any]:
    """Field metadata: the value (or every element of a sequence value) must lie in [lo, hi]."""
    return {"range": (lo, hi)}


def choice(*options: str) -> dict[str, Any]:
    """Field metadata: the value must be one of ``options``."""
    return {"choices": tuple(options)}


def read_toml(path: str | Path) -> dict[str, Any]:
    path = Path(path)
    try:
        with path.open("rb") as f:
            return tomllib.load(f)
    except FileNotFoundError as e:
        raise ConfigError(f"configuration file {path} does not exist") from e
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"configuration file {path} is not valid TOML: {e}") from e


@functools.cache
def _default_file() -> dict[str, Any]:
    return read_toml(DEFAULT_CONFIG_PATH)


def default_value(section: str, key: str) -> Any:
    """``[section] key`` of ``models/default.toml``, the project robot's file. The code's defaults for what names
    that robot (its arms, flipper and track joints, its drive table, the arm the operator starts with) are read
    from there, so that no module names them; a key the file lacks is a programming error (KeyError)."""
    value = _default_file()[section][key]
    return tuple(value) if isinstance(value, list) else value


def _check_range(where: str, value: float, meta: dict[str, Any]) -> None:
    lo, hi = meta.get("range", (None, None))
    if isinstance(value, float) and not math.isfinite(value):
        raise ConfigError(f"{where} = {value}: must be a finite number")
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        lo_s = "-inf" if lo is None else f"{lo:g}"
        hi_s = "inf" if hi is None else f"{hi:g}"
        raise ConfigError(f"{where} = {value}: must be in [{lo_s}, {hi_s}]")


def _convert(where: str, tp: Any, value: Any, meta: dict[str, Any]) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: expected a table, got {type(value).__name__}")
        return load_section(tp, value, where)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        non_none = [a for a in args if a is not type(None)]
        return _convert(where, non_none[0], value, meta)
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where} = {value!r}: expected true or false")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where} = {value!r}: expected an integer")
        _check_range(where, value, meta)
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where} = {value!r}: expected a number")
        value = float(value)
        _check_range(where, value, meta)
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where} = {value!r}: expected a string")
        choices = meta.get("choices")
        if choices and value not in choices:
            raise ConfigError(f"{where} = {value!r}: must be one of {', '.join(choices)}")
        return value
    if origin in (tuple, list):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where} = {value!r}: expected a list")
        if origin is tuple and args and args[-1] is not Ellipsis and len(args) != len(value):
            raise ConfigError(f"{where}: expected {len(args)} elements, got {len(value)}")
        elem_types = [args[0]] * len(value) if (not args or args[-1] is Ellipsis) else list(args)
        out = [_convert(f"{where}[{i}]", et, v, meta) for i, (et, v) in enumerate(zip(elem_types, value, strict=True))]
        return tuple(out) if origin is tuple else out
    if origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: expected a table")
        _, vt = args
        return {k: _convert(f"{where}.{k}", vt, v, meta) for k, v in value.items()}
    if tp is Any:
        return value
    raise ConfigError(f"{where}: unsupported field type {tp!r}")  # a programming error, named anyway


def load_section(cls: type[T], data: dict[str, Any] | None, where: str) -> T:
    """Build dataclass ``cls`` from a TOML table; unknown keys, wrong types and out-of-range values raise
    :class:`ConfigError` naming ``where.key``. Missing keys take the dataclass default. The dataclass may
    define ``validate(self)`` for cross-field rules (e.g. ``d0 < threshold``) raising ``ConfigError``."""
    data = dict(data or {})
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {', '.join(unknown)}; known: {', '.join(sorted(fields))}")
    kwargs: dict[str, Any] = {}
    for name, f in fields.items():
        if name in data:
            kwargs[name] = _convert(f"{where}.{name}" if where else name, hints[name], data[name], dict(f.metadata))
    try:
        obj = cls(**kwargs)
    except TypeError as e:
        raise ConfigError(f"{where}: {e}") from e
    validate = getattr(obj, "validate", None)
    if callable(validate):
        validate()
    return obj


def to_dict(obj: Any) -> Any:
    """Dataclass tree -> plain dict (for logging the effective configuration)."""
    if dataclasses.is_dataclass(obj):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, (list, tuple)):
        return [to_dict(v) for v in obj]
    if isinstance(obj, dict):
        return {k: to_dict(v) for k, v in obj.items()}
    return obj


# ---------------------------------------------------------------------------- the service's own sections
@dataclasses.dataclass(frozen=True)
class LoopConfig:
    """The fixed-rate control loop."""

    rate_hz: float = dataclasses.field(default=200.0, metadata=rng(20.0, 1000.0))
    overrun_report_s: float = dataclasses.field(default=5.0, metadata=rng(0.1, 600.0))
    # Python's thread switch interval: how long the loop may wait for the GIL held by another thread
    # (simulator, planner, recorder). CPython's default is 5 ms, a whole tick at 200 Hz.
    gil_switch_interval_s: float = dataclasses.field(default=0.0005, metadata=rng(0.0001, 0.005))
    # --sim: physics rate of the pybullet twin (issue 5: 1 kHz, at least 240 Hz)
    # (500 Hz in the service: the emulated drives and pybullet share the service's Python process and GIL; at
    # 1 kHz they lose steps on a loaded 2-core machine and the joints lag into following-error faults)
    sim_physics_hz: float = dataclasses.field(default=500.0, metadata=rng(240.0, 2000.0))
    # --sim only: the CAN heartbeat consumer times (both ways) at least 0.4 s and the PDO timeout at least 60
    # cycles (sim/rig.py TOLERANT_*), for a twin sharing a virtual machine whose hypervisor takes the CPU away in
    # bursts (26 % steal measured on this project's 2-core machines, whole-process stalls of 100-300 ms, in which
    # the twin's heartbeats and TPDOs stop with everything else); also the SDO and bring-up timeouts. On by
    # default: a plain `onboard run --sim` on such a host failed its start-up on one SDO answer of the twin later
    # than 200 ms. False: the configured times, as on the robot. A robot has no twin and always runs its
    # configured times
    sim_tolerant_timeouts: bool = True
    # --sim only: the in-process twin advances exactly one loop period per tick, however long the tick took (a
    # paced run of the whole system on a host too slow to run its loop in real time: the drives and the physics
    # see the nominal rate, and the CAN master keeps the twin's clock; the operator's heartbeat, the link and the
    # log keep the wall clock). A robot has no twin: without --sim it changes nothing
    sim_lockstep: bool = False


def package_dirs() -> list[Path]:
    """Where ``package://NAME/...`` is looked up, in order: ``models/``, each folder of ``ROS_PACKAGE_PATH``
    (a ROS workspace), and the ``share`` folder of the packages installed in this Python environment (cmeel
    wheels such as ``example-robot-data`` install robot descriptions there)."""
    import os
    import sysconfig

    dirs = [MODELS_DIR]
    dirs += [Path(d) for d in os.environ.get("ROS_PACKAGE_PATH", "").split(os.pathsep) if d]
    dirs.append(Path(sysconfig.get_paths()["purelib"]) / "cmeel.prefix" / "share")
    return dirs


def mesh_package_dirs(urdf_path: str | Path) -> list[str]:
    """The folders Pinocchio looks in for a URDF's ``package://NAME/...`` meshes: the URDF's folder and each
    folder above it (a package's description refers to its own meshes so), then :func:`package_dirs`."""
    here = Path(urdf_path).resolve().parent
    return [str(d) for d in (here, *here.parents)] + [str(d) for d in package_dirs()]


def resolve_package_url(name: str) -> Path:
    """``package://NAME/rest`` -> the first existing ``<dir>/NAME/rest`` of :func:`package_dirs`; a
    :class:`ConfigError` naming every folder looked in when none has it."""
    rest = name[len("package://"):]
    tried = []
    for d in package_dirs():
        p = d / rest
        if p.exists():
            return p
        tried.append(str(d))
    raise ConfigError(f"{name}: not found in {', '.join(tried)} (package folders: models/, ROS_PACKAGE_PATH, "
                      "the installed cmeel packages)")


@dataclasses.dataclass(frozen=True)
class ModelConfig:
    """Where the robot description lives: paths relative to the repository's ``models/``, absolute, or
    ``package://NAME/...`` (a ROS package, see :func:`resolve_package_url`)."""

    urdf: str = "dualarm/dualarm.urdf"
    srdf: str = "dualarm/dualarm.srdf"
    presets: str = "dualarm/presets.toml"

    def path(self, name: str) -> Path:
        if name.startswith("package://"):
            return resolve_package_url(name)
        p = Path(name)
        return p if p.is_absolute() else MODELS_DIR / p


@dataclasses.dataclass(frozen=True)
class RobotConfig:
    """What the SRDF cannot say about the robot (``onboard/model/description.py``): the SRDF groups that are
    teleoperated arms, in order (empty: every group with a chain), the base kind, its flipper and track joints."""

    # defaults: the project robot's ([robot] of models/default.toml)
    arms: tuple[str, ...] = dataclasses.field(default_factory=lambda: default_value("robot", "arms"))
    base: str = dataclasses.field(default="tracked", metadata=choice("tracked", "wheeled", "fixed"))
    flippers: tuple[str, ...] = dataclasses.field(default_factory=lambda: default_value("robot", "flippers"))
    tracks: tuple[str, ...] = dataclasses.field(default_factory=lambda: default_value("robot", "tracks"))
    ground_z_m: float = dataclasses.field(default=0.0, metadata=rng(-10.0, 10.0))  # the ground plane's height in
    # the URDF's root frame (our robot: its root link is on the ground; a robot on a pedestal: minus its height)
    capsules: bool = True   # elongated cylinders collide as capsules (analytic, conservative by a radius per end)
    decompose_meshes: tuple[str, ...] = ()   # links whose concave collision meshes become convex parts (meshes.py)
    mesh_parts: str = ""   # folder (relative to models/) keeping those parts; "": ~/.cache/dualarm-teleop/mesh-parts
    # joints whose gravity load the robot carries outside its drives' torque (its controller's gravity model,
    # a spring), which the URDF does not say: the twin adds their static gravity torque while the drive holds
    gravity_compensated: tuple[str, ...] = ()
