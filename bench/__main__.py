"""Run every benchmark of the project, print a table, write ``bench/results.json``.

``./run bench`` runs all; ``./run bench model tick`` runs the named ones (module ``bench/bench_<name>.py``).
``./run bench --config models/baxter/robot.toml [names]``: another robot, by every benchmark that takes a robot's
configuration (``model``, ``tick``, ``planner``, ``robot``; the others measure the link, the CAN master and the
recorder, or our service, and are named as not run); its figures go to ``bench/results-<robot>.json``
(``baxter``: the configuration file's folder), ours stay in ``results.json``.
"""

from __future__ import annotations

import importlib
import inspect
import json
import sys
import time
import traceback
from pathlib import Path

ORDER = ["model", "tick", "robot", "planner", "can", "link", "record", "service"]
OUT = Path(__file__).resolve().parent / "results.json"


def _takes_config(name: str) -> bool:
    return "config" in inspect.signature(importlib.import_module(f"bench.bench_{name}").main).parameters


def main(argv: list[str]) -> int:
    config = None
    if argv[:1] == ["--config"]:
        if len(argv) < 2 or not Path(argv[1]).is_file():
            print("usage: ./run bench --config FILE [names]  (FILE: a robot's configuration, e.g. "
                  "models/baxter/robot.toml)", file=sys.stderr)
            return 2
        config, argv = argv[1], argv[2:]
    names = argv or [n for n in ORDER if (Path(__file__).parent / f"bench_{n}.py").exists()]
    out = OUT
    if config is not None:
        out = OUT.with_name(f"results-{Path(config).resolve().parent.name}.json")
        skipped = [n for n in names if not _takes_config(n)]
        if skipped and argv:
            print(f"bench {', '.join(skipped)}: measures our robot only (no configuration file taken)",
                  file=sys.stderr)
            return 2
        for n in skipped:
            print(f"bench {n}: not run for {config} (it measures the link, the CAN master, the recorder or our "
                  "service, not a robot description)")
        names = [n for n in names if n not in skipped]
    results: dict = {}
    if out.exists() and argv:
        results = json.loads(out.read_text())
    failed = []
    for name in names:
        print(f"\n=== bench {name} ===", flush=True)
        t0 = time.perf_counter()
        try:
            mod = importlib.import_module(f"bench.bench_{name}")
            results[name] = mod.main() if config is None else mod.main(config=config)
        except Exception:  # a broken benchmark is reported, the others still run
            traceback.print_exc()
            failed.append(name)
            results[name] = {"error": traceback.format_exc(limit=3)}
        print(f"(bench {name}: {time.perf_counter() - t0:.1f} s)")
    results["_meta"] = {"when_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "python": sys.version,
                        "config": config}
    out.write_text(json.dumps(results, indent=2, default=float) + "\n")
    print(f"\nwrote {out}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
