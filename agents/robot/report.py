"""Everything a robot sends about itself: progress, elites, its final archive and stats,
and its ``state`` for a restarted broker."""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

from transport.messages import Elite, ElitesMsg, FinalMsg, ProgressMsg, StateMsg

from ..forkstart import forked
from ..runtime import cpu_times, peak_rss_mb, thread_count
from ..search.cbm import CBMAgent, Message, wire_weights
from ..search.fitness import Entry
from .phase import SEARCHING, RobotPhase, final_plans, progress_interval
from .worker import Snapshot

if TYPE_CHECKING:
    from .main import Robot

log = logging.getLogger("mrplan.robot")


def counter(r: Robot, name: str) -> int:
    a = r.agent
    now = 0
    if a is not None:
        now = a.ctx.evaluator.evaluations if name == "evaluations" else getattr(a, name)
    return int(r.record.totals[name] + now)


def stats(r: Robot) -> dict[str, Any]:
    tr = r.node.traffic
    end = r.record.t_search_end or time.perf_counter()
    search_wall = max(end - r.record.t_search0, 1e-9) if r.record.t_search0 else 0.0
    out: dict[str, Any] = {
        "robot": r.rid,
        "phase": str(r.phase),
        "revision": r.revision,
        "serve": r.serve,
        "iterations": counter(r, "iterations"),
        "cycles": counter(r, "cycles"),
        "evaluations": counter(r, "evaluations"),
        "accepted": counter(r, "accepted"),
        "rejected": counter(r, "rejected"),
        "search_s": round(r.search_s, 4),
        "receive_s": round(r.receive_s, 4),
        "transport_s": round(r.node.busy_s, 4),
        "screen_s": round(r.node.screen_s, 4),
        "transport_by": {k: round(v, 4) for k, v in r.node.busy_by.items()},
        "idle_s": round(r.record.idle_s, 4),
        "search_wall_s": round(search_wall, 4),
        "kernels_s": round(r.session.warm_s, 3),
        "first_plans_taken": r.record.first_plans_taken,
        "split_plans_taken": r.record.split_plans_taken,
        "stage1_taken": r.record.stage1_taken,
        "preloaded": r.record.preloaded,
        "forked": forked(),
        "build_cpu_s": round(r.record.build_cpu_s, 4),
        "build_s": round(r.record.build_s, 4),
        "ready_cpu_s": round(r.record.ready_cpu_s, 4),
        "ignored": r.ignored,
        "stale": r.stale,
        "bad_missions": r.bad_missions,
        "rebuilds": list(r.record.rebuilds),
        "decode": r.node.codec.stats.as_dict(),
        "refused": refused(r),
        "link_filter": r.node.link_filter.stats(),
        "threads": thread_count(),
        "rss_peak_mb": peak_rss_mb(),
        **{k: round(v, 4) for k, v in _cpu(r).items()},
        **tr.as_dict(),
    }
    if search_wall:
        out["msgs_out_per_s"] = round(tr.msgs_out / search_wall, 3)
        out["bytes_out_per_s"] = round(tr.bytes_out / search_wall, 1)
        out["msgs_in_per_s"] = round(tr.msgs_in / search_wall, 3)
        out["bytes_in_per_s"] = round(tr.bytes_in / search_wall, 1)
    if r.agent is not None:
        out["weights"] = r.agent.weights_table()
    return out


def reasons(counts: Mapping[str, int]) -> dict[str, int]:
    """Counts by reason as a progress message carries them (at most 100, each reason at
    most 200 characters: the schema's bounds)."""
    out: dict[str, int] = {}
    for why, n in sorted(counts.items(), key=lambda kv: -kv[1]):
        if n > 0 and why and len(out) < 100:
            out[why[:200]] = out.get(why[:200], 0) + int(n)
    return out


def refused(r: Robot) -> dict[str, int]:
    """The execution events this robot refused, by reason (none before it executes)."""
    ex = r.executor
    state = ex.state if ex is not None else None
    return {k: int(v) for k, v in state.refused.items()} if state is not None else {}


def _snapshot(r: Robot) -> Snapshot:
    """What the agent's last finished cycle left (the agent is the search thread's)."""
    snap = r.worker.snapshot()
    if snap.agent is not r.agent or r.agent is None:
        return Snapshot()
    return snap


def _cpu(r: Robot) -> dict[str, float]:
    """Process CPU and the CPU of mrplan's own threads (``main_thread_cpu_s``: this one
    and the search thread, so that what is left is Zenoh's), the search thread's alone."""
    out = cpu_times()
    search = r.worker.thread_cpu_s()
    out["main_thread_cpu_s"] += search
    out["search_thread_cpu_s"] = search
    return out


