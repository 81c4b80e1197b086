"""A granular local search on precedence-free routes, every move scored in O(1).

The moves of HGS's local search (Vidal 2022) between an action u and each v of its near
neighbours: u, or u and the action after it (either way round), moved after or before v;
u, or u and the action after it, swapped with v or with v and the action after it; and
2-opt* (u's route goes on with what follows v, v's with what follows u, or the heads
crossed the other way); on one route, u moved next to v, swapped with it, or the stretch
between them reversed (2-opt); u moved to an idle robot; and after each pass over the
actions, SWAP* between the route pairs that near neighbours link (``swap_star``).
Inter-route moves join stored prefixes and suffixes (``segments``) in O(1); moves inside
one route and SWAP*'s best exchange are scored by folding the new routes in O(their
length). The first move that lowers the score (``w_mk`` makespan + ``w_c`` cost, every
robot within its payload, limit and abilities) is taken, and the search goes on until no
move of any action improves, or ``max_moves``.

It never sees a plan the builder would refuse that it would take: the caller evaluates the
result with the schedule builder, which has the last word (``tests/unit/test_segments.py``
and ``test_route_moves.py`` hold the O(1) values equal to the builder's).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .segments import (
    _others_end,
    build_route,
    close,
    eval_seq,
    extend,
    join,
    latest3,
    others_top,
    pre_at,
    single,
    suf_at,
)
from .swap_star import swap_star_pass


@njit(cache=True, inline="always")
def _value2(r1, p1, r2, p2, rend, top, rcost, w_mk, w_c, RA):  # type: ignore[no-untyped-def]
    """Change of the score when robots r1 and r2 end as prefixes p1 and p2 (inf if either
    is infeasible)."""
    f1, c1, ok1 = close(p1, r1, RA)
    if not ok1:
        return math.inf
    f2, c2, ok2 = close(p2, r2, RA)
    if not ok2:
        return math.inf
    d = w_c * (c1 + c2 - rcost[r1] - rcost[r2])
    if w_mk > 0:
        mk0 = others_top(rend, top, -1, -1)
        d += w_mk * (max(others_top(rend, top, r1, r2), f1, f2) - mk0)
    return d


@njit(cache=True, inline="always")
def _cat(pre, ploc, suf, sfirst, slast, r, k0, mid, rs, ks, RA):  # type: ignore[no-untyped-def]
    """Robot r's first k0 actions, then action ``mid`` (if >= 0), then robot rs's actions
    from ks on: the prefix of the whole route, in O(1)."""
    p = pre_at(pre, ploc, r, k0)
    if mid >= 0:
        p = extend(p, single(mid, RA), r, RA)
    s = suf_at(suf, sfirst, slast, rs, ks)
    if s[0] >= 0:
        p = extend(p, s, r, RA)
    return p


@njit(cache=True, inline="always")
def _tails_able(seq, lens, r_from, k, r_to, cap, all_cap):  # type: ignore[no-untyped-def]
    if all_cap:
        return True
    for i in range(k, lens[r_from]):
        if not cap[seq[r_from, i], r_to]:
            return False
    return True


@njit(cache=True, inline="always")
def _cat_seg(pre, ploc, suf, sfirst, slast, r, k0, mid, rs, ks, RA):  # type: ignore[no-untyped-def]
    """Robot r's first k0 actions, then the segment ``mid``, then robot rs's actions from ks
    on: the prefix of the whole route, in O(1)."""
    p = extend(pre_at(pre, ploc, r, k0), mid, r, RA)
    s = suf_at(suf, sfirst, slast, rs, ks)
    if s[0] >= 0:
        p = extend(p, s, r, RA)
    return p


#: the inter-route moves of u (robot r1, position i; x the action after it) next to v
#: (robot r2, position j; y the action after it), HGS's numbering in brackets: 1 u after v
#: (M1), 2 u before v, 3 u and v swapped (M4), 4 2-opt* (u's head with v's tail, M9), 5 the
#: heads crossed (M8), 6 (u, x) after v (M2), 7 (x, u) after v (M3), 8 (u, x) and v swapped
#: (M5), 9 (u, x) and (v, y) swapped (M6)
N_INTER = 9


@njit(cache=True)
def _inter_value(kind, u, v, seq, lens, rob, pos, pre, ploc, suf, sfirst, slast,  # type: ignore[no-untyped-def]
                 rend, top, rcost, w_mk, w_c, RA, all_cap):
    """The change of the score by inter-route move ``kind`` (see ``N_INTER``) of u next to
    v, in O(1); inf where it does not apply (an action on a robot unable, no x or y) or
    leaves a robot infeasible."""
    cap = RA[15]
    r1, i = rob[u], pos[u]
    r2, j = rob[v], pos[v]
    if kind <= 3:
        if not cap[u, r2]:
            return math.inf
        if kind == 3:
            if not cap[v, r1]:
                return math.inf
            p1 = _cat(pre, ploc, suf, sfirst, slast, r1, i, v, r1, i + 1, RA)
            p2 = _cat(pre, ploc, suf, sfirst, slast, r2, j, u, r2, j + 1, RA)
        else:
            p1 = _cat(pre, ploc, suf, sfirst, slast, r1, i, -1, r1, i + 1, RA)
            k = j + 1 if kind == 1 else j
            p2 = _cat(pre, ploc, suf, sfirst, slast, r2, k, u, r2, k, RA)
        return _value2(r1, p1, r2, p2, rend, top, rcost, w_mk, w_c, RA)
    if kind <= 5:
        c1 = i + 1 if kind == 4 else i
        c2 = j + 1 if kind == 4 else j
        if not (_tails_able(seq, lens, r2, c2, r1, cap, all_cap)
                and _tails_able(seq, lens, r1, c1, r2, cap, all_cap)):
            return math.inf
        return _value2(r1, _cat(pre, ploc, suf, sfirst, slast, r1, c1, -1, r2, c2, RA), r2,
                       _cat(pre, ploc, suf, sfirst, slast, r2, c2, -1, r1, c1, RA),
                       rend, top, rcost, w_mk, w_c, RA)
    if i + 1 >= lens[r1]:
        return math.inf
    x = seq[r1, i + 1]
    if not (cap[u, r2] and cap[x, r2]):
        return math.inf
    ux = join(single(u, RA), single(x, RA), RA)
    if kind <= 7:
        mid = ux if kind == 6 else join(single(x, RA), single(u, RA), RA)
        p1 = _cat(pre, ploc, suf, sfirst, slast, r1, i, -1, r1, i + 2, RA)
        p2 = _cat_seg(pre, ploc, suf, sfirst, slast, r2, j + 1, mid, r2, j + 1, RA)
        return _value2(r1, p1, r2, p2, rend, top, rcost, w_mk, w_c, RA)
    if not cap[v, r1]:
        return math.inf
    if kind == 8:
        p1 = _cat(pre, ploc, suf, sfirst, slast, r1, i, v, r1, i + 2, RA)
        p2 = _cat_seg(pre, ploc, suf, sfirst, slast, r2, j, ux, r2, j + 1, RA)
        return _value2(r1, p1, r2, p2, rend, top, rcost, w_mk, w_c, RA)
    if j + 1 >= lens[r2]:
        return math.inf
    y = seq[r2, j + 1]
    if not cap[y, r1]:
        return math.inf
    vy = join(single(v, RA), single(y, RA), RA)
    p1 = _cat_seg(pre, ploc, suf, sfirst, slast, r1, i, vy, r1, i + 2, RA)
    p2 = _cat_seg(pre, ploc, suf, sfirst, slast, r2, j, ux, r2, j + 2, RA)
    return _value2(r1, p1, r2, p2, rend, top, rcost, w_mk, w_c, RA)


@njit(cache=True)
def _inter(u, v, seq, lens, rob, pos, pre, ploc, suf, sfirst, slast, rend, top, rcost,  # type: ignore[no-untyped-def]
           w_mk, w_c, eps, RA, all_cap):
    """The best-scoring inter-route move of u next to v that improves: (kind, delta); kind
    0 none, else as ``N_INTER``."""
    best = -eps
    kind = 0
    for k in range(1, N_INTER + 1):
        d = _inter_value(k, u, v, seq, lens, rob, pos, pre, ploc, suf, sfirst, slast, rend,
                         top, rcost, w_mk, w_c, RA, all_cap)
        if d < best:
            best, kind = d, k
    return kind, best


@njit(cache=True)
def _apply_inter(kind, u, v, seq, lens, rob, pos, buf1, buf2):  # type: ignore[no-untyped-def]
    """Write the routes of the move into buf1 (u's robot) and buf2 (v's): their lengths."""
    r1, i = rob[u], pos[u]
    r2, j = rob[v], pos[v]
    n1 = 0
    n2 = 0
    if kind <= 3 or kind >= 6:
        # what leaves r1 (u, or u and x) and what enters it (nothing, v, or v and y)
        out1 = 1 if kind <= 3 else 2
        in1 = 1 if kind == 3 or kind == 8 else (2 if kind == 9 else 0)
        out2 = 1 if kind == 3 or kind == 8 else (2 if kind == 9 else 0)
        for k in range(lens[r1]):
            if k == i:
                for e in range(in1):
                    buf1[n1] = seq[r2, j + e]
                    n1 += 1
            if i <= k < i + out1:
                continue
            buf1[n1] = seq[r1, k]
            n1 += 1
        # where the moved block goes in r2: after v (kinds 1, 6, 7), before it (2), in
        # place of what leaves r2 (3, 8, 9)
        at = j if kind == 2 or out2 > 0 else j + 1
        for k in range(lens[r2] + 1):
            if k == at:
                if kind == 7:
                    buf2[n2] = seq[r1, i + 1]
                    buf2[n2 + 1] = u
                    n2 += 2
                else:
                    for e in range(out1):
                        buf2[n2] = seq[r1, i + e]
                        n2 += 1
            if k < lens[r2] and not (j <= k < j + out2):
                buf2[n2] = seq[r2, k]
                n2 += 1
    else:
        c1 = i + 1 if kind == 4 else i
        c2 = j + 1 if kind == 4 else j
        for k in range(c1):
            buf1[n1] = seq[r1, k]
            n1 += 1
        for k in range(c2, lens[r2]):
            buf1[n1] = seq[r2, k]
            n1 += 1
        for k in range(c2):
            buf2[n2] = seq[r2, k]
            n2 += 1
        for k in range(c1, lens[r1]):
            buf2[n2] = seq[r1, k]
            n2 += 1
    return n1, n2


@njit(cache=True)
def _intra(u, v, seq, lens, rob, pos, rend, rcost, w_mk, w_c, eps, RA, buf, best_buf):  # type: ignore[no-untyped-def]
    """The best improving move of u next to v on their one route (u after v, u before v,
    swap, the stretch between reversed), each folded in O(length): (found, delta, length);
    the route is left in best_buf."""
    r = rob[u]
    i, j = pos[u], pos[v]
    n = lens[r]
    best = -eps
    found = False
    for kind in range(4):
        m = 0
        if kind <= 1:  # u after / before v
            for k in range(n):
                if k == i:
                    continue
                if kind == 1 and k == j:
                    buf[m] = u
                    m += 1
                buf[m] = seq[r, k]
                m += 1
                if kind == 0 and k == j:
                    buf[m] = u
                    m += 1
        else:
            for k in range(n):
                buf[k] = seq[r, k]
            m = n
            if kind == 2:
                buf[i], buf[j] = seq[r, j], seq[r, i]
            else:  # 2-opt: reverse from after the first of the two to the second
                a, b = (i + 1, j) if i < j else (j + 1, i)
                while a < b:
                    buf[a], buf[b] = buf[b], buf[a]
                    a += 1
                    b -= 1
        f, c, ok = eval_seq(r, buf, m, RA)
        if not ok:
            continue
        d = w_c * (c - rcost[r])
        if w_mk > 0:
            d += w_mk * (max(_others_end(rend, r, r), f) - max(_others_end(rend, -1, -1), 0.0))
        if d < best:
            best = d
            found = True
            for k in range(m):
                best_buf[k] = buf[k]
    return found, best, n


@njit(cache=True)
def _write(r, buf, n, seq, lens, rob, pos):  # type: ignore[no-untyped-def]
    for k in range(n):
        seq[r, k] = buf[k]
        rob[buf[k]] = r
        pos[buf[k]] = k
    lens[r] = n


@njit(cache=True)
def _to_idle(u, seq, lens, rob, pos, pre, ploc, suf, sfirst, slast, rend, top, rcost,  # type: ignore[no-untyped-def]
             w_mk, w_c, eps, RA):
    """The idle robot u is best moved to, if that improves: (robot or -1, delta)."""
    cap = RA[15]
    r1, i = rob[u], pos[u]
    p1 = _cat(pre, ploc, suf, sfirst, slast, r1, i, -1, r1, i + 1, RA)
    best = -eps
    to = -1
    for r2 in range(lens.shape[0]):
        if lens[r2] != 0 or r2 == r1 or not cap[u, r2]:
            continue
        d = _value2(r1, p1, r2, extend(pre_at(pre, ploc, r2, 0), single(u, RA), r2, RA),
                    rend, top, rcost, w_mk, w_c, RA)
        if d < best:
            best, to = d, r2
    return to, best


@njit(cache=True)
def _retop(rend, top, top_end):  # type: ignore[no-untyped-def]
    """``latest3`` again, their return times into ``top_end``; True if the three latest
    returns (robots or times) changed."""
    t0, t1, t2 = top[0], top[1], top[2]
    latest3(rend, top)
    same = top[0] == t0 and top[1] == t1 and top[2] == t2
    for e in range(3):
        x = rend[top[e]] if top[e] >= 0 else 0.0
        if x != top_end[e]:
            same = False
        top_end[e] = x
    return not same


@njit(cache=True)
def _touch(stale, r):  # type: ignore[no-untyped-def]
    """Robot r's route changed: every pair with it is to be screened again by SWAP*."""
    stale[r, :] = True
    stale[:, r] = True


