"""The job shop's tabu walk on the critical path (``critical_tabu``) and its moves.

Kept apart from :mod:`agents.search.operators` (which it builds on) so that the move
generators are small pure functions with their own tests. Neighbourhoods, for a critical
block (a run of consecutive critical actions on one robot, positions ``lo..hi``):

* N5 (Nowicki and Smutnicki 1996): swap the first two or the last two actions of a block;
* N7 (Zhang et al. 2007): N5, plus move an interior action to the front or the back of its
  block, or the block's first or last action into the block's interior.

Flexible actions on the critical path may also change robot (reassignment at their best
insertion place), as the flexible job shop needs.
"""

from __future__ import annotations

from mission.schedule import OK

from .jobshop_moves import Walk, build_shop, is_shop
from .operators import Context, Rng, Routes, blocks_of, critical_path, freeze, remove

#: a move inside one route: the action at position ``i`` goes to position ``j``
Move = tuple[int, int]

#: on large plans (``granular.GRANULAR_FROM`` actions and more) a call takes at most
#: ``STEP_WORK // actions`` steps (at least ``MIN_STEPS``), the walk going on at the next
#: call: a step costs about the plan's size in evaluation, and 2,000 steps at 1,000 plants
#: were 40 s in one call, past any deadline (docs/search.md, "At scale")
STEP_WORK = 40_000
MIN_STEPS = 4


def n5_moves(lo: int, hi: int) -> list[Move]:
    """N5 on the block ``lo..hi``: swap its first two and its last two actions."""
    if hi <= lo:
        return []
    return sorted({(lo, lo + 1), (hi - 1, hi)})


def n7_moves(lo: int, hi: int) -> list[Move]:
    """N7 on the block ``lo..hi``: an interior action to the front or back, the first or
    last action into the interior (or to the other end), and N5's swaps; each distinct
    resulting order once (a swap of neighbours is written ``(i, i + 1)``)."""
    if hi <= lo:
        return []
    moves: set[Move] = set(n5_moves(lo, hi))
    for u in range(lo + 1, hi):
        moves.add((u, lo))
        moves.add((u, hi))
    for j in range(lo + 1, hi + 1):
        moves.add((lo, j))
    for j in range(lo, hi):
        moves.add((hi, j))
    # moving i to i +- 1 is the swap of the two neighbours: keep one form
    out = {(min(i, j), max(i, j)) if abs(i - j) == 1 else (i, j) for i, j in moves}
    return sorted(out)


def apply_move(route: tuple[int, ...], move: Move) -> tuple[int, ...]:
    """The route with the action at ``move[0]`` taken out and put at ``move[1]``."""
    i, j = move
    seq = list(route)
    a = seq.pop(i)
    seq.insert(j, a)
    return tuple(seq)


def _move_key(route: tuple[int, ...], move: Move) -> tuple[int, int]:
    """Tabu attribute of a move: the swapped pair, or the moved action (a, a)."""
    i, j = move
    if abs(i - j) == 1:
        a, b = route[i], route[j]
        return (min(a, b), max(a, b))
    return (route[i], route[i])


#: a step's pick: (score, plan, the move's tabu key)
_Choice = tuple[float, Routes, tuple[int, int]]


def _reassignments(cur: Routes, path: list[int], ctx: Context, rng: Rng, reassign: int,
                   tabu: dict[tuple[int, int], int], step: int, best_score: float,
                   ) -> tuple[float, Routes, tuple[int, int]] | None:
    """The best of a few critical flexible actions moved to their best place on another
    robot (tabu unless it beats the walk's best)."""
    flex = [a for a in path if ctx.problem.capable[a].sum() > 1]
    choice = None
    for a in (rng.choice(flex, size=min(reassign, len(flex)), replace=False) if flex else []):
        a = int(a)
        src = next(i for i, route in enumerate(cur) if a in route)
        others = [x for x in range(ctx.problem.n_robots)
                  if x != src and ctx.problem.capable[a, x]]
        base = remove(cur, {a})
        r2, pos, mk2, c2 = ctx.evaluator.best_insertion(base, a, others)
        if r2 < 0:
            continue
        base[r2].insert(pos, a)
        sc = ctx.score(mk2, c2)
        if tabu.get((a, -1 - r2), -1) >= step and sc >= best_score - 1e-12:
            continue
        if choice is None or sc < choice[0] - 1e-12:
            choice = (sc, freeze(base), (a, -1 - src))
    return choice


def _step_budget(routes: Routes, max_steps: int) -> int:
    """``max_steps``, bounded on large plans (see ``STEP_WORK``)."""
    from .granular import size_budget

    return size_budget(sum(len(r) for r in routes), max_steps, STEP_WORK, MIN_STEPS)


def _best_move(cur: Routes, moves: list[tuple[int, Move]], ctx: Context, rng: Rng,
               tabu: dict[tuple[int, int], int], step: int, best_score: float,
               choice: _Choice | None) -> _Choice | None:
    """``critical_tabu``'s step: the best of ``choice`` (the reassignments' best, or None)
    and the block ``moves`` that are not tabu (a tabu one that beats the walk's best
    overrides), ties at random: (score, plan, move key), or None."""
    for r, mv in moves:
        key = _move_key(cur[r], mv)
        trial = cur[:r] + (apply_move(cur[r], mv),) + cur[r + 1 :]
        st, mk2, c2 = ctx.evaluate(trial)
        if st != OK:
            continue
        sc = ctx.score(mk2, c2)
        if tabu.get(key, -1) >= step and sc >= best_score - 1e-12:
            continue  # tabu, and not good enough to override
        if choice is None or sc < choice[0] - 1e-12 or (
            abs(sc - choice[0]) <= 1e-12 and rng.random() < 0.5
        ):
            choice = (sc, trial, key)
    return choice


