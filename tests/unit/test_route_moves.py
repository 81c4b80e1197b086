"""The local search's inter-route moves (``mission.schedule.route_ls``) and SWAP*
(``mission.schedule.swap_star``) against the schedule builder and brute force.

On the random precedence-free missions of ``test_segments`` (a fleet that does each action
alike): every inter-route move's O(1) value equals the change of the builder's score for the
plan the move writes (or both say infeasible); the SWAP* screen's best exchange between two
routes, found from three cheapest places per action, is the best of every exchange and every
pair of places by travel, and the move it names changes the travel by what it says (the
routes folded by ``segments``, themselves held equal to the builder's); and the local search
ends where no screened exchange lowers the builder's score.
"""

from __future__ import annotations

import itertools
from typing import Any

import numpy as np
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from test_segments import SETTINGS, problem_of, random_routes

from agents.search.routing import _as_arrays as _as_seq
from mission.schedule import OK, Evaluator
from mission.schedule.route_ls import N_INTER, _apply_inter, _inter_value
from mission.schedule.segments import build_route, eval_seq, latest3, routing_arrays
from mission.schedule.swap_star import screen_pair, swapped


def _cost(r, route, RA):
    f, c, ok = eval_seq(r, np.asarray(route, np.int32), len(route), RA)
    return c


@given(data=st.data())
@SETTINGS
def test_each_inter_route_move_in_o1_equals_the_builder(data: st.DataObject) -> None:
    p = problem_of(data)
    assume(p.n_robots >= 2)
    ev = Evaluator(p)
    RA = routing_arrays(p, ev.arrays)
    assert RA is not None
    routes = random_routes(data, p)
    st0, mk0, c0 = ev.evaluate(routes)
    assume(st0 == OK)
    seq, lens = _as_seq(routes, p.n_actions)
    n_r, m = p.n_robots, p.n_actions + 2
    pre, ploc = np.zeros((n_r, m, 6)), np.zeros((n_r, m), np.int64)
    suf = np.zeros((n_r, m, 7))
    sfirst, slast = np.zeros((n_r, m), np.int64), np.zeros((n_r, m), np.int64)
    rend, rcost = np.zeros(n_r), np.zeros(n_r)
    rob, pos = np.full(p.n_actions, -1, np.int64), np.zeros(p.n_actions, np.int64)
    for r, route in enumerate(routes):
        rend[r], rcost[r], _ = build_route(r, seq, lens, pre, ploc, suf, sfirst, slast, RA)
        for k, a in enumerate(route):
            rob[a], pos[a] = r, k
    pairs = [(u, v) for u in range(p.n_actions) for v in range(p.n_actions)
             if rob[u] != rob[v]]
    assume(pairs)
    u, v = data.draw(st.sampled_from(pairs))
    all_cap = bool(p.capable.all())
    w_mk, w_c = ev.weights
    base = ev.score(mk0, c0)
    top = np.full(3, -1, np.int64)
    latest3(rend, top)
    for kind in range(1, N_INTER + 1):
        d = _inter_value(kind, u, v, seq, lens, rob, pos, pre, ploc, suf, sfirst, slast,
                         rend, top, rcost, w_mk, w_c, RA, all_cap)
        r1, r2 = int(rob[u]), int(rob[v])
        x = routes[r1][pos[u] + 1] if pos[u] + 1 < len(routes[r1]) else None
        y = routes[r2][pos[v] + 1] if pos[v] + 1 < len(routes[r2]) else None
        if kind >= 6 and x is None or kind == 9 and y is None:
            assert d == np.inf, kind
            continue
        buf1 = np.zeros(m, np.int32)
        buf2 = np.zeros(m, np.int32)
        n1, n2 = _apply_inter(kind, u, v, seq, lens, rob, pos, buf1, buf2)
        plan = [list(r) for r in routes]
        plan[r1], plan[r2] = [int(a) for a in buf1[:n1]], [int(a) for a in buf2[:n2]]
        assert sorted(a for r in plan for a in r) == sorted(a for r in routes for a in r)
        able = all(p.capable[a, r] for r, route in enumerate(plan) for a in route)
        st1, mk1, c1 = ev.evaluate(plan)
        if not able or st1 != OK:
            assert d == np.inf, (kind, st1, able)
            continue
        want = ev.score(mk1, c1) - base
        assert abs(d - want) <= 1e-9 * max(1.0, abs(base)), (kind, d, want)


