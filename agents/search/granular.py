"""Granular neighbourhoods: relocate, swap, 2-opt* and SWAP* between routes, restricted to
neighbour lists and scored by incremental evaluation (issues 13.3 and 14.3).

Each operator is of the kind of ``operators.py`` (``(routes, ctx, rng) -> Routes | None``,
registered in ``OPERATORS`` so that the CBM's learned weights decide its use): it loads the
routes as the base of an :class:`~mission.schedule.IncrementalEvaluator`, samples a few
actions, tries the moves that put each next to one of its near neighbours (``neighbours``),
and returns the best one that improves the plan, or None. Every candidate is scored exactly
(the incremental evaluator falls back to the full builder where it cannot be sure, so a
deadlocking or overloaded order is never taken), so what comes back is always a valid order
of the same actions. The cost of a call is the moves it tries times what each touches, not
the mission's size.
"""

from __future__ import annotations

import weakref
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from mission.problem import Problem
from mission.schedule import OK, IncrementalEvaluator

from .neighbours import K_DEFAULT, neighbour_lists

if TYPE_CHECKING:
    from .operators import Context

Rng = np.random.Generator
Route = tuple[int, ...]
Routes = tuple[Route, ...]
Change = list[tuple[int, Sequence[int]]]

#: actions sampled per scan, moves taken per call at most, scans in a row without one that
#: end a call, and the improvement a move must bring (score units)
SAMPLES = 6
MOVES = 32
PATIENCE = 3
MIN_GAIN = 1e-9
#: the granular operators are offered on missions of at least this many actions (below,
#: the plain moves of ``operators.py`` already see the whole plan)
GRANULAR_FROM = 400