def critical_tabu(routes: Routes, ctx: Context, rng: Rng, steps: int = 60,
                  tenure: int = 8, reassign: int = 4, max_steps: int = 2000,
                  n7: bool | None = None, resume: bool = True,
                  stale_after: int = 10, shop: bool = True) -> Routes | None:
    """Intensifier: a tabu search on the critical blocks (N5, or N7 with ``n7``; a few
    critical actions that other robots can do may also move to their best place there),
    taking the best non-tabu move even when it is worse, so it walks off plateaus that a
    descent stops on. The walk ends ``steps`` steps after its last new best (at most
    ``max_steps``): a walk that keeps improving keeps going. Returns the best plan seen if
    it beats the start. With ``resume`` the walk is one long walk across calls (its end,
    best and tabu list kept in ``ctx.cache``): a call goes on from where the last one
    ended when it is given that call's result, or any plan of the same actions worse than
    the walk's best; after ``stale_after * steps`` steps without a new best the walk is
    dropped and the next call starts afresh. Short walks from each cycle's diversified
    parent were what held the job shops back (docs/search.md); the state depends on the
    calls and their rng only, so a seed still gives one plan.

    On a shop (``jobshop_moves.is_shop``: no travel, capacities or cost; the job shops)
    with ``shop``, the walk is :func:`shop_tabu`'s (numba, moves scored by head/tail
    estimates), about ten times as many steps per CPU-second. ``n7`` None: N7 on the shop
    walk (its estimates make it cheap), off on this one (every move a full evaluation)."""
    if shop and _is_shop(ctx):
        return shop_tabu(routes, ctx, rng, n7=n7 is not False, resume=resume)
    st, mk, c = ctx.evaluate(routes)
    if st != OK:
        return None
    max_steps = _step_budget(routes, max_steps)
    start_score = best_score = ctx.score(mk, c)
    best: Routes = routes
    cur = routes
    tabu: dict[tuple[int, int], int] = {}
    gen = n7_moves if n7 else n5_moves
    step = last = 0
    memo = ctx.cache.get("critical_tabu") if resume else None
    acts = frozenset(a for r in routes for a in r)
    if memo is not None and memo[6] == acts and (
        memo[0] == routes or memo[4] < start_score - 1e-12
    ):
        # the same actions (one decomposition), and the walk's best beats this start
        best, cur, tabu, step, best_score, last, _ = memo
        tabu = dict(tabu)
        last = max(last, step - steps // 2)  # a resumed walk gets at least half a walk
    first = step
    while step - last < steps and step - first < max_steps:
        path = critical_path(cur, ctx)
        moves = [(r, mv) for r, lo, hi in blocks_of(cur, path) for mv in gen(lo, hi)]
        if not moves:
            break
        choice = _best_move(cur, moves, ctx, rng, tabu, step, best_score,
                            _reassignments(cur, path, ctx, rng, reassign, tabu, step,
                                           best_score))
        if choice is None:
            break
        sc, cur, key = choice
        tabu[key] = step + tenure
        if len(tabu) > 4 * tenure:
            tabu = {k: v for k, v in tabu.items() if v >= step}
        if sc < best_score - 1e-12:
            best_score, best, last = sc, cur, step
        step += 1
    if resume:
        # the walk goes on from its end next time, until it has not improved for long
        stale = step - last >= stale_after * steps
        ctx.cache["critical_tabu"] = (
            None if stale else (best, cur, tabu, step, best_score, last, acts))
    return best if best_score < start_score - 1e-12 else None


def _is_shop(ctx: Context) -> bool:
    if "is_shop" not in ctx.cache:
        ctx.cache["is_shop"] = is_shop(ctx.problem)
    return bool(ctx.cache["is_shop"])


def shop_tabu(routes: Routes, ctx: Context, rng: Rng, steps: int = 5000, idle: int = 2000,
              tenure: tuple[int, int] = (8, 12), n7: bool = True, resume: bool = True,
              stale: int = 20000) -> Routes | None:
    """``critical_tabu`` on a shop: the disjunctive graph's tabu walk
    (:class:`jobshop_moves.Walk`), at most ``steps`` steps per call, the call ending
    ``idle`` steps after the walk's last new best; one walk across calls as in
    ``critical_tabu`` (dropped after ``stale`` steps without a new best). The plan returned
    is evaluated by the schedule builder, which has the last word (a plan it does not
    find valid, or no better than the start, is not returned)."""
    st, mk, c = ctx.evaluate(routes)
    if st != OK:
        return None
    start_score = ctx.score(mk, c)
    acts = frozenset(a for r in routes for a in r)
    walk: Walk | None = ctx.cache.get("shop_tabu") if resume else None
    if walk is not None and not (
        frozenset(walk.shop.acts.tolist()) == acts
        and (routes == ctx.cache.get("shop_tabu_out") or walk.best_mk[0] < mk - 1e-9)
    ):
        walk = None
    if walk is None:
        walk = Walk.start(build_shop(ctx.problem, routes), routes)
    else:
        walk.ctrl[1] = max(walk.last, walk.step - idle // 2)  # a resumed walk goes on a while
    if walk.run(steps, idle, tenure, n7, int(rng.integers(1, 2**62))) < 0.0:
        return None
    best = walk.best_routes()
    if resume:
        ctx.cache["shop_tabu"] = None if walk.step - walk.found >= stale else walk
    st, mk2, c2 = ctx.evaluate(best)
    if st != OK or ctx.score(mk2, c2) >= start_score - 1e-12:
        return None
    ctx.cache["shop_tabu_out"] = best
    return best
