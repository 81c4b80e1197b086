"""Working-time limits (``max_busy_s``): the compile checks, the reference builder against
the limit, every fast path equal to it, the planners' plans within it, and the independent
validator's check.

The property tests draw the random missions of ``test_incremental`` and set each robot's
limit near the span it has in a random plan (just below, at, or above it), so that the limit
binds at its edge, where a fast path that disagreed with the builder would show.
"""

from __future__ import annotations

import copy
import math
from typing import Any

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from test_incremental import SETTINGS, base_routes, missions, random_move
from validator import check_plan

from mission.errors import MissionError
from mission.plan import export_mission, plan_dict
from mission.problem import Problem, compile_mission
from mission.schedule import (
    OK,
    OVERTIME,
    SWAP,
    Evaluator,
    IncrementalEvaluator,
    insertion_kernel,
)


def spans(p: Problem, ev: Evaluator, routes: list[list[int]]) -> list[float]:
    """Each robot's return (its end after the way there, else its last finish) minus its
    availability, from the builder's own times (which a limit does not change)."""
    out = []
    for r, route in enumerate(routes):
        if route:
            back, loc = float(ev.finish[route[-1]]), int(p.to[route[-1]])
        else:
            back, loc = float(p.available[r]), int(p.start[r])
        if p.end[r] >= 0 and loc != p.end[r]:
            d = float(np.hypot(*(p.loc_xy[loc] - p.loc_xy[p.end[r]])))
            back += d / float(p.speed[r]) if d > 1e-9 else 0.0
        out.append(back - float(p.available[r]))
    return out


@st.composite
def limited(draw: st.DrawFn) -> tuple[dict[str, Any], Problem, list[list[int]]]:
    """(mission with limits, its problem, routes valid without the limits)."""
    m = draw(missions(capacities=False))
    p0 = compile_mission(m, "busy")
    ev0 = Evaluator(p0)
    routes = base_routes(draw, p0)
    assume(ev0.evaluate(routes)[0] == OK)
    lim = copy.deepcopy(m)
    for r, span in enumerate(spans(p0, ev0, routes)):
        how = draw(st.sampled_from(["none", "below", "at", "above"]))
        if how != "none":
            lim["robots"][r]["max_busy_s"] = max(0.0, span + {"below": -1.0, "at": 0.0,
                                                              "above": 2.0}[how])
    try:
        p = compile_mission(lim, "busy")
    except MissionError:
        assume(False)
        raise
    # the limits may take actions from robots: keep the routes only if still capable
    assume(all(p.capable[a, r] for r, route in enumerate(routes) for a in route))
    return lim, p, routes


@given(data=st.data())
@settings(SETTINGS, max_examples=30)
def test_the_builder_enforces_the_limit(data: st.DataObject) -> None:
    """OVERTIME exactly when a robot is back later than its limit allows, and the times are
    those without the limit."""
    _, p, routes = data.draw(limited())
    ev = Evaluator(p)
    got = ev.evaluate(routes)
    over = any(s - lim > 1e-6 for s, lim in zip(spans(p, ev, routes), p.max_busy))
    assert got[0] == (OVERTIME if over else OK), (got, spans(p, ev, routes), p.max_busy)


@given(m=missions(capacities=False))
@settings(SETTINGS, max_examples=30)
def test_least_trip_is_each_actions_shortest_trip_alone(m: dict[str, Any]) -> None:
    """``Problem.least_trip`` (computed for all actions at once, what the greedy order weighs
    against a limit) equals the trip robot by robot through ``travel_time``."""
    p = compile_mission(m, "trip")
    for a in range(p.n_actions):
        want = min((p.travel_time(r, int(p.start[r]), int(p.at[a])) + float(p.duration[a, r])
                    + (0.0 if p.end[r] < 0 else p.travel_time(r, int(p.to[a]), int(p.end[r])))
                    for r in p.capable_robots(a).tolist()), default=0.0)
        assert math.isclose(float(p.least_trip[a]), want, rel_tol=1e-12, abs_tol=1e-12), a


