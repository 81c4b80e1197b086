"""The broker's first plans of a large mission (``MissionMsg.first_plans``): a robot's agent
built from them has the population it would have built itself, and plans that are not
its stage 1's are refused (it builds its own)."""

from __future__ import annotations

import numpy as np
import pytest

from agents.broker.rosters import first_plans
from agents.robot.build import broker_first_plans
from agents.runtime import alternatives_ids
from agents.search.cbm import CBMAgent, CBMConfig
from mission.decompose import decompose
from mission.problem import compile_mission
from mission.schedule import Evaluator
from scenarios.greenhouse import generate_greenhouse
from transport.messages import Codec, Elite, MissionMsg, mission_digest


@pytest.fixture(scope="module")
def big():
    data = generate_greenhouse(60, 15, {"ugv": 2, "mobile_manipulator": 1,
                                        "stationary_manipulator": 1}, 1)
    data["name"] = "fp"
    problem = compile_mission(data, "fp")
    dec = decompose(problem, mu=10, k=3)
    return data, problem, dec


def _msg(data, problem, dec, plans) -> MissionMsg:
    return MissionMsg(sender="broker", mission_id="fp", revision=0, mission=data,
                      digest=mission_digest(data, None), robots=list(problem.robot_ids),
                      seed=1, mu=10, k=3, alternatives=alternatives_ids(problem, dec.alternatives),
                      first_plans=plans)


def _agent(problem, dec, index, seeds=()):
    seq = np.random.SeedSequence(1).spawn(problem.n_robots)[index]
    a = CBMAgent("a", problem, dec, np.random.default_rng(seq), CBMConfig(population=12),
                 alternative_offset=index)
    a.initialise(seeds)
    return a


def test_same_population_as_building_them(big):
    data, problem, dec = big
    assert problem.n_actions > CBMConfig.big
    plans = first_plans(problem, dec, Evaluator(problem))
    assert len(plans) == len(dec.alternatives) > 1
    # through the wire (packed routes) as a robot gets them
    codec = Codec("fp")
    msg = codec.decode(codec.encode(_msg(data, problem, dec, plans)), ("mission",))
    assert msg is not None and len(msg.first_plans) == len(plans)
    for index in (0, 1):
        given = broker_first_plans(msg, problem, dec, index)
        own, taken = _agent(problem, dec, index), _agent(problem, dec, index, given)
        assert taken.population == own.population
        assert taken.objs == own.objs and taken.best_score == own.best_score


def test_small_mission_gets_none(big):
    _, problem, dec = big
    assert first_plans(problem, dec, Evaluator(problem), big=problem.n_actions) == []


def test_plans_not_of_its_stage1_are_refused(big):
    data, problem, dec = big
    plans = first_plans(problem, dec, Evaluator(problem))
    # the first two swapped: plans, but not of the alternatives they stand for
    swapped = [plans[1], plans[0], *plans[2:]]
    assert broker_first_plans(_msg(data, problem, dec, swapped), problem, dec, 0) == []
    # an action twice
    r = [list(x) for x in plans[0].routes]
    r[0] = r[0] + r[0][:1]
    bad = [Elite(routes=r, makespan=1.0, cost=1.0), *plans[1:]]
    assert broker_first_plans(_msg(data, problem, dec, bad), problem, dec, 0) == []
    # too few
    assert broker_first_plans(_msg(data, problem, dec, plans[:-1]), problem, dec, 0) == []
    assert len(broker_first_plans(_msg(data, problem, dec, plans), problem, dec, 0)) == len(plans)


def test_rebuild_takes_them_too(big):
    from agents.robot.build import checked_first_plans
    from agents.roster import quick_initialise

    data, problem, dec = big
    msg = _msg(data, problem, dec, first_plans(problem, dec, Evaluator(problem)))
    built = checked_first_plans(msg, problem, dec)
    assert len(built) == len(dec.alternatives)

    def agent(index, **kw):
        seq = np.random.SeedSequence([1, 1]).spawn(problem.n_robots)[index]
        a = CBMAgent("a", problem, dec, np.random.default_rng(seq), CBMConfig(population=12),
                     alternative_offset=index)
        quick_initialise(a, [], **kw)
        return a

    for index in (0, 2):
        own, taken = agent(index), agent(index, built=built)
        assert taken.population == own.population and taken.objs == own.objs


def test_the_split_plan_is_a_balanced_start_checked_by_the_robot(big):
    """The broker's split plan (``MissionMsg.split_plans``) comes through the wire, enters
    the agent's population with the agent's own objectives, and its ``branch_shift`` does
    not compute it again; a split plan that is not a genotype of the mission is dropped."""
    from agents.broker.rosters import split_plans
    from agents.robot.build import checked_split_plans, take_split_plans
    from agents.search.split import TRIED

    data, problem, dec = big
    ev = Evaluator(problem)
    split = split_plans(problem, ev)
    assert len(split) == 1
    firsts = first_plans(problem, dec, ev)
    # the split is balanced where stage 1's greedy plans are not: a better score
    assert ev.score(split[0].makespan, split[0].cost) < \
        min(ev.score(e.makespan, e.cost) for e in firsts)
    lie = Elite(routes=split[0].routes, makespan=1.0, cost=1.0)  # a claim that is not true
    codec = Codec("fp")
    msg = codec.decode(codec.encode(_msg(data, problem, dec, firsts).model_copy(
        update={"split_plans": [lie]})), ("mission",))
    assert msg is not None
    got = checked_split_plans(msg, problem)
    assert [list(r) for r in got[0]] == split[0].routes
    agent = _agent(problem, dec, 0)
    assert take_split_plans(agent, got) == 1 and agent.ctx.cache[TRIED]
    assert agent.best is not None and agent.best[1] == pytest.approx(split[0].makespan)
    r = [list(x) for x in split[0].routes]
    r[0] = r[0] + r[0][:1]  # an action twice
    bad = _msg(data, problem, dec, firsts).model_copy(
        update={"split_plans": [Elite(routes=r, makespan=1.0, cost=1.0)]})
    assert checked_split_plans(bad, problem) == []
    other = _agent(problem, dec, 0)
    assert take_split_plans(other, []) == 0 and not other.ctx.cache.get(TRIED)


def test_the_merge_holds_the_brokers_own_first_plans(big):
    """A team whose archives did not come still ends with the broker's first plans (the
    split's the best of them), each evaluated again; a plan that is not one is dropped."""
    from types import SimpleNamespace

    from agents.broker.consensus import _own_plans
    from agents.broker.rosters import split_plans
    from agents.search.fitness import Archive

    data, problem, dec = big
    ev = Evaluator(problem)
    firsts, split = first_plans(problem, dec, ev), split_plans(problem, ev)
    r = [list(x) for x in split[0].routes]
    r[0] = r[0] + r[0][:1]  # an action twice: not a plan
    msg = _msg(data, problem, dec, firsts).model_copy(
        update={"split_plans": [*split, Elite(routes=r, makespan=1.0, cost=1.0)]})
    archive = Archive(size=100)
    b = SimpleNamespace(rs=SimpleNamespace(mission_msg=msg, problem=problem, ev=ev))
    assert _own_plans(b, archive) == len(firsts) + 1  # type: ignore[arg-type]
    pick = archive.pick(ev.weights)
    assert pick is not None and pick.makespan == pytest.approx(split[0].makespan)
    assert _own_plans(SimpleNamespace(rs=SimpleNamespace(mission_msg=None)), Archive()) == 0  # type: ignore[arg-type]
