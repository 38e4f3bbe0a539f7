"""``./run demo``: the simulated end-to-end system (filled in by the service issue).

Until the service lands: print the model summary and render the robot."""

from __future__ import annotations

import sys

from onboard.model.summary import main as summary
from sim.render import main as render


def main(argv: list[str] | None = None) -> int:
    summary([])
    return render(["-o", "docs/robot.png"])


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
