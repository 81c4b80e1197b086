"""A restarted broker (same mission id, same endpoints) takes over from the robots'
``state``: a plan they hold is served again as it was; a search in progress goes on with
their roster, revision, elites and archives, and the time already searched counts.

While executing (``--execute``, :func:`resume_execution`), the plan they hold is the
revision in force and the execution goes on from what they report of it
(``StateMsg.execution``): each action's state from the robot the plan gives it to, or, for
a robot that does not answer (dead meanwhile), from the others' record of its events; the
mission clock is the plan's (``started_at``, ``execution.speedup``). Everything is taken
through the execution model's checks, as live events are."""

from __future__ import annotations

import json
import logging
import time
from collections import Counter
from typing import Any

from agents.exits import Exit
from mission.errors import Issue, MissionError
from mission.execution import DONE, RUNNING, Execution, Tolerance, precedence
from mission.plan import Plan, plan_of_mission
from mission.problem import Problem
from transport.messages import StateMsg, mission_digest

from ..phases import RobotPhase
from ..retransmit import retransmit_until
from ..roster import in_base_order, roster_mission
from ..runtime import amended_in, compile_amended
from ..search.merge import evaluate_claim
from .loop import run_until
from .publish import control, exec_control, publish_mission, send_plan
from .receive import ask_states, offer
from .records import take_records
from .rosters import set_roster
from .serving import serve
from .state import BrokerFailure, BrokerState, Phase
from .supervision import Supervision, poll_events, take_events
from .trust import trusted_plans

log = logging.getLogger("mrplan.broker")


def restore(b: BrokerState, states: list[StateMsg]) -> bool:
    """Take over from a broker that died; True when the robots hold a finished plan."""
    good = _same_mission(b, states)
    if not good:
        return False
    top = max(good, key=lambda s: s.revision)
    _await_tokens(b, in_base_order(b.robots, top.robots), {s.sender for s in states})
    late = _late_answers(b, good, in_base_order(b.robots, top.robots))
    states.extend(late)  # resume_execution reads them too
    good = good + _same_mission(b, late)
    top = max(good, key=lambda s: s.revision)
    held = [s for s in good if isinstance(s.plan, dict) and "schedules" in s.plan]
    roster = in_base_order(b.robots, top.robots)
    if not set_roster(b, roster, "restored from the robots", revision=top.revision):
        raise BrokerFailure(b.rs.blocked or "cannot restore the mission", Exit.NO_PLAN)
    b.served.restored = {"from": sorted(s.sender for s in good), "revision": top.revision,
                         "roster": roster, "wall": time.time()}
    plans = [(s, plan) for s in trusted_plans(b, held) if (plan := _plan_of(b, s)) is not None]
    b.net.link_filter.start()
    if plans:
        _restore_plan(b, plans, top.revision)
        return True
    _restore_search(b, good)
    return False


def _late_answers(b: BrokerState, good: list[StateMsg], roster: list[str]) -> list[StateMsg]:
    """The states of robots that answered late. Ask once more when robots of the roster are there but were not when the first
    answers came (a robot that reconnected a moment later): what they hold counts too."""
    answered = {s.sender for s in good}
    if all(r in answered or r not in b.team.present for r in roster):
        return []
    return [s for s in ask_states(b) if s.sender not in answered and s.digest
            and s.phase not in (RobotPhase.WAITING, RobotPhase.ERROR)]


def _same_mission(b: BrokerState, states: list[StateMsg]) -> list[StateMsg]:
    """The states of robots that plan this very mission (its digest for their roster)."""
    good: list[StateMsg] = []
    for s in states:
        if not s.robots or any(r not in b.robots for r in s.robots):
            continue
        data = roster_mission(b.base, in_base_order(b.robots, s.robots))
        if mission_digest(data, b.criteria) != s.digest:
            log.warning("robot %s plans another version of mission %s: not restored from",
                        s.sender, b.mid)
            continue
        good.append(s)
    return good


