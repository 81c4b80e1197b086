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
from collections import OrderedDict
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

#: near neighbours each action's moves are tried with (HGS's granularity; HGS takes 20:
#: here a value costs ~0.7 us, and at a fixed budget 10 give twice the descents, which
#: pays more than the moves the other 10 would find: p21 at 60 CPU-s, docs/search.md)
NEIGHBOURS = 10
#: SWAP* between route pairs linked by near neighbours, after each pass of the node moves
SWAP_STAR = True
#: moves a call may take, per action of the plan (a descent from a poor plan takes about
#: one per action; the bound only stops a pathological one)
MOVES_PER_ACTION = 20
#: the latest local optima a context keeps, for the warm start and to know one when it
#: comes again (a descent from one takes no move)
OPTIMA = 24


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


Optima = OrderedDict[Routes, tuple[np.ndarray, float]]


def _optima(ctx: Context) -> Optima:
    """The context's latest local optima of the search (their routes' return times and the
    search's eps), the latest last."""
    got: Optima = ctx.cache.setdefault("route_optima", OrderedDict())
    return got


def _nearest(routes: Routes, optima: Optima) -> Routes | None:
    """The local optimum with the most routes (robot by robot) equal to ``routes``'s, the
    latest of those (None if none shares one)."""
    best, most = None, 0
    for opt in optima:
        same = sum(a == b for a, b in zip(routes, opt))
        if same >= most and same > 0:
            best, most = opt, same
    return best


def freeze(routes: Sequence[Sequence[int]]) -> Routes:
    """A plan as the nested tuples the search keys its plans by."""
    return tuple(tuple(int(a) for a in r) for r in routes)


def descend(routes: Sequence[Sequence[int]], ctx: Context, rng: Rng,
            warm: bool = True) -> tuple[Routes, int]:
    """The local search from ``routes`` to a local optimum: (routes, moves taken).

    With ``warm``, from the nearest of the latest local optima it ended at (``OPTIMA``),
    it scores in its first pass only the pairs a changed route takes part in (the kernel's
    warm start), and a plan that is one of them is returned as it is, with no move."""
    RA = fast_arrays(ctx)
    assert RA is not None
    p = ctx.problem
    key = freeze(routes)
    optima = _optima(ctx)
    if warm and key in optima:
        optima.move_to_end(key)
        return key, 0
    seq, lens = _as_arrays(key, p.n_actions)
    placed = np.concatenate([np.asarray(r, np.int64) for r in key if len(r)] or
                            [np.zeros(0, np.int64)])
    order = rng.permutation(placed)
    w_mk, w_c = ctx.evaluator.weights
    ref = _nearest(key, optima) if warm else None
    n_r = len(key)
    fresh, rend0, idle_same, eps = None, None, False, 0.0
    if ref is not None:
        fresh = np.array([a != b for a, b in zip(key, ref)], np.bool_)
        rend0, eps = optima[ref]
        idle_same = all((len(a) == 0) == (len(b) == 0) for a, b in zip(key, ref))
    rend = np.zeros(n_r)
    eps_out = np.zeros(1)
    max_moves = MOVES_PER_ACTION * max(len(placed), 1)
    moves, scored = route_search_kernel(seq, lens, order, neighbours_of(p, NEIGHBOURS), RA,
                                        w_mk, w_c, max_moves, SWAP_STAR, True, fresh, rend0,
                                        idle_same, rend, eps, eps_out)
    ctx.cache["route_moves"] = ctx.cache.get("route_moves", 0) + int(moves)
    ctx.cache["route_scored"] = ctx.cache.get("route_scored", 0) + int(scored)
    out = _as_routes(seq, lens)
    if moves < max_moves:  # a local optimum (not stopped by the bound)
        optima[out] = (rend, float(eps_out[0]))
        optima.move_to_end(out)
        while len(optima) > OPTIMA:
            optima.popitem(last=False)
    return out, int(moves)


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
