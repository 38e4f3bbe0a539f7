"""``onboard log info|plot|check FILE``: the log tools (``onboard/cli.py`` dispatches here).

Exit codes: 0 success (check: no violations), 1 check found violations, 2 bad usage or unreadable file.
"""

from __future__ import annotations

import argparse
import sys

from onboard.record.reader import LogReadError, read_log


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="onboard log", description="inspect, plot and verify recorder MCAP files"
    )
    sub = p.add_subparsers(dest="cmd", required=True)
    pi = sub.add_parser("info", help="duration, topics, drops, faults, statuses; truncation of a cut file")
    pi.add_argument("file")
    pp = sub.add_parser("plot", help="joints, tool vs walls, min distance, status timeline -> PNG")
    pp.add_argument("file")
    pp.add_argument("-o", "--out", required=True, help="output PNG")
    pc = sub.add_parser("check", help="re-verify the safety invariants from the log alone")
    pc.add_argument("file")
    pc.add_argument("--wall-tol-m", type=float, default=None)
    pc.add_argument("--distance-tol-m", type=float, default=None)
    pc.add_argument("--stride", type=int, default=1, help="check every n-th joint state for walls/distance")
    try:
        a = p.parse_args(argv)
    except SystemExit as e:
        return 0 if e.code == 0 else 2
    try:
        log = read_log(a.file)
    except LogReadError as e:
        print(f"onboard log {a.cmd}: {e}", file=sys.stderr)
        return 2
    if a.cmd == "info":
        from onboard.record.info import format_info

        print(format_info(log))
        return 0
    if a.cmd == "plot":
        from onboard.record.plot import plot_log

        print(f"wrote {plot_log(log, a.out)}")
        return 0
    from dataclasses import replace

    from onboard.record.check import CheckTolerances, check_log, format_report

    tol = CheckTolerances(stride=max(1, a.stride))
    if a.wall_tol_m is not None:
        tol = replace(tol, wall_tol_m=a.wall_tol_m)
    if a.distance_tol_m is not None:
        tol = replace(tol, distance_tol_m=a.distance_tol_m)
    rep = check_log(log, tol)
    print(format_report(rep))
    return 0 if rep.ok else 1


if __name__ == "__main__":
    sys.exit(main())
