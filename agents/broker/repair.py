"""A new revision of the plan in force while it is being carried out (``--execute``).

Causes: a robot of the plan lost with work left (``lost``), a robot of the mission back or
joining while there is work left (``back``), the projected end more than
``--repair-delay`` of the makespan late (``delay``). The repair:

1. ``hold`` to the robots: they finish what they run and start nothing new;
2. the plan as executed at mission time *t* (:meth:`Execution.as_executed`: done and running
   actions stay where they are, a lost robot's running action is done again) is cut to what
   is left for the robots alive (``agents.search.replan.remainder``), which the robots alive
   plan together for ``--replan-time`` seconds (``teamrepair``: their CBM agents, seeded
   with the plan in force repaired); without a valid plan from them, the broker's own
   search (the replan pipeline: CBM, greedy if that finds nothing); merged and tidied.
   Every merged plan is checked against the whole mission in force and what is done
   (``agents.search.replan.check_revision``): one that breaks a rule is never published, it
   is logged (``planned_by.rejected``) and the next planner is tried; with none left the
   repair fails and the plan in force stays. Tasks nobody can do legally any more are
   left out and reported (``impossible``);
3. revision + 1 goes to the robots (``plan``, repeated) until every robot alive has
   acknowledged it (``events`` ``ack``) or ``--ack-timeout``; only then it is served on
   ``result`` and ``go`` lets the robots carry on.

Every revision is recorded with its cause and timings in the execution report.
"""

from __future__ import annotations

import logging
import time
from contextlib import AbstractContextManager, nullcontext
from typing import TYPE_CHECKING, Any

from mission.errors import MissionError
from mission.execution import DONE, RUNNING, Execution, capacities, precedence
from mission.horizon import frozen_horizon, with_frozen
from mission.plan import Plan
from mission.problem import Problem
from mission.replan import Split, remaining_mission
from mission.result import Result
from transport.messages import ExecMsg, PlanMsg

from ..phases import RobotPhase
from ..retransmit import retransmit_until
from ..runtime import BROKER
from ..search.replan import Planner, ReplanFailed, remainder
from .loop import run_until
from .publish import exec_control
from .serving import as_revision, broker_replan, replan_failure
from .state import BrokerState, Phase
from .supervision import (
    DELAY_QUIET_S,
    HEAL_EVERY_S,
    Supervision,
    heal_now,
    poll_events,
    take_events,
)
from .teamrepair import team_plan

if TYPE_CHECKING:
    from ..search.replan import ReplanInfo

log = logging.getLogger("mrplan.broker")

#: the cause of a revision for a projected end too late
DELAY = "delay"
#: after "hold", this long (wall) for the events already on their way
SETTLE_S = 0.15
#: the frozen horizon covers the repair's search time and this many wall seconds more,
#: times the speed-up (mission seconds)
HORIZON_MARGIN_S = 1.0
#: the frozen actions named in a hold (the exec message's size, 16 KiB)
ALLOW_BYTES = 12 * 1024


def repair_cause(b: BrokerState, sup: Supervision) -> str | None:
    """Why the plan in force cannot hold, or None."""
    st = sup.state
    if st.complete():  # only a robot back for a task left out for want of it
        back = [r for r in awaited(b, sup) if r in b.team.present and r not in b.team.lost
                and _executing(b, r)]
        return "back " + ", ".join(back) if back else None
    lost = [r for r in st.queues if r in b.team.lost and r not in sup.repairs.handled_lost]
    for r in lost:
        if st.next_for(r) is None:
            sup.repairs.handled_lost.add(r)  # nothing left for it: no revision needed
    lost = [r for r in lost if r not in sup.repairs.handled_lost]
    if lost:
        return "lost " + ", ".join(sorted(lost))
    roster = set(b.served.plan.roster or []) if b.served.plan is not None else set()
    back = [r for r in b.robots if r in b.team.present and r not in b.team.lost
            and r not in roster and _executing(b, r)]
    if back:
        return "back " + ", ".join(back)
    now = sup.now()
    planned = b.served.plan.makespan_s if b.served.plan is not None else sup.planned_makespan
    if time.monotonic() - sup.repairs.last_revision > DELAY_QUIET_S and planned > 0:
        end = st.projected_end(now)
        if end > planned * (1 + b.planning.repair_delay) and end != float("inf"):
            return f"{DELAY}: projected end {end:.1f} s against {planned:.1f} s"
    return None


