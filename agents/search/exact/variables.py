"""The model's variables: a "done" literal per tree node, a presence literal per action and
capable robot, a start (and finish) per action, the makespan and the running loads; kept
with what the constraint families share in :class:`Build`."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mission.problem import Problem

from .backend import BIG, Lit, cp, enforce, is_var
from .data import Units, load_scale, node_feasible


@dataclass
class Build:
    """A model under construction: its variables and what the constraint families add."""

    m: Any
    p: Problem
    u: float
    units: Units
    node_lit: list[Lit]
    done: list[Lit]
    x: dict[tuple[int, int], Lit]
    #: per action, the robots that can do it (none if it cannot be done)
    caps: list[list[int]]
    possible: list[int]
    robot_actions: list[list[int]]
    horizon: int = 0
    start: list[Any] = field(default_factory=list)
    finish: list[Any] = field(default_factory=list)
    makespan: Any = None
    finish_var: dict[int, Any] = field(default_factory=dict)
    aux_hints: list[tuple[Any, str, int, int]] = field(default_factory=list)
    capacity_kind: dict[str, str] = field(default_factory=dict)
    has_load: bool = False
    load_units: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    load_var: dict[int, Any] = field(default_factory=dict)
    #: (literal, kJ) of the cost that depends on choices, and the cost that does not
    cost_terms: list[tuple[Any, float]] = field(default_factory=list)
    cost_const: float = 0.0
    mk_const: int = 0

    def affine_finish(self, a: int) -> Any:
        """finish(a) as something CP-SAT accepts where an affine expression is needed."""
        if len(self.caps[a]) <= 1:
            return self.finish[a]
        if a not in self.finish_var:
            v = self.m.new_int_var(0, self.horizon, f"F[{self.p.action_ids[a]}]")
            self.m.add(v == self.finish[a])
            self.finish_var[a] = v
        return self.finish_var[a]


def new_build(m: Any, p: Problem, u: float, units: Units) -> Build:
    """The tree, assignment and time variables of ``p`` in ``m``, with their links."""
    node_lit, done = _tree_literals(m, p)
    x, caps = _assignment(m, p, done)
    possible = [a for a in range(p.n_actions) if caps[a]]
    robot_actions = [[a for a in possible if r in caps[a]] for r in range(p.n_robots)]
    b = Build(m, p, u, units, node_lit, done, x, caps, possible, robot_actions)
    b.horizon = _horizon(b)
    _times(b)
    return b


def _tree_literals(m: Any, p: Problem) -> tuple[list[Lit], list[Lit]]:
    """Per node and per action, "done": the root is; AND-like nodes share their literal with
    their children; otherwise min_children * done(parent) <= sum(done(children)) <=
    max_children * done(parent). Children nobody present can complete are not done."""
    feasible = node_feasible(p)
    node_lit: list[Lit] = [False] * len(p.nodes)
    node_lit[p.root] = bool(feasible[p.root])
    done: list[Lit] = [False] * p.n_actions
    for node in p.nodes:  # parents come before their children
        lit = node_lit[node.index]
        if node.is_leaf:
            done[node.action] = lit
            continue
        if lit is False:
            continue
        assert node.qaf is not None
        n = len(node.children)
        lo, hi = node.qaf.min_children(n), min(node.qaf.max_children(n), n)
        ok = [c for c in node.children if feasible[c]]
        if lo >= len(ok) and hi >= len(ok):  # every completable child is needed
            if lo > len(ok):  # cannot be completed (the parent only chooses it if it can)
                if is_var(lit):
                    m.add(lit == 0)
                continue
            for c in ok:
                node_lit[c] = lit
            continue
        child = [m.new_bool_var(f"done[{p.nodes[c].id}]") for c in ok]
        for c, v in zip(ok, child):
            node_lit[c] = v
        _choose(m, lit, child, lo, hi)
    return node_lit, done


def _choose(m: Any, lit: Lit, child: list[Any], lo: int, hi: int) -> None:
    if lit is True:
        if lo == hi == 1:
            m.add_exactly_one(child)
        else:
            m.add(sum(child) >= lo)
            m.add(sum(child) <= hi)
    else:
        m.add(sum(child) >= lo * lit)
        m.add(sum(child) <= hi * lit)


def _assignment(m: Any, p: Problem, done: list[Lit]
                ) -> tuple[dict[tuple[int, int], Lit], list[list[int]]]:
    """Per action and capable robot a presence literal x[a, r]; sum_r x[a, r] == done(a)."""
    x: dict[tuple[int, int], Lit] = {}
    caps: list[list[int]] = []
    for a in range(p.n_actions):
        rs = [int(r) for r in np.flatnonzero(p.capable[a])] if done[a] is not False else []
        caps.append(rs)
        if not rs:
            if is_var(done[a]):
                m.add(done[a] == 0)
            done[a] = False
            continue
        if len(rs) == 1:
            x[(a, rs[0])] = done[a]
            continue
        lits = [m.new_bool_var(f"x[{p.action_ids[a]},{p.robot_ids[r]}]") for r in rs]
        for r, v in zip(rs, lits):
            x[(a, r)] = v
        if done[a] is True:
            m.add_exactly_one(lits)
        else:
            m.add(sum(lits) == done[a])
    return x, caps


def _horizon(b: Build) -> int:
    """A semi-active schedule never lasts longer than all possible work in series."""
    un = b.units
    worst = np.zeros(b.p.n_actions, np.int64)
    for r in range(b.p.n_robots):
        acts = b.robot_actions[r]
        if not acts:
            continue
        sub = un.trav[r][np.ix_(acts, acts)]
        tin = np.where(sub < BIG, sub, 0).max(axis=0)
        s_in = np.where(un.start_trav[r][acts] < BIG, un.start_trav[r][acts], 0)
        worst[acts] = np.maximum(worst[acts], un.dur[acts, r] + np.maximum(tin, s_in))
    ends = [int(v) for r in range(b.p.n_robots) for v in un.end_trav[r] if v < BIG]
    return max(int(worst.sum()) + max(ends, default=0), 1)


def _times(b: Build) -> None:
    """S[a] per action (0 when not done), its finish S[a] + sum_r dur[a, r] x[a, r], and the
    makespan M >= finish(a) of every done action."""
    assert cp is not None
    m, p, dur = b.m, b.p, b.units.dur
    b.start = [m.new_int_var(0, b.horizon if b.caps[a] else 0, f"S[{p.action_ids[a]}]")
               for a in range(p.n_actions)]
    for a in range(p.n_actions):
        caps = b.caps[a]
        if not caps:
            b.finish.append(b.start[a])
        elif len(caps) == 1:
            b.finish.append(b.start[a] + int(dur[a, caps[0]]))
        else:
            b.finish.append(b.start[a] + cp.LinearExpr.weighted_sum(
                [b.x[(a, r)] for r in caps], [int(dur[a, r]) for r in caps]))
        if is_var(b.done[a]):
            m.add(b.start[a] == 0).only_enforce_if(~b.done[a])
    b.makespan = m.new_int_var(0, b.horizon, "makespan")
    for a in b.possible:
        enforce(m.add(b.makespan >= b.finish[a]), b.done[a])


def add_load_vars(b: Build) -> None:
    """A running-load variable per action within [0, payload] of the robot that does it
    (carried along the circuit arcs by the sequencing)."""
    p = b.p
    possible = b.possible
    b.has_load = bool(p.load.size) and bool(np.any(p.load[possible] != 0)) if possible else False
    scale = load_scale(p.load[possible]) if b.has_load else 1
    b.load_units = (np.round(p.load * scale).astype(np.int64) if b.has_load
                    else np.zeros(p.n_actions, np.int64))
    if not b.has_load:
        return
    finite = p.payload[np.isfinite(p.payload)]
    top = int(np.sum(np.maximum(b.load_units[possible], 0)))
    if finite.size:
        top = min(top, int(math.floor(float(finite.max()) * scale + 1e-6)))
    for a in possible:
        b.load_var[a] = b.m.new_int_var(0, max(top, 0), f"L[{p.action_ids[a]}]")
        if is_var(b.done[a]):
            b.m.add(b.load_var[a] == 0).only_enforce_if(~b.done[a])
        for r in b.caps[a]:
            if np.isfinite(p.payload[r]):
                cap_r = int(math.floor(float(p.payload[r]) * scale + 1e-6))
                enforce(b.m.add(b.load_var[a] <= cap_r), b.x[(a, r)])