@given(data=st.data())
@SETTINGS
def test_the_screen_finds_the_best_exchange_by_travel(data: st.DataObject) -> None:
    p = problem_of(data)
    assume(p.n_robots >= 2)
    ev = Evaluator(p)
    RA = routing_arrays(p, ev.arrays)
    assert RA is not None
    power = float(ev.arrays.power[0])
    assume(power > 0)
    routes = random_routes(data, p)
    r1, r2 = data.draw(st.permutations(range(p.n_robots)))[:2]
    a, b = routes[r1], routes[r2]
    base = _cost(r1, a, RA) + _cost(r2, b, RA)
    # brute force: u to every place of b without v, v to every place of a without u
    best = np.inf
    for i, j in itertools.product(range(len(a)), range(len(b))):
        u, v = a[i], b[j]
        if not (p.capable[u, r2] and p.capable[v, r1]):
            continue
        ra, rb = a[:i] + a[i + 1:], b[:j] + b[j + 1:]
        for ka, kb in itertools.product(range(len(ra) + 1), range(len(rb) + 1)):
            new = (_cost(r1, ra[:ka] + [v] + ra[ka:], RA)
                   + _cost(r2, rb[:kb] + [u] + rb[kb:], RA))
            best = min(best, (new - base) * 1000.0 / power)
    seq, lens = _as_seq(routes, p.n_actions)
    d, i, j, g1, g2 = screen_pair(r1, r2, seq, lens, RA)
    if not np.isfinite(best):
        assert i < 0
        return
    assert i >= 0
    assert abs(d - best) <= 1e-7 * max(1.0, abs(best))
    # the move it names changes the travel by what it says
    buf1 = np.zeros(p.n_actions + 1, np.int32)
    buf2 = np.zeros(p.n_actions + 1, np.int32)
    n1 = swapped(seq, lens, r1, i, b[j], g1, buf1)
    n2 = swapped(seq, lens, r2, j, a[i], g2, buf2)
    new_a, new_b = [int(x) for x in buf1[:n1]], [int(x) for x in buf2[:n2]]
    assert sorted(new_a + new_b) == sorted(a + b)
    assert a[i] in new_b and b[j] in new_a
    got = (_cost(r1, new_a, RA) + _cost(r2, new_b, RA) - base) * 1000.0 / power
    assert abs(got - d) <= 1e-7 * max(1.0, abs(d))


@given(data=st.data())
@SETTINGS
def test_the_local_search_ends_where_no_swap_star_improves(data: st.DataObject) -> None:
    """After the O(1) local search (SWAP* on), no route pair's screened best exchange
    lowers the builder's score (all actions are near neighbours on these small missions)."""
    from agents.search.operators import Context
    from agents.search.routing import descend

    p = problem_of(data)
    assume(p.n_robots >= 2)
    ctx = Context.build(p)
    routes = random_routes(data, p)
    st0, _, _ = ctx.evaluator.evaluate(routes)
    assume(st0 == OK)
    RA = routing_arrays(p, ctx.evaluator.arrays)
    out, _ = descend(routes, ctx, np.random.default_rng(data.draw(st.integers(0, 99))))
    out = [list(r) for r in out]
    st1, mk1, c1 = ctx.evaluator.evaluate(out)
    assert st1 == OK
    now = ctx.score(mk1, c1)
    seq, lens = _as_seq(out, p.n_actions)
    for r1, r2 in itertools.combinations(range(p.n_robots), 2):
        d, i, j, g1, g2 = screen_pair(r1, r2, seq, lens, RA)
        if i < 0 or not d < 0:
            continue
        buf1 = np.zeros(p.n_actions + 1, np.int32)
        buf2 = np.zeros(p.n_actions + 1, np.int32)
        n1 = swapped(seq, lens, r1, i, out[r2][j], g1, buf1)
        n2 = swapped(seq, lens, r2, j, out[r1][i], g2, buf2)
        plan = [list(r) for r in out]
        plan[r1], plan[r2] = [int(x) for x in buf1[:n1]], [int(x) for x in buf2[:n2]]
        st2, mk2, c2 = ctx.evaluator.evaluate(plan)
        if st2 == OK:
            after = ctx.score(mk2, c2)
            assert after >= now - 1e-9 * max(1.0, abs(now)), (r1, r2, now, after)


@given(ends=st.lists(st.floats(-5.0, 50.0), min_size=1, max_size=8), data=st.data())
@SETTINGS
def test_the_other_robots_latest_return_from_the_three_latest(ends, data) -> None:
    """``others_top`` (O(1) from ``latest3``) equals ``_others_end`` (over every robot)."""
    from mission.schedule.segments import _others_end, others_top

    rend = np.array(ends)
    top = np.full(3, -1, np.int64)
    latest3(rend, top)
    r1 = data.draw(st.integers(-1, len(ends) - 1))
    r2 = data.draw(st.integers(-1, len(ends) - 1))
    assert others_top(rend, top, r1, r2) == _others_end(rend, r1, r2)