@njit(cache=True)
def _linked(nb, rob, n_r):  # type: ignore[no-untyped-def]
    """Route pairs some action of one has a near neighbour on the other (SWAP*'s pairs)."""
    adj = np.zeros((n_r, n_r), np.bool_)
    for u in range(nb.shape[0]):
        if rob[u] < 0:
            continue
        for e in range(nb.shape[1]):
            v = nb[u, e]
            if v >= 0 and rob[v] >= 0 and rob[v] != rob[u]:
                adj[rob[u], rob[v]] = True
                adj[rob[v], rob[u]] = True
    return adj


def route_search_kernel(seq, lens, order, nb, RA, w_mk, w_c, max_moves,  # type: ignore[no-untyped-def]
                        swap_star=True, skip_unchanged=True, fresh=None, rend0=None,
                        idle_same=False, rend_out=None, eps=0.0, eps_out=None):
    """The local search on routes ``seq[r, :lens[r]]`` (changed in place; each row long
    enough for every action): actions tried in ``order``, each against its neighbours
    ``nb[u]`` (-1: none); after each pass over the actions, SWAP* (``swap_star``) over the
    route pairs linked by near neighbours and changed since they were last screened.
    Returns (moves taken, moves scored).

    After the first pass, u's moves with v are scored again only if u's or v's route (for
    the move to an idle robot: u's route, or which robots are idle) changed since u was last
    tried (HGS's ``whenLastModified``, ``skip_unchanged``), so that they would not improve
    now either and the search takes the same moves as without the rule. With ``w_mk`` > 0
    the three latest returns count too (all that the makespan part of a value reads of the
    other robots).

    The warm start: given ``fresh`` (per robot, its route differs from a local optimum's,
    one this search ended at), ``rend0`` (that optimum's return times) and ``idle_same``
    (its idle robots are these routes' idle robots), the first pass too scores only the
    pairs with a fresh route (all, if the three latest returns differ from the optimum's;
    the moves to an idle robot of every action, if the idle robots differ): the same rule,
    as if this search had gone on from the one that ended there; SWAP* screens only the
    pairs with a fresh route. ``rend_out`` (if given) gets the return times of the routes it
    ends at.

    A move is taken if it lowers the score by more than ``eps`` (if > 0; else 1e-9 of the
    score it starts from); ``eps_out`` (if given) gets the one used. A warm start is exact
    with the eps of the search that ended at the optimum it starts from: a pair that did
    not improve by more than that eps there does not now."""
    n_r = seq.shape[0]
    if fresh is None:
        fresh, rend0, idle_same = np.ones(n_r, np.bool_), np.zeros(n_r), False
    if rend_out is None:
        rend_out = np.zeros(n_r)
    moves, scored, used = _route_search(seq, lens, order, nb, RA, w_mk, w_c, max_moves,
                                        bool(swap_star), bool(skip_unchanged),
                                        np.asarray(fresh, np.bool_),
                                        np.asarray(rend0, np.float64), bool(idle_same),
                                        rend_out, float(eps))
    if eps_out is not None:
        eps_out[0] = used
    return moves, scored


