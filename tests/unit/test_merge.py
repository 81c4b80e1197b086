"""Merge-then-pick, written once (``agents.search.merge``): the coalition's, the broker's at
consensus and in a repair by the team. Sources in their order, every plan re-evaluated
(a claim never believed), a genotype several sent evaluated once, who sent what."""

from __future__ import annotations

import pytest

from agents.search.merge import evaluate_claim, merge_plans, pick_plan
from agents.search.solve import solve
from mission.problem import Problem, compile_mission
from mission.schedule import Evaluator
from scenarios import resolve


@pytest.fixture(scope="module")
def greenhouse() -> Problem:
    data, source = resolve("greenhouse", 4)
    return compile_mission(data, source)


def test_plans_are_merged_in_order_each_evaluated_once_and_picked(greenhouse):
    p = greenhouse
    ev = Evaluator(p)
    plan = solve(p, "greedy").to_plan()
    routes = [[p.action_index[e.action] for e in plan.schedules[r]] for r in p.robot_ids]
    got = evaluate_claim(p, ev, routes)
    assert got is not None
    fr, mk, c = got
    calls = []
    real = ev.evaluate

    def counted(x):  # type: ignore[no-untyped-def]
        calls.append(x)
        return real(x)

    ev.evaluate = counted  # type: ignore[method-assign]
    lie = (routes, mk / 2, c / 2)  # a valid plan with made-up objectives: its own taken
    junk = ([[10**6]], 1.0, 1.0)
    merged = merge_plans([("mm-1", [lie, junk]), ("arm-1", [(routes, mk, c)]),
                          ("ugv-1", [])], (p, ev))
    assert len(calls) == 1  # the same genotype twice: evaluated once
    assert merged.offered == 3 and merged.rejected == 1 and merged.distinct == 2
    assert [(t.offered, t.valid) for t in merged.per.values()] == [(2, 1), (1, 1), (0, 0)]
    assert merged.per["mm-1"].best_score == pytest.approx(ev.score(mk, c))
    assert merged.per["ugv-1"].best_score is None
    assert merged.origin == {fr: "mm-1"}  # the first source that sent it
    [entry] = merged.archive.entries
    assert (entry.makespan, entry.cost) == (mk, c)  # re-evaluated, not the claim
    picked = pick_plan(merged.archive, ev)
    assert picked is not None and picked[0] is entry and picked[1].makespan == mk
    # a process's own plans: taken as offered
    own = merge_plans([("a", [(fr, mk, c)]), ("b", [(fr, mk + 1, c + 1)])], None)
    assert own.offered == 2 and own.rejected == 0 and len(own.archive.entries) == 1
    assert pick_plan(merge_plans([], None).archive, ev) is None
