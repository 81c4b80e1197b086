"""The schedule builder: from ordered actions per robot to the semi-active schedule.

This is the hottest code in mrplan (every operator evaluates candidates with it), so the
loop is compiled with numba and works on flat arrays with preallocated scratch buffers.
A genotype is a list of routes, one sequence of action indices per robot; it is flattened
to ``route_ptr`` / ``route_act`` (CSR) for the kernel.

Each action starts at the earliest time at which its robot is free and has travelled to
it, and every chosen predecessor (on any robot) has finished. Actions are processed in a
topological order of the graph made of route order plus precedence; if some action never
becomes ready the order deadlocks, which is reported (status DEADLOCK), never looped on.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from numba import njit

from .problem import Problem

OK = 0
DEADLOCK = 1
INCAPABLE = 2
UNREACHABLE = 3
DUPLICATE = 4
RESOURCE_DEADLOCK = 5
OVERLOAD = 6
STATUS_TEXT = {
    OK: "ok",
    DEADLOCK: "deadlock: robot orders and precedence form a cycle",
    INCAPABLE: "an action is on a robot that cannot do it",
    UNREACHABLE: "a robot with speed 0 would have to move",
    DUPLICATE: "an action is scheduled twice",
    RESOURCE_DEADLOCK: "deadlock: actions wait for location capacity that is never released",
    OVERLOAD: "a robot would carry more than its payload (or less than nothing)",
}


@njit(cache=True, inline="always")
def _travel(r, i, j, loc_xy, dist, speed):  # type: ignore[no-untyped-def]
    if i == j:
        return 0.0
    if dist.shape[0] > 0:
        d = dist[i, j]
    else:
        dx = loc_xy[i, 0] - loc_xy[j, 0]
        dy = loc_xy[i, 1] - loc_xy[j, 1]
        d = math.sqrt(dx * dx + dy * dy)
    if d <= 1e-9:
        return 0.0
    s = speed[r]
    if s > 0.0:
        return d / s
    return math.inf


@njit(cache=True)
def _hpush(ht, hv, size, t, v):  # type: ignore[no-untyped-def]
    """Push (t, v) on a binary min-heap kept in ht/hv; ties by v, so the order is fixed."""
    i = size
    ht[i] = t
    hv[i] = v
    while i > 0:
        parent = (i - 1) >> 1
        if ht[parent] < ht[i] or (ht[parent] == ht[i] and hv[parent] <= hv[i]):
            break
        ht[parent], ht[i] = ht[i], ht[parent]
        hv[parent], hv[i] = hv[i], hv[parent]
        i = parent
    return size + 1


@njit(cache=True)
def _hpop(ht, hv, size):  # type: ignore[no-untyped-def]
    t = ht[0]
    v = hv[0]
    size -= 1
    ht[0] = ht[size]
    hv[0] = hv[size]
    i = 0
    while True:
        left = 2 * i + 1
        if left >= size:
            break
        c = left
        right = left + 1
        if right < size and (ht[right] < ht[left] or (ht[right] == ht[left] and hv[right] < hv[left])):
            c = right
        if ht[i] < ht[c] or (ht[i] == ht[c] and hv[i] <= hv[c]):
            break
        ht[c], ht[i] = ht[i], ht[c]
        hv[c], hv[i] = hv[i], hv[c]
        i = c
    return t, v, size


@njit(cache=True, inline="always")
def _earliest(a, route_ptr, route_act, at, to, loc_xy, dist, speed, start_loc, pred_ptr,  # type: ignore[no-untyped-def]
              pred_idx, mark, robot_of, pos_of, out_finish, out_travel, available, earliest):
    """Earliest start of a ready action: robot free + travel, every chosen pred done, and
    not before the action's own earliest start."""
    r = robot_of[a]
    k = pos_of[a]
    if k > route_ptr[r]:
        prev = route_act[k - 1]
        free = out_finish[prev]
        loc = to[prev]
    else:
        free = available[r]
        loc = start_loc[r]
    tr = _travel(r, loc, at[a], loc_xy, dist, speed)
    out_travel[a] = tr
    t = free + tr
    if earliest[a] > t:
        t = earliest[a]
    for e in range(pred_ptr[a], pred_ptr[a + 1]):
        p = pred_idx[e]
        if mark[p] != 0 and out_finish[p] > t:
            t = out_finish[p]
    return t


