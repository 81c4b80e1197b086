"""``solve(problem, solver, stop, seed, **options)``: every solver behind one call shape.

* ``"cbm"``: stage 1, then a coalition of CBM agents in this process
  (:func:`agents.search.coalition.solve_cbm`). ``stop`` is asked once per operator
  application; by default 10 s or 200 applications without a better plan. Options:
  ``agents`` (3), ``mu`` (10), ``k`` (5), ``config`` (:class:`CBMConfig`), ``decomposition``,
  ``on_progress``.
* ``"greedy"``: stage 1, then greedy insertion of its best alternatives
  (:func:`agents.search.greedy.solve_greedy`); it ends on its own and ignores ``stop``.
  Options: ``mu``, ``k``.
* ``"cpsat"``: the whole mission as one CP-SAT model (:func:`agents.search.exact.solve_cpsat`,
  the ``exact`` extra). It stops on the time limit in ``stop`` (30 s without one) and needs
  one if ``stop`` is given. Options: those of ``solve_cpsat`` (``workers``, ``hint_routes``,
  ``use_hint``, ``parameters``, ...).

Bad options raise :class:`~mission.errors.OptionError` (a ``ValueError``) naming the option.
Stopping criteria keep state (counts, a clock): give each call fresh ones.
"""

from __future__ import annotations

import logging
import numbers
from typing import Any

from mission.errors import OptionError
from mission.problem import Problem
from mission.result import Result

from .coalition import Coalition, solve_cbm
from .stop import (
    AnyOf,
    MaxCpuTime,
    MaxIterations,
    MaxRuntime,
    NoImprovement,
    StoppingCriterion,
)
from .stop import time_limit as time_limit_of

log = logging.getLogger(__name__)

SOLVERS = ("cbm", "greedy", "cpsat")

#: the exact solver's time limit when ``stop`` gives none (as ``mrplan plan`` has it)
CPSAT_DEFAULT_TIME_S = 30.0

_CBM_OPTIONS = frozenset({"agents", "mu", "k", "config", "decomposition", "on_progress"})
_GREEDY_OPTIONS = frozenset({"mu", "k"})
_CPSAT_OPTIONS = frozenset({
    "workers", "hint_routes", "log_progress", "time_unit_s", "max_arcs", "use_hint",
    "parameters", "fallback_to_hint", "neighbours", "symmetry_breaking",
    "redundant_no_overlap", "load_cuts",
})
#: options that are whole numbers with a least value
_AT_LEAST = {"agents": 1, "mu": 1, "k": 1, "workers": 1, "max_arcs": 1, "neighbours": 1}

__all__ = ["SOLVERS", "Coalition", "solve", "stop_after", "validate"]


def solve(
    problem: Problem,
    solver: str = "cbm",
    stop: StoppingCriterion | None = None,
    seed: int = 1,
    **options: Any,
) -> Result:
    """Plan ``problem`` with ``solver`` until ``stop`` says so; see the module doc."""
    validate(solver, stop, seed, options)
    result: Result
    if solver == "cbm":
        crit = stop if stop is not None else default_cbm_stop()
        result = solve_cbm(problem, crit, seed=int(seed), **options)
    elif solver == "greedy":
        from .greedy import solve_greedy

        result = solve_greedy(problem, **options)
    else:
        from . import exact

        limit = CPSAT_DEFAULT_TIME_S if stop is None else time_limit_of(stop)
        assert limit is not None  # validate() checked it
        result = exact.solve_cpsat(problem, time_limit=limit, seed=int(seed), **options)
    result.seed = int(seed)
    return result


def validate(
    solver: str, stop: StoppingCriterion | None, seed: int, options: dict[str, Any]
) -> None:
    """Raise :class:`OptionError` naming the first bad argument of :func:`solve`."""
    known = {"cbm": _CBM_OPTIONS, "greedy": _GREEDY_OPTIONS, "cpsat": _CPSAT_OPTIONS}
    if solver not in known:
        raise OptionError("solver", f"unknown solver {solver!r} (solvers: {', '.join(SOLVERS)})")
    unknown = sorted(set(options) - known[solver])
    if unknown:
        raise OptionError(unknown[0], f"not an option of the {solver} solver (options: "
                          f"{', '.join(sorted(known[solver]))})")
    _check_whole("seed", seed, 0)
    for name, least in _AT_LEAST.items():
        if name in options:
            _check_whole(name, options[name], least)
    _check_stop(solver, stop)
    progress = options.get("on_progress")
    if progress is not None and not callable(progress):
        raise OptionError("on_progress", "a function of (seconds, makespan, cost)")


def _check_whole(name: str, value: Any, least: int) -> None:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < least:
        raise OptionError(name, f"a whole number >= {least}, not {value!r}")


def _check_stop(solver: str, stop: StoppingCriterion | None) -> None:
    if stop is None:
        return
    if not isinstance(stop, StoppingCriterion):
        raise OptionError("stop", f"a stopping criterion (MaxRuntime, MaxCpuTime, "
                          f"MaxIterations, NoImprovement, AnyOf), not {stop!r}")
    for crit in _criteria(stop):
        if isinstance(crit, (MaxRuntime, MaxCpuTime)) and not crit.seconds > 0:
            raise OptionError("time_limit", f"must be > 0 seconds, not {crit.seconds!r}")
    if solver == "cpsat" and time_limit_of(stop) is None:
        raise OptionError("stop", "the cpsat solver stops on a time limit: give MaxRuntime(s) "
                          "(alone or in AnyOf)")


def _criteria(stop: StoppingCriterion) -> list[StoppingCriterion]:
    if isinstance(stop, AnyOf):
        return [c for inner in stop.criteria for c in _criteria(inner)]
    return [stop]


def default_cbm_stop() -> StoppingCriterion:
    """The CBM's stop when none is given: 10 s or 200 iterations without a better plan."""
    return AnyOf(MaxRuntime(10.0), NoImprovement(200))


def stop_after(
    time_limit: float | None = None, iterations: int | None = None
) -> StoppingCriterion | None:
    """The criteria of a time limit and/or an iteration budget (None if neither is given);
    a bad value raises :class:`OptionError` naming ``time_limit`` or ``iterations``."""
    crit: list[StoppingCriterion] = []
    if iterations is not None:
        _check_whole("iterations", iterations, 0)
        crit.append(MaxIterations(int(iterations)))
    if time_limit is not None:
        if not time_limit > 0:
            raise OptionError("time_limit", f"must be > 0 seconds, not {time_limit!r}")
        crit.append(MaxRuntime(time_limit))
    if not crit:
        return None
    return crit[0] if len(crit) == 1 else AnyOf(*crit)