def _plan_of(b: BrokerState, s: StateMsg) -> Plan | None:
    """The plan a robot holds, if it is a plan of the mission (``plan_of_mission``, the
    robots' own check of every plan they keep; of the amended mission it carries, while
    executing after ``mrplan amend``)."""
    if not isinstance(s.plan, dict):
        return None
    try:
        return plan_of_mission(s.plan, amended_of(b, s.plan) or b.base,
                               f"robot {s.sender}'s plan")
    except MissionError as err:
        log.warning("%s", err)
        return None


def amended_of(b: BrokerState, data: dict[str, Any]) -> Problem | None:
    """The amended mission an execution's revision carries (``execution.mission``, after
    ``mrplan amend``), compiled as the broker compiled it; None when it carries none. One
    that does not compile, or changes the robots, is a MissionError (the plan is not
    restored from)."""
    mission = amended_in(data) if b.planning.execute else None
    if mission is None:
        return None
    _, problem = compile_amended(mission, b.base.source, b.criteria)
    if problem.robot_ids != b.base.robot_ids:
        raise MissionError([Issue("the amended mission", "its robots are not the mission's")])
    return problem


def _restore_plan(b: BrokerState, plans: list[tuple[StateMsg, Plan]], revision: int) -> None:
    """The plan of the highest revision the robots hold (the most common copy of it)."""
    restored = b.served.restored
    assert restored is not None
    best_rev = max(s.plan_revision for s, _ in plans)
    cands = [p for s, p in plans if s.plan_revision == best_rev]
    texts = [json.dumps(p.to_json(), sort_keys=True) for p in cands]
    text, _ = Counter(texts).most_common(1)[0]
    plan = cands[texts.index(text)]
    restored["plan_revision"] = best_rev
    roster_p = plan.roster
    if roster_p and all(r in b.robots for r in roster_p):
        roster = in_base_order(b.robots, roster_p)
        if roster != b.rs.roster:
            set_roster(b, roster, "the plan's roster", revision=revision)
    started = plan.started_at
    b.served.t_consensus_wall = float(started) if started is not None else time.time()
    serve(b, plan, best_rev)
    with b.lock:
        b.clock.t_plan = time.perf_counter()
    log.warning("restarted: the robots %s hold plan revision %d of %s: serving it again",
                ", ".join(restored["from"]), best_rev, b.mid)
    control(b, "done", None, "consensus reached (restored)")
    _lose_absent(b, b.rs.roster)


def _restore_search(b: BrokerState, good: list[StateMsg]) -> None:
    """A search in progress: its elites and archives re-evaluated, its time counted."""
    restored = b.served.restored
    assert restored is not None
    rs = b.rs
    for s in good:
        if s.revision != rs.revision:
            continue
        kept = []
        for e in list(s.archive) + list(s.elites):
            got = evaluate_claim(rs.problem, rs.ev, e.routes)
            if got is not None:
                kept.append(got)
                offer(b, got, s.sender)
        if kept:
            b.heard.last_elites[s.sender] = kept
    searched = max((s.search_s for s in good if s.revision == rs.revision), default=0.0)
    now = time.perf_counter()
    clock = b.clock
    with b.phase_change(Phase.PLANNING, "the search taken back"):
        clock.t_plan = now - searched
        clock.t_search = now - searched
        clock.t_improved = now
    if b.planning.time_limit is not None:
        clock.deadline = max(clock.t_search + b.planning.time_limit,
                             now + b.planning.replan_time)
    best = b.best.claim
    restored["searched_s"] = round(searched, 3)
    restored["best"] = None if best is None else [best[1], best[2]]
    log.warning("restarted: robots %s plan revision %d (roster %s) for %.1f s already; "
                "best %s; going on", ", ".join(restored["from"]), rs.revision,
                ", ".join(rs.roster), searched,
                "none" if best is None else f"{best[1]:.1f} s / {best[2]:.2f} kJ")
    publish_mission(b)
    _lose_absent(b, rs.roster)


