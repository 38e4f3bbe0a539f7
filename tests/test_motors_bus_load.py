"""Bus-load budget: worst-case frame length with bit stuffing, per-bus load, refusal above 70 %."""

from __future__ import annotations

import dataclasses

import pytest
from hypothesis import given
from hypothesis import strategies as st

from onboard.config import ConfigError, load_section
from onboard.motors.bus_load import BusLoadExceeded, bus_loads, exact_frame_bits, worst_case_frame_bits
from onboard.motors.config import MotorsConfig
from onboard.motors.master import DriveMaster


def test_worst_case_8_byte_frame_is_135_bits_so_1_mbit_carries_about_7400_per_second():
    assert worst_case_frame_bits(8) == 135
    assert worst_case_frame_bits(0) == 55
    assert int(1_000_000 / worst_case_frame_bits(8)) == 7407


def test_exact_length_of_an_all_zero_frame_counts_its_stuff_bits():
    # 34 + 64 stuffed-region bits + 13 fixed = 111 without stuffing; long zero runs force stuff bits
    bits = exact_frame_bits(0x000, bytes(8))
    assert 111 < bits <= 135


@given(st.integers(0, 0x7FF), st.binary(min_size=0, max_size=8))
def test_exact_frame_length_never_exceeds_the_worst_case(cob, data):
    bits = exact_frame_bits(cob, data)
    assert 47 + 8 * len(data) <= bits <= worst_case_frame_bits(len(data))


def test_default_configuration_is_within_budget_with_stated_numbers():
    loads = bus_loads(MotorsConfig())
    assert loads["arm_long"].frames_per_s == pytest.approx(200 + 7 * 400 + 8 * 20)
    assert loads["arm_short_base"].frames_per_s == pytest.approx(200 + 11 * 400 + 12 * 20)
    assert loads["arm_short_base"].load == pytest.approx(0.5766, abs=1e-4)
    assert all(ld.load < 0.70 for ld in loads.values())


def test_over_full_bus_is_refused_with_the_numbers():
    cfg = MotorsConfig()
    slow = dataclasses.replace(
        cfg,
        buses={
            **cfg.buses,
            "arm_short_base": dataclasses.replace(cfg.buses["arm_short_base"], bitrate=500_000),
        },
    )
    with pytest.raises(BusLoadExceeded, match=r"arm_short_base: 4840 frames/s.* = 115\.3 %.*budget of 70 %"):
        DriveMaster(slow.with_channels("overfull"))


def test_over_full_toml_section_is_refused_at_load():
    with pytest.raises(BusLoadExceeded, match="arm_long"):
        load_section(MotorsConfig, {"cycle_hz": 1000.0}, "motors")


def test_budget_above_70_percent_cannot_be_configured():
    with pytest.raises(ConfigError, match=r"motors.max_bus_load = 0.9: must be in \[0.05, 0.7\]"):
        load_section(MotorsConfig, {"max_bus_load": 0.9}, "motors")
