"""The plan's ``stats``: the search (per robot and in total), messages, consensus, and
what the faults were and what they did."""

from __future__ import annotations

import time
from typing import Any

from mission.plan import Plan, Stats

from ..runtime import BROKER, peak_rss_mb
from .state import BrokerState


def fault_stats(b: BrokerState) -> dict[str, Any]:
    """What the faults were and what they did: signals, detection, rosters, link counts."""
    out: dict[str, Any] = {"spec": b.session.faults.spec or None, "plan": b.session.faults.describe()}
    process = _process_faults(b)
    out["process"] = process
    out["liveliness"] = [{k: v for k, v in e.items() if k != "wall"} for e in b.team.events]
    rosters = b.rs.history
    out["rosters"] = [{k: v for k, v in r.items() if k != "wall"} for r in rosters]
    det: dict[str, list[float]] = {}
    for p in process:
        if "detected_after_s" in p:
            det.setdefault(p["action"], []).append(p["detected_after_s"])
    out["detection_s"] = det
    out["replan_s"] = [r["detect_to_roster_s"] for r in rosters if "detect_to_roster_s" in r]
    out["resume_s"] = [r["resumed_s"] for r in rosters if "resumed_s" in r]
    finals = b.heard.finals
    link: dict[str, Any] = {BROKER: b.net.link_filter.stats()}
    for r in b.robots:
        fin = finals.get(r)
        if fin is not None and "link_filter" in fin.stats:
            link[r] = fin.stats["link_filter"]
    out["link"] = link
    out["stale_messages"] = {BROKER: b.heard.stale, **{
        r: finals[r].stats.get("stale", 0) for r in finals}}
    if b.served.restored:
        out["restored"] = {k: v for k, v in b.served.restored.items() if k != "wall"}
    return out


def _process_faults(b: BrokerState) -> list[dict[str, Any]]:
    """Each signal the launcher sent, and when the broker noticed it."""
    process: list[dict[str, Any]] = []
    for f in b.heard.fault_events:
        item = {"robot": f["robot"], "action": f["action"], "at_s": round(f["at_s"], 3)}
        want = {"kill": "lost", "stop": "lost", "cont": "back"}.get(f["action"])
        hit = next((e for e in b.team.events if e["robot"] == f["robot"]
                    and e["event"] == want and e["wall"] >= f["wall"] - 0.05), None)
        if hit is not None:
            item["detected_after_s"] = round(hit["wall"] - f["wall"], 4)
            item["detected_at_s"] = hit["t_s"]
        process.append(item)
    return process


def post_faults(b: BrokerState, before: Any) -> dict[str, Any]:
    """The faults part of a plan's stats, brought up to date after consensus."""
    out = dict(before) if isinstance(before, dict) else {}
    now = fault_stats(b)
    out["liveliness"] = now["liveliness"]
    out["process"] = now["process"] or out.get("process", [])
    out["detection_s"] = now["detection_s"] or out.get("detection_s", {})
    return out


def _per_robot(b: BrokerState, plan_wall: float) -> dict[str, Any]:
    """Each robot's stats: its final report, else its last progress."""
    per: dict[str, Any] = {}
    for r in b.robots:
        f = b.heard.finals.get(r)
        if f is not None:
            per[r] = dict(f.stats)
        elif r in b.heard.progress:
            p = b.heard.progress[r]
            per[r] = {"phase": p.phase, "revision": p.revision, "iterations": p.iterations,
                      "cycles": p.cycles, "evaluations": p.evaluations,
                      "msgs_out": p.msgs_out, "bytes_out": p.bytes_out,
                      "msgs_in": p.msgs_in, "bytes_in": p.bytes_in,
                      "search_s": p.search_s, "transport_s": p.transport_s,
                      "receive_s": p.receive_s, "final": False}
        else:
            per[r] = {"final": False}
        if r in b.heard.ready_s:
            per[r]["ready_s"] = round(b.heard.ready_s[r], 3)
        if r in b.team.lost:
            per[r]["lost"] = True
        if r not in b.rs.roster:
            per[r]["in_roster"] = False
    for s in per.values():
        _shares(s, plan_wall)
    return per


def _shares(s: dict[str, Any], plan_wall: float) -> None:
    """Rates and the share of time and CPU that went to messaging."""
    w = s.get("search_wall_s") or plan_wall or 1e-9
    if "msgs_out" in s:
        s.setdefault("msgs_out_per_s", round(s["msgs_out"] / w, 3))
        s.setdefault("bytes_out_per_s", round(s["bytes_out"] / w, 1))
    busy = s.get("search_s", 0) + s.get("receive_s", 0) + s.get("transport_s", 0)
    if busy > 0:
        s["messaging_share"] = round(s.get("transport_s", 0) / busy, 5)
        s["receive_share"] = round(s.get("receive_s", 0) / busy, 5)
    pc, mc = s.get("process_cpu_s"), s.get("main_thread_cpu_s")
    if pc and mc is not None:
        # the threads other than the main and search ones: Zenoh's and the inboxes' (their
        # screening, ``screen_s``, is in ``transport_s`` too: counted once)
        s["zenoh_threads_cpu_s"] = round(max(pc - mc, 0.0), 4)
        main_transport = max(s.get("transport_s", 0) - s.get("screen_s", 0), 0.0)
        s["messaging_cpu_share"] = round((max(pc - mc, 0.0) + main_transport) / pc, 5)


