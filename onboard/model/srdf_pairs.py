"""``onboard robot srdf``: the collision pairs a robot never needs to check, for any URDF (the setup assistant's
"self-collision matrix", as MoveIt's moveit_setup_srdf_plugins computes it).

From the URDF alone (its ``<collision>`` geometry, loaded by Pinocchio as the model does) and N seeded samples of
the joints within their limits, a pair of links is disabled when it is

- **Adjacent**: parent and child of one joint (links without geometry collapse into their parent, so a link
  after a frame-only link is adjacent to the solid link before it);
- **Always** in contact: penetrating in every sample;
- **Rigid**: at the same distance (within ``rigid_spread_m``) in every sample: no joint changes it, so checking
  it could only report a constant (two links on one rigid body, or joined through joints that move neither);
- **Never** close: in no sample closer than ``never_margin_m``. MoveIt uses contact (0 m); the default here is
  0.10 m, twice the default self-collision threshold, so that a pair the sampler happened to miss cannot hide
  just beyond the threshold.

Pairs that an input SRDF disables with a reason other than these four (``Shielded``, ``User``, ...: a person's
judgement, e.g. a link that another always lies between) are kept as given and not recomputed; everything else
of the input SRDF (groups, end effectors, group states) is kept as it is. Deterministic for a seed and a sample
count: the output is sorted, so regenerating gives the same file.
"""

from __future__ import annotations

import sys
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from onboard.config import mesh_package_dirs

COMPUTED_REASONS = ("Adjacent", "Always", "Rigid", "Never")
DEFAULT_SAMPLES = 10_000
DEFAULT_SEED = 20261212
DEFAULT_NEVER_MARGIN_M = 0.10
DEFAULT_RIGID_SPREAD_M = 1e-4


class SrdfPairsError(ValueError):
    """The URDF or SRDF cannot be used; the message names the file and the problem."""


@dataclass(frozen=True)
class PairStats:
    min_m: float      # smallest distance over the samples (negative: penetration)
    max_m: float
    always: bool      # penetrating in every sample


def adjacent_pairs(urdf_path: Path) -> set[frozenset[str]]:
    """Parent and child link of every joint, a link without ``<collision>`` replaced by its nearest ancestor
    with one."""
    root = _parse(urdf_path)
    has_geom = {ln.get("name") for ln in root.findall("link") if ln.find("collision") is not None}
    parent_of = {j.find("child").get("link"): j.find("parent").get("link") for j in root.findall("joint")}

    def solid_ancestor(link: str) -> str:
        seen = set()
        while link not in has_geom and link in parent_of and link not in seen:
            seen.add(link)
            link = parent_of[link]
        return link

    return {frozenset((child, solid_ancestor(parent))) for child, parent in parent_of.items()
            if child in has_geom and solid_ancestor(parent) in has_geom and solid_ancestor(parent) != child}


def _parse(path: Path) -> ET.Element:
    try:
        return ET.parse(path).getroot()
    except (OSError, ET.ParseError) as e:
        raise SrdfPairsError(f"{path}: {e}") from e


def random_configuration(model: pin.Model, rng: np.random.Generator) -> np.ndarray:
    """Uniform within the position limits; continuous joints (cos, sin) at a uniform angle; other joints with
    more than one coordinate (free flyer, planar) at their neutral value: they move the whole robot."""
    q = pin.neutral(model)
    for j in range(1, model.njoints):
        i, nq, nv = model.idx_qs[j], model.nqs[j], model.nvs[j]
        if nq == 1:
            lo, hi = model.lowerPositionLimit[i], model.upperPositionLimit[i]
            if not (np.isfinite(lo) and np.isfinite(hi)) or hi - lo > 1e6:
                lo, hi = -np.pi, np.pi
            q[i] = rng.uniform(lo, hi)
        elif nq == 2 and nv == 1:   # continuous revolute
            a = rng.uniform(-np.pi, np.pi)
            q[i], q[i + 1] = np.cos(a), np.sin(a)
    return q


