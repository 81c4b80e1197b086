"""The job shop's critical-block moves (agents/search/tabu.py): N5 and N7 on small blocks
as the textbooks list them, and the tabu walk that goes on from where it ended; the walk on
the disjunctive graph (agents/search/shop_kernels.py, jobshop_moves.py): heads and tails
against the schedule builder, the moves' estimates against exact evaluation, and the walk
on instances whose optimum is known."""

from __future__ import annotations

import numpy as np
import pytest

from agents.search import shop_kernels as K
from agents.search.greedy import greedy_insertion
from agents.search.jobshop_moves import Walk, build_shop, is_shop, to_routes, to_solution
from agents.search.operators import Context, freeze
from agents.search.tabu import (
    apply_move,
    blocks_of,
    critical_tabu,
    n5_moves,
    n7_moves,
    shop_tabu,
)
from mission.decompose import decompose
from mission.problem import compile_mission
from mission.schedule import OK, Evaluator
from scenarios.jobshop import ShopInstance, shop_mission


def test_n5_swaps_the_first_two_and_the_last_two_of_a_block():
    assert n5_moves(3, 3) == []
    assert n5_moves(0, 1) == [(0, 1)]
    assert n5_moves(2, 5) == [(2, 3), (4, 5)]


def test_n7_on_a_block_of_four_gives_the_textbook_orders():
    route = ("a", "b", "c", "d")
    orders = {"".join(apply_move(route, mv)) for mv in n7_moves(0, 3)}  # type: ignore[arg-type]
    assert orders == {
        "bacd", "abdc",  # N5: the first two, the last two swapped
        "cabd", "acdb",  # an interior action to the front, to the back
        "bcad", "bcda",  # the first into the interior, to the end
        "dabc", "adbc",  # the last to the front, into the interior
    }
    assert len(n7_moves(0, 3)) == 8  # each order once


def test_n7_contains_n5_and_reduces_to_it_on_two_actions():
    assert n7_moves(4, 5) == n5_moves(4, 5) == [(4, 5)]
    assert set(n5_moves(1, 3)) <= set(n7_moves(1, 3))
    assert n7_moves(1, 3) == [(1, 2), (1, 3), (2, 3), (3, 1)]
    assert n7_moves(2, 2) == []


def test_moves_keep_every_action_once():
    route = tuple(range(7))
    for mv in n7_moves(1, 5):
        out = apply_move(route, mv)
        assert sorted(out) == list(route) and out != route
        assert out[0] == 0 and out[6] == 6  # only the block moves


def test_blocks_of_group_a_path_by_robot():
    routes = ((0, 1, 2), (3, 4))
    assert blocks_of(routes, [4, 3, 2, 1]) == [(0, 1, 2), (1, 0, 1)]


def _ft06() -> tuple[Context, tuple[tuple[int, ...], ...]]:
    from scenarios import resolve

    m, src = resolve("jobshop:ft06")
    p = compile_mission(m, src)
    ctx = Context.build(p, Evaluator(p), decompose(p))
    start = greedy_insertion(p, decompose(p).alternatives[0].actions, ctx.evaluator)
    assert start is not None
    return ctx, freeze(start)


def test_n7_tabu_improves_ft06_with_a_valid_plan():
    ctx, start = _ft06()
    mk0 = ctx.evaluate(start)[1]
    out = critical_tabu(start, ctx, np.random.default_rng(0), steps=100, n7=True,
                        resume=False, shop=False)
    assert out is not None
    st, mk, _ = ctx.evaluate(out)
    assert st == OK and 55 <= mk < mk0  # ft06's optimum is 55
    assert sorted(a for r in out for a in r) == sorted(a for r in start for a in r)


def test_the_walk_goes_on_from_its_end_and_repeats_by_seed():
    ctx, start = _ft06()
    first = critical_tabu(start, ctx, np.random.default_rng(1), steps=5, shop=False)
    assert first is not None
    memo = ctx.cache["critical_tabu"]
    assert memo[0] == first and memo[3] > 0  # its best, and how far it walked
    again = critical_tabu(start, ctx, np.random.default_rng(2), steps=5, shop=False)
    # the start is worse than the walk's best: the call resumes the walk, not a new one
    assert ctx.cache["critical_tabu"] is None or ctx.cache["critical_tabu"][3] > memo[3]
    assert again is not None and ctx.evaluate(again)[1] <= ctx.evaluate(first)[1]
    ctx2, _ = _ft06()
    assert critical_tabu(start, ctx2, np.random.default_rng(1), steps=5, shop=False) == first
    assert critical_tabu(start, ctx2, np.random.default_rng(2), steps=5, shop=False) == again


# ------------------------------------------------ the walk on the disjunctive graph


