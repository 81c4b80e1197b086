"""What the page shows, computed from the model: the Gantt rows, the robots on the map,
the team table, what a waiting action waits for. Plain dicts, ready for JSON; each takes
the model's lock."""

from __future__ import annotations

import time
from typing import Any

from mission.execution import DONE, RUNNING, WAITING

from .model import ConsoleModel

#: an action more than this many mission seconds past its planned time is late (the
#: simulated clocks of robots and broker drift by a second or two over a mission)
LATE_S = 5.0
#: a pose from a robot's driver is where the map puts it for this long (wall seconds; its
#: controller says it 5 times a second): after that, the events' interpolation again
POSE_FRESH_S = 2.0


def _late(st: Any, now: float) -> float:
    """Mission seconds an action is late: done after its planned finish, running past it,
    waiting past its planned start."""
    if st.status == DONE and st.finish is not None:
        late = st.finish - st.planned_finish
    elif st.status == RUNNING:
        late = now - st.planned_finish
    else:
        late = now - st.planned_start
    return round(late, 3) if late > LATE_S else 0.0


def gantt(m: ConsoleModel) -> dict[str, Any]:
    """Per robot, every action of the plan in force: planned and actual times, state, how
    late; the mission clock; the revisions' times (the boundaries)."""
    with m.lock:
        if m.plan is None or m.exe is None:
            return {"revision": None, "rows": {}, "mission_t": m.mission_t(),
                    "revisions": [], "makespan_s": None}
        now = m.mission_t() or 0.0
        rows: dict[str, list[dict[str, Any]]] = {}
        for rid, entries in m.plan.schedules.items():
            row = rows.setdefault(rid, [])
            for e in entries:
                st = m.exe.actions[e.action]
                row.append({"action": e.action, "planned_start_s": e.start_s,
                            "planned_finish_s": e.finish_s, "travel_s": e.travel_s,
                            "status": st.status, "start_s": st.start, "finish_s": st.finish,
                            "late_s": _late(st, now), "attempts": st.attempts,
                            "failures": st.failures})
        dropped = [{"action": a, "robot": s.robot, "status": s.status, "start_s": s.start,
                    "finish_s": s.finish} for a, s in m.exe.dropped.items()
                   if s.status != WAITING]
        return {"revision": m.plan_revision, "rows": rows, "mission_t": now,
                "speedup": m.speedup, "makespan_s": m.plan.makespan_s,
                "revisions": [{"revision": r["revision"], "mission_t": r["mission_t"],
                               "cause": r["cause"]} for r in m.revisions],
                "dropped": dropped, "over": m.report is not None}


def waits_for(m: ConsoleModel, action: str) -> dict[str, Any] | None:
    """What ``action`` of the plan in force waits for: its predecessors not done (on which
    robot, in what state), room at a place it claims, the robot's own earlier work or its
    travel. None: no such action."""
    with m.lock:
        exe = m.exe
        if exe is None or action not in exe.actions:
            return None
        st = exe.actions[action]
        out: dict[str, Any] = {**st.as_dict(), "waits_for": []}
        if st.status != WAITING:
            return out
        waits = out["waits_for"]
        for p in sorted(exe.preds.get(action, ())):
            ps = exe.actions.get(p)
            if ps is not None and ps.status != DONE:
                waits.append({"kind": "predecessor", "action": p, "robot": ps.robot,
                              "status": ps.status,
                              "text": f"{p} on {ps.robot} ({ps.status})"})
        if m.mission is not None and not exe.room_for(action, m.mission.caps):
            for place in m.mission.caps.claims.get(action, {}):
                waits.append({"kind": "room", "place": place,
                              "text": f"room at {place} (capacity "
                                      f"{m.mission.caps.cap.get(place)})"})
        queue = exe.queues.get(st.robot, [])
        before = queue[:queue.index(action)] if action in queue else []
        busy = [a for a in before if exe.actions[a].status != DONE]
        if busy:
            a = busy[0]
            waits.append({"kind": "robot", "action": a, "robot": st.robot,
                          "text": f"{st.robot} first does {a} ({exe.actions[a].status})"
                                  + (f" and {len(busy) - 1} more" if len(busy) > 1 else "")})
        elif not waits:
            waits.append({"kind": "travel", "robot": st.robot,
                          "text": f"{st.robot} travelling to it (or held by the broker)"})
        return out


def _lerp(a: list[float], b: list[float], f: float) -> list[float]:
    f = min(max(f, 0.0), 1.0)
    return [a[0] + (b[0] - a[0]) * f, a[1] + (b[1] - a[1]) * f]


