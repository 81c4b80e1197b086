"""Numba kernels of the job shop's tabu walk (:mod:`agents.search.jobshop_moves`).

A job shop's plan is a disjunctive graph: each operation (action) on one machine (robot),
machine arcs between neighbours of a machine's sequence, job arcs from the precedence.
``heads_tails`` gives every operation's head ``r`` (earliest start) and tail ``q`` (longest
path after its end) in O(n + e), or -1 when the sequences make a cycle. A move is scored
by an estimate from the heads and tails, in O(length of what it moves) (Dell'Amico and
Trubian 1993, Balas and Vazacopoulos 1998 for moves inside a machine; Mastrolilli and
Gambardella 2000 for an operation put on another machine); only the chosen move is
evaluated exactly (the next step's ``heads_tails``).

The arrays (``n`` operations, ``M`` machines), grouped as plain tuples like
:mod:`mission.schedule.kernels`:

* ``shop = (p, pp_ptr, pp_idx, ps_ptr, ps_idx, release, avail)``: ``p[i, k]`` the duration
  of operation i on machine k (inf where k cannot do it), the job arcs as CSR (local
  indices), release times per operation, machine availability;
* ``sol = (seq, cnt, mach, pos, pc)``: machine k's sequence ``seq[k, :cnt[k]]``, each
  operation's machine and position (-1 when taken out), and its duration there.
"""

from __future__ import annotations

import numpy as np
from numba import njit

INTRA = 0  # a move inside a machine's sequence (N5 / N7)
REASSIGN = 1  # an operation put on another machine

#: the walk's counters (``stats`` array), in this order
STATS = ("steps", "intra", "reassign", "best_intra", "best_reassign", "cycles", "no_move")


@njit(cache=True)
def rand_u(state):  # type: ignore[no-untyped-def]
    """xorshift64*: a uniform in [0, 1); ``state`` a one-element uint64 array."""
    x = state[0]
    x ^= x >> np.uint64(12)
    x ^= x << np.uint64(25)
    x ^= x >> np.uint64(27)
    state[0] = x
    y = x * np.uint64(2685821657736338717)
    return float(y >> np.uint64(11)) / 9007199254740992.0


@njit(cache=True)
def heads_tails(shop, sol, r, q, order, indeg):  # type: ignore[no-untyped-def]
    """Heads and tails of the disjunctive graph; returns the makespan, or -1.0 on a cycle.
    An operation taken out (machine -1) keeps its job arcs with duration ``pc`` (0)."""
    p, pp_ptr, pp_idx, ps_ptr, ps_idx, release, avail = shop
    seq, cnt, mach, pos, pc = sol
    n = pc.shape[0]
    head = 0
    tail = 0
    for i in range(n):
        d = pp_ptr[i + 1] - pp_ptr[i]
        if mach[i] >= 0 and pos[i] > 0:
            d += 1
        indeg[i] = d
        if d == 0:
            order[tail] = i
            tail += 1
    while head < tail:
        i = order[head]
        head += 1
        t = release[i]
        m = mach[i]
        if m >= 0:
            if pos[i] > 0:
                prev = seq[m, pos[i] - 1]
                if r[prev] + pc[prev] > t:
                    t = r[prev] + pc[prev]
            elif avail[m] > t:
                t = avail[m]
        for e in range(pp_ptr[i], pp_ptr[i + 1]):
            j = pp_idx[e]
            if r[j] + pc[j] > t:
                t = r[j] + pc[j]
        r[i] = t
        if m >= 0 and pos[i] + 1 < cnt[m]:
            nx = seq[m, pos[i] + 1]
            indeg[nx] -= 1
            if indeg[nx] == 0:
                order[tail] = nx
                tail += 1
        for e in range(ps_ptr[i], ps_ptr[i + 1]):
            j = ps_idx[e]
            indeg[j] -= 1
            if indeg[j] == 0:
                order[tail] = j
                tail += 1
    if tail < n:
        return -1.0
    cmax = 0.0
    for h in range(n - 1, -1, -1):
        i = order[h]
        t = 0.0
        m = mach[i]
        if m >= 0 and pos[i] + 1 < cnt[m]:
            nx = seq[m, pos[i] + 1]
            t = q[nx] + pc[nx]
        for e in range(ps_ptr[i], ps_ptr[i + 1]):
            j = ps_idx[e]
            if q[j] + pc[j] > t:
                t = q[j] + pc[j]
        q[i] = t
        if r[i] + pc[i] > cmax:
            cmax = r[i] + pc[i]
    return cmax