def _search_case(data: st.DataObject) -> tuple[Any, ...]:
    """A random routing mission, its routing arrays, random routes, granular neighbours,
    the weights (travel alone, half the time: only the routes' own changes count) and
    whether SWAP* is on: (problem, evaluator, arrays, routes, neighbours, w_mk, w_c,
    swap)."""
    from agents.search.neighbours import neighbour_lists

    p = problem_of(data, robots_max=6, actions_max=40, places_max=30, span=99, weights=True)
    ev = Evaluator(p)
    RA = routing_arrays(p, ev.arrays)
    assert RA is not None
    routes = random_routes(data, p)
    nb = neighbour_lists(p, data.draw(st.integers(1, 6)))
    w_mk, w_c = ev.weights
    if data.draw(st.booleans()):
        w_mk = 0.0
    return p, ev, RA, routes, nb, w_mk, w_c, data.draw(st.booleans())


@given(data=st.data())
@settings(SETTINGS, max_examples=150)
def test_skipping_unchanged_pairs_takes_the_same_moves(data: st.DataObject) -> None:
    """The local search that scores u's moves with v again only when something they depend
    on changed (``skip_unchanged``) takes the same moves, to the same plan, as the one that
    scores every pair at every pass, and scores no more."""
    from mission.schedule.route_ls import route_search_kernel

    p, ev, RA, routes, nb, w_mk, w_c, swap = _search_case(data)
    order = np.asarray(data.draw(st.permutations([a for r in routes for a in r])), np.int64)
    out = []
    for skip in (False, True):
        seq, lens = _as_seq(routes, p.n_actions)
        moves, scored = route_search_kernel(seq, lens, order, nb, RA, w_mk, w_c, 10_000,
                                            swap, skip)
        out.append((seq, lens, moves, scored))
    (s0, l0, m0, c0), (s1, l1, m1, c1) = out
    assert m0 == m1 and np.array_equal(l0, l1) and np.array_equal(s0, s1)
    assert c1 <= c0


@given(data=st.data())
@settings(SETTINGS, max_examples=150)
def test_the_warm_start_from_a_local_optimum_takes_the_cold_starts_moves(
        data: st.DataObject) -> None:
    """From a local optimum the search ended at, with some routes changed (a few actions
    moved at random), the warm start (``fresh``: the changed routes) takes the same moves, to
    the same plan, as the cold start from the changed plan, and scores no more; from the
    optimum itself it scores nothing (both with the eps of the search that ended there).
    With the makespan weighted and SWAP* on, SWAP*'s exact check reads the other robots'
    returns, which a pair screened before does not see again (as in the cold search): there
    the plan it ends at is checked to be a local optimum of the node moves, and valid."""
    from mission.schedule.route_ls import route_search_kernel

    p, ev, RA, routes, nb, w_mk, w_c, swap = _search_case(data)
    placed = [a for r in routes for a in r]
    orders = [np.asarray(data.draw(st.permutations(placed)), np.int64) for _ in range(2)]
    eps = np.zeros(1)

    def search(plan, order, fresh=None, rend0=None, idle_same=False, swap=swap):
        seq, lens = _as_seq(plan, p.n_actions)
        rend = np.zeros(p.n_robots)
        moves, scored = route_search_kernel(seq, lens, order, nb, RA, w_mk, w_c, 10_000,
                                            swap, True, fresh, rend0, idle_same, rend,
                                            eps[0], eps)
        out = [[int(a) for a in seq[r, : lens[r]]] for r in range(p.n_robots)]
        return out, moves, scored, rend

    opt, _, _, rend0 = search(routes, orders[0])
    # from the optimum itself: nothing to score
    same = np.zeros(p.n_robots, np.bool_)
    assert search(opt, orders[1], same, rend0, True)[:3] == (opt, 0, 0)
    # a few actions moved to random places of robots able to do them
    plan = [list(r) for r in opt]
    for _ in range(data.draw(st.integers(1, 4))):
        a = data.draw(st.sampled_from(placed))
        for r in plan:
            if a in r:
                r.remove(a)
        r = data.draw(st.sampled_from([int(x) for x in p.capable_robots(a)]))
        plan[r].insert(data.draw(st.integers(0, len(plan[r]))), a)
    fresh = np.array([a != b for a, b in zip(plan, opt)], np.bool_)
    idle_same = all((len(a) == 0) == (len(b) == 0) for a, b in zip(plan, opt))
    cold = search(plan, orders[1])
    warm = search(plan, orders[1], fresh, rend0, idle_same)
    st0, _, _ = ev.evaluate(plan)
    st1, _, _ = ev.evaluate(warm[0])
    assert st1 == OK or st0 != OK
    if w_mk == 0.0 or not swap:
        assert warm[0] == cold[0] and warm[1] == cold[1]
        assert warm[2] <= cold[2]
    else:  # a local optimum of the node moves: the search without SWAP* takes none
        assert search(warm[0], orders[0], swap=False)[1] == 0