@given(data=st.data())
@settings(SETTINGS, max_examples=40)
def test_incremental_agrees_with_the_builder_under_limits(data: st.DataObject) -> None:
    _, p, routes = data.draw(limited())
    ev = Evaluator(p)
    inc = IncrementalEvaluator(ev)
    if inc.load(routes)[0] != OK:
        return
    for _ in range(4):
        changes, floating = random_move(data.draw, p, routes)
        got = inc.evaluate(changes, floating)
        full = [list(r) for r in routes]
        for r, new in changes:
            full[r] = new
        want = ev.evaluate(full)
        assert got[0] == want[0], (changes, got, want)
        if want[0] == OK:
            assert got[1] == pytest.approx(want[1], rel=1e-12, abs=1e-9)
            assert got[2] == pytest.approx(want[2], rel=1e-9, abs=1e-9)


@given(data=st.data())
@settings(SETTINGS, max_examples=40)
def test_insertions_and_route_moves_keep_the_limit(data: st.DataObject) -> None:
    """The insertion kernel's, the screened insertion's and the route-move kernel's answers
    are valid by the builder (so within every limit) and scored as it scores them."""
    from mission.schedule.insertion import screened_best_insertion

    _, p, routes = data.draw(limited())
    ev = Evaluator(p)
    if ev.evaluate(routes)[0] != OK:
        return
    out = [a for a in range(p.n_actions) if not any(a in r for r in routes)]
    if out:
        x = data.draw(st.sampled_from(out))
        ptr, act = ev.flatten(routes)
        w_mk, w_c = ev.weights
        allowed = np.ones(p.n_robots, np.int8)

        def some_place() -> bool:  # by the builder, over every place (only when none found)
            return any(ev.evaluate([rt[:i] + [x] + rt[i:] if k == r else rt
                                    for k, rt in enumerate(routes)])[0] == OK
                       for r in range(p.n_robots) if p.capable[x, r]
                       for i in range(len(routes[r]) + 1))

        for got in (
            insertion_kernel(ptr, act, x, allowed, w_mk, w_c, ev._P, ev._S, ev._I, 0),
            screened_best_insertion(IncrementalEvaluator(ev), routes, x, allowed),
        ):
            if got is None:  # the screened insertion leaves it to the full kernel
                continue
            r, pos, mk, c = got
            if r < 0:  # no place found: there is none that keeps the limits
                assert not some_place(), got
                continue
            cand = [list(rt) for rt in routes]
            cand[int(r)].insert(int(pos), x)
            st_, mk2, c2 = ev.evaluate(cand)
            assert st_ == OK
            assert mk == pytest.approx(mk2, abs=1e-9) and c == pytest.approx(c2, abs=1e-9)
    r = data.draw(st.integers(0, p.n_robots - 1))
    n = len(routes[r])
    if n < 2:
        return
    moves = np.array([(i, j) for i in range(n) for j in range(i + 1, n)], np.int64)
    m, sc, _ = ev.first_route_move(routes, r, SWAP, moves, math.inf, len(moves))

    def swapped(i: int, j: int) -> list[list[int]]:
        cand = [list(rt) for rt in routes]
        cand[r][i], cand[r][j] = cand[r][j], cand[r][i]
        return cand

    # no move found: none keeps the limits (one found is checked below)
    assert m >= 0 or not any(ev.evaluate(swapped(i, j))[0] == OK for i, j in moves), m
    if m >= 0:
        cand = [list(rt) for rt in routes]
        i, j = moves[m]
        cand[r][i], cand[r][j] = cand[r][j], cand[r][i]
        st_, mk2, c2 = ev.evaluate(cand)
        assert st_ == OK and sc == pytest.approx(ev.score(mk2, c2), abs=1e-9)


@given(data=st.data())
@settings(SETTINGS, max_examples=30)
def test_planners_keep_the_limit_and_the_validator_agrees(data: st.DataObject) -> None:
    """The greedy planner's plan (list schedule, best insertion) is within every limit and
    the independent validator finds it valid; with a limit just below it, it names it."""
    from agents.search.greedy import solve_greedy

    _, p, _ = data.draw(limited())
    res = solve_greedy(p)
    # the greedy is a heuristic: it may give up where a plan within the limits exists (it
    # does, on some drawn missions); the property is on the plans it gives, and hypothesis
    # fails the test as unsatisfiable if it never gives one
    assume(res.feasible)
    assert res.schedule is not None and res.schedule.status == OK
    mission = export_mission(p)
    assert check_plan(mission, res.plan()) == []
    sched = res.schedule
    busy = [r for r, s in enumerate(spans(p, Evaluator(p), sched.routes)) if s > 1e-3]
    if busy:  # just below what the robot works: the validator names it
        r = busy[0]
        mission["robots"][r]["max_busy_s"] = spans(p, Evaluator(p), sched.routes)[r] - 1e-3
        assert any(f"robot {p.robot_ids[r]!r}" in e and "max_busy_s" in e
                   for e in check_plan(mission, res.plan()))


