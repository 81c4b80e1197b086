"""The repair by the team without processes: the plan in force as a genotype of what is
left of it (``agents.search.reseed``: the seed every agent of the repair starts from), and
the broker's pick among the robots' plans (``agents.broker.teamrepair.pick_plan``)."""

from __future__ import annotations

import numpy as np
import pytest

from agents.search.operators import Context
from agents.search.replan import remainder
from agents.search.reseed import completed, plan_as_genotype
from agents.search.solve import solve
from mission.check import completes_tree
from mission.decompose import decompose
from mission.execution import Execution, precedence
from mission.plan import Plan
from mission.problem import Problem, compile_mission
from mission.schedule import OK, Evaluator
from scenarios import resolve


@pytest.fixture(scope="module")
def greenhouse() -> tuple[Problem, Plan]:
    data, source = resolve("greenhouse", 4)
    problem = compile_mission(data, source)
    return problem, solve(problem, "greedy").to_plan()


def _seed(problem: Problem, plan: Plan, at: float, alive: list[str]) -> tuple[
        Problem, Plan, tuple[tuple[int, ...], ...] | None]:
    executed = Execution(plan, precedence(problem)).as_executed(at)
    rem = remainder(problem, executed, at, alive)
    assert rem.rest is not None
    ctx = Context.build(rem.rest, Evaluator(rem.rest), decompose(rem.rest, mu=10, k=5))
    return rem.rest, executed, plan_as_genotype(rem.rest, executed, ctx,
                                                np.random.default_rng(1))


@pytest.mark.parametrize("at", [0.0, 150.0, 400.0])
def test_the_seed_is_the_plan_in_force_repaired(greenhouse: tuple[Problem, Plan],
                                                at: float) -> None:
    problem, plan = greenhouse
    rest, executed, seed = _seed(problem, plan, at, ["mm-1", "arm-1"])
    assert seed is not None
    acts = [a for r in seed for a in r]
    assert len(acts) == len(set(acts)) and completes_tree(rest, acts)
    assert Evaluator(rest).evaluate(seed)[0] == OK
    # a survivor keeps its remaining actions in the plan's order (the dead one's inserted)
    for rid in ("mm-1", "arm-1"):
        mine = [rest.action_ids[a] for a in seed[rest.robot_index[rid]]]
        before = [e.action for e in executed.schedules[rid] if e.action in mine]
        assert [a for a in mine if a in before] == before
    # the dead robot's actions a survivor can do went to one (those only it could do went
    # with their branch: the choice was made again)
    left = {e.action for e in executed.schedules["ugv-1"] if e.action in rest.action_index
            and rest.capable[rest.action_index[e.action]].any()}
    assert not left or left & {rest.action_ids[a] for a in acts}


def test_a_reopened_choice_is_completed_from_stage_1(greenhouse: tuple[Problem, Plan]) -> None:
    problem, plan = greenhouse
    rest, _, _ = _seed(problem, plan, 150.0, ["mm-1", "arm-1"])
    dec = decompose(rest, mu=10, k=5)
    best = set(int(a) for a in dec.alternatives[0].actions)
    # a plan with one branch's actions gone: the choice is completed again
    some = sorted(best)[: len(best) // 2]
    out = completed(rest, dec, set(some))
    assert out is not None and set(some) <= out and completes_tree(rest, sorted(out))
    assert completed(rest, None, set(some)) is None


def test_the_broker_picks_the_best_plan_it_re_evaluated(greenhouse: tuple[Problem, Plan]) -> None:
    from agents.broker.teamrepair import pick_plan
    from transport.messages import Elite, FinalMsg

    problem, plan = greenhouse
    executed = Execution(plan, precedence(problem)).as_executed(150.0)
    rem = remainder(problem, executed, 150.0, ["mm-1", "arm-1"])
    rest = rem.rest
    assert rest is not None
    ctx = Context.build(rest, Evaluator(rest), decompose(rest, mu=10, k=5))
    seed = plan_as_genotype(rest, executed, ctx, np.random.default_rng(1))
    assert seed is not None
    _, mk, c = Evaluator(rest).evaluate(seed)

    def final(rid: str, *elites: tuple[list[list[int]], float, float]) -> FinalMsg:
        return FinalMsg(sender=rid, mission_id="m", repair=1, archive=[
            Elite(routes=r, makespan=m, cost=k) for r, m, k in elites])

    routes = [list(r) for r in seed]
    liar = final("mm-1", ([[int(rest.n_actions) + 5]], 1.0, 1.0),  # not a plan of it
                 ([routes[1], routes[0]], 1.0, 1.0))  # routes swapped: not a plan either
    honest = final("arm-1", (routes, mk * 0.5, c))  # a plan, its claim not believed
    result, record = pick_plan(rem, ["mm-1", "arm-1"], {"mm-1": liar, "arm-1": honest},
                               set(), 1)
    assert result is not None and record["by"] == "team" and record["chosen"] == "arm-1"
    assert result.makespan == pytest.approx(mk)  # the broker's evaluation, not the claim
    assert record["proposals"]["mm-1"]["valid"] == 0
    assert record["proposals"]["arm-1"]["plans"] == record["proposals"]["arm-1"]["valid"] == 1
    none, rec = pick_plan(rem, ["mm-1", "arm-1"], {"mm-1": liar}, {"arm-1"}, 1)
    assert none is None and rec["by"] == "broker"
    assert rec["proposals"]["arm-1"] == {"plans": 0, "why": "lost"}


def test_the_pipeline_in_two_halves_is_the_pipeline(greenhouse: tuple[Problem, Plan]) -> None:
    """``remainder`` then ``merged_plan`` (the team's result), or ``replan(rem=...)`` (the
    broker's fallback on the same remainder): the plan ``replan`` makes in one call."""
    from agents.search.replan import merged_plan, replan

    problem, plan = greenhouse
    executed = Execution(plan, precedence(problem)).as_executed(150.0)
    alive = ["mm-1", "arm-1"]
    whole, info = replan(problem, executed, 150.0, alive, solver="greedy", revision=1)
    rem = remainder(problem, executed, 150.0, alive)
    halves, info2 = replan(problem, executed, 150.0, alive, solver="greedy", revision=1,
                           rem=rem)
    assert halves.schedules == whole.schedules and info2.solver == info.solver == "greedy"
    assert rem.rest is not None
    team, info3 = merged_plan(problem, rem, solve(rem.rest, "greedy"), "cbm-team", 1, 1)
    assert team.schedules == whole.schedules and info3.solver == "cbm-team"
    assert team.revision == 1 and set(info3.split.kept_actions) <= set(team.actions or [])
