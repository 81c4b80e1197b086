"""One-line summaries of a plan, for the logs of the CLI, the launcher and the broker."""

from __future__ import annotations

from typing import Any

from mission.plan import Plan


def summary_line(plan: Plan | dict[str, Any]) -> str:
    """:meth:`Plan.summary` of a plan or of its JSON dict (read as it is, not validated:
    a plan the launcher just received is summarised, never rejected, here)."""
    if isinstance(plan, Plan):
        return plan.summary()
    return Plan.model_construct(**plan).summary()