def line(limit: float | None, end: bool = True) -> dict[str, Any]:
    """One robot at x = 0, actions at x = 1..3 (1 s each), back to x = 0."""
    r: dict[str, Any] = {"id": "r0", "type": "t", "start": "p0", "speed_mps": 1.0}
    if end:
        r["end"] = "p0"
    if limit is not None:
        r["max_busy_s"] = limit
    return {"name": "line", "robots": [r],
            "locations": {f"p{i}": [float(i), 0.0] for i in range(4)},
            "tree": {"id": "root", "q": "AND", "children": [f"a{i}" for i in range(1, 4)]},
            "actions": [{"id": f"a{i}", "at": f"p{i}", "by": {"t": {"duration_s": 1}}}
                        for i in range(1, 4)],
            "criteria": {"makespan": 1.0, "cost": 0.0}}


def test_the_limit_binds_on_the_return() -> None:
    # 3 s out, 3 s of work, 3 s back: 9 s
    assert Evaluator(compile_mission(line(9.0))).evaluate([[0, 1, 2]])[0] == OK
    assert Evaluator(compile_mission(line(8.5))).evaluate([[0, 1, 2]])[0] == OVERTIME
    # without an end the return is the last finish: 6 s
    assert Evaluator(compile_mission(line(6.0, end=False))).evaluate([[0, 1, 2]])[0] == OK
    assert Evaluator(compile_mission(line(5.9, end=False))).evaluate([[0, 1, 2]])[0] == OVERTIME


def test_a_plan_over_its_limit_is_named_by_the_validator() -> None:
    p = compile_mission(line(None))
    sched = Evaluator(p).schedule([[0, 1, 2]])
    tight = export_mission(p)
    tight["robots"][0]["max_busy_s"] = 8.0
    problems = check_plan(tight, plan_dict(p, sched))
    assert len(problems) == 1 and "robot 'r0'" in problems[0] and "max_busy_s 8" in problems[0]


def test_the_mission_check_names_a_plan_over_its_limit() -> None:
    """``mission.rules.breaches`` (what the broker checks of a revision) reads the limit as
    the builder does: 9 s of work against 8.5 s is named, with the robot and its last
    action; against 9 s it holds, with or without the way back."""
    from mission.plan import build_plan
    from mission.rules import breaches

    plan = build_plan(compile_mission(line(None)), Evaluator(compile_mission(line(None)))
                      .schedule([[0, 1, 2]]))
    found = breaches(compile_mission(line(8.5)), plan)
    assert [(b.rule, b.actions) for b in found] == [("limit", ("a3",))], found
    assert "r0" in found[0].text and "max_busy_s 8.5" in found[0].text
    assert breaches(compile_mission(line(9.0)), plan) == []
    assert breaches(compile_mission(line(6.0, end=False)), plan) == []
    assert [b.rule for b in breaches(compile_mission(line(5.9, end=False)), plan)] == ["limit"]


def test_impossible_limits_are_named_in_one_pass() -> None:
    m = line(-1.0)
    m["robots"].append({"id": "r1", "type": "t", "start": "p3", "end": "p0",
                        "speed_mps": 1.0, "max_busy_s": 2.0})
    m["robots"].append({"id": "r2", "type": "t", "start": "p0", "speed_mps": 1.0,
                        "max_busy_s": float("inf")})
    with pytest.raises(MissionError) as err:
        compile_mission(m, "m.json")
    text = str(err.value)
    assert "robots[0](r0).max_busy_s" in text or "robots.0.max_busy_s" in text
    assert "robots.2.max_busy_s" in text or "robots[2](r2).max_busy_s" in text
    # a robot that cannot even reach its end in time
    m = line(None)
    m["robots"].append({"id": "r1", "type": "u", "start": "p3", "end": "p0",
                        "speed_mps": 1.0, "max_busy_s": 2.5})
    with pytest.raises(MissionError) as err:
        compile_mission(m, "m.json")
    text = str(err.value)
    assert "robots[1](r1).max_busy_s" in text and "reach its end" in text
    # actions no robot can fit, the mission needing them: each named with the limit
    with pytest.raises(MissionError) as err:
        compile_mission(line(2.0), "m.json")
    text = str(err.value)
    assert "actions(a3)" in text and "max_busy_s 2" in text
    assert "cannot complete the mission" in text


