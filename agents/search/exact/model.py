"""The built model (:class:`CpsatModel`) and how plans are read out of its solutions."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mission.problem import Problem
from mission.schedule import OK, Schedule

from .backend import Lit


@dataclass
class RobotPart:
    """One robot's sequencing: a circuit over a depot and its actions, a no-overlap of its
    intervals (a robot that never travels) or nothing (idle)."""

    robot: int
    mode: str  # "circuit", "nooverlap" or "idle"
    actions: list[int]
    #: circuit arcs (tail, head, literal); node 0 is the depot, actions[i] is node i + 1
    arcs: list[tuple[int, int, Any]] = field(default_factory=list)
    arc_index: dict[tuple[int, int], int] = field(default_factory=dict)

    def add_arc(self, tail: int, head: int, lit: Any) -> None:
        self.arc_index[(tail, head)] = len(self.arcs)
        self.arcs.append((tail, head, lit))


@dataclass
class CpsatModel:
    """The built model, with what is needed to hint it and to read plans out of solutions."""

    problem: Problem
    model: Any
    mode: str  # "weighted", "makespan" or "cost"
    unit: float
    #: scalarised objective = (integer objective + obj_offset) / obj_scale
    obj_scale: float
    obj_offset: int
    w_makespan: float
    w_cost: float
    node_lit: list[Lit]
    done: list[Lit]
    x: dict[tuple[int, int], Lit]
    start: list[Any]
    makespan: Any
    parts: list[RobotPart]
    #: (A, R) durations in units, -1 where incapable
    dur: np.ndarray
    #: per robot, travel in units: (A, A) to[a] -> at[b]; (A,) start -> at[a]; (A + 1,)
    #: to[a] -> end and (last) start -> end
    trav: list[np.ndarray]
    start_trav: list[np.ndarray]
    end_trav: list[np.ndarray]
    topo_rank: np.ndarray
    pruned: bool
    bound_slack_units: float
    n_arcs: int = 0
    #: variables that the hint must fill in besides the above: (var, kind, a, b)
    aux_hints: list[tuple[Any, str, int, int]] = field(default_factory=list)
    finish_var: dict[int, Any] = field(default_factory=dict)
    load_var: dict[int, Any] = field(default_factory=dict)
    load_units: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    sym_groups: list[list[int]] = field(default_factory=list)
    sym_actions: list[list[int]] = field(default_factory=list)
    capacity_kind: dict[str, str] = field(default_factory=dict)
    hinted: bool = False

    # ------------------------------------------------------------------ decoding

    def _val(self, values: np.ndarray, lit: Lit) -> bool:
        if lit is True or lit is False:
            return bool(lit)
        idx = lit.index
        return bool(values[idx]) if idx >= 0 else not bool(values[-idx - 1])

    def routes_from(self, values: np.ndarray) -> list[list[int]]:
        """Per-robot order of a solution, from the values of all variables (proto order)."""
        routes: list[list[int]] = [[] for _ in range(self.problem.n_robots)]
        for part in self.parts:
            r = part.robot
            if part.mode == "nooverlap":
                mine = [a for a in part.actions if self._val(values, self.x[(a, r)])]
                mine.sort(key=lambda a: (int(values[self.start[a].index]), int(self.dur[a, r]),
                                         int(self.topo_rank[a])))
                routes[r] = mine
            elif part.mode == "circuit":
                succ = {u: v for u, v, lit in part.arcs if u != v and self._val(values, lit)}
                node = succ.get(0, 0)
                route: list[int] = []
                while node != 0 and len(route) <= len(part.actions):
                    route.append(part.actions[node - 1])
                    node = succ.get(node, 0)
                routes[r] = route
        return routes

    def times_schedule(self, values: np.ndarray, routes: list[list[int]]) -> Schedule:
        """The plan with the solver's own start times (true durations, travels and costs)."""
        p = self.problem
        n_a = p.n_actions
        start = np.zeros(n_a)
        finish = np.zeros(n_a)
        travel = np.zeros(n_a)
        entry_cost = np.zeros(n_a)
        makespan = 0.0
        total = 0.0
        peak_load = np.zeros(p.n_robots)
        for r, rt in enumerate(routes):
            loc = int(p.start[r])
            f = 0.0
            carried = 0.0
            for a in rt:
                tr = p.travel_time(r, loc, int(p.at[a]))
                start[a] = int(values[self.start[a].index]) * self.unit
                finish[a] = start[a] + float(p.duration[a, r])
                travel[a] = tr
                entry_cost[a] = float(p.cost[a, r]) + tr * p.power[r] / 1000.0
                total += entry_cost[a]
                loc, f = int(p.to[a]), float(finish[a])
                if p.load.size:
                    carried += float(p.load[a])
                    peak_load[r] = max(peak_load[r], carried)
            if p.end[r] >= 0:
                tr = p.travel_time(r, loc, int(p.end[r]))
                f += tr
                total += tr * p.power[r] / 1000.0
            makespan = max(makespan, f)
        peaks = _peaks(p, routes, start, finish)
        return Schedule(OK, makespan, total, [list(rt) for rt in routes], start, finish, travel,
                        entry_cost, peaks, peak_load)

    def objective_of(self, makespan: float, cost: float) -> float:
        """The model's objective, in scalarised units, of a plan's true makespan and cost."""
        return self.w_makespan * makespan + self.w_cost * cost


def _peaks(p: Problem, routes: list[list[int]], start: np.ndarray,
           finish: np.ndarray) -> np.ndarray:
    """Each location's highest occupancy under these start and finish times."""
    peaks = np.zeros(p.res_cap.size, np.int32)
    if p.res_cap.size:
        events: list[tuple[float, int, int, int]] = []
        for rt in routes:
            for a in rt:
                for e in range(p.claim_ptr[a], p.claim_ptr[a + 1]):
                    events.append((float(start[a]), 1, int(p.claim_res[e]), int(p.claim_amt[e])))
                for e in range(p.release_ptr[a], p.release_ptr[a + 1]):
                    events.append((float(finish[a]), 0, int(p.release_res[e]),
                                   -int(p.release_amt[e])))
        occ = np.zeros(p.res_cap.size, np.int64)
        for _, _, j, d in sorted(events):
            occ[j] += d
            peaks[j] = max(peaks[j], occ[j])
    return peaks
