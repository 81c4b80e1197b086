"""Phase ``executing`` (``--execute``): the robots carry the plan out; the broker keeps the
execution state from their events, repairs the plan when it cannot hold, and ends with the
report of the plan as executed.

The state is :class:`mission.execution.Execution`, fed by ``events/<robot_id>`` (each event
checked there: only the robot the plan in force gives an action to may report it). It is
served on ``execution`` (JSON) and summed up in the status object. A robot of the plan lost,
a robot of the mission that is back (or joins), or a projected end more than
``--repair-delay`` of the makespan late makes a new revision (``agents.broker.repair``).
The execution ends when every action of the plan in force is done, or when nothing can
move any more (what is left is then reported abandoned, with why); the report goes into
the plan (``execution``), which is written to ``--out`` and served on ``result``. The plan
as executed is checked then against the mission in force (amendments included) and what
the report names (``mission.rules``): ``execution.rules`` says whether every rule holds,
and which are broken if not (the run's exit status is then ``Exit.RULES``).
"""

from __future__ import annotations

import logging
import time
from typing import Any

from agents.exits import Exit
from mission.execution import (
    DONE,
    Execution,
    Tolerance,
    executed_plan,
    planned_figures,
    precedence,
)
from mission.learned import duration_stats
from mission.plan import Plan
from mission.rules import breaches, one_line, summary

from ..phases import RobotPhase
from ..retransmit import retransmit_until
from .amending import take_amendments
from .loop import AGAIN, Again, run_until
from .publish import exec_control, remind
from .receive import poll
from .repair import awaited, confirmed_cause, repair
from .state import BrokerFailure, BrokerState, Phase
from .supervision import Supervision, heal_now, poll_events

log = logging.getLogger("mrplan.broker")

#: nothing taken and nothing running for this long (wall seconds): the execution is stuck
STUCK_S = 5.0
#: "over" is repeated at least this long (wall seconds)
OVER_MIN_S = 0.5
#: this many repairs failed in a row, and nothing taken since: the execution ends (exit 3)
MAX_FAILED_REPAIRS = 3

def execute(b: BrokerState, sup: Supervision | None = None) -> None:
    """From consensus (or, ``sup`` given, from the execution a restarted broker took back)
    to the end of the execution (see the module's docstring)."""
    assert b.served.plan is not None
    plan = b.served.plan
    if sup is None:
        sup = Supervision(Execution(plan, precedence(b.base),
                                    tolerance=Tolerance.for_speedup(
                                        b.planning.speedup, early=b.planning.early)),
                          b.planning.speedup,
                          plan.started_at or time.time(), plan.makespan_s)
    with b.phase_change(Phase.EXECUTING, f"speed-up {sup.speedup:g}; the plan ends at "
                                         f"{plan.makespan_s:.1f} s"):
        b.execution = sup
    sent: dict[str, float] = {"go": time.perf_counter()}
    logged = [0.0]
    if not sup.over:
        run_until(b, lambda: _executing_step(b, sup, sent, logged),
                  look=lambda: poll_events(b))


def _executing_step(b: BrokerState, sup: Supervision, sent: dict[str, float],
                    logged: list[float]) -> bool | Again | None:
    """One look at the execution: a repair when one is due (then a look again at once),
    the reminders (``sent``: when each was last sent), its end, a summary line every 5 s
    (``logged``: when the last was); True once it is over."""
    hopeless = no_progress(b, sup)
    if hopeless is not None:
        why, code = hopeless
        log.error("execution: %s", why)
        _finish(b, sup, why)
        raise BrokerFailure(f"the execution cannot go on: {why}", code)
    cause = None if _nobody(b, sup) else confirmed_cause(b, sup) or take_amendments(b, sup)
    if cause is not None:
        repair(b, sup, cause)
        return AGAIN
    remind(b, sup, sent)
    if sup.state.complete():
        if not _awaiting(b, sup):
            _finish(b, sup, "every action is done")
    elif _stuck(b, sup) and not _healed_stall(b, sup):
        for line in blocked(sup.state):
            log.warning("stuck: %s", line)
        _finish(b, sup, "nothing can move any more")
    if time.monotonic() - logged[0] > 5.0:
        logged[0] = time.monotonic()
        log.info("execution at %.1f s: %s", sup.now(), {
            r: f"{c['done']} done, {c['running']} running, {c['waiting']} waiting"
            for r, c in sup.summary()["robots"].items()})
    return True if sup.over else None


