"""Exact baseline: the whole mission as one CP-SAT model (optional extra ``mrplan[exact]``).

``solve_cpsat(problem, time_limit, seed, workers, hint_routes, log_progress) -> Result`` solves
the same problem as the CBM, decomposition included, and returns its best plan with CP-SAT's
bound. The plan is rebuilt by the project's own schedule builder (``Evaluator.schedule``) from
the solver's per-robot order, so plan format and validity rules are shared exactly. (With
location capacities the builder's list scheduling can place the claims of several robots in
another order than the solver did; if that makes the rebuilt plan worse or blocks it, the plan
keeps the solver's own start times instead, which satisfy the same rules;
``stats["decode"]`` says which.)

The model
---------
* **Tree**: one literal per tree node, "done". The root is done. AND-like nodes (every
  completable child needed: AND, SEQ) share their literal with their children. Otherwise
  ``min_children * done(parent) <= sum(done(children)) <= max_children * done(parent)``
  (XOR: exactly one child when the parent is done, none when not; OR: at least one).
  Children nobody present can complete are "not done".
* **Assignment**: per action and capable robot a presence literal ``x[a, r]``;
  ``sum_r x[a, r] == done(a)``. One start variable ``S[a]`` per action, its finish
  ``S[a] + sum_r dur[a, r] * x[a, r]``; ``S[a] == 0`` when the action is not done.
* **Sequencing**: per robot that moves, ``AddCircuit`` over a depot node and the robot's
  capable actions, with arc literals. Arc depot->a: ``S[a] >= travel(start, at[a])``; arc
  a->b: ``S[b] >= S[a] + dur[a, r] + travel(to[a], at[b])``; arc a->depot: the return to
  ``end`` (makespan and cost) for a robot that has one; self-loop on a: ``not x[a, r]``; depot
  self-loop: the robot stays idle (with an ``end``, it still drives start->end). Arcs a->b
  where b is a direct predecessor of a are left out. A robot that never travels (the
  stationary arm) gets a ``NoOverlap`` of optional intervals instead (exact for it, and much
  smaller). (A redundant ``NoOverlap`` on the circuit robots, ``redundant_no_overlap``, made
  the search worse on the greenhouse and is off.)
* **Precedence**: ``S[b] >= finish(a)`` enforced by ``done(a) and done(b)``: pairs whose two
  ends are not both chosen are ignored, as in the schedule builder.
* **Location capacities** (``claim`` at an action's start, ``release`` at its finish):
  when every claim of a location pairs with exactly one release that is chosen with it and
  follows it through precedence (the greenhouse's delivery ``o`` and return ``i`` of a
  plant), a ``Cumulative`` of the intervals claim-start..release-finish; otherwise a
  ``Reservoir`` of all its claims and releases, in ``[-all releases, capacity]``.
* **Payload** (``load`` per action): a running-load variable per action, carried along the
  circuit arcs, within ``[0, payload]`` of the robot that does it.
* **Objectives**: makespan ``M >= finish(a)`` for done actions and ``>=`` each return to
  ``end``; per robot ``M >=`` the sum of its durations and travels (a redundant load cut for
  the LP). Cost = action costs + travel time x power / 1000. Both are combined with the
  Evaluator's scalarisation (``Evaluator(problem).weights``), scaled to integers; with
  makespan-only criteria (cost weight 0) the objective is the makespan alone, with cost-only
  criteria the cost alone (the Evaluator's 1e-6 tie-break weights are dropped there).
* **Identical robots** (same capabilities, estimates, start, end, speed, power, payload): the
  j-th mandatory action they can do may only go to the first j+1 of them (valid symmetry
  breaking; the hint is renamed to match).
* **Time** is in integer units of ``time_unit_s`` (10 ms; 1 ms searched worse on the
  greenhouse at 30 s, with the same bound up to the slack). Durations and travels are rounded
  UP, so the solver's own times always make a valid plan of the true problem (and, without
  capacities, the rebuilt plan is never longer than the model says). The bound is lowered by the worst-case rounding slack so that
  it stays a valid bound of the true problem (``stats["bound_slack_s"]`` /
  ``stats["bound_slack"]``).
* **Size**: when the circuits would exceed ``max_arcs`` arcs, each robot keeps only the
  arcs to and from its nearest actions (plus the hint's); the model is then a restriction,
  its status is never "optimal" and no bound is reported (``stats["pruned"]``).

The greedy plan (``solve_greedy``), or ``hint_routes``, is given to CP-SAT as a complete
solution hint (its discrete choices and its times in model units), so the search always
starts from a valid plan; if CP-SAT has no solution of its own when time runs out (still
presolving a large model), that plan is returned (``stats["decode"] == "hint"``).
"""

from __future__ import annotations

import heapq
import logging
import math
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mission.problem import Problem
from mission.result import Result
from mission.schedule import OK, Evaluator, Schedule

try:  # the optional extra
    from ortools.sat.python import cp_model as _cp
except ImportError as _exc:  # pragma: no cover - exercised only without the extra
    _cp = None  # type: ignore[assignment]
    _IMPORT_ERROR: ImportError | None = _exc
else:
    _IMPORT_ERROR = None

log = logging.getLogger(__name__)

__all__ = ["solve_cpsat", "build_model", "CpsatModel", "available", "INSTALL_HINT"]

INSTALL_HINT = ("the CP-SAT solver needs the exact extra: pip install 'mrplan[exact]' "
                "(ortools>=9.10)")

#: magnitude the scalarised (weighted or cost) objective is scaled to, as an integer
_OBJ_SCALE = 1e12
#: values within this many units of an integer are that integer (float noise, not rounding)
_SNAP = 1e-6
_BIG = np.iinfo(np.int64).max // 4
#: above this many circuit arcs CP-SAT is told to presolve lightly (the greenhouse has 3,362)
_LARGE_ARCS = 10_000

Lit = Any  # True, False or a CP-SAT literal


def available() -> bool:
    """Whether OR-Tools (the ``exact`` extra) is installed."""
    return _cp is not None