def confirmed_cause(b: BrokerState, sup: Supervision) -> str | None:
    """:func:`repair_cause`, with a delay judged on the robots' own records: what looks late
    here may be events lost on their way (an inbox shed in a flood, a lossy link), so the
    records are fetched first unless they were within :data:`HEAL_EVERY_S`; a delay still
    there after that is the robots'. A revision for a delay that was not is a search on
    every robot and a plan changed for nothing."""
    cause = repair_cause(b, sup)
    if cause is not None and cause.startswith(DELAY) \
            and time.monotonic() - sup.last_heal > HEAL_EVERY_S:
        heal_now(b, sup)
        cause = repair_cause(b, sup)
    return cause


def awaited(b: BrokerState, sup: Supervision) -> list[str]:
    """The robots of the mission out of the plan in force (lost, or back and not yet in
    it), not out of service, that can do an action of a task the plan left out as
    impossible because no robot alive could do it: their return makes the revision that
    plans the task again, so the execution waits for them before it ends
    (``execution.execute``, at most ``--wait-timeout``)."""
    plan = b.served.plan
    if plan is None or plan.replan is None:
        return []
    base = b.base
    wanted = [base.action_index[a] for i in plan.replan.impossible
              for a in i.get("no_robot") or () if a in base.action_index]
    roster = set(plan.roster or b.robots)
    return [r for r in b.robots if r not in roster and r not in sup.out_of_service
            and r in base.robot_index
            and any(base.capable[a, base.robot_index[r]] for a in wanted)]


def _executing(b: BrokerState, r: str) -> bool:
    p = b.heard.progress.get(r)
    return p is not None and p.phase == RobotPhase.SERVING


def _fault_wall(b: BrokerState, cause: str) -> float:
    """Wall time of what caused the repair: the launcher's fault report if any, else when
    the broker noticed."""
    kind, _, who = cause.partition(" ")
    robots = set(who.split(", "))
    if kind in ("lost", "back"):
        acts = ("kill", "stop") if kind == "lost" else ("cont",)
        walls = [f["wall"] for f in b.heard.fault_events
                 if f["robot"] in robots and f["action"] in acts]
        if walls:
            return float(max(walls))
        ev = [e["wall"] for e in b.team.events if e["robot"] in robots
              and e["event"] == ("lost" if kind == "lost" else "back")]
        if ev:
            return float(max(ev))
    return time.time()


def _settle(b: BrokerState, seconds: float) -> None:
    t_end = time.perf_counter() + seconds
    run_until(b, lambda: True if time.perf_counter() >= t_end else None,
              look=lambda: poll_events(b))


#: the team's plan in the replan's chain (``teamrepair``), before the broker's CBM and greedy
TEAM = "cbm-team"


def _new_plan(b: BrokerState, sup: Supervision, at: float, alive: list[str],
              frozen: dict[str, tuple[float, float]]) -> tuple[Plan, ReplanInfo, dict[str, Any]]:
    """What is left at ``at`` planned for ``alive`` and merged, through the replan's one
    chain (``agents.search.replan.plan_chain``): their agents together (``teamrepair``),
    then the broker's CBM, then the greedy build, until a valid plan comes: the next
    revision, and who planned it."""
    rev = sup.state.revision + 1
    executed = executed_with(b.base, sup.state, at, frozen)
    by: dict[str, Any] = {"by": "broker"}
    rejected: list[dict[str, Any]] = []
    team: list[Planner] = []
    t1 = 0.0
    switched = False

    def by_team(_rest: Problem) -> Result | None:
        nonlocal by
        result, by = team_plan(b, rem, rev)
        return result

    def before(name: str) -> None:
        """Past the team's plan in the chain: the broker plans the rest itself."""
        nonlocal by, t1, switched
        if team and name != TEAM and not switched:
            switched = True
            if any(r.get("solver") == TEAM for r in rejected):
                by = {**by, "by": "broker", "why": "the team's plan breaks a rule"}
            log.warning("repair: %s: the broker plans the rest itself", by.get("why"))
            t1 = time.perf_counter()

    try:
        rem = remainder(b.base, executed, at, alive, b.criteria, frozen=set(frozen),
                        not_before=at + _horizon(b, sup), history=sup.state.history())
        t1 = time.perf_counter()
        if rem.rest is not None and b.planning.replan_time > 0:
            team.append((TEAM, by_team))
        merged, info = broker_replan(b, b.base, executed, at, alive, rev, rem=rem,
                                     rejected=rejected, first=team, before=before)
        if info.solver == TEAM:
            return _dressed(b, sup, merged, alive, rev, info.split.kept_actions), info, by
        if rejected:
            by["rejected"] = rejected
        by["broker_s"] = round(time.perf_counter() - t1, 3)
    except MissionError as err:
        raise replan_failure(err) from None
    return _dressed(b, sup, merged, alive, rev, info.split.kept_actions), info, by


