"""Granular neighbourhoods (`agents.search.granular`, `agents.search.neighbours`): textbook
cases for each move, neighbour lists against brute force, and every operator's result valid
on a 1,000-plant greenhouse."""

from __future__ import annotations

import time

import numpy as np
import pytest

from agents.search import granular as gr
from agents.search.greedy import first_plan
from agents.search.neighbours import neighbour_lists
from agents.search.operators import Context, freeze
from agents.search.registry import OPERATORS
from mission.check import valid_genotype
from mission.decompose import decompose
from mission.problem import compile_mission
from mission.schedule import OK, Evaluator
from scenarios.greenhouse import generate_greenhouse


def line(xs, starts=(0.0, 10.0), criteria=None):
    """Actions on the x axis (1 s each by every robot), robots at ``starts`` moving at
    1 m/s with 1 kW (so cost in kJ = travel seconds)."""
    return compile_mission({
        "name": "line",
        "robots": [{"id": f"r{i}", "type": "bot", "start": [float(x), 0.0], "speed_mps": 1.0,
                    "power_w": 1000.0} for i, x in enumerate(starts)],
        "tree": {"id": "root", "q": "AND", "children": [f"a{i}" for i in range(len(xs))]},
        "actions": [{"id": f"a{i}", "at": [float(x), 0.0],
                     "by": {"bot": {"duration_s": 1.0, "cost_kj": 0.0}}}
                    for i, x in enumerate(xs)],
        "criteria": criteria or {"makespan": 0.0, "cost": 1.0},
    })


def ctx_for(p):
    return Context.build(p, Evaluator(p), decompose(p))


def score(ctx, routes):
    st, mk, c = ctx.evaluate(routes)
    assert st == OK
    return ctx.score(mk, c)


def test_relocate_moves_an_action_to_the_robot_near_it():
    ctx = ctx_for(line([1, 2, 9], criteria={"makespan": 1.0, "cost": 0.0}))
    out = gr.granular_relocate(((0, 1, 2), ()), ctx, np.random.default_rng(0))
    assert out == ((0, 1), (2,))


def test_swap_exchanges_two_actions_between_robots():
    ctx = ctx_for(line([1, 9, 2, 8]))
    routes = ((0, 1), (2, 3))  # r0: 0 -> 1 -> 9, r1: 10 -> 2 -> 8
    out = gr.granular_swap(routes, ctx, np.random.default_rng(0))
    assert out == ((0, 2), (1, 3))
    assert score(ctx, out) < score(ctx, routes)


def test_two_opt_star_exchanges_the_tails_of_two_routes():
    ctx = ctx_for(line([1, 8, 9, 9.5, 2, 3]))
    routes = ((0, 1, 2), (3, 4, 5))  # r0: 0 -> 1 -> 8 -> 9, r1: 10 -> 9.5 -> 2 -> 3
    out = gr.granular_two_opt_star(routes, ctx, np.random.default_rng(0))
    assert out == ((0, 4, 5), (3, 1, 2))


def test_swap_star_puts_each_action_at_its_best_place_in_the_other_route():
    ctx = ctx_for(line([1, 9, 2, 3, 8, 10]))
    # r0: 0 -> 1 -> 9 -> 2, r1: 10 -> 3 -> 8 -> 10; a plain swap of a1 and a3 gives
    # 1, 3, 2 (travel 4) and 9, 8, 10 (4); SWAP* puts a3 after a2 (travel 3)
    routes = ((0, 1, 2), (3, 4, 5))
    out = gr.swap_star(routes, ctx, np.random.default_rng(0))
    assert out is not None and out[0] == (0, 2, 3) and sorted(out[1]) == [1, 4, 5]
    assert score(ctx, out) < score(ctx, ((0, 3, 2), (1, 4, 5)))


def test_granular_moves_return_none_at_a_local_optimum():
    ctx = ctx_for(line([1, 2, 8, 9]))
    routes = ((0, 1), (3, 2))
    for fn in (gr.granular_relocate, gr.granular_swap, gr.granular_two_opt_star, gr.swap_star):
        assert fn(routes, ctx, np.random.default_rng(0)) is None, fn.__name__


def test_neighbour_lists_are_the_nearest_compatible_actions():
    m = generate_greenhouse(60, 15, {"ugv": 2, "mobile_manipulator": 2,
                                     "stationary_manipulator": 1}, seed=3)
    p = compile_mission(m)
    k = 6
    nb = neighbour_lists(p, k)
    xy = p.loc_xy[p.at]
    for a in range(p.n_actions):
        comp = (p.capable[a] & p.capable).any(axis=1)
        comp[a] = False
        d = np.hypot(*(xy - xy[a]).T)
        d[~comp] = np.inf
        want = np.sort(d)[: k]
        got = np.sort(np.where(nb[a] >= 0, d[np.maximum(nb[a], 0)], np.inf))
        np.testing.assert_allclose(got, want, atol=1e-6)
        assert all(comp[b] for b in nb[a] if b >= 0)