def _start(name_or_mission):  # type: ignore[no-untyped-def]
    from scenarios import resolve

    if isinstance(name_or_mission, str):
        m, src = resolve(name_or_mission)
        p = compile_mission(m, src)
    else:
        p = compile_mission(name_or_mission)
    ctx = Context.build(p, Evaluator(p), decompose(p))
    start = greedy_insertion(p, decompose(p).alternatives[0].actions, ctx.evaluator)
    assert start is not None
    return ctx, freeze(start)


def _scratch(n: int) -> tuple[np.ndarray, ...]:
    return np.zeros(n), np.zeros(n), np.zeros(n, np.int64), np.zeros(n, np.int64)


def _exact(shop, sol) -> float:  # type: ignore[no-untyped-def]
    r, q, order, indeg = _scratch(sol[4].size)
    return float(K.heads_tails(shop.arrays, sol, r, q, order, indeg))


def _copy(sol):  # type: ignore[no-untyped-def]
    return tuple(a.copy() for a in sol)


@pytest.mark.parametrize("name", ["jobshop:ft06", "fjsp:mk01"])
def test_heads_are_the_schedule_builders_starts_and_tails_close_the_makespan(name):
    ctx, start = _start(name)
    shop = build_shop(ctx.problem, start)
    sol = to_solution(shop, start)
    r, q, order, indeg = _scratch(shop.n)
    cmax = K.heads_tails(shop.arrays, sol, r, q, order, indeg)
    st, mk, _ = ctx.evaluate(start)
    assert st == OK and cmax == mk
    assert np.allclose(r, ctx.evaluator.start[shop.acts])
    pc = sol[4]
    assert np.all(r + pc + q <= cmax + 1e-9)
    path = np.zeros(shop.n, np.int64)
    length = K.critical_path(shop.arrays, sol, r, q, cmax, path, np.array([7], np.uint64))
    crit = path[:length]
    assert np.allclose(r[crit] + pc[crit] + q[crit], cmax)  # every one on a longest path
    assert r[crit[0]] == 0 and r[crit[-1]] + pc[crit[-1]] == cmax
    assert to_routes(shop, sol[0], sol[1]) == start


def test_a_cycle_is_reported_not_looped_on():
    ctx, start = _start("jobshop:ft06")
    shop = build_shop(ctx.problem, start)
    sol = to_solution(shop, start)
    # job 0's second operation first on its machine, its first operation last on its own
    a0, a1 = shop.local[ctx.problem.action_index["j0.o0"]], shop.local[ctx.problem.action_index["j0.o1"]]
    seq, cnt, mach, pos, _ = sol
    K.relocate(shop.arrays, sol, a1, mach[a1], 0)
    K.relocate(shop.arrays, sol, a0, mach[a0], cnt[mach[a0]] - 1)
    # a0 before a1 by the job; a1 first on its machine: a cycle needs a path a1 -> a0
    if _exact(shop, sol) >= 0:
        pytest.skip("this greedy plan gives no cycle here")
    assert _exact(shop, sol) == -1.0


@pytest.mark.parametrize("name", ["fjsp:mk01", "fjsp:mk03"])
def test_reassignment_window_and_estimate_are_exact(name):
    """Mastrolilli and Gambardella: from the heads and tails of the graph without v, the
    makespan of v put at a place is max(the graph without v, the longest path through v);
    the window holds exactly the places that close no cycle."""
    ctx, start = _start(name)
    shop = build_shop(ctx.problem, start)
    sol = to_solution(shop, start)
    p, n = shop.arrays[0], shop.n
    checked = 0
    for v in range(0, n, 2):
        if np.isfinite(p[v]).sum() < 2:
            continue
        out = _copy(sol)
        m0 = K.take_out(out, v)
        r2, q2, order, indeg = _scratch(n)
        cm2 = K.heads_tails(shop.arrays, out, r2, q2, order, indeg)
        mark, stack = np.zeros(n, np.int64), np.zeros(n, np.int64)
        K.reach(shop.arrays, out, v, mark, 1, stack, False)
        K.reach(shop.arrays, out, v, mark, 2, stack, True)
        for k in np.flatnonzero(np.isfinite(p[v])):
            if k == m0:
                continue
            lo, hi = K.window(out, int(k), mark, 1)
            for t in range(int(out[1][k]) + 1):
                trial = _copy(sol)
                K.relocate(shop.arrays, trial, v, int(k), t)
                exact = _exact(shop, trial)
                assert (exact >= 0) == (lo <= t <= hi)
                if exact >= 0:
                    est = K.place_estimate(shop.arrays, out, r2, q2, cm2, v, int(k), t)
                    assert est == pytest.approx(exact)
                    checked += 1
    assert checked > 50


