"""``./run mutation [MODULE ...] [--limit-s S]``: mutation testing of the safety core (issue 16 item 6).

For each module below, in a snapshot of the committed tree (``git archive HEAD``, so the working tree and other
sessions' edits are never touched), mutmut 3 mutates that module alone and runs its fast tests against every
mutant (mutmut's own per-function test selection; one worker; a wall-clock limit per module, default 900 s).
The counts go to ``bench/results.json`` under ``mutation.<module>`` (merged: other keys are kept):
``killed`` (a test failed), ``timeout`` (the tests hung: detected), ``survived``, ``no_tests`` (no selected test
runs the mutated function: counted as surviving), ``not_run`` (the time limit ended the run first) and
``killed_fraction = (killed + timeout) / (killed + timeout + survived + no_tests)``. Surviving mutants are
printed with their diff; ``docs/notes/mutation.md`` explains each (killed by a new test, or equivalent).

``--cache DIR`` keeps each module's verdicts between runs: a mutant killed before is not run again while the
module, ``onboard/safety/`` and the fast tests other than the kill tests are unchanged (adding tests cannot make a
killed mutant survive); the survivors and the mutants a time limit left are run again. Without it every run starts
from nothing.

Not part of ``./run test``: it takes minutes per module (the note gives the run times).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import shutil
import signal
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
                "tests/test_safety_properties_mutation.py",
                # the kill tests of docs/notes/mutation.md, one file per module (a missing file is skipped)
                "tests/test_safety_kill_walls.py", "tests/test_safety_kill_measured.py",
                "tests/test_safety_kill_joint_gate.py", "tests/test_safety_kill_self_collision.py",
                "tests/test_safety_kill_supervisor.py",
                # both paths of the collision measure (compiled kernel, Python): the Python one is not the default
                "tests/test_safety_measure_paths.py",
                # the supervisor's mimic step (Baxter's fingers; nothing on ours reaches it)
                "tests/test_safety_mimic.py"]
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


# what a killed verdict depends on besides the kill tests: the mutated module, the safety stages it runs with and the
# fast tests that are not kill tests (with their helpers); a cached "killed" is reused only while all are unchanged.
# Not tracked: the rest of onboard/ and models/ (the robot model, the kernel), edited by other work between runs; a
# run without --cache starts from nothing.
_DEPENDS = ["onboard/safety", "tests/_loop_helpers.py", "tests/conftest.py", "pyproject.toml"]


def _source_key(module: str, tests: list[str]) -> str:
    paths = [module, *_DEPENDS, *(t for t in tests if not Path(t).name.startswith("test_safety_kill_"))]
    out = subprocess.run(["git", "rev-parse", *(f"HEAD:{p}" for p in paths)], cwd=REPO, check=True,
                         capture_output=True, text=True).stdout
    return hashlib.sha256(out.encode()).hexdigest()[:16]


def _run_mutmut(cmd: list[str], root: Path, env: dict, limit_s: float, log: Path) -> bool:
    """Run mutmut in its own process group; on the time limit end the whole group (its forked workers too)."""
    with log.open("w") as f:
        proc = subprocess.Popen(cmd, cwd=root, env=env, stdout=f, stderr=subprocess.STDOUT, start_new_session=True)
        try:
            proc.wait(timeout=limit_s)
            return False
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
            return True


def run_module(module: str, limit_s: float, mutmut: str, children: int = 1, cache: Path | None = None) -> dict:
    """With ``cache`` (a directory), the verdicts of the last run of this module are kept there and a mutant that
    was killed (or timed out) then is not run again while ``_source_key`` is unchanged: adding tests cannot make
    a killed mutant survive. Survivors, "no tests" and not-run mutants are run again."""
    cached: dict[str, str] = {}
    cache_file = None
    key = _source_key(module, TARGETS[module])
    if cache is not None:
        cache.mkdir(parents=True, exist_ok=True)
        cache_file = cache / f"{_key(module)}.json"
        if cache_file.exists():
            data = json.loads(cache_file.read_text())
            if data.get("source_key") == key:
                cached = data["status"]
    reused = {n: st for n, st in cached.items() if st in ("killed", "timeout")}
    rerun = sorted(n for n in cached if n not in reused)
    with tempfile.TemporaryDirectory(prefix="mutation-") as d:
        root = Path(d)
        _snapshot(root)
        tests = _configure(root, module, TARGETS[module])
        t0 = time.monotonic()
        env = dict(os.environ, PYTHONDONTWRITEBYTECODE="1")
        log = root / "mutmut-run.log"
        cmd = [mutmut, "run", "--max-children", str(children)]
        if cached and not rerun:
            timed_out = False                  # every mutant was killed before: nothing to run
        else:
            timed_out = _run_mutmut(cmd + rerun if cached else cmd, root, env, limit_s, log)
        run_log = log.read_text(errors="replace") if log.exists() else ""
        seconds = time.monotonic() - t0
        res = subprocess.run([mutmut, "results", "--all", "true"], cwd=root, env=env, capture_output=True,
                             text=True, check=False).stdout
        status: dict[str, str] = {}
        for line in res.splitlines():
            if ":" in line and "__mutmut_" in line:
                name, st = (x.strip() for x in line.rsplit(":", 1))
                status[name] = st
        status.update(reused)
        counts = {k: 0 for k in ("killed", "timeout", "survived", "no_tests", "not_run", "other")}
        for st in status.values():
            k = {"killed": "killed", "timeout": "timeout", "survived": "survived", "no tests": "no_tests",
                 "not checked": "not_run"}.get(st, "other")
            counts[k] += 1
        survivors = sorted(n for n, st in status.items() if st in ("survived", "no tests"))
        diffs = {}
        for name in survivors:
            diffs[name] = subprocess.run([mutmut, "show", name], cwd=root, env=env, capture_output=True,
                                         text=True, check=False).stdout
        checked = counts["killed"] + counts["timeout"] + counts["survived"] + counts["no_tests"]
        out = dict(counts, total=len(status), seconds=round(seconds, 1), tests=tests,
                   killed_fraction=round((counts["killed"] + counts["timeout"]) / checked, 4) if checked else None,
                   time_limit_reached=timed_out, survivors=survivors, reused_from_cache=len(reused),
                   run_this_time=len(rerun) if cached else len(status))
        if checked == 0 or (cached and rerun and checked == len(reused)):   # mutmut tested nothing: say why
            out["error"] = run_log[-3000:]
        if cache_file is not None and status:
            cache_file.write_text(json.dumps({"source_key": key, "status": status}, indent=1, sort_keys=True))
        return {"result": out, "diffs": diffs}


def merge_results(updates: dict[str, dict]) -> None:
    data = json.loads(RESULTS.read_text()) if RESULTS.exists() else {}
    mut = data.setdefault("mutation", {})
    for key, res in updates.items():
        mut[key] = {k: v for k, v in res.items() if k != "error"}
    RESULTS.write_text(json.dumps(data, indent=2) + "\n")   # key order kept: a merge changes only its keys


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="./run mutation", description=__doc__.split("\n")[0])
    p.add_argument("modules", nargs="*", help=f"default: all of {', '.join(TARGETS)}")
    p.add_argument("--limit-s", type=float, default=900.0, help="wall-clock limit per module (s)")
    p.add_argument("--children", type=int, default=1, help="mutmut worker processes (default 1)")
    p.add_argument("--no-write", action="store_true", help="print only, leave bench/results.json alone")
    p.add_argument("--cache", type=Path, default=None,
                   help="directory keeping each module's verdicts: a mutant killed in the last run (same module "
                        "source, same non-kill tests) is not run again; survivors and not-run mutants are")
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
        r = run_module(module, a.limit_s, mutmut, a.children, a.cache)
        res = r["result"]
        updates[_key(module)] = res
        frac = res["killed_fraction"]
        print(f"{module}: {res['total']} mutants, killed {res['killed']} + timeout {res['timeout']}, survived "
              f"{res['survived']}, no tests {res['no_tests']}, not run {res['not_run']}: killed fraction "
              f"{'n/a' if frac is None else f'{frac:.3f}'} in {res['seconds']:.0f} s"
              + (" (time limit reached)" if res["time_limit_reached"] else "")
              + (f" ({res['reused_from_cache']} killed before, reused)" if res["reused_from_cache"] else ""),
              flush=True)
        if "error" in res:
            print("  mutmut did not test any mutant; the end of its output:\n" + res["error"], flush=True)
        for name, diff in r["diffs"].items():
            print(f"  survived: {name}\n" + "\n".join("    " + line for line in diff.splitlines()), flush=True)
        if not a.no_write:
            merge_results({_key(module): res})
    return 0


if __name__ == "__main__":
    sys.exit(main())
