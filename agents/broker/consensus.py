"""Phase ``consensus``: "stop", the robots' archives, the merged archive and the pick
(exactly as the one-process coalition: ``agents.search.coalition._result``), the proposal, and
every live robot's acknowledgement of its own schedule.

A roster change during consensus sends everyone back to planning: the steps end with a
:class:`RosterChanged` outcome, which ``main`` takes as the transition back.
"""

from __future__ import annotations

import logging
import time
from typing import Any

from agents.exits import Exit
from mission.schedule import Schedule
from transport.messages import EntryMsg, ProposalMsg

from ..phases import RobotPhase
from ..retransmit import Retransmit
from ..runtime import BROKER
from ..search.fitness import Archive
from ..search.merge import evaluate_claim, merge_plans, pick_plan
from .loop import run_until
from .publish import control
from .receive import poll
from .rosters import reroster
from .state import BrokerFailure, BrokerState, Phase, RosterChanged

log = logging.getLogger("mrplan.broker")


def _consensus_poll(b: BrokerState) -> RosterChanged | None:
    """A look at the inboxes in consensus: a roster change (published now, or the mission
    blocked) takes the broker back to planning."""
    poll(b)
    if (b.rs.dirty and reroster(b)) or b.rs.blocked:
        b.set_phase(Phase.PLANNING)
        return RosterChanged(b.rs.revision)
    return None


def _until_answered(b: BrokerState, r: Retransmit[str]) -> list[str] | RosterChanged:
    """``r`` as a step of the broker's loop, each after a look at the inboxes that checks
    the roster: who is still pending at its end, or the roster change."""
    return run_until(b, lambda: _consensus_poll(b) or r.step(), look=lambda: None)


def _not_failed(b: BrokerState, r: str) -> bool:
    p = b.heard.progress.get(r)
    return p is None or p.phase != RobotPhase.ERROR


def collect_finals(b: BrokerState, reason: str) -> RosterChanged | None:
    """"stop" (repeated) until every live robot sent its archive, or ``--ack-timeout``
    after the stop or the last archive that came (a large team answers over seconds); a
    roster change meanwhile is the outcome."""
    b.set_phase(Phase.CONSENSUS)
    b.clock.t_stop = time.perf_counter()
    log.info("planning ends: %s", reason)
    b.clock.end_reason = reason
    # the timeout counts from the last archive that came, and once "stop" went out: a
    # broker short of CPU (32 robots on 2 cores) can take longer than it over its first poll
    waiting = _until_answered(b, Retransmit(
        lambda: [r for r in b.live() if r not in b.heard.finals and _not_failed(b, r)],
        lambda waiting: control(b, "stop", waiting, reason),
        timeout=b.planning.ack_timeout, answers=lambda: len(b.heard.finals)))
    if isinstance(waiting, RosterChanged):
        return waiting
    if waiting:
        log.warning("no archive from %s within %g s: going on without", waiting,
                    b.planning.ack_timeout)
    return None


def merge(b: BrokerState) -> tuple[Archive, dict[str, Any]]:
    """The merged archive, as ``solve._result``: a 100-plan archive fed in robot order
    (every archive re-evaluated here); robots without an archive add their last elites."""
    t0, c0 = time.perf_counter(), time.thread_time()
    rs, heard = b.rs, b.heard
    # a genotype several robots sent (the first plans of a large mission are in every
    # archive) is evaluated once, and added as often as it came (the same archive)
    merged = merge_plans(((r, [(e.routes, e.makespan, e.cost) for e in heard.finals[r].archive]
                           if r in heard.finals else heard.last_elites.get(r, []))
                          for r in rs.roster), (rs.problem, rs.ev))
    archive = merged.archive
    if b.best.claim is not None:
        archive.add(*b.best.claim)
    own = _own_plans(b, archive)
    log.info("merged %d plans (%d distinct, %d rejected) in %.2f s (%.2f s of CPU)",
             merged.offered, merged.distinct, merged.rejected, time.perf_counter() - t0,
             time.thread_time() - c0)
    return archive, {"archive_rejected": merged.rejected,
                     "archives_from": [r for r in rs.roster if r in heard.finals],
                     "elites_from": [r for r in rs.roster if r not in heard.finals
                                     and r in heard.last_elites],
                     "own_plans": own}


