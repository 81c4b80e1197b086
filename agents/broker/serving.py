"""Phases ``done`` and ``replanning``: the plan served on ``result``, written and sent to
the robots; with ``--serve``, a robot of the plan that is lost makes the broker plan what is
left with the survivors (the replan pipeline, ``agents.search.replan``) and serve the
merged plan as the next revision. The pipeline checks every merged plan against the whole
mission before it is served (``check_revision``): a plan that breaks a rule is logged
(the replan's ``rejected``) and the next planner tried; none left, the revision fails and
the plan in force is still served."""

from __future__ import annotations

import logging
import time
from typing import Any

from mission.errors import MissionError
from mission.plan import HistoryPoint, Plan, Stats
from mission.problem import Problem
from mission.result import Result
from mission.rules import breaches, one_line
from mission.schedule import Schedule

from ..retransmit import retransmit_until
from ..search.coalition import matching_alternative
from ..search.fitness import Archive
from ..search.replan import ReplanFailed, ReplanInfo, replan
from .loop import run_until
from .output import tidy_merged, with_every_robot, write_pictures, write_plan
from .publish import control, send_plan
from .receive import poll
from .state import BrokerState, Phase
from .stats import post_faults, with_audit

log = logging.getLogger("mrplan.broker")


def write(b: BrokerState, plan: Plan) -> None:
    write_plan(b.base, plan, b.config.out)


def draw(b: BrokerState) -> None:
    """The pictures of the plan in force (unless ``--no-pictures``): after the robots are
    released (``linger``), or before serving."""
    if b.planning.pictures and b.served.plan is not None:
        write_pictures(b.base, b.served.plan, b.config.out)


def serve_audited(b: BrokerState, plan: Plan) -> Plan:
    """The plan with its ``stats.audit`` brought up to now, served and written (the file
    and ``result`` the same plan); what the end of a run hands out."""
    plan = with_audit(b, plan)
    serve(b, plan)
    write(b, plan)
    return plan


def serve(b: BrokerState, plan: Plan, revision: int | None = None,
          phase: Phase = Phase.DONE) -> None:
    """Make ``plan`` the plan in force (``revision``: its revision number) and the answer
    on ``result``; the phase is ``done`` (``executing`` for a revision made while
    executing: the status never says ``done`` in between)."""
    with b.phase_change(phase, f"serving the plan on {b.net.keys.result}"):
        if revision is not None:
            b.served.revision = revision
        b.served.plan = plan
        b.served.plan_bytes = plan.dumps().encode()


def finish(b: BrokerState, sched: Schedule, archive: Archive, stats: dict[str, Any]) -> None:
    """Consensus reached: the plan (revision 0) served, sent, announced and written."""
    rs = b.rs
    actions = sorted(a for r in sched.routes for a in r)
    alt = matching_alternative(rs.dec, actions) if rs.dec else None
    result = Result(rs.problem, "cbm-distributed", "feasible", sched, alt,
                    archive.front(), stats, b.seed, b.best.history)
    plan = with_every_robot(b.robots, Plan.from_json(result.plan(b.mid)))
    found = breaches(rs.problem, plan)  # the schedule builder's plan: none, unless a bug
    if found:
        log.error("the plan of consensus breaks %d rule(s) of the mission: %s", len(found),
                  one_line(found))
    plan.history = [HistoryPoint(t_s=round(t, 3), makespan_s=m, cost_kj=c)
                    for t, m, c in b.best.history]
    plan.revision = 0
    plan.roster = list(rs.roster)
    b.served.t_consensus_wall = time.time()
    plan.started_at = round(b.served.t_consensus_wall, 3)
    if b.planning.execute:  # the robots' mission clock: started_at and the speed-up
        plan = plan.with_execution(speedup=b.planning.speedup, early=b.planning.early)
    plan = with_audit(b, plan)  # what was dropped until now (the file and result the same)
    serve(b, plan)
    send_plan(b)
    control(b, "done", None, "consensus reached")
    write(b, plan)  # the pictures after the robots have gone (``draw``)
    log.info("%s: makespan %.1f s, cost %.2f kJ, %d agents, %d evaluations, %d messages",
             b.mid, plan.makespan_s, plan.cost_kj, stats["agents"],
             stats["evaluations"], stats["messages_total"])


