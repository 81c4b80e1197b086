"""Constructive planner: greedy best insertion that respects precedence.

Actions are inserted one at a time at their best feasible place over all robots (lowest
criteria-weighted makespan and cost of the whole schedule so far), in a topological order of
the precedence graph so that every action's predecessors are already placed. It gives the
optimizer its initial solutions and is the ``--solver greedy`` baseline.
"""

from __future__ import annotations

import heapq
import logging
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from agents.search.construct import construct
from mission.problem import Problem
from mission.schedule import OK, Evaluator

if TYPE_CHECKING:
    from mission.result import Result

log = logging.getLogger(__name__)

#: below this many actions best insertion is cheap, and is tried as well (the best plan wins)
INSERTION_BELOW = 150
#: with working-time limits, up to this many (best insertion is cubic in the actions: at
#: 1,000 it takes longer than the whole search is given)
LIMITED_INSERTION_BELOW = 500


def _mean_duration(problem: Problem) -> np.ndarray:
    cap = problem.capable
    # mean over the capable robots; 0 for an action nobody can do (no "empty slice" warning)
    return np.where(cap, problem.duration, 0.0).sum(axis=1) / np.maximum(cap.sum(axis=1), 1)


def _held_releases(problem: Problem, chosen: set[int]) -> set[int]:
    """Units already held (after a replan): the releases that return them, with their
    ancestors among ``chosen``, which ``topological_order`` puts first."""
    needed: set[int] = set()
    held = set(np.flatnonzero(problem.res_init).tolist())
    for a in chosen:
        rel = held.intersection(
            problem.release_res[problem.release_ptr[a] : problem.release_ptr[a + 1]].tolist())
        if not rel:
            continue
        # a release whose own task holds no claim of that location returns a held unit
        # (a plant already in the workspace: its delivery is done)
        parent = problem.nodes[int(problem.leaf_of[a])].parent
        siblings = problem.nodes[parent].actions if parent >= 0 else []
        if not any(rel.intersection(problem.claim_res[problem.claim_ptr[b] :
                                                      problem.claim_ptr[b + 1]].tolist())
                   for b in siblings if b in chosen):
            needed |= _ancestors_in(problem, a, chosen) | {a}
    return needed


def topological_order(
    problem: Problem, actions: Sequence[int], rng: np.random.Generator | None = None
) -> list[int]:
    """Kahn's order over the chosen actions; ties go to the longest mean duration first
    (or at random with ``rng``: a random topological order).

    With location capacities the order also keeps few claims open: an action that helps
    release a claim already placed (an ancestor of its release) goes before anything else,
    and new claims go last. Partial plans built in this order rarely fill a location with
    claims whose releases are not placed yet (the greenhouse's workspace: a group's plants
    are all delivered, worked on and taken back before the next group comes in).
    """
    chosen = set(int(a) for a in actions)
    indeg = {a: 0 for a in chosen}
    for a in chosen:
        for p in problem.preds(a):
            if int(p) in chosen:
                indeg[a] += 1
    mean_d = _mean_duration(problem)
    if problem.has_limits:
        # robots with a working-time limit: the actions farthest from every robot first,
        # while each robot still has the time to reach them (farthest-first insertion);
        # a random order only shuffles that a little
        mean_d = mean_d + problem.least_trip
        if rng is not None:
            mean_d = mean_d * rng.uniform(0.5, 1.5, problem.n_actions)
    elif rng is not None:
        mean_d = rng.random(problem.n_actions)
    resources = problem.has_resources
    claims = np.diff(problem.claim_ptr) > 0 if resources else None
    needed: set[int] = set()

    def key(a: int) -> tuple[int, int, float, int]:
        cls = 1
        claim = 0
        if claims is not None:
            claim = int(claims[a])
            cls = 0 if a in needed else (2 if claim else 1)
        return (cls, claim, -float(mean_d[a]), a)

    if resources and problem.res_init.size and problem.res_init.any():
        needed |= _held_releases(problem, chosen)
    ready = [(key(a), a) for a in chosen if indeg[a] == 0]
    heapq.heapify(ready)
    out: list[int] = []
    while ready:
        _, a = heapq.heappop(ready)
        out.append(a)
        if claims is not None and claims[a]:
            grown = _release_ancestors(problem, a, chosen) - needed
            if grown:
                needed |= grown
                # keys of waiting actions may have dropped: rebuild the heap
                ready = [(key(b), b) for _, b in ready]
                heapq.heapify(ready)
        for s in problem.succs(a):
            s = int(s)
            if s in chosen:
                indeg[s] -= 1
                if indeg[s] == 0:
                    heapq.heappush(ready, (key(s), s))
    if len(out) != len(chosen):
        raise ValueError("precedence among the chosen actions has a cycle")
    return out