def _own_plans(b: BrokerState, archive: Archive) -> int:
    """The first plans the broker made and sent with this revision (stage 1's and the
    split's, evaluated here again) into the archive: every robot's archive holds them
    anyway, and a team whose archives did not come (robots starved of CPU past the ack
    timeout) still ends with the balanced start rather than with no plan. How many."""
    msg = b.rs.mission_msg
    if msg is None:
        return 0
    n = 0
    for e in [*msg.first_plans, *msg.split_plans]:
        got = evaluate_claim(b.rs.problem, b.rs.ev, e.routes)
        if got is not None:
            archive.add(*got)
            n += 1
    return n


def propose(b: BrokerState, archive: Archive) -> tuple[Schedule, ProposalMsg]:
    """The plan picked by the criteria, as a proposal with every robot's schedule."""
    rs = b.rs
    picked = pick_plan(archive, rs.ev)
    if picked is None:
        raise BrokerFailure("no feasible plan was found", Exit.NO_PLAN)
    entry, sched = picked
    p = rs.problem
    schedules = {
        rid: [EntryMsg(action=p.action_ids[e.action], start_s=e.start, finish_s=e.finish)
              for e in sched.entries(r)]
        for r, rid in enumerate(p.robot_ids)
    }
    msg = ProposalMsg(sender=BROKER, mission_id=b.mid, seq=b.net.next_seq(),
                      revision=rs.revision, digest=rs.digest,
                      routes=[list(r) for r in entry.routes],
                      makespan=sched.makespan, cost=sched.cost, schedules=schedules)
    return sched, msg


def collect_acks(b: BrokerState, proposal: ProposalMsg) -> dict[str, Any] | RosterChanged:
    """The proposal (repeated) until every live robot settled, or ``--ack-timeout`` after
    it or the last robot that settled: an ok counts at once, a rejection when it comes
    twice (a garbled proposal or ack is answered again). What each robot answered, or a
    roster change meanwhile."""
    t0 = time.perf_counter()
    heard = b.heard
    with b.lock:
        heard.acks.clear()
        heard.ack_count.clear()

    def settled() -> set[str]:
        return {r for r, a in heard.acks.items() if a.proposal_seq == proposal.seq
                and (a.ok or heard.ack_count[r] >= 2)}

    def waiting() -> list[str]:
        done = settled()
        return [r for r in b.live() if r not in done and _not_failed(b, r)]

    # the timeout counts from the last robot that settled, and once the proposal went out
    # (as "stop" above): measured, the broker's first poll took over --ack-timeout at
    # 1,000 plants and 32 robots on 2 cores, and the proposal never went out (0 of 32)
    changed = _until_answered(b, Retransmit(
        waiting,
        lambda _waiting: b.net.publish(b.net.keys.proposal, proposal, block=True),
        timeout=b.planning.ack_timeout, answers=lambda: len(settled())))
    if isinstance(changed, RosterChanged):
        return changed
    acks = _answers(b, proposal)
    missing = [r for r in b.rs.roster if acks[r] != "ok"]
    if missing:
        log.warning("consensus without %s: %s", missing, {r: acks[r] for r in missing})
    else:
        log.info("every robot of the roster acknowledged its schedule (%.3f s)",
                 time.perf_counter() - t0)
    # present by its liveliness token only: nothing it sent was ever taken (with signing:
    # nothing it signed), so maybe not the robot at all (a squatted token)
    token_only = [r for r in missing if r in b.team.present and r not in b.team.lost
                  and r not in b.heard.progress]
    if token_only:
        log.warning("robot %s: its liveliness token is there but nothing it sent was ever "
                    "heard%s: a squatted token?", ", ".join(token_only),
                    " (signed)" if b.net.signed is not None else "")
    return {"acks": acks, "agreed": [r for r, v in acks.items() if v == "ok"],
            "not_agreed": missing, "token_only": token_only,
            "consensus_s": round(time.perf_counter() - t0, 4)}


def _answers(b: BrokerState, proposal: ProposalMsg) -> dict[str, str]:
    acks: dict[str, str] = {}
    for r in b.robots:
        a = b.heard.acks.get(r)
        if r not in b.rs.roster:
            acks[r] = "lost" if r in b.team.lost else "not in the roster"
        elif a is not None and a.proposal_seq == proposal.seq:
            acks[r] = "ok" if a.ok else f"rejected: {a.reason}"
        elif r in b.team.lost:
            acks[r] = "lost"
        else:
            acks[r] = "missing"
    return acks
