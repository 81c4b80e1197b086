"""The Python side of the schedule builder: `Evaluator` (one problem, reused buffers) and
the `Schedule` it produces."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from itertools import chain

import numpy as np

from ..problem import Problem
from .arrays import InsertScratch, ProblemArrays, RouteLists, Scratch
from .incremental import IncrementalEvaluator
from .insertion import screened_best_insertion
from .kernels import schedule_kernel
from .moves import insertion_kernel, route_move_kernel
from .status import DUPLICATE, OK, STATUS_TEXT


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


class Interrupted(Exception):
    """Raised by an :class:`Evaluator` whose ``check`` says its caller's work is no longer
    wanted (a robot's search after its archive went out: ``agents.robot.worker``). It comes
    at the entry of an evaluation, before anything of the evaluator (or of an
    :class:`IncrementalEvaluator` on it) changed: every call that returned stays as it left
    things."""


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
            p.max_busy.astype(np.float64) if p.max_busy.size == p.n_robots
            else np.full(p.n_robots, np.inf),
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
        #: above this many actions in the routes (and without location capacities) insertion
        #: screens the places that keep the time order and scores the best few incrementally
        #: (``insertion.screened_best_insertion``); 0: never
        self.screen_above = 1000
        self._inc: IncrementalEvaluator | None = None
        #: called at the entry of every evaluation (``evaluate``, ``best_insertion``,
        #: ``first_route_move``, an incremental one): it may raise :class:`Interrupted`
        self.check: Callable[[], None] | None = None
        w_q, w_m, w_c = p.criteria
        if w_m + w_c <= 0:
            w_m = w_c = 0.5
        m_ref, c_ref = reference_scales(p)
        # a tiny weight on each objective breaks ties towards the cheaper / faster plan
        self.weights = ((w_m + 1e-6) / m_ref, (w_c + 1e-6) / c_ref)

    def flatten(self, routes: RouteLists) -> tuple[np.ndarray, np.ndarray]:
        ptr = np.zeros(len(routes) + 1, np.int32)
        ptr[1:] = np.cumsum([len(r) for r in routes])
        act = np.fromiter(chain.from_iterable(routes), np.int32, count=int(ptr[-1]))
        return ptr, act

    def _run(self, ptr: np.ndarray, act: np.ndarray) -> tuple[int, float, float]:
        self.evaluations += 1
        st, mk, c = schedule_kernel(ptr, act, self._P, self._S)
        return int(st), float(mk), float(c)

    def evaluate(self, routes: RouteLists) -> tuple[int, float, float]:
        """(status, makespan, cost) of a genotype; status OK (0) when it is a valid order."""
        if self.check is not None:
            self.check()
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
        if self.check is not None:
            self.check()
        ptr, act = self.flatten(routes)
        if robots is None:
            allowed = self._all_robots
        else:
            allowed = np.zeros(self.problem.n_robots, np.int8)
            allowed[list(robots)] = 1
        if self.screen_above and act.size > self.screen_above:
            if self._inc is None:
                self._inc = IncrementalEvaluator(self)
            got = screened_best_insertion(self._inc, routes, action, allowed)
            if got is not None:
                return got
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
        if self.check is not None:
            self.check()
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
