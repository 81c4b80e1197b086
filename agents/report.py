"""One-line summaries of a plan, for the logs of the CLI, the launcher and the broker."""

from __future__ import annotations

from typing import Any


def summary_line(plan: dict[str, Any]) -> str:
    n_by = {r: len(s) for r, s in plan["schedules"].items()}
    return (f"{plan.get('mission_id')}: makespan {plan['makespan_s']:.1f} s{_bound(plan)}, cost "
            f"{plan['cost_kj']:.2f} kJ, {len(plan['actions'])} actions "
            f"({', '.join(f'{r}: {n}' for r, n in n_by.items())})")


def _bound(plan: dict[str, Any]) -> str:
    """`` (lower bound B s, gap G %)`` when the plan's stats have the bound."""
    stats = plan.get("stats") or {}
    lb, gap = stats.get("lower_bound_s"), stats.get("gap")
    if not isinstance(lb, (int, float)) or not isinstance(gap, (int, float)):
        return ""
    return f" (lower bound {lb:.1f} s, gap {100 * gap:.1f} %)"