def sample_pair_distances(urdf_path: Path, skip: set[frozenset[str]], samples: int, seed: int
                          ) -> dict[frozenset[str], PairStats]:
    """Per link pair (both with geometry, on different links, not in ``skip``): the smallest and largest of its
    objects' smallest distance over ``samples`` seeded configurations, and whether it penetrated in all."""
    try:
        model = pin.buildModelFromUrdf(str(urdf_path))
        geom = pin.buildGeomFromUrdf(model, str(urdf_path), pin.GeometryType.COLLISION,
                                     package_dirs=mesh_package_dirs(urdf_path))
    except (RuntimeError, ValueError, OSError) as e:
        raise SrdfPairsError(f"{urdf_path}: does not load: {e}") from e
    link = [model.frames[g.parentFrame].name for g in geom.geometryObjects]
    keys: list[frozenset[str]] = []
    for a in range(len(link)):
        for b in range(a + 1, len(link)):
            key = frozenset((link[a], link[b]))
            if len(key) == 2 and key not in skip:
                geom.addCollisionPair(pin.CollisionPair(a, b))
                keys.append(key)
    names = sorted(set(keys), key=lambda k: tuple(sorted(k)))
    if not names:
        return {}
    col = {k: i for i, k in enumerate(names)}
    pair_col = np.array([col[k] for k in keys])
    data, gdata = model.createData(), pin.GeometryData(geom)
    lo = np.full(len(names), np.inf)
    hi = np.full(len(names), -np.inf)
    always = np.ones(len(names), dtype=bool)
    rng = np.random.default_rng(seed)
    for _ in range(samples):
        q = random_configuration(model, rng)
        pin.computeDistances(model, data, geom, gdata, q)
        d = np.array([r.min_distance for r in gdata.distanceResults])
        per_link = np.full(len(names), np.inf)
        np.minimum.at(per_link, pair_col, d)
        lo = np.minimum(lo, per_link)
        hi = np.maximum(hi, per_link)
        always &= per_link < 0.0
    return {k: PairStats(float(lo[i]), float(hi[i]), bool(always[i])) for k, i in col.items()}


def given_pairs(srdf_root: ET.Element | None) -> dict[frozenset[str], str]:
    """The input SRDF's disabled pairs whose reason is a person's (not one this tool computes)."""
    if srdf_root is None:
        return {}
    out = {}
    for dc in srdf_root.iter("disable_collisions"):
        if dc.get("reason") not in COMPUTED_REASONS:
            out[frozenset((dc.get("link1"), dc.get("link2")))] = dc.get("reason") or "User"
    return out


def compute(urdf_path: Path, srdf_root: ET.Element | None = None, samples: int = DEFAULT_SAMPLES,
            seed: int = DEFAULT_SEED, never_margin_m: float = DEFAULT_NEVER_MARGIN_M,
            rigid_spread_m: float = DEFAULT_RIGID_SPREAD_M) -> dict[frozenset[str], str]:
    """Link pair -> reason, for every pair to disable (module docstring)."""
    if samples < 1:
        raise SrdfPairsError(f"samples = {samples}: at least 1")
    reasons: dict[frozenset[str], str] = dict(given_pairs(srdf_root))
    for p in adjacent_pairs(urdf_path):
        reasons.setdefault(p, "Adjacent")
    for key, st in sample_pair_distances(urdf_path, set(reasons), samples, seed).items():
        if st.always:
            reasons[key] = "Always"
        elif st.max_m - st.min_m < rigid_spread_m:
            reasons[key] = "Rigid"
        elif st.min_m > never_margin_m:
            reasons[key] = "Never"
    return reasons


def render(reasons: dict[frozenset[str], str], srdf_root: ET.Element | None, robot_name: str,
           note: str) -> str:
    """The SRDF: the input's elements except its disabled pairs, then every pair of ``reasons``, sorted."""
    root = ET.Element("robot", {"name": robot_name}) if srdf_root is None else srdf_root
    for dc in root.findall("disable_collisions"):
        root.remove(dc)
    for key in sorted(reasons, key=lambda k: tuple(sorted(k))):
        a, b = sorted(key)
        ET.SubElement(root, "disable_collisions", {"link1": a, "link2": b, "reason": reasons[key]})
    ET.indent(root, space="  ")
    body = ET.tostring(root, encoding="unicode")
    return f'<?xml version="1.0"?>\n<!-- {note}; regenerate with onboard robot srdf -->\n{body}\n'


def srdf_main(urdf_path: Path, srdf_path: Path | None, out: Path | None, samples: int, seed: int,
              never_margin_m: float, check: bool) -> int:
    """The CLI's ``srdf`` command; prints what it did, returns the exit code."""
    srdf_root = _parse(srdf_path) if srdf_path is not None and srdf_path.exists() else None
    robot_name = _parse(urdf_path).get("name") or "robot"
    reasons = compute(urdf_path, srdf_root, samples, seed, never_margin_m)
    counts = {r: sum(1 for v in reasons.values() if v == r) for r in sorted(set(reasons.values()))}
    note = (f"disabled pairs computed from {urdf_path.name} (seed {seed}, {samples} samples, never-margin "
            f"{never_margin_m:g} m)")
    text = render(reasons, srdf_root, robot_name, note)
    print(f"{len(reasons)} disabled pairs: " + ", ".join(f"{n} {r}" for r, n in counts.items()),
          file=sys.stderr if out is None and not check else sys.stdout)
    if check:
        target = out or srdf_path
        same = target is not None and target.exists() and target.read_text() == text
        print(f"{target}: {'up to date' if same else 'differs from a fresh computation'}")
        return 0 if same else 1
    if out is None:
        print(text, end="")
    else:
        out.write_text(text)
        print(f"wrote {out}")
    return 0
