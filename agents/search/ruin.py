"""Ruin and recreate: remove a related set of actions, reinsert them by regret.

The diversification that large-neighbourhood searches for routing and scheduling rely on
(Shaw 1998; Ropke and Pisinger 2006; the string removal of Christiaens and Vanden Berghe
2020): a seed action and the actions most *related* to it (near it in space, near it in the
schedule's time, or on the same stretch of a route) are taken out together, so that the
reinsertion can rearrange a whole region instead of one action at a time. They go back by
**regret-2 insertion**: each step inserts the action whose best place beats its best place
on any *other* robot by the most (the one that loses most by waiting), at that place. Every
place comes from the schedule builder's best insertion (the precedence graph's feasibility
window, capacities and resources checked by the schedule), actions under precedence go
first in topological order, and the result is evaluated once more; so the operator never
returns a deadlocking or invalid order, and it keeps the genotype's action set.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from mission.schedule import OK, Routes

from .construct import construct
from .operators import Context, Rng, freeze, insert_actions, remove
from .routing import fast_arrays, fast_reinsert
from .split import relaxed_split

#: how many actions one ruin removes at most (and at least 2)
MAX_REMOVED = 15
#: on pure routing, up to one action in this many is removed (if more than ``MAX_REMOVED``)
FAST_SHARE = 12


def relatedness(ctx: Context, routes: Routes, seed: int, cands: Sequence[int]) -> np.ndarray:
    """How far each of ``cands`` is from ``seed`` (lower = more related): distance between
    their places over the largest such distance, plus the gap between their start times
    over the makespan, minus a half for the seed's own robot (same route segment)."""
    p, ev = ctx.problem, ctx.evaluator
    c = np.asarray(cands, np.int64)
    locs = p.at[c]
    if p.dist.size:
        space = p.dist[p.at[seed], locs].astype(float)
    else:
        space = np.hypot(*(p.loc_xy[locs] - p.loc_xy[p.at[seed]]).T)
    span = float(space.max()) if space.size else 0.0
    rel = space / span if span > 0 else np.zeros(len(c))
    st, mk, _ = ctx.evaluate(routes)
    if st == OK and mk > 0:
        rel = rel + np.abs(ev.start[c] - ev.start[seed]) / mk
    robot_of = {a: r for r, route in enumerate(routes) for a in route}
    same = np.array([robot_of.get(int(a), -1) == robot_of.get(seed, -2) for a in c])
    return rel - 0.5 * same


def related_set(routes: Routes, ctx: Context, rng: Rng, k: int) -> list[int]:
    """A random seed action and the ``k - 1`` placed actions most related to it; half of
    the time as strings instead: for the seed and each next most related action not yet
    taken, a short run of its route around it (the string removal)."""
    placed = [a for r in routes for a in r]
    if not placed:
        return []
    k = min(k, len(placed))
    seed = int(placed[rng.integers(len(placed))])
    others = [a for a in placed if a != seed]
    order = [others[i] for i in np.argsort(relatedness(ctx, routes, seed, others),
                                             kind="stable")] if others else []
    if rng.random() < 0.5:
        return [seed] + order[: k - 1]
    where = {a: (r, i) for r, route in enumerate(routes) for i, a in enumerate(route)}
    out: list[int] = []
    taken: set[int] = set()
    for a in [seed] + order:
        if len(out) >= k:
            break
        if a in taken:
            continue
        r, i = where[a]
        length = int(rng.integers(1, max(2, min(k - len(out), len(routes[r])) + 1)))
        lo = max(0, min(i - int(rng.integers(length)), len(routes[r]) - length))
        for x in routes[r][lo : lo + length]:
            if x not in taken and len(out) < k:
                taken.add(x)
                out.append(x)
    return out


def regret_insert(
    routes: list[list[int]], actions: Sequence[int], ctx: Context, rng: Rng,
) -> list[list[int]] | None:
    """Insert ``actions`` by regret-2 (see the module doc); those under precedence first,
    in topological order, by best insertion. None when one fits nowhere."""
    constrained = [a for a in actions if ctx.has_prec[a]]
    free = [int(a) for a in actions if not ctx.has_prec[a]]
    out = [list(r) for r in routes]
    if constrained:
        placed = insert_actions(out, constrained, ctx, rng)
        if placed is None:
            return None
        out = placed
    left = [free[i] for i in rng.permutation(len(free))]  # ties broken at random
    p = ctx.problem
    if p.criteria[1] == 0 and not p.has_resources:
        return _regret_by_route(out, left, ctx)
    return _regret_exact(out, left, ctx)


