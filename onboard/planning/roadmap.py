"""A roadmap of the walled free space of both arms (issue 14 item 4), queried before RRT-Connect.

Nodes are valid configurations of the planning joints (both arms, 12): the presets first, then seeded uniform
samples inside the joint limits less ``joint_margin_rad``, kept when the validity check passes (thresholds +
pad, walls). Each new node is joined to its ``neighbours`` nearest earlier nodes by straight joint-space
motions checked every ``motion_check_step_rad`` (the planner's own motion check):

- always tried when the neighbour is in another connected component (this is what makes components, and so
  "these two configurations are not connected", cheap to know: PRM with a component filter, Kavraki et al.
  1996, sec. 3 "connection strategy");
- tried for at most ``extra_edges`` neighbours of the same component (cycles: shorter graph paths).

Components are kept with union-find. A query state (start, goal, random candidate) is joined to the
roadmap by a checked straight motion to one of its ``connect_tries`` nearest nodes (nearest first). Two
query states joined to the same component have a path: query state, graph path (Dijkstra on joint-space
length), query state, then shortened by straight shortcuts. Two joined to different components have no
path *in the roadmap*: a sampled roadmap can miss a narrow passage, so the planner still gives RRT-Connect a
short search before it says so (``planner.py``).

The roadmap's edges hold for the template it was built with (the non-planning joints: grippers and
flippers). With other values of those the planner still takes its paths as proposals, checked densely with
the request's own values, but says "not connected" only when the template matches. Built once per model,
walls, thresholds and settings (by the switch, in a child process: ``roadmap_build.py``) and cached on disk
(``cache_path``) under a hash of all of those, so a restart loads it in milliseconds.
"""

from __future__ import annotations

import hashlib
import heapq
import json
import os
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from onboard.model.collision_check import FreeJointCheck

ROADMAP_FORMAT = 1  # bump when the construction changes: old cache files are then ignored


@dataclass(frozen=True)
class RoadmapSettings:
    nodes: int = 1500
    neighbours: int = 10
    extra_edges: int = 2
    connect_tries: int = 12
    seed: int = 0
    build_budget_s: float = 60.0  # stop adding nodes after this long (the roadmap is still usable)


class _UnionFind:
    def __init__(self) -> None:
        self.parent: list[int] = []

    def add(self) -> int:
        self.parent.append(len(self.parent))
        return len(self.parent) - 1

    def find(self, i: int) -> int:
        p = self.parent
        while p[i] != i:
            p[i] = p[p[i]]
            i = p[i]
        return i

    def union(self, a: int, b: int) -> None:
        ra, rb = self.find(a), self.find(b)
        if ra != rb:
            self.parent[max(ra, rb)] = min(ra, rb)