@njit(cache=True)
def critical_path(shop, sol, r, q, cmax, path, state):  # type: ignore[no-untyped-def]
    """One critical path (first operation first) into ``path``; returns its length. Ties
    between a machine and a job predecessor (or between ends) are broken at random."""
    p, pp_ptr, pp_idx, ps_ptr, ps_idx, release, avail = shop
    seq, cnt, mach, pos, pc = sol
    n = pc.shape[0]
    eps = 1e-9 * max(1.0, cmax)
    cur = -1
    seen = 0
    for i in range(n):
        if abs(r[i] + pc[i] - cmax) <= eps:
            seen += 1
            if rand_u(state) * seen < 1.0:
                cur = i
    length = 0
    while cur >= 0 and length < n:
        path[length] = cur
        length += 1
        nxt = -1
        seen = 0
        m = mach[cur]
        if m >= 0 and pos[cur] > 0:
            prev = seq[m, pos[cur] - 1]
            if abs(r[prev] + pc[prev] - r[cur]) <= eps:
                nxt = prev
                seen = 1
        for e in range(pp_ptr[cur], pp_ptr[cur + 1]):
            j = pp_idx[e]
            if abs(r[j] + pc[j] - r[cur]) <= eps and pc[j] + r[j] > 0.0:
                seen += 1
                if rand_u(state) * seen < 1.0:
                    nxt = j
        cur = nxt
    for a in range(length // 2):  # first operation first
        path[a], path[length - 1 - a] = path[length - 1 - a], path[a]
    return length


@njit(cache=True)
def relocate(shop, sol, v, k, t):  # type: ignore[no-untyped-def]
    """Operation v out of its sequence and into machine k's at index t (of k's sequence
    without v): a move inside a machine (k its own) or onto another machine."""
    take_out(sol, v)
    put_back(shop, sol, v, k, t)


@njit(cache=True)
def take_out(sol, v):  # type: ignore[no-untyped-def]
    """Operation v out of its machine's sequence (machine -1, duration 0); returns the
    machine it was on (put it back with ``put_back``)."""
    seq, cnt, mach, pos, pc = sol
    m = mach[v]
    for s in range(pos[v], cnt[m] - 1):
        seq[m, s] = seq[m, s + 1]
        pos[seq[m, s]] = s
    cnt[m] -= 1
    mach[v] = -1
    pos[v] = -1
    pc[v] = 0.0
    return m


@njit(cache=True)
def put_back(shop, sol, v, m, t):  # type: ignore[no-untyped-def]
    seq, cnt, mach, pos, pc = sol
    for s in range(cnt[m], t, -1):
        seq[m, s] = seq[m, s - 1]
        pos[seq[m, s]] = s
    seq[m, t] = v
    pos[v] = t
    mach[v] = m
    cnt[m] += 1
    pc[v] = shop[0][v, m]


@njit(cache=True)
def intra_estimate(shop, sol, r, q, m, i, j, tmp, heads):  # type: ignore[no-untyped-def]
    """Estimated makespan of moving machine m's operation at index i to index j: the
    longest path through the moved segment, heads recomputed forward from the segment's
    machine predecessor and the job predecessors, tails backward (old values outside)."""
    p, pp_ptr, pp_idx, ps_ptr, ps_idx, release, avail = shop
    seq, cnt, mach, pos, pc = sol
    a = min(i, j)
    b = max(i, j)
    length = b - a + 1
    if i < j:
        for s in range(length - 1):
            tmp[s] = seq[m, a + 1 + s]
        tmp[length - 1] = seq[m, i]
    else:
        tmp[0] = seq[m, i]
        for s in range(1, length):
            tmp[s] = seq[m, a + s - 1]
    end = avail[m]
    if a > 0:
        end = r[seq[m, a - 1]] + pc[seq[m, a - 1]]
    for s in range(length):
        x = tmp[s]
        t = max(end, release[x])
        for e in range(pp_ptr[x], pp_ptr[x + 1]):
            y = pp_idx[e]
            if r[y] + pc[y] > t:
                t = r[y] + pc[y]
        heads[s] = t
        end = t + pc[x]
    nxt = 0.0
    if b + 1 < cnt[m]:
        nxt = q[seq[m, b + 1]] + pc[seq[m, b + 1]]
    est = 0.0
    for s in range(length - 1, -1, -1):
        x = tmp[s]
        t = nxt
        for e in range(ps_ptr[x], ps_ptr[x + 1]):
            y = ps_idx[e]
            if q[y] + pc[y] > t:
                t = q[y] + pc[y]
        if heads[s] + pc[x] + t > est:
            est = heads[s] + pc[x] + t
        nxt = t + pc[x]
    return est


@njit(cache=True)
def intra_acyclic(shop, sol, r, q, m, i, j):  # type: ignore[no-untyped-def]
    """Balas and Vazacopoulos's sufficient condition for a move inside a critical block to
    keep the graph acyclic (positive durations): u forward after v when no job successor
    of u has a longer tail than v's end, v backward before u when no job predecessor of v
    ends after u. Neighbours' swaps on a critical path pass unless a job arc joins them
    too (a job visiting a machine twice in a row)."""
    p, pp_ptr, pp_idx, ps_ptr, ps_idx, release, avail = shop
    seq, cnt, mach, pos, pc = sol
    if abs(i - j) == 1:  # the swap of u before v: unless v is u's job successor too
        u = seq[m, min(i, j)]
        v = seq[m, max(i, j)]
        for e in range(ps_ptr[u], ps_ptr[u + 1]):
            if ps_idx[e] == v:
                return False
        return True
    if i < j:
        u = seq[m, i]
        v = seq[m, j]
        for e in range(ps_ptr[u], ps_ptr[u + 1]):
            y = ps_idx[e]
            if q[y] + pc[y] > q[v] + pc[v]:
                return False
        return True
    v = seq[m, i]
    u = seq[m, j]
    for e in range(pp_ptr[v], pp_ptr[v + 1]):
        y = pp_idx[e]
        if r[y] + pc[y] > r[u] + pc[u]:
            return False
    return True


@njit(cache=True)
def intra_tabu(sol, tabu, it, m, i, j):  # type: ignore[no-untyped-def]
    """Whether moving index i to j on machine m puts back an order made tabu: moved
    forward, the jumped operations come before it (``tabu[x, v]``: x before v is tabu)."""
    seq = sol[0]
    v = seq[m, i]
    if i < j:
        for s in range(i + 1, j + 1):
            if tabu[seq[m, s], v] >= it:
                return True
    else:
        for s in range(j, i):
            if tabu[v, seq[m, s]] >= it:
                return True
    return False


@njit(cache=True)
def mark_tabu(sol, tabu, m, i, j, until):  # type: ignore[no-untyped-def]
    """After moving index i to j on machine m (before applying it): the order it breaks
    becomes tabu (v back before the operations it jumped forward over, or after those it
    jumped back over)."""
    seq = sol[0]
    v = seq[m, i]
    if i < j:
        for s in range(i + 1, j + 1):
            tabu[v, seq[m, s]] = until
    else:
        for s in range(j, i):
            tabu[seq[m, s], v] = until


@njit(cache=True)
def forbid_intra(sol, tabu, m, i, j, until):  # type: ignore[no-untyped-def]
    """Make the move of index i to j on machine m tabu (the order it would create)."""
    seq = sol[0]
    v = seq[m, i]
    if i < j:
        for s in range(i + 1, j + 1):
            tabu[seq[m, s], v] = until
    else:
        for s in range(j, i):
            tabu[v, seq[m, s]] = until


@njit(cache=True)
def reach(shop, sol, v, mark, stamp, stack, forward):  # type: ignore[no-untyped-def]
    """Mark (with ``stamp``) every operation reachable from v (``forward``) or reaching v,
    over job and machine arcs."""
    p, pp_ptr, pp_idx, ps_ptr, ps_idx, release, avail = shop
    seq, cnt, mach, pos, pc = sol
    top = 0
    stack[top] = v
    top += 1
    mark[v] = stamp
    while top > 0:
        top -= 1
        x = stack[top]
        m = mach[x]
        if forward:
            lo = ps_ptr[x]
            hi = ps_ptr[x + 1]
            if m >= 0 and pos[x] + 1 < cnt[m]:
                y = seq[m, pos[x] + 1]
                if mark[y] != stamp:
                    mark[y] = stamp
                    stack[top] = y
                    top += 1
        else:
            lo = pp_ptr[x]
            hi = pp_ptr[x + 1]
            if m >= 0 and pos[x] > 0:
                y = seq[m, pos[x] - 1]
                if mark[y] != stamp:
                    mark[y] = stamp
                    stack[top] = y
                    top += 1
        for e in range(lo, hi):
            y = ps_idx[e] if forward else pp_idx[e]
            if mark[y] != stamp:
                mark[y] = stamp
                stack[top] = y
                top += 1


@njit(cache=True)
def consider(rec, est, kind, v, k, i, t, state):  # type: ignore[no-untyped-def]
    """Keep the better of ``rec`` (est, kind, v, k, i, t, ties) and this move; equal
    estimates are drawn among at random (reservoir)."""
    if est < rec[0] - 1e-9:
        rec[6] = 1.0
    elif est <= rec[0] + 1e-9:
        rec[6] += 1.0
        if rand_u(state) * rec[6] >= 1.0:
            return
    else:
        return
    rec[0] = est
    rec[1] = kind
    rec[2] = v
    rec[3] = k
    rec[4] = i
    rec[5] = t


@njit(cache=True)
def block_moves(shop, sol, r, q, m, lo, hi, n7, tabu, it, bestmk, adm, tab, tmp, hd,
                state):  # type: ignore[no-untyped-def]
    """Score the N5 (or N7) moves of machine m's critical block lo..hi."""
    seq = sol[0]
    for c in range(4 * (hi - lo + 1)):
        # (i, j): N5's two swaps first, then N7's moves to and from the block's ends
        if c == 0:
            i, j = lo, lo + 1
        elif c == 1:
            i, j = hi - 1, hi
            if i == lo:
                continue
        elif not n7:
            break
        else:
            d = c - 2
            span = hi - lo + 1
            kind = d // span
            u = lo + d % span
            if kind == 0:  # interior to the front
                i, j = u, lo
            elif kind == 1:  # interior to the back
                i, j = u, hi
            else:  # the front (kind 2) or the back (3) to the interior
                i = lo if kind == 2 else hi
                j = u
            if i == j or abs(i - j) == 1 or (kind < 2 and (u == lo or u == hi)):
                continue
        if not intra_acyclic(shop, sol, r, q, m, i, j):
            continue
        est = intra_estimate(shop, sol, r, q, m, i, j, tmp, hd)
        if intra_tabu(sol, tabu, it, m, i, j) and est >= bestmk - 1e-9:
            consider(tab, est, INTRA, seq[m, i], m, i, j, state)
        else:
            consider(adm, est, INTRA, seq[m, i], m, i, j, state)


@njit(cache=True)
def window(sol, k, mark, stamp):  # type: ignore[no-untyped-def]
    """The places t (v before machine k's t-th operation) that close no cycle: after every
    operation marked ``stamp`` (they reach v), before every one marked ``stamp + 1`` (v
    reaches them). Returns (first, last) place; first > last if none."""
    seq, cnt = sol[0], sol[1]
    lo_t = 0
    hi_t = cnt[k]
    for s in range(cnt[k]):
        x = seq[k, s]
        if mark[x] == stamp:
            lo_t = s + 1
        elif mark[x] == stamp + 1 and hi_t == cnt[k]:
            hi_t = s
    return lo_t, hi_t


@njit(cache=True)
def place_estimate(shop, sol, r2, q2, cm2, v, k, t):  # type: ignore[no-untyped-def]
    """Makespan of v (taken out: ``r2``, ``q2``, ``cm2`` the heads, tails and makespan
    without it) put at place t of machine k: the longest path through v, or the graph
    without v. Exact where the place closes no cycle."""
    p, avail = shop[0], shop[6]
    seq, cnt, pc = sol[0], sol[1], sol[4]
    rr = avail[k] if t == 0 else r2[seq[k, t - 1]] + pc[seq[k, t - 1]]
    rr = max(rr, r2[v])
    qq = 0.0 if t == cnt[k] else q2[seq[k, t]] + pc[seq[k, t]]
    qq = max(qq, q2[v])
    return max(cm2, rr + p[v, k] + qq)


@njit(cache=True)
def reassign_moves(shop, sol, v, tabu_m, it, bestmk, adm, tab, r2, q2, order, indeg,
                   mark, stamp, stack, state):  # type: ignore[no-untyped-def]
    """Score operation v at every place on every other machine that can do it, where it
    closes no cycle (after every operation that reaches it, before every one it reaches):
    Mastrolilli and Gambardella's estimate from the heads and tails of the graph without v."""
    p, pp_ptr, pp_idx, ps_ptr, ps_idx, release, avail = shop
    seq, cnt, mach, pos, pc = sol
    m0 = mach[v]
    i0 = pos[v]
    take_out(sol, v)
    cm2 = heads_tails(shop, sol, r2, q2, order, indeg)
    reach(shop, sol, v, mark, stamp, stack, False)  # what reaches v: stamp
    reach(shop, sol, v, mark, stamp + 1, stack, True)  # what v reaches: stamp + 1
    for k in range(p.shape[1]):
        if k == m0 or not np.isfinite(p[v, k]):
            continue
        lo_t, hi_t = window(sol, k, mark, stamp)
        for t in range(lo_t, hi_t + 1):
            est = place_estimate(shop, sol, r2, q2, cm2, v, k, t)
            if tabu_m[v, k] >= it and est >= bestmk - 1e-9:
                consider(tab, est, REASSIGN, v, k, i0, t, state)
            else:
                consider(adm, est, REASSIGN, v, k, i0, t, state)
    put_back(shop, sol, v, m0, i0)


@njit(cache=True)
def walk(shop, sol, tabu, tabu_m, best, ctrl, bestmk, iters, idle, ten_lo, ten_hi,  # type: ignore[no-untyped-def]
         n7, state, stats):
    """The tabu walk: up to ``iters`` steps, ending ``idle`` steps after the walk's last new
    best (``ctrl = [step, last best step]``, ``bestmk[0]`` its makespan, ``best`` its
    (seq, cnt, mach)), all kept by the caller across calls. Each step takes the best
    estimated non-tabu move (a tabu one when it beats the best), or the best tabu move when
    every move is tabu. Returns the current makespan, or -1.0 if ``sol`` has a cycle."""
    p = shop[0]
    seq, cnt, mach, pos, pc = sol
    bseq, bcnt, bmach = best
    n = pc.shape[0]
    r = np.zeros(n)
    q = np.zeros(n)
    r2 = np.zeros(n)
    q2 = np.zeros(n)
    order = np.zeros(n, np.int64)
    indeg = np.zeros(n, np.int64)
    path = np.zeros(n, np.int64)
    tmp = np.zeros(n, np.int64)
    hd = np.zeros(n)
    mark = np.zeros(n, np.int64)
    stack = np.zeros(n, np.int64)
    adm = np.zeros(7)
    tab = np.zeros(7)
    flexible = np.zeros(n, np.bool_)
    for i in range(n):
        flexible[i] = np.isfinite(p[i]).sum() > 1
    cmax = heads_tails(shop, sol, r, q, order, indeg)
    if cmax < 0.0:
        return -1.0
    it = ctrl[0]
    last = ctrl[1]
    first = it
    stamp = 1
    kind = -1
    while True:
        if cmax < bestmk[0] - 1e-9:
            bestmk[0] = cmax
            bseq[:, :] = seq
            bcnt[:] = cnt
            bmach[:] = mach
            last = it
            if kind >= 0:
                stats[3 + kind] += 1
        if it - first >= iters or it - last >= idle:
            break
        length = critical_path(shop, sol, r, q, cmax, path, state)
        adm[0] = np.inf
        tab[0] = np.inf
        s = 0
        while s < length:
            e = s
            m = mach[path[s]]
            while e + 1 < length and mach[path[e + 1]] == m and pos[path[e + 1]] == pos[path[e]] + 1:
                e += 1
            if e > s:
                block_moves(shop, sol, r, q, m, pos[path[s]], pos[path[e]], n7, tabu, it,
                            bestmk[0], adm, tab, tmp, hd, state)
            s = e + 1
        for s in range(length):
            v = path[s]
            if flexible[v]:
                reassign_moves(shop, sol, v, tabu_m, it, bestmk[0], adm, tab, r2, q2, order,
                               indeg, mark, stamp, stack, state)
                stamp += 2
        rec = adm if adm[0] < np.inf else tab
        if rec[0] == np.inf:
            stats[6] += 1
            break
        kind = int(rec[1])
        v = int(rec[2])
        k = int(rec[3])
        i = int(rec[4])
        t = int(rec[5])
        until = it + ten_lo + int(rand_u(state) * (ten_hi - ten_lo + 1))
        m0 = mach[v]
        if kind == INTRA:
            mark_tabu(sol, tabu, k, i, t, until)
        else:
            tabu_m[v, m0] = until
        relocate(shop, sol, v, k, t)
        new = heads_tails(shop, sol, r, q, order, indeg)
        if new < 0.0:  # a cycle (only with zero durations): undo, and make the move tabu
            relocate(shop, sol, v, m0, i)
            if kind == INTRA:
                forbid_intra(sol, tabu, k, i, t, until)
            else:
                tabu_m[v, k] = until
            stats[5] += 1
            kind = -1
            cmax = heads_tails(shop, sol, r, q, order, indeg)
        else:
            cmax = new
            stats[1 + kind] += 1
        stats[0] += 1
        it += 1
    ctrl[0] = it
    ctrl[1] = last
    return cmax