def _regret_exact(out: list[list[int]], left: list[int], ctx: Context) -> list[list[int]] | None:
    """Regret-2 with every action's best and second-best place found again each step."""
    ev = ctx.evaluator
    n_r = ctx.problem.n_robots
    while left:
        pick = None  # ((regret, -best score), action, robot, position)
        for a in left:
            r, pos, mk, c = ev.best_insertion(out, a)
            if r < 0:
                return None
            best = ctx.score(mk, c)
            rest = [x for x in range(n_r) if x != r and ctx.problem.capable[a, x]]
            second = math.inf
            if rest:
                r2, _, mk2, c2 = ev.best_insertion(out, a, rest)
                if r2 >= 0:
                    second = ctx.score(mk2, c2)
            key = (second - best, -best)
            if pick is None or key > pick[0]:
                pick = (key, a, r, pos)
        assert pick is not None
        _, a, r, pos = pick
        out[r].insert(pos, a)
        left.remove(a)
    return out


def _regret_by_route(out: list[list[int]], left: list[int], ctx: Context
                     ) -> list[list[int]] | None:
    """Regret-2 when the score is a sum over routes (the makespan weighs 0, no shared
    resources): each action's cheapest place on each robot is kept as a score increase, and
    after an insertion only the robot that changed is searched again (the others' increases
    are the same), instead of every robot."""
    ev = ctx.evaluator
    p = ctx.problem
    base = ctx.score(*ev.evaluate(out)[1:])
    table: dict[int, dict[int, tuple[float, int]]] = {a: {} for a in left}

    def fill(a: int, r: int) -> None:
        rr, pos, mk, c = ev.best_insertion(out, a, [r])
        if rr >= 0:
            table[a][r] = (ctx.score(mk, c) - base, pos)
        else:
            table[a].pop(r, None)

    for a in left:
        for rob in np.flatnonzero(p.capable[a]):
            fill(a, int(rob))
    while left:
        pick = None  # ((regret, -increase), action, robot, position)
        for a in left:
            if not table[a]:
                return None
            ranked = sorted((inc, r, pos) for r, (inc, pos) in table[a].items())
            second = ranked[1][0] if len(ranked) > 1 else math.inf
            key = (second - ranked[0][0], -ranked[0][0])
            if pick is None or key > pick[0]:
                pick = (key, a, ranked[0][1], ranked[0][2])
        assert pick is not None
        _, a, r, pos = pick
        out[r].insert(pos, a)
        left.remove(a)
        st, mk, c = ev.evaluate(out)
        if st != OK:
            return None
        base = ctx.score(mk, c)
        for b in left:
            if p.capable[b, r]:
                fill(b, r)
    return out