@njit(cache=True)
def schedule_kernel(route_ptr, route_act, P, S):  # type: ignore[no-untyped-def]
    """Semi-active schedule of the routes; returns (status, makespan, total cost).

    ``P`` holds the problem's arrays (plain tuple in :class:`ProblemArrays` order), ``S`` the
    scratch and output buffers (:class:`Scratch` order). ``mark`` must be all zero on entry
    and is all zero again on return. Results for action a are in ``out_start[a]`` etc. Problems without location
    capacities take the plain (faster) path.
    """
    # named by unpacking: the kernels take plain tuples (a named tuple costs ~1.5 us more
    # per call to unbox, 8 % of a greenhouse evaluation); the order is ProblemArrays'/Scratch's
    (dur, cost, at, to, loc_xy, dist, speed, power, start_loc, end_loc, pred_ptr, pred_idx,
     succ_ptr, succ_idx, res_cap, claim_ptr, claim_res, claim_amt, release_ptr, release_res,
     release_amt, load, payload, available, earliest, res_init) = P
    (mark, indeg, queue, robot_of, pos_of, out_start, out_finish, out_travel, out_cost, heap_t,
     heap_v, rel_t, rel_v, occ, peak, load_peak, blocked) = S
    if res_cap.shape[0] == 0:
        return _schedule_plain(
            route_ptr, route_act, dur, cost, at, to, loc_xy, dist, speed, power, start_loc,
            end_loc, pred_ptr, pred_idx, succ_ptr, succ_idx, load, payload, available, earliest,
            mark, indeg, queue, robot_of, pos_of, out_start, out_finish, out_travel, out_cost,
            load_peak,
        )
    return _schedule(
        route_ptr, route_act, dur, cost, at, to, loc_xy, dist, speed, power, start_loc, end_loc,
        pred_ptr, pred_idx, succ_ptr, succ_idx, res_cap, claim_ptr, claim_res, claim_amt,
        release_ptr, release_res, release_amt, load, payload, available, earliest, res_init,
        mark, indeg, queue, robot_of, pos_of, out_start, out_finish, out_travel, out_cost,
        heap_t, heap_v, rel_t, rel_v, occ, peak, load_peak, blocked,
    )


