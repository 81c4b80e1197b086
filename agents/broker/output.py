"""The plan as written: every robot in ``schedules``, tidied after a merge, to ``--out``
(with pictures beside it: ``mission.plots.write_pictures``) or standard output."""

from __future__ import annotations

import logging
import sys
from pathlib import Path

from mission.plan import Plan
from mission.problem import Problem

log = logging.getLogger("mrplan.broker")


def with_every_robot(robots: list[str], plan: Plan) -> Plan:
    """Every robot of the mission in ``schedules``, in the mission's order (robots out of
    the roster get nothing)."""
    sched = plan.schedules
    plan.schedules = {r: sched.get(r, []) for r in robots}
    for r, s in sched.items():
        plan.schedules.setdefault(r, s)
    return plan


def tidy_merged(problem: Problem, plan: Plan) -> Plan:
    """A merged plan made true to itself (``mission.replan.retotal``; the remaining
    mission's resources, branches and stage 1 dropped: they are not the merged plan's)."""
    from mission.replan import retotal

    plan = plan.model_copy(update={"resources": None, "branches": None, "stage1": None})
    return retotal(problem, plan)


def write_plan(problem: Problem, plan: Plan, out: str | None, pictures: bool) -> None:
    """To ``out`` (pictures of ``problem`` beside it if ``pictures``), else standard output."""
    if out:
        path = Path(out)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(plan.dumps() + "\n", encoding="utf-8")
        log.info("wrote %s", path)
        if pictures:
            from mission.plots import write_pictures  # matplotlib only when drawing

            write_pictures(problem, plan, path.parent)
    else:
        sys.stdout.write(plan.dumps() + "\n")
        sys.stdout.flush()
