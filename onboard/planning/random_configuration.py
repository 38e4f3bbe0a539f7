"""Seeded random safe configurations (paper 5.3: switches between presets and random safe ones).

:func:`random_safe_configuration` draws from the whole free space; :func:`random_reachable_configuration`
(what a switch to a random configuration uses) only from the part the current configuration can reach: with
a roadmap (``roadmap.py``), a candidate is kept only if a checked straight motion joins it to a node of a
component the start joins too. Inside the walls the free space has separate parts (on this robot, the long
arm's elbow bent one way or the other: straightening it takes the tool outside its walls), so a random safe
configuration drawn without this is often a goal no path reaches.
"""

from __future__ import annotations

import numpy as np

from onboard.model.robot_model import RobotModel
from onboard.planning.dense_validation import WALL_TOLERANCE_M
from onboard.planning.errors import PlanningError
from onboard.planning.rrt_connect import JointBox
from onboard.planning.validity import StateValidity


class NoSafeConfigurationError(PlanningError):
    """Rejection sampling found no safe configuration; loosen the pad or check the thresholds."""


def random_safe_configuration(
    model: RobotModel,
    validity: StateValidity,
    rng: np.random.Generator,
    base: np.ndarray,
    pad_m: float = 0.005,
    margin_rad: float = 0.02,
    max_samples: int = 100_000,
) -> np.ndarray:
    """Both arms' joints uniform within the limits less ``margin_rad``, rejected unless at least ``pad_m``
    beyond every self-collision and ground threshold (and ``pad_m`` inside the walls, if any); the other
    joints (grippers, flippers) from ``base``. About one sample in ten is accepted on this robot without
    walls, one in a hundred with them."""
    idx = model.planning_q_indices
    for _ in range(max_samples):
        q = np.array(base, dtype=float)
        q[idx] = rng.uniform(model.lower[idx] + margin_rad, model.upper[idx] - margin_rad)
        if validity.is_clear(q, pad_m, pad_m):
            return q
    raise NoSafeConfigurationError(f"no safe configuration in {max_samples} samples (pad {pad_m} m)")


def random_reachable_configuration(
    model: RobotModel,
    validity: StateValidity,
    rng: np.random.Generator,
    start: np.ndarray,
    roadmap=None,
    step_rad: float = 0.02,
    tries: int = 12,
    pad_m: float = 0.005,
    margin_rad: float = 0.02,
    max_candidates: int = 200,
    start_validity: StateValidity | None = None,
    start_pads: tuple[float, float] = (0.0, -WALL_TOLERANCE_M),
    join_search_s: float = 0.0,
) -> np.ndarray:
    """A random safe configuration (as :func:`random_safe_configuration`, other joints from ``start``) that
    the start can reach: joined to one of the start's roadmap components. Without a roadmap (not built
    yet, or the start's other joints differ from its template) any safe one; the plan then validates it.
    ``start_validity``: what a motion from the start must keep (a start in the limited zone keeps its own
    clearance, ``SwitchPlanner.start_validity``), with ``start_pads`` (clearance, walls) no looser than the
    plan's own (``SwitchPlanner.pads``), so that a start joined here is joined by the plan too; a start that
    joins no node in a straight line gets ``join_search_s`` of RRT-Connect to its nearest nodes
    (``Roadmap.join``)."""
    if roadmap is None:
        return random_safe_configuration(model, validity, rng, start, pad_m, margin_rad)
    free = roadmap.free
    check = validity.clear_check(pad_m, pad_m).for_free_joints(start, free)
    start_check = (start_validity or validity).clear_check(*start_pads).for_free_joints(start, free)
    x0 = np.asarray(start, dtype=float)[free]
    lo = np.minimum(model.lower[free] + margin_rad, x0)
    hi = np.maximum(model.upper[free] - margin_rad, x0)
    box = JointBox(free, lo, hi)
    reach = roadmap.components(roadmap.join(x0, start_check, step_rad, tries, box, join_search_s)[0])
    if not reach:
        return random_safe_configuration(model, validity, rng, start, pad_m, margin_rad)
    for _ in range(max_candidates):
        q = random_safe_configuration(model, validity, rng, start, pad_m, margin_rad)
        if roadmap.components(roadmap.connect(q[free], check, step_rad, tries)) & reach:
            return q
    raise NoSafeConfigurationError(
        f"no random safe configuration joined to the current one's part of the free space in {max_candidates} "
        "candidates; switch to a preset first")
