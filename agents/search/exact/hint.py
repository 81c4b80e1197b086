"""The solution hint: a plan's discrete choices, arcs, integer times, loads and holds, so that
the search starts from a valid plan (the greedy one by default)."""

from __future__ import annotations

import heapq
import logging
from collections.abc import Sequence
from typing import Any

from .backend import Lit, is_var
from .model import CpsatModel

log = logging.getLogger(__name__)


def permute_hint(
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


def add_hint(cm: CpsatModel, hint_routes: Sequence[Sequence[int]]) -> None:
    """Hint the model with a plan: its choices, arcs, integer times, loads and holds."""
    p = cm.problem
    routes = [list(map(int, rt)) for rt in hint_routes]
    chosen = {a for rt in routes for a in rt}
    robot_of = {a: r for r, rt in enumerate(routes) for a in rt}
    hints: dict[int, tuple[Any, int]] = {}

    def hint(lit: Lit, value: bool | int) -> None:
        if not is_var(lit):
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