def _robot_place(m: ConsoleModel, rid: str, now: float) -> dict[str, Any]:
    """Where a robot is at ``now``, from the events: at the place of what it runs (moving
    along it if the action takes it elsewhere), or travelling from its last finish to its
    next action's place over the planned travel time; its route ahead."""
    assert m.plan is not None and m.exe is not None and m.mission is not None
    places, where, exe = m.mission.places, m.mission.where, m.exe
    start = next((r.start for r in m.mission.problem.mission.robots if r.id == rid), None)
    pos = places.get(str(start), {}).get("xy") if start else None
    entries = m.plan.schedules.get(rid, [])
    last_done, last_t = None, 0.0
    doing: str | None = None
    for e in entries:
        st = exe.actions[e.action]
        if st.status == DONE:
            last_done, last_t = e.action, st.finish or 0.0
        elif st.status == RUNNING:
            doing = e.action
    if last_done is not None:
        w = where.get(last_done, {})
        pos = places.get(w.get("to") or w.get("at") or "", {}).get("xy", pos)
    state = "idle"
    ahead = [e for e in entries if exe.actions[e.action].status != DONE]
    if doing is not None:
        st, w = exe.actions[doing], where.get(doing, {})
        at = places.get(w.get("at") or "", {}).get("xy", pos)
        to = places.get(w.get("to") or "", {}).get("xy")
        dur = max(st.planned_duration, 1e-9)
        pos = _lerp(at, to, (now - (st.start or now)) / dur) if at and to else at
        state = f"doing {doing}"
    elif ahead and pos is not None:
        nxt = ahead[0]
        target = places.get(where.get(nxt.action, {}).get("at") or "", {}).get("xy")
        if target is not None and nxt.travel_s > 0 and target != pos:
            pos = _lerp(pos, target, (now - last_t) / nxt.travel_s)
            state = f"travelling to {nxt.action}"
        else:
            state = f"waiting for {nxt.action}"
    route = [places[p]["xy"] for e in ahead[:50]
             for p in (where.get(e.action, {}).get("at"), where.get(e.action, {}).get("to"))
             if p and p in places]
    return {"robot": rid, "xy": pos, "state": state, "route": route}


def robots(m: ConsoleModel) -> dict[str, Any]:
    """Every robot: where it is (its driver's pose when one came within POSE_FRESH_S, else
    interpolated from the events: ``pose_from``) and its route ahead (map), and its line of
    the team table: phase, alive, current action, done/total, late, messages, CPU share."""
    with m.lock:
        wall = time.time()
        now = m.mission_t(wall) or 0.0
        ex = m.status.execution or {}
        oos = ex.get("out_of_service") or {}
        ids = list(m.mission.problem.robot_ids) if m.mission is not None else sorted(m.alive)
        starts = {r.id: r.start for r in m.mission.problem.mission.robots} \
            if m.mission is not None else {}
        out = []
        for rid in ids:
            p = m.latest.get(rid, {})
            row: dict[str, Any] = {
                "robot": rid, "alive": m.alive.get(rid), "phase": p.get("phase"),
                "out_of_service": rid in oos, "iterations": p.get("iterations"),
                "best_makespan": p.get("best_makespan"), "best_cost": p.get("best_cost"),
                "msgs_in": p.get("msgs_in"), "msgs_out": p.get("msgs_out"),
                "search_share": round(p["search_s"] / p["elapsed_s"], 3)
                if p.get("elapsed_s") else None, "cpu_share": m.cpu_share(rid)}
            if m.exe is not None and m.plan is not None and m.mission is not None:
                q = m.exe.queues.get(rid, [])
                c = m.exe.counts(rid)
                late = max((_late(m.exe.actions[a], now) for a in q), default=0.0)
                row.update(current=m.exe.running(rid), done=c[DONE], total=len(q),
                           late_s=late, **_robot_place(m, rid, now))
            elif m.mission is not None:  # planning: where it starts
                start = starts.get(rid)
                row.update(xy=m.mission.places.get(str(start), {}).get("xy"),
                           state=f"at its start ({start})", route=[])
            pose = m.poses.get(rid)
            if pose is not None and wall - pose["wall"] <= POSE_FRESH_S:
                row.update(xy=pose["xy"], heading=pose["heading"], pose_from="driver",
                           driver_status=pose["status"])
            else:  # interpolated along its travel from the events (or its start)
                row.update(pose_from="events" if row.get("xy") is not None else None)
            out.append(row)
        return {"mission_t": now, "robots": out}


def mission_view(m: ConsoleModel) -> dict[str, Any]:
    """The mission: its id, phase, places (capacity and occupancy now), robots, clock."""
    with m.lock:
        places: dict[str, Any] = {}
        if m.mission is not None:
            held = dict(m.mission.caps.init)
            if m.exe is not None:
                for a, s in m.exe.actions.items():
                    if s.status == WAITING:
                        continue
                    for place, n in m.mission.caps.claims.get(a, {}).items():
                        held[place] = held.get(place, 0) + n
                    if s.status == DONE:
                        for place, n in m.mission.caps.releases.get(a, {}).items():
                            held[place] = held.get(place, 0) - n
            for name, p in m.mission.places.items():
                places[name] = {**p, "occupancy": held.get(name, 0)}
        robots_ = ([{"id": r.id, "type": r.type, "start": r.start}
                    for r in m.mission.problem.mission.robots] if m.mission else [])
        return {"mission_id": m.mission_id, "name": m.mission.problem.name if m.mission
                else None, "phase": m.status.status, "mission_revision":
                m.mission_revision, "plan_revision": m.plan_revision,
                "mission_t": m.mission_t(), "speedup": m.speedup, "t0": m.t0,
                "places": places, "robots": robots_, "broker_alive": m.broker_alive,
                "actions": len(m.exe.actions) if m.exe else None,
                "over": m.report is not None}


def planning(m: ConsoleModel) -> dict[str, Any]:
    """Each agent's best over time, every point heard (claims), the front, the consensus."""
    with m.lock:
        pts = [p for p in m.front_points]
        front: list[dict[str, Any]] = []
        for p in sorted(pts, key=lambda p: (p["makespan"], p["cost"])):
            if not front or p["cost"] < front[-1]["cost"]:
                front.append(p)
        return {"agents": {r: list(h) for r, h in m.progress.items()}, "points": pts,
                "front": front, "consensus": m.consensus_view(),
                "phase": m.status.status}
