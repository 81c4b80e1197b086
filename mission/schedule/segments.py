"""Route segments concatenated in O(1): the routing fast path.

Where a mission has no precedence and no location capacities, each robot's route is
scheduled on its own: an action starts when its robot has arrived (and not before its
release date) and the robot goes on from where it left it. A run of actions is then summed
up by a few numbers (Vidal et al. 2013's concatenation, HGS's): with ``t`` the robot's
arrival at the run's first place, the run ends at ``max(t + A, B)`` (A: its durations and
inner travel, B: what its release dates force), travels ``C`` seconds inside, costs ``K``
kJ besides travel, and changes the load by ``L`` (``Lmax`` / ``Lmin`` the extremes of the
running load from its start). Two runs joined by a trip of ``tau`` seconds are summed in
O(1), so a move that cuts routes into prefixes and suffixes and joins them again is scored
in O(1), without the schedule builder.

This needs a fleet that does each action alike: the same duration and cost on every robot
able to do it, one speed and one power (``routing_arrays`` returns None otherwise). Each
robot keeps its own start, end, availability, payload and working-time limit. The schedule
builder (``kernels.schedule_kernel``) stays the reference: ``tests/unit/test_segments.py``
holds these values equal to its own on random routes and missions, and every plan the fast
path produces is evaluated by the builder before it is believed.

Prefixes start at their robot's start (they never change robot in a move), suffixes carry
no depot (they may): ``pre[r, k]`` sums robot r's first k actions, ``suf[r, k]`` its actions
from k on.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np
from numba import njit

from .arrays import ProblemArrays
from .kernels import LIMIT_TOL, _travel

if TYPE_CHECKING:
    from mission.problem import Problem

# prefix fields (``pre[r, k, :]``): finish time, travel seconds, cost, load, max, min load
P_FIN, P_TR, P_K, P_L, P_MAX, P_MIN = range(6)
# suffix fields (``suf[r, k, :]``): A, B, inner travel, cost, load, max, min running load
S_A, S_B, S_C, S_K, S_L, S_MAX, S_MIN = range(7)


def routing_arrays(problem: Problem, arrays: ProblemArrays) -> tuple[Any, ...] | None:
    """The fast path's arrays of a problem (``RA``: a plain tuple the kernels unpack), or
    None where it does not apply: precedence, location capacities, or a fleet that does
    some action differently (duration or cost) or moves at different speeds or powers."""
    p = problem
    a = arrays
    if p.pred_idx.size or p.res_cap.size or p.n_robots == 0 or p.n_actions == 0:
        return None
    cap = p.capable
    dur = np.where(cap, a.dur, np.nan)
    cost = np.where(cap, a.cost, np.nan)
    with np.errstate(all="ignore"):
        d_hi, d_lo = np.nanmax(dur, axis=1), np.nanmin(dur, axis=1)
        c_hi, c_lo = np.nanmax(cost, axis=1), np.nanmin(cost, axis=1)
    able = cap.any(axis=1)
    if not (np.array_equal(d_hi[able], d_lo[able]) and np.array_equal(c_hi[able], c_lo[able])):
        return None
    if np.unique(a.speed).size != 1 or np.unique(a.power).size != 1:
        return None
    dref = np.where(able, d_hi, 0.0)
    cref = np.where(able, c_hi, 0.0)
    return (a.at, a.to, a.loc_xy, a.dist, a.speed, a.power, a.start_loc, a.end_loc,
            np.ascontiguousarray(dref, np.float64), np.ascontiguousarray(cref, np.float64),
            a.earliest, a.load, a.payload, a.available, a.max_busy,
            np.ascontiguousarray(cap, np.bool_))


@njit(cache=True, inline="always")
def single(x, RA):  # type: ignore[no-untyped-def]
    """The segment of action x alone: (first place, last place, A, B, C, K, L, Lmax, Lmin)."""
    at, to, dref, cref, earliest, load = RA[0], RA[1], RA[8], RA[9], RA[10], RA[11]
    d = dref[x]
    ld = load[x]
    return at[x], to[x], d, earliest[x] + d, 0.0, cref[x], ld, ld, ld


@njit(cache=True, inline="always")
def join(s1, s2, RA):  # type: ignore[no-untyped-def]
    """Segment s1 followed by s2 (both non-empty), joined by the trip between them."""
    tau = _travel(0, s1[1], s2[0], RA[2], RA[3], RA[4])
    a = s1[2] + tau + s2[2]
    b = max(s1[3] + tau + s2[2], s2[3])
    return (s1[0], s2[1], a, b, s1[4] + tau + s2[4], s1[5] + s2[5], s1[6] + s2[6],
            max(s1[7], s1[6] + s2[7]), min(s1[8], s1[6] + s2[8]))


@njit(cache=True, inline="always")
def empty_prefix(r, RA):  # type: ignore[no-untyped-def]
    """Robot r before its first action: (place, finish, travel, cost, load, max, min)."""
    return RA[6][r], RA[13][r], 0.0, 0.0, 0.0, 0.0, 0.0


@njit(cache=True, inline="always")
def extend(p, s, r, RA):  # type: ignore[no-untyped-def]
    """Prefix p of robot r followed by the non-empty segment s."""
    tau = _travel(r, p[0], s[0], RA[2], RA[3], RA[4])
    fin = max(p[1] + tau + s[2], s[3])
    return (s[1], fin, p[2] + tau + s[4], p[3] + s[5], p[4] + s[6],
            max(p[5], p[4] + s[7]), min(p[6], p[4] + s[8]))


@njit(cache=True, inline="always")
def close(p, r, RA):  # type: ignore[no-untyped-def]
    """Robot r's whole route from its prefix p: (return time, cost, feasible)."""
    end_loc = RA[7]
    fin = p[1]
    tr = p[2]
    if end_loc[r] >= 0:
        t = _travel(r, p[0], end_loc[r], RA[2], RA[3], RA[4])
        fin += t
        tr += t
    cost = p[3] + tr * RA[5][r] / 1000.0
    ok = (fin < math.inf and p[5] <= RA[12][r] + 1e-9 and p[6] >= -1e-9
          and not fin - RA[13][r] > RA[14][r] + LIMIT_TOL)
    return fin, cost, ok


