"""The broker's take of a robot's elites (``agents.broker.receive._take_elites``, issue 27):
kept as claimed for the merge, which re-evaluates every plan; only a plan claimed better
than the coalition's best is re-evaluated at once (it may become the best), a false claim
is found out there, and the merge refuses what is not a plan."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np

from agents.broker.receive import _take_elites
from agents.search.cbm import CBMAgent, CBMConfig
from agents.search.merge import merge_plans
from mission.decompose import decompose
from mission.problem import compile_mission
from mission.schedule import Evaluator
from scenarios.greenhouse import build_greenhouse
from transport.messages import Elite, ElitesMsg


def _setup():
    problem = compile_mission(build_greenhouse(4))
    agent = CBMAgent("a", problem, decompose(problem), np.random.default_rng(1), CBMConfig())
    agent.initialise()
    ev = Evaluator(problem)
    b = SimpleNamespace(
        rs=SimpleNamespace(roster=["r1"], problem=problem, ev=ev),
        heard=SimpleNamespace(last_elites={}, elites_rejected=0),
        best=SimpleNamespace(claim=None, score=math.inf, sender=None, history=[]),
        clock=SimpleNamespace(t_improved=None, t_search=None, t_plan=None))
    return problem, agent, ev, b


def _msg(plans: list[tuple[list[list[int]], float, float]]) -> ElitesMsg:
    return ElitesMsg(sender="r1", mission_id="m", seq=1, revision=0, best_score=0.0,
                     elites=[Elite(routes=r, makespan=mk, cost=c) for r, mk, c in plans])


def test_only_plans_claimed_better_than_the_best_are_evaluated_and_a_false_claim_is_found(
        ) -> None:
    problem, agent, ev, b = _setup()
    plans = [([list(r) for r in routes], mk, c)
             for routes, (mk, c) in zip(agent.population, agent.objs)][:3]
    plans.sort(key=lambda p: ev.score(p[1], p[2]))
    _take_elites(b, _msg(plans))
    assert b.best.claim is not None and b.best.sender == "r1"
    assert b.best.score == ev.score(plans[0][1], plans[0][2])
    assert len(b.heard.last_elites["r1"]) == 3  # as claimed, for the merge
    n = ev.evaluations
    _take_elites(b, _msg(plans[1:]))  # claimed no better than the best: nothing evaluated
    assert ev.evaluations == n
    # a false claim (a plan claimed far better than it is) is evaluated and not taken
    lie = (plans[2][0], plans[0][1] / 2, plans[0][2] / 2)
    best = b.best.score
    _take_elites(b, _msg([lie]))
    assert ev.evaluations == n + 1 and b.best.score == best
    # not a plan at all: refused here when claimed better, and by the merge in any case
    broken = ([[]] * problem.n_robots, 1.0, 1.0)
    _take_elites(b, _msg([broken]))
    assert b.heard.elites_rejected == 1 and b.best.score == best
    merged = merge_plans([("r1", b.heard.last_elites["r1"])], (problem, Evaluator(problem)))
    assert merged.rejected == 1 and merged.offered == 1