@njit(cache=True)
def _schedule_plain(  # type: ignore[no-untyped-def]
    route_ptr, route_act, dur, cost, at, to, loc_xy, dist, speed, power, start_loc, end_loc,
    pred_ptr, pred_idx, succ_ptr, succ_idx, load, payload, available, earliest,
    mark, indeg, queue, robot_of, pos_of, out_start, out_finish, out_travel, out_cost,
    load_peak,
):
    """The schedule without location capacities: actions in a topological order (Kahn) of
    route order plus precedence; each starts when its robot is free and has travelled and
    its chosen predecessors are done.

    It repeats the bookkeeping of the event-driven ``_schedule`` on purpose: one kernel for
    both paths was measured 3-5x slower on missions without capacities (numba compiles the
    merged loop far worse), and this is the hottest loop of the product.
    """
    n_r = route_ptr.shape[0] - 1
    n = route_ptr[n_r]
    status = OK
    # mark chosen actions, remember robot and position
    for r in range(n_r):
        carried = 0.0
        most = 0.0
        for k in range(route_ptr[r], route_ptr[r + 1]):
            a = route_act[k]
            if mark[a] != 0:
                status = DUPLICATE
            mark[a] = 1
            robot_of[a] = r
            pos_of[a] = k
            if math.isnan(dur[a, r]):
                status = INCAPABLE
            carried += load[a]
            most = max(most, carried)
            if carried > payload[r] + 1e-9 or carried < -1e-9:
                status = OVERLOAD
        load_peak[r] = most
    if status != OK:
        for k in range(n):
            mark[route_act[k]] = 0
        return status, math.inf, math.inf
    # in-degrees over the chosen sub-graph: route predecessor + chosen precedence preds
    head = 0
    tail = 0
    for r in range(n_r):
        for k in range(route_ptr[r], route_ptr[r + 1]):
            a = route_act[k]
            d = 1 if k > route_ptr[r] else 0
            for e in range(pred_ptr[a], pred_ptr[a + 1]):
                if mark[pred_idx[e]] != 0:
                    d += 1
            indeg[a] = d
            if d == 0:
                queue[tail] = a
                tail += 1
    total_cost = 0.0
    while head < tail:
        a = queue[head]
        head += 1
        r = robot_of[a]
        k = pos_of[a]
        if k > route_ptr[r]:
            prev = route_act[k - 1]
            free = out_finish[prev]
            loc = to[prev]
        else:
            free = available[r]
            loc = start_loc[r]
        tr = _travel(r, loc, at[a], loc_xy, dist, speed)
        if tr == math.inf:
            status = UNREACHABLE
        t = free + tr
        if earliest[a] > t:
            t = earliest[a]
        for e in range(pred_ptr[a], pred_ptr[a + 1]):
            p = pred_idx[e]
            if mark[p] != 0 and out_finish[p] > t:
                t = out_finish[p]
        out_start[a] = t
        out_finish[a] = t + dur[a, r]
        out_travel[a] = tr
        c = cost[a, r] + tr * power[r] / 1000.0
        out_cost[a] = c
        total_cost += c
        # release the route successor and the chosen precedence successors
        if k + 1 < route_ptr[r + 1]:
            b = route_act[k + 1]
            indeg[b] -= 1
            if indeg[b] == 0:
                queue[tail] = b
                tail += 1
        for e in range(succ_ptr[a], succ_ptr[a + 1]):
            b = succ_idx[e]
            if mark[b] != 0:
                indeg[b] -= 1
                if indeg[b] == 0:
                    queue[tail] = b
                    tail += 1
    makespan = 0.0
    if head < n:
        status = DEADLOCK
    else:
        for r in range(n_r):
            lo = route_ptr[r]
            hi = route_ptr[r + 1]
            if hi > lo:
                last = route_act[hi - 1]
                f = out_finish[last]
                loc = to[last]
            else:
                f = available[r]
                loc = start_loc[r]
            if end_loc[r] >= 0:
                tr = _travel(r, loc, end_loc[r], loc_xy, dist, speed)
                if tr == math.inf:
                    status = UNREACHABLE
                f += tr
                total_cost += tr * power[r] / 1000.0
            if f > makespan:
                makespan = f
    for k in range(n):
        mark[route_act[k]] = 0
    if status != OK:
        return status, math.inf, math.inf
    return OK, makespan, total_cost


