"""The incremental evaluation's kernels (numba): a move scored from what it touches, not from
the whole plan (:class:`~mission.schedule.incremental.IncrementalEvaluator` drives them).

A move (relocate, swap, tail exchange, insertion) changes one or two routes; most of the
schedule does not move. The kernel here takes a *base* schedule (its routes, start and
finish times, a topological rank of every action) and the changed routes, and recomputes:

- travel and cost of the changed routes only (the total is the base total minus the old
  routes' cost plus the new routes');
- start times forward of the changed positions through route order and precedence, in rank
  order, stopping wherever a finish time comes out unchanged;
- the makespan from each robot's end time (the unchanged robots keep theirs unless their last
  action moved), and each new end time against the robot's working-time limit.

This is exact only if the base ranks still order the new graph. Actions the move places
anew (inserted ones, and *floating* ones: relocated or swapped) get a fresh rank between
their new predecessors and successors; then the changed routes' edges and the floating
actions' precedence edges are checked against the ranks. If one is out of order (it might
deadlock), the problem has location capacities (the event-driven schedule depends on the
order claims are granted), the move removes an action, or it is infeasible (the full
builder names the reason), the kernel schedules the changed plan in full. Either way the
result equals the full builder's, which stays the reference.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
from numba import njit

from .kernels import _hpop, _hpush, _travel, over_limit, schedule_kernel
from .status import DUPLICATE, INCAPABLE, OK, OVERLOAD, OVERTIME, UNREACHABLE

if TYPE_CHECKING:
    pass

#: what the kernel returns as its path: exact incremental propagation, or the full schedule
INCREMENTAL, FULL = 0, 1
#: the status of a move refused without scoring (out of time order, no full fallback asked)
SKIPPED = -1


class IncScratch(NamedTuple):
    """Buffers of the incremental kernel (all flags zero between calls)."""
    in_ch: np.ndarray  # int8 (A,): the action is in a changed route
    n_rob: np.ndarray  # int32 (A,): its robot in the changed routes
    n_pos: np.ndarray  # int32 (A,): its index in ch_act
    mod: np.ndarray  # int8 (A,): ns/nf hold its new times
    ns: np.ndarray  # (A,) new start
    nf: np.ndarray  # (A,) new finish
    queued: np.ndarray  # int8 (A,)
    heap_t: np.ndarray  # (A + 1,) rank keys
    heap_v: np.ndarray  # int64 (A + 1,)
    touched: np.ndarray  # int32 (A,): actions whose flags are set
    saved: np.ndarray  # (A,) ranks of floating actions before the move
    fl: np.ndarray  # int32 (A,): the floating actions
    r_ch: np.ndarray  # int32 (R,): index of the robot's changed route, -1 if unchanged
    cand_ptr: np.ndarray  # int32 (R + 1,): the full plan, for the fallback
    cand_act: np.ndarray  # int32 (A,)


class Base(NamedTuple):
    """The schedule a move is evaluated against (see :meth:`IncrementalEvaluator.load`)."""

    route_ptr: np.ndarray
    route_act: np.ndarray
    robot_of: np.ndarray  # int32 (A,), -1 where not chosen
    pos_of: np.ndarray  # int32 (A,)
    chosen: np.ndarray  # int8 (A,)
    start: np.ndarray
    finish: np.ndarray
    rank: np.ndarray  # float (A,): a topological order of route order plus precedence
    robot_end: np.ndarray  # (R,) finish of the last action plus the way home
    route_cost: np.ndarray  # (R,)
    travel: np.ndarray  # (A,) travel time to each action


@njit(cache=True, inline="always")
def _fin(u, B, W):  # type: ignore[no-untyped-def]
    return W[5][u] if W[3][u] != 0 else B[6][u]


@njit(cache=True)
def _route_cost(r, ch_ptr, ch_act, c, P):  # type: ignore[no-untyped-def]
    """(cost of changed route c on robot r with its way home, status)."""
    cost, at, to, loc_xy, dist, speed = P[1], P[2], P[3], P[4], P[5], P[6]
    power, start_loc, end_loc = P[7], P[8], P[9]
    total = 0.0
    loc = start_loc[r]
    st = OK
    for k in range(ch_ptr[c], ch_ptr[c + 1]):
        a = ch_act[k]
        tr = _travel(r, loc, at[a], loc_xy, dist, speed)
        if tr == math.inf:
            st = UNREACHABLE
        total += cost[a, r] + tr * power[r] / 1000.0
        loc = to[a]
    if end_loc[r] >= 0:
        tr = _travel(r, loc, end_loc[r], loc_xy, dist, speed)
        if tr == math.inf:
            st = UNREACHABLE
        total += tr * power[r] / 1000.0
    return total, st


@njit(cache=True)
def _route_ends(ptr, act, finish, P):  # type: ignore[no-untyped-def]
    """Each robot's end time (last finish and the way home) and route cost."""
    to, loc_xy, dist, speed, start_loc, end_loc, available = (P[3], P[4], P[5], P[6], P[8],
                                                              P[9], P[23])
    n_r = ptr.shape[0] - 1
    end = np.zeros(n_r)
    rcost = np.zeros(n_r)
    one = np.zeros(2, np.int32)
    for r in range(n_r):
        one[1] = ptr[r + 1] - ptr[r]
        rcost[r] = _route_cost(r, one, act[ptr[r]: ptr[r + 1]], 0, P)[0]
        if ptr[r + 1] > ptr[r]:
            last = act[ptr[r + 1] - 1]
            f = finish[last]
            loc = to[last]
        else:
            f = available[r]
            loc = start_loc[r]
        if end_loc[r] >= 0:
            f += _travel(r, loc, end_loc[r], loc_xy, dist, speed)
        end[r] = f
    return end, rcost


