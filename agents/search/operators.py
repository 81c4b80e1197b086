"""Genetic operators on the genotype: one ordered list of action indices per robot.

Each operator is a small pure function: it takes routes (tuples, never changed in place), a
:class:`Context` and a seeded ``numpy.random.Generator`` and returns new routes, or ``None``
when it has nothing valid to offer. Every place an action is (re)inserted at comes from the
schedule builder's best insertion, which tries only the feasibility window of the precedence
graph and rejects any order that would deadlock; moves that do not insert (swaps,
reversals) are checked by evaluation. So no operator returns a deadlocking order, and
none loses or duplicates an action.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from agents.search.greedy import topological_order
from mission.decompose import Decomposition
from mission.problem import Problem
from mission.schedule import MOVE, OK, REVERSE, SWAP, Evaluator, Routes

from .granular import evaluate_routes, size_budget
from .routing import fast_arrays, fast_reinsert, freeze

Rng = np.random.Generator


@dataclass
class Context:
    """What operators need to know about the problem, computed once per agent."""

    problem: Problem
    evaluator: Evaluator
    decomposition: Decomposition | None = None
    #: robot -> depot id (robots starting at one place share a depot)
    depot: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int32))
    #: actions that robots of more than one depot can do and that lie between depots
    borderline: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int32))
    #: tasks whose QAF lets the search choose children (XOR, OR, ...)
    choice_nodes: list[int] = field(default_factory=list)
    has_prec: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    #: what operators keep between calls (the granular ones' incremental evaluator)
    cache: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def build(
        cls, problem: Problem, evaluator: Evaluator | None = None,
        decomposition: Decomposition | None = None, borderline_ratio: float = 0.6,
    ) -> Context:
        ev = evaluator or Evaluator(problem)
        _, depot = np.unique(problem.start, return_inverse=True)
        depot = depot.astype(np.int32)
        border: list[int] = []
        n_depots = int(depot.max()) + 1 if depot.size else 0
        if n_depots > 1:
            for a in range(problem.n_actions):
                robots = problem.capable_robots(a)
                deps = np.unique(depot[robots])
                if deps.size < 2:
                    continue
                # distance from the action to each depot able to do it (Ombuki-Berman's rule)
                d = np.array([
                    problem.distance(int(problem.start[robots[depot[robots] == k][0]]),
                                     int(problem.at[a]))
                    for k in deps
                ])
                d.sort()
                if d[1] <= 0 or d[0] / d[1] >= borderline_ratio or d[1] - d[0] < 1e-9:
                    border.append(a)
        choice = [
            n.index for n in problem.nodes
            if n.qaf is not None and not (
                n.qaf.min_children(len(n.children)) == len(n.children)
            )
        ]
        has_prec = (np.diff(problem.pred_ptr) + np.diff(problem.succ_ptr)
                    + np.diff(problem.claim_ptr) + np.diff(problem.release_ptr)) > 0
        return cls(problem, ev, decomposition, depot, np.array(border, np.int32), choice,
                   has_prec)

    def evaluate(self, routes: Sequence[Sequence[int]]) -> tuple[int, float, float]:
        # large missions: a plan close to the last one is scored incrementally
        return evaluate_routes(self, routes)

    def score(self, mk: float, cost: float) -> float:
        return self.evaluator.score(mk, cost)


# --------------------------------------------------------------------------- helpers


def remove(routes: Routes, actions: set[int]) -> list[list[int]]:
    return [[a for a in r if a not in actions] for r in routes]


def insert_actions(
    routes: list[list[int]], actions: Sequence[int], ctx: Context, rng: Rng,
    robots: Sequence[int] | None = None,
) -> list[list[int]] | None:
    """Reinsert ``actions`` one by one at their best feasible place (BCRC's rule):
    the constrained ones first, in topological order, then the rest in random order. On
    pure routing (``routing.fast_arrays``) each place is scored in O(1) instead of by
    scheduling the whole plan; the caller's evaluation by the builder still decides."""
    acts = [int(a) for a in actions]
    if robots is None and fast_arrays(ctx) is not None:
        return fast_reinsert(routes, acts, ctx, rng, blink=0.0)
    constrained = {a for a in acts if ctx.has_prec[a]}
    free = [a for a in acts if not ctx.has_prec[a]]
    order: list[int] = []
    if len(constrained) == 1:
        order = list(constrained)
    elif constrained:
        # a topological order of everything chosen, so that order through already placed
        # actions counts too, restricted to what is inserted
        placed = [a for r in routes for a in r]
        order = [a for a in topological_order(ctx.problem, placed + sorted(constrained))
                 if a in constrained]
    if free:
        order += [free[i] for i in rng.permutation(len(free))]
    out = [list(r) for r in routes]
    for a in order:
        r, pos, _, _ = ctx.evaluator.best_insertion(out, a, robots)
        if r < 0:
            return None
        out[r].insert(pos, a)
    return out


def _checked(routes: Sequence[Sequence[int]], ctx: Context) -> Routes | None:
    st, _, _ = ctx.evaluate(routes)
    return freeze(routes) if st == OK else None


def _pick_robot(routes: Routes, rng: Rng, min_len: int = 1) -> int:
    cands = [i for i, r in enumerate(routes) if len(r) >= min_len]
    return -1 if not cands else int(cands[rng.integers(len(cands))])


# --------------------------------------------------------------------------- crossover


def bcrc(p1: Routes, p2: Routes, ctx: Context, rng: Rng) -> tuple[Routes, Routes] | None:
    """Best-Cost Route Crossover: a route of each parent is removed from the other parent
    and its actions reinserted there at their best feasible places."""
    r1 = _pick_robot(p1, rng)
    r2 = _pick_robot(p2, rng)
    if r1 < 0 or r2 < 0:
        return None
    children = []
    for base, donor_route in ((p1, p2[r2]), (p2, p1[r1])):
        present = {a for r in base for a in r}
        moved = [a for a in donor_route if a in present]  # keep the base's decomposition
        child = insert_actions(remove(base, set(moved)), moved, ctx, rng)
        if child is None:
            return None
        children.append(freeze(child))
    return children[0], children[1]


# --------------------------------------------------------------------------- mutations


def segment_reversal(routes: Routes, ctx: Context, rng: Rng) -> Routes | None:
    """Reverse a random segment of one robot's route."""
    r = _pick_robot(routes, rng, 2)
    if r < 0:
        return None
    n = len(routes[r])
    i, j = sorted(rng.choice(n, size=2, replace=False).tolist())
    new = list(routes)
    route = list(routes[r])
    route[i : j + 1] = route[i : j + 1][::-1]
    new[r] = tuple(route)
    return _checked(new, ctx)


def _move_between(
    routes: Routes, ctx: Context, rng: Rng, same_depot: bool
) -> Routes | None:
    p = ctx.problem
    src = _pick_robot(routes, rng)
    if src < 0:
        return None
    a = int(routes[src][rng.integers(len(routes[src]))])
    cands = [
        r for r in range(p.n_robots)
        if r != src and p.capable[a, r] and (ctx.depot[r] == ctx.depot[src]) == same_depot
    ]
    if not cands:
        return None
    dst = int(cands[rng.integers(len(cands))])
    out = insert_actions(remove(routes, {a}), [a], ctx, rng, robots=[dst])
    return None if out is None else freeze(out)


def intra_depot_swap(routes: Routes, ctx: Context, rng: Rng) -> Routes | None:
    """Move a random action to another robot of the same depot (its best place there)."""
    return _move_between(routes, ctx, rng, same_depot=True)


def inter_depot_swap(routes: Routes, ctx: Context, rng: Rng) -> Routes | None:
    """Move a random borderline action to a robot of another depot able to do it."""
    p = ctx.problem
    placed = {a: i for i, r in enumerate(routes) for a in r}
    border = [int(a) for a in ctx.borderline if int(a) in placed]
    if not border:
        return None
    a = border[rng.integers(len(border))]
    src = placed[a]
    cands = [r for r in range(p.n_robots)
             if p.capable[a, r] and ctx.depot[r] != ctx.depot[src]]
    if not cands:
        return None
    dst = int(cands[rng.integers(len(cands))])
    out = insert_actions(remove(routes, {a}), [a], ctx, rng, robots=[dst])
    return None if out is None else freeze(out)


def single_action_rerouting(routes: Routes, ctx: Context, rng: Rng) -> Routes | None:
    """Remove one random action and reinsert it at the best feasible place of all robots."""
    r = _pick_robot(routes, rng)
    if r < 0:
        return None
    a = int(routes[r][rng.integers(len(routes[r]))])
    out = insert_actions(remove(routes, {a}), [a], ctx, rng)
    return None if out is None else freeze(out)


def critical_path(routes: Routes, ctx: Context) -> list[int]:
    """The actions of one critical path of the schedule (from the last to finish back to
    the start): each starts exactly when its robot's previous action and travel end or when
    a predecessor finishes. Moving one of these is what can shorten the makespan."""
    st, mk, _ = ctx.evaluate(routes)
    if st != OK or not any(routes):
        return []
    ev = ctx.evaluator
    start, finish, travel = ev.start, ev.finish, ev.travel
    where = {a: (r, k) for r, route in enumerate(routes) for k, a in enumerate(route)}
    chosen = set(where)
    cur = max(chosen, key=lambda a: (finish[a], -a))
    path = [cur]
    tol = 1e-6 * max(1.0, mk)
    while True:
        r, k = where[cur]
        nxt = -1
        if k > 0:
            prev = routes[r][k - 1]
            if abs(finish[prev] + travel[cur] - start[cur]) <= tol:
                nxt = prev
        if nxt < 0:
            for p in ctx.problem.preds(cur):
                p = int(p)
                if p in chosen and abs(finish[p] - start[cur]) <= tol:
                    nxt = p
                    break
        if nxt < 0 or nxt in path:
            return path
        path.append(nxt)
        cur = nxt


def critical_rerouting(routes: Routes, ctx: Context, rng: Rng) -> Routes | None:
    """Remove an action of the critical path and reinsert it at its best feasible place."""
    path = critical_path(routes, ctx)
    if not path:
        return None
    a = int(path[rng.integers(len(path))])
    out = insert_actions(remove(routes, {a}), [a], ctx, rng)
    return None if out is None else freeze(out)


#: evaluation work of one ``critical_swap`` call on large plans (``granular.size_budget``):
#: 100,000 // actions trials, 28 at 1,000 plants
SWAP_WORK = 100_000


def critical_swap(routes: Routes, ctx: Context, rng: Rng) -> Routes | None:
    """Intensifier: swap two neighbours of one robot's route that are both on the critical
    path (the job shop's N1 move), first improvement, while that improves."""
    st, mk, c = ctx.evaluate(routes)
    if st != OK:
        return None
    best = ctx.score(mk, c)
    cur = routes
    improved = False
    # every trial is a full evaluation: bounded on large plans (1.4 s a call at 2,000 plants)
    trials = size_budget(sum(len(r) for r in routes), 1 << 30, SWAP_WORK, 8)
    for _ in range(50):
        path = set(critical_path(cur, ctx))
        moves = [(r, k) for r, route in enumerate(cur) for k in range(len(route) - 1)
                 if route[k] in path and route[k + 1] in path]
        found = False
        for i in rng.permutation(len(moves)):
            if trials <= 0:
                return cur if improved else None
            trials -= 1
            r, k = moves[int(i)]
            route = list(cur[r])
            route[k], route[k + 1] = route[k + 1], route[k]
            trial = cur[:r] + (tuple(route),) + cur[r + 1 :]
            st, mk2, c2 = ctx.evaluate(trial)
            if st == OK and ctx.score(mk2, c2) < best - 1e-12:
                best, cur, improved, found = ctx.score(mk2, c2), trial, True, True
                break
        if not found:
            break
    return cur if improved else None


def critical_blocks(routes: Routes, ctx: Context) -> list[tuple[int, int, int]]:
    """Blocks of the critical path: runs of consecutive critical actions on one robot, as
    (robot, first position, last position)."""
    return blocks_of(routes, critical_path(routes, ctx))


def blocks_of(routes: Routes, path: list[int]) -> list[tuple[int, int, int]]:
    """Blocks of a critical path (given from the last action back to the first), as
    (robot, first position, last position)."""
    where = {a: (r, k) for r, route in enumerate(routes) for k, a in enumerate(route)}
    blocks: list[tuple[int, int, int]] = []
    for a in path[::-1]:
        r, k = where[a]
        if blocks and blocks[-1][0] == r and blocks[-1][2] == k - 1:
            blocks[-1] = (r, blocks[-1][1], k)
        else:
            blocks.append((r, k, k))
    return blocks


def chosen_child(ctx: Context, node: int, chosen: set[int]) -> list[int]:
    nd = ctx.problem.nodes[node]
    return [pos for pos, c in enumerate(nd.children)
            if chosen.intersection(ctx.problem.nodes[c].actions)]


def active(ctx: Context, node: int, chosen: set[int]) -> bool:
    """Whether a task counts in the current decomposition (its ancestors chose its branch)."""
    nodes = ctx.problem.nodes
    child = node
    parent = nodes[node].parent
    while parent >= 0:
        pq = nodes[parent].qaf
        assert pq is not None
        if pq.min_children(len(nodes[parent].children)) != len(nodes[parent].children):
            if not chosen.intersection(nodes[child].actions):
                return False
        child, parent = parent, nodes[parent].parent
    return True


def _branch_actions(ctx: Context, child_node: int, rng: Rng) -> list[int] | None:
    """Actions of one stage-1 alternative of a branch (random among the kept ones)."""
    dec = ctx.decomposition
    if dec is None:
        return None
    alts = dec.node_alts[child_node]
    if len(alts) == 0:
        return None
    # the best alternative most of the time, another one of the kept ones sometimes
    j = 0 if rng.random() < 0.7 else int(rng.integers(len(alts)))
    return dec.expand(child_node, j).actions


def xor_switch(routes: Routes, ctx: Context, rng: Rng) -> Routes | None:
    """Switch one choice of the decomposition: drop a branch's actions, insert another's.

    For an XOR task: its chosen branch is replaced by another (one of stage 1's kept
    alternatives for that branch). For OR-like tasks: a branch is added or, when more than
    the minimum are done, dropped. Lets the search correct stage 1.
    """
    if not ctx.choice_nodes or ctx.decomposition is None:
        return None
    chosen = {a for r in routes for a in r}
    nodes = ctx.problem.nodes
    cands = [n for n in ctx.choice_nodes if active(ctx, n, chosen)]
    if not cands:
        return None
    node = int(cands[rng.integers(len(cands))])
    nd = nodes[node]
    assert nd.qaf is not None
    done = chosen_child(ctx, node, chosen)
    n = len(nd.children)
    lo, hi = nd.qaf.min_children(n), nd.qaf.max_children(n)
    viable = [p for p in range(n) if len(ctx.decomposition.node_alts[nd.children[p]]) > 0]
    add_opts = [p for p in viable if p not in done]
    ops: list[tuple[str, int, int]] = []
    for d in done:
        for a in add_opts:
            ops.append(("swap", d, a))
    if len(done) < hi:
        ops += [("add", -1, a) for a in add_opts]
    if len(done) > max(lo, 1):
        ops += [("drop", d, -1) for d in done]
    if not ops:
        return None
    kind, out_pos, in_pos = ops[int(rng.integers(len(ops)))]
    drop: set[int] = set()
    if out_pos >= 0:
        drop = chosen.intersection(nodes[nd.children[out_pos]].actions)
    add: list[int] = []
    if in_pos >= 0:
        got = _branch_actions(ctx, nd.children[in_pos], rng)
        if got is None:
            return None
        add = [a for a in got if a not in chosen or a in drop]
    out = insert_actions(remove(routes, drop), add, ctx, rng)
    return None if out is None else freeze(out)


# --------------------------------------------------------------------------- intensifiers


def _local_search(routes: Routes, ctx: Context, rng: Rng, kind: int,
                  budget: int = 400) -> Routes | None:
    """First-improvement descent on one random robot's route; None if nothing improves.

    The candidates of each step are tried in a random order by the schedule builder's
    ``first_route_move`` kernel; the descent goes on from every improvement until a step
    finds none or ``budget`` candidates were tried.
    """
    r = _pick_robot(routes, rng, 2)
    if r < 0:
        return None
    st, mk, c = ctx.evaluate(routes)
    if st != OK:
        return None
    best = ctx.score(mk, c)
    cur = list(routes)
    improved = False
    tried = 0
    while tried < budget:
        moves = _candidate_moves(len(cur[r]), kind)
        moves = moves[rng.permutation(len(moves))]
        m, score, n = ctx.evaluator.first_route_move(cur, r, kind, moves, best, budget - tried)
        tried += n
        if m < 0:
            break
        i, j = int(moves[m, 0]), int(moves[m, 1])
        cur[r] = tuple(_APPLY[kind](list(cur[r]), i, j))
        best, improved = score, True
    return freeze(cur) if improved else None


def _candidate_moves(n: int, kind: int) -> np.ndarray:
    """(i, j) pairs: i < j for swaps and reversals, every i != j for moves."""
    if kind == MOVE:
        grid_i, grid_j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
        mask = grid_i != grid_j
        return np.stack([grid_i[mask], grid_j[mask]], axis=1).astype(np.int32)
    ii, jj = np.triu_indices(n, k=1)
    return np.stack([ii, jj], axis=1).astype(np.int32)


def _swap(route: list[int], i: int, j: int) -> list[int]:
    route[i], route[j] = route[j], route[i]
    return route


def _one_move(route: list[int], i: int, j: int) -> list[int]:
    """The action at position i moved to position j (the others shift)."""
    a = route.pop(i)
    route.insert(j, a)
    return route


def _reverse(route: list[int], i: int, j: int) -> list[int]:
    route[i : j + 1] = route[i : j + 1][::-1]
    return route


_APPLY = {SWAP: _swap, MOVE: _one_move, REVERSE: _reverse}


def two_swap(routes: Routes, ctx: Context, rng: Rng) -> Routes | None:
    """Intensifier: exchange two actions of one robot while that improves the plan."""
    return _local_search(routes, ctx, rng, SWAP)


def one_move(routes: Routes, ctx: Context, rng: Rng) -> Routes | None:
    """Intensifier: move one action elsewhere in its robot's route while that improves."""
    return _local_search(routes, ctx, rng, MOVE)


def two_opt(routes: Routes, ctx: Context, rng: Rng) -> Routes | None:
    """Intensifier: 2-opt (reverse the part between two positions) on one robot's route."""
    return _local_search(routes, ctx, rng, REVERSE)
