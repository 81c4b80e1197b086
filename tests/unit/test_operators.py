"""Operators on textbook cases, and properties that hold for every operator."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from agents.search import operators as ops
from agents.search import registry
from agents.search.greedy import greedy_insertion
from agents.search.operators import Context, freeze
from agents.search.tabu import critical_tabu
from mission.check import completes_tree
from mission.decompose import decompose
from mission.problem import compile_mission
from mission.schedule import OK, Evaluator


def line_mission(xs, robots=(("r1", [0.0, 0.0]),), criteria=None, prec=(), types=None):
    """Actions on the x axis, each done in 1 s by every robot; robots move at 1 m/s."""
    types = types or {}
    return {
        "name": "line",
        "robots": [{"id": rid, "type": types.get(rid, "bot"), "start": xy, "speed_mps": 1.0,
                    "power_w": 1000.0} for rid, xy in robots],
        "tree": {"id": "root", "q": "AND", "children": [f"a{i}" for i in range(len(xs))]},
        "actions": [{"id": f"a{i}", "at": [float(x), 0.0],
                     "by": {"bot": {"duration_s": 1.0, "cost_kj": 0.0}}}
                    for i, x in enumerate(xs)],
        "criteria": criteria or {"makespan": 1.0, "cost": 0.0},
        "precedence": [list(p) for p in prec],
    }


def ctx_for(mission):
    p = compile_mission(mission)
    dec = decompose(p)
    return p, Context.build(p, Evaluator(p), dec)


def travel(ctx, routes):
    return ctx.evaluate(routes)[2]  # power 1 kW: cost in kJ = travel seconds


rng = np.random.default_rng


def test_two_opt_uncrosses_a_route():
    # robot at 0; visiting 1, 3, 2, 4 zig-zags; 2-opt reverses [3, 2] into the straight line
    p, ctx = ctx_for(line_mission([1, 3, 2, 4]))
    routes = ((0, 1, 2, 3),)
    out = ops.two_opt(routes, ctx, rng(0))
    assert out == ((0, 2, 1, 3),)
    assert travel(ctx, out) < travel(ctx, routes)


def test_two_swap_exchanges_two_actions():
    p, ctx = ctx_for(line_mission([4, 2, 3, 1]))
    routes = ((0, 1, 2, 3),)  # 4, 2, 3, 1: swapping the ends gives 1, 2, 3, 4
    out = ops.two_swap(routes, ctx, rng(0))
    assert out is not None and ctx.evaluate(out)[1] < ctx.evaluate(routes)[1]
    assert sorted(out[0]) == [0, 1, 2, 3]


def test_one_move_moves_one_action():
    p, ctx = ctx_for(line_mission([2, 3, 4, 1]))
    routes = ((0, 1, 2, 3),)  # 1 belongs first
    out = ops.one_move(routes, ctx, rng(0))
    assert out is not None
    best = ((3, 0, 1, 2),)
    assert ctx.evaluate(out)[1] <= ctx.evaluate(routes)[1]
    # descent until no improvement reaches the straight line
    while out is not None:
        best, out = out, ops.one_move(out, ctx, rng(1))
    assert best == ((3, 0, 1, 2),)


def test_intensifiers_return_none_at_a_local_optimum():
    p, ctx = ctx_for(line_mission([1, 2, 3]))
    routes = ((0, 1, 2),)
    for op in (ops.two_opt, ops.two_swap, ops.one_move):
        assert op(routes, ctx, rng(0)) is None


def test_segment_reversal_reverses_one_contiguous_segment():
    p, ctx = ctx_for(line_mission([1, 2, 3, 4, 5]))
    routes = ((0, 1, 2, 3, 4),)
    for seed in range(20):
        out = ops.segment_reversal(routes, ctx, rng(seed))
        assert out is not None
        r = list(out[0])
        diff = [i for i in range(5) if r[i] != i]
        assert diff, "a segment of length >= 2 is reversed"
        i, j = diff[0], diff[-1]
        assert r[i : j + 1] == list(range(i, j + 1))[::-1]


def test_segment_reversal_never_breaks_precedence_on_one_robot():
    # a0 before a1 on the same robot: reversing them would deadlock, so it is refused
    p, ctx = ctx_for(line_mission([1, 2], prec=[("a0", "a1")]))
    assert ops.segment_reversal(((0, 1),), ctx, rng(0)) is None


def test_single_action_rerouting_sends_an_action_to_the_near_robot():
    m = line_mission([1, 2, 99], robots=(("r1", [0.0, 0.0]), ("r2", [100.0, 0.0])))
    p, ctx = ctx_for(m)
    routes = ((0, 1, 2), ())  # a2 at x=99 is far from r1 and next to r2
    seen = set()
    for seed in range(30):
        out = ops.single_action_rerouting(routes, ctx, rng(seed))
        assert out is not None
        seen.add(out)
    assert ((0, 1), (2,)) in seen
    assert all(ctx.evaluate(o)[1] <= ctx.evaluate(routes)[1] for o in seen)


def test_intra_depot_swap_moves_between_robots_of_one_depot():
    m = line_mission([1, 2, 3, 4], robots=(("r1", [0.0, 0.0]), ("r2", [0.0, 0.0])))
    p, ctx = ctx_for(m)
    assert registry.Operator("intra_depot_swap", "diversification", ops.intra_depot_swap).applicable(ctx)
    routes = ((0, 1, 2, 3), ())
    out = ops.intra_depot_swap(routes, ctx, rng(0))
    assert out is not None and len(out[1]) == 1 and len(out[0]) == 3


def test_intra_depot_swap_is_forbidden_without_shared_depots():
    m = line_mission([1, 2], robots=(("r1", [0.0, 0.0]), ("r2", [5.0, 0.0])))
    p, ctx = ctx_for(m)
    assert not registry.Operator("intra_depot_swap", "diversification",
                            ops.intra_depot_swap).applicable(ctx)


def test_inter_depot_swap_moves_a_borderline_action():
    # depots at 0 and 10: an action at 5 is borderline, one at 0.5 is not
    m = line_mission([5, 0.5], robots=(("r1", [0.0, 0.0]), ("r2", [10.0, 0.0])))
    p, ctx = ctx_for(m)
    assert ctx.borderline.tolist() == [0]
    out = ops.inter_depot_swap(((0, 1), ()), ctx, rng(0))
    assert out == ((1,), (0,))


def test_bcrc_keeps_each_parents_action_set():
    m = line_mission([1, 2, 3, 4, 5, 6], robots=(("r1", [0.0, 0.0]), ("r2", [6.0, 0.0])))
    p, ctx = ctx_for(m)
    p1 = ((0, 1, 2), (3, 4, 5))
    p2 = ((5, 4), (0, 1, 2, 3))
    for seed in range(10):
        kids = ops.bcrc(p1, p2, ctx, rng(seed))
        assert kids is not None
        for kid in kids:
            flat = [a for r in kid for a in r]
            assert sorted(flat) == list(range(6))
            assert ctx.evaluate(kid)[0] == OK


def xor_mission():
    """Two plants, each done either by a slow cheap robot or a fast dear one."""
    return {
        "name": "xor",
        "robots": [{"id": "slow", "type": "s", "start": [0.0, 0.0], "speed_mps": 1.0},
                   {"id": "fast", "type": "f", "start": [0.0, 0.0], "speed_mps": 1.0}],
        "tree": {"id": "root", "q": "AND", "children": [
            {"id": f"p{i}", "q": "XOR", "children": [
                {"id": f"cheap{i}", "q": "AND", "children": [f"c{i}a", f"c{i}b"]},
                {"id": f"dear{i}", "q": "AND", "children": [f"d{i}"]},
            ]} for i in range(2)]},
        "actions": [
            *[{"id": f"c{i}{x}", "at": [0.0, 0.0], "by": {"s": {"duration_s": 10, "cost_kj": 1}}}
              for i in range(2) for x in "ab"],
            *[{"id": f"d{i}", "at": [0.0, 0.0], "by": {"f": {"duration_s": 5, "cost_kj": 10}}}
              for i in range(2)],
        ],
        "criteria": {"makespan": 1.0, "cost": 0.0},
    }


def test_xor_switch_changes_one_branch_and_completes_the_tree():
    p = compile_mission(xor_mission())
    dec = decompose(p, mu=10, k=4)
    ctx = Context.build(p, Evaluator(p), dec)
    alt = dec.alternatives[0]
    routes = freeze(greedy_insertion(p, alt.actions, ctx.evaluator))
    before = {a for r in routes for a in r}
    for seed in range(10):
        out = ops.xor_switch(routes, ctx, rng(seed))
        assert out is not None
        after = [a for r in out for a in r]
        assert len(after) == len(set(after))
        assert completes_tree(p, after)
        assert set(after) != before
        assert ctx.evaluate(out)[0] == OK


def test_xor_switch_can_switch_an_or_task():
    m = xor_mission()
    m["tree"]["children"][0]["q"] = "OR"
    p = compile_mission(m)
    dec = decompose(p, mu=10, k=4)
    ctx = Context.build(p, Evaluator(p), dec)
    routes = freeze(greedy_insertion(p, dec.alternatives[0].actions, ctx.evaluator))
    results = {ops.xor_switch(routes, ctx, rng(s)) for s in range(30)} - {None}
    assert results
    for out in results:
        assert completes_tree(p, [a for r in out for a in r])


# --------------------------------------------------------------------------- properties


@st.composite
def problems(draw):
    n_r = draw(st.integers(1, 3))
    n_a = draw(st.integers(2, 9))
    types = ["t0", "t1"]
    robots = [{"id": f"r{i}", "type": types[i % 2], "start": [draw(st.integers(0, 5)) * 1.0, 0.0],
               "speed_mps": 1.0, "power_w": 10.0} for i in range(n_r)]
    actions = []
    for i in range(n_a):
        by = {}
        for t in types[: min(n_r, 2)]:
            if draw(st.booleans()) or not by:
                by[t] = {"duration_s": float(draw(st.integers(1, 9))),
                         "cost_kj": float(draw(st.integers(0, 5)))}
        actions.append({"id": f"a{i}", "at": [float(draw(st.integers(0, 9))),
                                              float(draw(st.integers(0, 3)))], "by": by})
    # acyclic precedence: only from lower to higher index
    prec = []
    for i in range(n_a):
        for j in range(i + 1, n_a):
            if draw(st.integers(0, 5)) == 0:
                prec.append([f"a{i}", f"a{j}"])
    # a tree with one XOR so that the switch has something to do
    half = n_a // 2
    tree = {"id": "root", "q": "AND", "children": [
        {"id": "x", "q": "XOR", "children": [
            {"id": "b0", "q": "AND", "children": [f"a{i}" for i in range(half)]},
            {"id": "b1", "q": "AND", "children": [f"a{i}" for i in range(half, n_a - 1)] or
             [f"a{n_a - 1}"]},
        ]}]}
    if half < n_a - 1:
        tree["children"].append(f"a{n_a - 1}")
    crit = draw(st.sampled_from([{"makespan": 1, "cost": 0}, {"makespan": 0.5, "cost": 0.5}]))
    return {"name": "prop", "robots": robots, "tree": tree, "actions": actions,
            "precedence": prec, "criteria": crit}


MUTATIONS = [o for o in registry.OPERATORS if o.kind != "crossover"]


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(problems(), st.integers(0, 2**32 - 1))
def test_no_operator_deadlocks_loses_or_duplicates(mission, seed):
    try:
        p = compile_mission(mission)
    except Exception:
        return  # e.g. nobody can do an action of the mandatory part: not this test's subject
    dec = decompose(p, mu=4, k=2)
    ctx = Context.build(p, Evaluator(p), dec)
    r = np.random.default_rng(seed)
    parents = []
    for alt in dec.alternatives:
        routes = greedy_insertion(p, alt.actions, ctx.evaluator)
        assert routes is not None
        parents.append(freeze(routes))
    for base in parents:
        acts = sorted(a for rt in base for a in rt)
        for op in MUTATIONS:
            out = op.fn(base, ctx, r)
            if out is None:
                continue
            flat = [a for rt in out for a in rt]
            assert len(flat) == len(set(flat)), op.name
            if op.name != "xor_switch":
                assert sorted(flat) == acts, op.name
            assert completes_tree(p, flat), op.name
            assert ctx.evaluate(out)[0] == OK, op.name
            for rob, rt in enumerate(out):
                assert all(p.capable[a, rob] for a in rt), op.name
    kids = ops.bcrc(parents[0], parents[-1], ctx, r)
    if kids is not None:
        for kid, base in zip(kids, (parents[0], parents[-1])):
            assert sorted(a for rt in kid for a in rt) == sorted(a for rt in base for a in rt)
            assert ctx.evaluate(kid)[0] == OK


def test_operators_are_pure():
    p, ctx = ctx_for(line_mission([3, 1, 2, 5, 4], robots=(("r1", [0.0, 0.0]),
                                                              ("r2", [0.0, 0.0]))))
    routes = ((0, 1, 2), (3, 4))
    copy = tuple(tuple(r) for r in routes)
    for op in MUTATIONS:
        op.fn(routes, ctx, rng(0))
        assert routes == copy
    ops.bcrc(routes, ((4, 3), (2, 1, 0)), ctx, rng(0))
    assert routes == copy


@pytest.mark.parametrize("op", [o.name for o in registry.OPERATORS])
def test_every_operator_is_registered_once(op):
    assert registry.OPERATOR_NAMES.count(op) == 1


def test_critical_path_follows_the_tight_chain():
    # one robot: a0 at x=1, a1 at x=2 (1 s each, 1 m/s): start 1, 3; path = a1 <- a0
    p, ctx = ctx_for(line_mission([1, 2]))
    assert ops.critical_path(((0, 1),), ctx) == [1, 0]


def test_critical_path_crosses_robots_through_precedence():
    m = line_mission([0, 0, 5], robots=(("r1", [0.0, 0.0]), ("r2", [5.0, 0.0])),
                     prec=[("a1", "a2")])
    p, ctx = ctx_for(m)
    # r1 does a0 then a1 (finish 2); r2 waits for a1, then does a2 (start 2, finish 3)
    assert ops.critical_path(((0, 1), (2,)), ctx) == [2, 1, 0]


def test_critical_rerouting_and_swap_improve_a_bad_plan():
    m = line_mission([1, 2, 3, 4], robots=(("r1", [0.0, 0.0]), ("r2", [0.0, 0.0])))
    p, ctx = ctx_for(m)
    bad = ((3, 2, 1, 0), ())
    mk_bad = ctx.evaluate(bad)[1]
    out = ops.critical_rerouting(bad, ctx, rng(0))
    assert out is not None and ctx.evaluate(out)[1] < mk_bad
    sw = ops.critical_swap(((1, 0, 2, 3), ()), ctx, rng(0))
    assert sw is not None and ctx.evaluate(sw)[1] < ctx.evaluate(((1, 0, 2, 3), ()))[1]


def test_critical_blocks_group_consecutive_critical_actions():
    p, ctx = ctx_for(line_mission([1, 2, 3]))
    assert ops.critical_blocks(((0, 1, 2),), ctx) == [(0, 0, 2)]


def test_critical_tabu_improves_a_job_shop():
    from scenarios import resolve

    m, src = resolve("jobshop:ft06")
    p = compile_mission(m, src)
    ctx = Context.build(p, Evaluator(p), decompose(p))
    start = freeze(greedy_insertion(p, decompose(p).alternatives[0].actions, ctx.evaluator))
    mk0 = ctx.evaluate(start)[1]
    out = critical_tabu(start, ctx, rng(0), steps=200)
    assert out is not None
    st, mk, _ = ctx.evaluate(out)
    assert st == OK and mk < mk0 and mk >= 55  # ft06's optimum is 55
    assert sorted(a for r in out for a in r) == sorted(a for r in start for a in r)
