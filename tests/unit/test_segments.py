"""The routing fast path (``mission.schedule.segments``) against the schedule builder.

Random precedence-free missions of a fleet that does each action alike (one speed, one
power, the same duration and cost on every able robot), with payloads, loads of either
sign, release dates, returns, availabilities and working-time limits: the value of whole
routes by segments, and of every route cut into a prefix, an action and a suffix joined in
O(1), equals the builder's (status, makespan, cost), and the fast insertion's plan is one
the builder finds valid.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from mission.problem import compile_mission
from mission.schedule import OK, OVERLOAD, Evaluator
from mission.schedule.segments import (
    build_route,
    close,
    eval_seq,
    extend,
    insert_all,
    pre_at,
    routes_value,
    routing_arrays,
    single,
    suf_at,
)

SETTINGS = settings(max_examples=25, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                           HealthCheck.filter_too_much])


@st.composite
def fleets(draw: st.DrawFn, robots_max: int = 4, actions_max: int = 10, places_max: int = 5,
           span: int = 9, weights: bool = False) -> dict[str, Any]:
    """A precedence-free mission whose robots do each action alike (larger with the
    arguments; ``weights``: the criteria's weights drawn too, else half and half)."""
    n_loc = draw(st.integers(2, places_max))
    coords = draw(st.lists(st.tuples(st.integers(0, span), st.integers(0, span)),
                           min_size=n_loc, max_size=n_loc, unique=True))
    locs = [f"L{i}" for i in range(n_loc)]
    speed = draw(st.sampled_from([0.5, 1.0, 2.0]))
    power = float(draw(st.integers(0, 50)))
    robots = []
    for i in range(draw(st.integers(1, robots_max))):
        r: dict[str, Any] = {"id": f"r{i}", "type": "t0" if i % 2 == 0 else "t1",
                             "start": draw(st.sampled_from(locs)), "speed_mps": speed,
                             "power_w": power}
        if draw(st.booleans()):
            r["end"] = draw(st.sampled_from(locs))
        if draw(st.integers(0, 2)) == 0:
            r["payload"] = float(draw(st.integers(1, 3)))
        if draw(st.integers(0, 3)) == 0:
            r["available_s"] = float(draw(st.integers(0, 10)))
        if draw(st.integers(0, 2)) == 0:
            r["max_busy_s"] = float(draw(st.integers(5, 80)))
        robots.append(r)
    types = sorted({r["type"] for r in robots})
    actions = []
    for k in range(draw(st.integers(1, actions_max))):
        spec = {"duration_s": float(draw(st.integers(0, 9))),
                "cost_kj": float(draw(st.integers(0, 3)))}
        able = draw(st.lists(st.sampled_from(types), min_size=1, unique=True))
        a: dict[str, Any] = {"id": f"a{k}", "at": draw(st.sampled_from(locs)),
                             "by": {t: dict(spec) for t in able}}
        if draw(st.integers(0, 2)) == 0:
            a["to"] = draw(st.sampled_from(locs))
        if draw(st.integers(0, 2)) == 0:
            a["load"] = float(draw(st.sampled_from([-1.0, 1.0, 2.0])))
        if draw(st.integers(0, 3)) == 0:
            a["earliest_s"] = float(draw(st.integers(0, 30)))
        actions.append(a)
    w = draw(st.sampled_from([0.0, 0.5, 1e-6, 1.0])) if weights else 0.5
    return {"name": "seg", "robots": robots, "locations": dict(zip(locs, map(list, coords))),
            "tree": {"id": "root", "q": "AND", "children": [{"action": a["id"]} for a in actions]},
            "actions": actions, "criteria": {"makespan": w, "cost": 1.0 - w}}


def problem_of(data: st.DataObject, **size: Any) -> Any:
    m = data.draw(fleets(**size))
    try:
        return compile_mission(m, "seg")
    except Exception:  # an impossible limit or an action nobody can do: not this test's case
        assume(False)
        raise


def random_routes(data: st.DataObject, p: Any) -> list[list[int]]:
    routes: list[list[int]] = [[] for _ in range(p.n_robots)]
    for a in data.draw(st.permutations(range(p.n_actions))):
        routes[data.draw(st.sampled_from([int(r) for r in p.capable_robots(a)]))].append(a)
    return routes


def agree(ev: Evaluator, routes: list[list[int]], ok: bool, mk: float, cost: float) -> None:
    st_, mk0, c0 = ev.evaluate(routes)
    assert ok == (st_ == OK), (st_, ok)
    if ok:
        assert abs(mk - mk0) <= 1e-9 * max(1.0, mk0)
        assert abs(cost - c0) <= 1e-9 * max(1.0, c0)


@given(data=st.data())
@SETTINGS
def test_routes_by_segments_equal_the_builder(data: st.DataObject) -> None:
    p = problem_of(data)
    ev = Evaluator(p)
    RA = routing_arrays(p, ev.arrays)
    assert RA is not None
    routes = random_routes(data, p)
    ptr, act = ev.flatten(routes)
    ok, mk, cost = routes_value(ptr, act, RA)
    agree(ev, routes, bool(ok), float(mk), float(cost))


@given(data=st.data())
@SETTINGS
def test_a_cut_route_joined_in_o1_equals_the_builder(data: st.DataObject) -> None:
    """Route r's prefix of k actions, one action x, and its suffix from k (or k + 1: x
    replaces an action) joined from the stored segments in O(1), against the same route
    folded action by action, and the plan holding it against the builder."""
    p = problem_of(data)
    ev = Evaluator(p)
    RA = routing_arrays(p, ev.arrays)
    assert RA is not None
    routes = random_routes(data, p)
    r = data.draw(st.integers(0, p.n_robots - 1))
    n = len(routes[r])
    m = p.n_actions + 2
    seq = np.zeros((p.n_robots, m), np.int32)
    lens = np.zeros(p.n_robots, np.int64)
    seq[r, :n] = routes[r]
    lens[r] = n
    pre, ploc = np.zeros((p.n_robots, m, 6)), np.zeros((p.n_robots, m), np.int64)
    suf = np.zeros((p.n_robots, m, 7))
    sfirst, slast = np.zeros((p.n_robots, m), np.int64), np.zeros((p.n_robots, m), np.int64)
    build_route(r, seq, lens, pre, ploc, suf, sfirst, slast, RA)
    k = data.draw(st.integers(0, n))
    k2 = data.draw(st.sampled_from([k, min(k + 1, n)]))
    capable = [int(a) for a in range(p.n_actions) if p.capable[a, r]]
    assume(capable)
    x = data.draw(st.sampled_from(capable))
    new = routes[r][:k] + [x] + routes[r][k2:]
    assume(new.count(x) == 1)
    q = extend(pre_at(pre, ploc, r, k), single(x, RA), r, RA)
    s = suf_at(suf, sfirst, slast, r, k2)
    if s[0] >= 0:
        q = extend(q, s, r, RA)
    fin, cost, ok = close(q, r, RA)
    buf = np.array(new, np.int32)
    fin1, cost1, ok1 = eval_seq(r, buf, len(new), RA)  # the same route folded in O(n)
    assert bool(ok) == bool(ok1)
    if ok:
        assert abs(fin - fin1) <= 1e-9 * max(1.0, fin1)
        assert abs(cost - cost1) <= 1e-9 * max(1.0, cost1)
    # and the folded routes are the builder's (the plan with the new route on r)
    plan = [list(rt) for rt in routes]
    for other in plan:
        if x in other:
            other.remove(x)
    plan[r] = new
    ptr, act = ev.flatten(plan)
    ok_all, mk, c_all = routes_value(ptr, act, RA)
    agree(ev, plan, bool(ok_all), float(mk), float(c_all))


@given(data=st.data())
@SETTINGS
def test_fast_insertion_gives_a_valid_plan(data: st.DataObject) -> None:
    p = problem_of(data)
    ev = Evaluator(p)
    RA = routing_arrays(p, ev.arrays)
    assert RA is not None
    order = np.array(data.draw(st.permutations(range(p.n_actions))), np.int64)
    seq, lens = insert_all(order, p.n_robots, *ev.weights, RA)
    if lens[0] < 0:
        return  # stuck (a limit or a payload): the caller falls back to the builder
    routes = [list(seq[r, : lens[r]]) for r in range(p.n_robots)]
    assert sorted(a for r in routes for a in r) == list(range(p.n_actions))
    assert ev.evaluate(routes)[0] == OK


def test_not_for_a_fleet_that_differs_or_precedence() -> None:
    base = {"name": "x", "locations": {"A": [0, 0], "B": [3, 4]},
            "robots": [{"id": "r0", "type": "t", "start": "A", "speed_mps": 1.0},
                       {"id": "r1", "type": "t", "start": "A", "speed_mps": 2.0}],
            "actions": [{"id": "a", "at": "B", "by": {"t": {"duration_s": 1}}},
                        {"id": "b", "at": "A", "by": {"t": {"duration_s": 1}}}],
            "tree": {"id": "root", "q": "AND", "children": [{"action": "a"}, {"action": "b"}]}}
    p = compile_mission(base, "x")
    assert routing_arrays(p, Evaluator(p).arrays) is None  # two speeds
    same = {**base, "robots": [dict(r, speed_mps=1.0) for r in base["robots"]]}
    p = compile_mission(same, "x")
    assert routing_arrays(p, Evaluator(p).arrays) is not None
    p = compile_mission({**same, "precedence": [["a", "b"]]}, "x")
    assert routing_arrays(p, Evaluator(p).arrays) is None
    # an overload is seen by both
    heavy = {**same, "robots": [dict(r, payload=1.0) for r in same["robots"]],
             "actions": [dict(a, load=1.0) for a in same["actions"]]}
    p = compile_mission(heavy, "x")
    ev = Evaluator(p)
    RA = routing_arrays(p, ev.arrays)
    ptr, act = ev.flatten([[0, 1], []])
    assert not routes_value(ptr, act, RA)[0] and ev.evaluate([[0, 1], []])[0] == OVERLOAD


@given(data=st.data())
@SETTINGS
def test_the_local_search_keeps_the_actions_and_lowers_the_builders_score(
        data: st.DataObject) -> None:
    """From a valid random plan, the O(1) local search's plan holds the same actions, is
    valid by the builder, and scores lower by the builder whenever it took a move."""
    from agents.search.operators import Context
    from agents.search.routing import descend

    p = problem_of(data)
    ctx = Context.build(p)
    routes = random_routes(data, p)
    st0, mk0, c0 = ctx.evaluator.evaluate(routes)
    assume(st0 == OK)
    out, moves = descend(routes, ctx, np.random.default_rng(data.draw(st.integers(0, 99))))
    assert sorted(a for r in out for a in r) == sorted(a for r in routes for a in r)
    st1, mk1, c1 = ctx.evaluator.evaluate(out)
    assert st1 == OK
    before, after = ctx.score(mk0, c0), ctx.score(mk1, c1)
    assert after <= before + 1e-9 * max(1.0, before)
    if moves:
        assert after < before
