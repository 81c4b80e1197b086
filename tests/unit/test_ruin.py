"""Ruin and recreate on textbook cases: related removal, regret-2 insertion, validity."""

from __future__ import annotations

import numpy as np
import pytest

from agents.search import ruin
from agents.search.greedy import greedy_insertion
from agents.search.operators import Context, freeze, insert_actions
from mission.decompose import decompose
from mission.problem import compile_mission
from mission.schedule import OK, Evaluator
from scenarios import load


def depots_mission(points, depots, payload=None):
    """Open routes from ``depots`` (one robot each) to actions at ``points``; travel only."""
    robots = []
    for i, xy in enumerate(depots):
        r = {"id": f"r{i}", "type": "bot", "start": list(xy), "speed_mps": 1.0,
             "power_w": 1000.0}
        if payload is not None:
            r["payload"] = payload
        robots.append(r)
    actions = []
    for i, xy in enumerate(points):
        a = {"id": f"a{i}", "at": list(xy), "by": {"bot": {"duration_s": 0.0, "cost_kj": 0.0}}}
        if payload is not None:
            a["load"] = 1
        actions.append(a)
    return {"name": "regret", "robots": robots, "actions": actions,
            "tree": {"id": "root", "q": "AND", "children": [f"a{i}" for i in range(len(points))]},
            "criteria": {"makespan": 0.0, "cost": 1.0}}


def ctx_of(mission):
    p = compile_mission(mission)
    return p, Context.build(p, Evaluator(p), decompose(p))


def test_relatedness_orders_by_distance_and_prefers_the_same_route():
    p, ctx = ctx_of(depots_mission([(1, 0), (2, 0), (6, 0), (12, 0)], [(0, 0), (0, 0)]))
    routes = ((0, 2), (1, 3))
    rel = ruin.relatedness(ctx, routes, 0, [1, 2, 3])
    assert rel[0] < rel[2]  # a1 (x = 2) is nearer a0 (x = 1) than a3 (x = 12)
    # the same action is more related when it shares the seed's route
    assert rel[1] < ruin.relatedness(ctx, ((0,), (1, 2, 3)), 0, [1, 2, 3])[1]


def test_related_set_takes_the_neighbourhood_of_its_seed():
    # two far-apart clusters, a robot on each: whatever the seed, and whether it takes the
    # nearest actions or strings of routes, a ruin of 3 stays inside the seed's cluster
    pts = [(0, 0), (1, 0), (0, 1), (100, 0), (101, 0), (100, 1)]
    p, ctx = ctx_of(depots_mission(pts, [(0, 0), (100, 0)]))
    routes = ((0, 1, 2), (3, 4, 5))
    for seed in range(20):
        got = ruin.related_set(routes, ctx, np.random.default_rng(seed), 3)
        assert len(got) == len(set(got)) == 3
        assert set(got) in ({0, 1, 2}, {3, 4, 5})


def test_regret_insertion_serves_first_the_action_that_loses_most_by_waiting():
    # the textbook case: each robot carries one action. a0 is about as near both depots,
    # a1 is much nearer r0 than r1. Cheapest first puts a0 on r0 (the cheapest single
    # insertion), so a1 must go to the far r1; regret puts a1 on r0 first, a0 on r1.
    p, ctx = ctx_of(depots_mission([(1, 0.9), (0, -2)], [(0, 0), (0, 2)], payload=1))
    empty = [[], []]
    out = ruin.regret_insert(empty, [0, 1], ctx, np.random.default_rng(0))
    assert out == [[1], [0]]
    cost = ctx.evaluate(out)[2]
    assert cost == pytest.approx(2 + np.hypot(1, 1.1))
    # the exact form (every place searched again each step) agrees
    assert ruin._regret_exact([[], []], [0, 1], ctx) == [[1], [0]]
    greedy = insert_actions(empty, [0, 1], ctx, np.random.default_rng(0))
    assert greedy is not None and ctx.evaluate(greedy)[2] > cost + 1.0


def test_regret_insertion_returns_none_when_an_action_fits_nowhere():
    p, ctx = ctx_of(depots_mission([(1, 0), (2, 0)], [(0, 0)], payload=1))
    assert ruin.regret_insert([[0]], [1], ctx, np.random.default_rng(0)) is None


@pytest.mark.parametrize("name", ["cmdvrp:p01:closed:cap", "cmdvrp:p01+prec:closed:cap",
                                  "jobshop:ft06", "fjsp:mk01"])
