"""Everything a robot takes in: the broker's mission, control, proposals and plans, peers'
elites, the broker's token and status.

This is the one place where a robot takes messages in. Nothing received is trusted: a
broker-only kind from another sender is ignored (``ignored``), a message of another
revision is counted (``stale``) and dropped, a mission whose digest does not match its
content is dropped (``bad_missions``), peers' genotypes are re-evaluated by the agent
(``CBMAgent.receive``) and a proposal is checked against this robot's own schedule.
"""

from __future__ import annotations

import json
import logging
import time
from typing import TYPE_CHECKING, Any

from agents.exits import Exit
from mission.errors import Issue, MissionError
from mission.plan import plan_of_mission
from mission.problem import compile_mission
from mission.schedule import OK
from transport.messages import AckMsg, MissionMsg, ProposalMsg, mission_digest

from ..phases import Phase
from ..runtime import BROKER
from ..search.cbm import Message
from ..statusdoc import StatusDoc
from .build import build
from .execute import amended_problem
from .phase import SEARCHING, Leave, RobotFailure, RobotPhase
from .report import progress, send_final

if TYPE_CHECKING:
    from .main import Robot

log = logging.getLogger("mrplan.robot")

#: status queries a second the whole team sends while it waits for "done" (``ask_broker``)
ASKS_PER_S = 8.0


def check_alive(r: Robot) -> None:
    if r.session.parent.gone():
        raise RobotFailure("the launcher is gone", Exit.LOST)
    for _key, alive in r.session.broker_watch.drain():
        r.contact.present = alive
        if alive:
            if r.contact.lost_at is not None:
                log.warning("the broker is back after %.2f s",
                            time.monotonic() - r.contact.lost_at)
            r.contact.lost_at = None
        elif r.contact.lost_at is None:
            r.contact.lost_at = time.monotonic()
            log.warning("the broker's token is gone (phase %s): %s", r.phase,
                        "going on" if r.phase != RobotPhase.SERVING else "serving still")
            if r.phase in (RobotPhase.FINAL, RobotPhase.ACKED, RobotPhase.REJECTED) and r.agent is not None:
                # keep searching (and the last consensus) until a broker comes back
                r.set_phase(RobotPhase.SEARCHING)
                r.worker.resume()
    if r.contact.lost_at is not None and r.phase != RobotPhase.SERVING:
        gone = time.monotonic() - r.contact.lost_at
        if gone > r.config.wait_timeout:
            if r.agreed.proposal is not None and r.agreed.ok:
                log.warning("no broker for %.0f s: leaving with my last consensus", gone)
                raise Leave()
            raise RobotFailure(f"the broker has been gone for {gone:.0f} s", Exit.LOST)


def on_mission(r: Robot, msg: MissionMsg) -> None:
    if msg.sender != BROKER:
        r.ignored += 1
        return
    cur = r.mission
    if cur is not None:
        if msg.revision < cur.revision:
            r.stale += 1
            return
        if msg.revision == cur.revision and msg.digest == cur.digest:
            # a repeat, or a restarted broker going on where the last one was: what is
            # in force stays (its content not even read: a 1,000-plant mission is 2 MB)
            return
    if mission_digest(msg.mission, msg.criteria_override) != msg.digest:
        r.bad_missions += 1  # garbled in flight, or not a broker of ours
        log.debug("a mission whose digest does not match its content: ignored")
        return
    if r.phase == RobotPhase.SERVING:
        serve_revision(r, msg)
        return
    if r.rid not in msg.robots:
        # not in this roster: joining late (the broker takes it in with the next
        # revision) or left out; a robot no roster ever has gives up at --wait-timeout
        with r.state_lock:
            r.mission = msg
        r.set_phase(RobotPhase.BENCHED)
        log.warning("revision %d of the mission leaves me out (roster %s): waiting",
                    msg.revision, ", ".join(msg.robots))
        progress(r, force=True)
        return
    # the broker hears at once that this revision arrived (it repeats the mission to
    # robots that do not say so), then the robot compiles it (seconds at 1,000 plants)
    progress(r, force=True, revision=msg.revision)
    build(r, msg)


def serve_revision(r: Robot, msg: MissionMsg) -> None:
    """A roster revision that comes after consensus: one this robot had no time to take
    while it built the one before (a rebuild slower than the team's agreement on the next
    roster; every plan, giving work to a robot of that roster, would be refused here). No
    search any more, but the plans to come are of it: compiled, it is the mission in force
    here (docs/distributed.md, the soak's findings)."""
    cur = r.mission
    if cur is None or msg.revision <= cur.revision or r.rid not in msg.robots:
        r.stale += 1
        return
    try:
        problem = compile_mission(msg.mission, msg.source or r.mid, msg.criteria_override)
    except MissionError as err:
        r.bad_missions += 1
        log.warning("revision %d of the mission does not compile here: %s", msg.revision, err)
        return
    with r.state_lock:
        r.mission, r.problem = msg, problem
    log.warning("revision %d of the mission (roster %s) came after consensus: the plans to "
                "come are checked against it", msg.revision, ", ".join(msg.robots))


