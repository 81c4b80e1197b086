"""The status object the broker serves on ``status`` (and on ``result`` until the plan is
final), and its three queryables' answers."""

from __future__ import annotations

import json
import time
from typing import Any

from .state import SEARCH_PHASES, BrokerState, Phase


def status(b: BrokerState) -> dict[str, Any]:
    """The phase, every robot's state, the best so far; the plan's objectives when done."""
    now = time.perf_counter()
    rs, clock = b.rs, b.clock
    st: dict[str, Any] = {
        "status": b.phase.value,
        "mission_id": b.mid,
        "robots": {r: robot_state(b, r) for r in b.robots},
        "roster": list(rs.roster),
        "roster_revision": rs.revision,
        "revision": b.served.revision,
        "elapsed_s": round(now - clock.t0, 3),
    }
    if clock.t_plan is not None:
        st["planning_s"] = round(now - clock.t_plan, 3)
    if clock.t_search is not None:
        st["search_s"] = round(now - clock.t_search, 3)
    if b.planning.time_limit is not None:
        st["time_limit_s"] = b.planning.time_limit
    if b.best.claim is not None:
        st["best"] = {"makespan_s": b.best.claim[1], "cost_kj": b.best.claim[2],
                      "from": b.best.sender}
    if b.heard.progress:
        st["agents"] = {r: {"phase": p.phase, "revision": p.revision,
                            "best_makespan_s": p.best_makespan,
                            "best_cost_kj": p.best_cost, "iterations": p.iterations,
                            "evaluations": p.evaluations, "msgs_out": p.msgs_out,
                            "bytes_out": p.bytes_out}
                        for r, p in sorted(b.heard.progress.items())}
    st.update(_faults_part(b))
    if b.execution is not None:
        st["execution"] = b.execution.summary()
    if b.served.plan is not None:
        st["makespan_s"] = b.served.plan.makespan_s
        st["cost_kj"] = b.served.plan.cost_kj
    return st


def _faults_part(b: BrokerState) -> dict[str, Any]:
    st: dict[str, Any] = {}
    if b.phase in (Phase.WAITING, Phase.FAILED):
        st["missing"] = [r for r in b.robots if r not in b.team.present]
    if b.team.lost:
        st["lost"] = sorted(b.team.lost)
    if b.team.ignored:
        st["ignored"] = sorted(b.team.ignored)
    if b.node is not None and b.node.signed is not None:
        st["run"] = b.node.signed.run
    if b.node is not None and b.node.codec.stats.total_dropped:
        st["dropped"] = dict(b.node.codec.stats.dropped)
    if b.heard.acks:
        st["acks"] = {r: a.ok for r, a in b.heard.acks.items()}
    if b.rs.blocked:
        st["blocked"] = b.rs.blocked
    if b.served.replans:
        st["replanned"] = b.served.replans[-1]
    if b.served.restored:
        st["restored"] = b.served.restored
    if b.error:
        st["error"] = b.error
    return st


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
        return json.dumps(status(b), indent=1).encode()


def answer_status(b: BrokerState) -> bytes:
    with b.lock:
        return json.dumps(status(b), indent=1).encode()


def answer_mission(b: BrokerState) -> bytes | None:
    return b.rs.mission_bytes
