"""The Gantt chart: one row per robot, a bar per action, travel and waiting before it.

A robot leaves as soon as it has finished its previous action (or at time 0), so the grey
hatched bar (travel, ``travel_s``) follows the previous finish, and the dotted line after it
is the time it waits at the action's place (for a predecessor on another robot, typically)
until ``start_s``.

Above :data:`BATCH_ACTIONS` scheduled actions the same chart is drawn in batches (one
collection per robot for its bars, one for its travel, one for every wait; no labels, which
do not fit such bars anyway): one artist per bar took 61 s at 3,512 actions, the batches
take about a second (docs/distributed.md, "Large teams and large missions").
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from ..plan import Plan, ScheduledAction
from .common import (
    EPS,
    SUFFIX,
    TRAVEL,
    WAIT,
    WIDTH_IN,
    ColorBy,
    PlanLike,
    Style,
    action_kinds,
    as_plan,
    new_axes,
    plain_frame,
    px_per_unit,
    robot_type,
    text_colour,
    text_px,
)

if TYPE_CHECKING:
    from matplotlib.axes import Axes

    from ..problem import Problem

_BAR_H = 0.62
_TRAVEL_FACE = "#e6e6e6"
_MAKESPAN = "#b2182b"
_ARROW = "#444444"
#: above this many scheduled actions the chart is drawn in batches (see the module's doc)
BATCH_ACTIONS = 1000


def gantt_size(n_rows: int) -> tuple[float, float]:
    return WIDTH_IN, max(3.2, 1.9 + 0.62 * n_rows)


def _bar_label(aid: str, width_px: float, fontsize: float) -> str | None:
    """The action id if it fits in the bar, else its ``(...)`` part (the greenhouse's plant:
    the colour already tells the kind), else nothing."""
    m = SUFFIX.match(aid)
    for text in (aid, m.group(2)[1:-1] if m else ""):
        if text and width_px > text_px(text, fontsize) + 4:
            return text
    return None


def _rows(problem: Problem, plan: Plan) -> list[str]:
    """The problem's robots first (in its order), then any other robot the plan names."""
    robots = [r for r in problem.robot_ids if r in plan.schedules]
    robots += [r for r in plan.schedules if r not in robots]
    return robots + [r for r in problem.robot_ids if r not in robots]