@njit(cache=True)
def _full(B, ch_rob, ch_ptr, ch_act, P, S, W, out_start, out_finish, out_travel):  # type: ignore[no-untyped-def]
    """The fallback: the changed plan scheduled in full."""
    route_ptr, route_act = B[0], B[1]
    r_ch, cand_ptr, cand_act = W[12], W[13], W[14]
    n_r = route_ptr.shape[0] - 1
    j = 0
    for r in range(n_r):
        cand_ptr[r] = j
        c = r_ch[r]
        if c >= 0:
            for k in range(ch_ptr[c], ch_ptr[c + 1]):
                cand_act[j] = ch_act[k]
                j += 1
        else:
            for k in range(route_ptr[r], route_ptr[r + 1]):
                cand_act[j] = route_act[k]
                j += 1
    cand_ptr[n_r] = j
    st, mk, c = schedule_kernel(cand_ptr, cand_act[:j], P, S)
    if out_start.shape[0] > 0:
        out_start[:] = S[5]
        out_finish[:] = S[6]
        out_travel[:] = S[7]
    return st, mk, c


@njit(cache=True)
def _float_ranks(n_fl, B, ch_ptr, ch_act, P, W):  # type: ignore[no-untyped-def]
    """Give every floating action a rank between its new predecessors and successors, then
    check every route edge of the changed routes and every precedence edge of a floating
    action; False if one is out of order."""
    pred_ptr, pred_idx, succ_ptr, succ_idx = P[10], P[11], P[12], P[13]
    chosen, rank = B[4], B[7]
    n_rob, n_pos, fl, saved = W[1], W[2], W[11], W[10]
    r_ch = W[12]
    for i in range(n_fl):
        f = fl[i]
        saved[i] = rank[f]
    for i in range(n_fl):
        f = fl[i]
        lo = -math.inf
        hi = math.inf
        k = n_pos[f]
        c = r_ch[n_rob[f]]
        if k > ch_ptr[c]:
            v = rank[ch_act[k - 1]]
            if v > lo:
                lo = v
        if k + 1 < ch_ptr[c + 1]:
            v = rank[ch_act[k + 1]]
            if v < hi:
                hi = v
        for e in range(pred_ptr[f], pred_ptr[f + 1]):
            p = pred_idx[e]
            if chosen[p] != 0 and rank[p] > lo:
                lo = rank[p]
        for e in range(succ_ptr[f], succ_ptr[f + 1]):
            s = succ_idx[e]
            if chosen[s] != 0 and rank[s] < hi:
                hi = rank[s]
        if lo == -math.inf:
            lo = hi - 1.0 if hi < math.inf else 0.0
        if hi == math.inf:
            hi = lo + 1.0
        rank[f] = 0.5 * (lo + hi)
    # check the edges the move made
    for c in range(ch_ptr.shape[0] - 1):
        for k in range(ch_ptr[c] + 1, ch_ptr[c + 1]):
            if not rank[ch_act[k - 1]] < rank[ch_act[k]]:
                return False
    for i in range(n_fl):
        f = fl[i]
        for e in range(pred_ptr[f], pred_ptr[f + 1]):
            p = pred_idx[e]
            if chosen[p] != 0 and not rank[p] < rank[f]:
                return False
        for e in range(succ_ptr[f], succ_ptr[f + 1]):
            s = succ_idx[e]
            if chosen[s] != 0 and not rank[f] < rank[s]:
                return False
    return True


