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
from dataclasses import dataclass

import numpy as np
from numba import njit

from .problem import Problem

OK = 0
DEADLOCK = 1
INCAPABLE = 2
UNREACHABLE = 3
DUPLICATE = 4
STATUS_TEXT = {
    OK: "ok",
    DEADLOCK: "deadlock: robot orders and precedence form a cycle",
    INCAPABLE: "an action is on a robot that cannot do it",
    UNREACHABLE: "a robot with speed 0 would have to move",
    DUPLICATE: "an action is scheduled twice",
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
def schedule_kernel(  # type: ignore[no-untyped-def]
    route_ptr, route_act, dur, cost, at, to, loc_xy, dist, speed, power, start_loc, end_loc,
    pred_ptr, pred_idx, succ_ptr, succ_idx,
    mark, indeg, queue, robot_of, pos_of, out_start, out_finish, out_travel, out_cost,
):
    """Semi-active schedule of the routes; returns (status, makespan, total cost).

    ``mark`` must be all zero on entry and is all zero again on return. Results for action a
    are in ``out_*[a]``.
    """
    n_r = route_ptr.shape[0] - 1
    n = route_ptr[n_r]
    status = 0
    # mark chosen actions, remember robot and position
    for r in range(n_r):
        for k in range(route_ptr[r], route_ptr[r + 1]):
            a = route_act[k]
            if mark[a] != 0:
                status = 4
            mark[a] = 1
            robot_of[a] = r
            pos_of[a] = k
            if math.isnan(dur[a, r]):
                status = 2
    if status != 0:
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
            free = 0.0
            loc = start_loc[r]
        tr = _travel(r, loc, at[a], loc_xy, dist, speed)
        if tr == math.inf:
            status = 3
        t = free + tr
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
        status = 1
    else:
        for r in range(n_r):
            lo = route_ptr[r]
            hi = route_ptr[r + 1]
            if hi > lo:
                last = route_act[hi - 1]
                f = out_finish[last]
                loc = to[last]
            else:
                f = 0.0
                loc = start_loc[r]
            if end_loc[r] >= 0:
                tr = _travel(r, loc, end_loc[r], loc_xy, dist, speed)
                if tr == math.inf:
                    status = 3
                f += tr
                total_cost += tr * power[r] / 1000.0
            if f > makespan:
                makespan = f
    for k in range(n):
        mark[route_act[k]] = 0
    if status != 0:
        return status, math.inf, math.inf
    return 0, makespan, total_cost


@njit(cache=True)
def _ancestors(x, pred_ptr, pred_idx, chosen, seen, stack, forward):  # type: ignore[no-untyped-def]
    """Mark in ``seen`` (value 1) the chosen actions reachable from x against (or with) edges."""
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
def insertion_kernel(  # type: ignore[no-untyped-def]
    route_ptr, route_act, x, allowed, w_mk, w_cost, dur, cost, at, to, loc_xy, dist, speed,
    power, start_loc, end_loc, pred_ptr, pred_idx, succ_ptr, succ_idx,
    mark, indeg, queue, robot_of, pos_of, out_start, out_finish, out_travel, out_cost,
    chosen, anc, desc, stack, cand_ptr, cand_act,
):
    """Best feasible place for action x (not in the routes) over the robots in ``allowed``.

    The positions tried on robot r lie in the feasibility window: after the last transitive
    predecessor of x on r and before its first transitive successor on r (over the chosen
    actions); a candidate that still deadlocks through other robots is rejected by the
    schedule. Returns (robot, position in route, makespan, cost), robot -1 if none fits.
    """
    n_r = route_ptr.shape[0] - 1
    n = route_ptr[n_r]
    for k in range(n):
        chosen[route_act[k]] = 1
    chosen[x] = 1
    _ancestors(x, pred_ptr, pred_idx, chosen, anc, stack, False)
    _ancestors(x, succ_ptr, succ_idx, chosen, desc, stack, True)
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
            a = route_act[k]
            if anc[a] != 0:
                lo = k - lo_k + 1
        for k in range(hi_k - 1, lo_k - 1, -1):
            a = route_act[k]
            if desc[a] != 0:
                hi = k - lo_k
        if lo > hi:
            continue
        for p in range(lo, hi + 1):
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
            st, mk, c = schedule_kernel(
                cand_ptr, cand_act[: n + 1], dur, cost, at, to, loc_xy, dist, speed, power,
                start_loc, end_loc, pred_ptr, pred_idx, succ_ptr, succ_idx,
                mark, indeg, queue, robot_of, pos_of, out_start, out_finish, out_travel, out_cost,
            )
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


Routes = Sequence[Sequence[int]]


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
        self._args = (
            p.duration, np.nan_to_num(p.cost, nan=0.0),
            p.at, p.to, p.loc_xy, p.dist, p.speed, p.power, p.start, p.end,
            p.pred_ptr, p.pred_idx, p.succ_ptr, p.succ_idx,
        )
        self._mark = np.zeros(n_a, np.int8)
        self._indeg = np.zeros(n_a, np.int32)
        self._queue = np.zeros(n_a + 1, np.int32)
        self._robot_of = np.zeros(n_a, np.int32)
        self._pos_of = np.zeros(n_a + 1, np.int32)
        self.start = np.zeros(n_a)
        self.finish = np.zeros(n_a)
        self.travel = np.zeros(n_a)
        self.entry_cost = np.zeros(n_a)
        self._chosen = np.zeros(n_a, np.int8)
        self._anc = np.zeros(n_a, np.int8)
        self._desc = np.zeros(n_a, np.int8)
        self._stack = np.zeros(n_a + 1, np.int32)
        self._cand_ptr = np.zeros(p.n_robots + 1, np.int32)
        self._cand_act = np.zeros(n_a + 1, np.int32)
        self._all_robots = np.ones(p.n_robots, np.int8)
        self.evaluations = 0
        w_q, w_m, w_c = p.criteria
        if w_m + w_c <= 0:
            w_m = w_c = 0.5
        m_ref, c_ref = reference_scales(p)
        # a tiny weight on each objective breaks ties towards the cheaper / faster plan
        self.weights = ((w_m + 1e-6) / m_ref, (w_c + 1e-6) / c_ref)

    def flatten(self, routes: Routes) -> tuple[np.ndarray, np.ndarray]:
        ptr = np.zeros(len(routes) + 1, np.int32)
        ptr[1:] = np.cumsum([len(r) for r in routes])
        act = np.fromiter((a for r in routes for a in r), np.int32, count=int(ptr[-1]))
        return ptr, act

    def _run(self, ptr: np.ndarray, act: np.ndarray) -> tuple[int, float, float]:
        self.evaluations += 1
        st, mk, c = schedule_kernel(
            ptr, act, *self._args, self._mark, self._indeg, self._queue, self._robot_of,
            self._pos_of, self.start, self.finish, self.travel, self.entry_cost,
        )
        return int(st), float(mk), float(c)

    def evaluate(self, routes: Routes) -> tuple[int, float, float]:
        """(status, makespan, cost) of a genotype; status OK (0) when it is a valid order."""
        if len(routes) != self.problem.n_robots:
            raise ValueError(f"{len(routes)} routes for {self.problem.n_robots} robots")
        ptr, act = self.flatten(routes)
        if act.size and (act.min() < 0 or act.max() >= self.problem.n_actions):
            return DUPLICATE, math.inf, math.inf
        return self._run(ptr, act)

    def schedule(self, routes: Routes) -> Schedule:
        st, mk, c = self.evaluate(routes)
        return Schedule(
            st, mk, c, [list(map(int, r)) for r in routes], self.start.copy(),
            self.finish.copy(), self.travel.copy(), self.entry_cost.copy(),
        )

    def best_insertion(
        self, routes: Routes, action: int, robots: Sequence[int] | None = None
    ) -> tuple[int, int, float, float]:
        """Best feasible (robot, position, makespan, cost) for ``action``; robot -1 if none."""
        ptr, act = self.flatten(routes)
        if robots is None:
            allowed = self._all_robots
        else:
            allowed = np.zeros(self.problem.n_robots, np.int8)
            allowed[list(robots)] = 1
        w_mk, w_c = self.weights
        n_cand = sum(
            len(r) + 1 for i, r in enumerate(routes)
            if allowed[i] and self.problem.capable[action, i]
        )
        self.evaluations += n_cand
        r, p, mk, c = insertion_kernel(
            ptr, act, action, allowed, w_mk, w_c, *self._args,
            self._mark, self._indeg, self._queue, self._robot_of, self._pos_of,
            self.start, self.finish, self.travel, self.entry_cost,
            self._chosen, self._anc, self._desc, self._stack, self._cand_ptr, self._cand_act,
        )
        return int(r), int(p), float(mk), float(c)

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
