"""Exact baseline: the whole mission as one CP-SAT model (optional extra ``mrplan[exact]``).

``solve_cpsat(problem, time_limit, seed, workers, hint_routes, log_progress) -> Result`` solves
the same problem as the CBM, decomposition included, and returns its best plan rebuilt by the
project's own schedule builder (``Evaluator.schedule``), so plan format and validity rules are
shared exactly, together with CP-SAT's bound.

The model
---------
* **Tree**: one literal per tree node, "done". The root is done. AND (and any QAF whose
  ``min_children == max_children == n``, SEQ included): the children share their parent's
  literal. Otherwise ``min_children * done(parent) <= sum(done(children)) <=
  max_children * done(parent)`` (XOR: exactly one child when the parent is done, none when
  not). Children nobody present can complete are "not done".
* **Assignment**: per action and capable robot a presence literal ``x[a, r]``;
  ``sum_r x[a, r] == done(a)``. One start variable ``S[a]`` per action; its finish is
  ``S[a] + sum_r dur[a, r] * x[a, r]``; ``S[a] == 0`` when the action is not done.
* **Sequencing**: per robot that moves, ``AddCircuit`` over a depot node and the robot's
  capable actions. Arc depot->a: ``S[a] >= travel(start, at[a])``; arc a->b:
  ``S[b] >= S[a] + dur[a, r] + travel(to[a], at[b])``; arc a->depot: the return to ``end``
  (makespan and cost) when the robot has one; self-loop on a: ``not x[a, r]``; depot
  self-loop: the robot stays idle (and, with an ``end``, drives start->end). A robot whose
  every travel is zero (the stationary arm) gets a ``NoOverlap`` of optional intervals
  instead, which is exact for it and much smaller. Arcs a->b where b is a direct predecessor
  of a are left out (they contradict precedence).
* **Precedence**: ``S[b] >= finish(a)`` enforced by ``done(a) and done(b)``: pairs whose
  ends are not both chosen are ignored, as in the schedule builder.
* **Objectives**: makespan ``M >= finish(a)`` for done actions and ``>=`` the return to
  ``end``; per robot ``M >= sum of its durations and travels`` (a redundant cut that gives the
  LP a load bound). Cost = action costs + travel time x power / 1000. Both are combined with
  the Evaluator's scalarisation (``Evaluator(problem).weights``), scaled to integers; when the
  criteria are makespan-only (cost weight 0) the objective is the makespan alone, when
  cost-only the cost alone (the Evaluator's 1e-6 tie-break weights are dropped there).
* **Identical robots** (same capabilities, estimates, start, end, speed, power): the j-th
  mandatory action they can do may only go to the first j+1 of them (valid symmetry breaking,
  the hint is permuted to match).
* **Time** is in integer units of ``time_unit_s`` (1 ms): durations and travel are rounded
  UP, so the solver's times are feasible for the true problem and the rebuilt plan is never
  longer than the model's. The bound is lowered by the worst-case rounding slack so that it
  stays a valid bound on the true problem (``stats["bound_slack_s"]``).
* **Size**: for very large missions the arcs of each robot are pruned to the nearest
  neighbours (``max_arcs``); the model is then a restriction, its status is never "optimal"
  and its bound is not reported (``stats["pruned"]``).

The greedy plan (``solve_greedy``), or ``hint_routes``, is given as a complete solution hint.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .problem import Problem
from .result import Result
from .schedule import OK, Evaluator, Schedule

try:  # the optional extra
    from ortools.sat.python import cp_model as _cp
except ImportError as _exc:  # pragma: no cover - exercised only without the extra
    _cp = None
    _IMPORT_ERROR: ImportError | None = _exc
else:
    _IMPORT_ERROR = None

log = logging.getLogger(__name__)

__all__ = ["solve_cpsat", "build_model", "CpsatModel", "available", "INSTALL_HINT"]

INSTALL_HINT = "the CP-SAT solver needs the exact extra: pip install 'mrplan[exact]' (ortools>=9.10)"

#: integer objective magnitude the scalarised objective is scaled to (weighted mode)
_OBJ_SCALE = 1e12
#: values within this many units of an integer are that integer (float noise, not rounding)
_SNAP = 1e-6


def available() -> bool:
    """Whether OR-Tools is installed."""
    return _cp is not None


def _require() -> None:
    if _cp is None:
        raise ImportError(f"{INSTALL_HINT} ({_IMPORT_ERROR})")


def _ceil_units(v: np.ndarray) -> np.ndarray:
    """Round up to integers, except values that already are integers up to float noise."""
    v = np.asarray(v, np.float64)
    n = np.round(v)
    out = np.where(np.abs(v - n) <= _SNAP, n, np.ceil(v))
    return out.astype(np.int64)


Lit = Any  # True, False or a CP-SAT literal


def _is_var(x: Lit) -> bool:
    return x is not True and x is not False


@dataclass
class _RobotPart:
    robot: int
    mode: str  # "circuit", "nooverlap" or "idle"
    actions: list[int]
    #: circuit: arcs (tail node, head node, literal); node 0 is the depot, action i -> i + 1
    arcs: list[tuple[int, int, Any]] = field(default_factory=list)
    #: circuit: literal of arc (u, v) -> index in ``arcs``
    arc_index: dict[tuple[int, int], int] = field(default_factory=dict)


@dataclass
class CpsatModel:
    """The built model with what is needed to hint it and to read routes out of a solution."""

    problem: Problem
    model: Any
    mode: str  # "weighted", "makespan" or "cost"
    unit: float
    #: objective (float, scalarised units) = (integer objective + offset) / scale
    obj_scale: float
    obj_offset: int
    w_makespan: float
    w_cost: float
    done: list[Lit]  # per action
    x: dict[tuple[int, int], Lit]
    start: list[Any]
    makespan: Any
    parts: list[_RobotPart]
    dur: np.ndarray  # (A, R) int units, -1 where incapable
    topo_rank: np.ndarray
    pruned: bool
    bound_slack_units: float
    #: var index -> hinted value
    hints: dict[int, int] = field(default_factory=dict)
    n_arcs: int = 0
    sym_groups: list[list[int]] = field(default_factory=list)
    sym_actions: list[list[int]] = field(default_factory=list)

    # ------------------------------------------------------------------ decoding

    def routes_from(self, values: np.ndarray) -> list[list[int]]:
        """Per-robot order of a solution, given the values of all variables (proto order)."""

        def val(lit: Lit) -> bool:
            if lit is True or lit is False:
                return bool(lit)
            idx = lit.index
            if idx >= 0:
                return bool(values[idx])
            return not bool(values[-idx - 1])

        routes: list[list[int]] = [[] for _ in range(self.problem.n_robots)]
        for part in self.parts:
            r = part.robot
            if part.mode == "idle":
                continue
            if part.mode == "nooverlap":
                mine = [a for a in part.actions if val(self.x[(a, r)])]
                mine.sort(key=lambda a: (int(values[self.start[a].index]),
                                         int(values[self.start[a].index]) + int(self.dur[a, r]),
                                         int(self.topo_rank[a])))
                routes[r] = mine
                continue
            succ: dict[int, int] = {}
            for u, v, lit in part.arcs:
                if u != v and val(lit):
                    succ[u] = v
            node = succ.get(0, 0)
            route: list[int] = []
            seen = 0
            while node != 0 and seen <= len(part.actions):
                route.append(part.actions[node - 1])
                node = succ.get(node, 0)
                seen += 1
            routes[r] = route
        return routes

    def objective_of(self, makespan: float, cost: float) -> float:
        """The model's objective (scalarised units) for a plan's true makespan and cost."""
        return self.w_makespan * makespan + self.w_cost * cost


# --------------------------------------------------------------------------- the model


def _travel_matrix(problem: Problem) -> np.ndarray:
    """Distances (L, L), explicit or euclidean."""
    if problem.dist.size:
        return np.asarray(problem.dist, np.float64)
    xy = problem.loc_xy
    diff = xy[:, None, :] - xy[None, :, :]
    return np.sqrt((diff**2).sum(axis=2))


def _robot_travel(d: np.ndarray, speed: float) -> np.ndarray:
    """Seconds for one robot between all locations (0 for zero distances, inf if it can't move)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t = d / speed if speed > 0 else np.full_like(d, np.inf)
    return np.where(d <= 1e-9, 0.0, t)


def _node_feasible(problem: Problem) -> list[bool]:
    out = [False] * len(problem.nodes)
    for node in reversed(problem.nodes):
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


def _hint_schedule(
    problem: Problem, routes: Sequence[Sequence[int]], dur: np.ndarray, trav: list[np.ndarray],
    end_trav: list[np.ndarray], start_trav: list[np.ndarray],
) -> tuple[dict[int, int], int] | None:
    """Integer semi-active start times of ``routes`` in model units, and the model makespan."""
    chosen = {a for r in routes for a in r}
    robot_of = {a: r for r, rt in enumerate(routes) for a in rt}
    pos_of = {a: k for rt in routes for k, a in enumerate(rt)}
    indeg = {}
    for a in chosen:
        d = 1 if pos_of[a] > 0 else 0
        d += sum(1 for p in problem.preds(a) if int(p) in chosen)
        indeg[a] = d
    queue = [a for a in chosen if indeg[a] == 0]
    start: dict[int, int] = {}
    finish: dict[int, int] = {}
    head = 0
    while head < len(queue):
        a = queue[head]
        head += 1
        r = robot_of[a]
        k = pos_of[a]
        if k > 0:
            prev = routes[r][k - 1]
            t = finish[prev] + int(trav[r][prev, a])
        else:
            t = int(start_trav[r][a])
        for p in problem.preds(a):
            p = int(p)
            if p in chosen:
                t = max(t, finish[p])
        start[a] = t
        finish[a] = t + int(dur[a, r])
        nxt = []
        if k + 1 < len(routes[r]):
            nxt.append(routes[r][k + 1])
        nxt += [int(b) for b in problem.succs(a) if int(b) in chosen]
        for b in nxt:
            indeg[b] -= 1
            if indeg[b] == 0:
                queue.append(b)
    if len(start) != len(chosen):
        return None
    mk = 0
    for r, rt in enumerate(routes):
        if rt:
            f = finish[rt[-1]] + (int(end_trav[r][rt[-1]]) if problem.end[r] >= 0 else 0)
        else:
            f = int(end_trav[r][-1]) if problem.end[r] >= 0 else 0
        mk = max(mk, f)
    return start, mk


def build_model(
    problem: Problem,
    hint_routes: Sequence[Sequence[int]] | None = None,
    time_unit_s: float = 1e-3,
    max_arcs: int = 300_000,
    neighbours: int = 24,
    symmetry_breaking: bool = True,
    redundant_no_overlap: bool = True,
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
    ev = Evaluator(p)
    _, w_m_raw, w_c_raw = p.criteria
    if w_c_raw <= 0 and w_m_raw > 0:
        mode = "makespan"
    elif w_m_raw <= 0 and w_c_raw > 0:
        mode = "cost"
    else:
        mode = "weighted"
    wm, wc = ev.weights
    if mode == "makespan":
        wm, wc = 1.0, 0.0
    elif mode == "cost":
        wm, wc = 0.0, 1.0

    # ---------------------------------------------------------------- durations, travel
    dur_f = np.where(p.capable, p.duration, 0.0) / u
    dur = np.where(p.capable, _ceil_units(dur_f), -1)
    max_dur_err = float(np.max(np.where(p.capable, dur - dur_f, 0.0), initial=0.0))
    dist = _travel_matrix(p)
    at, to = p.at.astype(np.int64), p.to.astype(np.int64)
    trav: list[np.ndarray] = []  # (A, A) int units per robot: to[a] -> at[b]
    trav_s: list[np.ndarray] = []  # the same in seconds (true values, for cost)
    start_trav: list[np.ndarray] = []  # (A,) start -> at[a]
    start_trav_s: list[np.ndarray] = []
    end_trav: list[np.ndarray] = []  # (A + 1,) to[a] -> end, last entry start -> end
    end_trav_s: list[np.ndarray] = []
    max_trav_err = 0.0
    big = np.iinfo(np.int64).max // 4
    for r in range(n_r):
        t = _robot_travel(dist, float(p.speed[r]))
        tt = t[np.ix_(to, at)]
        st = t[p.start[r], at]
        if p.end[r] >= 0:
            et = np.append(t[to, p.end[r]], t[p.start[r], p.end[r]])
        else:
            et = np.zeros(n_a + 1)
        trav_s.append(tt)
        start_trav_s.append(st)
        end_trav_s.append(et)
        conv = []
        for arr in (tt, st, et):
            fin = np.isfinite(arr)
            iu = np.where(fin, _ceil_units(np.where(fin, arr / u, 0.0)), big)
            err = np.where(fin, iu - arr / u, 0.0)
            max_trav_err = max(max_trav_err, float(err.max(initial=0.0)))
            conv.append(iu)
        trav.append(conv[0])
        start_trav.append(conv[1])
        end_trav.append(conv[2])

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
        kids = node.children
        n = len(kids)
        lo, hi = node.qaf.min_children(n), min(node.qaf.max_children(n), n)
        ok = [c for c in kids if feasible[c]]
        if lo >= len(ok) and hi >= len(ok):  # every completable child is needed (AND-like)
            if lo > len(ok):
                if lit is TRUE:
                    raise ValueError(f"task {node.id!r} cannot be completed")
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

    # ---------------------------------------------------------------- assignment and times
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
    n_possible = sum(1 for a in range(n_a) if done[a] is not FALSE)

    robot_actions = [[a for a in range(n_a) if r in caps[a]] for r in range(n_r)]
    # horizon: a semi-active schedule is never longer than all possible work done in series
    worst = np.zeros(n_a, np.int64)
    for r in range(n_r):
        acts = robot_actions[r]
        if not acts:
            continue
        tin = np.where(trav[r][np.ix_(acts, acts)] < big, trav[r][np.ix_(acts, acts)], 0)
        s_in = np.where(start_trav[r][acts] < big, start_trav[r][acts], 0)
        max_in = np.maximum(tin.max(axis=0), s_in)
        worst[acts] = np.maximum(worst[acts], dur[acts, r] + max_in)
    ends = [int(v) for r in range(n_r) for v in end_trav[r] if v < big]
    horizon = max(int(worst.sum()) + max(ends, default=0), 1)

    start = [m.new_int_var(0, horizon if caps[a] else 0, f"S[{p.action_ids[a]}]")
             for a in range(n_a)]
    finish: list[Any] = []
    for a in range(n_a):
        if not caps[a]:
            finish.append(start[a])
            continue
        if len(caps[a]) == 1:
            finish.append(start[a] + int(dur[a, caps[a][0]]))
        else:
            finish.append(start[a] + sum(int(dur[a, r]) * x[(a, r)] for r in caps[a]))
        if _is_var(done[a]):
            m.add(start[a] == 0).only_enforce_if(~done[a])
    makespan = m.new_int_var(0, horizon, "makespan")

    def enforce(ct: Any, *lits: Lit) -> None:
        vs = [v for v in lits if _is_var(v)]
        if vs:
            ct.only_enforce_if(vs)

    for a in range(n_a):
        if caps[a]:
            enforce(m.add(makespan >= finish[a]), done[a])

    # ---------------------------------------------------------------- precedence
    for b in range(n_a):
        if not caps[b]:
            continue
        for a in p.preds(b):
            a = int(a)
            if not caps[a]:
                continue
            enforce(m.add(start[b] >= finish[a]), done[a], done[b])

    # ---------------------------------------------------------------- robots
    pred_sets = [set(int(v) for v in p.preds(a)) for a in range(n_a)]
    modes = []
    for r in range(n_r):
        acts = robot_actions[r]
        if not acts:
            modes.append("idle")
            continue
        zero = (not np.any(start_trav[r][acts])) and (not np.any(trav[r][np.ix_(acts, acts)]))
        if p.end[r] >= 0:
            zero = zero and not np.any(end_trav[r][acts]) and end_trav[r][-1] == 0
        modes.append("nooverlap" if zero else "circuit")
    circuit_nodes = sum(len(robot_actions[r]) for r in range(n_r) if modes[r] == "circuit")
    full_arcs = sum(len(robot_actions[r]) ** 2 for r in range(n_r) if modes[r] == "circuit")
    pruned = full_arcs > max_arcs
    keep_k = max(neighbours, max_arcs // max(circuit_nodes, 1) // 2) if pruned else 0

    # ---------------------------------------------------------------- symmetry
    sym_groups: list[list[int]] = []
    sym_actions: list[list[int]] = []
    if symmetry_breaking:
        sig: dict[bytes, list[int]] = {}
        for r in range(n_r):
            key = b"".join([
                np.nan_to_num(p.duration[:, r], nan=-1.0).tobytes(),
                np.nan_to_num(p.cost[:, r], nan=-1.0).tobytes(),
                np.array([p.start[r], p.end[r], p.speed[r], p.power[r]], np.float64).tobytes(),
            ])
            sig.setdefault(key, []).append(r)
        for group in sig.values():
            if len(group) < 2 or not robot_actions[group[0]]:
                continue
            mandatory = [a for a in robot_actions[group[0]] if done[a] is TRUE]
            if not mandatory:
                continue
            mandatory = mandatory[: len(group) - 1]
            for j, a in enumerate(mandatory):
                for i in range(j + 1, len(group)):
                    lit = x[(a, group[i])]
                    if lit is TRUE:
                        raise AssertionError("a shared action cannot be fixed to one robot")
                    m.add(lit == 0)
            sym_groups.append(group)
            sym_actions.append(mandatory)
    if hint_routes is not None:
        hint_routes = _permute_hint(sym_groups, sym_actions,
                                    [list(map(int, rt)) for rt in hint_routes])

    hint_next: dict[tuple[int, int], int] = {}  # (robot, a) -> b, consecutive in the hint
    if hint_routes is not None:
        for r, rt in enumerate(hint_routes):
            for a, b in zip(rt, rt[1:]):
                hint_next[(r, int(a))] = int(b)

    cost_terms: list[tuple[Any, float]] = []  # (literal, kJ)
    cost_const = 0.0
    mk_const = 0
    parts: list[_RobotPart] = []
    n_arcs = 0
    for r in range(n_r):
        acts = robot_actions[r]
        mode_r = modes[r]
        part = _RobotPart(r, mode_r, acts)
        parts.append(part)
        for a in acts:
            c = float(p.cost[a, r])
            if x[(a, r)] is TRUE:
                cost_const += c
            elif c:
                cost_terms.append((x[(a, r)], c))
        if mode_r == "idle":
            if p.end[r] >= 0:
                cost_const += float(end_trav_s[r][-1]) * p.power[r] / 1000.0
                mk_const = max(mk_const, int(end_trav[r][-1]))
            continue
        if mode_r == "nooverlap":
            ivs = []
            for a in acts:
                lit = x[(a, r)]
                if lit is TRUE:
                    ivs.append(m.new_fixed_size_interval_var(start[a], int(dur[a, r]), f"I[{a},{r}]"))
                else:
                    ivs.append(m.new_optional_fixed_size_interval_var(
                        start[a], int(dur[a, r]), lit, f"I[{a},{r}]"))
            if len(ivs) > 1:
                m.add_no_overlap(ivs)
            if load_cuts:
                _add_load_cut(m, makespan, [(x[(a, r)], int(dur[a, r])) for a in acts])
            continue
        # ---- circuit
        k = len(acts)
        tt = trav[r]
        allowed: list[list[int]] = []
        if pruned:
            sub = tt[np.ix_(acts, acts)].astype(np.float64)
            np.fill_diagonal(sub, np.inf)
            kk = min(keep_k, k - 1)
            keep = np.zeros((k, k), bool)
            if kk > 0:
                out_nb = np.argpartition(sub, kk - 1, axis=1)[:, :kk]
                in_nb = np.argpartition(sub, kk - 1, axis=0)[:kk, :]
                keep[np.repeat(np.arange(k), kk), out_nb.ravel()] = True
                keep[in_nb.ravel(), np.tile(np.arange(k), kk)] = True
            for i in range(k):
                allowed.append([j for j in np.flatnonzero(keep[i])])
        arcs: list[tuple[int, int, Any]] = []
        load: list[tuple[Any, int]] = []
        pos = {a: i for i, a in enumerate(acts)}

        def arc(u_: int, v_: int, lit: Any, part: _RobotPart = part,
                arcs: list[tuple[int, int, Any]] = arcs) -> None:
            part.arc_index[(u_, v_)] = len(arcs)
            arcs.append((u_, v_, lit))

        for i, a in enumerate(acts):
            xa = x[(a, r)]
            if xa is not TRUE:
                arc(i + 1, i + 1, ~xa)
            load.append((xa, int(dur[a, r])))
            # depot -> a
            lit = m.new_bool_var(f"first[{r},{a}]")
            arc(0, i + 1, lit)
            s0 = int(start_trav[r][a])
            if s0 >= big:
                m.add(lit == 0)
            else:
                if s0 > 0:
                    m.add(start[a] >= s0).only_enforce_if(lit)
                    load.append((lit, s0))
                c0 = float(start_trav_s[r][a]) * p.power[r] / 1000.0
                if c0:
                    cost_terms.append((lit, c0))
            # a -> depot
            lit = m.new_bool_var(f"last[{r},{a}]")
            arc(i + 1, 0, lit)
            if p.end[r] >= 0:
                e0 = int(end_trav[r][a])
                if e0 >= big:
                    m.add(lit == 0)
                else:
                    m.add(makespan >= start[a] + int(dur[a, r]) + e0).only_enforce_if(lit)
                    if e0:
                        load.append((lit, e0))
                    c0 = float(end_trav_s[r][a]) * p.power[r] / 1000.0
                    if c0:
                        cost_terms.append((lit, c0))
        # depot self-loop: the robot does nothing
        idle = m.new_bool_var(f"idle[{r}]")
        arc(0, 0, idle)
        if p.end[r] >= 0 and end_trav[r][-1] > 0:
            m.add(makespan >= int(end_trav[r][-1])).only_enforce_if(idle)
            c0 = float(end_trav_s[r][-1]) * p.power[r] / 1000.0
            cost_terms.append((idle, c0))
        for i, a in enumerate(acts):
            js = allowed[i] if pruned else range(k)
            js = set(js)
            if pruned and (r, a) in hint_next and hint_next[(r, a)] in pos:
                js.add(pos[hint_next[(r, a)]])
            for j in sorted(js):
                if j == i:
                    continue
                b = acts[j]
                tij = int(tt[a, b])
                if tij >= big:
                    continue
                if b in pred_sets[a] and int(dur[a, r]) + int(dur[b, r]) + tij > 0:
                    continue  # b must finish before a starts: b cannot follow a directly
                lit = m.new_bool_var(f"arc[{r},{a},{b}]")
                arc(i + 1, j + 1, lit)
                m.add(start[b] >= start[a] + int(dur[a, r]) + tij).only_enforce_if(lit)
                if tij:
                    load.append((lit, tij))
                c0 = float(trav_s[r][a, b]) * p.power[r] / 1000.0
                if c0:
                    cost_terms.append((lit, c0))
        m.add_circuit(arcs)
        part.arcs = arcs
        n_arcs += len(arcs)
        if load_cuts:
            _add_load_cut(m, makespan, load)
        if not redundant_no_overlap:
            continue
        # redundant: the robot's intervals do not overlap
        ivs = []
        for a in acts:
            lit = x[(a, r)]
            if lit is TRUE:
                ivs.append(m.new_fixed_size_interval_var(start[a], int(dur[a, r]), f"I[{a},{r}]"))
            else:
                ivs.append(m.new_optional_fixed_size_interval_var(
                    start[a], int(dur[a, r]), lit, f"I[{a},{r}]"))
        if len(ivs) > 1:
            m.add_no_overlap(ivs)
    if mk_const:
        m.add(makespan >= mk_const)

    # ---------------------------------------------------------------- objective
    # worst rounding of the makespan in units (durations and travels rounded up on a path)
    mk_slack = n_possible * max_dur_err + (n_possible + 1) * max_trav_err
    if mode == "makespan":
        m.minimize(makespan)
        obj_scale, obj_offset, slack = 1.0 / u, 0, mk_slack
    else:
        cmax = cost_const + sum(c for _, c in cost_terms)
        span = wm * horizon * u + wc * max(cmax, 1e-9)
        if wm > 0:  # an exact integer weight on the makespan; q follows from it
            a_mk = max(1, int(round(wm * u * _OBJ_SCALE / span)))
            q = a_mk / (wm * u)
        else:
            a_mk, q = 0, _OBJ_SCALE / span
        lits = [lit for lit, _ in cost_terms]
        coefs = [int(round(wc * c * q)) for _, c in cost_terms]
        obj_offset = int(round(wc * cost_const * q))
        expr = cp.LinearExpr.weighted_sum(lits, coefs) if lits else 0
        if a_mk:
            expr = expr + a_mk * makespan
        m.minimize(expr)
        obj_scale = q
        # makespan rounding, plus 1/2 unit per rounded cost term that a plan can switch on
        # (its presences, its arcs in and out of the depot and between actions, the offset)
        slack = a_mk * mk_slack + 0.5 * (2 * n_possible + 2 * n_r + 1)

    cm = CpsatModel(
        problem=p, model=m, mode=mode, unit=u, obj_scale=obj_scale, obj_offset=obj_offset,
        w_makespan=wm, w_cost=wc, done=done, x=x, start=start, makespan=makespan, parts=parts,
        dur=dur, topo_rank=_topo_rank(p), pruned=pruned, bound_slack_units=slack,
        n_arcs=n_arcs, sym_groups=sym_groups, sym_actions=sym_actions,
    )
    if hint_routes is not None:
        _add_hint(cm, hint_routes, node_lit, trav, start_trav, end_trav)
    return cm


def _add_load_cut(m: Any, makespan: Any, load: list[tuple[Lit, int]]) -> None:
    """makespan >= the robot's total busy + travel time (its route starts at 0)."""
    const = sum(w for lit, w in load if lit is True)
    terms = [(lit, w) for lit, w in load if _is_var(lit) and w]
    if not terms and not const:
        return
    assert _cp is not None
    expr = _cp.LinearExpr.weighted_sum([t[0] for t in terms], [t[1] for t in terms])
    m.add(makespan >= expr + const)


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
        new = {slot: routes[src] for slot, src in zip(group, order)}
        for slot in group:
            routes[slot] = new[slot]
    return routes


def _add_hint(
    cm: CpsatModel, hint_routes: Sequence[Sequence[int]], node_lit: list[Lit],
    trav: list[np.ndarray], start_trav: list[np.ndarray], end_trav: list[np.ndarray],
) -> None:
    p = cm.problem
    routes = [list(map(int, rt)) for rt in hint_routes]
    sched = _hint_schedule(p, routes, cm.dur, trav, end_trav, start_trav)
    if sched is None:
        log.warning("cpsat: the hint deadlocks; ignored")
        return
    starts, mk = sched
    chosen = set(starts)
    hints: dict[int, tuple[Any, int]] = {}

    def hint(lit: Lit, value: bool) -> None:
        if not _is_var(lit):
            return
        idx = lit.index
        if idx >= 0:
            hints[idx] = (lit, int(value))
        else:
            var = cm.model.get_bool_var_from_proto_index(-idx - 1)
            hints[-idx - 1] = (var, int(not value))

    for node in p.nodes:
        lit = node_lit[node.index]
        hint(lit, bool(chosen.intersection(node.actions)))
    robot_of = {a: r for r, rt in enumerate(routes) for a in rt}
    for (a, r), lit in cm.x.items():
        hint(lit, robot_of.get(a) == r)
    for part in cm.parts:
        if part.mode != "circuit":
            continue
        rt = routes[part.robot]
        node_of = {a: i + 1 for i, a in enumerate(part.actions)}
        on = set()
        if rt:
            seq = [0] + [node_of[a] for a in rt] + [0]
            on.update(zip(seq, seq[1:]))
        else:
            on.add((0, 0))
        for a in part.actions:
            if a not in rt:
                on.add((node_of[a], node_of[a]))
        for u_, v_, lit in part.arcs:
            if u_ == v_ and u_ != 0:
                continue  # self-loops are ~x, hinted through x
            hint(lit, (u_, v_) in on)
        missing = [e for e in zip([0] + [node_of[a] for a in rt], [node_of[a] for a in rt] + [0])
                   if rt and e not in part.arc_index]
        if missing:
            log.warning("cpsat: hint uses arcs not in the model: %s", missing)
    for a in range(p.n_actions):
        var = cm.start[a]
        hints[var.index] = (var, int(starts.get(a, 0)))
    hints[cm.makespan.index] = (cm.makespan, int(mk))
    for var, val in hints.values():
        cm.model.add_hint(var, val)
    cm.hints = {i: v for i, (_, v) in hints.items()}


# --------------------------------------------------------------------------- solving


class _Progress(_cp.CpSolverSolutionCallback if _cp is not None else object):  # type: ignore[misc]
    """Decodes every improving solution into the true plan (quality-against-time trace)."""

    def __init__(self, cm: CpsatModel, ev: Evaluator, t0: float) -> None:
        super().__init__()
        self.cm = cm
        self.ev = ev
        self.t0 = t0
        self.history: list[tuple[float, float, float]] = []
        self.best: tuple[float, list[list[int]]] | None = None
        self.solutions = 0
        self.lock = threading.Lock()

    def on_solution_callback(self) -> None:
        with self.lock:
            self.solutions += 1
            values = np.asarray(self.response_proto.solution, np.int64)
            routes = self.cm.routes_from(values)
            st, mk, c = self.ev.evaluate(routes)
            if st != OK:
                return
            score = self.cm.objective_of(mk, c)
            if self.best is None or score < self.best[0] - 1e-15:
                self.best = (score, routes)
                self.history.append((time.perf_counter() - self.t0, mk, c))


def solve_cpsat(
    problem: Problem,
    time_limit: float = 30.0,
    seed: int = 1,
    workers: int = 2,
    hint_routes: Sequence[Sequence[int]] | None = None,
    log_progress: bool = False,
    time_unit_s: float = 1e-3,
    max_arcs: int = 300_000,
    **model_options: Any,
) -> Result:
    """Solve ``problem`` with CP-SAT within ``time_limit`` seconds of wall time (model building
    and the greedy hint included); see the module doc for the model.

    ``status`` is "optimal" when CP-SAT proved it (on an unpruned model), "feasible" when it
    has a plan, "infeasible" when it proved there is none, "unknown" otherwise (schedule None).
    """
    _require()
    cp = _cp
    assert cp is not None
    t0 = time.perf_counter()
    ev = Evaluator(problem)
    hint_src = "given"
    if hint_routes is None:
        from .greedy import solve_greedy

        g = solve_greedy(problem)
        hint_routes = g.schedule.routes if g.schedule is not None else None
        hint_src = "greedy"
    hint_sched: Schedule | None = None
    if hint_routes is not None:
        hint_sched = ev.schedule(hint_routes)
        if not hint_sched.feasible:
            log.warning("cpsat: hint routes are not a valid plan (%s); ignored", hint_sched.reason)
            hint_routes, hint_sched = None, None
    cm = build_model(problem, hint_routes, time_unit_s=time_unit_s, max_arcs=max_arcs,
                     **model_options)
    build_s = time.perf_counter() - t0

    solver = cp.CpSolver()
    prm = solver.parameters
    prm.max_time_in_seconds = max(0.05, float(time_limit) - build_s)
    prm.num_workers = max(1, int(workers))
    prm.random_seed = int(seed)
    prm.log_search_progress = bool(log_progress)
    if log_progress:
        prm.log_to_stdout = False
        solver.log_callback = lambda line: log.info("cpsat: %s", line)
    cb = _Progress(cm, ev, t0)
    status = solver.solve(cm.model, cb)
    wall = time.perf_counter() - t0
    name = solver.status_name(status)

    stats: dict[str, Any] = {
        "agents": 1,
        "solver": "cpsat",
        "wall_s": round(wall, 3),
        "build_s": round(build_s, 3),
        "cpsat_status": name,
        "branches": int(solver.num_branches),
        "conflicts": int(solver.num_conflicts),
        "solutions": cb.solutions,
        "workers": prm.num_workers,
        "objective_mode": cm.mode,
        "time_unit_s": cm.unit,
        "variables": len(cm.model.proto.variables),
        "constraints": len(cm.model.proto.constraints),
        "arcs": cm.n_arcs,
        "pruned": cm.pruned,
        "hint": hint_src if hint_routes is not None else None,
        "evaluations": ev.evaluations,
    }
    if hint_sched is not None:
        stats["hint_makespan_s"] = hint_sched.makespan
        stats["hint_cost_kj"] = hint_sched.cost

    if status not in (cp.OPTIMAL, cp.FEASIBLE):
        res_status = "infeasible" if status == cp.INFEASIBLE and not cm.pruned else "unknown"
        return Result(problem, "cpsat", res_status, None, stats=stats, seed=seed,
                      history=cb.history)

    values = np.asarray(solver.response_proto.solution, np.int64)
    routes = cm.routes_from(values)
    sched = ev.schedule(routes)
    if not sched.feasible:  # cannot happen for a correct model; never hand out a bad plan
        log.error("cpsat: decoded plan is not valid (%s)", sched.reason)
        if cb.best is None:
            return Result(problem, "cpsat", "unknown", None, stats=stats, seed=seed)
        sched = ev.schedule(cb.best[1])
    elif cb.best is not None and cb.best[0] < cm.objective_of(sched.makespan, sched.cost) - 1e-12:
        sched = ev.schedule(cb.best[1])  # an earlier solution decodes better (rounding)
    if not cb.history or cb.history[-1][1:] != (sched.makespan, sched.cost):
        cb.history.append((wall, sched.makespan, sched.cost))

    raw_bound = float(solver.best_objective_bound)
    raw_obj = float(solver.objective_value)
    best = cm.objective_of(sched.makespan, sched.cost)
    stats["objective"] = best
    if cm.mode == "makespan":
        stats["model_makespan_s"] = raw_obj * cm.unit
    else:
        stats["model_objective"] = (raw_obj + cm.obj_offset) / cm.obj_scale
    stats["bound_slack_s" if cm.mode == "makespan" else "bound_slack"] = (
        cm.bound_slack_units * cm.unit if cm.mode == "makespan"
        else cm.bound_slack_units / cm.obj_scale)
    if not cm.pruned:
        if cm.mode == "makespan":
            b = max(0.0, (raw_bound - cm.bound_slack_units) * cm.unit)
            stats["bound_makespan_s"] = b
            stats["gap"] = (sched.makespan - b) / sched.makespan if sched.makespan > 0 else 0.0
        else:
            b = max(0.0, (raw_bound + cm.obj_offset - cm.bound_slack_units) / cm.obj_scale)
            stats["bound_objective"] = b
            if cm.mode == "cost":
                stats["bound_cost_kj"] = b
            stats["gap"] = (best - b) / best if best > 0 else 0.0
    res_status = "optimal" if status == cp.OPTIMAL and not cm.pruned else "feasible"
    sched_front = [(sched.makespan, sched.cost)]
    return Result(problem, "cpsat", res_status, sched, None, sched_front, stats, seed,
                  cb.history)
