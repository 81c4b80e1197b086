"""What occupies a location over time, against its capacity.

Two ways to count: :func:`held` counts the units a location with a ``capacity`` lends
(taken by ``claim`` when an action starts, given back by ``release`` when it finishes, from
what is ``occupied`` at the start: what the capacity limits); :func:`occupancy` counts items
brought in and taken away (by the actions' moves, or by the predicates given).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Union

from .common import EPS, WIDTH_IN, PlanLike, Style, as_plan, new_axes, plain_frame

if TYPE_CHECKING:
    from matplotlib.axes import Axes

    from ..problem import Problem

Predicate = Union[str, Callable[[str], bool], None]
_LINE = "#4e79a7"
_OVER = "#d62728"


def _predicate(p: Predicate, default: Callable[[str], bool]) -> Callable[[str], bool]:
    if p is None:
        return default
    if isinstance(p, str):
        prefix = p
        return lambda a: a.startswith(prefix)
    return p


def _location(problem: Problem, location: str) -> int:
    if location not in problem.loc_names:
        raise ValueError(f"unknown location {location!r}; known: "
                         f"{', '.join(n for n in problem.loc_names if not n.startswith('@'))}")
    return problem.loc_names.index(location)


def _steps(events: list[tuple[float, int]], start: int = 0) -> list[tuple[float, int]]:
    """``(time, count from then on)`` from (time, change) events; at one time, decreases
    first."""
    events.sort()
    steps: list[tuple[float, int]] = [(0.0, start)]
    n = start
    for t, d in events:
        n += d
        if abs(t - steps[-1][0]) <= EPS:
            steps[-1] = (steps[-1][0], n)
        else:
            steps.append((t, n))
    return steps


def occupancy(
    problem: Problem,
    plan: PlanLike,
    location: str = "ws",
    *,
    enter: Predicate = None,
    leave: Predicate = None,
) -> list[tuple[float, int]]:
    """The number of items at ``location`` over time, as ``(time, count from then on)`` steps
    starting at (0, 0). An item arrives at the finish of an ``enter`` action and goes at the
    start of a ``leave`` action (at one instant, departures count first).

    ``enter`` / ``leave``: an action-id prefix, a predicate on the action id, or None: the
    actions that move a robot to ``location`` from elsewhere (enter) and away from it
    (leave) -- for the greenhouse workspace exactly the ``o_*`` deliveries and ``i_*``
    returns.
    """
    loc = _location(problem, location)

    def moves_in(a: str) -> bool:
        k = problem.action_index.get(a)
        return k is not None and int(problem.to[k]) == loc and int(problem.at[k]) != loc

    def moves_out(a: str) -> bool:
        k = problem.action_index.get(a)
        return k is not None and int(problem.at[k]) == loc and int(problem.to[k]) != loc

    is_in = _predicate(enter, moves_in)
    is_out = _predicate(leave, moves_out)
    events: list[tuple[float, int]] = []
    for _, e in as_plan(plan).entries():
        if is_in(e.action):
            events.append((float(e.finish_s), +1))
        if is_out(e.action):
            events.append((float(e.start_s), -1))
    return _steps(events)


def capacity_of(problem: Problem, location: str) -> int | None:
    """The location's capacity, if the mission gives it one."""
    if location in problem.res_names:
        return int(problem.res_cap[problem.res_names.index(location)])
    return None


def held(problem: Problem, plan: PlanLike, location: str) -> list[tuple[float, int]]:
    """The units of ``location``'s capacity in use over time (``claim`` at an action's start,
    ``release`` at its finish, from what is ``occupied`` at the start), as steps."""
    _location(problem, location)
    if location not in problem.res_names:
        raise ValueError(f"location {location!r} has no capacity")
    j = problem.res_names.index(location)
    events: list[tuple[float, int]] = []
    for _, e in as_plan(plan).entries():
        k = problem.action_index.get(e.action)
        if k is None:
            continue
        for ptr, res, amt, t, sign in (
            (problem.claim_ptr, problem.claim_res, problem.claim_amt, e.start_s, +1),
            (problem.release_ptr, problem.release_res, problem.release_amt, e.finish_s, -1),
        ):
            for i in range(int(ptr[k]), int(ptr[k + 1])):
                if int(res[i]) == j:
                    events.append((float(t), sign * int(amt[i])))
    start = int(problem.res_init[j]) if problem.res_init.size else 0
    return _steps(events, start)


def capacity_locations(problem: Problem) -> list[str]:
    """Every location with a capacity, in the mission's order."""
    return [n for n in problem.loc_names if n in problem.res_names]


def _over_capacity(ax: Axes, steps: list[tuple[float, int]], ts: list[float],
                   capacity: float) -> float:
    """Shade the time above ``capacity``; returns how long that is."""
    over = sum(t1 - t0 for (t0, n0), t1 in zip(steps, ts[1:]) if n0 > capacity)
    first = True
    for (t0, n0), t1 in zip(steps, ts[1:]):
        if n0 > capacity:
            ax.axvspan(t0, t1, color=_OVER, alpha=0.08, lw=0, zorder=1,
                       label="above capacity" if first else None)
            first = False
    return over


def plot_occupancy(
    problem: Problem,
    plan: PlanLike,
    location: str = "ws",
    ax: Axes | None = None,
    *,
    enter: Predicate = None,
    leave: Predicate = None,
    capacity: float | None = None,
    item: str | None = None,
    style: Style | None = None,
) -> Axes:
    """How much occupies ``location`` over time as a step plot, with a horizontal line at
    its capacity and the time spent above it. A location with a capacity in the mission
    shows the units held (:func:`held`) against it, unless ``enter``/``leave`` are given;
    any other shows the items brought and taken (:func:`occupancy`). ``capacity``: the line
    (default: the mission's); ``item``: what is counted (default: the style's word)."""
    typed = as_plan(plan)
    if ax is None:
        ax = new_axes((WIDTH_IN, 3.8))
    own = capacity_of(problem, location)
    if own is not None and enter is None and leave is None:
        steps = held(problem, typed, location)
    else:
        steps = occupancy(problem, typed, location, enter=enter, leave=leave)
    capacity = own if capacity is None else capacity
    item = item or Style.of(problem, style).item
    end = max(float(typed.makespan_s or 0.0), steps[-1][0], 1.0)
    ts = [t for t, _ in steps] + [end]
    ns = [n for _, n in steps] + [steps[-1][1]]
    ax.fill_between(ts, ns, step="post", color=_LINE, alpha=0.25, lw=0, zorder=2)
    ax.step(ts, ns, where="post", color=_LINE, lw=1.4, zorder=3, label=f"{item} at {location}")
    peak = max(ns)
    title = f"{typed.label()}: {item} at {location} (peak {peak}"
    if capacity is not None:
        ax.axhline(capacity, color=_OVER, lw=1.2, ls="--", zorder=4,
                   label=f"capacity {capacity:g}")
        over = _over_capacity(ax, steps, ts, capacity)
        if over > 0:
            title += f", above capacity for {over:.0f} s"
    ax.set_title(title + ")", fontsize=11)
    ax.set_xlim(0, end * 1.02)
    ax.set_ylim(0, max(peak, capacity or 0) + 1)
    from matplotlib.ticker import MaxNLocator

    ax.yaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("time (s)")
    ax.set_ylabel(item)
    ax.grid(color="#e6e6e6", lw=0.6)
    plain_frame(ax)
    ax.legend(loc="upper right", fontsize=8.5, frameon=False)
    return ax
