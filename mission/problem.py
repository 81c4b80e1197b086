"""The mission compiled to arrays: what stage 1, the schedule builder and the search read.

``compile_mission`` runs every whole-mission check (ids, references, capability,
reachability, precedence cycles after task-level constraints are expanded, completability)
together with the schema's own, and raises one :class:`MissionError` that lists them all.
Its parts live in :mod:`mission.compiler`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import ValidationError

from .compiler.actions import Actions, compile_actions, compile_resources, drop_unreachable
from .compiler.checks import EPS, Checker
from .compiler.places import Places, compile_places, finish
from .compiler.precedence import compile_precedence
from .compiler.robots import Robots, check_ends, check_limits, compile_robots
from .compiler.tree import Node, Tree, check_completable, compile_tree
from .errors import Issue, MissionError
from .io import parse_partial, read_mission_data
from .model import Criteria, MissionFile

__all__ = ["Node", "Problem", "compile_mission"]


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
    #: each robot's working-time limit from ``available`` to its return (s; inf or empty:
    #: none)
    max_busy: np.ndarray = field(default_factory=lambda: np.zeros(0))
    #: what is valid but probably not meant (a branch that can never be chosen)
    warnings: list[Issue] = field(default_factory=list)

    @property
    def has_limits(self) -> bool:
        """Some robot has a working-time limit (``max_busy``)."""
        return bool(self.max_busy.size and np.isfinite(self.max_busy).any())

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
        if d <= EPS:
            return 0.0
        s = self.speed[r]
        return d / s if s > 0 else math.inf

    def capable_robots(self, a: int) -> np.ndarray:
        return np.flatnonzero(self.capable[a])

    @cached_property
    def least_trip(self) -> np.ndarray:
        """Per action, the shortest time any robot able to do it needs for it alone (from its
        start, the action, back to its end; 0 if nobody can): what a working-time limit
        weighs against. Cached: the search orders actions by it at every step."""
        trips = np.full(self.n_actions, math.inf)
        for r in range(self.n_robots):
            able = self.capable[:, r]
            if not able.any():
                continue
            go = self._travel_times(r, int(self.start[r]), self.at, outward=True)
            end = int(self.end[r])
            back = (np.zeros(self.n_actions) if end < 0
                    else self._travel_times(r, end, self.to, outward=False))
            trip = go + np.where(able, self.duration[:, r], 0.0) + back
            trips = np.where(able, np.minimum(trips, trip), trips)
        trips[~self.capable.any(axis=1)] = 0.0
        return trips

    def _travel_times(self, r: int, i: int, js: np.ndarray, outward: bool) -> np.ndarray:
        """``travel_time`` of robot ``r`` from place ``i`` to each of ``js`` (or from each of
        ``js`` to ``i``), for many places at once."""
        if self.dist.size:
            d = self.dist[i, js] if outward else self.dist[js, i]
        else:
            d = np.hypot(self.loc_xy[js, 0] - self.loc_xy[i, 0],
                         self.loc_xy[js, 1] - self.loc_xy[i, 1])
        s = float(self.speed[r])
        with np.errstate(divide="ignore"):
            t = d / s if s > 0 else np.full(d.shape, math.inf)
        return np.where(d <= EPS, 0.0, t)


# --------------------------------------------------------------------------- compile


def compile_mission(
    mission: MissionFile | dict[str, Any] | str | Path,
    source: str = "",
    criteria_override: dict[str, float] | None = None,
) -> Problem:
    """Check a mission as a whole and compile it; raises MissionError listing every problem.

    A path (str or Path) is read as a JSON or YAML mission file. A dict is validated first;
    if the schema fails, the parts that did parse are still checked, so schema and
    whole-mission problems come in one list."""
    if isinstance(mission, (str, Path)):
        source = source or str(mission)
        mission = read_mission_data(mission)
    ck = Checker(source)
    if isinstance(mission, MissionFile):
        mf = mission
    else:
        mf, schema_issues, ck.broken = parse_partial(mission, source)
        ck.issues += schema_issues
        ck.partial = bool(schema_issues)
    places = compile_places(mf, ck)
    robots = compile_robots(mf, places, ck)
    acts = compile_actions(mf, places, robots, ck)
    finish(mf, places, ck)
    check_ends(mf, robots, places, ck)
    drop_unreachable(acts, robots, places)
    compile_resources(mf, acts, places, robots, ck)
    check_limits(mf, robots, acts, places, ck)
    tree = compile_tree(mf, acts, ck)
    prec = compile_precedence(mf, acts, tree, ck)
    check_completable(mf, tree, acts, ck)
    crit = _criteria(mf.criteria, criteria_override, ck)
    if ck.issues:
        raise MissionError(ck.issues, source)
    return _assemble(mf, source, places, robots, acts, tree, prec, crit, ck.warnings)


def _criteria(crit: Criteria, override: dict[str, float] | None, ck: Checker) -> Criteria:
    """The file's weights with the caller's override, validated like the file's own."""
    if not override:
        return crit
    merged = {**crit.model_dump(), **{k: float(v) for k, v in override.items()}}
    try:
        return Criteria.model_validate(merged)
    except ValidationError as err:
        for e in err.errors():
            loc = ".".join(str(x) for x in e.get("loc", ()))
            ck.add(f"criteria{'.' + loc if loc else ''} (override)", str(e.get("msg")))
    return crit


def _assemble(
    mf: MissionFile, source: str, places: Places, robots: Robots, acts: Actions, tree: Tree,
    prec: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray], crit: Criteria,
    warnings: list[Issue],
) -> Problem:
    capable = acts.capable
    pred_ptr, pred_idx, succ_ptr, succ_idx = prec
    return Problem(
        mission=mf, source=source,
        action_ids=acts.ids, robot_ids=robots.ids, robot_types=robots.types,
        loc_names=places.names, loc_xy=places.xy, dist=places.dist,
        duration=acts.duration, cost=acts.cost, quality=acts.quality, capable=capable,
        at=acts.at, to=acts.to,
        speed=robots.speed, power=robots.power, start=robots.start, end=robots.end,
        pred_ptr=pred_ptr, pred_idx=pred_idx, succ_ptr=succ_ptr, succ_idx=succ_idx,
        nodes=tree.nodes, root=tree.root,
        criteria=crit.normalised(),
        impossible=[k for k in range(len(acts.ids)) if not capable[k].any()],
        action_index=acts.index, robot_index=robots.index, node_index=tree.index,
        leaf_of=tree.leaf_of,
        res_names=places.res_names,
        res_cap=np.array(places.res_cap, np.int32),
        res_init=np.array(places.res_init, np.int32),
        claim_ptr=acts.claim[0], claim_res=acts.claim[1], claim_amt=acts.claim[2],
        release_ptr=acts.release[0], release_res=acts.release[1],
        release_amt=acts.release[2],
        load=acts.load, payload=robots.payload,
        available=robots.available, earliest=acts.earliest, max_busy=robots.max_busy,
        warnings=warnings,
    )