@njit(cache=True)
def _schedule(  # type: ignore[no-untyped-def]
    route_ptr, route_act, dur, cost, at, to, loc_xy, dist, speed, power, start_loc, end_loc,
    pred_ptr, pred_idx, succ_ptr, succ_idx, res_cap, claim_ptr, claim_res, claim_amt,
    release_ptr, release_res, release_amt, load, payload, available, earliest, res_init,
    mark, indeg, queue, robot_of, pos_of, out_start, out_finish, out_travel, out_cost,
    heap_t, heap_v, rel_t, rel_v, occ, peak, load_peak, blocked,
):
    """Semi-active schedule of the routes; returns (status, makespan, total cost).

    ``P`` holds the problem's arrays, ``S`` the scratch and output buffers (see
    :class:`Evaluator`). ``mark`` must be all zero on entry and is all zero again on return.
    Results for action a are in ``out_*[a]``.

    Without location capacities, actions are placed in a topological order (Kahn) of route
    order plus precedence. With capacities, ready actions are placed in order of their
    earliest start (an event-driven list schedule): an action that would overfill a location
    waits for the next release there; if nothing is left to release, it is blocked, and
    when everything left is blocked the order deadlocks on the resource.
    """
    n_r = route_ptr.shape[0] - 1
    n = route_ptr[n_r]
    status = OK
    # mark chosen actions, remember robot and position, check payload along each route
    for r in range(n_r):
        carried = 0.0
        most = 0.0
        for k in range(route_ptr[r], route_ptr[r + 1]):
            a = route_act[k]
            if mark[a] != 0:
                status = DUPLICATE
            mark[a] = 1
            robot_of[a] = r
            pos_of[a] = k
            if math.isnan(dur[a, r]):
                status = INCAPABLE
            carried += load[a]
            if carried > most:
                most = carried
            if carried > payload[r] + 1e-9 or carried < -1e-9:
                status = OVERLOAD
        load_peak[r] = most
    if status != OK:
        for k in range(n):
            mark[route_act[k]] = 0
        return status, math.inf, math.inf
    # in-degrees over the chosen sub-graph: route predecessor + chosen precedence preds
    n_res = res_cap.shape[0]
    hs = 0
    for r in range(n_r):
        for k in range(route_ptr[r], route_ptr[r + 1]):
            a = route_act[k]
            d = 1 if k > route_ptr[r] else 0
            for e in range(pred_ptr[a], pred_ptr[a + 1]):
                if mark[pred_idx[e]] != 0:
                    d += 1
            indeg[a] = d
            if d == 0:
                t0 = _earliest(a, route_ptr, route_act, at, to, loc_xy, dist, speed, start_loc,
                               pred_ptr, pred_idx, mark, robot_of, pos_of, out_finish,
                               out_travel, available, earliest)
                hs = _hpush(heap_t, heap_v, hs, t0, a)
    for i in range(n_res):
        occ[i] = res_init[i]
        peak[i] = res_init[i]
    rs = 0
    nb = 0
    done = 0
    total_cost = 0.0
    while hs > 0:
        t, a, hs = _hpop(heap_t, heap_v, hs)
        # give back what was released up to t
        while rs > 0 and rel_t[0] <= t:
            _, v, rs = _hpop(rel_t, rel_v, rs)
            occ[v >> 20] -= v & 0xFFFFF
        fits = True
        for e in range(claim_ptr[a], claim_ptr[a + 1]):
            if occ[claim_res[e]] + claim_amt[e] > res_cap[claim_res[e]]:
                fits = False
                break
        if not fits:
            if rs > 0:
                hs = _hpush(heap_t, heap_v, hs, rel_t[0], a)  # wait for the next release
            else:
                blocked[nb] = a
                nb += 1
            continue
        for e in range(claim_ptr[a], claim_ptr[a + 1]):
            j = claim_res[e]
            occ[j] += claim_amt[e]
            if occ[j] > peak[j]:
                peak[j] = occ[j]
        r = robot_of[a]
        k = pos_of[a]
        tr = out_travel[a]
        if tr == math.inf:
            status = UNREACHABLE
        out_start[a] = t
        f = t + dur[a, r]
        out_finish[a] = f
        c = cost[a, r] + tr * power[r] / 1000.0
        out_cost[a] = c
        total_cost += c
        done += 1
        for e in range(release_ptr[a], release_ptr[a + 1]):
            rs = _hpush(rel_t, rel_v, rs, f, (release_res[e] << 20) | release_amt[e])
            # blocked claims get another chance when this release happens
            for i in range(nb):
                hs = _hpush(heap_t, heap_v, hs, f, blocked[i])
            nb = 0
        # release the route successor and the chosen precedence successors
        if k + 1 < route_ptr[r + 1]:
            b = route_act[k + 1]
            indeg[b] -= 1
            if indeg[b] == 0:
                tb = _earliest(b, route_ptr, route_act, at, to, loc_xy, dist, speed,
                               start_loc, pred_ptr, pred_idx, mark, robot_of, pos_of,
                               out_finish, out_travel, available, earliest)
                hs = _hpush(heap_t, heap_v, hs, tb, b)
        for e in range(succ_ptr[a], succ_ptr[a + 1]):
            b = succ_idx[e]
            if mark[b] != 0:
                indeg[b] -= 1
                if indeg[b] == 0:
                    tb = _earliest(b, route_ptr, route_act, at, to, loc_xy, dist, speed,
                                   start_loc, pred_ptr, pred_idx, mark, robot_of, pos_of,
                                   out_finish, out_travel, available, earliest)
                    hs = _hpush(heap_t, heap_v, hs, tb, b)
    makespan = 0.0
    if done < n:
        status = RESOURCE_DEADLOCK if nb > 0 else DEADLOCK
    else:
        for r in range(n_r):
            lo = route_ptr[r]
            hi = route_ptr[r + 1]
            if hi > lo:
                last = route_act[hi - 1]
                f = out_finish[last]
                loc = to[last]
            else:
                f = available[r]
                loc = start_loc[r]
            if end_loc[r] >= 0:
                tr = _travel(r, loc, end_loc[r], loc_xy, dist, speed)
                if tr == math.inf:
                    status = UNREACHABLE
                f += tr
                total_cost += tr * power[r] / 1000.0
            if f > makespan:
                makespan = f
    for k in range(n):
        mark[route_act[k]] = 0
    if status != OK:
        return status, math.inf, math.inf
    return OK, makespan, total_cost


