"""A simple lower bound on the makespan of the chosen actions, to judge a plan against.

Two textbook bounds, each ignoring what only makes a plan longer (travel, location
capacities, payload, the order on each robot):

- the critical path: the longest chain of precedence among the chosen actions, each at its
  shortest duration over the robots able to do it, none before its own earliest start nor
  before the first of those robots is available;
- per robot type, the work only that type can do, spread evenly over its robots: n robots
  that are free from a_1..a_n and must do W seconds of work between them need a makespan
  of at least (W + a_1 + ... + a_n) / n.

The bound is the larger of the two. A plan's gap is (makespan - bound) / bound.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from .problem import Problem


@dataclass(frozen=True)
class LowerBound:
    critical_path_s: float
    #: robot type -> the bound from the work only that type can do
    per_type_s: dict[str, float] = field(default_factory=dict)

    @property
    def value(self) -> float:
        return max([self.critical_path_s, *self.per_type_s.values()], default=0.0)

    def gap(self, makespan: float) -> float:
        """(makespan - bound) / bound; 0 when the bound is 0."""
        lb = self.value
        return (makespan - lb) / lb if lb > 0 else 0.0


def lower_bound(problem: Problem, actions: Sequence[int]) -> LowerBound:
    """The bound of the module doc for the chosen ``actions``."""
    chosen = sorted({int(a) for a in actions})
    if not chosen:
        return LowerBound(0.0)
    cap = problem.capable
    shortest = np.where(cap, problem.duration, np.inf).min(axis=1)
    shortest = np.where(np.isfinite(shortest), shortest, 0.0)
    avail = (problem.available if problem.available.size
             else np.zeros(problem.n_robots))
    first_free = np.where(cap, avail[None, :], np.inf).min(axis=1)
    earliest = problem.earliest if problem.earliest.size else np.zeros(problem.n_actions)
    return LowerBound(_critical_path(problem, chosen, shortest, first_free, earliest),
                      _per_type(problem, chosen, avail))


def _critical_path(problem: Problem, chosen: list[int], shortest: np.ndarray,
                   first_free: np.ndarray, earliest: np.ndarray) -> float:
    inside = set(chosen)
    indeg = {a: sum(1 for p in problem.preds(a) if int(p) in inside) for a in chosen}
    start = {a: max(float(earliest[a]), float(first_free[a]) if math.isfinite(first_free[a])
                    else 0.0) for a in chosen}
    ready = [a for a in chosen if indeg[a] == 0]
    longest = 0.0
    while ready:
        a = ready.pop()
        finish = start[a] + float(shortest[a])
        longest = max(longest, finish)
        for s in problem.succs(a):
            s = int(s)
            if s in inside:
                start[s] = max(start[s], finish)
                indeg[s] -= 1
                if indeg[s] == 0:
                    ready.append(s)
    return longest


def _per_type(problem: Problem, chosen: list[int], avail: np.ndarray) -> dict[str, float]:
    types = np.array(problem.robot_types)
    out: dict[str, float] = {}
    cap = problem.capable[chosen]
    for t in sorted(set(problem.robot_types)):
        mine = types == t
        only = cap[:, mine].any(axis=1) & ~cap[:, ~mine].any(axis=1)
        if not only.any():
            continue
        dur = np.where(cap[only][:, mine], problem.duration[np.array(chosen)[only]][:, mine],
                       np.inf).min(axis=1)
        out[t] = (float(dur.sum()) + float(avail[mine].sum())) / int(mine.sum())
    return out


def cost_lower_bound(problem: Problem, actions: Sequence[int]) -> float:
    """A lower bound on the cost (kJ) of any plan of ``actions``: each at its cheapest robot
    able to do it, travel ignored (so it is loose where travel costs)."""
    chosen = sorted({int(a) for a in actions})
    if not chosen:
        return 0.0
    cap = problem.capable[chosen]
    cheapest = np.where(cap, np.nan_to_num(problem.cost[chosen], nan=0.0), np.inf).min(axis=1)
    return float(np.where(np.isfinite(cheapest), cheapest, 0.0).sum())