@dataclass
class _Gantt:
    """One chart being drawn: what it needs to know, and what it drew (for the legend)."""

    ax: Axes
    problem: Problem
    kinds: dict[str, str]
    colours: dict[str, str]
    px: float
    fontsize: float
    labels: bool
    fallback: str
    where: dict[str, tuple[int, float, float]] = field(default_factory=dict)
    used: set[str] = field(default_factory=set)
    travel: bool = False
    wait: bool = False
    arrows: int = 0
    #: batched drawing: bars and travel of the robot being drawn, every wait (flushed)
    batch: bool = False
    bars: list[tuple[float, float, str]] = field(default_factory=list)
    trips: list[tuple[float, float]] = field(default_factory=list)
    waits: list[list[tuple[float, float]]] = field(default_factory=list)

    def travel_bar(self, row: int, t0: float, span: float) -> None:
        self.travel = True
        if self.batch:
            self.trips.append((t0, span))
            return
        self.ax.broken_barh([(t0, span)], (row - 0.14, 0.28), facecolors=_TRAVEL_FACE,
                            edgecolors=TRAVEL, hatch="////", linewidth=0.5, zorder=2)

    def entry(self, row: int, e: ScheduledAction, t_prev: float) -> None:
        """The travel, the wait and the bar of one scheduled action."""
        aid, s, f = e.action, float(e.start_s), float(e.finish_s)
        travel = max(0.0, float(e.travel_s or 0.0))
        t_arrive = min(s, t_prev + travel)
        if travel > EPS:
            self.travel_bar(row, t_arrive - travel, travel)
        if s - t_arrive > 1e-6:
            self.wait = True
            if self.batch:
                self.waits.append([(t_arrive, row), (s, row)])
            else:
                self.ax.plot([t_arrive, s], [row, row], color=WAIT, lw=1.0,
                             ls=(0, (1, 1.5)), zorder=1)
        kind = self.kinds.get(aid, "other")
        self.used.add(kind)
        colour = self.colours.get(kind, self.fallback)
        self.where[aid] = (row, s, f)
        if self.batch:
            self.bars.append((s, f - s, colour))
            return
        self.ax.broken_barh([(s, f - s)], (row - _BAR_H / 2, _BAR_H), facecolors=colour,
                            edgecolors="white", linewidth=0.4, zorder=3)
        text = _bar_label(aid, (f - s) * self.px, self.fontsize) if self.labels else None
        if text:
            self.ax.text((s + f) / 2, row, text, ha="center", va="center",
                         fontsize=self.fontsize, color=text_colour(colour), zorder=4,
                         clip_on=True)

    def robot(self, row: int, rid: str, entries: list[ScheduledAction]) -> None:
        """A robot's row, with its final drive to its ``end`` if it has one."""
        t_prev, last_to = 0.0, -1
        problem = self.problem
        for e in sorted(entries, key=lambda x: float(x.start_s)):
            self.entry(row, e, t_prev)
            t_prev = float(e.finish_s)
            k = problem.action_index.get(e.action)
            if k is not None:
                last_to = int(problem.to[k])
        r = problem.robot_index.get(rid, -1)
        if 0 <= r and problem.end[r] >= 0 and last_to >= 0:
            back = problem.travel_time(r, last_to, int(problem.end[r]))
            if 0 < back < math.inf:
                self.travel_bar(row, t_prev, back)
        if self.batch:
            self.flush(row)

    def flush(self, row: int) -> None:
        """A batched robot's travel and bars as one collection each."""
        if self.trips:
            # unhatched: thousands of hatched bars took seconds to render
            self.ax.broken_barh(self.trips, (row - 0.14, 0.28), facecolors=_TRAVEL_FACE,
                                edgecolors=TRAVEL, linewidth=0.5, zorder=2)
        if self.bars:
            self.ax.broken_barh([(s, w) for s, w, _ in self.bars], (row - _BAR_H / 2, _BAR_H),
                                facecolors=[c for _, _, c in self.bars], edgecolors="white",
                                linewidth=0.4, zorder=3)
        self.trips, self.bars = [], []

    def flush_waits(self) -> None:
        """Every wait of a batched chart as one collection of dotted lines."""
        if self.waits:
            from matplotlib.collections import LineCollection

            self.ax.add_collection(LineCollection(self.waits, colors=WAIT, linewidths=1.0,
                                                  linestyles=[(0, (1, 1.5))], zorder=1))
        self.waits = []

    def precedence(self) -> None:
        """Arrows from an action's finish to its successors' start on other robots."""
        problem = self.problem
        for aid, (ra, _, fa) in self.where.items():
            k = problem.action_index.get(aid)
            if k is None:
                continue
            for b in problem.succs(k):
                bid = problem.action_ids[int(b)]
                if bid not in self.where or self.where[bid][0] == ra:
                    continue
                rb, sb, _ = self.where[bid]
                down = rb > ra
                self.ax.annotate(
                    "", xy=(sb, rb - _BAR_H / 2 if down else rb + _BAR_H / 2),
                    xytext=(fa, ra + _BAR_H / 2 if down else ra - _BAR_H / 2),
                    arrowprops={"arrowstyle": "-|>", "color": _ARROW, "lw": 0.7,
                                "alpha": 0.7, "shrinkA": 0, "shrinkB": 0}, zorder=5)
                self.arrows += 1

    def legend(self, makespan: float) -> None:
        from matplotlib.lines import Line2D
        from matplotlib.patches import Patch

        handles: list[Any] = [Patch(facecolor=c, label=k) for k, c in self.colours.items()
                              if k in self.used]
        if self.travel:
            handles.append(Patch(facecolor=_TRAVEL_FACE, edgecolor=TRAVEL,
                                 hatch=None if self.batch else "////", label="travel"))
        if self.wait:
            handles.append(Line2D([], [], color=WAIT, lw=1.0, ls=(0, (1, 1.5)),
                                  label="waiting"))
        if self.arrows:
            handles.append(Line2D([], [], color=_ARROW, lw=0.7, marker=">", markersize=4,
                                  label="precedence"))
        if makespan > 0:
            handles.append(Line2D([], [], color=_MAKESPAN, lw=1.0, ls="--", label="makespan"))
        self.ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.16),
                       ncol=min(len(handles), 6), frameon=False, fontsize=8,
                       handlelength=1.6, columnspacing=1.4)