def _dressed(b: BrokerState, sup: Supervision, merged: Plan, alive: list[str],
             rev: int, kept: set[str]) -> Plan:
    """The merged plan as a revision of the plan in force: tidied, every robot, the run's
    fields, its precedence and clock (and the amended mission) for the robots. A kept
    action (done, running, frozen) waits on no action planned again: the remainder makes an
    action that must come before a kept one impossible (``mission.replan``)."""
    assert b.served.plan is not None
    merged = as_revision(b, b.base, merged, alive, "cbm-distributed+repair",
                         b.served.plan.stats, rev)
    planned = {e.action for _, e in merged.entries()}
    preds = _revision_preds(precedence(b.base), planned, kept)
    extra: dict[str, Any] = {"preds": preds}
    # the robots check the plan against the mission it carries: the amended one, or the
    # whole mission when the revision gives work to a robot out of the roster they hold (one
    # restarted during planning and back now: their mission does not know it)
    outside = any(es for r, es in merged.schedules.items() if r not in b.rs.roster)
    if outside or any(a.get("ok") for a in sup.history.amendments):
        extra["mission"] = b.base.mission.model_dump(mode="json", exclude_none=True)
    return merged.with_execution(speedup=sup.speedup, **extra)


def _revision_preds(mission: dict[str, set[str]], planned: set[str], kept: set[str]
                    ) -> dict[str, list[str]]:
    """Each planned action's predecessors among the planned ones (a kept action's are kept
    ones: the remainder plans nothing that must come before a kept action, and the revision
    check refuses a plan that would)."""
    out: dict[str, list[str]] = {}
    for a, ps in mission.items():
        if a not in planned:
            continue
        mine = ps & planned
        if a in kept and not mine <= kept:  # never: the rules were checked before this
            raise ReplanFailed(f"{a} is kept but would wait on {sorted(mine - kept)}")
        if mine:
            out[a] = sorted(mine)
    return out


def _freeze(b: BrokerState, sup: Supervision, at: float, alive: list[str],
            cause: str) -> dict[str, tuple[float, float]]:
    """The frozen horizon at ``at`` (``mission.horizon``: what the robots alive may go on
    with while the revision is made, about as long as it takes), told to the robots with
    a new ``hold``. None after an amendment (the amended mission's precedence may reach
    into it)."""
    keep = {} if cause.startswith("amend") else \
        frozen_keep(b.base, sup.state, at, alive, _horizon(b, sup), b.lock)
    _hold(b, sup, f"repairing; {len(keep)} actions go on", sorted(keep))
    return keep


def executed_with(base: Problem, state: Execution, at: float,
                  frozen: dict[str, tuple[float, float]],
                  lock: AbstractContextManager[Any] | None = None) -> Plan:
    """The plan as executed at ``at`` with ``frozen`` kept as planned, of the actions the
    mission still has (an amendment may have cancelled some): what a replan starts from."""
    with lock if lock is not None else nullcontext():
        out = with_frozen(state.as_executed(at), frozen)
    known = base.action_index
    out.schedules = {r: [e for e in es if e.action in known] for r, es in out.schedules.items()}
    return out