def _require() -> None:
    if _cp is None:
        raise ImportError(f"{INSTALL_HINT} ({_IMPORT_ERROR})")


def _ceil_units(v: np.ndarray) -> np.ndarray:
    """Round up to integers, except values that already are integers up to float noise."""
    v = np.asarray(v, np.float64)
    n = np.round(v)
    return np.where(np.abs(v - n) <= _SNAP, n, np.ceil(v)).astype(np.int64)


def _is_var(x: Lit) -> bool:
    return x is not True and x is not False


# --------------------------------------------------------------------------- the model


@dataclass
class _RobotPart:
    robot: int
    mode: str  # "circuit", "nooverlap" or "idle"
    actions: list[int]
    #: circuit arcs (tail, head, literal); node 0 is the depot, actions[i] is node i + 1
    arcs: list[tuple[int, int, Any]] = field(default_factory=list)
    arc_index: dict[tuple[int, int], int] = field(default_factory=dict)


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
    parts: list[_RobotPart]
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
    #: variables that the hint must fill in besides the above: var index -> callable(ctx)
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
        return Schedule(OK, makespan, total, [list(rt) for rt in routes], start, finish, travel,
                        entry_cost, peaks, peak_load)

    def objective_of(self, makespan: float, cost: float) -> float:
        """The model's objective, in scalarised units, of a plan's true makespan and cost."""
        return self.w_makespan * makespan + self.w_cost * cost


def _distances(problem: Problem) -> np.ndarray:
    if problem.dist.size:
        return np.asarray(problem.dist, np.float64)
    xy = problem.loc_xy
    diff = xy[:, None, :] - xy[None, :, :]
    return np.sqrt((diff**2).sum(axis=2))