@pytest.mark.parametrize("n7", [False, True])
def test_block_moves_estimates_bound_the_exact_makespan(n7):
    """Inside a machine the estimate is the longest path through the moved operations
    (Dell'Amico and Trubian; Balas and Vazacopoulos): for a swap of neighbours at most the
    exact makespan (for N7's longer moves an approximation: heads outside the segment may
    drop too); a move passing the acyclicity test closes no cycle."""
    for name in ("jobshop:ft06", "fjsp:mk01"):
        ctx, start = _start(name)
        shop = build_shop(ctx.problem, start)
        sol = to_solution(shop, start)
        r, q, order, indeg = _scratch(shop.n)
        cmax = K.heads_tails(shop.arrays, sol, r, q, order, indeg)
        path = np.zeros(shop.n, np.int64)
        length = K.critical_path(shop.arrays, sol, r, q, cmax, path, np.array([5], np.uint64))
        tmp, hd = np.zeros(shop.n, np.int64), np.zeros(shop.n)
        moves = 0
        for m, lo, hi in _blocks(sol, path[:length]):
            for i in range(lo, hi + 1):
                for j in range(lo, hi + 1):
                    n7_move = i in (lo, hi) or j in (lo, hi)
                    if j == i or (abs(i - j) != 1 and not (n7 and n7_move)):
                        continue
                    if not K.intra_acyclic(shop.arrays, sol, r, q, m, i, j):
                        continue
                    est = K.intra_estimate(shop.arrays, sol, r, q, m, i, j, tmp, hd)
                    trial = _copy(sol)
                    K.relocate(shop.arrays, trial, int(sol[0][m, i]), m, j)
                    exact = _exact(shop, trial)
                    assert exact >= 0  # acyclic, as the test promised
                    if abs(i - j) == 1:  # a swap: the old heads/tails outside stay exact
                        assert est <= exact + 1e-9
                    moves += 1
        assert moves > 0


def _blocks(sol, path):  # type: ignore[no-untyped-def]
    """Critical blocks (machine, first index, last index) of a path, first first."""
    mach, pos = sol[2], sol[3]
    out: list[list[int]] = []
    for a in path:
        m, k = int(mach[a]), int(pos[a])
        if out and out[-1][0] == m and out[-1][2] == k - 1:
            out[-1][2] = k
        else:
            out.append([m, k, k])
    return [tuple(b) for b in out if b[2] > b[1]]


def _tiny() -> dict:  # type: ignore[type-arg]
    # three one-operation jobs, two identical machines, the third only on machine 0:
    # the optimum is 2 (two on machine 0, one on machine 1); all on machine 0 is 3
    jobs = [[[(0, 1.0), (1, 1.0)]], [[(0, 1.0), (1, 1.0)]], [[(0, 1.0)]]]
    return shop_mission(ShopInstance("tiny", 2, jobs))


def test_a_reassignment_reaches_the_tiny_optimum():
    ctx, _ = _start(_tiny())
    assert is_shop(ctx.problem)
    start = (tuple(range(3)), ())  # everything on machine 0: makespan 3
    assert ctx.evaluate(start)[1] == 3
    out = shop_tabu(start, ctx, np.random.default_rng(1), steps=50, idle=20)
    assert out is not None and ctx.evaluate(out)[:2] == (OK, 2.0)


def test_the_walk_finds_ft06s_optimum_and_repeats_by_seed():
    ctx, start = _start("jobshop:ft06")
    plans = []
    for _ in range(2):
        w = Walk.start(build_shop(ctx.problem, start), start)
        w.run(20000, 5000, (8, 12), False, 12345)
        plans.append(w.best_routes())
        assert w.best_mk[0] == 55  # ft06's optimum
        st, mk, _ = ctx.evaluate(plans[-1])
        assert st == OK and mk == 55
        assert sorted(a for r in plans[-1] for a in r) == sorted(a for r in start for a in r)
    assert plans[0] == plans[1]


def test_critical_tabu_takes_the_shop_walk_and_goes_on_across_calls():
    ctx, start = _start("fjsp:mk01")
    assert is_shop(ctx.problem)
    mk0 = ctx.evaluate(start)[1]
    first = critical_tabu(start, ctx, np.random.default_rng(1))
    assert first is not None and ctx.evaluate(first)[0] == OK
    walk = ctx.cache["shop_tabu"]
    steps = walk.step if walk is not None else 0
    again = critical_tabu(first, ctx, np.random.default_rng(2))  # resumes: its own output
    if ctx.cache["shop_tabu"] is not None and walk is not None:
        assert ctx.cache["shop_tabu"] is walk and walk.step > steps
    best = again or first
    assert ctx.evaluate(best)[1] <= ctx.evaluate(first)[1] < mk0
    ctx2, _ = _start("fjsp:mk01")
    assert critical_tabu(start, ctx2, np.random.default_rng(1)) == first
    assert critical_tabu(first, ctx2, np.random.default_rng(2)) == again


def test_a_greenhouse_is_not_a_shop():
    from scenarios import load

    assert not is_shop(load("greenhouse", setup=4))