@njit(cache=True, inline="always")
def _push(a, B, W, hs):  # type: ignore[no-untyped-def]
    queued, heap_t, heap_v = W[6], W[7], W[8]
    if queued[a] == 0:
        queued[a] = 1
        hs = _hpush(heap_t, heap_v, hs, B[7][a], a)
    return hs


@njit(cache=True)
def _propagate(hs, B, ch_ptr, ch_act, P, W):  # type: ignore[no-untyped-def]
    """Start times forward of the seeds in the heap; returns the touched count."""
    return _prop(hs, ch_ptr, ch_act, P[0], P[2], P[3], P[4], P[5], P[6], P[8], P[10], P[11],
                 P[12], P[13], P[23], P[24], B[0], B[1], B[2], B[3], B[4], B[6], B[7], W[0],
                 W[1], W[2], W[3], W[4], W[5], W[6], W[7], W[8], W[9], W[12])


@njit(cache=True)
def _prop(hs, ch_ptr, ch_act, dur, at, to, loc_xy, dist, speed, start_loc, pred_ptr,  # type: ignore[no-untyped-def]
          pred_idx, succ_ptr, succ_idx, available, earliest, route_ptr, route_act, robot_of,
          pos_of, chosen, b_finish, rank, in_ch, n_rob, n_pos, mod, ns, nf, queued, heap_t,
          heap_v, touched, r_ch):
    """In rank order, stopping where a finish comes out unchanged (arrays unpacked: numba
    handles the tuples' members far slower in this loop)."""
    n_t = 0
    while hs > 0:
        _, a, hs = _hpop(heap_t, heap_v, hs)
        queued[a] = 0
        if in_ch[a] != 0:
            r = n_rob[a]
            k = n_pos[a]
            c = r_ch[r]
            prev = ch_act[k - 1] if k > ch_ptr[c] else -1
            nxt = ch_act[k + 1] if k + 1 < ch_ptr[c + 1] else -1
        else:
            r = robot_of[a]
            k = pos_of[a]
            prev = route_act[k - 1] if k > route_ptr[r] else -1
            nxt = route_act[k + 1] if k + 1 < route_ptr[r + 1] else -1
        if prev >= 0:
            free = nf[prev] if mod[prev] != 0 else b_finish[prev]
            loc = to[prev]
        else:
            free = available[r]
            loc = start_loc[r]
        t = free + _travel(r, loc, at[a], loc_xy, dist, speed)
        if earliest[a] > t:
            t = earliest[a]
        for e in range(pred_ptr[a], pred_ptr[a + 1]):
            p = pred_idx[e]
            if chosen[p] != 0:
                fp = nf[p] if mod[p] != 0 else b_finish[p]
                if fp > t:
                    t = fp
        f = t + dur[a, r]
        if mod[a] == 0:
            mod[a] = 1
            touched[n_t] = a
            n_t += 1
        ns[a] = t
        nf[a] = f
        if f != b_finish[a] or robot_of[a] < 0:
            if nxt >= 0 and queued[nxt] == 0:
                queued[nxt] = 1
                hs = _hpush(heap_t, heap_v, hs, rank[nxt], nxt)
            for e in range(succ_ptr[a], succ_ptr[a + 1]):
                s = succ_idx[e]
                if chosen[s] != 0 and queued[s] == 0:
                    queued[s] = 1
                    hs = _hpush(heap_t, heap_v, hs, rank[s], s)
    return n_t