def _awaiting(b: BrokerState, sup: Supervision) -> bool:
    """The plan in force is done, but it left out a task for want of a robot alive that a
    robot out of it could do (``repair.awaited``: frozen, cut off, restarting): wait for
    one to come back (``repair_cause`` then makes the revision that plans the task again),
    at most ``--wait-timeout`` seconds; then the task stays reported impossible."""
    who = awaited(b, sup)
    if not who:
        sup.awaiting_since = None
        return False
    if sup.awaiting_since is None:
        sup.awaiting_since = time.monotonic()
        log.warning("execution: the plan in force is done, but %s could do what it left out "
                    "as impossible: waiting %g s for one to come back", ", ".join(who),
                    b.planning.wait_timeout)
    return time.monotonic() - sup.awaiting_since <= b.planning.wait_timeout


def _stuck(b: BrokerState, sup: Supervision) -> bool:
    """Nothing running and no event taken for STUCK_S, nor a revision in force: whatever is
    left will not be done (its robot is lost and no repair took it over, or it waits on
    such an action)."""
    st = sup.state
    if any(s.status == "running" for s in st.actions.values()):
        return False
    return time.monotonic() - sup.last_taken > STUCK_S and \
        time.monotonic() - sup.repairs.last_in_force > STUCK_S


def _healed_stall(b: BrokerState, sup: Supervision) -> bool:
    """Whether the robots' own records moved a stalled execution on: a robot's ``started``
    and ``finished`` of one action both lost, and nothing waiting on it, leave the action
    waiting with no event to wait for (docs/distributed.md, the soak's seed 10093). What the
    heal took counts as an event taken."""
    def moved() -> int:
        return sum(1 for s in sup.state.actions.values() if s.status != "waiting")

    before = moved()
    heal_now(b, sup)
    if moved() == before:
        return False
    sup.last_taken = time.monotonic()
    return True


def _nobody(b: BrokerState, sup: Supervision) -> bool:
    """Nobody of the mission is alive and work is left: no repair can help (one comes
    back, and the repair for it follows). Notes since when (``sup.nobody_since``)."""
    alive = [r for r in b.robots if r in b.team.present and r not in b.team.lost]
    if alive or sup.state.complete():
        sup.nobody_since = None
        return False
    if sup.nobody_since is None:
        sup.nobody_since = time.monotonic()
        log.error("execution: nobody of the mission is left (lost: %s); waiting %g s for "
                  "one to come back", ", ".join(sorted(b.team.lost)), STUCK_S)
    return True


def no_progress(b: BrokerState, sup: Supervision) -> tuple[str, int] | None:
    """Why the execution can make no progress, and the broker's exit status; None while
    it can: nobody left for STUCK_S (exit 4, the robots are gone), or MAX_FAILED_REPAIRS
    repairs failed in a row with no event taken since the first (exit 3, no plan)."""
    now = time.monotonic()
    if _nobody(b, sup) and sup.nobody_since is not None and now - sup.nobody_since > STUCK_S:
        return (f"nobody is left: every robot of the mission is lost "
                f"({', '.join(sorted(b.team.lost))})", Exit.LOST)
    if sup.repairs.failed >= MAX_FAILED_REPAIRS and sup.last_taken < sup.repairs.failing_since:
        last = next((r.get("error") for r in reversed(sup.history.revisions) if r.get("error")), "")
        return (f"no progress: {sup.repairs.failed} repairs in a row failed and no event was "
                f"taken since the first ({last})", Exit.NO_PLAN)
    return None


def blocked(st: Execution) -> list[str]:
    """Per robot, its next action and what that waits on (predecessors not done, with their
    robots and states): why an execution stopped, in the broker's log."""
    out = []
    for r in sorted(st.queues):
        a = st.next_for(r)
        if a is None:
            continue
        waits = [f"{p} ({st.actions[p].robot}, {st.actions[p].status})"
                 for p in st.preds.get(a, ()) if p in st.actions and st.actions[p].status != DONE]
        out.append(f"{r} next {a}, waiting on " + (", ".join(waits) if waits else
                                                    "no predecessor (held, or its robot gone)"))
    return out


def _cancelled(st: Execution, action: str) -> dict[str, Any]:
    """A cancelled action as it was left: ``done`` when it had been (it is reported
    dropped too), else ``not done``."""
    old = st.dropped.get(action)
    return {"action": action, "status": "done" if old is not None and old.status == DONE
            else "not done", "robot": None if old is None else old.robot}