def frozen_keep(base: Problem, state: Execution, at: float, alive: list[str],
                horizon_s: float, lock: AbstractContextManager[Any] | None = None
                ) -> dict[str, tuple[float, float]]:
    """The frozen horizon of ``state`` at ``at`` (``mission.horizon.frozen_horizon``, no new
    claim) that the replan keeps whole: none of it in a branch the replan would abandon,
    nor ahead of an action it would make impossible (a batch action frozen while a plant
    of its group may still switch to the batch's way), and within the size of a hold."""
    guard = lock if lock is not None else nullcontext()
    known = base.action_index
    exclude: set[str] = set()
    caps = capacities(base)  # no new claim is frozen (mission.horizon)
    impossible: set[str] | None = None
    for _ in range(3):  # not what the replan would abandon (a branch nobody left can end)
        with guard:
            frozen = frozen_horizon(state, alive, at, horizon_s, exclude, caps)
        size, keep = 0, {}
        for a, t in sorted(frozen.items(), key=lambda x: x[1][0]):  # the message's size
            size += len(a.encode()) + 3
            if a not in known or size > ALLOW_BYTES:
                break
            keep[a] = t
        if not keep:
            return {}
        if impossible is None:  # the tasks impossible without any frozen action
            _, split = remaining_mission(base, executed_with(base, state, at, {}, lock), at,
                                         alive, history=state.history())
            impossible = {i["task"] for i in split.impossible}
        _, split = remaining_mission(base, executed_with(base, state, at, frozen, lock), at,
                                     alive, set(keep), state.history())
        bad = set(split.abandoned) & set(keep)
        bad |= {k for i in split.impossible if i["task"] not in impossible
                for k in i["kept_successors"] if k in keep}
        if not bad:
            return keep
        exclude |= bad
    return {}


def _horizon(b: BrokerState, sup: Supervision) -> float:
    """Mission seconds until a revision made now is in force (about)."""
    return sup.speedup * (b.planning.replan_time + HORIZON_MARGIN_S)


def _hold(b: BrokerState, sup: Supervision, reason: str, allow: list[str]) -> None:
    node = b.net
    node.publish(node.keys.exec, ExecMsg(sender=BROKER, mission_id=b.mid, seq=node.next_seq(),
                                         revision=b.rs.revision, command="hold",
                                         plan_revision=sup.state.revision, reason=reason,
                                         allow=allow), block=True)


#: revisions made in a row while the execution moves on under them, before the repair gives up
ATTEMPTS = 3


def _conflicts(sup: Supervision, plan: Plan, alive: list[str],
               split: Split | None = None, preds: dict[str, set[str]] | None = None
               ) -> list[str]:
    """Actions the execution has moved on with since the revision's snapshot that ``plan``
    gives to another robot: done (by the robot the state names), or running on a robot
    alive. A revision that moved them would say that robot did what another did (a late
    report of a finish: the snapshot had the action waiting). With the snapshot's ``split``
    and the mission's ``preds``: also an action started since the snapshot (a hold that
    came late) that must wait on one the revision plans anew: it would come after it."""
    owner = {e.action: r for r, es in plan.schedules.items() for e in es}
    out = []
    for a, st in sup.state.actions.items():
        new = owner.get(a)
        if new is None:
            continue
        moved_on = st.status == DONE or (st.status == RUNNING and st.robot in alive)
        if new != st.robot and moved_on:
            out.append(a)
        elif split is not None and preds is not None and st.status in (DONE, RUNNING) \
                and a not in split.kept_actions \
                and any(p in owner and p not in split.kept_actions for p in preds.get(a, ())):
            out.append(a)
    return sorted(out)


def repair(b: BrokerState, sup: Supervision, cause: str) -> None:
    """Hold, replan what is left, have the revision acknowledged, serve it, go."""
    t0 = time.perf_counter()
    fault_wall = _fault_wall(b, cause)
    dead = sorted(r for r in sup.state.queues if r in b.team.lost)
    log.warning("execution: the plan cannot hold (%s): repairing", cause)
    with b.lock:
        sup.repairs.under_way = True
    try:
        _repair(b, sup, cause, t0, fault_wall, dead)
    finally:
        with b.lock:
            sup.repairs.under_way = False