@njit(cache=True)
def _mark(B, ch_rob, ch_ptr, ch_act, n_fl, P, W):  # type: ignore[no-untyped-def]
    """Mark the changed routes' actions; (status, floating count, inserted count, removed)."""
    dur, load, payload = P[0], P[21], P[22]
    robot_of, chosen = B[2], B[4]
    route_ptr = B[0]
    in_ch, n_rob, n_pos, fl, r_ch = W[0], W[1], W[2], W[11], W[12]
    n_a = in_ch.shape[0]
    st = OK
    for c in range(ch_rob.shape[0]):
        r_ch[ch_rob[c]] = c
    kept = 0
    n_ins = 0
    for c in range(ch_rob.shape[0]):
        r = ch_rob[c]
        carried = 0.0
        for k in range(ch_ptr[c], ch_ptr[c + 1]):
            a = ch_act[k]
            if a < 0 or a >= n_a or in_ch[a] != 0:
                st = DUPLICATE
                continue
            in_ch[a] = 1
            n_rob[a] = r
            n_pos[a] = k
            if chosen[a] == 0:
                fl[n_fl + n_ins] = a
                n_ins += 1
            elif r_ch[robot_of[a]] < 0:
                st = DUPLICATE  # still on its unchanged robot too
            else:
                kept += 1
            if math.isnan(dur[a, r]):
                st = INCAPABLE
            carried += load[a]
            if carried > payload[r] + 1e-9 or carried < -1e-9:
                st = OVERLOAD
    before = 0
    for c in range(ch_rob.shape[0]):
        r = ch_rob[c]
        before += route_ptr[r + 1] - route_ptr[r]
    return st, n_ins, kept < before


@njit(cache=True)
def _in_range(act, n_a):  # type: ignore[no-untyped-def]
    return act.shape[0] == 0 or (act.min() >= 0 and act.max() < n_a)


@njit(cache=True)
def incremental_kernel(B, ch_rob, ch_ptr, ch_act, fl_in, P, S, W, b_total, out_start,  # type: ignore[no-untyped-def]
                       out_finish, out_travel, allow_full=True):
    """(status, makespan, cost, path) of the base plan with robots ``ch_rob`` given the
    routes ``ch_ptr``/``ch_act`` (CSR); ``fl_in`` the actions the move places anew (beside
    the inserted ones, found here). With ``out_start`` non-empty the new start and finish of
    every action are written there. With ``allow_full`` False a move whose order the ranks
    cannot vouch for is not scheduled in full but refused (status ``SKIPPED``). See the
    module doc."""
    res_cap = P[14]
    chosen, rank = B[4], B[7]
    in_ch, mod, touched, saved, fl, r_ch = W[0], W[3], W[9], W[10], W[11], W[12]
    n_fl = 0
    for i in range(fl_in.shape[0]):
        fl[n_fl] = fl_in[i]
        n_fl += 1
    st, n_ins, removed = _mark(B, ch_rob, ch_ptr, ch_act, n_fl, P, W)
    for i in range(n_ins):
        chosen[fl[n_fl + i]] = 1
    n_all = n_fl + n_ins
    path = INCREMENTAL
    mk = math.inf
    total = math.inf
    ranked = False
    if res_cap.shape[0] > 0:
        path = FULL
    elif st == OK:
        if removed:
            path = FULL
        else:
            for i in range(n_ins):
                rank[fl[n_fl + i]] = math.nan
            ranked = True
            if not _float_ranks(n_all, B, ch_ptr, ch_act, P, W):
                path = FULL
                if not allow_full:
                    st = SKIPPED
    elif _in_range(ch_act, in_ch.shape[0]):
        # infeasible: which reason is named depends on the order the builder meets them,
        # so the full builder (the reference) says it
        path = FULL
    if path == FULL and st != SKIPPED:
        for i in range(n_ins):
            chosen[fl[n_fl + i]] = 0
        n_ins = 0
        st, mk, total = _full(B, ch_rob, ch_ptr, ch_act, P, S, W, out_start, out_finish,
                              out_travel)
    n_t = 0
    if st == OK and path == INCREMENTAL:
        st, mk, total, n_t = _forward(B, ch_rob, ch_ptr, ch_act, n_all, n_ins, P, W, b_total,
                                      out_start, out_finish, out_travel)
    # leave every flag as it was
    for i in range(n_t):
        mod[touched[i]] = 0
    if ranked:
        for i in range(n_all):
            rank[fl[i]] = saved[i]
    for i in range(n_ins):
        chosen[fl[n_fl + i]] = 0
    for k in range(ch_act.shape[0]):
        a = ch_act[k]
        if 0 <= a < in_ch.shape[0]:
            in_ch[a] = 0
    for c in range(ch_rob.shape[0]):
        r_ch[ch_rob[c]] = -1
    if st != OK:
        return st, math.inf, math.inf, path, n_t
    return st, mk, total, path, n_t