def test_ruin_recreate_keeps_every_action_and_a_valid_plan(name):
    p = load(name)
    dec = decompose(p, mu=4, k=2)
    ctx = Context.build(p, Evaluator(p), dec)
    base = freeze(greedy_insertion(p, dec.alternatives[0].actions, ctx.evaluator))
    acts = sorted(a for r in base for a in r)
    rng = np.random.default_rng(7)
    changed = 0
    for _ in range(15):
        out = ruin.ruin_recreate(base, ctx, rng)
        if out is None:
            continue
        changed += 1
        assert sorted(a for r in out for a in r) == acts
        assert ctx.evaluate(out)[0] == OK
        assert all(p.capable[a, rob] for rob, r in enumerate(out) for a in r)
        base = out
    assert changed > 0


def _greenhouse_plan(plants, team):
    from agents.search.greedy import first_plan
    from scenarios.greenhouse import generate_greenhouse

    p, ctx = ctx_of(generate_greenhouse(plants, plants // 4, team, seed=1))
    routes = freeze(first_plan(p, ctx.decomposition.alternatives[0].actions, ctx.evaluator))
    return p, ctx, routes


def test_branch_shift_moves_work_off_the_robots_that_end_last():
    from mission.check import valid_genotype

    # 2 UGVs and an arm end near the makespan, the mobile manipulator early
    team = {"ugv": 2, "mobile_manipulator": 1, "stationary_manipulator": 1}
    p, ctx, routes = _greenhouse_plan(80, team)
    assert ruin.branch_shift_applicable(ctx)
    st, mk, c = ctx.evaluate(routes)
    hot = ruin._robot_ends(routes, ctx) >= (1 - ruin.HOT) * mk
    assert hot.any() and not hot.all()
    cands = ruin.shift_candidates(routes, ctx, hot)
    assert cands
    ctx.cache["relaxed_split_tried"] = True  # the shifts themselves (not the first call's)
    outs = [ruin.branch_shift(routes, ctx, np.random.default_rng(s)) for s in (3, 3, 4)]
    assert outs[0] == outs[1]  # same rng, same plan
    for out in outs:
        assert out is not None and valid_genotype(p, out) is not None
        st2, mk2, c2 = ctx.evaluate(out)
        assert st2 == OK
        on_hot = sum(len(r) for r, h in zip(out, hot) if h)
        assert on_hot < sum(len(r) for r, h in zip(routes, hot) if h)
        assert mk2 < mk  # the work left the robots that set the makespan


def test_branch_shift_first_gives_the_relaxations_split():
    from agents.search.construct import construct
    from agents.search.split import round_split
    from mission.bounds import split_bound
    from mission.check import valid_genotype

    team = {"ugv": 2, "mobile_manipulator": 1, "stationary_manipulator": 1}
    p, ctx, routes = _greenhouse_plan(80, team)
    score = ctx.score(*ctx.evaluate(routes)[1:])
    first = ruin.branch_shift(routes, ctx, np.random.default_rng(1))
    assert first is not None and valid_genotype(p, first) is not None
    st, mk, c = ctx.evaluate(first)
    assert st == OK and ctx.score(mk, c) < score
    acts = round_split(p, split_bound(p, ctx.evaluator.weights).fractions)
    assert acts is not None and sorted(a for r in first for a in r) == acts
    assert freeze(construct(p, acts, ctx.evaluator)) == first
    again = ruin.branch_shift(first, ctx, np.random.default_rng(1))  # a shift now
    assert again is None or again != first


def test_round_split_takes_the_larger_share_and_what_a_task_needs():
    from agents.search.split import round_split

    m = {"name": "r", "robots": [{"id": "a", "type": "A", "start": "p"}],
         "locations": {"p": [0.0, 0.0]},
         "actions": [{"id": x, "at": "p", "by": {"A": {"duration_s": 1}}}
                     for x in ("x1", "x2", "y1", "y2", "z")],
         "tree": {"id": "root", "q": "AND", "children": [
             {"id": "t", "q": "XOR", "children": [
                 {"id": "x", "q": "AND", "children": ["x1", "x2"]},
                 {"id": "y", "q": "AND", "children": ["y1", "y2"]}]},
             {"id": "o", "q": "OR", "children": ["z"]}]}}
    p = compile_mission(m)
    idx = p.action_index
    f = np.zeros(p.n_actions)
    f[[idx["y1"], idx["y2"]]] = 0.6
    f[[idx["x1"], idx["x2"]]] = 0.4
    assert round_split(p, f) == sorted(idx[x] for x in ("y1", "y2", "z"))  # z: OR needs one
    f[:] = 0.5  # a tie: the first child
    assert round_split(p, f) == sorted(idx[x] for x in ("x1", "x2", "z"))


def test_branch_shift_is_not_offered_below_the_granular_size():
    team = {"ugv": 1, "mobile_manipulator": 1, "stationary_manipulator": 1}
    p, ctx, routes = _greenhouse_plan(20, team)
    assert p.n_actions < 400
    assert not ruin.branch_shift_applicable(ctx)
    assert ruin.branch_shift(routes, ctx, np.random.default_rng(1)) is None
