"""Typed parameter store behind the MAVLink parameter protocol (https://mavlink.io/en/services/parameter.html).

Every layer registers its tunable settings here; the link serves them to ground stations (PARAM_REQUEST_LIST /
READ / SET -> PARAM_VALUE) and the control loop picks up accepted changes *between ticks* with
:meth:`ParamStore.take_changes`. Registering a parameter::

    store.register("WALL_L_XMIN", -0.2, minimum=-3.0, maximum=3.0, description="long arm wall x min, m")
    store.register("SC_THRESH", 0.05, minimum=0.01, maximum=0.5)
    store.register("SC_D0", 0.045, minimum=0.0, maximum=0.5)
    store.add_check(("SC_D0", "SC_THRESH"),
                    lambda v: None if v["SC_D0"] < v["SC_THRESH"] else "SC_D0 must be below SC_THRESH")

Rules (what a ground station sees):
- names are 1..16 characters of ``A-Z 0-9 _`` (the PARAM_VALUE ``param_id`` is char[16]);
- ``ptype=int`` parameters are whole numbers (exactly representable as float below 2**24); on the wire every
  parameter travels as REAL32 (``onboard/link/param_protocol.py``: stock MAVSDK reads integer types bytewise,
  MAVProxy and QGC C-cast, REAL32 means the same to all); a non-integral value for an int parameter is refused
  as the wrong type;
- a value outside [minimum, maximum], a NaN/inf, a failing per-parameter ``validator(value) -> reason | None``
  or a failing cross-check ``check(proposed_values) -> reason | None`` refuses the change; the old value
  stays;
- accepted changes are persisted atomically (JSON written to a temp file, fsync, ``os.replace``) so a crash
  never leaves a half-written file; persisted values are re-applied (and validated again) at registration.
"""

from __future__ import annotations

import json
import math
import os
import re
import tempfile
import threading
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

Value = int | float
Validator = Callable[[Value], str | None]
CrossCheck = Callable[[Mapping[str, Value]], str | None]

NAME_RE = re.compile(r"^[A-Z0-9_]{1,16}$")


class ParamRegistrationError(ValueError):
    """A layer tried to register a bad parameter (bad name, duplicate, default outside its own range)."""


class UnknownParamError(KeyError):
    """No parameter of that name (or index) is registered."""


@dataclass(frozen=True)
class ParamSpec:
    name: str
    default: Value
    ptype: type = float                 # int or float
    minimum: float | None = None
    maximum: float | None = None
    description: str = ""
    validator: Validator | None = None

    def check(self, value: object) -> tuple[Value | None, str]:
        """(normalised value, "") if acceptable, else (None, reason)."""
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return None, f"{self.name}: expected a number, got {type(value).__name__}"
        if not math.isfinite(value):
            return None, f"{self.name}: {value} is not a finite number"
        if self.ptype is int:
            if float(value) != math.floor(value):
                return None, f"{self.name} is an integer parameter; {value:g} is not an integer"
            value = int(value)
        else:
            value = float(value)
        too_low = self.minimum is not None and value < self.minimum
        if too_low or (self.maximum is not None and value > self.maximum):
            return None, f"{self.name}={value:g} out of range [{self.minimum:g}, {self.maximum:g}]"
        if self.validator is not None:
            reason = self.validator(value)
            if reason:
                return None, f"{self.name}: {reason}"
        return value, ""


@dataclass(frozen=True)
class ParamSetResult:
    accepted: bool
    value: Value            # the value now in force (the old one when refused)
    reason: str = ""        # why it was refused


@dataclass
class ParamCounters:
    accepted: int = 0
    refused: int = 0
    persisted_ignored: int = 0      # values in the file that failed validation at registration
    persist_errors: int = 0


@dataclass
class _Check:
    names: tuple[str, ...]
    fn: CrossCheck