@njit(cache=True)
def _forward(B, ch_rob, ch_ptr, ch_act, n_all, n_ins, P, W, b_total, out_start,  # type: ignore[no-untyped-def]
             out_finish, out_travel):
    """The incremental path: seeds, propagation, cost and makespan."""
    to, loc_xy, dist, speed, start_loc, end_loc = P[3], P[4], P[5], P[6], P[8], P[9]
    succ_ptr, succ_idx, available = P[12], P[13], P[23]
    route_ptr, route_act, robot_of, pos_of, chosen = B[0], B[1], B[2], B[3], B[4]
    robot_end, route_cost = B[8], B[9]
    mod, ns, nf, fl, r_ch = W[3], W[4], W[5], W[11], W[12]
    n_r = route_ptr.shape[0] - 1
    hs = 0
    total = b_total
    st = OK
    for c in range(ch_rob.shape[0]):
        r = ch_rob[c]
        rc, s2 = _route_cost(r, ch_ptr, ch_act, c, P)
        if s2 != OK:
            st = s2
        total += rc - route_cost[r]
        # seeds: every action whose route predecessor is not the one it had
        for k in range(ch_ptr[c], ch_ptr[c + 1]):
            a = ch_act[k]
            prev = ch_act[k - 1] if k > ch_ptr[c] else -1
            if robot_of[a] != r:
                hs = _push(a, B, W, hs)
                continue
            kb = pos_of[a]
            bprev = route_act[kb - 1] if kb > route_ptr[r] else -1
            if bprev != prev:
                hs = _push(a, B, W, hs)
    for i in range(n_all - n_ins, n_all):  # an inserted action delays its successors
        a = fl[i]
        for e in range(succ_ptr[a], succ_ptr[a + 1]):
            s = succ_idx[e]
            if chosen[s] != 0:
                hs = _push(s, B, W, hs)
    n_t = _propagate(hs, B, ch_ptr, ch_act, P, W)
    mk = 0.0
    for r in range(n_r):
        c = r_ch[r]
        if c >= 0:
            last = ch_act[ch_ptr[c + 1] - 1] if ch_ptr[c + 1] > ch_ptr[c] else -1
        else:
            last = route_act[route_ptr[r + 1] - 1] if route_ptr[r + 1] > route_ptr[r] else -1
            if last < 0 or mod[last] == 0:
                if robot_end[r] > mk:
                    mk = robot_end[r]
                continue
        if last >= 0:
            f = _fin(last, B, W)
            loc = to[last]
        else:
            f = available[r]
            loc = start_loc[r]
        if end_loc[r] >= 0:
            f += _travel(r, loc, end_loc[r], loc_xy, dist, speed)
        if f > mk:
            mk = f
        if st == OK and over_limit(r, f, available, P[26]):
            st = OVERTIME
    if out_start.shape[0] > 0:
        out_start[:] = B[5]
        out_finish[:] = B[6]
        out_travel[:] = B[10]
        at = P[2]
        for c in range(ch_rob.shape[0]):
            r = ch_rob[c]
            loc = start_loc[r]
            for k in range(ch_ptr[c], ch_ptr[c + 1]):
                a = ch_act[k]
                out_travel[a] = _travel(r, loc, at[a], loc_xy, dist, speed)
                loc = to[a]
        for i in range(n_t):
            a = W[9][i]
            out_start[a] = ns[a]
            out_finish[a] = nf[a]
    return st, mk, total, n_t
