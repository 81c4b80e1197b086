"""The job shop's critical-block moves (agents/search/tabu.py): N5 and N7 on small blocks
as the textbooks list them, and the tabu walk that goes on from where it ended."""

from __future__ import annotations

import numpy as np

from agents.search.greedy import greedy_insertion
from agents.search.operators import Context, freeze
from agents.search.tabu import apply_move, blocks_of, critical_tabu, n5_moves, n7_moves
from mission.decompose import decompose
from mission.problem import compile_mission
from mission.schedule import OK, Evaluator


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
                        resume=False)
    assert out is not None
    st, mk, _ = ctx.evaluate(out)
    assert st == OK and 55 <= mk < mk0  # ft06's optimum is 55
    assert sorted(a for r in out for a in r) == sorted(a for r in start for a in r)


def test_the_walk_goes_on_from_its_end_and_repeats_by_seed():
    ctx, start = _ft06()
    first = critical_tabu(start, ctx, np.random.default_rng(1), steps=5)
    assert first is not None
    memo = ctx.cache["critical_tabu"]
    assert memo[0] == first and memo[3] > 0  # its best, and how far it walked
    again = critical_tabu(start, ctx, np.random.default_rng(2), steps=5)
    # the start is worse than the walk's best: the call resumes the walk, not a new one
    assert ctx.cache["critical_tabu"] is None or ctx.cache["critical_tabu"][3] > memo[3]
    assert again is not None and ctx.evaluate(again)[1] <= ctx.evaluate(first)[1]
    ctx2, _ = _ft06()
    assert critical_tabu(start, ctx2, np.random.default_rng(1), steps=5) == first
    assert critical_tabu(start, ctx2, np.random.default_rng(2), steps=5) == again