def ruin_recreate(routes: Routes, ctx: Context, rng: Rng) -> Routes | None:
    """Diversification: remove 2 to ``MAX_REMOVED`` related actions (at most a third of
    the plan) and reinsert them by regret; None if nothing could be removed or reinserted,
    or the plan came back unchanged."""
    n = sum(len(r) for r in routes)
    fast = fast_arrays(ctx) is not None
    # on pure routing the reinsertion is O(1) a place: the ruin grows with the plan
    hi = min(max(MAX_REMOVED, n // FAST_SHARE) if fast else MAX_REMOVED, max(2, n // 3))
    if n < 2:
        return None
    k = int(rng.integers(2, hi + 1))
    ruined = related_set(routes, ctx, rng, k)
    out = (fast_reinsert(remove(routes, set(ruined)), ruined, ctx, rng) if fast
           else regret_insert(remove(routes, set(ruined)), ruined, ctx, rng))
    if out is None:
        return None
    st, _, _ = ctx.evaluate(out)
    if st != OK:
        return None
    new = freeze(out)
    return None if new == routes else new


# --------------------------------------------------------------------------- branch shift

#: a robot is loaded ("hot") when it ends within this share of the makespan from its end
HOT = 0.05
#: a branch shift switches at most this share of its candidate choices at once
SHIFT_SHARE = 0.1
#: rebuilds of one call: about this many actions scheduled in all, at most ``MAX_REBUILDS``
REBUILD_WORK = 30_000
MAX_REBUILDS = 8


def branch_shift_applicable(ctx: Context) -> bool:
    """Offered on large missions with choices (see ``granular.GRANULAR_FROM``)."""
    from .granular import GRANULAR_FROM

    return bool(ctx.choice_nodes) and ctx.decomposition is not None and (
        ctx.problem.n_actions >= GRANULAR_FROM)


def _robot_ends(routes: Routes, ctx: Context) -> np.ndarray:
    """Each robot's last finish in the schedule just evaluated (0 for an idle robot)."""
    fin = ctx.evaluator.finish
    return np.array([float(fin[list(r)].max()) if r else 0.0 for r in routes])


def shift_candidates(routes: Routes, ctx: Context, hot: np.ndarray
                     ) -> list[tuple[int, int, int]]:
    """(choice node, chosen child's position, another child's position) where the chosen
    branch has an action on a hot robot and the other branch's actions can all be done by
    robots that are not hot."""
    from .operators import active, chosen_child

    p, dec = ctx.problem, ctx.decomposition
    assert dec is not None
    robot_of = {a: r for r, route in enumerate(routes) for a in route}
    chosen = set(robot_of)
    cool: np.ndarray = np.asarray(p.capable[:, ~hot].any(axis=1), bool)
    out: list[tuple[int, int, int]] = []
    for node in ctx.choice_nodes:
        nd = p.nodes[node]
        done = chosen_child(ctx, node, chosen)
        if len(done) != 1 or not active(ctx, node, chosen):
            continue
        cur = [a for a in p.nodes[nd.children[done[0]]].actions if a in chosen]
        if not any(hot[robot_of[a]] for a in cur):
            continue
        for pos, ch in enumerate(nd.children):
            if pos != done[0] and len(dec.node_alts[ch]) > 0 and cool[
                    list(_branch(ctx, ch))].all():
                out.append((node, done[0], pos))
                break
    return out


def _branch(ctx: Context, child: int) -> tuple[int, ...]:
    """The actions of stage 1's best alternative for a branch (kept in ``ctx.cache``)."""
    memo = ctx.cache.setdefault("branch_actions", {})
    got = memo.get(child)
    if got is None:
        assert ctx.decomposition is not None
        got = memo[child] = tuple(ctx.decomposition.expand(child, 0).actions)
    return got  # type: ignore[no-any-return]


def branch_shift(routes: Routes, ctx: Context, rng: Rng) -> Routes | None:
    """Diversification for large missions with choices: move work off the robots that end
    last. The robots ending within ``HOT`` of the makespan are hot; choices (XOR tasks)
    whose chosen branch puts work on a hot robot and whose other branch can be done
    without them are candidates, and 1 to ``SHIFT_SHARE`` of them (few more often than
    many) switch at once: the old branch's actions dropped, the new branch's (stage 1's
    best alternative for it) added, and the plan rebuilt by the list schedule
    (``construct``: inserting them into the old routes left the hot robots' time where it
    was, waiting on one another). One switch rarely shortens a makespan that several robots
    share, so ``xor_switch`` alone left stage 1's split of the work between robot types as
    it was on large missions (docs/search.md). A call goes on shifting from its last plan
    while that improves, up to ``REBUILD_WORK // actions`` rebuilds (at most
    ``MAX_REBUILDS``), and returns its best rebuild. An agent's first call returns the
    plan of the relaxation's split instead (``split.relaxed_split``: every choice at once,
    as ``mission.bounds.split_bound`` balances the work), when that plan schedules."""
    if not branch_shift_applicable(ctx):
        return None
    first = relaxed_split(routes, ctx)
    if first is not None:
        return first
    n = sum(len(r) for r in routes)
    best: Routes | None = None
    best_score = math.inf
    cur = routes
    for _ in range(max(1, min(MAX_REBUILDS, REBUILD_WORK // max(n, 1)))):
        got = _shift_once(cur, ctx, rng)
        if got is None or got[1] >= best_score - 1e-12:
            break
        cur, best_score = got
        best = cur
    return best


def _shift_once(routes: Routes, ctx: Context, rng: Rng) -> tuple[Routes, float] | None:
    """One shift of ``branch_shift`` and the rebuilt plan's score; None if none applies."""
    st, mk, _ = ctx.evaluate(routes)
    if st != OK or mk <= 0:
        return None
    hot = _robot_ends(routes, ctx) >= (1.0 - HOT) * mk
    cands = shift_candidates(routes, ctx, hot)
    if not cands:
        return None
    hi = max(1, int(len(cands) * SHIFT_SHARE))
    k = 1 + int(rng.random() ** 2 * hi)
    p = ctx.problem
    chosen = {a for r in routes for a in r}
    drop: set[int] = set()
    add: list[int] = []
    for i in rng.choice(len(cands), size=min(k, len(cands)), replace=False):
        node, old, new = cands[int(i)]
        children = p.nodes[node].children
        drop |= chosen.intersection(p.nodes[children[old]].actions)
        add += [a for a in _branch(ctx, children[new]) if a not in chosen]
    out = construct(p, sorted((chosen - drop).union(add)), ctx.evaluator)
    if out is None:
        return None
    st, mk, c = ctx.evaluate(out)
    return None if st != OK else (freeze(out), ctx.score(mk, c))