@dataclass
class ParamStore:
    """Thread-safe: the link thread sets, the control loop takes changes, anyone reads."""

    path: Path | None = None
    counters: ParamCounters = field(default_factory=ParamCounters)

    def __post_init__(self) -> None:
        self._lock = threading.RLock()
        self._specs: dict[str, ParamSpec] = {}
        self._values: dict[str, Value] = {}
        self._changes: dict[str, Value] = {}
        self._checks: list[_Check] = []
        self._persisted: dict[str, object] = {}
        self._set_here: set[str] = set()   # accepted by set() in this run: persisted with the file's own
        self.last_load_error = ""
        if self.path is not None:
            self.path = Path(self.path)
            self._persisted = self._read_file(self.path)

    # --- registration (by the layers, before the loop starts) ---
    def register(self, name: str, default: Value, *, ptype: type | None = None,
                 minimum: float | None = None, maximum: float | None = None, description: str = "",
                 validator: Validator | None = None) -> ParamSpec:
        if ptype is None:
            ptype = int if isinstance(default, int) and not isinstance(default, bool) else float
        if ptype not in (int, float):
            raise ParamRegistrationError(f"parameter {name!r}: ptype must be int or float")
        if not isinstance(name, str) or not NAME_RE.match(name):
            raise ParamRegistrationError(f"parameter name {name!r}: use 1..16 characters of A-Z, 0-9, _")
        spec = ParamSpec(name, ptype(default), ptype, minimum, maximum, description, validator)
        ok, reason = spec.check(default)
        if ok is None:
            raise ParamRegistrationError(f"default of {reason}")
        with self._lock:
            if name in self._specs:
                raise ParamRegistrationError(f"parameter {name!r} is already registered")
            self._specs[name] = spec
            self._values[name] = ok
            if name in self._persisted:
                value, reason = spec.check(self._persisted[name])
                if value is None:
                    self.counters.persisted_ignored += 1
                    self.last_load_error = f"persisted {reason}; default kept"
                else:
                    self._values[name] = value
        return spec

    def add_check(self, names: Iterable[str], fn: CrossCheck) -> None:
        """Cross-check run on the proposed values whenever one of ``names`` is set."""
        names = tuple(names)
        with self._lock:
            for n in names:
                if n not in self._specs:
                    raise ParamRegistrationError(f"cross-check on unknown parameter {n!r}; register it first")
            self._checks.append(_Check(names, fn))
            reason = fn(dict(self._values))
            if reason:  # persisted values may together violate the rule: fall back to the defaults
                for n in names:
                    self._values[n] = self._specs[n].default
                self.counters.persisted_ignored += 1
                self.last_load_error = f"persisted values failed cross-check ({reason}); defaults kept"
                reason = fn(dict(self._values))
                if reason:
                    raise ParamRegistrationError(f"defaults of {', '.join(names)} fail their check: {reason}")

    # --- reading ---
    def names(self) -> list[str]:
        with self._lock:
            return list(self._specs)

    def spec(self, name: str) -> ParamSpec:
        try:
            return self._specs[name]
        except KeyError:
            raise UnknownParamError(name) from None

    def index(self, name: str) -> int:
        with self._lock:
            try:
                return list(self._specs).index(name)
            except ValueError:
                raise UnknownParamError(name) from None

    def name_at(self, index: int) -> str:
        with self._lock:
            names = list(self._specs)
            if not 0 <= index < len(names):
                raise UnknownParamError(index)
            return names[index]

    def get(self, name: str) -> Value:
        with self._lock:
            try:
                return self._values[name]
            except KeyError:
                raise UnknownParamError(name) from None

    def values(self) -> dict[str, Value]:
        with self._lock:
            return dict(self._values)

    def __len__(self) -> int:
        return len(self._specs)

    # --- writing (by the link thread) ---
    def set(self, name: str, value: object) -> ParamSetResult:
        with self._lock:
            if name not in self._specs:
                self.counters.refused += 1
                return ParamSetResult(False, math.nan, f"unknown parameter {name!r}")
            spec = self._specs[name]
            new, reason = spec.check(value)
            if new is None:
                self.counters.refused += 1
                return ParamSetResult(False, self._values[name], reason)
            proposed = dict(self._values)
            proposed[name] = new
            for check in self._checks:
                if name in check.names:
                    reason = check.fn(proposed)
                    if reason:
                        self.counters.refused += 1
                        return ParamSetResult(False, self._values[name], reason)
            self._values[name] = new
            self._changes[name] = new
            self._set_here.add(name)
            self.counters.accepted += 1
            self._persist()
            return ParamSetResult(True, new)

    def take_changes(self) -> dict[str, Value]:
        """Accepted changes since the last call (name -> new value); call between control ticks."""
        with self._lock:
            changes, self._changes = self._changes, {}
            return changes

    # --- persistence ---
    def _read_file(self, path: Path) -> dict[str, object]:
        """The persisted values; a file that cannot be read as a JSON object is kept under a new name
        (``<name>.corrupt-<n>``) and reported in ``last_load_error``, never silently overwritten."""
        try:
            data = json.loads(path.read_text())
        except FileNotFoundError:
            return {}
        except (OSError, ValueError) as e:
            data, why = None, f"{type(e).__name__}: {e}"
        else:
            why = "" if isinstance(data, dict) else f"not a JSON object but {type(data).__name__}"
        if why:
            n = 0
            while path.with_name(f"{path.name}.corrupt-{n}").exists():
                n += 1
            keep = path.with_name(f"{path.name}.corrupt-{n}")
            try:
                os.replace(path, keep)
                self.last_load_error = f"parameter file {path} unreadable ({why}); kept as {keep}, defaults used"
            except OSError as e:
                self.last_load_error = f"parameter file {path} unreadable ({why}) and not renamed ({e})"
            self.counters.persisted_ignored += 1
            return {}
        return data

    def persisted_overrides(self) -> dict[str, tuple[Value, Value]]:
        """Registered parameters whose value comes from the file and differs from the registered default (the
        configuration's): name -> (value in force, default)."""
        with self._lock:
            return {n: (self._values[n], spec.default) for n, spec in self._specs.items()
                    if n in self._persisted and self._values[n] != spec.default}

    def _persist(self) -> None:
        """The file keeps what an operator set (in this run, or in an earlier one: the file's own entries),
        never the defaults: a value the configuration changes later takes effect unless an operator set it
        (a file of every value froze the configuration of its first PARAM_SET: a wall box edited in the
        robot's TOML stayed where it had been)."""
        if self.path is None:
            return
        data = dict(self._persisted)
        data.update({n: self._values[n] for n in self._set_here})
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(dir=self.path.parent, prefix=self.path.name, suffix=".tmp")
            with os.fdopen(fd, "w") as f:
                json.dump(data, f, indent=1, sort_keys=True)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, self.path)
        except OSError:
            self.counters.persist_errors += 1