@njit(cache=True)
def _ancestors(x, pred_ptr, pred_idx, chosen, seen, stack):  # type: ignore[no-untyped-def]
    """Mark in ``seen`` (value 1) the chosen actions reachable from x along the CSR edges."""
    top = 0
    stack[top] = x
    top += 1
    count = 0
    while top > 0:
        top -= 1
        v = stack[top]
        for e in range(pred_ptr[v], pred_ptr[v + 1]):
            u = pred_idx[e]
            if chosen[u] != 0 and seen[u] == 0:
                seen[u] = 1
                count += 1
                stack[top] = u
                top += 1
    return count


@njit(cache=True)
def insertion_kernel(route_ptr, route_act, x, allowed, w_mk, w_cost, P, S, W, max_pos):  # type: ignore[no-untyped-def]
    """Best feasible place for action x (not in the routes) over the robots in ``allowed``.

    The positions tried on robot r lie in the feasibility window: after the last transitive
    predecessor of x on r and before its first transitive successor on r (over the chosen
    actions); a candidate that still deadlocks through other robots, or on a resource, is
    rejected by the schedule. Returns (robot, position in route, makespan, cost), robot -1
    if none fits. With ``max_pos`` > 0 a window longer than that is sampled at an even
    stride (its last place always tried), which keeps large missions tractable.
    """
    # named by unpacking the plain tuples (ProblemArrays / InsertScratch order)
    (dur, _cost, _at, _to, _loc_xy, _dist, _speed, _power, _start_loc, _end_loc, pred_ptr,
     pred_idx, succ_ptr, succ_idx, _res_cap, _claim_ptr, _claim_res, _claim_amt, _release_ptr,
     _release_res, _release_amt, _load, _payload, _available, _earliest, _res_init) = P
    chosen, anc, desc, stack, cand_ptr, cand_act = W
    n_r = route_ptr.shape[0] - 1
    n = route_ptr[n_r]
    for k in range(n):
        chosen[route_act[k]] = 1
    chosen[x] = 1
    _ancestors(x, pred_ptr, pred_idx, chosen, anc, stack)
    _ancestors(x, succ_ptr, succ_idx, chosen, desc, stack)
    best_r = -1
    best_p = -1
    best_s = math.inf
    best_mk = math.inf
    best_c = math.inf
    for r in range(n_r):
        if allowed[r] == 0 or math.isnan(dur[x, r]):
            continue
        lo_k = route_ptr[r]
        hi_k = route_ptr[r + 1]
        lo = 0
        hi = hi_k - lo_k
        for k in range(lo_k, hi_k):
            if anc[route_act[k]] != 0:
                lo = k - lo_k + 1
        for k in range(hi_k - 1, lo_k - 1, -1):
            if desc[route_act[k]] != 0:
                hi = k - lo_k
        if lo > hi:
            continue
        stride = 1
        if max_pos > 0 and hi - lo + 1 > max_pos:
            stride = (hi - lo + max_pos) // max_pos
        n_try = (hi - lo) // stride + 1
        for t in range(n_try):
            # every place in order, or (sampled) from the window's end backwards
            p = lo + t if stride == 1 else hi - t * stride
            # candidate routes: x inserted at position p of robot r
            for rr in range(n_r + 1):
                cand_ptr[rr] = route_ptr[rr] + (1 if rr > r else 0)
            j = 0
            for k in range(n + 1):
                if k == lo_k + p:
                    cand_act[j] = x
                    j += 1
                if k < n:
                    cand_act[j] = route_act[k]
                    j += 1
            st, mk, c = schedule_kernel(cand_ptr, cand_act[: n + 1], P, S)
            if st != 0:
                continue
            s = w_mk * mk + w_cost * c
            if s < best_s - 1e-12 or (abs(s - best_s) <= 1e-12 and mk + c < best_mk + best_c):
                best_s = s
                best_r = r
                best_p = p
                best_mk = mk
                best_c = c
    for k in range(n):
        a = route_act[k]
        chosen[a] = 0
        anc[a] = 0
        desc[a] = 0
    chosen[x] = 0
    anc[x] = 0
    desc[x] = 0
    return best_r, best_p, best_mk, best_c


SWAP, MOVE, REVERSE = 0, 1, 2


