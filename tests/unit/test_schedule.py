"""The schedule builder (`mission.schedule.Evaluator`): property tests on random small
problems, checked against the independent validator and against a semi-active schedule
recomputed here; hand-computed cases; deadlocks; best insertion.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from validator import check_plan

from mission.plan import export_mission, plan_dict
from mission.problem import Problem, compile_mission
from mission.schedule import DEADLOCK, DUPLICATE, INCAPABLE, OK, Evaluator

SETTINGS = settings(max_examples=250, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
FEWER = settings(SETTINGS, max_examples=100)


# --------------------------------------------------------------------------- generators


@dataclass
class Case:
    mission: dict[str, Any]
    problem: Problem
    #: action-level precedence pairs as indices (from the mission, not from the compiler)
    prec: list[tuple[int, int]]
    #: a topological order of `prec`
    topo: list[int]


@st.composite
def cases(draw: st.DrawFn) -> Case:
    n_loc = draw(st.integers(2, 4))
    coords = draw(st.lists(st.tuples(st.integers(0, 8), st.integers(0, 8)),
                           min_size=n_loc, max_size=n_loc, unique=True))
    locs = [f"L{i}" for i in range(n_loc)]
    locations = {n: [float(x), float(y)] for n, (x, y) in zip(locs, coords)}
    n_types = draw(st.integers(1, 3))
    types = [f"t{i}" for i in range(n_types)]
    has_static = draw(st.booleans())
    n_robots = draw(st.integers(2, 4))
    robots: list[dict[str, Any]] = []
    for i in range(n_robots):
        if has_static and i == 0:
            # a speed-0 robot at L0; every action it can do is at L0 and leaves it there
            robots.append({"id": "arm", "type": "arm", "start": "L0", "speed_mps": 0.0,
                           "power_w": float(draw(st.integers(0, 100)))})
            continue
        r: dict[str, Any] = {
            "id": f"r{i}", "type": draw(st.sampled_from(types)),
            "start": draw(st.sampled_from(locs)),
            "speed_mps": draw(st.sampled_from([0.5, 1.0, 1.5, 2.0])),
            "power_w": float(draw(st.integers(0, 100))),
        }
        if draw(st.integers(0, 3)) == 0:
            r["end"] = draw(st.sampled_from(locs))
        robots.append(r)
    present = sorted({r["type"] for r in robots if r["type"] != "arm"})
    mobile_ids = [r["id"] for r in robots if r["type"] != "arm"]

    n_act = draw(st.integers(3, 12))
    durations = st.one_of(st.integers(0, 12).map(float),
                          st.floats(0.0, 20.0, allow_nan=False, allow_infinity=False))
    costs = st.one_of(st.just(0.0), st.floats(0.0, 5.0, allow_nan=False, allow_infinity=False))
    actions: list[dict[str, Any]] = []
    for k in range(n_act):
        at = draw(st.sampled_from(locs))
        to = draw(st.one_of(st.none(), st.sampled_from(locs)))
        by: dict[str, Any] = {}
        static_ok = has_static and at == "L0" and to in (None, "L0")
        only_static = static_ok and draw(st.booleans())
        if not only_static:
            for t in draw(st.lists(st.sampled_from(present), min_size=1, unique=True)):
                by[t] = {"duration_s": draw(durations), "cost_kj": draw(costs)}
            if draw(st.integers(0, 3)) == 0:  # a robot-id entry overriding its type's
                by[draw(st.sampled_from(mobile_ids))] = {"duration_s": draw(durations),
                                                         "cost_kj": draw(costs)}
        if static_ok and (only_static or draw(st.booleans())):
            by["arm"] = {"duration_s": draw(durations), "cost_kj": draw(costs)}
        a: dict[str, Any] = {"id": f"a{k}", "at": at, "by": by}
        if to is not None:
            a["to"] = to
        actions.append(a)

    perm = draw(st.permutations(range(n_act)))
    prec: list[tuple[int, int]] = []
    for i in range(n_act):
        for j in range(i + 1, n_act):
            if draw(st.integers(0, 5)) == 0:
                prec.append((perm[i], perm[j]))
    root_q = draw(st.sampled_from(["AND", "OR"]))
    mission = {
        "name": "gen",
        "robots": robots,
        "locations": locations,
        "tree": {"id": "root", "q": root_q, "children": [{"action": a["id"]} for a in actions]},
        "actions": actions,
        "precedence": [[f"a{a}", f"a{b}"] for a, b in prec],
        "criteria": {"makespan": draw(st.sampled_from([0.0, 0.3, 0.5, 1.0])), "cost": 0.5},
    }
    problem = compile_mission(mission, "gen")
    assert problem.action_ids == [f"a{k}" for k in range(n_act)]
    return Case(mission, problem, prec, list(perm))


@st.composite
def genotypes(draw: st.DrawFn, case: Case, subset: bool | None = None) -> list[list[int]]:
    """Each chosen action on a random capable robot, in a random or a topological order."""
    p = case.problem
    n = p.n_actions
    if subset is None:
        subset = case.mission["tree"]["q"] == "OR"
    if subset:
        chosen = set(draw(st.lists(st.integers(0, n - 1), min_size=1, unique=True)))
    else:
        chosen = set(range(n))
    order = case.topo if draw(st.booleans()) else draw(st.permutations(range(n)))
    robot_of = {a: draw(st.sampled_from([int(r) for r in p.capable_robots(a)])) for a in chosen}
    routes: list[list[int]] = [[] for _ in range(p.n_robots)]
    for a in order:
        if a in chosen:
            routes[robot_of[a]].append(a)
    return routes


# --------------------------------------------------------------------------- reference


def place(case: Case, ref: Any) -> tuple[float, float]:
    if isinstance(ref, str):
        x, y = case.mission["locations"][ref]
        return float(x), float(y)
    return float(ref[0]), float(ref[1])


def travel_s(robot: dict[str, Any], a: tuple[float, float], b: tuple[float, float]) -> float:
    d = math.hypot(a[0] - b[0], a[1] - b[1])
    if d <= 1e-9:
        return 0.0
    assert robot["speed_mps"] > 0, "a speed-0 robot would have to move"
    return d / robot["speed_mps"]


def estimate(case: Case, a: int, r: int) -> dict[str, float]:
    act = case.mission["actions"][a]
    rob = case.mission["robots"][r]
    est = act["by"].get(rob["id"]) or act["by"].get(rob["type"])
    assert est is not None, f"robot {rob['id']} cannot do {act['id']}"
    return est


def has_cycle(routes: list[list[int]], prec: list[tuple[int, int]]) -> bool:
    """Whether route order plus precedence among the scheduled actions has a cycle (DFS)."""
    chosen = {a for r in routes for a in r}
    adj: dict[int, list[int]] = {a: [] for a in chosen}
    for r in routes:
        for x, y in zip(r, r[1:]):
            adj[x].append(y)
    for x, y in prec:
        if x in chosen and y in chosen:
            adj[x].append(y)
    state = dict.fromkeys(chosen, 0)  # 0 new, 1 on the path, 2 done

    def visit(v: int) -> bool:
        state[v] = 1
        for w in adj[v]:
            if state[w] == 1 or (state[w] == 0 and visit(w)):
                return True
        state[v] = 2
        return False

    return any(state[v] == 0 and visit(v) for v in chosen)


def check_semi_active(case: Case, routes: list[list[int]], ev: Evaluator,
                      mk: float, cost: float) -> None:
    """Every time recomputed here from the mission dict: each action starts exactly when
    its robot is free and there and its chosen predecessors are done."""
    chosen = {a for r in routes for a in r}
    preds: dict[int, list[int]] = {a: [] for a in chosen}
    for x, y in case.prec:
        if x in chosen and y in chosen:
            preds[y].append(x)
    want_mk = 0.0
    want_cost = 0.0
    for r, route in enumerate(routes):
        rob = case.mission["robots"][r]
        here = place(case, rob["start"])
        free = 0.0
        for a in route:
            act = case.mission["actions"][a]
            est = estimate(case, a, r)
            tr = travel_s(rob, here, place(case, act["at"]))
            ready = max([free + tr] + [float(ev.finish[p]) for p in preds[a]])
            assert ev.travel[a] == pytest.approx(tr, abs=1e-9)
            assert ev.start[a] == pytest.approx(ready, abs=1e-9), (act["id"], rob["id"])
            assert ev.start[a] >= free + tr - 1e-9
            assert ev.finish[a] == pytest.approx(ev.start[a] + est["duration_s"], abs=1e-9)
            c = est.get("cost_kj", 0.0) + tr * rob["power_w"] / 1000.0
            assert ev.entry_cost[a] == pytest.approx(c, abs=1e-9)
            want_cost += c
            free = float(ev.finish[a])
            here = place(case, act.get("to", act["at"]))
        if rob.get("end") is not None:
            tr = travel_s(rob, here, place(case, rob["end"]))
            free += tr
            want_cost += tr * rob["power_w"] / 1000.0
        want_mk = max(want_mk, free)
    for x, y in case.prec:
        if x in chosen and y in chosen:
            assert ev.finish[x] <= ev.start[y] + 1e-9
    assert mk == pytest.approx(want_mk, abs=1e-9)
    assert cost == pytest.approx(want_cost, abs=1e-9)


# --------------------------------------------------------------------------- properties


@SETTINGS
@given(data=st.data())
def test_random_genotypes_give_valid_semi_active_schedules(data: st.DataObject) -> None:
    case = data.draw(cases())
    ev = Evaluator(case.problem)
    routes = data.draw(genotypes(case))
    st_, mk, cost = ev.evaluate(routes)
    cyclic = has_cycle(routes, case.prec)
    event(f"status {st_}")
    if st_ == DEADLOCK:
        assert cyclic, f"DEADLOCK reported without a cycle: {routes}"
        assert mk == math.inf and cost == math.inf
        return
    assert st_ == OK, f"status {st_} for {routes}"
    assert not cyclic, f"OK despite a cycle: {routes}"
    check_semi_active(case, routes, ev, mk, cost)
    sched = ev.schedule(routes)
    assert (sched.status, sched.makespan, sched.cost) == (OK, mk, cost)
    problems = check_plan(export_mission(case.problem), plan_dict(case.problem, sched))
    assert problems == []


@FEWER
@given(data=st.data())
def test_topological_genotypes_never_deadlock(data: st.DataObject) -> None:
    case = data.draw(cases())
    ev = Evaluator(case.problem)
    p = case.problem
    routes: list[list[int]] = [[] for _ in range(p.n_robots)]
    for a in case.topo:
        routes[data.draw(st.sampled_from([int(r) for r in p.capable_robots(a)]))].append(a)
    st_, mk, cost = ev.evaluate(routes)
    assert st_ == OK
    check_semi_active(case, routes, ev, mk, cost)


@FEWER
@given(data=st.data())
def test_evaluation_leaves_no_state_behind(data: st.DataObject) -> None:
    """Same result whatever was evaluated before (scratch buffers are reset)."""
    case = data.draw(cases())
    routes = data.draw(genotypes(case))
    fresh = Evaluator(case.problem).evaluate(routes)
    ev = Evaluator(case.problem)
    for _ in range(3):
        ev.evaluate(data.draw(genotypes(case)))
    dup = [list(r) for r in routes]
    first = next(r for r in dup if r)
    first.append(first[0])
    assert ev.evaluate(dup)[0] == DUPLICATE
    assert ev.evaluate(routes) == fresh


@SETTINGS
@given(data=st.data())
def test_best_insertion_is_feasible_and_best(data: st.DataObject) -> None:
    case = data.draw(cases())
    p = case.problem
    ev = Evaluator(p)
    # a partial genotype (in topological or random order) and one action left out
    routes = data.draw(genotypes(case, subset=False))
    x = data.draw(st.integers(0, p.n_actions - 1))
    routes = [[a for a in r if a != x] for r in routes]
    allowed: list[int] | None = None
    if data.draw(st.booleans()):
        allowed = data.draw(st.lists(st.integers(0, p.n_robots - 1), min_size=1, unique=True))
    r, pos, mk, cost = ev.best_insertion(routes, x, allowed)

    best = math.inf
    for rr in range(p.n_robots):
        if not p.capable[x, rr] or (allowed is not None and rr not in allowed):
            continue
        for pp in range(len(routes[rr]) + 1):
            cand = [list(route) for route in routes]
            cand[rr].insert(pp, x)
            s, m, c = ev.evaluate(cand)
            if s == OK:
                best = min(best, ev.score(m, c))
    event("no place" if best == math.inf else "placed")
    if best == math.inf:
        assert r == -1
        return
    assert r >= 0, "no place returned although one fits"
    if allowed is not None:
        assert r in allowed
    assert p.capable[x, r]
    cand = [list(route) for route in routes]
    cand[r].insert(pos, x)
    s, m, c = ev.evaluate(cand)
    assert s == OK, "best_insertion returned a deadlocking place"
    assert (m, c) == (pytest.approx(mk), pytest.approx(cost))
    assert ev.score(m, c) == pytest.approx(best, rel=1e-9, abs=1e-12)


# --------------------------------------------------------------------------- hand cases


def fig_mission() -> dict[str, Any]:
    """Three robots, eight actions T1..T8, prec(T7, T4) and prec(T4, T5): T4 and T5 wait.

        r1: T1 (3 s)  T4 (2 s)  T2 (4 s, at `far`, 3 m away)
        r2: T3 (2 s)  T7 (5 s)
        r3: T6 (2 s)  T5 (1 s)  T8 (3 s)
    """
    dur = {"T1": 3, "T2": 4, "T3": 2, "T4": 2, "T5": 1, "T6": 2, "T7": 5, "T8": 3}
    return {
        "name": "fig",
        "robots": [{"id": f"r{i}", "type": "t", "start": "base", "speed_mps": 1.0,
                    "power_w": 10.0} for i in (1, 2, 3)],
        "locations": {"base": [0, 0], "far": [3, 0]},
        "tree": {"id": "root", "q": "AND", "children": list(dur)},
        "actions": [{"id": a, "at": "far" if a == "T2" else "base",
                     "by": {"t": {"duration_s": d, "cost_kj": 1.0}}} for a, d in dur.items()],
        "precedence": [["T7", "T4"], ["T4", "T5"]],
    }


def routes_of(p: Problem, *names: list[str]) -> list[list[int]]:
    return [[p.action_index[a] for a in r] for r in names]


def test_hand_computed_schedule_with_idle_time() -> None:
    m = fig_mission()
    p = compile_mission(m, "fig")
    ev = Evaluator(p)
    routes = routes_of(p, ["T1", "T4", "T2"], ["T3", "T7"], ["T6", "T5", "T8"])
    sched = ev.schedule(routes)
    assert sched.status == OK
    want = {  # action: (start, finish, travel)
        "T1": (0, 3, 0), "T4": (7, 9, 0), "T2": (12, 16, 3),  # r1 idles 3..7 for T7
        "T3": (0, 2, 0), "T7": (2, 7, 0),
        "T6": (0, 2, 0), "T5": (9, 10, 0), "T8": (10, 13, 0),  # r3 idles 2..9 for T4
    }
    for a, (s, f, tr) in want.items():
        k = p.action_index[a]
        assert (sched.start[k], sched.finish[k], sched.travel[k]) == (s, f, tr), a
    assert sched.makespan == 16
    assert sched.cost == pytest.approx(8 * 1.0 + 3 * 10.0 / 1000.0)
    assert check_plan(export_mission(p), plan_dict(p, sched)) == []


def test_return_to_end_counts_in_makespan_and_cost() -> None:
    m = fig_mission()
    m["robots"][0]["end"] = "base"
    p = compile_mission(m, "fig")
    sched = Evaluator(p).schedule(
        routes_of(p, ["T1", "T4", "T2"], ["T3", "T7"], ["T6", "T5", "T8"]))
    assert sched.makespan == 16 + 3
    assert sched.cost == pytest.approx(8 + 6 * 10.0 / 1000.0)
    # a robot with an end and nothing to do travels there at time 0
    m["robots"][2]["start"] = "far"
    m["robots"][2]["end"] = "base"
    p = compile_mission(m, "fig")
    sched = Evaluator(p).schedule(routes_of(p, ["T1", "T4", "T2", "T6", "T5", "T8"],
                                            ["T3", "T7"], []))
    assert sched.status == OK
    assert sched.cost == pytest.approx(8 + (3 + 3 + 3) * 10.0 / 1000.0)
    assert check_plan(export_mission(p), plan_dict(p, sched)) == []


def test_crossing_precedence_deadlocks_promptly() -> None:
    m = fig_mission()
    # r1 does T1 then T2; r2 does T3 then T6; T2 before T3 and T6 before T1: a cycle
    m["precedence"] = [["T2", "T3"], ["T6", "T1"]]
    p = compile_mission(m, "fig")
    ev = Evaluator(p)
    routes = routes_of(p, ["T1", "T2", "T4", "T5", "T7", "T8"], ["T3", "T6"], [])
    ev.evaluate(routes)  # compiled / loaded from the numba cache
    t0 = time.perf_counter()
    st_, mk, cost = ev.evaluate(routes)
    assert time.perf_counter() - t0 < 0.5
    assert st_ == DEADLOCK and mk == math.inf and cost == math.inf
    assert not ev.schedule(routes).feasible
    # swapping r2's order breaks the cycle
    assert ev.evaluate(routes_of(p, ["T1", "T2", "T4", "T5", "T7", "T8"], ["T6", "T3"], []))[0] == OK


def test_bad_genotypes_are_reported() -> None:
    m = fig_mission()
    m["robots"].append({"id": "arm", "type": "arm", "start": "base", "speed_mps": 0})
    p = compile_mission(m, "fig")
    ev = Evaluator(p)
    all8 = ["T1", "T2", "T3", "T7", "T4", "T5", "T6", "T8"]  # T7 before T4 before T5
    assert ev.evaluate(routes_of(p, all8, [], [], []))[0] == OK
    assert ev.evaluate(routes_of(p, all8[1:], [], [], ["T1"]))[0] == INCAPABLE
    assert ev.evaluate(routes_of(p, all8, ["T1"], [], []))[0] == DUPLICATE
    assert ev.evaluate([[0, 99], [], [], []])[0] == DUPLICATE  # out of range
    with pytest.raises(ValueError):
        ev.evaluate([[0]])
    assert ev.evaluate(routes_of(p, all8, [], [], []))[0] == OK


def test_best_insertion_returns_minus_one_when_nobody_can() -> None:
    m = fig_mission()
    m["tree"] = {"id": "root", "q": "AND", "children": [
        *[a for a in m["tree"]["children"] if a != "T8"],
        {"id": "choice", "q": "XOR", "children": ["T8", "drone-only"]}]}
    m["actions"].append({"id": "drone-only", "at": "base", "by": {"drone": {"duration_s": 1}}})
    p = compile_mission(m, "fig")
    ev = Evaluator(p)
    x = p.action_index["drone-only"]
    assert ev.best_insertion([[], [], []], x)[0] == -1
    assert ev.best_insertion(routes_of(p, ["T1"], ["T2"], []), x)[0] == -1
    # and when the allowed robots are not able to
    p2 = compile_mission(fig_mission() | {"robots": [
        {"id": "r1", "type": "t", "start": "base", "speed_mps": 1.0},
        {"id": "r2", "type": "u", "start": "base", "speed_mps": 1.0}]}, "fig")
    ev2 = Evaluator(p2)
    assert ev2.best_insertion([[], []], 0, robots=[1])[0] == -1
    assert ev2.best_insertion([[], []], 0, robots=[0])[:2] == (0, 0)


def test_best_insertion_avoids_the_deadlocking_place() -> None:
    m = fig_mission()
    m["precedence"] = [["T1", "T3"], ["T3", "T2"]]
    p = compile_mission(m, "fig")
    ev = Evaluator(p)
    # r1 does T1 then T2; T3 must go between them in time. On r1 it must sit between T1
    # and T2; on r2 / r3 anywhere. Every place returned must schedule.
    routes = routes_of(p, ["T1", "T2"], [], [])
    r, pos, mk, cost = ev.best_insertion(routes, p.action_index["T3"], robots=[0])
    assert (r, pos) == (0, 1)
    routes[0].insert(pos, p.action_index["T3"])
    assert ev.evaluate(routes) == (OK, mk, cost)
