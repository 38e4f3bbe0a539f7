"""Build a planner roadmap in a process of its own (``SwitchPlanner.build_roadmap(in_process=True)``).

    python -m onboard.planning.roadmap_build JOB.pickle OUT.npz

The job (written by the parent) holds the URDF and SRDF paths and the robot's description, the planner and
safety configuration, the thresholds, the template, the seed nodes, the settings and the parent's roadmap key.
The child loads the same model, checks that its own key is the parent's (else exit 3: not the same roadmap),
builds at a lower CPU priority and writes the roadmap. The point is the GIL: a build in the service's own
process contends with the control loop for it at every state (a child that loaded the default SRDF for another
robot exited 3, every time, and the parent built the roadmap in-process: Baxter's loop then ran 128 ticks in 30 s
while it built).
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

    srdf = job.get("srdf")
    model = RobotModel(Path(job["urdf"]), Path(srdf) if srdf else None, description=job.get("description"))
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
