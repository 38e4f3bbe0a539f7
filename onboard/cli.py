"""``onboard`` command line: ``onboard run ...`` (the service), ``onboard log ...`` (log tools), ``onboard model``
(a summary), ``onboard robot check`` (the setup assistant's check of a description) and ``onboard robot srdf``
(its self-collision matrix)."""

from __future__ import annotations

import sys


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print("usage: onboard run [options] | onboard log info|plot|check FILE | onboard model | "
              "onboard robot check [--config FILE] [--png FILE] | onboard robot srdf [--config FILE] [-o OUT]")
        return 0 if argv else 2
    cmd, rest = argv[0], argv[1:]
    if cmd == "run":
        from onboard.service.cli import main as run_main

        return run_main(rest)
    if cmd == "log":
        from onboard.record.tools import main as log_main

        return log_main(rest)
    if cmd == "robot":
        from onboard.model.robot_check import main as robot_main

        return robot_main(rest)
    if cmd == "model":
        from onboard.model.summary import main as model_main

        return model_main(rest)
    print(f"onboard: unknown command {cmd!r}; try 'onboard --help'", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())
