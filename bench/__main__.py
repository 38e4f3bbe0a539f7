"""Run every benchmark of the project, print a table, write ``bench/results.json``.

``./run bench`` runs all; ``./run bench model tick`` runs the named ones (module ``bench/bench_<name>.py``).
"""

from __future__ import annotations

import importlib
import json
import sys
import time
import traceback
from pathlib import Path

ORDER = ["model", "tick", "robot", "planner", "can", "link", "record", "service"]
OUT = Path(__file__).resolve().parent / "results.json"


def main(argv: list[str]) -> int:
    names = argv or [n for n in ORDER if (Path(__file__).parent / f"bench_{n}.py").exists()]
    results: dict = {}
    if OUT.exists() and argv:
        results = json.loads(OUT.read_text())
    failed = []
    for name in names:
        print(f"\n=== bench {name} ===", flush=True)
        t0 = time.perf_counter()
        try:
            mod = importlib.import_module(f"bench.bench_{name}")
            results[name] = mod.main()
        except Exception:  # a broken benchmark is reported, the others still run
            traceback.print_exc()
            failed.append(name)
            results[name] = {"error": traceback.format_exc(limit=3)}
        print(f"(bench {name}: {time.perf_counter() - t0:.1f} s)")
    results["_meta"] = {"when_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "python": sys.version}
    OUT.write_text(json.dumps(results, indent=2, default=float) + "\n")
    print(f"\nwrote {OUT}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