@pytest.fixture(scope="module")
def big():
    m = generate_greenhouse(1000, 250, {"ugv": 16, "mobile_manipulator": 10,
                                        "stationary_manipulator": 6}, seed=1)
    p = compile_mission(m)
    dec = decompose(p, mu=10, k=5)
    ctx = Context.build(p, Evaluator(p), dec)
    routes = first_plan(p, dec.alternatives[0].actions, ctx.evaluator)
    assert routes is not None
    return p, ctx, freeze(routes)


def test_every_operator_gives_a_valid_plan_at_1000_plants(big):
    p, ctx, routes = big
    rng = np.random.default_rng(1)
    took = {}
    for op in OPERATORS:
        if not op.applicable(ctx):
            continue
        t = time.process_time()
        if op.kind == "crossover":
            other = gr.granular_relocate(routes, ctx, rng) or routes
            outs = list(op.fn(routes, other, ctx, rng) or ())
        else:
            outs = [op.fn(routes, ctx, rng)]
        took[op.name] = time.process_time() - t
        for out in outs:
            if out is None:
                continue
            assert valid_genotype(p, out) is not None, op.name
            assert sorted(a for r in out for a in r) == sorted(a for r in routes for a in r) \
                or op.name in ("xor_switch", "branch_shift"), op.name
            assert ctx.evaluate(out)[0] == OK, op.name
    assert {"granular_relocate", "granular_swap", "granular_two_opt_star",
            "swap_star"} <= set(took)
    print(took)


def test_granular_relocate_improves_a_large_first_plan_touching_a_part_of_it(big):
    p, ctx, routes = big
    rng = np.random.default_rng(2)
    inc = gr.incremental(ctx)
    before = (inc.incremental, inc.touched)
    cur = routes
    for _ in range(8):
        cur = gr.granular_relocate(cur, ctx, rng) or cur
    assert score(ctx, cur) < score(ctx, routes)
    n, touched = inc.incremental - before[0], inc.touched - before[1]
    assert n > 0 and touched / n < 0.5 * len(p.action_ids)


def test_context_scores_near_plans_incrementally_as_the_full_builder_does(big):
    """``Context.evaluate`` on a large mission (``granular.evaluate_routes``): plans a few
    routes away from the last are scored incrementally, with the same objectives and the
    same start / finish / travel arrays as a full evaluation."""
    p, ctx, routes = big
    ref = Evaluator(p)
    rng = np.random.default_rng(5)
    inc = gr.incremental(ctx)
    before = inc.incremental
    cur = routes
    for step in range(12):
        new = list(cur)
        r = int(rng.integers(p.n_robots))
        if len(new[r]) > 2:
            k = int(rng.integers(len(new[r]) - 1))
            route = list(new[r])
            route[k], route[k + 1] = route[k + 1], route[k]  # may deadlock: then not OK
            new[r] = tuple(route)
        trial = tuple(new)
        got = ctx.evaluate(trial)
        arrays = (ctx.evaluator.start.copy(), ctx.evaluator.finish.copy(),
                  ctx.evaluator.travel.copy())
        want = ref.evaluate(trial)
        assert got[0] == want[0]
        if want[0] != OK:
            continue
        assert got[1] == pytest.approx(want[1], abs=1e-9)
        assert got[2] == pytest.approx(want[2], rel=1e-9)
        acts = [a for rt in trial for a in rt]
        for mine, theirs in zip(arrays, (ref.start, ref.finish, ref.travel)):
            np.testing.assert_array_equal(mine[acts], theirs[acts])
        if step % 3 == 0:
            cur = trial
    assert inc.incremental > before


def test_critical_swap_is_bounded_on_a_large_plan(big):
    """A ``critical_swap`` call makes at most ``SWAP_WORK // actions`` trials at 1,000 plants
    (each a schedule evaluation; 1.4 s a call at 2,000 plants before the bound)."""
    from agents.search.granular import size_budget
    from agents.search.operators import SWAP_WORK, critical_swap

    p, ctx, routes = big
    inc = gr.incremental(ctx)
    n = sum(len(r) for r in routes)
    budget = size_budget(n, 1 << 30, SWAP_WORK, 8)
    assert budget == SWAP_WORK // n < 50
    e0, i0 = ctx.evaluator.evaluations, inc.incremental
    out = critical_swap(routes, ctx, np.random.default_rng(3))
    made = ctx.evaluator.evaluations - e0 + inc.incremental - i0
    # the trials, the plan's own evaluation and one critical path per pass (a pass follows
    # each improvement, so at most one per trial)
    assert made <= 2 * budget + 2
    assert out is None or ctx.evaluate(out)[0] == OK
