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


def test_a_mimic_joint_is_measured_where_its_lead_is_measured():
    """Baxter's second finger has no drive: the measured configuration the supervisor judges puts it where the
    lead finger's reading puts it, not at its setpoint (``OnboardService._measured_q``)."""
    from tests.robots import load_robot

    m, _ = load_robot("baxter")
    followers = {i for i, *_ in m.mimic_indices}
    driven = [i for i in range(m.nq) if i not in followers]
    svc = _service(driven, nq=m.nq)
    svc.model = m
    rng = np.random.default_rng(5)
    positions = np.array([rng.uniform(m.lower[i], m.upper[i]) for i in driven])
    base = np.zeros(m.nq)
    q = svc._measured_q(SimpleNamespace(positions=positions, referenced=[True] * len(driven)), base)
    assert q[driven].tolist() == positions.tolist()
    for i, lead, k, off in m.mimic_indices:
        assert q[i] == min(max(k * q[lead] + off, m.lower[i]), m.upper[i]) and q[lead] != 0.0