def build_stats(b: BrokerState, extra: dict[str, Any], consensus: dict[str, Any]) -> dict[str, Any]:
    clock = b.clock
    wall = time.perf_counter() - (clock.t_plan or clock.t0)
    t_search = clock.t_search or clock.t_plan
    plan_wall = (clock.t_stop - t_search) if t_search else 0.0
    per = _per_robot(b, plan_wall)
    elites_out = sum(s.get("out_by_kind", {}).get("elites", 0) for s in per.values())
    msgs = sum(s.get("msgs_out", 0) for s in per.values())
    bytes_ = sum(s.get("bytes_out", 0) for s in per.values())
    node = b.net
    return {
        "agents": len(b.rs.roster),
        "solver": "cbm-distributed",
        "evaluations": sum(s.get("evaluations", 0) for s in per.values()),
        "iterations": sum(s.get("iterations", 0) for s in per.values()),
        "cycles": sum(s.get("cycles", 0) for s in per.values()),
        "wall_s": round(wall, 3),
        "planning_s": round(plan_wall, 3),
        "startup_s": round((clock.t_search or clock.t_stop) - clock.t_plan, 3)
        if clock.t_plan else None,
        "stage1_s": round(b.rs.dec.elapsed_s, 4) if b.rs.dec else None,
        "end": clock.end_reason,
        "messages": elites_out,
        "messages_total": msgs,
        "bytes": bytes_,
        "messages_per_s": round(msgs / max(plan_wall, 1e-9), 2),
        "bytes_per_s": round(bytes_ / max(plan_wall, 1e-9), 1),
        "elites_rejected_by_broker": b.heard.elites_rejected,
        "broker": {"decode": node.codec.stats.as_dict(), "rss_peak_mb": peak_rss_mb(),
                   **node.traffic.as_dict()},
        "lost": sorted(b.team.lost),
        "roster": list(b.rs.roster),
        "roster_revision": b.rs.revision,
        "ignored_robots": sorted(b.team.ignored),
        "consensus": consensus,
        "merge": extra,
        "faults": fault_stats(b),
        "per_robot": per,
        "mission_source": mission_source(b),
    }


def mission_source(b: BrokerState) -> dict[str, Any]:
    """Where the plan's mission is (a file as an absolute path, or a scenario name), for
    ``mrplan plot PLAN`` to draw it later without being told."""
    from pathlib import Path

    src = b.config.source
    path = Path(src.mission)
    out: dict[str, Any] = {"mission": str(path.resolve()) if path.is_file() else src.mission}
    if src.setup is not None:
        out["setup"] = src.setup
    if src.criteria:
        out["criteria"] = dict(src.criteria)
    return out


def audit(b: BrokerState) -> dict[str, Any]:
    """Every process's drops (the codec's reasons: forgeries, replays, floods, overflow) and
    refusals (execution events), by reason, over the whole run so far: the broker's own
    counters now, each robot's from the last it said (its progress, else its final)."""
    out: dict[str, Any] = {}
    sup = b.execution
    out[BROKER] = _counts(b.net.codec.stats.dropped,
                          sup.state.refused if sup is not None else {})
    for r in b.robots:
        dropped: dict[str, int] = {}
        fin = b.heard.finals.get(r)
        if fin is not None and isinstance(fin.stats.get("decode"), dict):
            dropped = {k: v for k, v in fin.stats["decode"].items()
                       if k != "ok" and isinstance(v, int)}
        p = b.heard.progress.get(r)
        refused: dict[str, int] = {}
        if p is not None:
            dropped = {k: max(v, dropped.get(k, 0)) for k, v in {**dropped, **p.drops}.items()}
            refused = dict(p.refused)
        out[r] = _counts(dropped, refused)
    out["total_dropped"] = sum(sum(v["dropped"].values()) for k, v in out.items()
                               if isinstance(v, dict))
    out["total_refused"] = sum(sum(v["refused"].values()) for k, v in out.items()
                               if isinstance(v, dict))
    return out


def _counts(dropped: Any, refused: Any) -> dict[str, dict[str, int]]:
    return {"dropped": {k: int(v) for k, v in sorted(dict(dropped).items()) if v},
            "refused": {k: int(v) for k, v in sorted(dict(refused).items()) if v}}


def with_audit(b: BrokerState, plan: Plan) -> Plan:
    """``plan`` with its ``stats.audit`` and the broker's decode counters brought up to now
    (they were taken at consensus; a plan written later says what came after too)."""
    data = plan.stats.model_dump()
    if "consensus" not in data and "per_robot" not in data:
        return plan  # not a distributed run's plan
    broker = dict(data.get("broker") or {})
    broker["decode"] = b.net.codec.stats.as_dict()
    data.update(broker=broker, audit=audit(b))
    return plan.model_copy(update={"stats": Stats.model_validate(data)})