def _robot_travel(d: np.ndarray, speed: float) -> np.ndarray:
    """Seconds between all locations for one robot (0 at zero distance, inf if it can't move)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t = d / speed if speed > 0 else np.full_like(d, np.inf)
    return np.where(d <= 1e-9, 0.0, t)


def _node_feasible(problem: Problem) -> list[bool]:
    out = [False] * len(problem.nodes)
    for node in reversed(problem.nodes):  # children come after their parent
        if node.is_leaf:
            out[node.index] = bool(problem.capable[node.action].any())
        elif node.qaf is not None:
            possible = sum(out[c] for c in node.children)
            out[node.index] = node.qaf.feasible(len(node.children), possible)
    return out


def _topo_rank(problem: Problem) -> np.ndarray:
    n = problem.n_actions
    indeg = np.diff(problem.pred_ptr).astype(np.int64)
    ready = [a for a in range(n) if indeg[a] == 0]
    rank = np.zeros(n, np.int64)
    k = 0
    while ready:
        a = ready.pop()
        rank[a] = k
        k += 1
        for b in problem.succs(a):
            indeg[b] -= 1
            if indeg[b] == 0:
                ready.append(int(b))
    return rank


def _load_scale(loads: np.ndarray) -> int:
    for k in range(7):
        s = 10**k
        if np.all(np.abs(loads * s - np.round(loads * s)) <= 1e-9 * max(1.0, s)):
            return s
    return 10**6


def build_model(
    problem: Problem,
    hint_routes: Sequence[Sequence[int]] | None = None,
    time_unit_s: float = 0.01,
    max_arcs: int = 300_000,
    neighbours: int = 24,
    symmetry_breaking: bool = True,
    redundant_no_overlap: bool = False,
    load_cuts: bool = True,
) -> CpsatModel:
    """The CP-SAT model of ``problem`` (see the module doc), hinted with ``hint_routes``."""
    _require()
    cp = _cp
    assert cp is not None
    p = problem
    n_a, n_r = p.n_actions, p.n_robots
    u = float(time_unit_s)
    m = cp.CpModel()
    TRUE, FALSE = True, False

    # ---------------------------------------------------------------- objective weights
    _, w_m_raw, w_c_raw = p.criteria
    if w_c_raw <= 0 < w_m_raw:
        mode, wm, wc = "makespan", 1.0, 0.0
    elif w_m_raw <= 0 < w_c_raw:
        mode, wm, wc = "cost", 0.0, 1.0
    else:
        mode = "weighted"
        wm, wc = Evaluator(p).weights

    # ---------------------------------------------------------------- durations, travel
    dur_f = np.where(p.capable, p.duration, 0.0) / u
    dur = np.where(p.capable, _ceil_units(dur_f), -1)
    max_dur_err = float(np.max(np.where(p.capable, dur - dur_f, 0.0), initial=0.0))
    dist = _distances(p)
    at, to = p.at.astype(np.int64), p.to.astype(np.int64)
    trav, trav_s, start_trav, start_trav_s, end_trav, end_trav_s = [], [], [], [], [], []
    max_trav_err = 0.0
    for r in range(n_r):
        t = _robot_travel(dist, float(p.speed[r]))
        tt = t[np.ix_(to, at)]
        st = t[p.start[r], at]
        et = (np.append(t[to, p.end[r]], t[p.start[r], p.end[r]]) if p.end[r] >= 0
              else np.zeros(n_a + 1))
        conv = []
        for arr in (tt, st, et):
            fin = np.isfinite(arr)
            iu = np.where(fin, _ceil_units(np.where(fin, arr / u, 0.0)), _BIG)
            err = np.where(fin, iu - np.where(fin, arr / u, 0.0), 0.0)
            max_trav_err = max(max_trav_err, float(err.max(initial=0.0)))
            conv.append(iu)
        trav.append(conv[0])
        start_trav.append(conv[1])
        end_trav.append(conv[2])
        trav_s.append(tt)
        start_trav_s.append(st)
        end_trav_s.append(et)

    # ---------------------------------------------------------------- tree literals
    feasible = _node_feasible(p)
    node_lit: list[Lit] = [FALSE] * len(p.nodes)
    node_lit[p.root] = TRUE if feasible[p.root] else FALSE
    done: list[Lit] = [FALSE] * n_a
    for node in p.nodes:  # parents come before their children
        lit = node_lit[node.index]
        if node.is_leaf:
            done[node.action] = lit
            continue
        if lit is FALSE:
            continue
        assert node.qaf is not None
        n = len(node.children)
        lo, hi = node.qaf.min_children(n), min(node.qaf.max_children(n), n)
        ok = [c for c in node.children if feasible[c]]
        if lo >= len(ok) and hi >= len(ok):  # every completable child is needed
            if lo > len(ok):  # cannot be completed (the parent only chooses it if it can)
                if _is_var(lit):
                    m.add(lit == 0)
                continue
            for c in ok:
                node_lit[c] = lit
            continue
        child = [m.new_bool_var(f"done[{p.nodes[c].id}]") for c in ok]
        for c, v in zip(ok, child):
            node_lit[c] = v
        if lit is TRUE:
            if lo == hi == 1:
                m.add_exactly_one(child)
            else:
                m.add(sum(child) >= lo)
                m.add(sum(child) <= hi)
        else:
            m.add(sum(child) >= lo * lit)
            m.add(sum(child) <= hi * lit)

    # ---------------------------------------------------------------- assignment
    x: dict[tuple[int, int], Lit] = {}
    caps: list[list[int]] = []
    for a in range(n_a):
        rs = [int(r) for r in np.flatnonzero(p.capable[a])] if done[a] is not FALSE else []
        caps.append(rs)
        if not rs:
            if _is_var(done[a]):
                m.add(done[a] == 0)
            done[a] = FALSE
            continue
        if len(rs) == 1:
            x[(a, rs[0])] = done[a]
            continue
        lits = [m.new_bool_var(f"x[{p.action_ids[a]},{p.robot_ids[r]}]") for r in rs]
        for r, v in zip(rs, lits):
            x[(a, r)] = v
        if done[a] is TRUE:
            m.add_exactly_one(lits)
        else:
            m.add(sum(lits) == done[a])
    possible = [a for a in range(n_a) if caps[a]]
    robot_actions = [[a for a in possible if r in caps[a]] for r in range(n_r)]

    # horizon: a semi-active schedule never lasts longer than all possible work in series
    worst = np.zeros(n_a, np.int64)
    for r in range(n_r):
        acts = robot_actions[r]
        if not acts:
            continue
        sub = trav[r][np.ix_(acts, acts)]
        tin = np.where(sub < _BIG, sub, 0).max(axis=0)
        s_in = np.where(start_trav[r][acts] < _BIG, start_trav[r][acts], 0)
        worst[acts] = np.maximum(worst[acts], dur[acts, r] + np.maximum(tin, s_in))
    ends = [int(v) for r in range(n_r) for v in end_trav[r] if v < _BIG]
    horizon = max(int(worst.sum()) + max(ends, default=0), 1)

    # ---------------------------------------------------------------- times
    start = [m.new_int_var(0, horizon if caps[a] else 0, f"S[{p.action_ids[a]}]")
             for a in range(n_a)]
    finish: list[Any] = []
    for a in range(n_a):
        if not caps[a]:
            finish.append(start[a])
        elif len(caps[a]) == 1:
            finish.append(start[a] + int(dur[a, caps[a][0]]))
        else:
            finish.append(start[a] + cp.LinearExpr.weighted_sum(
                [x[(a, r)] for r in caps[a]], [int(dur[a, r]) for r in caps[a]]))
        if _is_var(done[a]):
            m.add(start[a] == 0).only_enforce_if(~done[a])
    makespan = m.new_int_var(0, horizon, "makespan")
    finish_var: dict[int, Any] = {}

    def affine_finish(a: int) -> Any:
        """finish(a) as something CP-SAT accepts where an affine expression is needed."""
        if len(caps[a]) <= 1:
            return finish[a]
        if a not in finish_var:
            v = m.new_int_var(0, horizon, f"F[{p.action_ids[a]}]")
            m.add(v == finish[a])
            finish_var[a] = v
        return finish_var[a]

    def enforce(ct: Any, *lits: Lit) -> None:
        vs = [v for v in lits if _is_var(v)]
        if vs:
            ct.only_enforce_if(vs)

    for a in possible:
        enforce(m.add(makespan >= finish[a]), done[a])

    # ---------------------------------------------------------------- precedence
    for b in possible:
        for a in p.preds(b):
            a = int(a)
            if caps[a]:
                enforce(m.add(start[b] >= finish[a]), done[a], done[b])

    # ---------------------------------------------------------------- location capacities
    aux_hints: list[tuple[Any, str, int, int]] = []
    capacity_kind: dict[str, str] = {}
    for j, name in enumerate(p.res_names):
        cap = int(p.res_cap[j])
        claims = [(a, int(p.claim_amt[e])) for a in possible
                  for e in range(p.claim_ptr[a], p.claim_ptr[a + 1]) if p.claim_res[e] == j]
        releases = [(b, int(p.release_amt[e])) for b in possible
                    for e in range(p.release_ptr[b], p.release_ptr[b + 1]) if p.release_res[e] == j]
        if not claims:
            continue
        pairs = _pair_claims(p, claims, releases, done)
        if pairs is not None:
            capacity_kind[name] = "cumulative"
            ivs, dem = [], []
            for a, b, amt in pairs:
                lit = done[a]
                if a == b:
                    lo_size = min(int(dur[a, r]) for r in caps[a])
                    # a zero-length hold still counts at its instant: one unit, conservatively
                    size = m.new_int_var(max(lo_size, 1), horizon, f"hold[{a}]")
                    if lo_size == 0:
                        m.add(size >= finish[a] - start[a])
                    else:
                        m.add(size == finish[a] - start[a])
                    end = start[a] + size
                    aux_hints.append((size, "self", a, a))
                else:
                    size = m.new_int_var(0, horizon, f"hold[{a},{b}]")
                    end = affine_finish(b)
                    aux_hints.append((size, "pair", a, b))
                ivs.append(m.new_optional_interval_var(start[a], size, end, lit,
                                                       f"H[{name},{a}]"))
                dem.append(amt)
            m.add_cumulative(ivs, dem, cap)
        else:
            capacity_kind[name] = "reservoir"
            times = [start[a] for a, _ in claims] + [affine_finish(b) for b, _ in releases]
            changes = [amt for _, amt in claims] + [-amt for _, amt in releases]
            actives = [done[a] for a, _ in claims] + [done[b] for b, _ in releases]
            low = -sum(amt for _, amt in releases)
            m.add_reservoir_constraint_with_active(times, changes, actives, low, cap)

    # ---------------------------------------------------------------- robots
    has_load = bool(p.load.size) and bool(np.any(p.load[possible] != 0)) if possible else False
    load_scale = _load_scale(p.load[possible]) if has_load else 1
    load_units = (np.round(p.load * load_scale).astype(np.int64) if has_load
                  else np.zeros(n_a, np.int64))
    pred_sets = [set(int(v) for v in p.preds(a)) for a in range(n_a)]
    modes = []
    for r in range(n_r):
        acts = robot_actions[r]
        if not acts:
            modes.append("idle")
            continue
        zero = not np.any(start_trav[r][acts]) and not np.any(trav[r][np.ix_(acts, acts)])
        if p.end[r] >= 0:
            zero = zero and not np.any(end_trav[r][acts]) and end_trav[r][-1] == 0
        if has_load and np.any(load_units[acts] != 0):
            zero = False  # the running load needs the order: a circuit
        modes.append("nooverlap" if zero else "circuit")
    circuit_nodes = sum(len(robot_actions[r]) for r in range(n_r) if modes[r] == "circuit")
    full_arcs = sum(len(robot_actions[r]) ** 2 for r in range(n_r) if modes[r] == "circuit")
    pruned = full_arcs > max_arcs
    keep_k = max(neighbours, max_arcs // max(circuit_nodes, 1) // 2) if pruned else 0

    load_var: dict[int, Any] = {}
    if has_load:
        finite = p.payload[np.isfinite(p.payload)]
        top = int(np.sum(np.maximum(load_units[possible], 0)))
        if finite.size:
            top = min(top, int(math.floor(float(finite.max()) * load_scale + 1e-6)))
        for a in possible:
            load_var[a] = m.new_int_var(0, max(top, 0), f"L[{p.action_ids[a]}]")
            if _is_var(done[a]):
                m.add(load_var[a] == 0).only_enforce_if(~done[a])
            for r in caps[a]:
                if np.isfinite(p.payload[r]):
                    cap_r = int(math.floor(float(p.payload[r]) * load_scale + 1e-6))
                    enforce(m.add(load_var[a] <= cap_r), x[(a, r)])

    # ---------------------------------------------------------------- symmetry
    sym_groups: list[list[int]] = []
    sym_actions: list[list[int]] = []
    if symmetry_breaking:
        sig: dict[bytes, list[int]] = {}
        for r in range(n_r):
            key = b"".join([
                np.nan_to_num(p.duration[:, r], nan=-1.0).tobytes(),
                np.nan_to_num(p.cost[:, r], nan=-1.0).tobytes(),
                np.array([p.start[r], p.end[r], p.speed[r], p.power[r],
                          p.payload[r] if p.payload.size else np.inf], np.float64).tobytes(),
            ])
            sig.setdefault(key, []).append(r)
        for group in sig.values():
            if len(group) < 2:
                continue
            mandatory = [a for a in robot_actions[group[0]] if done[a] is TRUE][: len(group) - 1]
            if not mandatory:
                continue
            for jj, a in enumerate(mandatory):
                for i in range(jj + 1, len(group)):
                    m.add(x[(a, group[i])] == 0)
            sym_groups.append(group)
            sym_actions.append(mandatory)
    if hint_routes is not None:
        hint_routes = _permute_hint(sym_groups, sym_actions,
                                    [list(map(int, rt)) for rt in hint_routes])

    hint_next: dict[tuple[int, int], int] = {}
    if hint_routes is not None and pruned:
        for r, rt in enumerate(hint_routes):
            for a, b in zip(rt, rt[1:]):
                hint_next[(r, a)] = b

    cost_terms: list[tuple[Any, float]] = []  # (literal, kJ)
    cost_const = 0.0
    mk_const = 0
    parts: list[_RobotPart] = []
    n_arcs = 0
    for r in range(n_r):
        acts = robot_actions[r]
        part = _RobotPart(r, modes[r], acts)
        parts.append(part)
        power = float(p.power[r]) / 1000.0
        for a in acts:
            kj = float(p.cost[a, r])
            if x[(a, r)] is TRUE:
                cost_const += kj
            elif kj:
                cost_terms.append((x[(a, r)], kj))
        if part.mode == "idle":
            if p.end[r] >= 0:
                cost_const += float(end_trav_s[r][-1]) * power
                mk_const = max(mk_const, int(end_trav[r][-1]))
            continue
        ivs = []
        if part.mode == "nooverlap" or redundant_no_overlap:
            ivs = [m.new_optional_fixed_size_interval_var(start[a], int(dur[a, r]), x[(a, r)],
                                                          f"I[{a},{r}]") for a in acts]
        if part.mode == "nooverlap":
            if len(ivs) > 1:
                m.add_no_overlap(ivs)
            if load_cuts:
                _add_load_cut(m, makespan, [(x[(a, r)], int(dur[a, r])) for a in acts])
            continue
        # ---- circuit
        k = len(acts)
        pos = {a: i for i, a in enumerate(acts)}
        allowed: list[set[int]] = []
        if pruned:
            sub = trav[r][np.ix_(acts, acts)].astype(np.float64)
            np.fill_diagonal(sub, np.inf)
            kk = min(keep_k, k - 1)
            keep = np.zeros((k, k), bool)
            if kk > 0:
                out_nb = np.argpartition(sub, kk - 1, axis=1)[:, :kk]
                in_nb = np.argpartition(sub, kk - 1, axis=0)[:kk, :]
                keep[np.repeat(np.arange(k), kk), out_nb.ravel()] = True
                keep[in_nb.ravel(), np.tile(np.arange(k), kk)] = True
            allowed = [set(np.flatnonzero(keep[i]).tolist()) for i in range(k)]
            for i, a in enumerate(acts):
                nxt = hint_next.get((r, a))
                if nxt is not None and nxt in pos:
                    allowed[i].add(pos[nxt])
        arcs: list[tuple[int, int, Any]] = []
        load: list[tuple[Any, int]] = []

        def arc(tail: int, head: int, lit: Any, part: _RobotPart = part,
                arcs: list[tuple[int, int, Any]] = arcs) -> None:
            part.arc_index[(tail, head)] = len(arcs)
            arcs.append((tail, head, lit))

        for i, a in enumerate(acts):
            xa = x[(a, r)]
            if xa is not TRUE:
                arc(i + 1, i + 1, ~xa)
            load.append((xa, int(dur[a, r])))
            lit = m.new_bool_var(f"first[{r},{a}]")  # depot -> a
            arc(0, i + 1, lit)
            s0 = int(start_trav[r][a])
            if s0 >= _BIG:
                m.add(lit == 0)
            else:
                if s0 > 0:
                    m.add(start[a] >= s0).only_enforce_if(lit)
                    load.append((lit, s0))
                if start_trav_s[r][a] * power:
                    cost_terms.append((lit, float(start_trav_s[r][a]) * power))
                if a in load_var:
                    m.add(load_var[a] == int(load_units[a])).only_enforce_if(lit)
            lit = m.new_bool_var(f"last[{r},{a}]")  # a -> depot
            arc(i + 1, 0, lit)
            if p.end[r] >= 0:
                e0 = int(end_trav[r][a])
                if e0 >= _BIG:
                    m.add(lit == 0)
                else:
                    m.add(makespan >= start[a] + int(dur[a, r]) + e0).only_enforce_if(lit)
                    if e0:
                        load.append((lit, e0))
                    if end_trav_s[r][a] * power:
                        cost_terms.append((lit, float(end_trav_s[r][a]) * power))
        idle = m.new_bool_var(f"idle[{r}]")  # depot self-loop: the robot does nothing
        arc(0, 0, idle)
        if p.end[r] >= 0 and end_trav[r][-1] > 0:
            m.add(makespan >= int(end_trav[r][-1])).only_enforce_if(idle)
            cost_terms.append((idle, float(end_trav_s[r][-1]) * power))
        for i, a in enumerate(acts):
            for jdx in sorted(allowed[i]) if pruned else range(k):
                if jdx == i:
                    continue
                b = acts[jdx]
                tij = int(trav[r][a, b])
                if tij >= _BIG:
                    continue
                if b in pred_sets[a] and int(dur[a, r]) + int(dur[b, r]) + tij > 0:
                    continue  # b must finish before a starts: b cannot follow a
                lit = m.new_bool_var(f"arc[{r},{a},{b}]")
                arc(i + 1, jdx + 1, lit)
                m.add(start[b] >= start[a] + int(dur[a, r]) + tij).only_enforce_if(lit)
                if tij:
                    load.append((lit, tij))
                if trav_s[r][a, b] * power:
                    cost_terms.append((lit, float(trav_s[r][a, b]) * power))
                if b in load_var:
                    m.add(load_var[b] == load_var[a] + int(load_units[b])).only_enforce_if(lit)
        m.add_circuit(arcs)
        part.arcs = arcs
        n_arcs += len(arcs)
        if load_cuts:
            _add_load_cut(m, makespan, load)
        if redundant_no_overlap and len(ivs) > 1:
            m.add_no_overlap(ivs)
    if mk_const:
        m.add(makespan >= mk_const)

    # ---------------------------------------------------------------- objective
    n_possible = len(possible)
    # worst rounding of a makespan, in units: every duration and travel on a path rounded up
    mk_slack = n_possible * max_dur_err + (n_possible + 1) * max_trav_err
    if mode == "makespan":
        m.minimize(makespan)
        obj_scale, obj_offset, slack = 1.0 / u, 0, mk_slack
    else:
        cmax = cost_const + sum(c for _, c in cost_terms)
        span = wm * horizon * u + wc * max(cmax, 1e-9)
        if wm > 0:  # an exact integer weight on the makespan; the scale follows from it
            a_mk = max(1, int(round(wm * u * _OBJ_SCALE / span)))
            q = a_mk / (wm * u)
        else:
            a_mk, q = 0, _OBJ_SCALE / span
        lits = [lit for lit, _ in cost_terms]
        coefs = [int(round(wc * c * q)) for _, c in cost_terms]
        obj_offset = int(round(wc * cost_const * q))
        expr = cp.LinearExpr.weighted_sum(lits, coefs) if lits else 0
        m.minimize(expr + a_mk * makespan if a_mk else expr)
        obj_scale = q
        # the makespan's rounding, plus 1/2 unit per rounded cost coefficient a plan can use
        # (its presences, one arc into and one out of every action and per robot, the offset)
        slack = a_mk * mk_slack + 0.5 * (3 * n_possible + 2 * n_r + 1)

    cm = CpsatModel(
        problem=p, model=m, mode=mode, unit=u, obj_scale=obj_scale, obj_offset=obj_offset,
        w_makespan=wm, w_cost=wc, node_lit=node_lit, done=done, x=x, start=start,
        makespan=makespan, parts=parts, dur=dur, trav=trav, start_trav=start_trav,
        end_trav=end_trav, topo_rank=_topo_rank(p), pruned=pruned, bound_slack_units=slack,
        n_arcs=n_arcs, aux_hints=aux_hints, finish_var=finish_var, load_var=load_var,
        load_units=load_units, sym_groups=sym_groups, sym_actions=sym_actions,
        capacity_kind=capacity_kind,
    )
    if hint_routes is not None:
        _add_hint(cm, hint_routes)
    return cm


def _pair_claims(
    p: Problem, claims: list[tuple[int, int]], releases: list[tuple[int, int]], done: list[Lit]
) -> list[tuple[int, int, int]] | None:
    """Claim/release pairs (a, b, amount) covering every event of a location, or None.

    b pairs with a when it releases what a claims, is chosen exactly when a is (the same
    literal) and follows a through precedence among actions chosen with it: then the
    location holds ``amount`` from a's start to b's finish, whatever else is chosen.
    """
    rel_by_action: dict[int, list[int]] = {}
    for b, amt in releases:
        rel_by_action.setdefault(b, []).append(amt)
    cand: dict[int, list[int]] = {}
    for a, amt in claims:
        found = []
        if amt in rel_by_action.get(a, []):
            found.append(a)
        # successors reachable through actions chosen with a
        seen = {a}
        stack = [a]
        while stack:
            v = stack.pop()
            for w in p.succs(v):
                w = int(w)
                if w in seen or done[w] is not done[a]:
                    continue
                seen.add(w)
                stack.append(w)
                if amt in rel_by_action.get(w, []):
                    found.append(w)
        cand[a] = found
    if len(claims) != len(releases) or len({a for a, _ in claims}) != len(claims):
        return None
    if any(len(v) != 1 for v in rel_by_action.values()):
        return None
    # any perfect matching will do: each pair holds the place from the claim to the release,
    # and the sum over pairs is the occupancy whichever release is matched with which claim
    match: dict[int, int] = {}  # release -> claim

    def augment(a: int, seen: set[int]) -> bool:
        for b in cand[a]:
            if b in seen:
                continue
            seen.add(b)
            if b not in match or augment(match[b], seen):
                match[b] = a
                return True
        return False

    for a, _ in claims:
        if not augment(a, set()):
            return None
    amount = dict(claims)
    return [(a, b, amount[a]) for b, a in sorted(match.items(), key=lambda e: e[1])]


def _add_load_cut(m: Any, makespan: Any, load: list[tuple[Lit, int]]) -> None:
    """makespan >= the robot's total busy and travel time (its route starts at 0)."""
    assert _cp is not None
    const = sum(w for lit, w in load if lit is True)
    terms = [(lit, w) for lit, w in load if _is_var(lit) and w]
    if terms or const:
        m.add(makespan >= _cp.LinearExpr.weighted_sum([t[0] for t in terms],
                                                      [t[1] for t in terms]) + const)


