"""The status object the broker serves on ``status`` (and on ``result`` until the plan is
final), and its three queryables' answers."""

from __future__ import annotations

import json
import time

from ..statusdoc import AgentStatus, BestView, StatusDoc
from .state import SEARCH_PHASES, BrokerState, Phase


def status(b: BrokerState) -> StatusDoc:
    """The phase, every robot's state, the best so far; the plan's objectives when done."""
    now = time.perf_counter()
    rs, clock, heard, team = b.rs, b.clock, b.heard, b.team
    node = b.session.node
    claim = b.best.claim
    plan = b.served.plan
    return StatusDoc(
        status=b.phase,
        mission_id=b.mid,
        robots={r: robot_state(b, r) for r in b.robots},
        roster=list(rs.roster),
        roster_revision=rs.revision,
        revision=b.served.revision,
        elapsed_s=round(now - clock.t0, 3),
        planning_s=None if clock.t_plan is None else round(now - clock.t_plan, 3),
        search_s=None if clock.t_search is None else round(now - clock.t_search, 3),
        time_limit_s=b.planning.time_limit,
        best=None if claim is None else BestView.model_validate(
            {"makespan_s": claim[1], "cost_kj": claim[2], "from": b.best.sender}),
        agents={r: AgentStatus(phase=p.phase, revision=p.revision,
                               best_makespan_s=p.best_makespan, best_cost_kj=p.best_cost,
                               iterations=p.iterations, evaluations=p.evaluations,
                               msgs_out=p.msgs_out, bytes_out=p.bytes_out)
                for r, p in sorted(heard.progress.items())} or None,
        missing=[r for r in b.robots if r not in team.present]
        if b.phase in (Phase.WAITING, Phase.FAILED) else None,
        lost=sorted(team.lost) or None,
        ignored=sorted(team.ignored) or None,
        run=node.signed.run if node is not None and node.signed is not None else None,
        dropped=dict(node.codec.stats.dropped)
        if node is not None and node.codec.stats.total_dropped else None,
        acks={r: a.ok for r, a in heard.acks.items()} or None,
        blocked=rs.blocked or None,
        replanned=b.served.replans[-1] if b.served.replans else None,
        restored=b.served.restored or None,
        error=b.error or None,
        execution=b.execution.summary() if b.execution is not None else None,
        makespan_s=plan.makespan_s if plan is not None else None,
        cost_kj=plan.cost_kj if plan is not None else None)


def robot_state(b: BrokerState, r: str) -> str:
    if r in b.team.lost:
        return "lost"
    if r not in b.team.present:
        return "missing"
    if r not in b.rs.roster and b.phase in SEARCH_PHASES:
        return "joining"
    p = b.heard.progress.get(r)
    return p.phase if p is not None else "present"


def answer_result(b: BrokerState) -> bytes:
    with b.lock:
        if b.served.plan_bytes is not None:
            return b.served.plan_bytes
        return json.dumps(status(b).dump(), indent=1).encode()


def answer_status(b: BrokerState) -> bytes:
    with b.lock:
        return json.dumps(status(b).dump(), indent=1).encode()


def answer_mission(b: BrokerState) -> bytes | None:
    return b.rs.mission_bytes