def test_a_branch_no_robot_can_fit_is_a_warning() -> None:
    """An XOR whose one branch no robot fits in its limit: the other branch completes the
    mission, so it compiles, with a warning that names the branch and the limit."""
    m = line(4.0)  # a1: 1 s out, 1 s of work, 1 s back = 3 s; a3 needs 7 s
    m["tree"] = {"id": "root", "q": "XOR", "children": ["a1", "a3"]}
    m["actions"] = [a for a in m["actions"] if a["id"] != "a2"]
    p = compile_mission(m, "m.json")
    assert not p.capable[p.action_index["a3"]].any() and p.capable[p.action_index["a1"]].all()
    text = " ".join(str(w) for w in p.warnings)
    assert "'a3'" in text and "never be chosen" in text and "max_busy_s 4" in text, text


def test_cordeau_route_duration_is_the_vehicles_limit() -> None:
    from scenarios import resolve

    m, _ = resolve("cmdvrp:p13:closed:cap")
    assert {r["max_busy_s"] for r in m["robots"]} == {200}
    m, _ = resolve("cmdvrp:p12:closed:cap")
    assert all("max_busy_s" not in r for r in m["robots"])


def test_cpsat_keeps_the_limit() -> None:
    """All work on the robot whose work costs nothing would take it 9 s; with 4.5 s it keeps
    a1 only, and the plan CP-SAT returns is within the limit by the builder and by the
    validator."""
    pytest.importorskip("ortools")
    from agents.search.exact import solve_cpsat

    m = line(4.5)
    m["robots"].append({"id": "r1", "type": "t", "start": "p0", "end": "p0",
                        "speed_mps": 1.0})
    for a in m["actions"]:
        a["by"] = {"r0": {"duration_s": 1}, "r1": {"duration_s": 1, "cost_kj": 1}}
    m["criteria"] = {"makespan": 0.0, "cost": 1.0}
    free = copy.deepcopy(m)
    del free["robots"][0]["max_busy_s"]
    unbound = solve_cpsat(compile_mission(free), time_limit=10, workers=1)
    assert unbound.schedule is not None and len(unbound.schedule.routes[0]) == 3
    p = compile_mission(m)
    res = solve_cpsat(p, time_limit=10, workers=1)
    assert res.feasible and res.schedule is not None
    assert [p.action_ids[a] for a in res.schedule.routes[0]] == ["a1"]
    assert Evaluator(p).evaluate(res.schedule.routes)[0] == OK
    assert check_plan(export_mission(p), res.plan()) == []


def test_a_replan_keeps_the_working_time_already_spent() -> None:
    """r0 (limit 20 s) is replanned at t = 4 s: the remaining mission's limit counts from
    its new availability and is what is left of the 20 s."""
    from mission.replan import remaining_mission

    p = compile_mission(line(20.0))
    sched = Evaluator(p).schedule([[0, 1, 2]])
    mission, _ = remaining_mission(p, plan_dict(p, sched), 4.0, ["r0"])
    r0 = mission["robots"][0]
    assert r0["available_s"] >= 4.0
    assert r0["max_busy_s"] == pytest.approx(20.0 - r0["available_s"])


def test_a_negative_or_infinite_route_duration_is_refused_with_its_line() -> None:
    from scenarios.cmdvrp import parse_cordeau

    body = "\n1 0 1 0 1 1 1 1\n2 0 0 0 0 0 0\n"
    for bad in ("-5 10", "inf 10"):
        with pytest.raises(ValueError, match="tiny line 2: D and Q"):
            parse_cordeau("2 1 1 1\n" + bad + body, "tiny")
    assert parse_cordeau("2 1 1 1\n5 10" + body, "tiny").limits == [(5.0, 10.0)]
