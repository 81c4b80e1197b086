"""The Pareto front of the search (makespan against cost), the chosen plan marked."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any, Union

from ..plan import Plan
from .common import PALETTE, WIDTH_IN, PlanLike, as_plan, new_axes, plain_frame

if TYPE_CHECKING:
    from matplotlib.axes import Axes

#: another plan to show: ``(label, makespan_s, cost_kj)`` or ``(label, plan)``
Other = Union[tuple[str, float, float], tuple[str, Union[Plan, Mapping[str, Any]]]]
_MARKERS = ["o", "s", "^", "D", "v", "P", "X"]


def _point(item: Other) -> tuple[str, float, float]:
    if len(item) == 2:
        label, other = item[0], item[1]
        if isinstance(other, Plan):
            return str(label), float(other.makespan_s), float(other.cost_kj)
        assert isinstance(other, Mapping)
        return str(label), float(other["makespan_s"]), float(other["cost_kj"])
    label, om, oc = item  # type: ignore[misc]
    return str(label), float(om), float(oc)


def _chosen(ax: Axes, plan: Plan) -> None:
    m, c = float(plan.makespan_s), float(plan.cost_kj)
    weights = ", ".join(f"{k} {float(v):g}" for k, v in plan.criteria.items())
    label = "chosen plan" + (f" (weights: {weights})" if weights else "")
    ax.scatter([m], [c], s=220, marker="*", color="#d62728", edgecolor="black",
               linewidth=0.6, zorder=5, label=label)
    ax.annotate(f"{m:.0f} s, {c:.1f} kJ", (m, c), xytext=(10, 8),
                textcoords="offset points", fontsize=8.5, color="#d62728")


def plot_front(
    plan: PlanLike,
    ax: Axes | None = None,
    others: Sequence[Other] | None = None,
) -> Axes:
    """The Pareto front of the search (``plan.pareto_front``, makespan vs cost) as a
    staircase, with the chosen plan highlighted; ``others`` overlays more plans, each
    ``(label, makespan_s, cost_kj)`` or ``(label, plan)`` (greedy, CP-SAT...)."""
    typed = as_plan(plan)
    if ax is None:
        ax = new_axes((WIDTH_IN, 6.0))
    front = sorted((float(p.makespan_s), float(p.cost_kj)) for p in typed.pareto_front)
    if front:
        xs = [m for m, _ in front]
        ys = [c for _, c in front]
        ax.step(xs, ys, where="post", color="#4e79a7", lw=1.0, alpha=0.6, zorder=2)
        ax.scatter(xs, ys, s=28, color="#4e79a7", edgecolor="white", linewidth=0.5, zorder=3,
                   label=f"Pareto front ({len(front)} plan{'s' if len(front) != 1 else ''})")
    _chosen(ax, typed)
    for i, item in enumerate(others or []):
        label, om, oc = _point(item)
        colour = PALETTE[(i + 1) % len(PALETTE)]
        ax.scatter([om], [oc], s=70, marker=_MARKERS[i % len(_MARKERS)], color=colour,
                   edgecolor="black", linewidth=0.5, zorder=4, label=label)
        ax.annotate(label, (om, oc), xytext=(7, -12), textcoords="offset points",
                    fontsize=8.5, color=colour)
    ax.set_xlabel("makespan (s)")
    ax.set_ylabel("cost (kJ)")
    ax.grid(color="#e6e6e6", lw=0.6)
    ax.margins(0.08)
    plain_frame(ax)
    ax.set_title(f"{typed.label()}: makespan vs cost", fontsize=11)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="upper right", fontsize=8.5, frameon=False)
    return ax
