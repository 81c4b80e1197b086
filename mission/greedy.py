"""Constructive planner: greedy best insertion that respects precedence.

Actions are inserted one at a time at their best feasible place over all robots (lowest
criteria-weighted makespan and cost of the whole schedule so far), in a topological order of
the precedence graph so that every action's predecessors are already placed. It gives the
optimizer its initial solutions and is the ``--solver greedy`` baseline.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from .problem import Problem
from .schedule import Evaluator

if TYPE_CHECKING:
    from .result import Result

log = logging.getLogger(__name__)


def topological_order(problem: Problem, actions: Sequence[int]) -> list[int]:
    """Kahn's order over the chosen actions; ties go to the longest mean duration first."""
    chosen = set(int(a) for a in actions)
    indeg = {a: 0 for a in chosen}
    for a in chosen:
        for p in problem.preds(a):
            if int(p) in chosen:
                indeg[a] += 1
    cap = problem.capable
    # mean over the capable robots; 0 for an action nobody can do (no "empty slice" warning)
    mean_d = np.where(cap, problem.duration, 0.0).sum(axis=1) / np.maximum(cap.sum(axis=1), 1)
    key = {a: (-float(np.nan_to_num(mean_d[a])), a) for a in chosen}
    ready = sorted((a for a in chosen if indeg[a] == 0), key=key.__getitem__)
    out: list[int] = []
    while ready:
        a = ready.pop(0)
        out.append(a)
        for s in problem.succs(a):
            s = int(s)
            if s in chosen:
                indeg[s] -= 1
                if indeg[s] == 0:
                    ready.append(s)
                    ready.sort(key=key.__getitem__)
    if len(out) != len(chosen):
        raise ValueError("precedence among the chosen actions has a cycle")
    return out


def greedy_insertion(
    problem: Problem,
    actions: Sequence[int],
    evaluator: Evaluator | None = None,
    routes: list[list[int]] | None = None,
    order: Sequence[int] | None = None,
) -> list[list[int]] | None:
    """Routes holding ``actions`` inserted in ``order`` (default topological); None if stuck."""
    ev = evaluator or Evaluator(problem)
    routes = [list(r) for r in routes] if routes is not None else [[] for _ in problem.robot_ids]
    for a in order if order is not None else topological_order(problem, actions):
        r, pos, _, _ = ev.best_insertion(routes, a)
        if r < 0:
            log.debug("greedy: no feasible place for %s", problem.action_ids[a])
            return None
        routes[r].insert(pos, a)
    return routes


def solve_greedy(problem: Problem, mu: int = 10, k: int = 5) -> Result:
    """Stage 1, then greedy insertion of each of its ``k`` best alternatives; the best wins."""
    import time

    from .decompose import decompose
    from .result import Result

    t0 = time.perf_counter()
    dec = decompose(problem, mu=mu, k=k)
    ev = Evaluator(problem)
    best = None
    for alt in dec.alternatives:
        routes = greedy_insertion(problem, alt.actions, ev)
        if routes is None:
            continue
        sched = ev.schedule(routes)
        key = ev.score(sched.makespan, sched.cost)
        if best is None or key < best[0]:
            best = (key, sched, alt)
    stats = {"agents": 1, "evaluations": ev.evaluations, "wall_s": time.perf_counter() - t0,
             "stage1_s": dec.elapsed_s, "alternatives": len(dec.alternatives)}
    if best is None:
        return Result(problem, "greedy", "infeasible", None, stats=stats)
    return Result(problem, "greedy", "feasible", best[1], best[2],
                  [(best[1].makespan, best[1].cost)], stats)