def _permute_hint(
    sym_groups: list[list[int]], sym_actions: list[list[int]], routes: list[list[int]]
) -> list[list[int]]:
    """Rename identical robots in the hint so that it satisfies the symmetry breaking."""
    routes = [list(rt) for rt in routes]
    for group, mandatory in zip(sym_groups, sym_actions):
        where = {a: r for r in group for a in routes[r]}
        first = {}
        for r in group:
            idx = [j for j, a in enumerate(mandatory) if where.get(a) == r]
            first[r] = min(idx) if idx else len(mandatory) + 1
        order = sorted(group, key=lambda r: (first[r], r))
        new = [routes[src] for src in order]
        for slot, rt in zip(group, new):
            routes[slot] = rt
    return routes


def _int_schedule(cm: CpsatModel, routes: list[list[int]]) -> tuple[dict[int, int], int] | None:
    """The schedule builder's rule on the model's integer data: start times of ``routes`` in
    units and the makespan (None if the order deadlocks)."""
    p = cm.problem
    chosen = {a for rt in routes for a in rt}
    robot_of = {a: r for r, rt in enumerate(routes) for a in rt}
    pos_of = {a: k for rt in routes for k, a in enumerate(rt)}
    indeg = {a: (1 if pos_of[a] > 0 else 0) + sum(1 for q in p.preds(a) if int(q) in chosen)
             for a in chosen}
    start: dict[int, int] = {}
    fin: dict[int, int] = {}

    def earliest(a: int) -> int:
        r, k = robot_of[a], pos_of[a]
        if k > 0:
            prev = routes[r][k - 1]
            t = fin[prev] + int(cm.trav[r][prev, a])
        else:
            t = int(cm.start_trav[r][a])
        for q in p.preds(a):
            if int(q) in fin:
                t = max(t, fin[int(q)])
        return t

    heap = [(earliest(a), a) for a in chosen if indeg[a] == 0]
    heapq.heapify(heap)
    rel: list[tuple[int, int, int]] = []
    occ = [0] * p.res_cap.size
    blocked: list[int] = []
    while heap:
        t, a = heapq.heappop(heap)
        while rel and rel[0][0] <= t:
            _, j, amt = heapq.heappop(rel)
            occ[j] -= amt
        claims = [(int(p.claim_res[e]), int(p.claim_amt[e]))
                  for e in range(p.claim_ptr[a], p.claim_ptr[a + 1])]
        if any(occ[j] + amt > p.res_cap[j] for j, amt in claims):
            if rel:
                heapq.heappush(heap, (rel[0][0], a))
            else:
                blocked.append(a)
            continue
        for j, amt in claims:
            occ[j] += amt
        r = robot_of[a]
        start[a] = t
        fin[a] = t + int(cm.dur[a, r])
        for e in range(p.release_ptr[a], p.release_ptr[a + 1]):
            heapq.heappush(rel, (fin[a], int(p.release_res[e]), int(p.release_amt[e])))
            for b in blocked:
                heapq.heappush(heap, (fin[a], b))
            blocked = []
        nxt = [routes[r][pos_of[a] + 1]] if pos_of[a] + 1 < len(routes[r]) else []
        nxt += [int(b) for b in p.succs(a) if int(b) in chosen]
        for b in nxt:
            indeg[b] -= 1
            if indeg[b] == 0:
                heapq.heappush(heap, (earliest(b), b))
    if len(start) != len(chosen):
        return None
    mk = 0
    for r, rt in enumerate(routes):
        f = fin[rt[-1]] if rt else 0
        if p.end[r] >= 0:
            f += int(cm.end_trav[r][rt[-1]] if rt else cm.end_trav[r][-1])
        mk = max(mk, f)
    return start, mk


