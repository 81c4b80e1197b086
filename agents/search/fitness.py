"""Fitness over (makespan, cost): Pareto rank plus density, and the archive of the front.

Rank is the number of solutions that dominate a solution (0 = non-dominated). Density is
SPEA2's 1 / (d + 2), with d the distance to the nearest other solution in objective space
normalised by the population's range; it lies in (0, 0.5], so it only orders solutions of
one rank, favouring the isolated ones. fitness = rank + density, lower is better. (The
authors' code computes a constant density by mistake; this one is real.)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def dominates(a: tuple[float, float], b: tuple[float, float]) -> bool:
    return a[0] <= b[0] and a[1] <= b[1] and (a[0] < b[0] or a[1] < b[1])


def pareto_ranks(objs: np.ndarray) -> np.ndarray:
    """For each row of ``objs`` (n, 2), how many rows dominate it."""
    o = np.asarray(objs, float)
    le = (o[None, :, :] <= o[:, None, :]).all(axis=2)  # le[i, j]: j <= i everywhere
    lt = (o[None, :, :] < o[:, None, :]).any(axis=2)
    return (le & lt).sum(axis=1)


def densities(objs: np.ndarray) -> np.ndarray:
    """1 / (d_nn + 2) with d_nn the normalised distance to the nearest other solution."""
    o = np.asarray(objs, float)
    n = o.shape[0]
    if n < 2:
        return np.full(n, 0.5)
    lo, hi = o.min(axis=0), o.max(axis=0)
    span = np.where(hi - lo > 0, hi - lo, 1.0)
    z = (o - lo) / span
    d = np.sqrt(((z[:, None, :] - z[None, :, :]) ** 2).sum(axis=2))
    np.fill_diagonal(d, np.inf)
    return 1.0 / (d.min(axis=1) + 2.0)


def fitness(objs: np.ndarray) -> np.ndarray:
    o = np.asarray(objs, float).reshape(-1, 2)
    if o.shape[0] == 0:
        return np.zeros(0)
    return pareto_ranks(o) + densities(o)


@dataclass
class Entry:
    routes: tuple[tuple[int, ...], ...]
    makespan: float
    cost: float

    @property
    def objs(self) -> tuple[float, float]:
        return (self.makespan, self.cost)


class Archive:
    """The non-dominated plans found so far, at most ``size`` (crowded ones dropped first)."""

    def __init__(self, size: int = 50) -> None:
        self.size = size
        self.entries: list[Entry] = []

    def add(self, routes: tuple[tuple[int, ...], ...], makespan: float, cost: float) -> bool:
        """Add a plan if no archived plan dominates or equals it; returns whether it was."""
        new = (makespan, cost)
        for e in self.entries:
            if dominates(e.objs, new) or (abs(e.makespan - makespan) < 1e-9
                                          and abs(e.cost - cost) < 1e-9):
                return False
        self.entries = [e for e in self.entries if not dominates(new, e.objs)]
        self.entries.append(Entry(routes, makespan, cost))
        if len(self.entries) > self.size:
            objs = np.array([e.objs for e in self.entries])
            dens = densities(objs)
            order = np.argsort(objs[:, 0])
            keep_ends = {int(order[0]), int(order[-1])}
            worst = max((i for i in range(len(self.entries)) if i not in keep_ends),
                        key=lambda i: dens[i])
            del self.entries[worst]
        return True

    def front(self) -> list[tuple[float, float]]:
        return sorted(e.objs for e in self.entries)

    def pick(self, weights: tuple[float, float]) -> Entry | None:
        """The plan with the lowest ``w_m * makespan + w_c * cost`` (weights pre-normalised)."""
        if not self.entries:
            return None
        return min(self.entries, key=lambda e: (weights[0] * e.makespan + weights[1] * e.cost,
                                                e.makespan, e.cost))
