"""Incremental evaluation: a move scored from what it touches, not from the whole plan
(:class:`IncrementalEvaluator`; the kernels, and how they stay exact, are
:mod:`mission.schedule.incremental_kernels`'s)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from .arrays import RouteLists
from .incremental_kernels import (
    FULL,
    INCREMENTAL,
    SKIPPED,
    Base,
    IncScratch,
    _route_ends,
    incremental_kernel,
)
from .status import OK

if TYPE_CHECKING:
    from .evaluator import Evaluator

__all__ = ["FULL", "INCREMENTAL", "SKIPPED", "IncrementalEvaluator", "incremental_kernel"]


class IncrementalEvaluator:
    """Moves scored against one base plan (``load``), exactly as the full builder would.

    Not thread-safe; shares the evaluator's arrays and scratch (a full evaluation through
    the evaluator in between is fine: the base is a copy).
    """

    def __init__(self, evaluator: Evaluator) -> None:
        ev = evaluator
        p = ev.problem
        self.evaluator = ev
        n_a, n_r = p.n_actions, p.n_robots
        self.scratch = IncScratch(
            np.zeros(n_a, np.int8), np.zeros(n_a, np.int32), np.zeros(n_a, np.int32),
            np.zeros(n_a, np.int8), np.zeros(n_a), np.zeros(n_a), np.zeros(n_a, np.int8),
            np.zeros(n_a + 1), np.zeros(n_a + 1, np.int64), np.zeros(n_a, np.int32),
            np.zeros(n_a), np.zeros(n_a, np.int32), np.full(n_r, -1, np.int32),
            np.zeros(n_r + 1, np.int32), np.zeros(n_a, np.int32),
        )
        self._W = tuple(self.scratch)
        self._no_out = np.zeros(0)
        self._no_fl = np.zeros(0, np.int32)
        self.base: Base | None = None
        self.base_routes: tuple[tuple[int, ...], ...] | None = None
        self.base_objs: tuple[int, float, float] = (OK, math.inf, math.inf)
        self._B: tuple[np.ndarray, ...] = ()
        #: moves scored incrementally, and those that fell back to the full schedule
        self.incremental = 0
        self.full = 0
        #: actions whose times the incremental moves recomputed, summed; moves refused
        self.touched = 0
        self.skipped = 0

    def load(self, routes: RouteLists) -> tuple[int, float, float]:
        """Schedule ``routes`` in full and keep it as the base of the moves to come."""
        if isinstance(routes, tuple) and all(isinstance(r, tuple) for r in routes):
            frozen = routes
        else:
            frozen = tuple(tuple(int(a) for a in r) for r in routes)
        if self.base is not None and self.base_routes == frozen:
            return self.base_objs
        ev = self.evaluator
        st, mk, c = ev.evaluate(frozen)
        self.base_routes = frozen  # type: ignore[assignment]
        self.base_objs = (st, mk, c)
        if st != OK:
            self.base = None
            return st, mk, c
        p = ev.problem
        ptr, act = ev.flatten(frozen)
        robot_of = np.full(p.n_actions, -1, np.int32)
        pos_of = np.zeros(p.n_actions, np.int32)
        robot_of[act] = np.repeat(np.arange(p.n_robots, dtype=np.int32), np.diff(ptr))
        pos_of[act] = np.arange(act.size, dtype=np.int32)
        chosen = np.zeros(p.n_actions, np.int8)
        chosen[act] = 1
        start, finish = ev.start.copy(), ev.finish.copy()
        # rank by time: a topological order (an edge u -> v has start[u] <= start[v], and
        # equal starts only after a zero-length u, so finish breaks the tie, then the
        # builder's own order) that moves placing actions near their time keep valid
        kahn = np.zeros(p.n_actions)
        if p.res_cap.size == 0:
            kahn[ev.scratch.queue[: act.size]] = np.arange(act.size)
        rank = np.zeros(p.n_actions)
        order = act[np.lexsort((kahn[act], finish[act], start[act]))]
        rank[order] = np.arange(act.size, dtype=float)
        end, rcost = _route_ends(ptr, act, finish, ev._P)
        self.base = Base(ptr, act, robot_of, pos_of, chosen, start, finish, rank, end, rcost,
                         ev.travel.copy())
        self._B = tuple(self.base)
        return st, mk, c

    def evaluate(self, changes: Sequence[tuple[int, Sequence[int]]],
                 floating: Sequence[int] = (), times: bool = False, full: bool = True
                 ) -> tuple[int, float, float]:
        """(status, makespan, cost) of the base plan with each (robot, new route) of
        ``changes``; ``floating``: actions the move placed anew (a relocated or swapped one:
        they get a fresh rank). With ``times`` the new start, finish and travel of every
        action are left in the evaluator's arrays, as a full evaluation leaves them. With
        ``full`` False a move the base's time order cannot vouch for is refused (``SKIPPED``)."""
        if self.base is None:
            raise ValueError("no valid base plan: load() one first")
        rob = np.fromiter((r for r, _ in changes), np.int32, count=len(changes))
        ptr = np.zeros(len(changes) + 1, np.int32)
        ptr[1:] = np.cumsum([len(x) for _, x in changes])
        act = np.fromiter((a for _, x in changes for a in x), np.int32, count=int(ptr[-1]))
        fl = np.fromiter(floating, np.int32) if len(floating) else self._no_fl
        return self.evaluate_arrays(rob, ptr, act, fl, times, full)

    def evaluate_arrays(self, rob: np.ndarray, ptr: np.ndarray, act: np.ndarray,
                        fl: np.ndarray, times: bool = False, full: bool = True
                        ) -> tuple[int, float, float]:
        """:meth:`evaluate` on the changes as arrays (robots, CSR of their new routes)."""
        assert self.base is not None
        ev = self.evaluator
        if ev.check is not None:  # it may raise evaluator.Interrupted: nothing changed yet
            ev.check()
        if times:
            out_s, out_f, out_t = ev.start, ev.finish, ev.travel
        else:
            out_s = out_f = out_t = self._no_out
        st, mk, c, path, n_t = incremental_kernel(self._B, rob, ptr, act, fl, ev._P, ev._S,
                                                  self._W, self.base_objs[2], out_s, out_f,
                                                  out_t, full)
        self.touched += int(n_t)
        if st == SKIPPED:
            self.skipped += 1
            return int(st), math.inf, math.inf
        ev.evaluations += 1
        if path == FULL:
            self.full += 1
        else:
            self.incremental += 1
        return int(st), float(mk), float(c)