def _add_hint(cm: CpsatModel, hint_routes: Sequence[Sequence[int]]) -> None:
    """Hint the model with a plan: its choices, arcs, integer times, loads and holds."""
    p = cm.problem
    routes = [list(map(int, rt)) for rt in hint_routes]
    chosen = {a for rt in routes for a in rt}
    robot_of = {a: r for r, rt in enumerate(routes) for a in rt}
    hints: dict[int, tuple[Any, int]] = {}

    def hint(lit: Lit, value: bool | int) -> None:
        if not _is_var(lit):
            return
        idx = lit.index
        if idx >= 0:
            hints[idx] = (lit, int(value))
        else:
            hints[-idx - 1] = (cm.model.get_bool_var_from_proto_index(-idx - 1), int(not value))

    for node in p.nodes:
        hint(cm.node_lit[node.index], bool(chosen.intersection(node.actions)))
    for (a, r), lit in cm.x.items():
        hint(lit, robot_of.get(a) == r)
    for part in cm.parts:
        if part.mode != "circuit":
            continue
        rt = routes[part.robot]
        node_of = {a: i + 1 for i, a in enumerate(part.actions)}
        seq = [0] + [node_of[a] for a in rt] + [0]
        on = set(zip(seq, seq[1:])) if rt else {(0, 0)}
        missing = [e for e in on if e not in part.arc_index]
        if missing:
            log.warning("cpsat: the hint uses %d arcs that the model left out", len(missing))
        for tail, head, lit in part.arcs:
            if tail != head or tail == 0:  # self-loops of actions are ~x, hinted through x
                hint(lit, (tail, head) in on)
    for var in cm.load_var.values():
        hint(var, 0)
    for rt in routes:
        carried = 0
        for a in rt:
            carried += int(cm.load_units[a])
            if a in cm.load_var:
                hint(cm.load_var[a], carried)
    sched = _int_schedule(cm, routes)
    if sched is None:
        log.warning("cpsat: the hint's order deadlocks on the model's data; times not hinted")
    else:
        starts, mk = sched
        fin = {a: starts[a] + int(cm.dur[a, robot_of[a]]) for a in starts}
        for a in range(p.n_actions):
            hint(cm.start[a], starts.get(a, 0))
        for a, var in cm.finish_var.items():
            hint(var, fin.get(a, 0))
        for var, kind, a, b in cm.aux_hints:
            if a in starts:
                hint(var, max(fin[b] - starts[a], 1 if kind == "self" else 0))
            else:
                hint(var, 1 if kind == "self" else 0)
        hint(cm.makespan, mk)
    for var, val in hints.values():
        cm.model.add_hint(var, val)
    cm.hinted = True


