"""Stopping criteria as small objects behind one protocol (after PyVRP's ``pyvrp.stop``).

A criterion is called once per search step with the current best score and answers
whether to stop. Combine them with :class:`AnyOf` (stop when any says so).
"""

from __future__ import annotations

import time
from typing import Protocol, runtime_checkable


@runtime_checkable
class StoppingCriterion(Protocol):
    def __call__(self, best_score: float) -> bool: ...


class MaxIterations:
    """Stop after ``n`` operator applications; with a seed this gives the same plan every run."""

    def __init__(self, n: int) -> None:
        if n < 0:
            raise ValueError("iterations must be >= 0")
        self.n = n
        self.count = 0

    def __call__(self, best_score: float) -> bool:
        self.count += 1
        return self.count > self.n


class MaxRuntime:
    """Stop after ``seconds`` of wall time from the first call."""

    def __init__(self, seconds: float) -> None:
        if seconds < 0:
            raise ValueError("time limit must be >= 0")
        self.seconds = seconds
        self.t0: float | None = None

    def __call__(self, best_score: float) -> bool:
        now = time.perf_counter()
        if self.t0 is None:
            self.t0 = now
        return now - self.t0 >= self.seconds


class MaxCpuTime:
    """Stop after ``seconds`` of this process's CPU time from the first call.

    Why: on a shared machine wall time measures the neighbours too; CPU time compares
    searches fairly when other work runs beside them (same budget, same work)."""

    def __init__(self, seconds: float) -> None:
        if seconds < 0:
            raise ValueError("CPU time limit must be >= 0")
        self.seconds = seconds
        self.t0: float | None = None

    def __call__(self, best_score: float) -> bool:
        now = time.process_time()
        if self.t0 is None:
            self.t0 = now
        return now - self.t0 >= self.seconds


class NoImprovement:
    """Stop after ``n`` calls in a row without a better best score."""

    def __init__(self, n: int) -> None:
        if n < 0:
            raise ValueError("calls without improvement must be >= 0")
        self.n = n
        self.best = float("inf")
        self.since = 0

    def __call__(self, best_score: float) -> bool:
        if best_score < self.best - 1e-12:
            self.best = best_score
            self.since = 0
        else:
            self.since += 1
        return self.since >= self.n


class AnyOf:
    """Stop as soon as one of the criteria says so (each is still called every time)."""

    def __init__(self, *criteria: StoppingCriterion) -> None:
        self.criteria = criteria

    def __call__(self, best_score: float) -> bool:
        return any([c(best_score) for c in self.criteria])


# --------------------------------------------------------------------------- reading criteria


def time_limit(stop: StoppingCriterion) -> float | None:
    """The shortest time limit among the criteria (seconds), if there is one."""
    if isinstance(stop, MaxRuntime):
        return stop.seconds
    if isinstance(stop, AnyOf):
        limits = [t for t in (time_limit(c) for c in stop.criteria) if t is not None]
        return min(limits) if limits else None
    return None


def deadline_of(stop: StoppingCriterion) -> float | None:
    """When a time limit among the criteria runs out (perf_counter seconds), if known."""
    if isinstance(stop, MaxRuntime):
        return None if stop.t0 is None else stop.t0 + stop.seconds
    if isinstance(stop, MaxCpuTime):
        # CPU time runs no faster than the wall clock on one thread: the CPU left is the
        # earliest the limit can be reached, so a search bounding its calls by it stops in time
        if stop.t0 is None:
            return None
        return time.perf_counter() + max(0.0, stop.seconds - (time.process_time() - stop.t0))
    if isinstance(stop, AnyOf):
        times = [t for t in (deadline_of(c) for c in stop.criteria) if t is not None]
        return min(times) if times else None
    return None


def start_clock(stop: StoppingCriterion, now: float | None = None) -> None:
    """Start every time limit among the criteria now, so that it covers the whole solve."""
    now = time.perf_counter() if now is None else now
    if isinstance(stop, MaxRuntime) and stop.t0 is None:
        stop.t0 = now
    elif isinstance(stop, MaxCpuTime) and stop.t0 is None:
        stop.t0 = time.process_time()
    elif isinstance(stop, AnyOf):
        for c in stop.criteria:
            start_clock(c, now)