def linger(b: BrokerState, limit: float = 3.0) -> None:
    """Before leaving: "done" again to robots still there ("done" may have been lost),
    so that none is left waiting for a broker that is gone."""
    still = retransmit_until(
        lambda: [r for r in b.rs.roster if r in b.team.present and r not in b.team.lost],
        lambda still: control(b, "done", still, "consensus reached"),
        timeout=limit, look=lambda: poll(b), wait=lambda: time.sleep(0.02), sent=True)
    if not still:
        log.info("robots released: none of the roster is left")
        return
    log.info("robots released: %s still there after %g s", ", ".join(still), limit)


def serve_forever(b: BrokerState) -> None:
    """Serve until interrupted (or the launcher is gone); replan after each loss."""
    log.info("serving %s until interrupted", b.net.keys.result)
    b.team.arrivals.clear()
    handled: set[str] = set(b.team.lost)
    run_until(b, lambda: _serving_step(b, handled), wait=lambda: time.sleep(0.05))


def _serving_step(b: BrokerState, handled: set[str]) -> bool | None:
    """One look while serving: robots arriving after the end told it is over, a replan
    after each loss of the plan's robots (``handled``: those replanned for); True once the
    launcher is gone."""
    if b.team.arrivals:
        # a robot (re)started after the end: planning is over, it may leave
        late, b.team.arrivals = b.team.arrivals, []
        in_force = b.served.plan.roster if b.served.plan is not None else None
        late = [r for r in late if r not in (in_force or [])]
        if late:
            log.info("robot %s arrived after the end: told it is over", ", ".join(late))
            control(b, "done", late, "consensus reached")
    if b.served.plan is not None and b.phase == Phase.DONE:
        in_plan = set(b.served.plan.roster or b.rs.roster)
        dead = sorted(r for r in b.team.lost if r in in_plan and r not in handled)
        if dead:
            handled.update(dead)
            replan_after(b, dead)
    return True if b.session.parent.gone() else None


def replan_after(b: BrokerState, dead: list[str]) -> None:
    """A robot of the plan in force is lost: plan what is left with the survivors (the
    replan pipeline, ``agents.search.replan``) and serve the merged plan as the next
    revision."""
    assert b.served.plan is not None
    t0 = time.perf_counter()
    detect = max((e["wall"] for e in b.team.events if e["robot"] in dead
                  and e["event"] == "lost"), default=time.time())
    problem = b.rs.problem  # the roster's mission: every robot the plan may name
    alive = [r for r in problem.robot_ids if r not in b.team.lost]
    at_s = b.planning.replan_at if b.planning.replan_at is not None else \
        max(time.time() - (b.served.t_consensus_wall or time.time()), 0.0)
    info: dict[str, Any] = {"revision": b.served.revision + 1, "dead": sorted(dead),
                            "alive": alive, "at_s": round(at_s, 3)}
    b.set_phase(Phase.REPLANNING)
    log.warning("robot %s lost after consensus: replanning what is left at %.1f s for %s",
                ", ".join(dead), at_s, ", ".join(alive) or "nobody")
    rejected: list[dict[str, Any]] = []
    try:
        merged, done = _replan(b, problem, at_s, alive, rejected)
    except ReplanFailed as exc:
        if rejected:
            info["rejected"] = rejected
        info["error"] = f"the survivors cannot complete what is left: {exc.reason}"
        log.error("replan failed: %s; still serving revision %d", info["error"],
                  b.served.revision)
        b.served.replans.append(info)
        b.set_phase(Phase.DONE, f"still serving revision {b.served.revision}")
        return
    split = done.split
    info.update({**done.as_dict(), **info, "replan_s": round(time.perf_counter() - t0, 3),
                 "detect_to_plan_s": round(time.time() - detect, 3),
                 **({"rejected": rejected} if rejected else {})})
    plan = _complete(b, problem, merged, info, alive)
    b.served.replans.append(info)
    serve(b, plan, b.served.revision + 1)
    send_plan(b)
    write(b, plan)
    log.warning("revision %d: makespan %.1f s, cost %.2f kJ (%s, %.2f s); %d actions kept, "
                "%d lost, %d abandoned", b.served.revision, plan.makespan_s, plan.cost_kj,
                done.solver, info["replan_s"], info["kept"], len(split.lost),
                len(split.abandoned))


