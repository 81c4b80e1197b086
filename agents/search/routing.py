"""The routing fast path in the search: O(1) moves where a mission is pure routing.

Where a mission has no precedence and no location capacities, and its fleet does each
action alike (``mission.schedule.segments``), the search gets:

- ``route_search``, an intensification: HGS's granular local search (relocate, swap,
  2-opt* between routes, relocate, swap and 2-opt inside one, a move to an idle robot), each
  move scored in O(1) from route segments, run to a local optimum;
- ``fast_insertion``, the population's fill: best insertion in a given order with every
  place scored in O(1) (the builder's insertion schedules the whole plan per place: on 249
  customers 0.6 s a build), then the local search.

Both return plans that the caller still evaluates with the schedule builder, the reference:
a plan it refuses is never kept (``CBMAgent._consider`` and ``_intensify`` evaluate).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from mission.schedule.route_ls import route_search_kernel
from mission.schedule.segments import insert_all, insert_into, routing_arrays

from .granular import neighbours_of

if TYPE_CHECKING:
    from .operators import Context

log = logging.getLogger(__name__)

Rng = np.random.Generator
Routes = tuple[tuple[int, ...], ...]

#: near neighbours each action's moves are tried with (HGS's granularity)
NEIGHBOURS = 20
#: SWAP* between route pairs linked by near neighbours, after each pass of the node moves
SWAP_STAR = True
#: moves a call may take, per action of the plan (a descent from a poor plan takes about
#: one per action; the bound only stops a pathological one)
MOVES_PER_ACTION = 20


def fast_arrays(ctx: Context) -> tuple[Any, ...] | None:
    """The context's fast-path arrays (computed once), or None where it does not apply."""
    if "routing" not in ctx.cache:
        ctx.cache["routing"] = routing_arrays(ctx.problem, ctx.evaluator.arrays)
    got = ctx.cache["routing"]
    return got if got is None else tuple(got)


def routing_applicable(ctx: Any) -> bool:
    """Offered where the fast path applies (no precedence, no capacities, a uniform fleet)."""
    return fast_arrays(ctx) is not None


def _as_arrays(routes: Sequence[Sequence[int]], n_actions: int) -> tuple[np.ndarray, np.ndarray]:
    seq = np.zeros((len(routes), n_actions + 1), np.int32)
    lens = np.zeros(len(routes), np.int64)
    for r, route in enumerate(routes):
        seq[r, : len(route)] = route
        lens[r] = len(route)
    return seq, lens


def _as_routes(seq: np.ndarray, lens: np.ndarray) -> Routes:
    return tuple(tuple(int(a) for a in seq[r, : lens[r]]) for r in range(seq.shape[0]))


def descend(routes: Sequence[Sequence[int]], ctx: Context, rng: Rng) -> tuple[Routes, int]:
    """The local search from ``routes`` to a local optimum: (routes, moves taken)."""
    RA = fast_arrays(ctx)
    assert RA is not None
    p = ctx.problem
    seq, lens = _as_arrays(routes, p.n_actions)
    placed = np.concatenate([np.asarray(r, np.int64) for r in routes if len(r)] or
                            [np.zeros(0, np.int64)])
    order = rng.permutation(placed)
    w_mk, w_c = ctx.evaluator.weights
    moves, scored = route_search_kernel(seq, lens, order, neighbours_of(p, NEIGHBOURS), RA,
                                        w_mk, w_c, MOVES_PER_ACTION * max(len(placed), 1),
                                        SWAP_STAR)
    ctx.cache["route_moves"] = ctx.cache.get("route_moves", 0) + int(moves)
    ctx.cache["route_scored"] = ctx.cache.get("route_scored", 0) + int(scored)
    return _as_routes(seq, lens), int(moves)


def route_search(routes: Routes, ctx: Context, rng: Rng) -> Routes | None:
    """The granular local search with O(1) moves, to a local optimum; None if no move
    improved (or the fast path does not apply)."""
    if fast_arrays(ctx) is None:
        return None
    out, moves = descend(routes, ctx, rng)
    return out if moves else None


def fast_insertion(ctx: Context, order: Sequence[int], rng: Rng) -> Routes | None:
    """Best insertion of the actions in ``order`` (each place in O(1)), then the local
    search; None where the fast path does not apply or some action found no place."""
    RA = fast_arrays(ctx)
    if RA is None:
        return None
    w_mk, w_c = ctx.evaluator.weights
    seq, lens = insert_all(np.asarray(order, np.int64), ctx.problem.n_robots, w_mk, w_c, RA)
    if lens.size and lens[0] < 0:
        return None
    return descend(_as_routes(seq, lens), ctx, rng)[0]


#: SISR's blink rate: the share of places an insertion skips, for variety
BLINK = 0.01


def fast_reinsert(routes: Sequence[Sequence[int]], actions: Sequence[int], ctx: Context,
                  rng: Rng, blink: float = BLINK) -> list[list[int]] | None:
    """``actions`` (not in ``routes``) inserted in random order, each at its best place
    (every place in O(1), a ``blink`` share skipped at random); None where the fast path
    does not apply or some action found no place."""
    RA = fast_arrays(ctx)
    if RA is None:
        return None
    seq, lens = _as_arrays(routes, ctx.problem.n_actions)
    order = rng.permutation(np.asarray(actions, np.int64))
    draws = rng.random(997)
    w_mk, w_c = ctx.evaluator.weights
    if not insert_into(seq, lens, order, w_mk, w_c, blink, draws, RA):
        return None
    return [list(r) for r in _as_routes(seq, lens)]
