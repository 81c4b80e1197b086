"""The mission compiled to arrays: what stage 1, the schedule builder and the search read.

``compile_mission`` runs every whole-mission check (ids, references, capability, speed-0
robots, precedence cycles after task-level constraints are expanded, completability) and
raises one :class:`MissionError` that lists them all.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from pydantic import ValidationError

from . import qaf as qaf_registry
from .errors import Issue, MissionError
from .io import parse_mission
from .model import Criteria, LocRef, MissionFile, TreeNode
from .qaf import QAF

log = logging.getLogger(__name__)

_EPS = 1e-9


@dataclass
class Node:
    """A tree node: a task (``qaf`` set) or a leaf (``action`` >= 0)."""

    index: int
    id: str
    qaf: QAF | None
    children: list[int]
    action: int = -1
    parent: int = -1
    #: action indices in this subtree, in tree order
    actions: list[int] = field(default_factory=list)

    @property
    def is_leaf(self) -> bool:
        return self.action >= 0


@dataclass
class Problem:
    """A validated mission as flat arrays; indices are positions in ``action_ids``/``robot_ids``."""

    mission: MissionFile
    source: str
    action_ids: list[str]
    robot_ids: list[str]
    robot_types: list[str]
    loc_names: list[str]
    loc_xy: np.ndarray  # (L, 2)
    #: explicit distances (L, L) or an empty (0, 0) array for euclidean
    dist: np.ndarray
    duration: np.ndarray  # (A, R), NaN where the robot cannot do the action
    cost: np.ndarray  # (A, R), NaN where the robot cannot do the action
    quality: np.ndarray  # (A, R), NaN where the robot cannot do the action
    capable: np.ndarray  # (A, R) bool
    at: np.ndarray  # (A,) int32
    to: np.ndarray  # (A,) int32
    speed: np.ndarray  # (R,)
    power: np.ndarray  # (R,)
    start: np.ndarray  # (R,) int32
    end: np.ndarray  # (R,) int32, -1 where the robot need not return
    pred_ptr: np.ndarray  # CSR predecessors per action
    pred_idx: np.ndarray
    succ_ptr: np.ndarray
    succ_idx: np.ndarray
    nodes: list[Node]
    root: int
    criteria: tuple[float, float, float]  # (quality, makespan, cost), summing to 1
    #: actions that no robot present can do (they sit in branches that are never chosen)
    impossible: list[int] = field(default_factory=list)
    action_index: dict[str, int] = field(default_factory=dict)
    robot_index: dict[str, int] = field(default_factory=dict)
    node_index: dict[str, int] = field(default_factory=dict)
    #: for each action, the leaf node holding it
    leaf_of: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int32))
    #: locations with a capacity, and their capacities
    res_names: list[str] = field(default_factory=list)
    res_cap: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int32))
    #: units already held there when the plan starts (after a replan)
    res_init: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int32))
    #: CSR per action: capacity units taken at its start / given back at its finish
    claim_ptr: np.ndarray = field(default_factory=lambda: np.zeros(1, np.int32))
    claim_res: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int32))
    claim_amt: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int32))
    release_ptr: np.ndarray = field(default_factory=lambda: np.zeros(1, np.int32))
    release_res: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int32))
    release_amt: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int32))
    #: load picked up (+) or dropped (-) per action; payload per robot (inf: no limit)
    load: np.ndarray = field(default_factory=lambda: np.zeros(0))
    payload: np.ndarray = field(default_factory=lambda: np.zeros(0))
    #: when each robot is free to start (s), and the earliest start of each action (s)
    available: np.ndarray = field(default_factory=lambda: np.zeros(0))
    earliest: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def has_resources(self) -> bool:
        return self.res_cap.size > 0

    @property
    def n_actions(self) -> int:
        return len(self.action_ids)

    @property
    def n_robots(self) -> int:
        return len(self.robot_ids)

    @property
    def name(self) -> str:
        return self.mission.name

    def preds(self, a: int) -> np.ndarray:
        return self.pred_idx[self.pred_ptr[a] : self.pred_ptr[a + 1]]

    def succs(self, a: int) -> np.ndarray:
        return self.succ_idx[self.succ_ptr[a] : self.succ_ptr[a + 1]]

    def distance(self, i: int, j: int) -> float:
        if self.dist.size:
            return float(self.dist[i, j])
        dx = self.loc_xy[i, 0] - self.loc_xy[j, 0]
        dy = self.loc_xy[i, 1] - self.loc_xy[j, 1]
        return math.hypot(dx, dy)

    def travel_time(self, r: int, i: int, j: int) -> float:
        d = self.distance(i, j)
        if d <= _EPS:
            return 0.0
        s = self.speed[r]
        return d / s if s > 0 else math.inf

    def capable_robots(self, a: int) -> np.ndarray:
        return np.flatnonzero(self.capable[a])

    def with_robots(self, robot_ids: list[str]) -> Problem:
        """The same mission for a subset of its robots (a robot died), re-validated."""
        keep = set(robot_ids)
        data = self.mission.model_dump(mode="json", exclude_none=True)
        data["robots"] = [r for r in data["robots"] if r["id"] in keep]
        return compile_mission(data, self.source)


# --------------------------------------------------------------------------- compile


class _Checker:
    def __init__(self, source: str) -> None:
        self.source = source
        self.issues: list[Issue] = []

    def add(self, where: str, message: str) -> None:
        self.issues.append(Issue(f"{self.source}: {where}" if self.source else where, message))


def compile_mission(
    mission: MissionFile | dict[str, Any],
    source: str = "",
    criteria_override: dict[str, float] | None = None,
) -> Problem:
    """Check a mission as a whole and compile it; raises MissionError listing every problem."""
    mf = mission if isinstance(mission, MissionFile) else parse_mission(mission, source)
    ck = _Checker(source)

    # ---- locations
    loc_names: list[str] = []
    loc_xy: list[tuple[float, float]] = []
    loc_index: dict[str, int] = {}
    res_names: list[str] = []
    res_cap: list[int] = []
    res_init: list[int] = []
    for name, place in mf.locations.items():
        pt = place.xy
        loc_index[name] = len(loc_names)
        loc_names.append(name)
        loc_xy.append((float(pt[0]), float(pt[1])))
        if place.capacity is not None:
            res_names.append(name)
            res_cap.append(int(place.capacity))
            res_init.append(int(place.occupied))
            if place.occupied > place.capacity:
                ck.add(f"locations.{name}.occupied",
                       f"{place.occupied} units held but the capacity is {place.capacity}")
    res_index = {n: i for i, n in enumerate(res_names)}
    inline: dict[tuple[float, float], int] = {}

    def resolve(ref: LocRef, where: str) -> int:
        if isinstance(ref, str):
            if ref not in loc_index:
                ck.add(where, f"unknown location {ref!r}")
                return -1
            return loc_index[ref]
        key = (float(ref[0]), float(ref[1]))
        if key not in inline:
            inline[key] = len(loc_names)
            loc_names.append(f"@{key[0]:g},{key[1]:g}")
            loc_xy.append(key)
        return inline[key]

    # ---- robots
    robot_ids: list[str] = []
    seen_robot: set[str] = set()
    for i, r in enumerate(mf.robots):
        if r.id in seen_robot:
            ck.add(f"robots[{i}]({r.id})", f"duplicate robot id {r.id!r}")
        seen_robot.add(r.id)
        robot_ids.append(r.id)
    start = np.array([resolve(r.start, f"robots[{i}]({r.id}).start") for i, r in enumerate(mf.robots)], np.int32)
    end = np.array(
        [
            -1 if r.end is None else resolve(r.end, f"robots[{i}]({r.id}).end")
            for i, r in enumerate(mf.robots)
        ],
        np.int32,
    )
    speed = np.array([r.speed_mps for r in mf.robots], np.float64)
    power = np.array([r.power_w for r in mf.robots], np.float64)

    # ---- actions
    action_ids: list[str] = []
    action_index: dict[str, int] = {}
    for i, a in enumerate(mf.actions):
        if a.id in action_index:
            ck.add(f"actions[{i}]({a.id})", f"duplicate action id {a.id!r}")
            continue
        action_index[a.id] = len(action_ids)
        action_ids.append(a.id)
    n_a, n_r = len(action_ids), len(robot_ids)
    at = np.full(n_a, -1, np.int32)
    to = np.full(n_a, -1, np.int32)
    duration = np.full((n_a, n_r), np.nan)
    cost = np.full((n_a, n_r), np.nan)
    quality = np.full((n_a, n_r), np.nan)
    placed: set[str] = set()
    for i, a in enumerate(mf.actions):
        if a.id in placed:
            continue
        placed.add(a.id)
        k = action_index[a.id]
        at[k] = resolve(a.at, f"actions[{i}]({a.id}).at")
        to[k] = at[k] if a.to is None else resolve(a.to, f"actions[{i}]({a.id}).to")
        for j, r in enumerate(mf.robots):
            est = a.by.get(r.id) or a.by.get(r.type)
            if est is None:
                continue
            duration[k, j] = est.duration_s
            cost[k, j] = est.cost_kj
            quality[k, j] = a.quality if est.quality is None else est.quality

    xy = np.array(loc_xy, np.float64).reshape(-1, 2)
    dist = _explicit_distances(mf, loc_index, xy, ck)

    def distance(i: int, j: int) -> float:
        if i < 0 or j < 0:
            return 0.0
        if dist.size:
            return float(dist[i, j])
        return float(math.hypot(xy[i, 0] - xy[j, 0], xy[i, 1] - xy[j, 1]))

    # ---- speed-0 robots must never move
    for j, r in enumerate(mf.robots):
        if r.speed_mps > 0:
            continue
        if end[j] >= 0 and distance(start[j], end[j]) > _EPS:
            ck.add(f"robots[{j}]({r.id}).end", "a robot with speed 0 cannot travel to its end")
        for k in range(n_a):
            if np.isnan(duration[k, j]):
                continue
            if distance(start[j], at[k]) > _EPS:
                ck.add(
                    f"actions[{k}]({action_ids[k]})",
                    f"robot {r.id!r} has speed 0 at {loc_names[start[j]] if start[j] >= 0 else '?'} "
                    f"but would have to move to {loc_names[at[k]] if at[k] >= 0 else '?'}",
                )
            elif distance(at[k], to[k]) > _EPS:
                ck.add(
                    f"actions[{k}]({action_ids[k]})",
                    f"robot {r.id!r} has speed 0 but the action moves it to "
                    f"{loc_names[to[k]] if to[k] >= 0 else '?'}",
                )

    # ---- resources: location capacities claimed and released, robot payload
    claims: list[list[tuple[int, int]]] = [[] for _ in range(n_a)]
    releases: list[list[tuple[int, int]]] = [[] for _ in range(n_a)]
    load = np.zeros(n_a)
    earliest = np.zeros(n_a)
    placed_r: set[str] = set()
    for i, a in enumerate(mf.actions):
        if a.id in placed_r:
            continue
        placed_r.add(a.id)
        k = action_index[a.id]
        load[k] = a.load
        earliest[k] = a.earliest_s
        for field_name, amounts, out in (("claim", a.claim, claims), ("release", a.release,
                                                                      releases)):
            for loc, amt in amounts.items():
                where = f"actions[{i}]({a.id}).{field_name}.{loc}"
                if loc not in loc_index:
                    ck.add(where, f"unknown location {loc!r}")
                elif loc not in res_index:
                    ck.add(where, f"location {loc!r} has no capacity")
                elif amt > res_cap[res_index[loc]]:
                    ck.add(where, f"claims {amt} but {loc!r} holds at most "
                                  f"{res_cap[res_index[loc]]}")
                elif amt > 0:
                    out[k].append((res_index[loc], int(amt)))
    payload = np.array([math.inf if r.payload is None else r.payload for r in mf.robots])
    for k in range(n_a):
        if load[k] > 0:
            able = [j for j in range(n_r) if not np.isnan(duration[k, j])]
            if able and all(load[k] > payload[j] + _EPS for j in able):
                ck.add(f"actions({action_ids[k]}).load",
                       f"load {load[k]:g} exceeds the payload of every robot able to do it")
    claim_ptr, claim_res, claim_amt = _csr_weighted(claims)
    release_ptr, release_res, release_amt = _csr_weighted(releases)

    capable = ~np.isnan(duration)

    # ---- tree
    nodes: list[Node] = []
    node_index: dict[str, int] = {}
    leaf_of = np.full(n_a, -1, np.int32)

    def build(tn: TreeNode, path: str, parent: int) -> int:
        idx = len(nodes)
        if tn.is_leaf:
            name = str(tn.action)
            k = action_index.get(name, -1)
            if k < 0:
                ck.add(f"{path}", f"unknown action {name!r}")
            elif leaf_of[k] >= 0:
                ck.add(f"{path}", f"action {name!r} appears more than once in the tree")
                k = -1
            node = Node(idx, name, None, [], action=k, parent=parent)
            nodes.append(node)
            if k >= 0:
                leaf_of[k] = idx
                node.actions = [k]
            return idx
        tid = str(tn.id)
        if tid in node_index:
            ck.add(f"{path}({tid})", f"duplicate task id {tid!r}")
        elif tid in action_index:
            ck.add(f"{path}({tid})", f"task id {tid!r} is also an action id")
        try:
            q = qaf_registry.get(str(tn.q))
        except KeyError:
            ck.add(f"{path}({tid}).q", f"unknown quality accumulation function {tn.q!r} "
                   f"(known: {', '.join(qaf_registry.names())})")
            q = qaf_registry.get("AND")
        node = Node(idx, tid, q, [], parent=parent)
        nodes.append(node)
        node_index.setdefault(tid, idx)
        for c, child in enumerate(tn.children or []):
            ci = build(child, f"{path}.children[{c}]", idx)
            node.children.append(ci)
            node.actions.extend(nodes[ci].actions)
        return idx

    root = build(mf.tree, "tree", -1)
    for name, k in action_index.items():
        if leaf_of[k] < 0:
            ck.add(f"actions({name})", "action is not in the tree")

    # ---- precedence, expanded to action pairs
    def actions_of(name: str) -> list[int] | None:
        if name in action_index:
            return [action_index[name]]
        if name in node_index:
            return nodes[node_index[name]].actions
        return None

    pairs: dict[tuple[int, int], str] = {}
    for i, (a_name, b_name) in enumerate(mf.precedence):
        aa, bb = actions_of(a_name), actions_of(b_name)
        for nm, got in ((a_name, aa), (b_name, bb)):
            if got is None:
                ck.add(f"precedence[{i}]", f"unknown task or action {nm!r}")
        if aa is None or bb is None:
            continue
        if a_name == b_name:
            ck.add(f"precedence[{i}]", f"{a_name!r} cannot precede itself")
            continue
        for x in aa:
            for y in bb:
                if x == y:
                    ck.add(
                        f"precedence[{i}]",
                        f"{a_name!r} and {b_name!r} share action {action_ids[x]!r}: "
                        "it would have to finish before it starts",
                    )
                    break
                pairs.setdefault((x, y), f"[{a_name}, {b_name}]")
            else:
                continue
            break
    for node in nodes:  # SEQ-like QAFs: child i before child i+1
        if node.qaf is not None and node.qaf.sequential:
            for c1, c2 in zip(node.children, node.children[1:]):
                for x in nodes[c1].actions:
                    for y in nodes[c2].actions:
                        pairs.setdefault((x, y), f"{node.qaf.name} order of {node.id!r}")

    _report_cycles(n_a, pairs, action_ids, ck)

    pred_ptr, pred_idx = _csr(n_a, [(b, a) for (a, b) in pairs])
    succ_ptr, succ_idx = _csr(n_a, list(pairs))

    # ---- completability with the robots present
    impossible = [k for k in range(n_a) if not capable[k].any()]
    if nodes and not ck.issues:
        feasible = _feasible(nodes, capable)
        if not feasible[root]:
            missing: list[int] = []
            _why_infeasible(nodes, root, feasible, missing)
            robots = ", ".join(f"{r.id} ({r.type})" for r in mf.robots)
            for k in missing:
                keys = ", ".join(sorted(mf.actions[_action_pos(mf, action_ids[k])].by)) or "nobody"
                ck.add(
                    f"actions({action_ids[k]})",
                    f"no robot present can do it (by: {keys}; robots: {robots})",
                )
            ck.add(f"tree({nodes[root].id})", "the robots present cannot complete the mission")
        elif impossible:
            log.info("%d actions no robot present can do; their branches are never chosen",
                     len(impossible))

    # ---- criteria, with the caller's override validated like the file's own weights
    crit = mf.criteria
    if criteria_override:
        merged = {**crit.model_dump(), **{k: float(v) for k, v in criteria_override.items()}}
        try:
            crit = Criteria.model_validate(merged)
        except ValidationError as err:
            for e in err.errors():
                loc = ".".join(str(x) for x in e.get("loc", ()))
                ck.add(f"criteria{'.' + loc if loc else ''} (override)", str(e.get("msg")))

    if ck.issues:
        raise MissionError(ck.issues, source)
    return Problem(
        mission=mf,
        source=source,
        action_ids=action_ids,
        robot_ids=robot_ids,
        robot_types=[r.type for r in mf.robots],
        loc_names=loc_names,
        loc_xy=xy,
        dist=dist,
        duration=duration,
        cost=cost,
        quality=quality,
        capable=capable,
        at=at,
        to=to,
        speed=speed,
        power=power,
        start=start,
        end=end,
        pred_ptr=pred_ptr,
        pred_idx=pred_idx,
        succ_ptr=succ_ptr,
        succ_idx=succ_idx,
        nodes=nodes,
        root=root,
        criteria=crit.normalised(),
        impossible=impossible,
        action_index=action_index,
        robot_index={r: i for i, r in enumerate(robot_ids)},
        node_index=node_index,
        leaf_of=leaf_of,
        res_names=res_names,
        res_cap=np.array(res_cap, np.int32),
        res_init=np.array(res_init, np.int32),
        claim_ptr=claim_ptr,
        claim_res=claim_res,
        claim_amt=claim_amt,
        release_ptr=release_ptr,
        release_res=release_res,
        release_amt=release_amt,
        load=load,
        payload=payload,
        available=np.array([r.available_s for r in mf.robots], np.float64),
        earliest=earliest,
    )


def _action_pos(mf: MissionFile, aid: str) -> int:
    for i, a in enumerate(mf.actions):
        if a.id == aid:
            return i
    return 0


def _explicit_distances(
    mf: MissionFile, loc_index: dict[str, int], xy: np.ndarray, ck: _Checker
) -> np.ndarray:
    if mf.travel is None or not mf.travel.distances:
        return np.zeros((0, 0))
    n = xy.shape[0]
    diff = xy[:, None, :] - xy[None, :, :]
    dist = np.sqrt((diff**2).sum(axis=2))  # pairs not given stay euclidean
    for a, row in mf.travel.distances.items():
        if a not in loc_index:
            ck.add(f"travel.distances({a})", f"unknown location {a!r}")
            continue
        for b, d in row.items():
            if b not in loc_index:
                ck.add(f"travel.distances({a}).{b}", f"unknown location {b!r}")
                continue
            dist[loc_index[a], loc_index[b]] = d
            if mf.travel.symmetric:
                dist[loc_index[b], loc_index[a]] = d
    assert dist.shape == (n, n)
    return dist


def _csr(n: int, edges: list[tuple[int, int]]) -> tuple[np.ndarray, np.ndarray]:
    """Adjacency of ``edges`` (u -> v) as CSR: neighbours of u are idx[ptr[u]:ptr[u+1]]."""
    ptr = np.zeros(n + 1, np.int32)
    if not edges:
        return ptr, np.zeros(0, np.int32)
    e = np.array(sorted(set(edges)), np.int32)
    counts = np.bincount(e[:, 0], minlength=n)
    ptr[1:] = np.cumsum(counts)
    return ptr, e[:, 1].copy()


def _csr_weighted(rows: list[list[tuple[int, int]]]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    ptr = np.zeros(len(rows) + 1, np.int32)
    ptr[1:] = np.cumsum([len(r) for r in rows])
    idx = np.array([x for r in rows for x, _ in r], np.int32)
    amt = np.array([y for r in rows for _, y in r], np.int32)
    return ptr, idx, amt


def _report_cycles(
    n: int, pairs: dict[tuple[int, int], str], ids: list[str], ck: _Checker
) -> None:
    """Name the actions on a cycle in each strongly connected component (iterative Tarjan)."""
    adj: list[list[int]] = [[] for _ in range(n)]
    for a, b in pairs:
        adj[a].append(b)
    index = [-1] * n
    low = [0] * n
    on_stack = [False] * n
    stack: list[int] = []
    counter = 0
    for s in range(n):
        if index[s] >= 0:
            continue
        work = [(s, 0)]
        while work:
            v, pi = work.pop()
            if pi == 0:
                index[v] = low[v] = counter
                counter += 1
                stack.append(v)
                on_stack[v] = True
            recurse = False
            for i in range(pi, len(adj[v])):
                w = adj[v][i]
                if index[w] < 0:
                    work.append((v, i + 1))
                    work.append((w, 0))
                    recurse = True
                    break
                if on_stack[w]:
                    low[v] = min(low[v], index[w])
            if recurse:
                continue
            if low[v] == index[v]:
                comp = []
                while True:
                    w = stack.pop()
                    on_stack[w] = False
                    comp.append(w)
                    if w == v:
                        break
                if len(comp) > 1:
                    cyc = _cycle_in(set(comp), adj, comp[-1])
                    names = " -> ".join(ids[x] for x in cyc + [cyc[0]])
                    origins = sorted({pairs[(cyc[i], cyc[(i + 1) % len(cyc)])] for i in range(len(cyc))})
                    ck.add("precedence", f"cycle {names} (from {', '.join(origins)})")
            if work:
                u, _ = work[-1]
                low[u] = min(low[u], low[v])


def _cycle_in(comp: set[int], adj: list[list[int]], s: int) -> list[int]:
    """A simple cycle through ``s`` inside one strongly connected component (BFS back to s)."""
    prev = {s: -1}
    queue = [s]
    for v in queue:
        for w in adj[v]:
            if w not in comp:
                continue
            if w == s:
                path = [v]
                while prev[path[-1]] != -1:
                    path.append(prev[path[-1]])
                return path[::-1]
            if w not in prev:
                prev[w] = v
                queue.append(w)
    return [s]


def _feasible(nodes: list[Node], capable: np.ndarray) -> list[bool]:
    out = [False] * len(nodes)
    for node in reversed(nodes):  # children come after their parent in build order
        if node.is_leaf:
            out[node.index] = bool(capable[node.action].any())
        elif node.qaf is not None:
            possible = sum(out[c] for c in node.children)
            out[node.index] = node.qaf.feasible(len(node.children), possible)
    return out


def _why_infeasible(nodes: list[Node], i: int, feasible: list[bool], out: list[int]) -> None:
    node = nodes[i]
    if node.is_leaf:
        out.append(node.action)
        return
    for c in node.children:
        if not feasible[c]:
            _why_infeasible(nodes, c, feasible, out)