@njit(cache=True)
def route_move_kernel(route_ptr, route_act, r, kind, moves_i, moves_j, budget, w_mk, w_cost,  # type: ignore[no-untyped-def]
                      best, P, S, cand_act):
    """First improving move on robot r's route, in the order given (the caller shuffles).

    A move (i, j) is a swap of positions i and j (``SWAP``), a move of the action at i to
    position j (``MOVE``) or the reversal of positions i..j (``REVERSE``). Each candidate is
    scheduled in full; deadlocking ones are skipped. Returns (move index or -1, score,
    makespan, cost, candidates tried). Running the loop here instead of in Python saves the
    flattening and call overhead of every candidate.
    """
    n = route_ptr[route_ptr.shape[0] - 1]
    lo = route_ptr[r]
    for k in range(n):
        cand_act[k] = route_act[k]
    tried = 0
    for m in range(moves_i.shape[0]):
        if tried >= budget:
            break
        i = lo + moves_i[m]
        j = lo + moves_j[m]
        if kind == 0:
            cand_act[i], cand_act[j] = cand_act[j], cand_act[i]
        elif kind == 1:
            x = cand_act[i]
            if j > i:
                for k in range(i, j):
                    cand_act[k] = cand_act[k + 1]
            else:
                for k in range(i, j, -1):
                    cand_act[k] = cand_act[k - 1]
            cand_act[j] = x
        else:
            a, b = i, j
            while a < b:
                cand_act[a], cand_act[b] = cand_act[b], cand_act[a]
                a += 1
                b -= 1
        st, mk, c = schedule_kernel(route_ptr, cand_act[:n], P, S)
        tried += 1
        lo_k = min(i, j)
        hi_k = max(i, j)
        for k in range(lo_k, hi_k + 1):
            cand_act[k] = route_act[k]
        if st == 0:
            sc = w_mk * mk + w_cost * c
            if sc < best - 1e-12:
                return m, sc, mk, c, tried
    return -1, best, 0.0, 0.0, tried


class ProblemArrays(NamedTuple):
    """The problem's arrays as the kernels read them (a numba-typed named tuple)."""

    dur: np.ndarray  # (A, R) duration, NaN where the robot cannot
    cost: np.ndarray  # (A, R) energy (kJ), 0 where the robot cannot
    at: np.ndarray  # (A,) location where the action starts
    to: np.ndarray  # (A,) location where it leaves the robot
    loc_xy: np.ndarray
    dist: np.ndarray  # (L, L) or (0, 0): euclidean
    speed: np.ndarray
    power: np.ndarray
    start_loc: np.ndarray
    end_loc: np.ndarray  # -1: no return
    pred_ptr: np.ndarray
    pred_idx: np.ndarray
    succ_ptr: np.ndarray
    succ_idx: np.ndarray
    res_cap: np.ndarray  # empty: no location capacities (the plain kernel)
    claim_ptr: np.ndarray
    claim_res: np.ndarray
    claim_amt: np.ndarray
    release_ptr: np.ndarray
    release_res: np.ndarray
    release_amt: np.ndarray
    load: np.ndarray
    payload: np.ndarray
    available: np.ndarray
    earliest: np.ndarray
    res_init: np.ndarray


class Scratch(NamedTuple):
    """Scratch and output buffers of one evaluator (``mark`` all zero between calls)."""

    mark: np.ndarray
    indeg: np.ndarray
    queue: np.ndarray
    robot_of: np.ndarray
    pos_of: np.ndarray
    start: np.ndarray
    finish: np.ndarray
    travel: np.ndarray
    cost: np.ndarray
    heap_t: np.ndarray  # event heap
    heap_v: np.ndarray
    rel_t: np.ndarray  # release heap
    rel_v: np.ndarray
    occ: np.ndarray  # occupancy per location with a capacity
    peak: np.ndarray
    load_peak: np.ndarray
    blocked: np.ndarray


class InsertScratch(NamedTuple):
    """Buffers of the insertion kernel: marks, a DFS stack and the candidate routes."""

    chosen: np.ndarray
    anc: np.ndarray
    desc: np.ndarray
    stack: np.ndarray
    cand_ptr: np.ndarray
    cand_act: np.ndarray


#: a genotype: one route per robot (the robot's actions, in order), frozen so that it hashes
Routes = tuple[tuple[int, ...], ...]
#: what the evaluator takes: any routes, frozen or not
RouteLists = Sequence[Sequence[int]]