def progress(r: Robot, force: bool = False, revision: int | None = None) -> None:
    """Progress, at most PROGRESS_HZ a second (a large team: its share of the team's
    budget, ``progress_interval``) unless ``force``; ``revision``: the mission revision just
    received (not built yet: still ``waiting``)."""
    now = time.perf_counter()
    team = len(r.mission.robots) if r.mission is not None else 1
    if not force and now - r.contact.last_progress < progress_interval(team):
        return
    r.contact.last_progress = now
    a = r.agent
    best = a.best if a is not None and r.phase != RobotPhase.BENCHED else None
    tr = r.node.traffic
    msg = ProgressMsg(
        sender=r.rid, mission_id=r.mid, seq=r.node.next_seq(),
        revision=r.revision if revision is None else revision,
        phase=(r.phase if revision is None else RobotPhase.WAITING).wire,
        best_makespan=None if best is None else best[1],
        best_cost=None if best is None else best[2],
        best_score=None if best is None or a is None or not math.isfinite(a.best_score)
        else a.best_score,
        iterations=counter(r, "iterations"), cycles=counter(r, "cycles"),
        evaluations=counter(r, "evaluations"),
        accepted=counter(r, "accepted"), rejected=counter(r, "rejected"),
        msgs_in=tr.msgs_in, msgs_out=tr.msgs_out, bytes_in=tr.bytes_in,
        bytes_out=tr.bytes_out, dropped=r.node.codec.stats.total_dropped,
        drops=reasons(r.node.codec.stats.dropped), refused=reasons(refused(r)),
        elapsed_s=(now - r.record.t_mission) if r.record.t_mission else 0.0,
        search_s=r.search_s, transport_s=r.node.busy_s, receive_s=r.receive_s,
        cpu_s=time.process_time(), error=r.record.error,
    )
    r.node.publish(r.node.keys.progress(r.rid), msg)


def publish_elites(r: Robot, msg: Message) -> int:
    """Send the agent's elites message; its size in bytes."""
    assert r.mission is not None
    out = ElitesMsg(
        sender=r.rid, mission_id=r.mid, seq=r.node.next_seq(),
        revision=r.revision, best_score=float(msg.best_score),
        elites=[Elite(routes=[list(rt) for rt in routes], makespan=mk, cost=c)
                for routes, mk, c in msg.elites],
        weights=wire_weights(msg),
    )
    return r.node.publish(r.node.keys.elites(r.rid), out)


def final_archive(agent: CBMAgent, entries: list[Entry], team: int) -> list[Elite]:
    """The plans a robot of ``team`` sends at the end of a search: at most
    :func:`final_plans`, the best by the mission's criteria and both ends of the front."""
    keep = final_plans(team)
    if len(entries) > keep:
        ends = {min(entries, key=lambda e: e.makespan).routes,
                min(entries, key=lambda e: e.cost).routes}
        ranked = sorted(entries, key=lambda e: (e.routes not in ends,
                                                agent.ctx.score(e.makespan, e.cost)))
        entries = ranked[:keep]
    return [Elite(routes=[list(rt) for rt in e.routes], makespan=e.makespan, cost=e.cost)
            for e in entries]


def send_final(r: Robot) -> None:
    agent = r.agent
    assert agent is not None
    # the archive the last finished cycle left (the search thread may be in another one)
    archive = final_archive(agent, _snapshot(r).archive,
                            len(r.mission.robots) if r.mission is not None else 1)
    if r.phase in SEARCHING or r.phase == RobotPhase.DONE:
        r.record.t_search_end = time.perf_counter()
    if r.phase not in (RobotPhase.ACKED, RobotPhase.REJECTED):
        r.set_phase(RobotPhase.FINAL)
        r.worker.lower()  # the cycle in flight gives way to consensus
    msg = FinalMsg(sender=r.rid, mission_id=r.mid, seq=r.node.next_seq(),
                   revision=r.revision, archive=archive, stats=stats(r))
    r.node.publish(r.node.keys.final(r.rid), msg, block=True)
    progress(r, force=True)
    log.info("search over (revision %d): best %s after %d iterations, %d evaluations; "
             "archive %d sent", r.revision,
             None if agent.best is None else f"{agent.best[1]:.1f} s / {agent.best[2]:.2f} kJ",
             counter(r, "iterations"), counter(r, "evaluations"), len(archive))


def answer_state(r: Robot) -> bytes:
    """The ``state/<robot_id>`` queryable: what a restarted broker needs."""
    with r.state_lock:
        a, m = r.agent, r.mission
        elites: list[Elite] = []
        archive: list[Elite] = []
        if a is not None and r.phase != RobotPhase.BENCHED:
            snap = _snapshot(r)
            elites = [Elite(routes=[list(rt) for rt in routes], makespan=mk, cost=c)
                      for routes, mk, c in snap.elites]
            archive = [Elite(routes=[list(rt) for rt in e.routes], makespan=e.makespan,
                             cost=e.cost) for e in snap.archive]
        search_s = (time.perf_counter() - r.record.t_search0) if r.record.t_search0 else 0.0
        msg = StateMsg(
            sender=r.rid, mission_id=r.mid, seq=r.node.next_seq(),
            revision=r.revision, phase=r.phase.wire,
            digest=None if m is None else m.digest,
            robots=[] if m is None else list(m.robots),
            elites=elites, archive=archive, search_s=search_s,
            proposal=r.agreed.proposal if r.agreed.ok else None,
            plan=None if r.plan is None else r.plan.to_json(),
            plan_revision=max(r.plan_revision, 0), plan_envelope=r.agreed.plan_envelope,
            execution={} if r.executor is None else r.executor.snapshot(),
            stats={"iterations": counter(r, "iterations"),
                   "evaluations": counter(r, "evaluations"),
                   "decode": r.node.codec.stats.as_dict(),
                   **({} if r.executor is None else {"execution": r.executor.summary()})},
        )
    return r.node.encode(msg)
