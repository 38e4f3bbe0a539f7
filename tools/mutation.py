"""``./run mutation [MODULE ...] [--limit-s S]``: mutation testing of the safety core (issue 16 item 6).

For each module below, in a snapshot of the committed tree (``git archive HEAD``, so the working tree and other
sessions' edits are never touched), mutmut 3 mutates that module alone and runs its fast tests against every
mutant (mutmut's own per-function test selection; one worker; a wall-clock limit per module, default 900 s).
The counts go to ``bench/results.json`` under ``mutation.<module>`` (merged: other keys are kept):
``killed`` (a test failed), ``timeout`` (the tests hung: detected), ``survived``, ``no_tests`` (no selected test
runs the mutated function: counted as surviving), ``not_run`` (the time limit ended the run first) and
``killed_fraction = (killed + timeout) / (killed + timeout + survived + no_tests)``. Surviving mutants are
printed with their diff; ``docs/notes/mutation.md`` explains each (killed by a new test, or equivalent).

Not part of ``./run test``: it takes minutes per module (the note gives the run times).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
RESULTS = REPO / "bench" / "results.json"

SAFETY_TESTS = ["tests/test_safety_stages.py", "tests/test_safety_operator_state.py",
                "tests/test_safety_measured.py", "tests/test_safety_experiments.py",
                "tests/test_safety_extra_wall_frames.py", "tests/test_teleop_modes.py",
                "tests/test_safety_properties_mutation.py"]
# module -> the fast tests run against its mutants (no real-time, no end-to-end, no property campaigns).
# (deadman.py, estop.py, watchdog.py were replaced by operator_state.py and removed)
TARGETS: dict[str, list[str]] = {
    "onboard/safety/operator_state.py": SAFETY_TESTS,
    "onboard/teleop/operator_input.py": ["tests/test_safety_operator_state.py", "tests/test_groundstation_input.py",
                                         "tests/test_safety_properties_mutation.py"],
    "onboard/motors/cia402.py": ["tests/test_motors_cia402.py", "tests/test_safety_properties_mutation.py"],
    "onboard/safety/joint_gate.py": SAFETY_TESTS,
    "onboard/safety/walls.py": SAFETY_TESTS,
    "onboard/safety/self_collision.py": SAFETY_TESTS,
    "onboard/safety/supervisor.py": SAFETY_TESTS,
    "onboard/safety/measured.py": SAFETY_TESTS,
    "onboard/safety/projection.py": SAFETY_TESTS,
    "onboard/safety/config.py": SAFETY_TESTS,
    "onboard/safety/status.py": SAFETY_TESTS,
    "onboard/safety/motion_request.py": SAFETY_TESTS,
}


def _key(module: str) -> str:
    return module.removesuffix(".py").replace("/", ".")


def _snapshot(dest: Path) -> None:
    archive = subprocess.run(["git", "archive", "HEAD"], cwd=REPO, check=True, capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(dest)], input=archive, check=True)


def _configure(root: Path, module: str, tests: list[str]) -> list[str]:
    tests = [t for t in tests if (root / t).exists()]
    text = (root / "pyproject.toml").read_text()
    text += ("\n[tool.mutmut]\n"
             'source_paths = ["onboard/"]\n'
             'also_copy = ["models/", "sim/", "groundstation/", "tools/"]\n'
             f'only_mutate = ["{module}"]\n'
             f"pytest_add_cli_args_test_selection = {json.dumps(tests)}\n"
             'pytest_add_cli_args = ["-p", "no:cacheprovider", "-p", "no:xdist", "-x", "-q"]\n')
    (root / "pyproject.toml").write_text(text)
    return tests


def run_module(module: str, limit_s: float, mutmut: str, children: int = 1) -> dict:
    with tempfile.TemporaryDirectory(prefix="mutation-") as d:
        root = Path(d)
        _snapshot(root)
        tests = _configure(root, module, TARGETS[module])
        t0 = time.monotonic()
        env = dict(os.environ, PYTHONDONTWRITEBYTECODE="1")
        timed_out = False
        log = root / "mutmut-run.log"
        try:
            with log.open("w") as f:
                subprocess.run([mutmut, "run", "--max-children", str(children)], cwd=root, env=env, timeout=limit_s,
                               stdout=f, stderr=subprocess.STDOUT, check=False)
        except subprocess.TimeoutExpired:
            timed_out = True
        run_log = log.read_text(errors="replace")
        seconds = time.monotonic() - t0
        res = subprocess.run([mutmut, "results", "--all", "true"], cwd=root, env=env, capture_output=True,
                             text=True, check=False).stdout
        status: dict[str, str] = {}
        for line in res.splitlines():
            if ":" in line and "__mutmut_" in line:
                name, st = (x.strip() for x in line.rsplit(":", 1))
                status[name] = st
        counts = {k: 0 for k in ("killed", "timeout", "survived", "no_tests", "not_run", "other")}
        for st in status.values():
            key = {"killed": "killed", "timeout": "timeout", "survived": "survived", "no tests": "no_tests",
                   "not checked": "not_run"}.get(st, "other")
            counts[key] += 1
        survivors = sorted(n for n, st in status.items() if st in ("survived", "no tests"))
        diffs = {}
        for name in survivors:
            diffs[name] = subprocess.run([mutmut, "show", name], cwd=root, env=env, capture_output=True,
                                         text=True, check=False).stdout
        checked = counts["killed"] + counts["timeout"] + counts["survived"] + counts["no_tests"]
        out = dict(counts, total=len(status), seconds=round(seconds, 1), tests=tests,
                   killed_fraction=round((counts["killed"] + counts["timeout"]) / checked, 4) if checked else None,
                   time_limit_reached=timed_out, survivors=survivors)
        if checked == 0:   # mutmut stopped before testing (clean tests failing, nothing to mutate): say why
            out["error"] = run_log[-3000:]
        return {"result": out, "diffs": diffs}


def merge_results(updates: dict[str, dict]) -> None:
    data = json.loads(RESULTS.read_text()) if RESULTS.exists() else {}
    mut = data.setdefault("mutation", {})
    for key, res in updates.items():
        mut[key] = {k: v for k, v in res.items() if k != "error"}
    RESULTS.write_text(json.dumps(data, indent=2, sort_keys=True) + "\n")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="./run mutation", description=__doc__.split("\n")[0])
    p.add_argument("modules", nargs="*", help=f"default: all of {', '.join(TARGETS)}")
    p.add_argument("--limit-s", type=float, default=900.0, help="wall-clock limit per module (s)")
    p.add_argument("--children", type=int, default=1, help="mutmut worker processes (default 1)")
    p.add_argument("--no-write", action="store_true", help="print only, leave bench/results.json alone")
    a = p.parse_args(argv)
    mutmut = shutil.which("mutmut") or str(Path(sys.executable).with_name("mutmut"))
    if not Path(mutmut).exists():
        print("mutmut is not installed: pip install -e '.[dev]'", file=sys.stderr)
        return 2
    modules = a.modules or list(TARGETS)
    unknown = [m for m in modules if m not in TARGETS]
    if unknown:
        print(f"unknown module(s) {unknown}; choose from {', '.join(TARGETS)}", file=sys.stderr)
        return 2
    updates = {}
    for module in modules:
        r = run_module(module, a.limit_s, mutmut, a.children)
        res = r["result"]
        updates[_key(module)] = res
        frac = res["killed_fraction"]
        print(f"{module}: {res['total']} mutants, killed {res['killed']} + timeout {res['timeout']}, survived "
              f"{res['survived']}, no tests {res['no_tests']}, not run {res['not_run']}: killed fraction "
              f"{'n/a' if frac is None else f'{frac:.3f}'} in {res['seconds']:.0f} s"
              + (" (time limit reached)" if res["time_limit_reached"] else ""), flush=True)
        if "error" in res:
            print("  mutmut did not test any mutant; the end of its output:\n" + res["error"], flush=True)
        for name, diff in r["diffs"].items():
            print(f"  survived: {name}\n" + "\n".join("    " + line for line in diff.splitlines()), flush=True)
        if not a.no_write:
            merge_results({_key(module): res})
    return 0


if __name__ == "__main__":
    sys.exit(main())