def _checked(b: BrokerState, sup: Supervision, executed: Plan, in_force: Plan
             ) -> dict[str, Any]:
    """The report's ``impossible`` (the tasks the plan in force could no longer do legally,
    with why) and ``rules``: the plan as executed against every rule of the mission in
    force, the impossible tasks and the actions reported not done excused."""
    impossible = list(in_force.replan.impossible) if in_force.replan is not None else []
    not_done = [a["action"] for a in sup.history.abandoned]
    found = breaches(b.base, executed, excused=[i["task"] for i in impossible] + not_done)
    amended = sum(1 for a in sup.history.amendments if a.get("ok"))
    rules = {**summary(found), "mission": b.base.name, "amendments": amended,
             "excused": {"impossible": [i["task"] for i in impossible], "not_done": not_done}}
    for i in impossible:
        log.warning("task %s was not done: it could no longer be done legally (%s)",
                    i["task"], i["why"])
    if found:
        log.error("the plan as executed breaks %d rule(s) of the mission: %s", len(found),
                  one_line(found, 10))
    return {"impossible": impossible, "rules": rules}


def _finish(b: BrokerState, sup: Supervision, why: str) -> None:
    """The report into the plan as executed (``mission.execution.executed_plan``: the
    actions done at their times; makespan, cost and lower bound of the whole mission),
    written, served; robots told it is over."""
    from .serving import serve, serve_audited, write

    st = sup.state
    rep = st.report()
    lost = set(b.team.lost)
    for a in rep["not_done"]:
        robot = st.actions[a].robot
        sup.history.abandoned.append({"action": a, "robot": robot, "why": (
            f"its robot {robot} was lost and no revision took it over" if robot in lost
            else "it waits on an action that will not be done")})
    in_force = b.served.plan
    assert in_force is not None
    cancelled = sorted({a for am in sup.history.amendments if am.get("ok")
                        for a in am.get("cancelled") or []})
    report = {**rep, "why": why, "t0": sup.t0,
              "planned_makespan_s": sup.planned_makespan,
              "planned": planned_figures(in_force),
              "revisions": sup.history.revisions, "abandoned": sup.history.abandoned,
              "amendments": sup.history.amendments, "restarts": sup.history.restarts,
              "cancelled": [_cancelled(st, a) for a in cancelled],
              "refused_from": {r: dict(c) for r, c in st.refused_from.items()},
              "out_of_service": dict(sup.out_of_service),
              "executed_once": not rep["done_more_than_once"],
              "durations": duration_stats(rep["executed"])}
    if any(a.get("ok") for a in sup.history.amendments):  # the mission in force, for whoever checks
        report["mission"] = b.base.mission.model_dump(mode="json", exclude_none=True)
    # the plan as executed over the whole mission: its figures are the execution's
    executed = executed_plan(b.base, st)
    report.update(_checked(b, sup, executed, in_force))
    plan = executed.with_execution(speedup=sup.speedup, **report)
    with b.lock:
        sup.report = {"speedup": sup.speedup, **report}
        sup.over = True
    serve(b, plan)
    log.info("execution over (%s) at %.1f s: %d revisions, %d actions not done", why,
             rep["completion_s"] or sup.now(), len(sup.history.revisions), len(rep["not_done"]))
    write(b, plan)
    tell_over(b, why)
    serve_audited(b, plan)  # again: the robots' last counters (stats.audit) came in


def tell_over(b: BrokerState, why: str) -> None:
    """``over`` (repeated) until every robot still there says it leaves (its progress:
    ``leaving``, or its token gone), for at least OVER_MIN_S and at most ``--ack-timeout``
    (a robot that missed every one asks the status: ``execution.over``)."""

    def staying() -> list[str]:
        progress = b.heard.progress
        return [r for r in b.robots if r in b.team.present
                and (r not in progress or progress[r].phase != RobotPhase.LEAVING)]

    # "over" again (to every robot: it may have been lost), also to a team all leaving
    # for the first OVER_MIN_S
    still = retransmit_until(staying, lambda _staying: exec_control(b, "over", why),
                             timeout=max(OVER_MIN_S, b.planning.ack_timeout),
                             look=lambda: poll(b), wait=b.tick, at_least=OVER_MIN_S)
    if not still:
        return
    log.warning("over: no word of leaving from %s", ", ".join(still))