def _frame(ax: Axes, problem: Problem, plan: Plan, robots: list[str], horizon: float,
           n_actions: int) -> None:
    """Robot rows, time axis, the makespan line and the title."""
    makespan = float(plan.makespan_s or 0.0)
    if makespan > 0:
        ax.axvline(makespan, color=_MAKESPAN, lw=1.0, ls="--", zorder=0)
    ax.set_yticks(range(len(robots)))
    ax.set_yticklabels([f"{r}\n{robot_type(problem, r)}".strip() for r in robots],
                       fontsize=8.5)
    ax.set_ylim(len(robots) - 0.5, -0.5)
    ax.set_xlim(0, horizon * 1.02)
    ax.set_xlabel("time (s)")
    ax.grid(axis="x", color="#e0e0e0", lw=0.6, zorder=0)
    plain_frame(ax)
    title = f"{plan.label()}: makespan {makespan:.1f} s"
    if plan.cost_kj is not None:
        title += f", cost {float(plan.cost_kj):.2f} kJ"
    title += f", {n_actions} actions"
    if plan.solver:
        title += f" ({plan.solver})"
    ax.set_title(title, fontsize=11)


def plot_gantt(
    problem: Problem,
    plan: PlanLike,
    ax: Axes | None = None,
    *,
    color_by: ColorBy = "auto",
    arrows: bool | None = None,
    labels: bool | None = None,
    legend: bool = True,
    style: Style | None = None,
) -> Axes:
    """One row per robot (id and type), a bar per action from ``start_s`` to ``finish_s``
    coloured by kind (see :func:`~mission.plots.action_kinds`), the travel before it as a
    thin grey hatched bar right after the previous finish, and the wait from arrival to
    ``start_s`` as a dotted line. A robot with an ``end`` shows its final drive there.

    ``arrows``: precedence arrows between actions on different robots (default: when the plan
    has fewer than 40 actions). ``labels``: action ids inside the bars wide enough to hold them
    (default: on, up to :data:`BATCH_ACTIONS` actions; above, the chart is drawn in batches
    and without labels). ``style``: the scenario's colours (default: the mission's own).
    """
    typed = as_plan(plan)
    robots = _rows(problem, typed)
    n_actions = sum(len(v) for v in typed.schedules.values())
    if ax is None:
        ax = new_axes(gantt_size(len(robots)))
    st = Style.of(problem, style)
    kinds, colours = action_kinds(problem, typed, color_by, st)
    horizon = max([float(typed.makespan_s or 0.0)]
                  + [float(e.finish_s) for _, e in typed.entries()] + [1.0])
    batch = n_actions > BATCH_ACTIONS
    chart = _Gantt(ax, problem, kinds, colours, px_per_unit(ax, horizon * 1.02),
                   6.5 if n_actions > 40 else 8,
                   (not batch) if labels is None else labels and not batch,
                   st.palette[-1], batch=batch)
    for row, rid in enumerate(robots):
        chart.robot(row, rid, typed.schedules.get(rid, []))
    chart.flush_waits()
    if (n_actions < 40 if arrows is None else arrows):
        chart.precedence()
    _frame(ax, problem, typed, robots, horizon, n_actions)
    if legend:
        chart.legend(float(typed.makespan_s or 0.0))
    return ax