# --------------------------------------------------------------------------- solving


class _Progress(_cp.CpSolverSolutionCallback if _cp is not None else object):  # type: ignore[misc]
    """Decodes every solution into the true plan; keeps the best and the quality trace."""

    def __init__(self, cm: CpsatModel, ev: Evaluator, t0: float) -> None:
        super().__init__()
        self.cm = cm
        self.ev = ev
        self.t0 = t0
        self.history: list[tuple[float, float, float]] = []
        self.best: tuple[float, Schedule, str] | None = None
        self.solutions = 0
        self.lock = threading.Lock()

    def offer(self, values: np.ndarray, t: float, count: bool = True) -> None:
        with self.lock:
            self.solutions += int(count)
            cand = _decode(self.cm, self.ev, values)
            if cand is None:
                return
            score, sched, how = cand
            if self.best is None or score < self.best[0] - 1e-12:
                self.best = (score, sched, how)
                self.history.append((t, sched.makespan, sched.cost))

    def on_solution_callback(self) -> None:
        self.offer(np.asarray(self.response_proto.solution, np.int64),
                   time.perf_counter() - self.t0)


def _decode(cm: CpsatModel, ev: Evaluator, values: np.ndarray) -> tuple[float, Schedule, str] | None:
    """The better of the builder's plan for the solution's order and the solver's own times."""
    routes = cm.routes_from(values)
    built = ev.schedule(routes)
    own = cm.times_schedule(values, routes)
    options = [(cm.objective_of(own.makespan, own.cost), 1, own, "solver_times")]
    if built.feasible:
        options.append((cm.objective_of(built.makespan, built.cost), 0, built, "builder"))
    score, _, sched, how = min(options, key=lambda o: (o[0], o[1]))
    return score, sched, how