@njit(cache=True)
def _route_search(seq, lens, order, nb, RA, w_mk, w_c, max_moves,  # type: ignore[no-untyped-def]
                  swap_star, skip_unchanged, fresh, rend0, idle_same, rend_out, eps):
    """``route_search_kernel``'s search (see there)."""
    n_r = seq.shape[0]
    m = seq.shape[1]
    n_a = RA[8].shape[0]
    cap = RA[15]
    all_cap = True
    for a in range(n_a):
        for r in range(n_r):
            if not cap[a, r]:
                all_cap = False
    rob = np.full(n_a, -1, np.int64)
    pos = np.zeros(n_a, np.int64)
    pre = np.zeros((n_r, m + 1, 6))
    ploc = np.zeros((n_r, m + 1), np.int64)
    suf = np.zeros((n_r, m + 1, 7))
    sfirst = np.zeros((n_r, m + 1), np.int64)
    slast = np.zeros((n_r, m + 1), np.int64)
    rend = np.zeros(n_r)
    rcost = np.zeros(n_r)
    buf1 = np.zeros(m, np.int32)
    buf2 = np.zeros(m, np.int32)
    total = 0.0
    for r in range(n_r):
        for k in range(lens[r]):
            rob[seq[r, k]] = r
            pos[seq[r, k]] = k
        rend[r], rcost[r], _ = build_route(r, seq, lens, pre, ploc, suf, sfirst, slast, RA)
        total += rcost[r]
    top = np.full(3, -1, np.int64)
    latest3(rend, top)
    if not eps > 0:
        eps = 1e-9 * (w_c * total + w_mk * max(_others_end(rend, -1, -1), 0.0)) + 1e-12
    # when (in moves taken) each route, the three latest returns and the idle robots last
    # changed, and when each action's moves were last tried: -1 at the optimum the warm
    # start is from (a cold start: every route fresh)
    stale = np.zeros((n_r, n_r), np.bool_)
    changed = np.full(n_r, -1, np.int64)
    idle_changed = -1
    if not idle_same:
        idle_changed = 0
    for r in range(n_r):
        if fresh[r]:
            changed[r] = 0
            _touch(stale, r)
    top_end = np.zeros(3)
    _retop(rend, top, top_end)
    top0 = np.full(3, -1, np.int64)
    top0_end = np.zeros(3)
    _retop(rend0, top0, top0_end)
    top_changed = -1
    for e in range(3):
        if top0[e] != top[e] or top0_end[e] != top_end[e]:
            top_changed = 0
    tried = np.full(n_a, -1, np.int64)
    moves = 0
    scored = 0
    improved = True
    while improved and moves < max_moves:
        improved = False
        for u in order:
            if rob[u] < 0 or moves >= max_moves:
                continue
            since = tried[u]
            tried[u] = moves
            retry = not skip_unchanged or (w_mk > 0 and top_changed > since)
            for e in range(nb.shape[1]):
                v = nb[u, e]
                if v < 0 or rob[v] < 0:
                    continue
                r1, r2 = rob[u], rob[v]
                if not retry and max(changed[r1], changed[r2]) <= since:
                    continue
                if r1 == r2:
                    found, d, _ = _intra(u, v, seq, lens, rob, pos, rend, rcost, w_mk, w_c,
                                         eps, RA, buf1, buf2)
                    scored += 4
                    if not found:
                        continue
                    _write(r1, buf2, lens[r1], seq, lens, rob, pos)
                else:
                    kind, d = _inter(u, v, seq, lens, rob, pos, pre, ploc, suf, sfirst, slast,
                                     rend, top, rcost, w_mk, w_c, eps, RA, all_cap)
                    scored += N_INTER
                    if kind == 0:
                        continue
                    n1, n2 = _apply_inter(kind, u, v, seq, lens, rob, pos, buf1, buf2)
                    _write(r1, buf1, n1, seq, lens, rob, pos)
                    _write(r2, buf2, n2, seq, lens, rob, pos)
                    rend[r2], rcost[r2], _ = build_route(r2, seq, lens, pre, ploc, suf, sfirst,
                                                         slast, RA)
                rend[r1], rcost[r1], _ = build_route(r1, seq, lens, pre, ploc, suf, sfirst,
                                                     slast, RA)
                _touch(stale, r1)
                _touch(stale, r2)
                moves += 1
                if _retop(rend, top, top_end):
                    top_changed = moves
                if lens[r1] == 0 or lens[r2] == 0:  # a route emptied
                    idle_changed = moves
                changed[r1] = moves
                changed[r2] = moves
                improved = True
                break
            if (rob[u] >= 0 and moves < max_moves
                    and (retry or max(changed[rob[u]], idle_changed) > since)):
                to, d = _to_idle(u, seq, lens, rob, pos, pre, ploc, suf, sfirst, slast, rend,
                                 top, rcost, w_mk, w_c, eps, RA)
                scored += 1
                if to >= 0:
                    r1 = rob[u]
                    n1 = 0
                    for k in range(lens[r1]):
                        if seq[r1, k] != u:
                            buf1[n1] = seq[r1, k]
                            n1 += 1
                    _write(r1, buf1, n1, seq, lens, rob, pos)
                    buf2[0] = u
                    _write(to, buf2, 1, seq, lens, rob, pos)
                    moves += 1
                    for r in (r1, to):
                        rend[r], rcost[r], _ = build_route(r, seq, lens, pre, ploc, suf,
                                                           sfirst, slast, RA)
                        _touch(stale, r)
                        changed[r] = moves
                    if _retop(rend, top, top_end):
                        top_changed = moves
                    idle_changed = moves
                    improved = True
        if not swap_star:
            continue
        adj = _linked(nb, rob, n_r)
        while moves < max_moves:
            r1, r2, n1, n2, screened = swap_star_pass(seq, lens, adj, stale, rend, rcost, w_mk,
                                                      w_c, eps, RA, buf1, buf2)
            scored += screened
            if r1 < 0:
                break
            _write(r1, buf1, n1, seq, lens, rob, pos)
            _write(r2, buf2, n2, seq, lens, rob, pos)
            moves += 1
            for r in (r1, r2):
                rend[r], rcost[r], _ = build_route(r, seq, lens, pre, ploc, suf, sfirst,
                                                   slast, RA)
                _touch(stale, r)
                changed[r] = moves
            if _retop(rend, top, top_end):
                top_changed = moves
            improved = True
    for r in range(n_r):
        rend_out[r] = rend[r]
    return moves, scored, eps