def _repair(b: BrokerState, sup: Supervision, cause: str, t0: float, fault_wall: float,
            dead: list[str]) -> None:
    exec_control(b, "hold", cause)
    _settle(b, SETTLE_S)
    heal_now(b, sup)  # what the robots did, with any event lost on its way
    alive = [r for r in b.robots if r in b.team.present and r not in b.team.lost]
    info: dict[str, Any] = {"revision": sup.state.revision + 1, "cause": cause,
                            "alive": alive, "dead": dead}
    try:
        for _ in range(ATTEMPTS):  # again while the plan moves what has moved on
            at = sup.now()
            frozen = _freeze(b, sup, at, alive, cause)
            new, done, by = _new_plan(b, sup, at, alive, frozen)
            take_events(b)
            with b.lock:
                moved = _conflicts(sup, new, alive, done.split, precedence(b.base))
            if not moved:
                break
            log.warning("repair: %s started or finished meanwhile on the robot the revision "
                        "takes it from: made again", ", ".join(moved[:5]))
        else:
            raise ReplanFailed(f"the execution moved on under {ATTEMPTS} revisions in a row "
                               f"({', '.join(moved[:5])}): none published")
    except ReplanFailed as exc:
        info.update(error=f"the robots alive cannot complete what is left: {exc.reason}",
                    at_s=round(sup.now(), 3))
        log.error("repair failed: %s; the plan in force stays", info["error"])
        _record(b, sup, info, dead)
        with b.lock:
            if sup.repairs.failed == 0:
                sup.repairs.failing_since = time.monotonic()
            sup.repairs.failed += 1
        exec_control(b, "go", "no revision")
        return
    with b.lock:
        sup.state.revise(new)
        sent = (new.execution.preds if new.execution is not None else None) or {}
        sup.state.preds = {**precedence(b.base), **{a: set(ps) for a, ps in sent.items()}}
    acks = _acknowledged(b, sup, new, alive, sorted(frozen))
    from .serving import serve

    serve(b, new, new.revision, phase=Phase.EXECUTING)
    in_force = sup.now()  # from here on, robots start what the revision gives them
    for _ in range(3):
        exec_control(b, "go", cause)
    split = done.split
    info.update({**done.as_dict(), **info, "at_s": round(at, 3),
                 "in_force_s": round(in_force, 3), "planned_by": by, "frozen": sorted(frozen),
                 "repair_s": round(time.perf_counter() - t0, 3),
                 "fault_to_revision_s": round(time.time() - fault_wall, 3), "acks": acks,
                 "makespan_s": round(new.makespan_s, 3), "cost_kj": round(new.cost_kj, 3)})
    _record(b, sup, info, dead)
    with b.lock:
        sup.repairs.failed, sup.repairs.last_in_force = 0, time.monotonic()
    log.warning("revision %d in force (%s): makespan %.1f s, %d actions kept, %d to do again, "
                "%d abandoned; planned by %s; %.2f s from the fault", new.revision, cause,
                new.makespan_s, len(split.kept_actions), len(split.lost), len(split.abandoned),
                _who(by), info["fault_to_revision_s"])


def _who(by: dict[str, Any]) -> str:
    if by.get("by") == "team":
        return f"the team ({by.get('chosen')}'s plan of {', '.join(by.get('asked', []))})"
    return "the broker"


def _record(b: BrokerState, sup: Supervision, info: dict[str, Any], dead: list[str]) -> None:
    with b.lock:
        sup.history.revisions.append(info)
        sup.repairs.handled_lost.update(dead)
        sup.repairs.last_revision = time.monotonic()


def _acknowledged(b: BrokerState, sup: Supervision, plan: Plan, alive: list[str],
                  allow: list[str]) -> dict[str, str]:
    """The revision to the robots (repeated) until every robot alive acknowledged it, or
    ``--ack-timeout``; who did."""
    node = b.net
    rev = plan.revision or 0
    msg = PlanMsg(sender=BROKER, mission_id=b.mid, seq=0, revision=b.rs.revision,
                  plan_revision=rev, plan=plan.to_json())

    def send(_waiting: list[str]) -> None:
        node.publish(node.keys.plan, msg.model_copy(update={"seq": node.next_seq()}),
                     block=True)
        _hold(b, sup, f"revision {rev}", allow)

    retransmit_until(
        lambda: [r for r in alive if sup.acks.get(r, -1) < rev and r not in b.team.lost],
        send, timeout=b.planning.ack_timeout, look=lambda: poll_events(b), wait=b.tick)
    return {r: ("ok" if sup.acks.get(r, -1) >= rev else "missing") for r in alive}
