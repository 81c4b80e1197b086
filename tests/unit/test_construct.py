"""The list-schedule construction (agents.search.construct) and the first plan built on it."""

from __future__ import annotations

import pytest
from validator import check_plan

from agents.search.construct import KEY_FINISH, KEY_START, construct
from agents.search.greedy import first_plan, greedy_insertion, solve_greedy
from mission.decompose import decompose
from mission.plan import export_mission, plan_dict
from mission.problem import compile_mission
from mission.schedule import OK, Evaluator
from scenarios import resolve
from scenarios.greenhouse import build_greenhouse, generate_greenhouse

TEAM = {"ugv": 16, "mobile_manipulator": 10, "stationary_manipulator": 6}


def _valid(problem, routes) -> list[str]:  # type: ignore[no-untyped-def]
    ev = Evaluator(problem)
    sched = ev.schedule(routes)
    assert sched.status == OK, sched.reason
    return check_plan(export_mission(problem), plan_dict(problem, sched))


def test_construction_at_1000_plants_is_valid_and_uses_every_robot() -> None:
    """The issue's mission: 1,000 plants, 32 robots; every robot of every type gets work."""
    problem = compile_mission(generate_greenhouse(1000, 250, TEAM, seed=1))
    dec = decompose(problem, mu=10, k=5)
    routes = construct(problem, dec.alternatives[0].actions)
    assert routes is not None
    assert sorted(a for r in routes for a in r) == dec.alternatives[0].actions
    idle = [problem.robot_ids[i] for i, r in enumerate(routes) if not r]
    assert idle == []
    assert _valid(problem, routes) == []


@pytest.mark.parametrize("setup", [1, 2, 3, 4, 5])
def test_construction_on_the_paper_greenhouse_is_valid_or_none(setup: int) -> None:
    """With the workspace's four holders the list schedule may get stuck (then None, and
    best insertion takes over); whatever it returns is valid."""
    problem = compile_mission(build_greenhouse(setup))
    for alt in decompose(problem, mu=10, k=5).alternatives:
        for key in (KEY_START, KEY_FINISH):
            routes = construct(problem, alt.actions, keys=(key,))
            if routes is not None:
                assert _valid(problem, routes) == []


@pytest.mark.parametrize("name", ["cmdvrp:p01", "cmdvrp:p01+prec", "jobshop:ft06", "fjsp:mk01"])
def test_construction_on_other_scenarios_is_valid(name: str) -> None:
    """Payloads (pickup and delivery), precedence chains, machines of different speeds."""
    data, source = resolve(name)
    problem = compile_mission(data, source)
    alt = decompose(problem, mu=10, k=5).alternatives[0]
    routes = construct(problem, alt.actions)
    if routes is not None:
        assert _valid(problem, routes) == []
    assert first_plan(problem, alt.actions) is not None


def test_first_plan_is_never_worse_than_best_insertion_on_small_missions() -> None:
    problem = compile_mission(build_greenhouse(4))
    ev = Evaluator(problem)
    for alt in decompose(problem, mu=10, k=5).alternatives:
        ins = greedy_insertion(problem, alt.actions, ev)
        got = first_plan(problem, alt.actions, ev)
        assert got is not None and ins is not None
        s_got, s_ins = ev.evaluate(got), ev.evaluate(ins)
        assert s_got[0] == OK
        assert ev.score(s_got[1], s_got[2]) <= ev.score(s_ins[1], s_ins[2]) + 1e-12


def test_no_robot_idles_while_work_it_can_do_waits() -> None:
    """Two identical carriers, four independent jobs at one place: both get two (best
    insertion on an empty plan would also split them; the list schedule must)."""
    mission = {
        "name": "idle",
        "robots": [{"id": f"c{i}", "type": "c", "start": "home", "speed_mps": 1.0}
                   for i in (1, 2)],
        "locations": {"home": [0.0, 0.0], "far": [10.0, 0.0]},
        "tree": {"id": "root", "q": "AND", "children": [f"j{i}" for i in range(4)]},
        "actions": [{"id": f"j{i}", "at": "far", "by": {"c": {"duration_s": 100}}}
                    for i in range(4)],
        "criteria": {"makespan": 1.0, "cost": 0.0},
    }
    problem = compile_mission(mission)
    routes = construct(problem, list(range(4)))
    assert routes is not None and sorted(len(r) for r in routes) == [2, 2]
    assert Evaluator(problem).evaluate(routes)[1] == pytest.approx(210.0)


def test_solve_greedy_at_200_plants_is_valid() -> None:
    problem = compile_mission(generate_greenhouse(200, 50, {"ugv": 4, "mobile_manipulator": 2,
                                                           "stationary_manipulator": 2}, seed=3))
    res = solve_greedy(problem)
    assert res.feasible
    assert check_plan(export_mission(problem), res.plan()) == []