def _replan(b: BrokerState, problem: Problem, at_s: float, alive: list[str],
            rejected: list[dict[str, Any]]) -> tuple[Plan, ReplanInfo]:
    """The pipeline on the plan in force (its robots of this roster): CBM for
    ``--replan-time`` seconds (greedy if 0, or if the CBM finds nothing or its plan breaks
    a rule: ``rejected`` records each plan refused)."""
    assert b.served.plan is not None
    if not alive:
        raise ReplanFailed("nothing feasible")
    plan_in = b.served.plan.model_copy(update={"schedules": {
        r: s for r, s in b.served.plan.schedules.items() if r in problem.robot_index}})
    return broker_replan(b, problem, plan_in, at_s, alive, b.served.revision + 1,
                         rejected=rejected)


def broker_replan(b: BrokerState, problem: Problem, plan: Plan, at_s: float,
                  alive: list[str], revision: int, **more: Any) -> tuple[Plan, ReplanInfo]:
    """The broker's own replan of ``plan`` at ``at_s`` for ``alive`` (``agents.search.replan``,
    after a loss and in a repair alike): the CBM for ``--replan-time`` seconds (greedy if
    0), up to 3 agents; ``more``: ``replan``'s other keywords (``rem``, ``rejected``). A
    remaining mission that does not compile is a failed replan."""
    from agents.search.stop import MaxRuntime

    pc = b.planning
    timed = pc.replan_time > 0
    try:
        return replan(problem, plan, at_s, alive, solver="cbm" if timed else "greedy",
                      stop=MaxRuntime(pc.replan_time) if timed else None, seed=b.seed,
                      agents=max(1, min(3, len(alive))), mu=pc.mu, k=pc.k,
                      criteria=b.criteria, revision=revision, mission_id=b.mid, **more)
    except MissionError as err:
        raise replan_failure(err) from None


def replan_failure(err: MissionError) -> ReplanFailed:
    """A remaining mission that does not compile, as a failed replan (its first issue)."""
    return ReplanFailed(f"- {err.issues[0]}" if err.issues else "nothing feasible")


def as_revision(b: BrokerState, problem: Problem, merged: Plan, alive: list[str],
                solver: str, stats: Stats, revision: int | None = None) -> Plan:
    """A merged plan as the next revision of the plan in force: made true to itself
    (``tidy_merged``), every robot of the mission, the run's fields (mission id, seed,
    setup, criteria, clock origin), made for ``alive``, with ``stats``."""
    old = b.served.plan
    assert old is not None
    merged = tidy_merged(problem, merged)
    update: dict[str, Any] = {
        "mission_id": b.mid, "seed": b.seed, "setup": old.setup, "criteria": old.criteria,
        "solver": solver, "stats": stats, "roster": list(alive), "started_at": old.started_at}
    if revision is not None:
        update["revision"] = revision
    return with_every_robot(b.robots, merged.model_copy(update=update))


def _complete(b: BrokerState, problem: Problem, merged: Plan, info: dict[str, Any],
              alive: list[str]) -> Plan:
    """The merged plan as the next revision (:func:`as_revision`), its stats with this
    replan and the faults so far; ``info`` gets its objectives."""
    old = b.served.plan
    assert old is not None
    stats = old.stats.model_copy(deep=True)
    stats.replans = [*(stats.replans or []), info]
    stats.faults = post_faults(b, stats.faults)
    plan = as_revision(b, problem, merged, alive, "cbm-distributed+replan", stats)
    info["makespan_s"], info["cost_kj"] = plan.makespan_s, plan.cost_kj
    return plan
