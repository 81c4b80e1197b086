"""The makespan lower bound (mission.bounds): textbook cases, and below every plan."""

from __future__ import annotations

import pytest

from agents.search.greedy import solve_greedy
from mission.bounds import LowerBound, lower_bound
from mission.problem import compile_mission
from scenarios.greenhouse import build_greenhouse, generate_greenhouse


def _mission(available_b: float = 0.0) -> dict:
    """Type A (two robots): chain a1 -> a2 -> a3 of 1, 2, 3 s. Type B (one robot): two
    independent 4 s jobs. Robot a-2 is slower (it takes 2x as long)."""
    robots = [{"id": "a-1", "type": "A", "start": "p"}, {"id": "a-2", "type": "A", "start": "p"},
              {"id": "b-1", "type": "B", "start": "p", "available_s": available_b}]
    actions = [{"id": f"a{i}", "at": "p", "by": {"a-1": {"duration_s": i},
                                                  "a-2": {"duration_s": 2 * i}}}
               for i in (1, 2, 3)]
    actions += [{"id": f"b{i}", "at": "p", "by": {"B": {"duration_s": 4}}} for i in (1, 2)]
    return {"name": "lb", "robots": robots, "locations": {"p": [0.0, 0.0]},
            "tree": {"id": "root", "q": "AND", "children": [a["id"] for a in actions]},
            "actions": actions, "precedence": [["a1", "a2"], ["a2", "a3"]],
            "criteria": {"makespan": 1.0, "cost": 0.0}}


def test_textbook_bounds() -> None:
    p = compile_mission(_mission())
    lb = lower_bound(p, range(p.n_actions))
    assert lb.critical_path_s == pytest.approx(6.0)  # 1 + 2 + 3 at the shortest durations
    assert lb.per_type_s == {"A": pytest.approx(3.0), "B": pytest.approx(8.0)}  # 6 / 2, 8 / 1
    assert lb.value == pytest.approx(8.0)
    assert lb.gap(10.0) == pytest.approx(0.25)


def test_availability_counts() -> None:
    p = compile_mission(_mission(available_b=5.0))
    lb = lower_bound(p, range(p.n_actions))
    assert lb.per_type_s["B"] == pytest.approx(13.0)  # busy until 5 s, then 8 s of work
    assert lb.critical_path_s == pytest.approx(9.0)  # b1 cannot start before 5 s


def test_shared_work_is_in_no_type_bound() -> None:
    m = _mission()
    m["actions"][3]["by"] = {"A": {"duration_s": 4}, "B": {"duration_s": 4}}
    p = compile_mission(m)
    assert lower_bound(p, range(p.n_actions)).per_type_s["B"] == pytest.approx(4.0)


def test_empty_choice_is_zero() -> None:
    assert LowerBound(0.0).value == 0.0 and LowerBound(0.0).gap(5.0) == 0.0


@pytest.mark.parametrize("make", [
    lambda: build_greenhouse(4), lambda: build_greenhouse(1),
    lambda: generate_greenhouse(100, 25, {"ugv": 2, "mobile_manipulator": 1,
                                          "stationary_manipulator": 1}, seed=2),
])
def test_bound_is_below_the_plan_and_in_its_stats(make) -> None:  # type: ignore[no-untyped-def]
    p = compile_mission(make())
    res = solve_greedy(p)
    lb = lower_bound(p, [a for r in res.schedule.routes for a in r])
    assert 0 < lb.value <= res.makespan + 1e-6
    stats = res.plan()["stats"]
    assert stats["lower_bound_s"] == pytest.approx(lb.value, abs=1e-3)
    assert stats["gap"] == pytest.approx(lb.gap(res.makespan), abs=1e-4)


def test_cost_bound_takes_each_action_at_its_cheapest_robot() -> None:
    from mission.bounds import cost_lower_bound

    m = _mission()
    for a in m["actions"][:3]:
        a["by"] = {"a-1": {"duration_s": 1, "cost_kj": 2.0}, "a-2": {"duration_s": 1,
                                                                     "cost_kj": 0.5}}
    p = compile_mission(m)
    assert cost_lower_bound(p, [0, 1, 2]) == pytest.approx(1.5)
    assert cost_lower_bound(p, []) == 0.0
    plan = solve_greedy(p)
    assert plan.cost >= cost_lower_bound(p, range(p.n_actions)) - 1e-9