def solve_cpsat(
    problem: Problem,
    time_limit: float = 30.0,
    seed: int = 1,
    workers: int = 2,
    hint_routes: Sequence[Sequence[int]] | None = None,
    log_progress: bool = False,
    time_unit_s: float = 0.01,
    max_arcs: int = 300_000,
    use_hint: bool = True,
    parameters: dict[str, Any] | None = None,
    fallback_to_hint: bool = True,
    **model_options: Any,
) -> Result:
    """Solve ``problem`` with CP-SAT in ``time_limit`` seconds of wall time (the greedy hint
    and the model building included); see the module doc for the model.

    ``hint_routes`` (one action list per robot) replaces the greedy hint; ``use_hint=False``
    gives none. ``parameters`` sets further CP-SAT parameters by name
    (``{"linearization_level": 2}``); ``model_options`` go to :func:`build_model`. When CP-SAT
    finds no solution in time (a large mission, a loaded machine), the hint's own plan is
    returned with ``stats["decode"] == "hint"``, unless ``fallback_to_hint=False``.

    ``status`` is "optimal" when CP-SAT proved it on an unpruned model, "feasible" when there
    is a plan, "infeasible" when CP-SAT proved there is none, else "unknown" (schedule None).
    ``stats`` holds ``wall_s``, ``cpsat_status``, ``branches``,
    ``conflicts``, the bound (``bound_makespan_s`` for makespan-only criteria, else
    ``bound_objective`` in the scalarised units of ``objective``, plus ``bound_cost_kj`` for
    cost-only criteria) and ``gap`` = (objective - bound) / objective.
    """
    _require()
    cp = _cp
    assert cp is not None
    t0 = time.perf_counter()
    ev = Evaluator(problem)
    hint_src = None
    if use_hint and hint_routes is None:
        from agents.search.greedy import solve_greedy

        g = solve_greedy(problem)
        if g.schedule is not None:
            hint_routes, hint_src = g.schedule.routes, "greedy"
    elif use_hint:
        hint_src = "given"
    hint_sched: Schedule | None = None
    if use_hint and hint_routes is not None:
        hint_sched = ev.schedule(hint_routes)
        if not hint_sched.feasible:
            log.warning("cpsat: the hint is not a valid plan (%s); ignored", hint_sched.reason)
            hint_routes, hint_sched, hint_src = None, None, None
    cm = build_model(problem, hint_routes if use_hint else None, time_unit_s=time_unit_s,
                     max_arcs=max_arcs, **model_options)
    build_s = time.perf_counter() - t0

    solver = cp.CpSolver()
    prm = solver.parameters
    prm.max_time_in_seconds = max(0.05, float(time_limit) - build_s)
    prm.num_workers = max(1, int(workers))
    prm.random_seed = int(seed)
    if cm.n_arcs > _LARGE_ARCS:
        # a large model: CP-SAT's full presolve alone takes most of a run (a generated
        # greenhouse of 50 plants: 24 s; 200 plants and 12 robots: 45 s, on 2 busy cores), so
        # it presolves once, without probing or symmetries (50 plants: first plan at 4 s)
        prm.max_presolve_iterations = 1
        prm.cp_model_probing_level = 0
        prm.symmetry_level = 0
    for key, value in (parameters or {}).items():
        setattr(prm, key, value)
    if log_progress:
        prm.log_search_progress = True
        prm.log_to_stdout = False
        solver.log_callback = lambda line: log.info("cpsat: %s", line)
    cb = _Progress(cm, ev, t0)
    status = solver.solve(cm.model, cb)
    wall = time.perf_counter() - t0

    stats: dict[str, Any] = {
        "agents": 1,
        "wall_s": round(wall, 3),
        "build_s": round(build_s, 3),
        "cpsat_status": solver.status_name(status),
        "branches": int(solver.num_branches),
        "conflicts": int(solver.num_conflicts),
        "solutions": cb.solutions,
        "workers": int(prm.num_workers),
        "objective_mode": cm.mode,
        "time_unit_s": cm.unit,
        "variables": len(cm.model.proto.variables),
        "constraints": len(cm.model.proto.constraints),
        "arcs": cm.n_arcs,
        "pruned": cm.pruned,
        "capacities": dict(cm.capacity_kind),
        "hint": hint_src,
    }
    if hint_sched is not None:
        stats["hint_makespan_s"] = float(hint_sched.makespan)
        stats["hint_cost_kj"] = float(hint_sched.cost)

    if status not in (cp.OPTIMAL, cp.FEASIBLE):
        stats["evaluations"] = ev.evaluations
        if status == cp.INFEASIBLE and hint_sched is not None:
            log.error("cpsat: the model rejects a valid plan (a bug in the model)")
        if hint_sched is None or not fallback_to_hint:
            res_status = ("infeasible" if status == cp.INFEASIBLE and not cm.pruned
                          else "unknown")
            return Result(problem, "cpsat", res_status, None, stats=stats, seed=seed,
                          history=cb.history)
        # no solution of its own in time: hand back the plan it started from
        stats["decode"] = "hint"
        stats["objective"] = float(cm.objective_of(hint_sched.makespan, hint_sched.cost))
        cb.history.append((wall, hint_sched.makespan, hint_sched.cost))
        return Result(problem, "cpsat", "feasible", hint_sched, None,
                      [(hint_sched.makespan, hint_sched.cost)], stats, seed, cb.history)

    cb.offer(np.asarray(solver.response_proto.solution, np.int64), wall, count=False)
    assert cb.best is not None
    best, sched, how = cb.best
    stats["decode"] = how
    stats["evaluations"] = ev.evaluations
    stats["objective"] = float(best)
    raw_bound = float(solver.best_objective_bound)
    raw_obj = float(solver.objective_value)
    if cm.mode == "makespan":
        stats["model_makespan_s"] = raw_obj * cm.unit
        stats["bound_slack_s"] = float(cm.bound_slack_units * cm.unit)
    else:
        stats["model_objective"] = float((raw_obj + cm.obj_offset) / cm.obj_scale)
        stats["bound_slack"] = float(cm.bound_slack_units / cm.obj_scale)
    if not cm.pruned:
        if cm.mode == "makespan":
            b = max(0.0, (raw_bound - cm.bound_slack_units) * cm.unit)
            stats["bound_makespan_s"] = float(b)
        else:
            b = max(0.0, (raw_bound + cm.obj_offset - cm.bound_slack_units) / cm.obj_scale)
            stats["bound_objective"] = float(b)
            if cm.mode == "cost":
                stats["bound_cost_kj"] = float(b)
        stats["gap"] = float((best - b) / best) if best > 0 else 0.0
    if not cb.history or cb.history[-1][1:] != (sched.makespan, sched.cost):
        cb.history.append((wall, sched.makespan, sched.cost))
    res_status = "optimal" if status == cp.OPTIMAL and not cm.pruned else "feasible"
    return Result(problem, "cpsat", res_status, sched, None, [(sched.makespan, sched.cost)],
                  stats, seed, cb.history)


if _cp is None:  # pragma: no cover - only without the extra
    # `import agents.search.exact` works; `from agents.search.exact import solve_cpsat` (what the CLI
    # does) and `agents.search.exact.solve_cpsat` raise the ImportError with the install hint.
    _NEEDS_ORTOOLS = {"solve_cpsat": solve_cpsat, "build_model": build_model}
    del solve_cpsat, build_model

    def __getattr__(name: str) -> Any:
        if name in _NEEDS_ORTOOLS:
            raise ImportError(f"{INSTALL_HINT} ({_IMPORT_ERROR})")
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