@njit(cache=True, inline="always")
def pre_at(pre, ploc, r, k):  # type: ignore[no-untyped-def]
    """The stored prefix of robot r's first k actions, as a tuple."""
    return (ploc[r, k], pre[r, k, 0], pre[r, k, 1], pre[r, k, 2], pre[r, k, 3],
            pre[r, k, 4], pre[r, k, 5])


@njit(cache=True, inline="always")
def suf_at(suf, sfirst, slast, r, k):  # type: ignore[no-untyped-def]
    """The stored suffix of robot r from its k-th action, as a tuple (first -1: empty)."""
    return (sfirst[r, k], slast[r, k], suf[r, k, 0], suf[r, k, 1], suf[r, k, 2],
            suf[r, k, 3], suf[r, k, 4], suf[r, k, 5], suf[r, k, 6])


@njit(cache=True, inline="always")
def _store_pre(pre, ploc, r, k, p):  # type: ignore[no-untyped-def]
    ploc[r, k] = p[0]
    pre[r, k, 0] = p[1]
    pre[r, k, 1] = p[2]
    pre[r, k, 2] = p[3]
    pre[r, k, 3] = p[4]
    pre[r, k, 4] = p[5]
    pre[r, k, 5] = p[6]


@njit(cache=True, inline="always")
def _store_suf(suf, sfirst, slast, r, k, s):  # type: ignore[no-untyped-def]
    sfirst[r, k] = s[0]
    slast[r, k] = s[1]
    suf[r, k, 0] = s[2]
    suf[r, k, 1] = s[3]
    suf[r, k, 2] = s[4]
    suf[r, k, 3] = s[5]
    suf[r, k, 4] = s[6]
    suf[r, k, 5] = s[7]
    suf[r, k, 6] = s[8]


@njit(cache=True)
def build_route(r, seq, lens, pre, ploc, suf, sfirst, slast, RA):  # type: ignore[no-untyped-def]
    """Fill robot r's prefixes and suffixes from its route ``seq[r, :lens[r]]``; returns
    its (return time, cost, feasible)."""
    n = lens[r]
    p = empty_prefix(r, RA)
    for k in range(n + 1):
        _store_pre(pre, ploc, r, k, p)
        if k < n:
            p = extend(p, single(seq[r, k], RA), r, RA)
    sfirst[r, n] = -1
    slast[r, n] = -1
    for f in range(7):
        suf[r, n, f] = 0.0
    if n > 0:
        s = single(seq[r, n - 1], RA)
        for k in range(n - 1, -1, -1):
            if k < n - 1:
                s = join(single(seq[r, k], RA), s, RA)
            _store_suf(suf, sfirst, slast, r, k, s)
    return close(p, r, RA)


@njit(cache=True)
def eval_seq(r, buf, n, RA):  # type: ignore[no-untyped-def]
    """Robot r doing ``buf[:n]`` in order: (return time, cost, feasible), in O(n)."""
    p = empty_prefix(r, RA)
    for k in range(n):
        p = extend(p, single(buf[k], RA), r, RA)
    return close(p, r, RA)


