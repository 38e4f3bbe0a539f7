"""Build a planner roadmap in a process of its own (``SwitchPlanner.build_roadmap(in_process=True)``).

    python -m onboard.planning.roadmap_build JOB.pickle OUT.npz

The job (written by the parent) holds the URDF path, the planner and safety configuration, the thresholds,
the template, the seed nodes, the settings and the parent's roadmap key. The child loads the model (with the
default SRDF), checks that its own key is the parent's (else exit 3: not the same roadmap), builds at a lower
CPU priority and writes the roadmap. The point is the GIL: a build in the service's own process would
contend with the control loop for it at every state.
"""

from __future__ import annotations

import os
import pickle
import sys
from pathlib import Path


def main(argv: list[str]) -> int:
    job = pickle.loads(Path(argv[0]).read_bytes())
    try:
        os.nice(10)
    except OSError:
        pass
    from onboard.model.robot_model import RobotModel
    from onboard.planning.planner import SwitchPlanner

    model = RobotModel(Path(job["urdf"]))
    pl = SwitchPlanner(model, None, job["config"], job["threshold_m"], job["ground_threshold_m"], job["safety"])
    pl.roadmap_settings = job["settings"]
    pl._template, pl._seeds = job["template"], job["seeds"]
    if pl.roadmap_key() != job["key"]:
        return 3
    rm = pl.build_roadmap(use_cache=False)
    rm.save(Path(argv[1]))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
