"""Rosters: the robots taking part, and a new revision of the mission when they change.

A robot whose token goes is dropped, one whose token comes back (or joins late) is taken
back in: the broker compiles the mission for the new roster (``agents.roster``), runs stage
1 on it again and publishes it with ``revision`` + 1. When the survivors cannot complete the
mission the broker is *blocked* and waits ``--wait-timeout`` seconds for a robot to return.
"""

from __future__ import annotations

import logging
import time

from mission.decompose import Decomposition, decompose
from mission.errors import MissionError
from mission.problem import Problem
from mission.schedule import OK, Evaluator
from transport.messages import Elite, MissionMsg, SearchConfig, mission_digest

from ..phases import RobotPhase
from ..preload import Start, take_start
from ..roster import in_base_order, roster_mission, roster_problem
from ..runtime import BROKER, alternatives_ids
from ..search.cbm import CBMConfig
from ..search.operators import freeze
from .publish import publish_mission
from .state import START_GRACE_S, BrokerState

log = logging.getLogger("mrplan.broker")


def set_roster(b: BrokerState, robots: list[str], reason: str,
               revision: int | None = None) -> bool:
    """Compile the mission for ``robots`` and make it the current revision (not yet
    published). False (and ``blocked`` says why) when they cannot complete it."""
    t0 = time.perf_counter()
    pc = b.planning
    data = roster_mission(b.base, robots)
    digest = mission_digest(data, b.criteria)
    # the launcher's compile and start of this very mission, made before it forked the
    # broker and the robots (agents/preload.py): the same code, not made again
    pre = take_start(digest, b.base.source, pc.mu, pc.k, SearchConfig().given().get("big"))
    try:
        if pre is not None and pre.start is not None:
            problem, dec = pre.problem, pre.start.dec
        else:
            problem = roster_problem(b.base, robots, b.criteria)
            dec = decompose(problem, mu=pc.mu, k=pc.k)
    except MissionError as err:
        detail = str(err.issues[0]) if err.issues else str(err)
        block(b, f"robots {', '.join(robots) or 'none'} cannot complete the mission: {detail}")
        return False
    if not dec.alternatives:
        block(b, f"stage 1 found no way to complete the mission with {', '.join(robots)}")
        return False
    rs = b.rs
    rev = rs.revision + 1 if revision is None else revision
    if not rs.history and revision is None:
        rev = 0
    ev = Evaluator(problem)
    msg = MissionMsg(
        sender=BROKER, mission_id=b.mid, seq=b.net.next_seq(), revision=rev,
        mission=data, source=b.base.source, criteria_override=b.criteria,
        digest=digest, robots=list(robots), seed=b.seed,
        mu=pc.mu, k=pc.k, alternatives=alternatives_ids(problem, dec.alternatives),
        time_limit=pc.time_limit, iterations=pc.iterations, faults=pc.faults or None,
    )
    t1 = time.perf_counter()
    start = pre.start if pre is not None and pre.start is not None else \
        start_of(problem, pc.mu, pc.k, msg.config.given().get("big"), dec)
    msg.first_plans, msg.split_plans = start.first_plans, start.split_plans
    msg.stage1 = start.stage1
    start_s = time.perf_counter() - t1
    with b.lock:
        rs.problem, rs.dec, rs.ev = problem, dec, ev
        rs.roster, rs.revision, rs.mission_msg = list(robots), rev, msg
        rs.digest = msg.digest
        rs.mission_bytes = b.net.encode(msg)
        b.best.reset()
        b.heard.clear_revision()
        rs.blocked = None
        rs.blocked_since = None
    rs.history.append({"revision": rev, "robots": list(robots), "reason": reason,
                       "t_s": b.t(), "wall": time.time(),
                       "compile_s": round(time.perf_counter() - t0, 4),
                       "stage1_s": round(dec.elapsed_s, 4),
                       "alternatives": len(dec.alternatives),
                       "preloaded": pre is not None,
                       "first_plans": len(msg.first_plans),
                       "first_plans_makespan_s": [round(e.makespan, 1) for e in msg.first_plans],
                       "split_plans": len(msg.split_plans),
                       "split_plans_makespan_s": [round(e.makespan, 1) for e in msg.split_plans],
                       # the first plans, the split and stage 1 packed (0 if preloaded)
                       "start_s": round(start_s, 4)})
    return True