def _release_ancestors(problem: Problem, claim: int, chosen: set[int]) -> set[int]:
    """The chosen actions that must happen before some action releasing what ``claim`` takes
    (the releases themselves included)."""
    locs = set(problem.claim_res[problem.claim_ptr[claim] : problem.claim_ptr[claim + 1]].tolist())
    # descendants of the claim that release one of its locations
    seen = {claim}
    stack = [claim]
    releases = []
    while stack:
        v = stack.pop()
        for s in problem.succs(v):
            s = int(s)
            if s in chosen and s not in seen:
                seen.add(s)
                stack.append(s)
                rel = problem.release_res[problem.release_ptr[s] : problem.release_ptr[s + 1]]
                if locs.intersection(rel.tolist()):
                    releases.append(s)
    out = set(releases)
    for r in releases:
        out |= _ancestors_in(problem, r, chosen)
    return out


def _ancestors_in(problem: Problem, a: int, chosen: set[int]) -> set[int]:
    """The chosen actions that must precede ``a`` (transitively, through chosen ones)."""
    out: set[int] = set()
    stack = [a]
    while stack:
        v = stack.pop()
        for p in problem.preds(v):
            p = int(p)
            if p in chosen and p not in out:
                out.add(p)
                stack.append(p)
    return out


def greedy_insertion(
    problem: Problem,
    actions: Sequence[int],
    evaluator: Evaluator | None = None,
    routes: list[list[int]] | None = None,
    order: Sequence[int] | None = None,
) -> list[list[int]] | None:
    """Routes holding ``actions`` inserted in ``order`` (default topological); None if stuck.

    With working-time limits, a pass stuck by the criteria's weights is tried again
    weighing the makespan alone: inserting where the plan ends soonest spreads the work
    over the robots and leaves each the slack its limit needs (the cheapest place fills
    one route up to its limit and strands the far actions)."""
    ev = evaluator or Evaluator(problem)
    order = list(order) if order is not None else topological_order(problem, actions)
    got = _insert_all(problem, ev, routes, order)
    if got is None and problem.has_limits:
        got = balanced_insertion(problem, ev, routes, order)
    return got


def balanced_insertion(problem: Problem, ev: Evaluator, routes: list[list[int]] | None,
                       order: Sequence[int]) -> list[list[int]] | None:
    """Best insertion in ``order`` weighing the makespan alone (cost only to break ties)."""
    kept = ev.weights
    ev.weights = (kept[0] + kept[1], 1e-6 * kept[1])
    try:
        return _insert_all(problem, ev, routes, order)
    finally:
        ev.weights = kept


def _insert_all(problem: Problem, ev: Evaluator, routes: list[list[int]] | None,
                order: Sequence[int]) -> list[list[int]] | None:
    out = [list(r) for r in routes] if routes is not None else [[] for _ in problem.robot_ids]
    for a in order:
        r, pos, _, _ = ev.best_insertion(out, a)
        if r < 0:
            log.debug("greedy: no feasible place for %s", problem.action_ids[a])
            return None
        out[r].insert(pos, a)
    return out


def first_plan(
    problem: Problem, actions: Sequence[int], evaluator: Evaluator | None = None,
    insertion_below: int = INSERTION_BELOW,
) -> list[list[int]] | None:
    """A first valid plan of ``actions``: the list schedule (``construct``: near-linear), and
    on small missions, or when no list schedule is valid, best insertion too; the better one
    by the criteria wins. With working-time limits best insertion is tried on larger missions
    too (``LIMITED_INSERTION_BELOW``), by the criteria and weighing the makespan alone (the
    list schedule, a dispatcher by time, strands far actions there and is often far from the
    criteria's best)."""
    ev = evaluator or Evaluator(problem)
    found = [r for r in (construct(problem, actions, ev),) if r is not None]
    limited = problem.has_limits and len(actions) <= LIMITED_INSERTION_BELOW
    if len(actions) <= insertion_below or not found or limited:
        order = topological_order(problem, actions)
        ins = _insert_all(problem, ev, None, order)
        if ins is not None:
            found.append(ins)
        # weighing the makespan alone: when stuck by the weights (as greedy_insertion), and
        # always when limited; never the same routes twice
        if problem.has_limits and (ins is None or limited):
            bal = balanced_insertion(problem, ev, None, order)
            if bal is not None:
                found.append(bal)
    scored = []
    for i, routes in enumerate(found):
        st, mk, c = ev.evaluate(routes)
        if st == OK:
            scored.append((ev.score(mk, c), i))
    return found[min(scored)[1]] if scored else None


def solve_greedy(problem: Problem, mu: int = 10, k: int = 5) -> Result:
    """Stage 1, then a first plan (``first_plan``) of each of its ``k`` best alternatives;
    the best wins."""
    import time

    from mission.decompose import decompose
    from mission.result import Result

    t0 = time.perf_counter()
    dec = decompose(problem, mu=mu, k=k)
    ev = Evaluator(problem)
    best = None
    for alt in dec.alternatives:
        routes = first_plan(problem, alt.actions, ev)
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