def take_elites(r: Robot) -> None:
    msgs = r.elites_box.drain()
    if r.agent is None or r.mission is None or r.phase not in SEARCHING:
        return
    for m in msgs:
        if m.sender == r.rid or m.sender not in r.mission.robots:
            r.ignored += 1
            continue
        if m.revision != r.revision:
            r.stale += 1
            continue
        elites = [(e.routes, e.makespan, e.cost) for e in m.elites]
        # re-evaluated by the agent on its own thread, before its next cycle (the weights
        # taken only if they name its operators)
        r.worker.offer(Message(m.sender, m.best_score, elites, m.weights))


def controls(r: Robot) -> None:
    stop = False
    for m in r.session.boxes.control.drain():
        if m.sender != BROKER:
            r.ignored += 1
            continue
        if m.robots is not None and r.rid not in m.robots:
            continue
        if m.command == "done":
            if not r.contact.done_seen:
                log.info("the broker is done (%s)", m.reason or "consensus")
            r.contact.done_seen = True
        elif m.command == "stop":
            if m.revision != r.revision or r.agent is None or \
                    r.phase in (RobotPhase.BENCHED, RobotPhase.SERVING, RobotPhase.WAITING):
                r.stale += 1
                continue
            stop = True
    if stop:  # once for every repeat that came meanwhile (again, if the broker missed it)
        send_final(r)


def proposals(r: Robot) -> None:
    for p in r.session.boxes.proposal.drain():
        if p.sender != BROKER:
            r.ignored += 1
            continue
        if r.agent is None or p.revision != r.revision or r.phase in (
                RobotPhase.BENCHED, RobotPhase.SERVING, RobotPhase.WAITING):
            r.stale += 1
            continue
        ok, reason = check_proposal(r, p)
        if r.agreed.acked_seq != p.seq:
            log.info("proposal %d (revision %d): %s (%s)", p.seq, p.revision,
                     "ack" if ok else "REJECT", reason)
        r.agreed.acked_seq = p.seq
        r.agreed.ok = ok
        if ok:
            with r.state_lock:
                r.agreed.proposal = p
        if r.record.t_search_end == 0.0 or r.phase in SEARCHING:
            r.record.t_search_end = time.perf_counter()
        r.set_phase(RobotPhase.ACKED if ok else RobotPhase.REJECTED)
        r.contact.next_ask = time.monotonic() + 1.0
        r.node.publish(r.node.keys.ack(r.rid),
                          AckMsg(sender=r.rid, mission_id=r.mid,
                                 seq=r.node.next_seq(), revision=r.revision,
                                 proposal_seq=p.seq, ok=ok, reason=reason), block=True)
        progress(r, force=True)


def check_proposal(r: Robot, p: ProposalMsg) -> tuple[bool, str]:
    agent, msg = r.agent, r.mission
    assert agent is not None and msg is not None
    if p.digest != msg.digest:
        return False, "the proposal is for another version of the mission"
    routes = agent.valid_genotype(p.routes)
    if routes is None:
        return False, "the proposal's routes are not a plan of this mission"
    ev = r.agreed.check_ev  # this thread's (the agent's evaluator is the search thread's)
    assert ev is not None
    sched = ev.schedule(routes)
    if sched.status != OK:
        return False, f"the proposal's routes do not schedule here: {sched.reason}"
    tol = 1e-6
    if abs(sched.makespan - p.makespan) > tol * (1 + abs(p.makespan)) or \
            abs(sched.cost - p.cost) > tol * (1 + abs(p.cost)):
        return False, (f"objectives differ: here {sched.makespan:.6f} s / "
                       f"{sched.cost:.6f} kJ, proposed {p.makespan:.6f} / {p.cost:.6f}")
    ri = agent.problem.robot_ids.index(r.rid)
    mine: list[dict[str, Any]] = [{"action": agent.problem.action_ids[e.action],
                                   "start_s": e.start, "finish_s": e.finish}
                                  for e in sched.entries(ri)]
    theirs = p.schedules.get(r.rid)
    if theirs is None:
        return False, "the proposal has no schedule for me"
    if [e["action"] for e in mine] != [e.action for e in theirs]:
        return False, "my actions or their order differ from the proposal"
    for a, b in zip(mine, theirs):
        if abs(a["start_s"] - b.start_s) > tol * (1 + abs(b.start_s)) or \
                abs(a["finish_s"] - b.finish_s) > tol * (1 + abs(b.finish_s)):
            return False, f"times of {a['action']} differ from mine"
    r.own_schedule = mine
    return True, f"{len(mine)} actions, finish {max((e['finish_s'] for e in mine), default=0):.1f} s"