def _await_tokens(b: BrokerState, robots: list[str], answered: set[str],
                  grace: float = 3.0) -> None:
    """The robots that answered are there; the others get ``grace`` seconds for their
    tokens to show."""
    with b.lock:
        b.team.present |= {r for r in answered if r in b.robots}
    t_end = time.perf_counter() + grace
    run_until(b, lambda: True if all(r in b.team.present for r in robots)
              or time.perf_counter() >= t_end else None, wait=lambda: time.sleep(0.02))


def _lose_absent(b: BrokerState, robots: list[str]) -> None:
    """Robots of the restored roster that are not there died while no broker watched."""
    for r in robots:
        if r not in b.team.present:
            log.warning("robot %s of the restored roster is not there: lost", r)
            b.team.present.add(r)
            b.team.lost.add(r)
            b.team.events.append({"robot": r, "event": "lost", "t_s": b.t(),
                                  "wall": time.time(), "phase": b.phase.value})
            b.rs.dirty = True


def resume_execution(b: BrokerState, states: list[StateMsg]) -> Supervision:
    """The execution taken back (see the module's docstring)."""
    plan = b.served.plan
    assert plan is not None
    clock = plan.clock(b.planning.speedup)
    amended = amended_of(b, plan.to_json())  # compiled before: it does
    before = set(b.base.action_ids)
    if amended is not None:  # the mission as amended before the restart
        b.base = amended
    sup = Supervision(Execution(plan, precedence(b.base),
                                tolerance=Tolerance.for_speedup(
                                    clock.speedup, early=b.planning.early)),
                      clock.speedup, clock.t0, plan.makespan_s)
    taken = take_records(sup.state, states, b.robots)
    revision = sup.state.revision
    behind = sorted(s.sender for s in states if s.plan_revision < revision)
    with b.phase_change(Phase.EXECUTING, "the execution taken back"):
        b.execution = sup
    take_events(b)  # what they reported since they answered
    _bring_up(b, sup, behind)
    restored = b.served.restored
    record = {"at_s": round(sup.now(), 3), "revision": revision, "taken": taken,
              "from": sorted(s.sender for s in states),
              "done": sum(1 for x in sup.state.actions.values() if x.status == DONE),
              "running": sum(1 for x in sup.state.actions.values() if x.status == RUNNING),
              "behind": behind}
    sup.history.restarts.append(record)
    if amended is not None:  # its revisions carry the amended mission on to the robots
        now = set(amended.action_ids)
        sup.history.amendments.append({"request": "(before the restart)", "from": "the plan held",
                               "ok": True, "added": sorted(now - before),
                               "cancelled": sorted(before - now)})
    if restored is not None:
        restored["execution"] = record
    log.warning("restarted: executing revision %d from %.1f s on (%d done, %d running, %d "
                "records taken from the robots)", revision, record["at_s"], record["done"],
                record["running"], taken)
    return sup


def _bring_up(b: BrokerState, sup: Supervision, behind: list[str]) -> None:
    """Robots on an older revision (the broker died while sending one) get the plan in
    force again until they acknowledge it or ``--ack-timeout``; then ``go`` to everyone (a
    robot held by the broker that died starts again)."""
    rev = sup.state.revision
    left = list(behind)

    def still_behind() -> list[str]:  # once up to date or lost, a robot is left out
        left[:] = [r for r in left if sup.acks.get(r, -1) < rev and r not in b.team.lost]
        return left

    if left:
        retransmit_until(still_behind, lambda _left: send_plan(b),
                         timeout=b.planning.ack_timeout, look=lambda: poll_events(b),
                         wait=b.tick)
    for _ in range(3):
        exec_control(b, "go", "the broker restarted")