def start_of(problem: Problem, mu: int, k: int, big: int | None,
             dec: Decomposition | None = None) -> Start:
    """What goes with the mission besides it: stage 1 (``dec``, or run here), and for a
    large mission the first plans of its alternatives, the relaxation's split and stage 1
    packed for the robots (``agents.stage1wire``). The launcher makes it before it forks
    (``agents.preload``), the broker otherwise."""
    if dec is None:
        dec = decompose(problem, mu=mu, k=k)
    ev = Evaluator(problem)
    first = first_plans(problem, dec, ev, big) if dec.alternatives else []
    split = split_plans(problem, ev) if first else []
    stage1 = None
    if first:  # a large mission: the robots take stage 1 too (agents.stage1wire)
        from ..stage1wire import pack_stage1

        stage1 = pack_stage1(problem, dec)
    return Start(mu, k, big, dec, stage1, first, split)


def first_plans(problem: Problem, dec: Decomposition, ev: Evaluator,
                big: int | None = None) -> list[Elite]:
    """The first plan of each stage 1 alternative, in their order, when the mission has
    over ``big`` actions (the agents' ``CBMConfig.big``: a large mission, where building
    them is most of a robot's initialisation); every robot would build the same ones.
    Empty when the mission is small or an alternative has none (each robot builds its own)."""
    from agents.search.greedy import first_plan

    if problem.n_actions <= (CBMConfig.big if big is None else big):
        return []
    out: list[Elite] = []
    for alt in dec.alternatives:
        routes = first_plan(problem, alt.actions, ev)
        if routes is None:
            return []
        st, mk, c = ev.evaluate(freeze(routes))
        if st != OK:
            return []
        out.append(Elite(routes=[list(r) for r in routes], makespan=mk, cost=c))
    return out


def split_plans(problem: Problem, ev: Evaluator) -> list[Elite]:
    """The relaxation's split as a plan (``agents.search.split.split_plan``) for a large
    mission: with only stage 1's alternatives, a team that gets no search time keeps their
    unbalanced greedy plans (1,000 plants: 7,679 s; the split's: 4,518 s)."""
    from agents.search.split import split_plan

    made = split_plan(problem, ev)
    if made is None:
        log.info("the relaxation's split makes no plan of this mission")
        return []
    routes, mk, c = made
    return [Elite(routes=[list(r) for r in routes], makespan=mk, cost=c)]


def block(b: BrokerState, why: str) -> None:
    if b.rs.blocked != why:
        log.error("%s: waiting up to %g s for a robot to come back", why,
                  b.planning.wait_timeout)
    b.rs.blocked = why
    if b.rs.blocked_since is None:
        b.rs.blocked_since = time.perf_counter()


def reroster(b: BrokerState) -> bool:
    """A new roster if the live robots differ from it; True when one was published."""
    rs = b.rs
    rs.dirty = False
    live = in_base_order(b.robots, {r for r in b.team.present if r not in b.team.lost})
    if live == rs.roster:
        if rs.blocked:
            log.warning("the roster is whole again: %s", ", ".join(live))
            rs.blocked = rs.blocked_since = None
        return False
    if not live:
        return False
    gone = [r for r in rs.roster if r not in live]
    new = [r for r in live if r not in rs.roster]
    reason = "; ".join(x for x in (f"lost {', '.join(gone)}" if gone else "",
                                   f"back {', '.join(new)}" if new else "") if x)
    if not set_roster(b, live, reason):
        return False
    publish_mission(b)
    entry = rs.history[-1]
    detect = [e["wall"] for e in b.team.events if e["robot"] in gone + new
              and e["event"] in ("lost", "back", "joined")]
    if detect:
        entry["detect_to_roster_s"] = round(entry["wall"] - max(detect), 4)
    rs.resumed = False
    b.clock.t_improved = time.perf_counter()
    log.warning("revision %d of the mission: roster %s (%s); stage 1: %d alternatives",
                rs.revision, ", ".join(live), reason, entry["alternatives"])
    return True


def check_resumed(b: BrokerState, now: float) -> None:
    """When every robot of a new roster searches it: it gets at least --replan-time."""
    rs = b.rs
    if rs.resumed:
        return
    live = b.live()
    entry = rs.history[-1]
    progress = b.heard.progress
    if time.time() - entry["wall"] > START_GRACE_S:
        rs.resumed = True
        log.warning("revision %d: %s did not resume within %g s: going on", rs.revision,
                    [r for r in live if r not in progress
                     or progress[r].revision != rs.revision], START_GRACE_S)
        return
    if all(r in progress and progress[r].revision == rs.revision
           and progress[r].phase in (RobotPhase.SEARCHING, RobotPhase.DONE, RobotPhase.ERROR)
           for r in live):
        rs.resumed = True
        entry["resumed_s"] = round(time.time() - entry["wall"], 4)
        if b.clock.deadline is not None:
            b.clock.deadline = max(b.clock.deadline, now + b.planning.replan_time)
        log.info("revision %d: every robot searches again (%.3f s after the roster)",
                 rs.revision, entry["resumed_s"])
