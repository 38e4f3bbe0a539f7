"""Issue 15 item 1: no file of ``onboard/`` names a link, a joint or an arm of our robot
(``models/dualarm/dualarm.urdf``, its SRDF groups); the robot is configuration (``models/default.toml`` and the
files it names). It was a ratchet from 134 names in 17 files (2026-12-20) down to none (2026-12-21); ``CEILING``
stays as the place to put a file back with a reason, which should not be needed. Comments and docstrings count
too: an example that names our robot is still a constant of it. Not counted: ``base_link`` as the SRDF schema's
attribute of ``<chain>`` (``base_link=...``, ``"base_link"``), MoveIt's word, not our link. Whole words only: the
flat wall keys of our robot's two arms (``long_arm_wall_lower_m``, also the MAVLink parameters ``WALL_L_*``) are
configuration keys, not names of its links or joints."""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
SRDF_SCHEMA = re.compile(r'\bbase_link(?==)|"base_link"')
CEILING: dict[str, int] = {}   # file -> most allowed (none since 2026-12-21)


def _counts() -> dict[str, int]:
    root = ET.parse(REPO / "models" / "dualarm" / "dualarm.urdf").getroot()
    names = {e.get("name") for e in root.findall("link")} | {e.get("name") for e in root.findall("joint")}
    names |= {"long_arm", "short_arm"}
    pat = re.compile(r"\b(" + "|".join(sorted(map(re.escape, names), key=len, reverse=True)) + r")\b")
    out = {}
    for p in sorted((REPO / "onboard").rglob("*.py")):
        if "generated" in p.parts:       # the dialect's generated module (its source is the XML)
            continue
        n = len(pat.findall(SRDF_SCHEMA.sub("", p.read_text())))
        if n:
            out[str(p.relative_to(REPO))] = n
    return out


def test_no_file_of_onboard_names_our_robots_links_joints_or_arms():
    counts = _counts()
    new = {f: n for f, n in counts.items() if f not in CEILING}
    assert not new, f"new files naming our robot's links, joints or arms (read them from the description): {new}"
    worse = {f: (n, CEILING[f]) for f, n in counts.items() if n > CEILING[f]}
    assert not worse, f"(count, ceiling): {worse}"
    done = sorted(set(CEILING) - set(counts))
    assert not done, f"{done} no longer name our robot: remove them from CEILING"