@njit(cache=True)
def routes_value(route_ptr, route_act, RA):  # type: ignore[no-untyped-def]
    """(feasible, makespan, cost) of whole routes (CSR), route by route in O(n)."""
    n_r = route_ptr.shape[0] - 1
    mk = 0.0
    total = 0.0
    ok = True
    cap = RA[15]
    for r in range(n_r):
        p = empty_prefix(r, RA)
        for k in range(route_ptr[r], route_ptr[r + 1]):
            x = route_act[k]
            if not cap[x, r]:
                ok = False
            p = extend(p, single(x, RA), r, RA)
        fin, c, good = close(p, r, RA)
        ok = ok and good
        mk = max(mk, fin)
        total += c
    return ok, mk, total


@njit(cache=True)
def _others_end(rend, r1, r2):  # type: ignore[no-untyped-def]
    """The latest return among the robots other than r1 and r2 (0 if none)."""
    m = 0.0
    for r in range(rend.shape[0]):
        if r != r1 and r != r2 and rend[r] > m:
            m = rend[r]
    return m


@njit(cache=True)
def latest3(rend, top):  # type: ignore[no-untyped-def]
    """The robots of the three latest returns, latest first, into ``top`` (-1: none)."""
    for e in range(3):
        top[e] = -1
    for r in range(rend.shape[0]):
        x = rend[r]
        if top[2] < 0 or x > rend[top[2]]:
            if top[1] < 0 or x > rend[top[1]]:
                top[2] = top[1]
                if top[0] < 0 or x > rend[top[0]]:
                    top[1] = top[0]
                    top[0] = r
                else:
                    top[1] = r
            else:
                top[2] = r


@njit(cache=True, inline="always")
def others_top(rend, top, r1, r2):  # type: ignore[no-untyped-def]
    """``_others_end`` in O(1) from ``latest3``'s robots: the latest return among the robots
    other than r1 and r2 (0 if none)."""
    for e in range(3):
        t = top[e]
        if t >= 0 and t != r1 and t != r2:
            return rend[t] if rend[t] > 0.0 else 0.0
    return 0.0


@njit(cache=True)
def insert_all(order, n_r, w_mk, w_c, RA):  # type: ignore[no-untyped-def]
    """Best insertion of ``order``'s actions from empty routes: (seq, lens), lens[0] = -1
    if some action found no place."""
    seq = np.zeros((n_r, order.shape[0] + 1), np.int32)
    lens = np.zeros(n_r, np.int64)
    if not insert_into(seq, lens, order, w_mk, w_c, 0.0, np.zeros(1), RA):
        lens[0] = -1
    return seq, lens


@njit(cache=True)
def insert_into(seq, lens, order, w_mk, w_c, blink, draws, RA):  # type: ignore[no-untyped-def]
    """Insert ``order``'s actions one by one into the routes ``seq[r, :lens[r]]`` (changed
    in place; each row long enough for all), each at its least added score (every place in
    O(1)); a place is skipped when its entry of ``draws`` (uniform, cycled) is below
    ``blink`` (SISR's blinks). False if some action found no place."""
    n_a = RA[8].shape[0]
    cap = RA[15]
    n_r = seq.shape[0]
    m = seq.shape[1]
    pre = np.zeros((n_r, m + 1, 6))
    ploc = np.zeros((n_r, m + 1), np.int64)
    suf = np.zeros((n_r, m + 1, 7))
    sfirst = np.zeros((n_r, m + 1), np.int64)
    slast = np.zeros((n_r, m + 1), np.int64)
    rend = np.zeros(n_r)
    rcost = np.zeros(n_r)
    for r in range(n_r):
        rend[r], rcost[r], _ = build_route(r, seq, lens, pre, ploc, suf, sfirst, slast, RA)
    nd = draws.shape[0]
    t = 0
    for i in range(order.shape[0]):
        x = order[i]
        if x < 0 or x >= n_a:
            return False
        sx = single(x, RA)
        best = math.inf
        best_r = -1
        best_k = -1
        for r in range(n_r):
            if not cap[x, r]:
                continue
            others = _others_end(rend, r, r) if w_mk > 0 else 0.0
            for k in range(lens[r] + 1):
                t += 1
                if blink > 0 and draws[t % nd] < blink:
                    continue
                p = extend(pre_at(pre, ploc, r, k), sx, r, RA)
                s = suf_at(suf, sfirst, slast, r, k)
                if s[0] >= 0:
                    p = extend(p, s, r, RA)
                fin, c, ok = close(p, r, RA)
                if not ok:
                    continue
                d = w_c * (c - rcost[r]) + w_mk * max(others, fin)
                if d < best:
                    best = d
                    best_r = r
                    best_k = k
        if best_r < 0:
            return False
        r = best_r
        for k in range(lens[r], best_k, -1):
            seq[r, k] = seq[r, k - 1]
        seq[r, best_k] = x
        lens[r] += 1
        rend[r], rcost[r], _ = build_route(r, seq, lens, pre, ploc, suf, sfirst, slast, RA)
    return True