def plans(r: Robot) -> None:
    for m in r.session.boxes.plan.drain():
        if m.sender != BROKER:
            r.ignored += 1
            continue
        keep_plan(r, m.plan, m.plan_revision)
        if r.plan_revision == m.plan_revision and r.node.signed is not None:
            r.agreed.plan_envelope = r.node.signed.payload_of(m)


def keep_plan(r: Robot, data: Any, revision: int) -> None:
    """A plan from the broker (its JSON, the first plan or a replanned one): kept only if
    it is newer than the one in force and a valid plan of the mission in force
    (:func:`mission.plan.plan_of_mission`: shaped like a plan, a ``"notalist"``
    schedule refused; the mission's actions, on robots of the team that can do them, at
    finite times); this robot's entries are what it serves."""
    if not isinstance(data, dict) or revision <= r.plan_revision:
        return
    try:
        # the mission the plan carries (amended, or the whole one when the plan gives work
        # to a robot out of the roster: this one, benched at consensus and back), else ours
        # (the agent's, or the roster revision that came after consensus: serve_revision)
        problem = amended_problem(r, data) or r.problem
        if problem is None:
            raise MissionError([Issue("the broker's plan", "no mission in force here yet")])
        plan = plan_of_mission(data, problem, "the broker's plan")
    except MissionError as err:
        r.ignored += 1
        log.warning("a plan from the broker is not a plan of the mission, not kept: %s", err)
        return
    with r.state_lock:
        r.plan, r.plan_revision = plan, revision
        if r.rid in plan.schedules:
            r.own_schedule = [e.model_dump() for e in plan.schedules[r.rid]]
    log.info("plan revision %d kept (%d actions for me)", revision, len(r.own_schedule))


#: the broker's phases after consensus: a robot that missed "done" takes any of them as it
AFTER_CONSENSUS = (Phase.DONE, Phase.REPLANNING, Phase.EXECUTING)


def ask_broker(r: Robot) -> None:
    """When "done", a plan or "over" may have been lost (link faults, a full inbox), ask
    the broker's status: any phase after consensus is "done"; a plan revision newer than
    the one in force is fetched from ``result``; ``execution.over`` ends the execution."""
    now = time.monotonic()
    if now < r.contact.next_ask or r.contact.lost_at is not None:
        return
    if r.phase in (RobotPhase.ACKED, RobotPhase.REJECTED, RobotPhase.FINAL) \
            and not r.contact.done_seen:
        # each robot once a second up to 8 of them, then the team 8 times a second: the
        # broker answers on its own time, while it merges 32 archives
        team = len(r.mission.robots) if r.mission is not None else 1
        r.contact.next_ask = now + max(1.0, team / ASKS_PER_S)
        if broker_status(r).status in AFTER_CONSENSUS:
            log.info("the broker is past consensus (its status): done")
            r.contact.done_seen = True
    elif r.serve and r.contact.done_seen:
        r.contact.next_ask = now + 2.0
        st = broker_status(r)
        rev = st.revision
        if r.executor is not None and st.over:
            log.info("the broker's status says the execution is over")
            r.executor.over = True
        if st.status in AFTER_CONSENSUS and rev is not None and rev > r.plan_revision:
            fetch_plan(r, rev)


def fetch_plan(r: Robot, rev: int) -> None:
    """The plan the broker serves on ``result`` (revision ``rev`` by its status), kept if it
    is newer than mine and a plan of the mission (:func:`keep_plan`)."""
    for _, payload in r.node.get_raw(r.node.keys.result, "result", timeout=1.0):
        try:
            plan = json.loads(payload)
        except ValueError:
            continue
        if isinstance(plan, dict):
            was = r.plan_revision
            keep_plan(r, plan, int(plan.get("revision", rev) or 0))
            if r.plan_revision != was:  # not from a signed PlanMsg: none to hand back
                r.agreed.plan_envelope = None


def check_in(r: Robot, wait_repair: bool = True) -> int | None:
    """The plan revision in force at the broker, asked now (a query: the answer is fresh,
    where a message may have waited in a buffer), the plan fetched first when it is newer
    than mine; None when no broker answers or (``wait_repair``) it is making a revision
    (``agents.robot.execute``: a robot out of touch starts and ends nothing until it has
    checked in)."""
    st = broker_status(r)
    ex = st.execution
    if st.status not in AFTER_CONSENSUS or st.revision is None or \
            (wait_repair and ex is not None and ex.get("repairing") is True):
        return None  # no answer, or a revision is being made: it may take my action
    if st.revision > r.plan_revision:
        fetch_plan(r, st.revision)
    return st.revision


def broker_status(r: Robot) -> StatusDoc:
    """The broker's status object (an empty view when nobody answers sensibly)."""
    for _, payload in r.node.get_raw(r.node.keys.status, "status", timeout=0.5):
        try:
            obj = json.loads(payload)
        except ValueError:
            return StatusDoc()
        return StatusDoc.of(obj) or StatusDoc()
    return StatusDoc()
