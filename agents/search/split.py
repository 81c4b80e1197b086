"""The relaxation's split of the work as a plan: a mode of ``branch_shift`` (ruin.py).

``mission.bounds.split_bound`` solves a relaxation of every choice of ways: how much of each
task goes which way so that every robot type's work and the cost balance best. On the
generated greenhouses that split is nearly whole (each plant one way) and far from stage
1's, which sends the plants through the workspace until the arms and UGVs end last: at
1,000 plants / 32 robots the rounded split rebuilt by the list schedule scores 0.552
against the first plan's 0.644 (docs/search.md, "At scale"). ``branch_shift``'s first call
in an agent returns that plan (computed once per agent, kept in ``ctx.cache``); later calls
shift from the plan they are given, as before."""

from __future__ import annotations

import numpy as np

from mission.bounds import split_bound
from mission.check import completes_tree
from mission.problem import Problem
from mission.schedule import OK, Evaluator, Routes

from .construct import construct
from .operators import Context, freeze


def round_split(problem: Problem, fractions: np.ndarray) -> list[int] | None:
    """The actions of a whole choice near ``fractions`` (per action, 0..1): top down, every
    child of a task that needs all; else the children with the largest mean share, as many
    as the task needs, and any more at 0.5 or over that it may have. None if that choice
    does not complete the tree or holds an action no robot can do."""
    out: list[int] = []
    stack = [problem.root]
    while stack:
        nd = problem.nodes[stack.pop()]
        if nd.is_leaf:
            out.append(nd.action)
            continue
        assert nd.qaf is not None
        k = len(nd.children)
        need, most = nd.qaf.min_children(k), nd.qaf.max_children(k)
        if need >= k:
            stack.extend(nd.children)
            continue
        share = [float(np.mean(fractions[problem.nodes[c].actions]))
                 if problem.nodes[c].actions else 0.0 for c in nd.children]
        ranked = sorted(range(k), key=lambda j: (-share[j], j))
        take = ranked[:need] + [j for j in ranked[need:most] if share[j] >= 0.5]
        stack.extend(nd.children[j] for j in sorted(take))
    acts = sorted(out)
    if not problem.capable[acts].any(axis=1).all() or not completes_tree(problem, acts):
        return None
    return acts


def split_plan(problem: Problem, evaluator: Evaluator) -> tuple[Routes, float, float] | None:
    """The plan of the relaxation's rounded split, built by the list schedule (routes,
    makespan, cost), or None if the split does not round to a whole choice or its plan does
    not schedule. The broker sends it with a large mission as a balanced first plan
    (``MissionMsg.split_plans``): 0.6 CPU-s at 1,000 plants, makespan 4,518 s against the
    stage 1 alternatives' 7,679-7,729 s."""
    acts = round_split(problem, split_bound(problem, evaluator.weights).fractions)
    if acts is None:
        return None
    out = construct(problem, acts, evaluator)
    if out is None:
        return None
    routes = freeze(out)
    st, mk, c = evaluator.evaluate(routes)
    return None if st != OK else (routes, mk, c)


#: ``ctx.cache`` key: the agent has the split's plan already (made, or taken from the broker)
TRIED = "relaxed_split_tried"


def relaxed_split(routes: Routes, ctx: Context) -> Routes | None:
    """The plan of the relaxation's rounded split, built by the list schedule, the first
    time an agent asks (None after that, or if it does not schedule or is ``routes``)."""
    if ctx.cache.get(TRIED):
        return None
    ctx.cache[TRIED] = True
    made = split_plan(ctx.problem, ctx.evaluator)
    if made is None:
        return None
    return None if made[0] == routes else made[0]
