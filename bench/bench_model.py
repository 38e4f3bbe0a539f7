"""Model figures (issue 2): FK of all frames; FK + minimum distance of one arm against the rest; both arms.

Run: ``./run bench model`` (or ``python -m bench.bench_model``).
"""

from __future__ import annotations

import numpy as np

from bench.stats import print_row, summary_us, time_calls
from onboard.model import ARMS, RobotModel


def main(n: int = 3000) -> dict:
    model = RobotModel()
    rng = np.random.default_rng(0)
    qs = [model.random_q(rng) for _ in range(64)]
    it = iter(range(10**9))

    def q() -> np.ndarray:
        return qs[next(it) % len(qs)]

    res = {}
    res["fk_all_frames"] = summary_us(time_calls(lambda: model.forward(q()), n))
    res["fk_min_distance_long_arm_vs_robot"] = summary_us(time_calls(lambda: model.min_distance(q(), "long_arm"), n))
    res["fk_min_distance_long_arm_vs_ground"] = summary_us(
        time_calls(lambda: model.min_distance(q(), "long_arm", ground=True), n))

    def both() -> None:
        qq = q()
        for arm in ARMS:
            model.min_distance(qq, arm)
            model.min_distance(qq, arm, ground=True)

    res["fk_min_distance_both_arms_all_pairs"] = summary_us(time_calls(both, n))
    pairs = {a: len(model.group_pairs[a]) for a in ARMS}
    print(f"model (pairs checked per arm: {pairs}; baseline = FK alone)")
    base = res["fk_all_frames"]["median_us"]
    for k, v in res.items():
        print_row(k, v, f"x{v['median_us'] / base:6.1f} FK")
    res["pairs_per_arm"] = pairs
    return res


if __name__ == "__main__":
    main()
