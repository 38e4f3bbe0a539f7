"""Configuration is validated at load: bad keys and values are refused, naming the key and the range."""

from __future__ import annotations

import dataclasses

import pytest

from onboard.config import DEFAULT_CONFIG_PATH, ConfigError, LoopConfig, load_section, read_toml, rng


@dataclasses.dataclass(frozen=True)
class _Demo:
    speed_m_s: float = dataclasses.field(default=0.25, metadata=rng(0.0, 2.0))
    box: tuple[float, float] = (0.0, 1.0)
    name: str = "x"

    def validate(self) -> None:
        if self.box[0] > self.box[1]:
            raise ConfigError(f"demo.box: min {self.box[0]} > max {self.box[1]}")


def test_defaults_apply_for_missing_keys():
    assert load_section(_Demo, {}, "demo") == _Demo()


def test_unknown_key_is_named_with_the_known_ones():
    with pytest.raises(ConfigError, match=r"demo: unknown key\(s\) sped; known: box, name, speed_m_s"):
        load_section(_Demo, {"sped": 1.0}, "demo")


def test_out_of_range_value_names_key_and_range():
    with pytest.raises(ConfigError, match=r"demo.speed_m_s = 5.0: must be in \[0, 2\]"):
        load_section(_Demo, {"speed_m_s": 5.0}, "demo")


def test_wrong_type_is_refused():
    with pytest.raises(ConfigError, match="demo.speed_m_s = 'fast': expected a number"):
        load_section(_Demo, {"speed_m_s": "fast"}, "demo")
    with pytest.raises(ConfigError, match="demo.box: expected 2 elements"):
        load_section(_Demo, {"box": [1.0]}, "demo")


def test_cross_field_rule_runs_after_load():
    with pytest.raises(ConfigError, match="min 2.0 > max 1.0"):
        load_section(_Demo, {"box": [2.0, 1.0]}, "demo")


def test_nan_is_refused():
    with pytest.raises(ConfigError, match="must be a finite number"):
        load_section(_Demo, {"speed_m_s": float("nan")}, "demo")


def test_default_toml_loads():
    data = read_toml(DEFAULT_CONFIG_PATH)
    assert load_section(LoopConfig, data["loop"], "loop").rate_hz == 200.0


def test_every_sections_code_defaults_are_default_toml():
    """models/default.toml says "the code's defaults are these values": each section's dataclass built with no
    keys equals the section as the file gives it (the project robot's names, its drive table and its walls
    included: the code reads those from the file, every other default is written in both)."""
    from onboard.service.config import SECTIONS

    data = read_toml(DEFAULT_CONFIG_PATH)
    for name, cls in SECTIONS.items():
        assert load_section(cls, data.get(name), name) == cls(), name


def test_broken_toml_is_a_config_error(tmp_path):
    p = tmp_path / "x.toml"
    p.write_text("[loop\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        read_toml(p)