class Roadmap:
    def __init__(self, nodes: np.ndarray, edges: np.ndarray, template: np.ndarray, free: np.ndarray,
                 key: str = "", build_s: float = 0.0, samples: int = 0) -> None:
        self.nodes = np.asarray(nodes, dtype=float)
        self.edges = np.asarray(edges, dtype=int).reshape(-1, 2)
        self.template = np.asarray(template, dtype=float)
        self.free = np.asarray(free, dtype=int)
        self.key = key
        self.build_s = build_s
        self.samples = samples
        uf = _UnionFind()
        for _ in range(len(self.nodes)):
            uf.add()
        self.adjacency: list[list[tuple[int, float]]] = [[] for _ in range(len(self.nodes))]
        # edge lengths in one numpy call (per edge it was most of a cached load: 0.2 s of GIL at start-up)
        lengths = np.linalg.norm(self.nodes[self.edges[:, 0]] - self.nodes[self.edges[:, 1]], axis=1) \
            if len(self.edges) else np.zeros(0)
        for (a, b), w in zip(self.edges.tolist(), lengths.tolist(), strict=True):
            uf.union(a, b)
            self.adjacency[a].append((b, w))
            self.adjacency[b].append((a, w))
        self.component = np.array([uf.find(i) for i in range(len(self.nodes))], dtype=int)
        labels, counts = np.unique(self.component, return_counts=True)
        self.component_sizes = dict(zip(labels.tolist(), counts.tolist(), strict=True))

    # ------------------------------------------------------------------ construction
    @classmethod
    def build(cls, check: FreeJointCheck, lower: np.ndarray, upper: np.ndarray, seeds: list[np.ndarray],
              settings: RoadmapSettings, step_rad: float, should_stop: Callable[[], bool] = lambda: False,
              key: str = "") -> Roadmap:
        """See the module docstring. ``check`` is the validity on the free joints (template included);
        ``lower``/``upper`` the sampling box of the free joints; ``seeds`` nodes to include first (presets)."""
        t0 = time.perf_counter()
        rng = np.random.default_rng(settings.seed)
        dim = len(lower)
        nodes = np.empty((settings.nodes, dim))
        uf = _UnionFind()
        edges: list[tuple[int, int]] = []
        n = 0
        samples = 0

        def add(x: np.ndarray) -> None:
            nonlocal n
            i = uf.add()
            nodes[i] = x
            if i:
                d = np.linalg.norm(nodes[:i] - x, axis=1)
                near = np.argsort(d)[: settings.neighbours]
                extra = 0
                for j in near.tolist():
                    same = uf.find(i) == uf.find(j)
                    if same and extra >= settings.extra_edges:
                        continue
                    if check.motion_ok(nodes[j], x, step_rad):
                        edges.append((j, i))
                        if same:
                            extra += 1
                        uf.union(i, j)
            n = i + 1

        for x in seeds:
            x = np.asarray(x, dtype=float)
            if n < settings.nodes and check(x):
                add(x)
        while n < settings.nodes and time.perf_counter() - t0 < settings.build_budget_s and not should_stop():
            batch = rng.uniform(lower, upper, size=(256, dim))
            for x in batch:
                samples += 1
                if check(x):
                    add(x)
                    if n >= settings.nodes:
                        break
        return cls(nodes[:n], np.array(edges, dtype=int), check.template, check.free, key,
                   time.perf_counter() - t0, samples)

    # ------------------------------------------------------------------ queries
    @property
    def n_components(self) -> int:
        return len(self.component_sizes)

    def matches(self, q: np.ndarray, tol: float = 1e-6) -> bool:
        """True if ``q``'s non-planning joints are the roadmap's template (its edges hold for ``q``)."""
        mask = np.ones(len(self.template), dtype=bool)
        mask[self.free] = False
        return bool(np.all(np.abs(np.asarray(q)[mask] - self.template[mask]) <= tol))

    def connect(self, x: np.ndarray, check: FreeJointCheck, step_rad: float, tries: int) -> list[int]:
        """Nodes (nearest first, at most one per component) that ``x`` reaches by a checked straight motion,
        trying the ``tries`` nearest nodes."""
        if not len(self.nodes):
            return []
        d = np.linalg.norm(self.nodes - x, axis=1)
        out: list[int] = []
        seen: set[int] = set()
        for j in np.argsort(d)[:tries].tolist():
            c = int(self.component[j])
            if c in seen:
                continue
            if check.motion_ok(x, self.nodes[j], step_rad):
                out.append(j)
                seen.add(c)
        return out

    def join(self, x: np.ndarray, check: FreeJointCheck, step_rad: float, tries: int, box=None,
             search_s: float = 0.0, nearest: int = 3) -> tuple[list[int], np.ndarray | None]:
        """(nodes, path): the nodes ``x`` reaches in a straight line (:meth:`connect`; path None), else, with a
        search box and time, the first of its ``nearest`` nodes RRT-Connect reaches from ``x`` within
        ``search_s`` in all ([node], waypoints from ``x`` to it): a start hemmed in near d0 or a wall joins
        the roadmap through a short search."""
        nodes = self.connect(x, check, step_rad, tries)
        if nodes or box is None or search_s <= 0.0 or not len(self.nodes):
            return nodes, None
        from onboard.planning.rrt_connect import plan_rrt_connect

        order = np.argsort(np.linalg.norm(self.nodes - x, axis=1))[:nearest].tolist()
        for j in order:
            out = plan_rrt_connect(box, x, self.nodes[j], check, step_rad, 1.0, 0.05, search_s / len(order))
            if out.solved:
                return [j], out.waypoints
        return [], None

    def components(self, nodes: list[int]) -> set[int]:
        return {int(self.component[j]) for j in nodes}

    def shortest_path(self, sources: list[int], targets: list[int]) -> list[int] | None:
        """Dijkstra from any of ``sources`` to any of ``targets`` (joint-space length); node indices."""
        goal = set(targets)
        dist = {s: 0.0 for s in sources}
        prev: dict[int, int] = {}
        heap = [(0.0, s) for s in sources]
        heapq.heapify(heap)
        while heap:
            d, u = heapq.heappop(heap)
            if d > dist.get(u, np.inf):
                continue
            if u in goal:
                path = [u]
                while path[-1] in prev:
                    path.append(prev[path[-1]])
                return path[::-1]
            for v, w in self.adjacency[u]:
                nd = d + w
                if nd < dist.get(v, np.inf):
                    dist[v] = nd
                    prev[v] = u
                    heapq.heappush(heap, (nd, v))
        return None

    # ------------------------------------------------------------------ cache
    def save(self, path: Path) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".tmp{os.getpid()}.npz")
        np.savez_compressed(tmp, nodes=self.nodes, edges=self.edges, template=self.template, free=self.free,
                            key=np.array(self.key), build_s=np.array(self.build_s),
                            samples=np.array(self.samples))
        tmp.replace(path)

    @classmethod
    def load(cls, path: Path, key: str) -> Roadmap | None:
        try:
            with np.load(path) as z:
                if str(z["key"]) != key:
                    return None
                return cls(z["nodes"], z["edges"], z["template"], z["free"], key, float(z["build_s"]),
                           int(z["samples"]))
        except (OSError, KeyError, ValueError):
            return None


def roadmap_key(parts: dict) -> str:
    """Hash of everything a roadmap depends on (model files, walls, thresholds, settings, format)."""
    text = json.dumps({**parts, "format": ROADMAP_FORMAT}, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:20]


def cache_dir() -> Path:
    base = os.environ.get("DUALARM_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "dualarm-teleop")
    return Path(base)


def cache_path(key: str) -> Path:
    return cache_dir() / f"roadmap-{key}.npz"


def settings_dict(settings: RoadmapSettings) -> dict:
    return asdict(settings)
