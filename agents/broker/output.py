"""The plan as written: every robot in ``schedules``, tidied after a merge, to ``--out``
or standard output; its pictures beside it (``mission.plots.write_pictures``) once the
robots are released, never on their way out."""

from __future__ import annotations

import logging
import sys
import time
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


def write_plan(problem: Problem, plan: Plan, out: str | None) -> None:
    """To ``out``, else standard output (the pictures come later: :func:`write_pictures`)."""
    if out:
        path = Path(out)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(plan.dumps() + "\n", encoding="utf-8")
        log.info("wrote %s", path)
    else:
        sys.stdout.write(plan.dumps() + "\n")
        sys.stdout.flush()


def write_pictures(problem: Problem, plan: Plan, out: str | None) -> None:
    """The plan's pictures beside ``out`` (none without it), once the robots are released:
    bounded in time at any size (``mission.plots.write_pictures``: batched above a thousand
    actions, none above its limit, with a note)."""
    if not out:
        return
    from mission.plots import write_pictures as draw  # matplotlib only when drawing

    t0 = time.perf_counter()
    paths = draw(problem, plan, Path(out).parent)
    log.info("pictures: %d drawn in %.2f s", len(paths), time.perf_counter() - t0)
