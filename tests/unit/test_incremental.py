"""Incremental evaluation (`mission.schedule.IncrementalEvaluator`) against the full builder:
random missions with precedence, location capacities, payload and release dates, random moves
(relocate, swap, tail exchange, insertion, a move inside a route); status, makespan, cost and
every start time must be the full builder's."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mission.problem import Problem, compile_mission
from mission.schedule import FULL, INCREMENTAL, OK, Evaluator, IncrementalEvaluator

SETTINGS = settings(max_examples=300, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


@st.composite
def missions(draw: st.DrawFn, capacities: bool | None = None) -> dict[str, Any]:
    n_loc = draw(st.integers(2, 4))
    coords = draw(st.lists(st.tuples(st.integers(0, 9), st.integers(0, 9)),
                           min_size=n_loc, max_size=n_loc, unique=True))
    locs = [f"L{i}" for i in range(n_loc)]
    if capacities is None:
        capacities = draw(st.booleans())
    cap_loc = "L1" if capacities else None
    locations: dict[str, Any] = {n: [float(x), float(y)] for n, (x, y) in zip(locs, coords)}
    if cap_loc:
        locations[cap_loc] = {"xy": locations[cap_loc], "capacity": draw(st.integers(1, 2))}
    types = ["t0", "t1"]
    robots = []
    for i in range(draw(st.integers(2, 4))):
        r: dict[str, Any] = {"id": f"r{i}", "type": types[i % 2] if i < 2 else
                             draw(st.sampled_from(types)), "start": draw(st.sampled_from(locs)),
                             "speed_mps": draw(st.sampled_from([0.5, 1.0, 2.0])),
                             "power_w": float(draw(st.integers(0, 50)))}
        if draw(st.integers(0, 3)) == 0:
            r["end"] = draw(st.sampled_from(locs))
        if draw(st.integers(0, 3)) == 0:
            r["payload"] = 2.0
        if draw(st.integers(0, 3)) == 0:
            r["available_s"] = float(draw(st.integers(0, 10)))
        robots.append(r)
    n_act = draw(st.integers(3, 12))
    actions = []
    for k in range(n_act):
        by = {t: {"duration_s": float(draw(st.integers(0, 9))),
                  "cost_kj": float(draw(st.integers(0, 3)))}
              for t in draw(st.lists(st.sampled_from(types), min_size=1, unique=True))}
        a: dict[str, Any] = {"id": f"a{k}", "at": draw(st.sampled_from(locs)), "by": by}
        if draw(st.booleans()):
            a["to"] = draw(st.sampled_from(locs))
        if draw(st.integers(0, 4)) == 0:
            a["load"] = float(draw(st.sampled_from([-1.0, 1.0])))
        if draw(st.integers(0, 4)) == 0:
            a["earliest_s"] = float(draw(st.integers(0, 20)))
        if cap_loc and draw(st.integers(0, 2)) == 0:
            a["claim" if draw(st.booleans()) else "release"] = {cap_loc: 1}
        actions.append(a)
    perm = draw(st.permutations(range(n_act)))
    prec = [[f"a{perm[i]}", f"a{perm[j]}"] for i in range(n_act) for j in range(i + 1, n_act)
            if draw(st.integers(0, 4)) == 0]
    return {"name": "inc", "robots": robots, "locations": locations,
            "tree": {"id": "root", "q": draw(st.sampled_from(["AND", "OR"])),
                     "children": [{"action": a["id"]} for a in actions]},
            "actions": actions, "precedence": prec,
            "criteria": {"makespan": 0.5, "cost": 0.5}}


def base_routes(draw: st.DrawFn, p: Problem) -> list[list[int]]:
    """Chosen actions on random capable robots in a topological order (so mostly valid)."""
    chosen = [a for a in range(p.n_actions) if draw(st.integers(0, 4)) > 0] or [0]
    from agents.search.greedy import topological_order

    routes: list[list[int]] = [[] for _ in range(p.n_robots)]
    for a in topological_order(p, chosen):
        routes[draw(st.sampled_from([int(r) for r in p.capable_robots(a)]))].append(a)
    return routes


def random_move(draw: st.DrawFn, p: Problem, routes: list[list[int]]
                ) -> tuple[list[tuple[int, list[int]]], list[int]]:
    """(changes, floating actions) of one random move."""
    placed = [(r, k) for r, route in enumerate(routes) for k in range(len(route))]
    out = [a for a in range(p.n_actions) if not any(a in r for r in routes)]
    kind = draw(st.sampled_from(["relocate", "swap", "tails", "insert", "inside"]))
    if kind == "insert" and out:
        x = draw(st.sampled_from(out))
        r = draw(st.integers(0, p.n_robots - 1))
        k = draw(st.integers(0, len(routes[r])))
        return [(r, routes[r][:k] + [x] + routes[r][k:])], []
    r1, k1 = draw(st.sampled_from(placed))
    a = routes[r1][k1]
    if kind == "inside":
        rest = routes[r1][:k1] + routes[r1][k1 + 1:]
        k = draw(st.integers(0, len(rest)))
        return [(r1, rest[:k] + [a] + rest[k:])], [a] if draw(st.booleans()) else []
    r2 = draw(st.integers(0, p.n_robots - 1).filter(lambda r: r != r1))
    if kind == "swap" and routes[r2]:
        k2 = draw(st.integers(0, len(routes[r2]) - 1))
        b = routes[r2][k2]
        n1, n2 = list(routes[r1]), list(routes[r2])
        n1[k1], n2[k2] = b, a
        return [(r1, n1), (r2, n2)], [a, b]
    if kind == "tails":
        k2 = draw(st.integers(0, len(routes[r2])))
        return [(r1, routes[r1][: k1 + 1] + routes[r2][k2:]),
                (r2, routes[r2][:k2] + routes[r1][k1 + 1:])], []
    k2 = draw(st.integers(0, len(routes[r2])))
    return [(r1, routes[r1][:k1] + routes[r1][k1 + 1:]),
            (r2, routes[r2][:k2] + [a] + routes[r2][k2:])], [a]


@given(data=st.data())
@SETTINGS
def test_incremental_equals_the_full_builder(data: st.DataObject) -> None:
    p = compile_mission(data.draw(missions()), "inc")
    ev = Evaluator(p)
    routes = base_routes(data.draw, p)
    inc = IncrementalEvaluator(ev)
    if inc.load(routes)[0] != OK:
        return
    for _ in range(4):
        changes, floating = random_move(data.draw, p, routes)
        got = inc.evaluate(changes, floating, times=True)
        times = (ev.start.copy(), ev.finish.copy(), ev.travel.copy())
        full = [list(r) for r in routes]
        for r, new in changes:
            full[r] = new
        want = ev.evaluate(full)
        assert got[0] == want[0], (changes, got, want)
        if want[0] != OK:
            continue
        assert got[1] == pytest.approx(want[1], rel=1e-12, abs=1e-9)
        assert got[2] == pytest.approx(want[2], rel=1e-9, abs=1e-9)
        acts = [a for r in full for a in r]
        for mine, theirs in zip(times, (ev.start, ev.finish, ev.travel)):
            np.testing.assert_array_equal(mine[acts], theirs[acts])


@given(data=st.data())
@settings(SETTINGS, max_examples=100)
def test_capacities_fall_back_to_the_full_builder(data: st.DataObject) -> None:
    """With location capacities every move is scheduled in full (the event-driven path)."""
    p = compile_mission(data.draw(missions(capacities=True)), "inc")
    inc = IncrementalEvaluator(Evaluator(p))
    routes = base_routes(data.draw, p)
    if inc.load(routes)[0] != OK:
        return
    inc.evaluate(*random_move(data.draw, p, routes))
    assert inc.full == 1 and inc.incremental == 0


def line() -> Problem:
    """One robot, actions at x = 1..4 along a line, a second robot at x = 10."""
    return compile_mission({
        "name": "line",
        "robots": [{"id": "r0", "type": "t", "start": "p0", "speed_mps": 1.0},
                   {"id": "r1", "type": "t", "start": "p5", "speed_mps": 1.0}],
        "locations": {f"p{i}": [float(i if i < 5 else 10), 0.0] for i in range(6)},
        "tree": {"id": "root", "q": "AND", "children": [f"a{i}" for i in range(1, 5)]},
        "actions": [{"id": f"a{i}", "at": f"p{i}", "by": {"t": {"duration_s": 1}}}
                    for i in range(1, 5)],
        "precedence": [["a1", "a2"]],
        "criteria": {"makespan": 1.0, "cost": 0.0},
    })


def test_a_move_in_time_order_is_incremental_and_touches_what_it_moves() -> None:
    p = line()
    inc = IncrementalEvaluator(Evaluator(p))
    assert inc.load([[0, 1, 2, 3], []])[0] == OK
    # a4 (index 3) to the robot at x = 10: only a4 moves
    st_, mk, _ = inc.evaluate([(0, [0, 1, 2]), (1, [3])], [3])
    assert st_ == OK and inc.incremental == 1 and inc.touched == 1
    assert mk == pytest.approx(7.0)  # r0: 1 + 1 + 1 + 1 + 1 + 1 = 6; r1: 6 + 1 = 7


def test_an_order_that_could_deadlock_is_scheduled_in_full() -> None:
    p = line()
    inc = IncrementalEvaluator(Evaluator(p))
    inc.load([[0, 2, 3], [1]])
    # a2 before a1 on one robot while a1 -> a2: the ranks are out of order, so the full
    # builder decides, and it finds the deadlock
    st_, _, _ = inc.evaluate([(0, [1, 0, 2, 3]), (1, [])], [1])
    assert st_ != OK and inc.full == 1
    assert FULL != INCREMENTAL


@given(data=st.data())
@settings(SETTINGS, max_examples=150)
def test_screened_insertion_is_valid_and_scored_exactly(data: st.DataObject) -> None:
    """The screened best insertion of large plans (``insertion.screened_best_insertion``)
    on small ones: its place gives the makespan and cost it claims, and never deadlocks."""
    from mission.schedule.insertion import screened_best_insertion

    p = compile_mission(data.draw(missions(capacities=False)), "inc")
    ev = Evaluator(p)
    routes = base_routes(data.draw, p)
    out = [a for a in range(p.n_actions) if not any(a in r for r in routes)]
    if not out or ev.evaluate(routes)[0] != OK:
        return
    x = data.draw(st.sampled_from(out))
    got = screened_best_insertion(IncrementalEvaluator(ev), routes, x,
                                  np.ones(p.n_robots, np.int8))
    if got is None or got[0] < 0:
        return
    r, pos, mk, c = got
    routes[r].insert(pos, x)
    st_, mk2, c2 = ev.evaluate(routes)
    assert st_ == OK
    assert mk == pytest.approx(mk2, abs=1e-9) and c == pytest.approx(c2, rel=1e-9, abs=1e-9)
