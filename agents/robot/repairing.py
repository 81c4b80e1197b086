"""A robot's part in a repair by the team (``--execute``).

When the plan in force cannot hold, the broker sends the robots alive the repair problem on
``repair``: a :class:`~transport.messages.MissionMsg` (the remainder of the plan in force,
as ``agents.search.replan.remainder`` builds it) whose ``repair`` names the repair (``id``),
the plan revision being made, and the seed, the plan in force repaired for the remainder
(one genotype for every robot). Each robot checks it as it checks a mission (the digest,
its robots, stage 1), builds a CBM agent for it seeded with that genotype (``build``), and
searches on its search thread (``worker``) for the message's ``time_limit`` seconds from
when it got it, gossiping elites on ``repair-elites/<robot_id>`` within the team's budget
(``phase.elites_interval``), as in the planning phase. Then it sends its best plans
(``report.final_archive``) on ``repair-final/<robot_id>``, once, and again when the broker
repeats the problem (it may have missed them). Execution goes on meanwhile
(``execute``); nothing about the repair is trusted: peers' genotypes are re-evaluated by
the agent, the broker re-evaluates the plans it gets.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from mission.problem import Problem
from mission.schedule import OK
from transport.messages import Elite, ElitesMsg, FinalMsg, MissionMsg, RepairSpec, mission_digest

from ..roster import quick_initialise
from ..runtime import BROKER
from ..search.cbm import CBMAgent, Message, wire_weights
from .build import compile_checked, make_agent
from .phase import RobotFailure, elites_interval
from .report import final_archive

if TYPE_CHECKING:
    from .main import Robot

log = logging.getLogger("mrplan.robot")

#: a repair's search cycles are this short, so that its last plans are fresh at the end
REPAIR_SLICE_S = 0.2
#: the broker repeating the problem gets the robot's plans again at most this often
RESEND_S = 0.5


@dataclass
class RepairJob:
    """One repair this robot searches (or has searched) for."""

    msg: MissionMsg
    spec: RepairSpec
    problem: Problem
    agent: CBMAgent
    #: perf_counter: when the search ends
    until: float
    seeded: bool
    build_s: float
    final: FinalMsg | None = None
    sent_at: float = 0.0
    pending: Message | None = None
    next_elites: float = 0.0

    def searching(self) -> bool:
        return self.final is None and time.perf_counter() < self.until


@dataclass
class Repairs:
    """A robot's repairs by the team: the one it searches or searched for, and the ids of
    those it could not take part in (their inboxes are the session's: ``repair``,
    ``repair_elites``)."""

    job: RepairJob | None = None
    refused: set[int] = field(default_factory=set)


def step(r: Robot) -> bool:
    """Everything of a repair due now; True while this robot searches for one (the loop's
    pacing is then done here)."""
    box = r.session.boxes
    if box.repair is None:
        return False
    for m in box.repair.drain():
        _on_problem(r, m)
    job = r.repairs.job
    peers = box.repair_elites.drain()
    if job is None or not job.searching():
        if job is not None and job.final is None:
            _send_final(r, job)
        return False
    w = r.worker
    if w.error is not None:
        raise RobotFailure(f"robot {r.rid}: the repair's search failed: {w.error!r}")
    for m in peers:
        _take_peer(r, job, m)
    out = w.take_elites()
    if out is not None:
        job.pending = out
    now = time.monotonic()
    if job.pending is not None and now >= job.next_elites:
        size = _publish_elites(r, job, job.pending)
        job.pending = None
        job.next_elites = now + elites_interval(len(job.msg.robots), size)
    time.sleep(0.02)
    return True


def _on_problem(r: Robot, msg: MissionMsg) -> None:
    spec = msg.repair
    if msg.sender != BROKER or spec is None:
        r.ignored += 1
        return
    if r.rid not in msg.robots or r.executor is None:
        return  # not asked, or not executing
    job = r.repairs.job
    if job is not None and (spec.id < job.spec.id or (
            spec.id == job.spec.id and msg.digest == job.msg.digest)):
        if spec.id == job.spec.id and job.final is not None and \
                time.perf_counter() - job.sent_at >= RESEND_S:
            _resend(r, job)  # the broker repeats it: it may not have my plans
        elif spec.id < job.spec.id:
            r.stale += 1
        return
    if spec.id in r.repairs.refused:
        return
    if mission_digest(msg.mission, msg.criteria_override) != msg.digest:
        r.bad_missions += 1
        return
    try:
        _start(r, msg, spec)
    except RobotFailure as exc:  # a repair this robot cannot take part in: not the end
        r.repairs.refused.add(spec.id)
        log.warning("repair %d: not taken: %s", spec.id, exc)


def _start(r: Robot, msg: MissionMsg, spec: RepairSpec) -> None:
    """The agent of the repair, seeded with the plan in force repaired, searching."""
    t0 = time.perf_counter()
    problem, dec = compile_checked(r, msg)
    agent, _rng = make_agent(r, msg, problem, dec, salt=(spec.plan_revision, spec.id))
    seeds = []
    if spec.seed is not None:
        routes = agent.valid_genotype(spec.seed)
        if routes is not None and agent.ctx.evaluate(routes)[0] == OK:
            seeds.append(routes)
    r.worker.pause(timeout=2.0)  # a former repair's cycle in flight ends first
    quick_initialise(agent, seeds)
    until = t0 + float(msg.time_limit or 0.0)
    job = RepairJob(msg, spec, problem, agent, until, bool(seeds), time.perf_counter() - t0)
    r.repairs.job = job
    r.worker.use(agent, searching=job.searching, budget=lambda: None, until=until,
                 slice_s=REPAIR_SLICE_S)
    log.warning("repair %d (plan revision %d): %d actions left for %s; agent built in "
                "%.3f s, %s; searching %.1f s", spec.id, spec.plan_revision,
                problem.n_actions, ", ".join(msg.robots), job.build_s,
                "seeded with the plan in force" if seeds else "not seeded (no valid seed)",
                msg.time_limit or 0.0)


def _take_peer(r: Robot, job: RepairJob, m: ElitesMsg) -> None:
    if m.sender == r.rid or m.sender not in job.msg.robots:
        r.ignored += 1
        return
    if m.repair != job.spec.id:
        r.stale += 1
        return
    elites: list[Any] = [(e.routes, e.makespan, e.cost) for e in m.elites]
    r.worker.offer(Message(m.sender, m.best_score, elites, m.weights))  # re-evaluated there


def _publish_elites(r: Robot, job: RepairJob, msg: Message) -> int:
    out = ElitesMsg(
        sender=r.rid, mission_id=r.mid, seq=r.node.next_seq(), revision=job.msg.revision,
        best_score=float(msg.best_score), repair=job.spec.id,
        elites=[Elite(routes=[list(rt) for rt in routes], makespan=mk, cost=c)
                for routes, mk, c in msg.elites],
        weights=wire_weights(msg))
    return int(r.node.publish(r.node.keys.repair_elites(r.rid), out))


def _send_final(r: Robot, job: RepairJob) -> None:
    """The search is over: its best plans to the broker (the last finished cycle's)."""
    snap = r.worker.snapshot()
    entries = snap.archive if snap.agent is job.agent else list(job.agent.archive.entries)
    a = job.agent
    archive = final_archive(a, list(entries), len(job.msg.robots))
    stats = {"iterations": int(a.iterations), "cycles": int(a.cycles),
             "evaluations": int(a.ctx.evaluator.evaluations), "accepted": int(a.accepted),
             "rejected": int(a.rejected), "seeded": job.seeded,
             "build_s": round(job.build_s, 4)}
    job.final = FinalMsg(sender=r.rid, mission_id=r.mid, seq=0, revision=job.msg.revision,
                         archive=archive, stats=stats, repair=job.spec.id)
    _resend(r, job)
    best = min((r_.makespan for r_ in archive), default=float("nan"))
    log.warning("repair %d: search over after %d iterations; %d plans sent (best makespan "
                "%.1f s)", job.spec.id, a.iterations, len(archive), best)


def _resend(r: Robot, job: RepairJob) -> None:
    assert job.final is not None
    r.node.publish(r.node.keys.repair_final(r.rid),
                   job.final.model_copy(update={"seq": r.node.next_seq()}), block=True)
    job.sent_at = time.perf_counter()