def size_budget(n_actions: int, full: int, work: int, least: int) -> int:
    """A per-call budget of an operator whose steps each cost about the plan's size: ``full``
    below ``GRANULAR_FROM`` actions (the small missions and job shops search as before),
    else ``work // n_actions`` (at least ``least``), so that one call stays well under a
    second at thousands of actions (docs/search.md, "At scale")."""
    if n_actions < GRANULAR_FROM:
        return full
    return min(full, max(least, work // max(n_actions, 1)))

#: the operators of this module, as registered (``registry.py``)
GRANULAR = frozenset({"granular_relocate", "granular_swap", "granular_two_opt_star", "swap_star"})

_LISTS: dict[int, tuple[weakref.ref[Problem], np.ndarray]] = {}


def neighbours_of(problem: Problem, k: int = K_DEFAULT) -> np.ndarray:
    """The problem's neighbour lists, computed once per problem (shared by its agents)."""
    hit = _LISTS.get(id(problem))
    if hit is not None and hit[0]() is problem and hit[1].shape[1] == k:
        return hit[1]
    for key in [key for key, (ref, _) in _LISTS.items() if ref() is None]:
        del _LISTS[key]
    lists = neighbour_lists(problem, k)
    _LISTS[id(problem)] = (weakref.ref(problem), lists)
    return lists


def incremental(ctx: Context) -> IncrementalEvaluator:
    """The context's incremental evaluator (made on first use)."""
    inc = ctx.cache.get("incremental")
    if inc is None:
        inc = IncrementalEvaluator(ctx.evaluator)
        ctx.cache["incremental"] = inc
    assert isinstance(inc, IncrementalEvaluator)
    return inc


class _Search:
    """One call's state: the base plan, where each action is, the best move so far."""

    def __init__(self, routes: Routes, ctx: Context) -> None:
        self.routes = routes
        self.ctx = ctx
        self.inc = incremental(ctx)
        st, mk, c = self.inc.load(routes)
        self.ok = st == OK
        self.best = ctx.score(mk, c) - MIN_GAIN if self.ok else -np.inf
        self.move: Change | None = None
        self.where: dict[int, tuple[int, int]] = {}
        if self.ok:
            base = self.inc.base
            assert base is not None
            self.robot_of = base.robot_of
            self.pos = base.pos_of - base.route_ptr[np.maximum(base.robot_of, 0)]
        self.cap = ctx.problem.capable
        self.nb = neighbours_of(ctx.problem)
        #: with location capacities every move is scheduled in full anyway
        self.full = bool(ctx.problem.res_cap.size)

    def sample(self, rng: Rng, n: int = SAMPLES) -> list[int]:
        acts = self.inc.base.route_act if self.inc.base is not None else np.zeros(0, np.int32)
        if acts.size == 0:
            return []
        return [int(a) for a in rng.choice(acts, size=min(n, acts.size), replace=False)]

    def near(self, x: int) -> list[int]:
        """x's neighbours that are in the plan."""
        return [int(y) for y in self.nb[x] if y >= 0 and self.robot_of[y] >= 0]

    def at(self, a: int) -> tuple[int, int]:
        return int(self.robot_of[a]), int(self.pos[a])

    def consider(self, change: Change, floating: Sequence[int] = ()) -> None:
        # a move out of the base's time order is not in the neighbourhood (no full schedule)
        st, mk, c = self.inc.evaluate(change, floating, full=self.full)
        if st == OK:
            s = self.ctx.score(mk, c)
            if s < self.best:
                self.best = s
                self.move = change

    def result(self) -> Routes | None:
        if self.move is None:
            return None
        out = list(self.routes)
        for r, new in self.move:
            out[r] = tuple(int(a) for a in new)
        return tuple(out)


def _descend(routes: Routes, ctx: Context, rng: Rng,
             scan: Callable[[_Search, Routes, Rng], None]) -> Routes | None:
    """A descent: each scan takes the best improving move ``scan`` finds over a few sampled
    actions; it stops after ``MOVES`` moves or ``PATIENCE`` scans in a row without one.
    None if nothing improved."""
    cur = routes
    moves = fails = 0
    while moves < MOVES and fails < PATIENCE:
        s = _Search(cur, ctx)
        if not s.ok:
            break
        scan(s, cur, rng)
        new = s.result()
        if new is None:
            fails += 1
            continue
        cur, moves, fails = new, moves + 1, 0
    return cur if moves else None


def granular_relocate(routes: Routes, ctx: Context, rng: Rng) -> Routes | None:
    """Move an action next to (before or after) one of its near neighbours, on that
    neighbour's robot (or to a robot with nothing to do)."""
    return _descend(routes, ctx, rng, _relocate)


def _relocate(s: _Search, routes: Routes, rng: Rng) -> None:
    for x in s.sample(rng):
        r1, i = s.at(x)
        src = routes[r1][:i] + routes[r1][i + 1:]
        for y in s.near(x):
            r2, j = s.at(y)
            if not s.cap[x, r2]:
                continue
            if r2 == r1:
                j2 = j if j < i else j - 1  # y's place once x is out
                for k in (j2, j2 + 1):
                    if k != i:
                        s.consider([(r1, src[:k] + (x,) + src[k:])], [x])
                continue
            dst = routes[r2]
            for k in (j, j + 1):
                s.consider([(r1, src), (r2, dst[:k] + (x,) + dst[k:])], [x])
        for r2 in range(len(routes)):  # a robot with nothing to do has no neighbours
            if not routes[r2] and s.cap[x, r2]:
                s.consider([(r1, src), (r2, (x,))], [x])


def granular_swap(routes: Routes, ctx: Context, rng: Rng) -> Routes | None:
    """Exchange an action with one of its near neighbours on another robot (each takes the
    other's place)."""
    return _descend(routes, ctx, rng, _swap)


def _swap(s: _Search, routes: Routes, rng: Rng) -> None:
    for x in s.sample(rng):
        r1, i = s.at(x)
        for y in s.near(x):
            r2, j = s.at(y)
            if r2 == r1 or not (s.cap[x, r2] and s.cap[y, r1]):
                continue
            a, b = list(routes[r1]), list(routes[r2])
            a[i], b[j] = y, x
            s.consider([(r1, a), (r2, b)], [x, y])


def granular_two_opt_star(routes: Routes, ctx: Context, rng: Rng) -> Routes | None:
    """2-opt* (tail exchange): for an action x and a near neighbour y on another robot, x's
    route goes on with y and what followed it, y's route's head with what followed x (and
    the mirror move, y then x)."""
    return _descend(routes, ctx, rng, _two_opt_star)


def _two_opt_star(s: _Search, routes: Routes, rng: Rng) -> None:
    cap = s.cap
    for x in s.sample(rng):
        r1, i = s.at(x)
        for y in s.near(x):
            r2, j = s.at(y)
            if r2 == r1:
                continue
            a, b = routes[r1], routes[r2]
            for cut_a, cut_b in ((i + 1, j), (i, j + 1)):
                ta, tb = a[cut_a:], b[cut_b:]
                if (ta and not cap[list(ta), r2].all()) or (tb and not cap[list(tb), r1].all()):
                    continue
                s.consider([(r1, a[:cut_a] + tb), (r2, b[:cut_b] + ta)])


def _detours(route: Route, x: int, r: int, places: Sequence[int], ctx: Context) -> list[float]:
    """Added travel time of x at each of ``places`` of robot r's route (a cheap screen)."""
    p = ctx.problem
    out = []
    for k in places:
        prev = int(p.to[route[k - 1]]) if k > 0 else int(p.start[r])
        nxt = int(p.at[route[k]]) if k < len(route) else -1
        d = p.distance(prev, int(p.at[x]))
        if nxt >= 0:
            d += p.distance(int(p.to[x]), nxt) - p.distance(prev, nxt)
        out.append(d)
    return out


def _best_places(route: Route, x: int, r: int, hint: Sequence[int], ctx: Context,
                 s: _Search, keep: int = 2) -> list[int]:
    """The ``keep`` places of x in route (robot r) with the least detour among the places
    next to x's near neighbours there and the ``hint`` places."""
    cands = set(k for k in hint if 0 <= k <= len(route))
    pos = {a: k for k, a in enumerate(route)}
    for y in s.near(x):
        k = pos.get(y)
        if k is not None:
            cands.update((k, k + 1))
    places = sorted(cands)
    if len(places) <= keep:
        return places
    d = _detours(route, x, r, places, ctx)
    return [places[i] for i in np.argsort(d, kind="stable")[:keep]]


def swap_star(routes: Routes, ctx: Context, rng: Rng) -> Routes | None:
    """SWAP* (Vidal 2022): exchange an action x with a near neighbour y on another robot,
    each going to its best place in the other's route rather than to the other's place
    (the places next to its near neighbours there, screened by detour, the best few scored
    exactly)."""
    return _descend(routes, ctx, rng, _swap_star)


def _swap_star(s: _Search, routes: Routes, rng: Rng) -> None:
    for x in s.sample(rng, max(2, SAMPLES // 2)):
        r1, i = s.at(x)
        for y in s.near(x)[:6]:
            r2, j = s.at(y)
            if r2 == r1 or not (s.cap[x, r2] and s.cap[y, r1]):
                continue
            a = routes[r1][:i] + routes[r1][i + 1:]
            b = routes[r2][:j] + routes[r2][j + 1:]
            for kx in _best_places(b, x, r2, (j,), s.ctx, s):
                for ky in _best_places(a, y, r1, (i,), s.ctx, s):
                    s.consider([(r1, a[:ky] + (y,) + a[ky:]), (r2, b[:kx] + (x,) + b[kx:])],
                               [x, y])


def granular_applicable(ctx: Any) -> bool:
    """Offered on large missions (see ``GRANULAR_FROM``)."""
    return bool(ctx.problem.n_actions >= GRANULAR_FROM)


#: a plan that differs from the incremental base in at most this many routes is scored
#: incrementally by ``evaluate_routes``
HOOK_ROUTES = 3


def evaluate_routes(ctx: Context, routes: Sequence[Sequence[int]]) -> tuple[int, float, float]:
    """``ctx.evaluate``: on large missions without location capacities, a plan that differs
    in a few routes from the last one scored in full (or loaded by a granular operator) is
    scored incrementally, and the evaluator's start / finish / travel arrays are left as a
    full evaluation leaves them (the critical-path operators read them). Anything else is
    scored in full and remembered as the next base."""
    ev = ctx.evaluator
    p = ctx.problem
    if p.n_actions < GRANULAR_FROM or p.res_cap.size or len(routes) != p.n_robots:
        return ev.evaluate(routes)
    inc = incremental(ctx)
    for base in (inc.base_routes if inc.base is not None else None, ctx.cache.get("pending")):
        if base is None:
            continue
        changed = [i for i, (r, b) in enumerate(zip(routes, base)) if r is not b and
                   tuple(r) != b]
        if len(changed) > HOOK_ROUTES:
            continue
        if base is not inc.base_routes:
            if inc.load(base)[0] != OK:
                break
        moved = _moved(inc, routes, changed)
        return inc.evaluate([(i, routes[i]) for i in changed], moved, times=True)
    out = ev.evaluate(routes)
    if out[0] == OK:
        ctx.cache["pending"] = tuple(tuple(int(a) for a in r) for r in routes)
    return out


def _moved(inc: IncrementalEvaluator, routes: Sequence[Sequence[int]],
           changed: list[int]) -> list[int]:
    """The actions of the changed routes whose route predecessor is not the base's (they get
    a fresh rank)."""
    base = inc.base
    assert base is not None
    out: list[int] = []
    for i in changed:
        arr = np.fromiter(routes[i], np.int64, count=len(routes[i]))
        if arr.size == 0:
            continue
        rob = base.robot_of[arr]
        pos = base.pos_of[arr]
        first = base.route_ptr[np.maximum(rob, 0)]
        prev_base = np.where(pos > first, base.route_act[np.maximum(pos - 1, 0)], -1)
        prev_new = np.concatenate(([-1], arr[:-1]))
        out += arr[(rob != i) | (prev_base != prev_new)].tolist()
    return out
