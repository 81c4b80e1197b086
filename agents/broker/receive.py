"""Everything the broker hears: liveliness tokens, progress, elites, archives,
acknowledgements, the launcher's fault reports, and the robots' states after a restart.

This is the one place where the broker takes messages in. Nothing received is trusted: the
codec drops what does not decode (``transport.messages``); here a message of another
revision is counted (``stale``) and dropped, a sender that is not a robot of the mission (or
not of the roster) is ignored, and every genotype is re-evaluated (``evaluate_claim``)
before it counts.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from typing import Any

from transport.messages import ElitesMsg, FaultMsg, StateMsg

from ..phases import RobotPhase
from ..search.merge import evaluate_claim
from .publish import resend_mission
from .state import SEARCH_PHASES, BrokerState, Claim, Phase

log = logging.getLogger("mrplan.broker")


@dataclass
class Inboxes:
    """The broker's subscriptions (``transport.node`` inboxes and the token watch)."""

    watch: Any
    progress: Any
    elites: Any
    final: Any
    ack: Any
    fault: Any


def open_inboxes(b: BrokerState) -> Inboxes:
    node = b.net
    k = node.keys
    return Inboxes(
        watch=node.watch(k.robots),
        progress=node.inbox(k.progress("*"), ("progress",), size=1024),
        elites=node.inbox(k.elites("*"), ("elites",), size=1024),
        final=node.inbox(k.final("*"), ("final",), size=256),
        ack=node.inbox(k.ack("*"), ("ack",), size=256),
        fault=node.inbox(k.faults, ("fault",), size=64, filtered=False),
    )


def poll(b: BrokerState) -> None:
    """Drain every inbox once: tokens, progress, elites, finals, acks, faults; then repeat
    the mission to robots that have not got this revision yet."""
    box = b.box
    with b.lock:
        for key, alive in box.watch.drain():
            rid = key.rsplit("/", 1)[-1]
            if rid not in b.robots:
                if rid not in b.team.ignored:
                    log.warning("ignoring robot %s: not a robot of mission %s", rid, b.mid)
                    b.team.ignored.add(rid)
                continue
            _token(b, rid, alive)
        for p in box.progress.drain():
            if p.sender in b.robots:
                b.heard.progress[p.sender] = p
                if p.phase == RobotPhase.SEARCHING and p.sender not in b.heard.ready_s:
                    b.heard.ready_s[p.sender] = b.t()
                if p.phase == RobotPhase.ERROR and p.error:
                    log.error("robot %s: %s", p.sender, p.error)
        for m in box.elites.drain():
            if _current(b, m.revision):
                _take_elites(b, m)
        for f in box.final.drain():
            if _current(b, f.revision) and f.sender in b.rs.roster \
                    and f.sender not in b.heard.finals:
                b.heard.finals[f.sender] = f
        for a in box.ack.drain():
            if _current(b, a.revision) and a.sender in b.rs.roster:
                prev = b.heard.acks.get(a.sender)
                if prev is None or prev.proposal_seq != a.proposal_seq:
                    b.heard.ack_count[a.sender] = 0
                b.heard.acks[a.sender] = a
                b.heard.ack_count[a.sender] += 1
        for fm in box.fault.drain():
            _take_fault(b, fm)
    if b.phase in SEARCH_PHASES:
        resend_mission(b)


def _current(b: BrokerState, revision: int) -> bool:
    if revision != b.rs.revision:
        b.heard.stale += 1
        return False
    return True


def _event(b: BrokerState, rid: str, event: str, **extra: Any) -> None:
    b.team.events.append({"robot": rid, "event": event, "t_s": b.t(), "wall": time.time(),
                          **extra})


