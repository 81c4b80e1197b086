"""A restarted broker (same mission id, same endpoints) takes over from the robots'
``state``: a plan they hold is served again as it was; a search in progress goes on with
their roster, revision, elites and archives, and the time already searched counts."""

from __future__ import annotations

import json
import logging
import time
from collections import Counter

from mission.errors import MissionError
from mission.plan import Plan, plan_of_mission
from transport.messages import StateMsg, mission_digest

from ..roster import in_base_order, roster_mission
from ..runtime import evaluate_claim
from .publish import control, publish_mission
from .receive import offer, poll
from .rosters import set_roster
from .serving import serve
from .state import EXIT_INFEASIBLE, BrokerFailure, BrokerState, Phase
from .trust import trusted_plans

log = logging.getLogger("mrplan.broker")


def restore(b: BrokerState, states: list[StateMsg]) -> bool:
    """Take over from a broker that died; True when the robots hold a finished plan."""
    good = _same_mission(b, states)
    if not good:
        return False
    top = max(good, key=lambda s: s.revision)
    _await_tokens(b, in_base_order(b.robots, top.robots), {s.sender for s in states})
    held = [s for s in good if isinstance(s.plan, dict) and "schedules" in s.plan]
    roster = in_base_order(b.robots, top.robots)
    if not set_roster(b, roster, "restored from the robots", revision=top.revision):
        raise BrokerFailure(b.rs.blocked or "cannot restore the mission", EXIT_INFEASIBLE)
    b.served.restored = {"from": sorted(s.sender for s in good), "revision": top.revision,
                         "roster": roster, "wall": time.time()}
    plans = [(s, plan) for s in trusted_plans(b, held) if (plan := _plan_of(b, s)) is not None]
    b.net.link_filter.start()
    if plans:
        _restore_plan(b, plans, top.revision)
        return True
    _restore_search(b, good)
    return False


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
    robots' own check of every plan they keep)."""
    if not isinstance(s.plan, dict):
        return None
    try:
        return plan_of_mission(s.plan, b.base, f"robot {s.sender}'s plan")
    except MissionError as err:
        log.warning("%s", err)
        return None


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
    with b.lock:
        b.phase = Phase.PLANNING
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
                  grace: float = 1.0) -> None:
    """The robots that answered are there; the others get ``grace`` seconds for their
    tokens to show."""
    with b.lock:
        b.team.present |= {r for r in answered if r in b.robots}
    t_end = time.perf_counter() + grace
    while any(r not in b.team.present for r in robots) and time.perf_counter() < t_end:
        poll(b)
        time.sleep(0.02)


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
