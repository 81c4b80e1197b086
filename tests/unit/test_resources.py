"""Location capacities and robot payload: enforced by the schedule builder and the planners."""

from __future__ import annotations

import time

import pytest
from validator import check_plan

from agents.search.greedy import solve_greedy
from mission.errors import MissionError
from mission.plan import export_mission
from mission.problem import compile_mission
from mission.schedule import OK, OVERLOAD, RESOURCE_DEADLOCK, Evaluator
from scenarios.greenhouse import build_greenhouse


def holder_mission(capacity: int | None = 1, payload: float | None = None) -> dict:
    """Two carriers each put an item on a one-slot table, a fixed arm works on it there and
    the carrier takes it back. Without the capacity both items sit on the table at once."""
    ws = [4.0, 0.0] if capacity is None else {"xy": [4.0, 0.0], "capacity": capacity}
    robots = [{"id": f"c{i}", "type": "carrier", "start": "home", "speed_mps": 1.0,
               "power_w": 100.0} for i in (1, 2)]
    if payload is not None:
        for r in robots:
            r["payload"] = payload
    robots.append({"id": "arm", "type": "arm", "start": "ws", "speed_mps": 0.0})
    actions, prec = [], []
    for i in (1, 2):
        claim = {"claim": {"ws": 1}} if capacity is not None else {}
        release = {"release": {"ws": 1}} if capacity is not None else {}
        actions += [
            {"id": f"put{i}", "at": "home", "to": "ws", "load": 0.0,
             "by": {"carrier": {"duration_s": 4, "cost_kj": 0.4}}, **claim},
            {"id": f"work{i}", "at": "ws", "by": {"arm": {"duration_s": 10}}},
            {"id": f"take{i}", "at": "ws", "to": "home",
             "by": {"carrier": {"duration_s": 4, "cost_kj": 0.4}}, **release},
        ]
        prec += [[f"put{i}", f"work{i}"], [f"work{i}", f"take{i}"]]
    return {
        "name": "holders",
        "robots": robots,
        "locations": {"home": [0.0, 0.0], "ws": ws},
        "tree": {"id": "root", "q": "AND", "children": [a["id"] for a in actions]},
        "actions": actions,
        "precedence": prec,
        "criteria": {"makespan": 1.0, "cost": 0.0},
    }


IDX = {name: i for i, name in enumerate(["put1", "work1", "take1", "put2", "work2", "take2"])}


def routes(*names_per_robot: list[str]) -> list[list[int]]:
    return [[IDX[n] for n in names] for names in names_per_robot]


def test_capacity_delays_a_claim_until_the_release():
    free = Evaluator(compile_mission(holder_mission(capacity=None)))
    held = Evaluator(compile_mission(holder_mission(capacity=1)))
    g = routes(["put1", "take1"], ["put2", "take2"], ["work1", "work2"])
    st, mk_free, _ = free.evaluate(g)
    assert st == OK
    s_free = free.schedule(g)
    # without the rule both items are on the table at once: put2 starts at 0
    assert s_free.start[IDX["put2"]] == 0.0
    s = held.schedule(g)
    assert s.status == OK
    # with one holder, put2 starts when take1 has finished (t = 4 + 10 + 4 = 18)
    assert s.start[IDX["put2"]] == pytest.approx(s.finish[IDX["take1"]])
    assert s.makespan > mk_free
    assert s.peak_occupancy.tolist() == [1]


def test_plan_that_breaks_the_capacity_is_made_valid_by_the_rule():
    m_held = holder_mission(capacity=1)
    p_free = compile_mission(holder_mission(capacity=None))
    p_held = compile_mission(m_held)
    plan_free = solve_greedy(p_free).plan()
    # judged with the capacity, the plan made without the rule is invalid ...
    problems = check_plan(export_mission(p_held), plan_free)
    assert any("ws" in msg for msg in problems)
    # ... and the plan made with it is valid
    plan = solve_greedy(p_held).plan()
    assert check_plan(export_mission(p_held), plan) == []
    assert plan["resources"]["peak_occupancy"] == {"ws": 1}


def test_resource_deadlock_is_reported_not_looped_on():
    ev = Evaluator(compile_mission(holder_mission(capacity=1)))
    # one carrier puts both items before taking either back: the second put waits for a
    # release that only comes after it on the same robot
    g = routes(["put1", "put2", "take1", "take2"], [], ["work1", "work2"])
    t0 = time.perf_counter()
    st, mk, _ = ev.evaluate(g)
    assert st == RESOURCE_DEADLOCK
    assert mk == float("inf")
    assert time.perf_counter() - t0 < 0.5
    # the same order is fine with two holders
    ev2 = Evaluator(compile_mission(holder_mission(capacity=2)))
    assert ev2.evaluate(g)[0] == OK


def test_insertion_never_picks_a_resource_deadlock():
    p = compile_mission(holder_mission(capacity=1))
    ev = Evaluator(p)
    base = routes(["put1", "put2", "take2"], [], ["work1", "work2"])
    r, pos, mk, _ = ev.best_insertion(base, IDX["take1"])
    assert r >= 0
    base[r].insert(pos, IDX["take1"])
    assert ev.evaluate(base)[0] == OK


def test_payload_limits_what_a_robot_carries():
    m = holder_mission(capacity=None, payload=1.0)
    for a in m["actions"]:
        if a["id"].startswith("put"):
            a["load"] = 1.0
        if a["id"].startswith("take"):
            a["load"] = -1.0
    p = compile_mission(m)
    ev = Evaluator(p)
    both_first = routes(["put1", "put2", "take1", "take2"], [], ["work1", "work2"])
    assert ev.evaluate(both_first)[0] == OVERLOAD
    one_by_one = routes(["put1", "take1", "put2", "take2"], [], ["work1", "work2"])
    assert ev.evaluate(one_by_one)[0] == OK
    assert ev.schedule(one_by_one).peak_load.tolist()[0] == 1.0
    plan = solve_greedy(p).plan()
    assert check_plan(export_mission(p), plan) == []


def test_capacity_errors_are_named():
    m = holder_mission(capacity=1)
    m["actions"][0]["claim"] = {"home": 1, "nowhere": 1, "ws": 3}
    with pytest.raises(MissionError) as err:
        compile_mission(m, "m.json")
    text = str(err.value)
    assert "location 'home' has no capacity" in text
    assert "unknown location 'nowhere'" in text
    assert "claims 3 but 'ws' holds at most 1" in text


def test_load_above_every_payload_is_an_error():
    m = holder_mission(capacity=None, payload=1.0)
    m["actions"][0]["load"] = 5.0
    with pytest.raises(MissionError, match="exceeds the payload"):
        compile_mission(m)


def test_greenhouse_never_holds_more_than_four_plants():
    for setup in (1, 3, 4):
        p = compile_mission(build_greenhouse(setup))
        plan = solve_greedy(p).plan()
        assert plan["resources"]["peak_occupancy"]["ws"] <= 4
        assert check_plan(export_mission(p), plan) == []
