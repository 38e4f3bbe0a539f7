"""Issue 15 item 1, a ratchet toward zero: how often each file of ``onboard/`` names a link, a joint or an arm of
our robot (``models/dualarm.urdf``). The goal is none (the robot is configuration); until then no file may name
them more often than today, and a file that stops naming them leaves the table (the test says so). Comments and
docstrings count too: an example that names our robot is still a constant of it."""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
# file -> most allowed (2026-12-20); lower these as layers follow the description
CEILING = {
    "onboard/config.py": 7, "onboard/link/modes.py": 2, "onboard/link/telemetry.py": 19,
    "onboard/model/description.py": 7, "onboard/model/presets.py": 6, "onboard/model/robot_model.py": 5,
    "onboard/motors/config.py": 36, "onboard/planning/request.py": 10, "onboard/planning/switch.py": 2,
    "onboard/record/oracle.py": 8,   # one of them the SRDF's attribute name base_link
    "onboard/record/synthetic.py": 16, "onboard/record/topics.py": 1,
    "onboard/safety/config.py": 6, "onboard/safety/status.py": 1,
    "onboard/service/status_report.py": 4, "onboard/teleop/config.py": 1, "onboard/teleop/mode_state.py": 3,
}


def _counts() -> dict[str, int]:
    root = ET.parse(REPO / "models" / "dualarm.urdf").getroot()
    names = {e.get("name") for e in root.findall("link")} | {e.get("name") for e in root.findall("joint")}
    names |= {"long_arm", "short_arm"}
    pat = re.compile(r"\b(" + "|".join(sorted(map(re.escape, names), key=len, reverse=True)) + r")\b")
    out = {}
    for p in sorted((REPO / "onboard").rglob("*.py")):
        if "generated" in p.parts:       # the dialect's generated module (its source is the XML)
            continue
        n = len(pat.findall(p.read_text()))
        if n:
            out[str(p.relative_to(REPO))] = n
    return out


def test_no_file_of_onboard_names_our_robot_more_than_it_did():
    counts = _counts()
    new = {f: n for f, n in counts.items() if f not in CEILING}
    assert not new, f"new files naming our robot's links, joints or arms (read them from the description): {new}"
    worse = {f: (n, CEILING[f]) for f, n in counts.items() if n > CEILING[f]}
    assert not worse, f"(count, ceiling): {worse}"
    done = sorted(set(CEILING) - set(counts))
    assert not done, f"{done} no longer name our robot: remove them from CEILING"