@dataclass
class ScheduleEntry:
    action: int
    robot: int
    start: float
    finish: float
    travel: float
    cost: float


@dataclass
class Schedule:
    """The phenotype of a genotype: times per action, makespan and total cost."""

    status: int
    makespan: float
    cost: float
    routes: list[list[int]]
    start: np.ndarray
    finish: np.ndarray
    travel: np.ndarray
    entry_cost: np.ndarray
    #: highest occupancy of each location with a capacity (problem.res_names order)
    peak_occupancy: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int32))
    #: highest load each robot carries
    peak_load: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def feasible(self) -> bool:
        return self.status == OK

    @property
    def reason(self) -> str:
        return STATUS_TEXT.get(self.status, "unknown")

    def entries(self, robot: int) -> list[ScheduleEntry]:
        return [
            ScheduleEntry(a, robot, float(self.start[a]), float(self.finish[a]),
                          float(self.travel[a]), float(self.entry_cost[a]))
            for a in self.routes[robot]
        ]


class Evaluator:
    """Evaluates genotypes of one problem, reusing its scratch buffers (not thread-safe)."""

    def __init__(self, problem: Problem) -> None:
        p = problem
        self.problem = p
        n_a = p.n_actions
        n_rel = int(p.release_res.size) + 1
        #: the problem's arrays by name (``ProblemArrays``); the kernels get plain tuples
        self.arrays = ProblemArrays(
            p.duration, np.nan_to_num(p.cost, nan=0.0),
            p.at, p.to, p.loc_xy, p.dist, p.speed, p.power, p.start, p.end,
            p.pred_ptr, p.pred_idx, p.succ_ptr, p.succ_idx,
            p.res_cap, p.claim_ptr, p.claim_res, p.claim_amt,
            p.release_ptr, p.release_res, p.release_amt,
            p.load if p.load.size else np.zeros(n_a),
            p.payload if p.payload.size else np.full(p.n_robots, np.inf),
            p.available if p.available.size else np.zeros(p.n_robots),
            p.earliest if p.earliest.size else np.zeros(n_a),
            p.res_init if p.res_init.size == p.res_cap.size else np.zeros(p.res_cap.size, np.int32),
        )
        self._P = tuple(self.arrays)
        self.start = np.zeros(n_a)
        self.finish = np.zeros(n_a)
        self.travel = np.zeros(n_a)
        self.entry_cost = np.zeros(n_a)
        self.peak = np.zeros(max(p.res_cap.size, 1), np.int32)
        self.load_peak = np.zeros(p.n_robots)
        self.scratch = Scratch(
            np.zeros(n_a, np.int8), np.zeros(n_a, np.int32), np.zeros(n_a + 1, np.int32),
            np.zeros(n_a, np.int32), np.zeros(n_a + 1, np.int32),
            self.start, self.finish, self.travel, self.entry_cost,
            np.zeros(n_a + 1), np.zeros(n_a + 1, np.int64),
            np.zeros(n_rel), np.zeros(n_rel, np.int64),
            np.zeros(max(p.res_cap.size, 1), np.int32),
            self.peak, self.load_peak, np.zeros(n_a + 1, np.int32),
        )
        self._S = tuple(self.scratch)
        self.insert_scratch = InsertScratch(
            np.zeros(n_a, np.int8), np.zeros(n_a, np.int8), np.zeros(n_a, np.int8),
            np.zeros(n_a + 1, np.int32), np.zeros(p.n_robots + 1, np.int32),
            np.zeros(n_a + 1, np.int32),
        )
        self._I = tuple(self.insert_scratch)
        self._all_robots = np.ones(p.n_robots, np.int8)
        self.evaluations = 0
        #: insertion tries at most this many places per robot (0: all) once the routes hold
        #: more than ``sample_above`` actions: trying every place of every route is cubic in
        #: the plan's size
        self.max_positions = 64
        self.sample_above = 1000
        w_q, w_m, w_c = p.criteria
        if w_m + w_c <= 0:
            w_m = w_c = 0.5
        m_ref, c_ref = reference_scales(p)
        # a tiny weight on each objective breaks ties towards the cheaper / faster plan
        self.weights = ((w_m + 1e-6) / m_ref, (w_c + 1e-6) / c_ref)

    def flatten(self, routes: RouteLists) -> tuple[np.ndarray, np.ndarray]:
        ptr = np.zeros(len(routes) + 1, np.int32)
        ptr[1:] = np.cumsum([len(r) for r in routes])
        act = np.fromiter((a for r in routes for a in r), np.int32, count=int(ptr[-1]))
        return ptr, act

    def _run(self, ptr: np.ndarray, act: np.ndarray) -> tuple[int, float, float]:
        self.evaluations += 1
        st, mk, c = schedule_kernel(ptr, act, self._P, self._S)
        return int(st), float(mk), float(c)

    def evaluate(self, routes: RouteLists) -> tuple[int, float, float]:
        """(status, makespan, cost) of a genotype; status OK (0) when it is a valid order."""
        if len(routes) != self.problem.n_robots:
            raise ValueError(f"{len(routes)} routes for {self.problem.n_robots} robots")
        ptr, act = self.flatten(routes)
        if act.size and (act.min() < 0 or act.max() >= self.problem.n_actions):
            return DUPLICATE, math.inf, math.inf
        return self._run(ptr, act)

    def schedule(self, routes: RouteLists) -> Schedule:
        st, mk, c = self.evaluate(routes)
        n_res = self.problem.res_cap.size
        return Schedule(
            st, mk, c, [list(map(int, r)) for r in routes], self.start.copy(),
            self.finish.copy(), self.travel.copy(), self.entry_cost.copy(),
            self.peak[:n_res].copy(), self.load_peak.copy(),
        )

    def best_insertion(
        self, routes: RouteLists, action: int, robots: Sequence[int] | None = None
    ) -> tuple[int, int, float, float]:
        """Best feasible (robot, position, makespan, cost) for ``action``; robot -1 if none."""
        ptr, act = self.flatten(routes)
        if robots is None:
            allowed = self._all_robots
        else:
            allowed = np.zeros(self.problem.n_robots, np.int8)
            allowed[list(robots)] = 1
        w_mk, w_c = self.weights
        max_pos = self.max_positions if act.size > self.sample_above else 0
        cap = max_pos or 1 << 30
        n_cand = sum(
            min(len(r) + 1, cap) for i, r in enumerate(routes)
            if allowed[i] and self.problem.capable[action, i]
        )
        self.evaluations += n_cand
        r, p, mk, c = insertion_kernel(ptr, act, action, allowed, w_mk, w_c, self._P, self._S,
                                       self._I, max_pos)
        return int(r), int(p), float(mk), float(c)

    def first_route_move(
        self, routes: RouteLists, robot: int, kind: int, moves: np.ndarray, best: float,
        budget: int,
    ) -> tuple[int, float, int]:
        """First move of ``moves`` ((m, 2) array of (i, j)) on ``robot``'s route that scores
        below ``best``: (move index or -1, its score, candidates tried)."""
        ptr, act = self.flatten(routes)
        w_mk, w_c = self.weights
        m, sc, _, _, tried = route_move_kernel(
            ptr, act, robot, kind, moves[:, 0].copy(), moves[:, 1].copy(), budget, w_mk, w_c,
            best, self._P, self._S, self.insert_scratch.cand_act,
        )
        self.evaluations += int(tried)
        return int(m), float(sc), int(tried)

    def score(self, makespan: float, cost: float) -> float:
        """The criteria-weighted scalar used to rank insertions (lower is better)."""
        return self.weights[0] * makespan + self.weights[1] * cost


def reference_scales(p: Problem) -> tuple[float, float]:
    """Typical makespan and cost of the mission, so that weights compare like with like.

    Makespan scale: the mean work per robot (mean duration of every doable action over the
    robots able to do it, summed, over the robot count); cost scale: the summed mean cost.
    Both over all doable actions, which overstates both alike for XOR trees; only their
    ratio matters when ranking.
    """
    doable = p.capable.any(axis=1)
    with np.errstate(invalid="ignore"):
        mean_d = np.nanmean(np.where(p.capable, p.duration, np.nan)[doable], axis=1)
        mean_c = np.nanmean(np.where(p.capable, p.cost, np.nan)[doable], axis=1)
    m_ref = max(float(mean_d.sum()) / max(p.n_robots, 1), 1e-3)
    c_ref = max(float(mean_c.sum()), 1e-3)
    return m_ref, c_ref
