"""The service tells the supervisor how old each measured joint position is (``OnboardService._age_measured``):
ticks since its drive's last TPDO, from the master's per-drive ``fresh`` flags, in model order; drives that are
not model joints (tracks) have no say (measured.py moves the following-error window back by the age)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from onboard.service.app import OnboardService


def _service(master_idx: list[int], nq: int) -> OnboardService:
    svc = OnboardService.__new__(OnboardService)      # the method alone: no buses, no loop
    svc._master_idx = np.array(master_idx)
    svc._csp = svc._master_idx >= 0
    svc.measured_age_ticks = np.zeros(nq)
    return svc


def test_a_drive_without_a_new_tpdo_ages_one_tick_per_cycle_and_a_fresh_one_is_zero_again():
    svc = _service([2, 0, -1, 1], nq=3)                # master order: model joints 2, 0, a track, 1
    seq = [
        [True, True, True, True],
        [False, True, False, True],
        [False, False, False, True],
        [False, False, True, True],
        [True, False, True, False],
    ]
    expected = [
        [0, 0, 0],
        [0, 0, 1],
        [1, 0, 2],
        [2, 0, 3],
        [3, 1, 0],
    ]
    for fresh, want in zip(seq, expected, strict=True):
        svc._age_measured(SimpleNamespace(fresh=np.array(fresh)))
        assert svc.measured_age_ticks.tolist() == want


def test_feedback_of_another_length_leaves_the_ages_alone():
    svc = _service([0, 1], nq=2)
    svc._age_measured(SimpleNamespace(fresh=np.array([False, False])))
    svc._age_measured(SimpleNamespace(fresh=np.array([True])))
    assert svc.measured_age_ticks.tolist() == [1, 1]
