"""Best insertion on a large plan, from what it touches.

The full insertion kernel (``moves.insertion_kernel``) schedules the whole plan for every
place it tries. Here, against a base plan loaded in an
:class:`~mission.schedule.IncrementalEvaluator`:

1. the places tried on each robot are those where the new action keeps the base's time order
   (after every chosen predecessor, before every chosen successor, by rank): such a place
   can never deadlock, and it is where an insertion near its time goes (if there is no such
   place, because the action's successors start before its predecessors end once it is out,
   every place is screened, and those scored are scored in full: a deadlock is refused);
2. every such place is screened by a cheap bound (the action's own start after the robot's
   previous action and its predecessors, the delay it pushes onto the next action, the
   added travel and cost), and
3. only the ``keep`` best by that bound are scored exactly, incrementally.

When no place keeps the time order and none of the best-screened places is valid, ``None``
is returned and the caller uses the full kernel.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .arrays import RouteLists
from .incremental import IncrementalEvaluator, incremental_kernel
from .kernels import _travel
from .moves import _ancestors, better_place

#: places scored exactly per insertion
KEEP = 8


@njit(cache=True)
def _bounds(x, P, B):  # type: ignore[no-untyped-def]
    """(highest rank of x's chosen predecessors, lowest of its successors, their latest
    finish)."""
    pred_ptr, pred_idx, succ_ptr, succ_idx, earliest = P[10], P[11], P[12], P[13], P[24]
    chosen, finish, rank = B[4], B[6], B[7]
    lo = -math.inf
    hi = math.inf
    ready = earliest[x]
    for e in range(pred_ptr[x], pred_ptr[x + 1]):
        p = pred_idx[e]
        if chosen[p] != 0:
            lo = max(lo, rank[p])
            ready = max(ready, finish[p])
    for e in range(succ_ptr[x], succ_ptr[x + 1]):
        s = succ_idx[e]
        if chosen[s] != 0:
            hi = min(hi, rank[s])
    return lo, hi, ready


@njit(cache=True)
def screened_insertion_kernel(x, allowed, w_mk, w_c, mk0, c0, keep, P, S, W, B,  # type: ignore[no-untyped-def]
                              b_total, ch_act):
    """(robot, place, makespan, cost): the best of the ``keep`` best-screened places of x
    over the robots in ``allowed``; robot -1 if none is valid, -2 if no place keeps the
    base's time order and none of the best-screened ones is valid."""
    dur, cost, at, to, loc_xy, dist, speed, power = P[:8]
    start_loc, end_loc = P[8], P[9]
    available = P[23]
    route_ptr, route_act, start, finish, rank, robot_end = B[0], B[1], B[5], B[6], B[7], B[8]
    lo, hi, ready = _bounds(x, P, B)
    # no place keeps the time order (x's successors start before its predecessors end, as
    # they may once x is out): every place is screened and the best scored in full
    ordered = lo < hi
    n_a = dur.shape[0]
    anc = np.zeros(n_a, np.int8)
    desc = np.zeros(n_a, np.int8)
    if not ordered:  # the feasibility window instead: after x's ancestors, before its descendants
        stack = np.zeros(n_a + 1, np.int32)
        _ancestors(x, P[10], P[11], B[4], anc, stack)
        _ancestors(x, P[12], P[13], B[4], desc, stack)
    n_r = route_ptr.shape[0] - 1
    top_s = np.full(keep, math.inf)
    top_r = np.full(keep, -1, np.int64)
    top_p = np.full(keep, -1, np.int64)
    for r in range(n_r):
        if allowed[r] == 0 or math.isnan(dur[x, r]):
            continue
        a0 = route_ptr[r]
        n = route_ptr[r + 1] - a0
        # the places that keep the time order: after every action ranked <= lo, before
        # every action ranked >= hi (ranks grow along a route)
        p0 = 0
        p1 = n
        if not ordered:
            for k in range(n):
                if anc[route_act[a0 + k]] != 0:
                    p0 = k + 1
            for k in range(n - 1, -1, -1):
                if desc[route_act[a0 + k]] != 0:
                    p1 = k
            if p0 > p1:
                continue
        else:
            while p0 < n and rank[route_act[a0 + p0]] <= lo:
                p0 += 1
            p1 = p0
            while p1 < n and rank[route_act[a0 + p1]] < hi:
                p1 += 1
        for p in range(p0, p1 + 1):
            if p > 0:
                u = route_act[a0 + p - 1]
                free = finish[u]
                loc = to[u]
            else:
                free = available[r]
                loc = start_loc[r]
            t_in = _travel(r, loc, at[x], loc_xy, dist, speed)
            s_x = max(free + t_in, ready)
            f_x = s_x + dur[x, r]
            if p < n:
                v = route_act[a0 + p]
                t_out = _travel(r, to[x], at[v], loc_xy, dist, speed)
                t_old = _travel(r, loc, at[v], loc_xy, dist, speed)
                delay = max(0.0, f_x + t_out - start[v])
                end = robot_end[r] + delay
            else:
                t_out = 0.0
                t_old = 0.0
                end = f_x
                if end_loc[r] >= 0:
                    t_out = _travel(r, to[x], end_loc[r], loc_xy, dist, speed)
                    t_old = _travel(r, loc, end_loc[r], loc_xy, dist, speed)
                    end += t_out
            extra = cost[x, r] + (t_in + t_out - t_old) * power[r] / 1000.0
            sc = w_mk * max(mk0, end) + w_c * (c0 + extra)
            if not sc < top_s[keep - 1]:
                continue
            j = keep - 1
            while j > 0 and top_s[j - 1] > sc:
                top_s[j] = top_s[j - 1]
                top_r[j] = top_r[j - 1]
                top_p[j] = top_p[j - 1]
                j -= 1
            top_s[j] = sc
            top_r[j] = r
            top_p[j] = p
    best_r = -1
    best_p = -1
    best_s = math.inf
    best_mk = math.inf
    best_c = math.inf
    ch_rob = np.zeros(1, np.int32)
    ch_ptr = np.zeros(2, np.int32)
    no_fl = np.zeros(0, np.int32)
    no_out = np.zeros(0)
    for i in range(keep):
        r = top_r[i]
        if r < 0:
            break
        p = top_p[i]
        a0 = route_ptr[r]
        n = route_ptr[r + 1] - a0
        j = 0
        for k in range(n + 1):
            if k == p:
                ch_act[j] = x
                j += 1
            if k < n:
                ch_act[j] = route_act[a0 + k]
                j += 1
        ch_rob[0] = r
        ch_ptr[1] = n + 1
        st, mk, c, _, _ = incremental_kernel(B, ch_rob, ch_ptr, ch_act[: n + 1], no_fl, P, S,
                                             W, b_total, no_out, no_out, no_out)
        if st != 0:
            continue
        s = w_mk * mk + w_c * c
        if better_place(s, mk, c, best_s, best_mk, best_c):
            best_s = s
            best_r = r
            best_p = p
            best_mk = mk
            best_c = c
    if best_r < 0 and not ordered and top_r[0] >= 0:
        return -2, -1, math.inf, math.inf  # places exist, but the best screened deadlock
    return best_r, best_p, best_mk, best_c


def screened_best_insertion(inc: IncrementalEvaluator, routes: RouteLists, x: int,
                            allowed: np.ndarray, keep: int = KEEP
                            ) -> tuple[int, int, float, float] | None:
    """Best insertion of ``x`` into ``routes`` by the module's rule: (robot, place, makespan,
    cost), robot -1 if no place is valid; None when no place keeps the time order, the
    problem has location capacities, or none of the scored places keeps a working-time limit
    (the caller then uses the full kernel)."""
    ev = inc.evaluator
    if ev.problem.res_cap.size:
        return None
    st, mk, c = inc.load(routes)
    if st != 0 or inc.base is None:
        return None
    w_mk, w_c = ev.weights
    r, p, mk2, c2 = screened_insertion_kernel(
        x, allowed, w_mk, w_c, mk, c, keep, ev._P, ev._S, inc._W, inc._B, c,
        inc.scratch.cand_act)
    if r == -2 or (r == -1 and ev.problem.has_limits):
        # with working-time limits the screening bound does not see the limit: the best
        # screened places may all run over it while others fit, so the full kernel decides
        return None
    ev.evaluations += keep
    inc.incremental += keep
    return int(r), int(p), float(mk2), float(c2)
