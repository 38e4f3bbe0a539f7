"""Named arm configurations from ``models/dualarm/presets.toml`` and the SRDF's ``<group_state>`` entries (paper 4.4:
folded for driving, extended for ground work), validated against the model at load: right joint count, within
limits."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from onboard.config import MODELS_DIR, ConfigError, default_value, read_toml
from onboard.model.robot_model import RobotModel

PRESETS_PATH = MODELS_DIR / default_value("model", "presets")   # the project robot's (models/default.toml)
DIALECT_PRESETS = ("folded", "extended")   # the dialect's preset numbers 0 and 1 by name (DUALARM_PRESET)


class UnknownPresetError(KeyError):
    """A preset name that ``models/dualarm/presets.toml`` does not define for that arm."""


class Presets:
    def __init__(self, model: RobotModel, path: Path = PRESETS_PATH) -> None:
        """The presets of ``path`` (TOML, one table per arm) and the SRDF's ``<group_state>`` entries of the
        model's description; a name defined in both is refused. ``path`` may be missing when the SRDF has them."""
        data = read_toml(path) if Path(path).exists() or not model.description.presets else {}
        self.model = model
        self.path = Path(path)
        self.by_arm: dict[str, dict[str, np.ndarray]] = {}
        for arm in model.arms:
            joints = model.description.arm(arm).joints
            table = data.get(arm, {})
            if not isinstance(table, dict):
                raise ConfigError(f"{path}: [{arm}] must be a table of presets")
            srdf = model.description.presets.get(arm, {})
            twice = sorted(set(table) & set(srdf))
            if twice:
                raise ConfigError(f"{arm} preset(s) {', '.join(twice)} defined both in {Path(path).name} and as "
                                  "SRDF group_state")
            entries = [(f"{Path(path).name}: {arm}.{n}", n, v) for n, v in table.items()]
            entries += [(f"SRDF group_state {n} of {arm}", n, list(v)) for n, v in srdf.items()]
            if not entries:
                raise ConfigError(f"{path}: [{arm}] has no presets (and the SRDF no group_state for {arm})")
            idx = model.arm_q_indices[arm]
            self.by_arm[arm] = {}
            for where, name, values in entries:
                if not isinstance(values, list) or len(values) != len(joints):
                    raise ConfigError(f"{where}: expected {len(joints)} joint values")
                v = np.array(values, dtype=float)
                lo, hi = model.lower[idx], model.upper[idx]
                bad = np.nonzero((v < lo) | (v > hi))[0]
                if bad.size:
                    j = bad[0]
                    raise ConfigError(f"{where}: {joints[j]} = {v[j]} outside [{lo[j]:.3f}, {hi[j]:.3f}]")
                self.by_arm[arm][name] = v
        # the gripper joints' open value ([gripper] open); None: each joint's lower limit (the jaw closes as the
        # value grows, as on ours)
        open_m = data.get("gripper", {}).get("open")
        self.gripper_open_m: float | None = None if open_m is None else float(open_m)

    def names(self, arm: str) -> list[str]:
        return sorted(self.by_arm[arm])

    def in_order(self, arm: str) -> list[str]:
        """``arm``'s presets in the order the files give them (the TOML's, then the SRDF's): the first is where
        the service starts, the first two are the dialect's presets 0 and 1."""
        return list(self.by_arm[arm])

    def start(self, arm: str) -> str:
        """Where ``arm`` starts (the service, the twin): its "folded" preset, else the first it has."""
        return "folded" if "folded" in self.by_arm[arm] else self.in_order(arm)[0]

    def for_button(self, arm: str, name: str) -> str | None:
        """The preset a button named for the dialect's presets (``folded``, ``extended``: 0 and 1) selects on
        ``arm``: that name if the arm has it, else the arm's preset of the same number (its files' order, what
        DUALARM_ROBOT_INFO lists), None if it has fewer. One answer for the teleop's joint-mode buttons and the
        planned switch's."""
        own = self.in_order(arm)
        if name in own:
            return name
        number = DIALECT_PRESETS.index(name) if name in DIALECT_PRESETS else None
        return own[number] if number is not None and number < len(own) else None

    def get(self, arm: str, name: str) -> np.ndarray:
        """The preset's values for ``arm``'s joints."""
        try:
            return self.by_arm[arm][name].copy()
        except KeyError:
            known = ", ".join(self.names(arm)) if arm in self.by_arm else ""
            raise UnknownPresetError(f"no preset {name!r} for {arm}; known: {known}") from None

    def apply(self, q: np.ndarray, arm: str, name: str) -> np.ndarray:
        """``q`` with ``arm``'s joints set to the preset (other joints unchanged)."""
        out = np.array(q, dtype=float)
        out[self.model.arm_q_indices[arm]] = self.get(arm, name)
        return out

    def configuration(self, *names: str, base: np.ndarray | None = None) -> np.ndarray:
        """``base`` (default: neutral) with the description's arms, in their order, in the presets ``names``
        (one name per arm, fewer: the rest unchanged); grippers and other joints as in ``base``."""
        if len(names) > len(self.model.arms):
            raise ValueError(f"{len(names)} preset names for the arms {', '.join(self.model.arms)}")
        q = self.model.neutral() if base is None else np.array(base, dtype=float)
        for arm, name in zip(self.model.arms[: len(names)], names, strict=True):
            q = self.apply(q, arm, name)
        return q

    def full_configuration(self, names: dict[str, str], base: np.ndarray | None = None,
                           open_grippers: bool = True) -> np.ndarray:
        """``base`` (default: neutral) with each arm of ``names`` in its preset and, with ``open_grippers``,
        every arm's gripper open (``[gripper] open``, within the gripper joint's limits); any number of arms;
        mimic joints follow."""
        q = self.model.neutral() if base is None else np.array(base, dtype=float)
        for arm, name in names.items():
            q = self.apply(q, arm, name)
        for a in self.model.description.arms if open_grippers else ():
            if a.gripper_joint is not None:
                i = self.model.q_index(a.gripper_joint)
                q[i] = self.gripper_open(i)
        return self.model.apply_mimic(q)

    def gripper_open(self, i: int) -> float:
        """The open value of the gripper joint at q index ``i``: ``[gripper] open`` within its limits, or its
        lower limit when the file gives none."""
        lo, hi = self.model.lower[i], self.model.upper[i]
        return lo if self.gripper_open_m is None else min(max(self.gripper_open_m, lo), hi)