def _token(b: BrokerState, rid: str, alive: bool) -> None:
    team = b.team
    if alive:
        sup = b.execution
        if sup is not None and rid in sup.out_of_service:  # lost for good, token or not
            team.present.add(rid)
            return
        if rid in team.lost:
            log.warning("robot %s is back", rid)
            team.lost.discard(rid)
            _event(b, rid, "back")
        elif rid not in team.present:
            log.info("robot %s is present", rid)
            if b.phase in SEARCH_PHASES:
                _event(b, rid, "joined")
        team.present.add(rid)
        team.arrivals.append(rid)
        if (rid not in b.rs.roster or b.rs.blocked) and b.phase in SEARCH_PHASES:
            b.rs.dirty = True
    elif rid in team.present and rid not in team.lost:
        if b.phase in (Phase.DONE, Phase.REPLANNING, Phase.FAILED, Phase.EXECUTING) and \
                _left(b, rid):
            log.info("robot %s left", rid)
            team.present.discard(rid)
            return
        log.warning("robot %s lost (its liveliness token is gone)", rid)
        team.lost.add(rid)
        _event(b, rid, "lost", phase=b.phase.value)
        if rid in b.rs.roster:
            b.rs.dirty = True


def _left(b: BrokerState, rid: str) -> bool:
    """After consensus a robot without --serve leaves: not a failure."""
    f, p = b.heard.finals.get(rid), b.heard.progress.get(rid)
    if b.execution is not None:  # executing, a robot that goes is lost; after it, it left
        return b.execution.over
    return (rid not in b.rs.roster or not (b.planning.serve or b.planning.execute)
            or (p is not None and p.phase == RobotPhase.LEAVING)
            or (f is not None and f.stats.get("serve") is False))


def _take_fault(b: BrokerState, m: FaultMsg) -> None:
    if m.robot not in b.robots:
        return
    b.heard.fault_events.append({"robot": m.robot, "action": m.action, "at_s": m.at_s,
                                 "wall": m.t})


def _take_elites(b: BrokerState, m: ElitesMsg) -> None:
    """A robot's elites: kept as claimed (the merge re-evaluates every plan it takes:
    ``agents.search.merge.merge_plans``), and the ones claimed better than the coalition's
    best re-evaluated here, best claim first, while they claim so: they may become it. Each
    re-evaluation is a tree check and a schedule (about 0.02 CPU-s at 1,000 plants); every
    plan of every message was re-evaluated before, and a broker with 1/33 of two cores (32
    robot processes) ended planning 10 s after its time limit, behind its backlog."""
    if m.sender not in b.rs.roster:
        return
    ev = b.rs.ev
    claims: list[Claim] = [(e.routes, e.makespan, e.cost) for e in m.elites]
    if claims:
        b.heard.last_elites[m.sender] = claims
    for routes, mk, c in sorted(claims, key=lambda x: ev.score(x[1], x[2])):
        if ev.score(mk, c) >= b.best.score - 1e-12:
            break  # claimed no better than the best: the merge sees it
        got = evaluate_claim(b.rs.problem, ev, routes)
        if got is None:
            b.heard.elites_rejected += 1
            continue
        offer(b, got, m.sender)


def offer(b: BrokerState, got: Claim, sender: str) -> None:
    """A re-evaluated plan: the coalition best if it is better."""
    _routes, mk, c = got
    s = b.rs.ev.score(mk, c)
    if s < b.best.score - 1e-12:
        b.best.claim, b.best.score, b.best.sender = got, s, sender
        now = time.perf_counter()
        b.clock.t_improved = now
        b.best.history.append((now - (b.clock.t_search or b.clock.t_plan or now), mk, c))


def ask_states(b: BrokerState) -> list[StateMsg]:
    """The robots' ``state`` replies (after a broker restart): each must come from the
    robot it names, on that robot's key."""
    node = b.net
    signed = node.signed
    out: list[StateMsg] = []
    runs: list[str] = []
    # every reply (Zenoh's default consolidation keeps one per key: a rogue's could be it)
    for answer in node.replies(node.keys.state("*"), timeout=1.0):
        key, payload = answer.key, answer.payload
        if signed is not None:  # what robots hold is of the run before the restart
            m = signed.decode(payload, ("state",), fresh=False, any_run=True)
        else:
            m = node.codec.decode(payload, ("state",))
        if m is not None and m.sender in b.robots and key.endswith("/" + m.sender):
            out.append(m)
            if signed is not None and signed.last_envelope is not None:
                runs.append(signed.last_envelope[2])
    if signed is not None and runs:
        # the run goes on: robots keep only the messages of the run they are in
        run = max(set(runs), key=runs.count)
        if run and run != signed.run:
            log.info("restart: the run goes on (%s)", run)
            signed.run = run
    return out
