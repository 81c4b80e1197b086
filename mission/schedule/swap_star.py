"""SWAP* between two routes, screened in O(1) a pair (Vidal 2022, HGS-CVRP).

An action u of robot r1 and an action v of robot r2 change robots, each going to its best
place in the other's route rather than to the other's place. As in HGS, a route pair is
screened on travel alone: for every action of one route, the three cheapest places to insert
it in the other are found once (O(n1 n2)); an exchange (u, v) then costs, in O(1), what u's
and v's removal saves and their insertion adds, u going either to v's place or to the
cheapest of its three places not next to v. The best exchange of the pair so screened is
then scored exactly (both new routes folded, release dates, payloads, working-time limits
and the makespan included) and taken only if the exact score falls.

Travel is the only part of the score a swap between robots changes where the fleet does each
action alike (``segments``: same duration and cost on every able robot), but for the time
a route takes: the exact score is what decides. ``tests/unit/test_swap_star.py`` holds the
screen's best exchange equal to a brute force over every exchange and place (by travel, the
routes folded by ``segments``, themselves held equal to the builder's).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .kernels import _travel
from .segments import _others_end, eval_seq


@njit(cache=True, inline="always")
def _tau(a, b, RA):  # type: ignore[no-untyped-def]
    """Travel seconds from place a to place b (b < 0: no place, nothing to travel)."""
    if a < 0 or b < 0:
        return 0.0
    return _travel(0, a, b, RA[2], RA[3], RA[4])


@njit(cache=True, inline="always")
def _before(seq, r, k, RA):  # type: ignore[no-untyped-def]
    """The place robot r is at before its k-th action (its start for k = 0)."""
    return RA[6][r] if k == 0 else RA[1][seq[r, k - 1]]


@njit(cache=True, inline="always")
def _after(seq, lens, r, k, RA):  # type: ignore[no-untyped-def]
    """The place robot r goes to after its (k - 1)-th action: its k-th action's, or its end
    (-1 if it has none)."""
    return RA[7][r] if k >= lens[r] else RA[0][seq[r, k]]


@njit(cache=True)
def _top3(x, r, skip, seq, lens, RA, cost, gap):  # type: ignore[no-untyped-def]
    """The three cheapest gaps (by added travel) to insert action x into robot r's route,
    gap k being before its k-th action; position ``skip`` of r (x's own, if x is on r) is
    left out. ``cost`` / ``gap`` (length 3) are filled, unused entries inf / -1."""
    at, to = RA[0], RA[1]
    for e in range(3):
        cost[e] = math.inf
        gap[e] = -1
    n = lens[r]
    for k in range(n + 1):
        if skip >= 0 and (k == skip or k == skip + 1):
            continue
        a = _before(seq, r, k, RA)
        b = _after(seq, lens, r, k, RA)
        c = _tau(a, at[x], RA) + _tau(to[x], b, RA) - _tau(a, b, RA)
        if c < cost[2]:
            if c < cost[1]:
                cost[2], gap[2] = cost[1], gap[1]
                if c < cost[0]:
                    cost[1], gap[1] = cost[0], gap[0]
                    cost[0], gap[0] = c, k
                else:
                    cost[1], gap[1] = c, k
            else:
                cost[2], gap[2] = c, k


@njit(cache=True)
def _removal(seq, lens, r, i, RA):  # type: ignore[no-untyped-def]
    """Travel saved by taking robot r's i-th action out of its route."""
    x = seq[r, i]
    a = _before(seq, r, i, RA)
    b = _after(seq, lens, r, i + 1, RA)
    return _tau(a, RA[0][x], RA) + _tau(RA[1][x], b, RA) - _tau(a, b, RA)


@njit(cache=True)
def _in_place(x, seq, lens, r, j, RA):  # type: ignore[no-untyped-def]
    """Added travel of action x put in place of robot r's j-th action (that one removed)."""
    a = _before(seq, r, j, RA)
    b = _after(seq, lens, r, j + 1, RA)
    return _tau(a, RA[0][x], RA) + _tau(RA[1][x], b, RA) - _tau(a, b, RA)


@njit(cache=True)
def _into(x, j, c3, g3, seq, lens, r, RA):  # type: ignore[no-untyped-def]
    """x's cheapest insertion into robot r's route with its j-th action removed: (added
    travel, gap; -1 for the removed action's place)."""
    best = _in_place(x, seq, lens, r, j, RA)
    g = -1
    for e in range(3):
        if g3[e] >= 0 and g3[e] != j and g3[e] != j + 1:
            if c3[e] < best:
                best, g = c3[e], g3[e]
            break
    return best, g


@njit(cache=True)
def screen_pair(r1, r2, seq, lens, RA):  # type: ignore[no-untyped-def]
    """The best SWAP* between robots r1 and r2 by travel: (travel change, i, j, g1, g2), u
    the i-th action of r1 going to r2's gap g2 (-1: v's place) and v the j-th of r2 to
    r1's gap g1; i = -1 if no exchange is possible (an empty route, or no able pair)."""
    cap = RA[15]
    n1, n2 = lens[r1], lens[r2]
    best = (math.inf, -1, -1, -1, -1)
    if n1 == 0 or n2 == 0:
        return best
    c12 = np.empty((n1, 3))
    g12 = np.empty((n1, 3), np.int64)
    c21 = np.empty((n2, 3))
    g21 = np.empty((n2, 3), np.int64)
    rem1 = np.empty(n1)
    rem2 = np.empty(n2)
    for i in range(n1):
        u = seq[r1, i]
        rem1[i] = _removal(seq, lens, r1, i, RA)
        if cap[u, r2]:
            _top3(u, r2, -1, seq, lens, RA, c12[i], g12[i])
    for j in range(n2):
        v = seq[r2, j]
        rem2[j] = _removal(seq, lens, r2, j, RA)
        if cap[v, r1]:
            _top3(v, r1, -1, seq, lens, RA, c21[j], g21[j])
    for i in range(n1):
        u = seq[r1, i]
        if not cap[u, r2]:
            continue
        for j in range(n2):
            v = seq[r2, j]
            if not cap[v, r1]:
                continue
            cu, gu = _into(u, j, c12[i], g12[i], seq, lens, r2, RA)
            cv, gv = _into(v, i, c21[j], g21[j], seq, lens, r1, RA)
            d = cu + cv - rem1[i] - rem2[j]
            if d < best[0]:
                best = (d, i, j, gv, gu)
    return best


@njit(cache=True)
def swapped(seq, lens, r, i, x, g, buf):  # type: ignore[no-untyped-def]
    """Robot r's route without its i-th action and with x at gap g (-1: in its place),
    written to ``buf``; returns its length."""
    n = lens[r]
    m = 0
    for k in range(n + 1):
        if k == g:
            buf[m] = x
            m += 1
        if k < n:
            if k == i:
                if g < 0:
                    buf[m] = x
                    m += 1
                continue
            buf[m] = seq[r, k]
            m += 1
    return m


@njit(cache=True)
def swap_star_pass(seq, lens, adj, stale, rend, rcost, w_mk, w_c, eps, RA, buf1, buf2):  # type: ignore[no-untyped-def]
    """One SWAP* for the first route pair (r1 < r2, ``adj``, and ``stale``: changed since it
    was last screened) whose best screened exchange lowers the exact score: (r1, r2, n1, n2,
    exchanges screened) with the new routes in buf1 / buf2, or r1 = -1 if none. A pair
    screened is marked not stale."""
    n_r = seq.shape[0]
    screened = 0
    mk0 = max(_others_end(rend, -1, -1), 0.0) if w_mk > 0 else 0.0
    for r1 in range(n_r):
        for r2 in range(r1 + 1, n_r):
            if not adj[r1, r2] or not stale[r1, r2]:
                continue
            stale[r1, r2] = False
            screened += lens[r1] * lens[r2]
            d, i, j, g1, g2 = screen_pair(r1, r2, seq, lens, RA)
            if i < 0 or not d < 0:
                continue
            u, v = seq[r1, i], seq[r2, j]
            n1 = swapped(seq, lens, r1, i, v, g1, buf1)
            n2 = swapped(seq, lens, r2, j, u, g2, buf2)
            f1, c1, ok1 = eval_seq(r1, buf1, n1, RA)
            if not ok1:
                continue
            f2, c2, ok2 = eval_seq(r2, buf2, n2, RA)
            if not ok2:
                continue
            delta = w_c * (c1 + c2 - rcost[r1] - rcost[r2])
            if w_mk > 0:
                delta += w_mk * (max(_others_end(rend, r1, r2), f1, f2) - mk0)
            if delta < -eps:
                return r1, r2, n1, n2, screened
    return -1, -1, 0, 0, screened
