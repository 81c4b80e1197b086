"""Rosters: the mission for the robots still taking part, and genotypes carried over to it.

When a robot is lost (or comes back, or joins) the broker publishes a new *revision* of the
mission: the same mission for the robots of the new roster (:func:`roster_problem`: the
one place a mission is restricted to some of its robots, keeping a criteria override).
Action indices do not change with the roster (the actions are the mission's); robot
indices do, so genotypes move over by robot id.

A robot rebuilds its agent for the new roster and seeds it with its own elites repaired for
the survivors (:func:`repair_routes`): the dead robots' routes are dropped and their actions
reinserted at their best feasible place (``operators.insert_actions``); where an action
nobody left can do sits in a branch of an XOR/OR, the branch is switched to the best of
stage 1's alternatives for a branch the survivors can do (stage 1 run again on the survivors),
as high up the tree as needed. Greedy seeds of the new alternatives complete the population
(:func:`quick_initialise`).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from typing import Any

import numpy as np

from mission.check import completes_tree
from mission.problem import Problem, compile_mission
from mission.schedule import OK

from .search.cbm import CBMAgent
from .search.operators import Context, Routes, freeze, insert_actions

log = logging.getLogger(__name__)


def roster_mission(base: Problem, robots: Sequence[str]) -> dict[str, Any]:
    """The base mission's dict with only ``robots`` (in the mission's order)."""
    keep = set(robots)
    data = base.mission.model_dump(mode="json", exclude_none=True)
    data["robots"] = [r for r in data["robots"] if r["id"] in keep]
    return data


def roster_problem(base: Problem, robots: Sequence[str],
                   criteria_override: dict[str, float] | None = None) -> Problem:
    """The mission for ``robots`` only; MissionError when they cannot complete it."""
    return compile_mission(roster_mission(base, robots), base.source, criteria_override)


def in_base_order(base_robots: Sequence[str], robots: Sequence[str] | set[str]) -> list[str]:
    s = set(robots)
    return [r for r in base_robots if r in s]


def _is_choice(problem: Problem, node: int) -> bool:
    nd = problem.nodes[node]
    return nd.qaf is not None and nd.qaf.min_children(len(nd.children)) != len(nd.children)


def repair_routes(old: Problem, routes: Sequence[Sequence[int]], ctx: Context,
                  rng: np.random.Generator) -> Routes | None:
    """A genotype of ``old`` made a genotype of ``ctx.problem`` (another roster of the same
    mission): routes kept by robot id, orphaned actions reinserted, branches nobody left can
    do switched. None when it cannot be repaired (or does not schedule)."""
    new = ctx.problem
    dec = ctx.decomposition
    if dec is None:
        return None
    try:
        by_robot = {rid: [new.action_index[old.action_ids[int(a)]] for a in r]
                    for rid, r in zip(old.robot_ids, routes)}
    except (KeyError, IndexError, ValueError, TypeError):
        return None
    out: list[list[int]] = []
    for r, rid in enumerate(new.robot_ids):
        out.append([a for a in by_robot.get(rid, []) if new.capable[a, r]])
    chosen = {a for rs in by_robot.values() for a in rs}
    nodes = new.nodes
    for _ in range(len(nodes)):
        bad = [a for a in sorted(chosen) if not new.capable[a].any()]
        if not bad:
            break
        a = bad[0]
        child = int(new.leaf_of[a])
        parent = nodes[child].parent
        fixed = False
        while parent >= 0 and not fixed:
            if _is_choice(new, parent) and len(dec.node_alts[child]) == 0:
                pn = nodes[parent]
                assert pn.qaf is not None
                done = [c for c in pn.children if c != child and chosen.intersection(nodes[c].actions)]
                need = max(pn.qaf.min_children(len(pn.children)), 1) - len(done)
                cands = [c for c in pn.children
                         if c != child and c not in done and len(dec.node_alts[c]) > 0]
                cands.sort(key=lambda c: -float(dec.node_alts[c].score[0]))
                if need <= len(cands):
                    drop = chosen.intersection(nodes[child].actions)
                    add: set[int] = set()
                    for c in cands[:max(need, 0)]:
                        add.update(dec.expand(c, 0).actions)
                    chosen = (chosen - drop) | add
                    out = [[x for x in rr if x not in drop] for rr in out]
                    fixed = True
                    break
            child, parent = parent, nodes[parent].parent
        if not fixed:
            return None
    else:
        return None
    placed = {a for rr in out for a in rr}
    orphans = sorted(chosen - placed)
    if orphans:
        got = insert_actions(out, orphans, ctx, rng)
        if got is None:
            # no feasible place for some (a location's capacity, say): keep the choices of
            # branches, plan them afresh
            from agents.search.greedy import greedy_insertion

            got = greedy_insertion(new, sorted(chosen), ctx.evaluator)
            if got is None:
                return None
        out = [list(r) for r in got]
    fr = freeze(out)
    acts = [a for r in fr for a in r]
    if len(set(acts)) != len(acts) or not completes_tree(new, acts):
        return None
    st, _, _ = ctx.evaluate(fr)
    return fr if st == OK else None


def carried_seeds(agent: CBMAgent | None, ctx: Context, rng: np.random.Generator,
                  n: int = 8) -> list[Routes]:
    """The best of an agent's elites and archive, repaired for ``ctx.problem``."""
    if agent is None:
        return []
    cands: list[tuple[float, Routes]] = []
    seen: set[Routes] = set()
    for routes, mk, c in agent.elites(max(n // 2, 1)):
        if routes not in seen:
            seen.add(routes)
            cands.append((agent.ctx.score(mk, c), routes))
    for e in agent.archive.entries:
        if e.routes not in seen:
            seen.add(e.routes)
            cands.append((agent.ctx.score(e.makespan, e.cost), e.routes))
    cands.sort(key=lambda x: x[0])
    out: list[Routes] = []
    for _, routes in cands[: 2 * n]:
        got = repair_routes(agent.problem, routes, ctx, rng)
        if got is not None and got not in out:
            out.append(got)
        if len(out) >= n:
            break
    return out


def quick_initialise(agent: CBMAgent, seeds: Sequence[Routes], target: int = 12,
                     built: Sequence[Routes] = ()) -> None:
    """Seeds, then the greedy plan of each stage 1 alternative, then greedy plans in random
    orders until ``target`` plans: the population grows to its full size while searching
    (a rebuild costs a tenth of a full ``initialise``). ``built``: the first plans of the
    alternatives, in their order, already made (the broker's, checked by the robot:
    ``agents.robot.build.broker_first_plans``), taken instead of building them again."""
    from agents.search.greedy import first_plan, greedy_insertion

    ev = agent.ctx.evaluator
    for routes in seeds:
        agent._consider(freeze(routes))
    alts = agent.decomposition.alternatives
    attempts = 0
    k = 0
    while alts and (k < len(alts) or len(agent.population) < target) and attempts < 3 * target:
        attempts += 1
        alt = alts[(agent._alt_offset + k) % len(alts)]
        if k >= len(alts) and agent.population and agent.problem.n_actions > agent.config.big:
            agent._fill_by_mutation()  # a large mission: vary the plans there are instead
            break
        order = None if k < len(alts) else agent._random_order(alt.actions)
        at = (agent._alt_offset + k) % len(alts)
        k += 1
        if order is None and len(built) == len(alts):
            made: Any = built[at]
        else:
            made = (first_plan(agent.problem, alt.actions, ev) if order is None
                    else greedy_insertion(agent.problem, alt.actions, ev, order=order))
        if made is not None:
            agent._consider(freeze(made))
    agent.initialised = True
