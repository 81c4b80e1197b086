"""The plan in force as a genotype of what is left of it (a repair's seed).

When a plan being carried out is repaired, its remainder (``agents.search.replan.remainder``:
the actions not done nor running, for the robots alive) is planned again. The plan in force
is the obvious first answer: each live robot keeps its remaining actions in its order, and
the actions of robots gone (and those a robot can no longer do) are reinserted at their
best feasible place (``operators.insert_actions``, precedence first). When they find no
feasible place (a location's capacity: a plant brought into the workspace one action at a
time holds a unit until its release is placed, and a full plan has no room for it), the
plan's choice of ways is kept and its order built again (``greedy.first_plan``: the list
schedule, claims and releases in step). That genotype seeds
every agent of the repair (the team's and the broker's fallback), so that the search starts
from the current plan repaired instead of from scratch::

    routes = plan_as_genotype(rest, plan, ctx, rng)   # None when it cannot be repaired
"""

from __future__ import annotations

from mission.check import completes_tree, completion
from mission.decompose import Decomposition
from mission.plan import Plan
from mission.problem import Problem
from mission.schedule import OK

from .greedy import first_plan
from .operators import Context, Rng, Routes, freeze, insert_actions


def plan_as_genotype(rest: Problem, plan: Plan, ctx: Context, rng: Rng) -> Routes | None:
    """``plan``'s remaining actions as a genotype of ``rest`` (``ctx.problem``): robots
    by id, each action kept on its robot in the plan's order if that robot is one of
    ``rest``'s and can do it, the others reinserted. A choice the plan's actions leave open
    (a branch abandoned, a task reopened) is completed by :func:`completed`. None when the
    genotype cannot be completed or does not schedule, even built again from its choice."""
    routes: list[list[int]] = [[] for _ in rest.robot_ids]
    orphans: list[int] = []
    seen: set[int] = set()
    for rid, entries in plan.schedules.items():
        r = rest.robot_index.get(rid)
        for e in entries:
            a = rest.action_index.get(e.action)
            if a is None or a in seen:
                continue
            seen.add(a)
            if r is not None and rest.capable[a, r]:
                routes[r].append(a)
            else:
                orphans.append(a)
    chosen = {a for a in seen if rest.capable[a].any()}  # a choice nobody left can do
    if len(chosen) < len(seen) or not completes_tree(rest, sorted(chosen)):
        chosen = completed(rest, ctx.decomposition, chosen) or set()
        if not chosen or not completes_tree(rest, sorted(chosen)):
            return None
        routes = [[a for a in r if a in chosen] for r in routes]
        placed = {a for r in routes for a in r}
        orphans = sorted(chosen - placed)
    got = insert_actions(routes, sorted(orphans), ctx, rng) if orphans else routes
    if got is not None:
        out = freeze(got)
        if ctx.evaluate(out)[0] == OK:
            return out
    # reinsertion found no room: the plan's ways, in an order built again
    rebuilt = first_plan(rest, sorted(chosen), ctx.evaluator)
    if rebuilt is None:
        return None
    out = freeze(rebuilt)
    return out if ctx.evaluate(out)[0] == OK else None


def completed(rest: Problem, dec: Decomposition | None, chosen: set[int]) -> set[int] | None:
    """``chosen`` with what completes ``rest``'s tree added: a partly done branch
    completed (the plan's choice kept), a choice short of children given the untouched
    ones with the best of stage 1's alternatives (``dec``). None when it cannot."""
    if dec is None:
        return None
    nodes = rest.nodes
    complete, touched = completion(rest, chosen)
    out = set(chosen)

    def fix(i: int) -> bool:
        """Node ``i`` made complete in ``out``; False when it cannot be."""
        nd = nodes[i]
        if complete[i]:
            return True
        if nd.is_leaf:
            out.add(int(nd.action))
            return bool(rest.capable[int(nd.action)].any())
        assert nd.qaf is not None
        kids = nd.children
        if nd.qaf.min_children(len(kids)) == len(kids):  # AND, SEQ: every child
            return all([fix(c) for c in kids])
        done = []
        for c in (c for c in kids if touched[c]):
            if fix(c):
                done.append(c)
            else:  # a branch that cannot be completed: dropped, the choice open again
                out.difference_update(int(a) for a in nodes[c].actions)
        if nd.qaf.complete(len(kids), len(done)):
            return True
        cands = sorted((c for c in kids if c not in done and len(dec.node_alts[c]) > 0),
                       key=lambda c: -float(dec.node_alts[c].score[0]))
        for c in cands:
            out.update(int(a) for a in dec.expand(c, 0).actions)
            done.append(c)
            if nd.qaf.complete(len(kids), len(done)):
                return True
        return False

    return out if fix(rest.root) else None
