"""One-line summaries of a plan, for the logs of the CLI, the launcher and the broker."""

from __future__ import annotations

from typing import Any


def summary_line(plan: dict[str, Any]) -> str:
    n_by = {r: len(s) for r, s in plan["schedules"].items()}
    return (f"{plan.get('mission_id')}: makespan {plan['makespan_s']:.1f} s, cost "
            f"{plan['cost_kj']:.2f} kJ, {len(plan['actions'])} actions "
            f"({', '.join(f'{r}: {n}' for r, n in n_by.items())})")
