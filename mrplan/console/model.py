"""What the console knows of one mission, fed one message at a time (no network, no clock
but the wall clock it is given).

The feed (``mrplan.console.feed``) hands it what the key space carries once the transport
has checked it (signature, schema, mission id); here it is checked again as the robots
check it: a plan must be a plan of the mission in force (``mission.plan.plan_of_mission``),
and events go through the same execution model as the broker's and every robot's
(``mission.execution.Execution`` behind ``mission.arrivals.Arrivals``), so an event the
model refuses is shown as refused, never as done. The broker's own record (its
``execution`` answer) settles what the console missed.

Everything is kept for the whole run, each list bounded, so that a page that opens late
gets the whole history: every event (with a cursor), every revision with its cause and what
it moved, every alert, every agent's best over time, the consensus round. Each change is
also appended to ``updates`` (a cursor, a kind, a small payload) for the live stream.
"""

from __future__ import annotations

import logging
import math
import re
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any

from agents.runtime import amended_in
from agents.statusdoc import StatusDoc
from mission.arrivals import Arrivals
from mission.clock import MissionClock
from mission.errors import MissionError
from mission.execution import (
    IMPOSSIBLE,
    Capacities,
    Execution,
    Tolerance,
    capacities,
    precedence,
)
from mission.plan import Plan, plan_of_mission
from mission.problem import Problem, compile_mission

from .planning import PlanningView

log = logging.getLogger("mrplan.console")

#: bounds of what is kept (a flood must not eat the console's memory)
MAX_EVENTS = 200_000
MAX_UPDATES = 50_000
MAX_ALERTS = 2_000
MAX_REVISIONS = 1_000
#: the reasons of the holds a repair sends after the one that names its cause
FOLLOW_UP = re.compile(r"^(repairing;|revision \d+$)")


def planned_by(by: Any) -> str | None:
    """Who planned a revision, from the broker's record (``planned_by``): the team (whose
    plan, of whom asked) or the broker itself (and why)."""
    if not isinstance(by, dict):
        return None
    if by.get("by") == "team":
        asked = by.get("asked")
        names = ", ".join(map(str, asked)) if isinstance(asked, list) else ""
        return (f"the team ({by.get('chosen')}'s plan, of {names})"
                if by.get("chosen") else "the team")
    return "the broker" + (f" ({by['why']})" if isinstance(by.get("why"), str) else "")


@dataclass
class Alert:
    """Something the operator should see: a robot lost or back, a revision, refused
    messages, a task that cannot be done; acknowledged by an operator allowed to."""

    id: int
    kind: str
    text: str
    wall: float
    mission_t: float | None
    severity: str = "warning"
    cause: str = ""
    revision: int | None = None
    acked_by: str | None = None
    acked_at: float | None = None

    def as_dict(self) -> dict[str, Any]:
        return {"id": self.id, "kind": self.kind, "text": self.text, "wall": self.wall,
                "mission_t": self.mission_t, "severity": self.severity, "cause": self.cause,
                "revision": self.revision, "acked_by": self.acked_by,
                "acked_at": self.acked_at}


@dataclass
class Mission:
    """The mission in force, compiled: its places, robots, and what every action needs."""

    data: dict[str, Any]
    problem: Problem
    caps: Capacities
    places: dict[str, dict[str, Any]] = field(default_factory=dict)
    #: action id -> {"at", "to"}: where it is done, and where it leaves its robot
    where: dict[str, dict[str, str | None]] = field(default_factory=dict)

    @classmethod
    def of(cls, data: dict[str, Any], source: str) -> Mission:
        problem = compile_mission(data, source)
        places: dict[str, dict[str, Any]] = {}
        for name, spec in (data.get("locations") or {}).items():
            xy = spec.get("xy") if isinstance(spec, dict) else spec
            cap = spec.get("capacity") if isinstance(spec, dict) else None
            if isinstance(xy, (list, tuple)) and len(xy) >= 2:
                places[str(name)] = {"xy": [float(xy[0]), float(xy[1])], "capacity": cap}
        where = {}
        for a in data.get("actions") or []:
            at, to = a.get("at"), a.get("to")
            where[str(a["id"])] = {"at": at if isinstance(at, str) else None,
                                   "to": to if isinstance(to, str) else None}
        return cls(data, problem, capacities(problem), places, where)


class ConsoleModel(PlanningView):
    """The console's state of one mission (see the module's docstring). Every method takes
    the lock: the feed's thread writes while the HTTP handlers read."""

    def __init__(self, mission_id: str) -> None:
        self.mission_id = mission_id
        self.lock = threading.RLock()
        self.started = time.time()
        self.mission: Mission | None = None
        self.mission_revision = -1
        self.digest: str | None = None
        self.plan: Plan | None = None
        self.plan_json: dict[str, Any] | None = None
        self.plan_revision = -1
        self.first_plan: dict[str, Any] | None = None
        self.exe: Execution | None = None
        self.arrivals: Arrivals | None = None
        #: the execution's mission clock, once a plan gave its origin; its speed-up
        self.clock: MissionClock | None = None
        self.speedup = 1.0
        #: the broker's last status (empty until it answered)
        self.status = StatusDoc()
        self.report: dict[str, Any] | None = None
        self.events: list[dict[str, Any]] = []
        self.updates: deque[tuple[int, str, Any]] = deque(maxlen=MAX_UPDATES)
        self.n = 0
        self._init_planning()
        self.alive: dict[str, bool] = {}
        #: robot -> its last pose from its driver ({"xy", "heading", "status", "wall"})
        self.poses: dict[str, dict[str, Any]] = {}
        self.broker_alive: bool | None = None
        self.revisions: list[dict[str, Any]] = []
        self.alerts: list[Alert] = []
        self.pending_cause: str | None = None
        self.refused_seen: dict[str, dict[str, int]] = {}
        self.amend_seen: set[str] = set()
        #: the broker's run id (its status says it): what a signed amendment is sent in
        self.signed_run: str | None = None
        self.over_said = False

    # ------------------------------------------------------------------ clock, updates

    def mission_t(self, now: float | None = None) -> float | None:
        """Mission seconds now (None before the plan's clock is known)."""
        if self.clock is None:
            return None
        return self.clock.at(now if now is not None else time.time())

    @property
    def t0(self) -> float | None:
        """Wall time of mission time 0 (None before the plan's clock is known)."""
        return self.clock.t0 if self.clock is not None else None

    def _update(self, kind: str, data: Any) -> None:
        self.n += 1
        self.updates.append((self.n, kind, data))

    def updates_after(self, cursor: int, limit: int = 5000) -> tuple[list[dict[str, Any]], int,
                                                                     bool]:
        """Updates after ``cursor`` (at most ``limit``), the new cursor, and whether some
        were lost (the page should fetch everything again)."""
        with self.lock:
            ups = self.updates
            if not ups:
                return [], max(cursor, 0), False
            first = ups[0][0]  # the cursors in the ring are consecutive
            lost = cursor < first - 1
            start = max(cursor - first + 1, 0)
            # by index from the ring's end (each stream asks 4 times a second: no walk over
            # the whole ring for the few newest)
            out: list[dict[str, Any]] = []
            for i in range(start, min(start + limit, len(ups))):
                n, kind, data = ups[i]
                out.append({"n": n, "kind": kind, "data": data})
            return out, (int(out[-1]["n"]) if out else max(cursor, 0)), lost

    def alert(self, kind: str, text: str, severity: str = "warning", cause: str = "",
              revision: int | None = None) -> Alert:
        with self.lock:
            a = Alert(len(self.alerts) + 1, kind, text, time.time(), self.mission_t(),
                      severity, cause, revision)
            if len(self.alerts) < MAX_ALERTS:
                self.alerts.append(a)
                self._update("alert", a.as_dict())
            log.info("alert %s: %s", kind, text)
            return a

    def ack_alert(self, alert_id: int, who: str) -> Alert | None:
        """The alert acknowledged by ``who`` (None: no such alert)."""
        with self.lock:
            if not 1 <= alert_id <= len(self.alerts):
                return None
            a = self.alerts[alert_id - 1]
            if a.acked_by is None:
                a.acked_by, a.acked_at = who, time.time()
                self._update("alert", a.as_dict())
            return a

    # ------------------------------------------------------------------ the mission

    def on_mission(self, data: dict[str, Any], digest: str, revision: int, source: str) -> None:
        """The broker's mission (a roster's revision): compiled as every robot compiles it."""
        with self.lock:
            if digest == self.digest or revision < self.mission_revision:
                return
            try:
                m = Mission.of(data, source or self.mission_id)
            except MissionError as err:
                self.alert("mission", f"the broker's mission does not compile: {err}", "error")
                return
            self.mission, self.digest, self.mission_revision = m, digest, revision
            self._update("mission", {"revision": revision, "digest": digest})

    # ------------------------------------------------------------------ plans

    def on_plan(self, data: dict[str, Any], revision: int) -> str | None:
        """A plan in force from the broker (signed): taken when newer and a plan of the
        mission in force, the one it carries if amended. Why not, or None."""
        with self.lock:
            if revision <= self.plan_revision:
                return "not newer"
            carried = amended_in(data)
            try:
                if carried is not None:
                    self.mission = Mission.of(carried, f"{self.mission_id} (amended)")
                if self.mission is None:
                    return "no mission yet"
                plan = plan_of_mission(data, self.mission.problem, "the broker's plan")
            except MissionError as err:
                self.alert("plan", f"a plan of revision {revision} is not a plan of the "
                           f"mission: {err}", "error")
                return str(err)
            old = self.plan
            self.plan, self.plan_json, self.plan_revision = plan, data, revision
            if self.first_plan is None:
                self.first_plan = data
            self._clock(plan)
            self._execution(plan)
            if old is not None:
                self._revision(old, plan, revision)
            self._update("plan", {"revision": revision, "makespan_s": plan.makespan_s,
                                  "cost_kj": plan.cost_kj})
            return None

    def _clock(self, plan: Plan) -> None:
        if plan.execution is not None and plan.execution.speedup is not None:
            self.speedup = plan.execution.speedup
        if plan.started_at is not None:
            self.clock = plan.clock(self.speedup)

    def _execution(self, plan: Plan) -> None:
        """The execution model on the new plan (a revision keeps what it keeps)."""
        preds = plan.execution.preds if plan.execution is not None else None
        assert self.mission is not None
        if self.exe is None:
            base = precedence(self.mission.problem)
            self.exe = Execution(plan, base, tolerance=Tolerance.for_speedup(self.speedup))
            self.arrivals = Arrivals(self.exe)
        else:
            self.exe.revise(plan)
            self.exe.preds = precedence(self.mission.problem)
        for a, ps in (preds or {}).items():
            self.exe.preds[a] = set(ps)

    def _revision(self, old: Plan, new: Plan, revision: int) -> None:
        """A new revision: its cause (the broker's ``hold`` said it), when, what moved."""
        before = {e.action: r for r, es in old.schedules.items() for e in es}
        after = {e.action: r for r, es in new.schedules.items() for e in es}
        moved = [{"action": a, "from": before[a], "to": r} for a, r in after.items()
                 if a in before and before[a] != r]
        added = [{"action": a, "to": r} for a, r in after.items() if a not in before]
        removed = [{"action": a, "from": r} for a, r in before.items() if a not in after]
        rep = new.replan
        cause = self.pending_cause or "replan"
        impossible = list(rep.impossible) if rep is not None else []
        record: dict[str, Any] = {"revision": revision, "cause": cause,
                  "wall": time.time(), "mission_t": self.mission_t(),
                  "makespan_s": new.makespan_s, "cost_kj": new.cost_kj,
                  "moved": moved, "added": added, "removed": removed,
                  "impossible": impossible,
                  "abandoned": list(rep.abandoned) if rep is not None else [],
                  "planned_by": None}
        self.pending_cause = None
        if len(self.revisions) < MAX_REVISIONS:
            self.revisions.append(record)
        self._update("revision", {k: record[k] for k in ("revision", "cause", "mission_t")})
        self.alert("revision", f"revision {revision} in force ({cause}): "
                   f"{len(moved)} moved, {len(added)} added, {len(removed)} removed",
                   "info", cause, revision)
        for i in impossible:
            self.alert("impossible", f"task {i.get('task')} cannot be done: {i.get('why')}",
                       "error", cause, revision)

    # ------------------------------------------------------------------ events

    def on_event(self, robot: str, event: str, action: str, t: float,
                 plan_revision: int) -> str | None:
        """A robot's event (signed by it): into the execution model. Why it was refused
        (``waits``: it may fit once a message on its way comes), or None when taken."""
        with self.lock:
            if len(self.events) >= MAX_EVENTS:
                return "too many events"
            rec: dict[str, Any] = {"n": len(self.events) + 1, "wall": time.time(),
                                   "robot": robot, "event": event, "action": action,
                                   "mission_t": t, "plan_revision": plan_revision}
            if event == "ack":
                why = None
            elif self.exe is None or self.arrivals is None:
                why = "no plan in force yet"
            else:
                now = self.mission_t()
                why = self.arrivals.receive(robot, event, action, t,
                                            now if now is not None else t)
            rec["why"] = why
            self.events.append(rec)
            self._update("event", rec)
            if why is None and event != "ack":
                self._update("action", self._action_state(action))
            return why

    def tick(self) -> None:
        """Events that waited for a message on its way: taken, or refused, now."""
        with self.lock:
            if self.arrivals is None or not self.arrivals.pending:
                return
            now = self.mission_t() or 0.0
            before = {p[3] for p in self.arrivals.pending}
            refused = self.arrivals.expire(now)
            left = {p[3] for p in self.arrivals.pending}
            for a in before - left:
                if self.exe is not None and a in self.exe.actions:
                    self._update("action", self._action_state(a))
            for r in refused:
                self._update("refused", {"robot": r.robot, "event": r.event,
                                         "action": r.action, "why": r.why})

    def _action_state(self, action: str) -> dict[str, Any]:
        assert self.exe is not None
        return self.exe.actions[action].as_dict()

    def on_execution(self, answer: dict[str, Any]) -> int:
        """The broker's execution record (signed JSON): done actions the console missed are
        settled from it; the final report kept. How many actions moved."""
        with self.lock:
            if "completion_s" in answer or "not_done" in answer:
                if self.report is None:
                    self.report = answer
                    self._update("report", {"why": answer.get("why")})
            recs = answer.get("revisions") if isinstance(answer.get("revisions"), list) \
                else answer.get("revision_records")
            if isinstance(recs, list):
                self._broker_revisions(recs[:MAX_REVISIONS])
            acts = answer.get("actions")
            if self.exe is None or not isinstance(acts, dict):
                return 0
            moved = 0
            for a, s in acts.items():
                if not isinstance(s, dict) or s.get("status") != "done":
                    continue
                fin, start = s.get("finish_s"), s.get("start_s")
                if not isinstance(fin, (int, float)) or not isinstance(s.get("robot"), str):
                    continue
                ok = self.exe.settle(s["robot"], a, start if isinstance(start, (int, float))
                                     else None, float(fin))
                if ok:
                    moved += 1
                    self._update("action", self._action_state(a))
            return moved

    def _broker_revisions(self, recs: list[Any]) -> None:
        """The broker's own revision records: who planned each (the team or the broker),
        added to the console's record and its alert; a revision the console did not see
        (it started later) recorded from them, its cause and time, without a diff."""
        mine = {r["revision"]: r for r in self.revisions}
        for rec in recs:
            rev = rec.get("revision") if isinstance(rec, dict) else None
            if not isinstance(rev, int) or isinstance(rev, bool) or "error" in rec:
                continue
            who = planned_by(rec.get("planned_by"))
            r = mine.get(rev)
            if r is None and rev <= self.plan_revision and len(self.revisions) < MAX_REVISIONS:
                at = rec.get("in_force_s", rec.get("at_s"))
                r = {"revision": rev, "cause": str(rec.get("cause") or "replan"),
                     "wall": None, "mission_t": at if isinstance(at, (int, float)) else None,
                     "makespan_s": rec.get("makespan_s"), "cost_kj": rec.get("cost_kj"),
                     "moved": [], "added": [], "removed": [], "impossible": [],
                     "abandoned": [], "planned_by": None, "heard_from": "the broker's record"}
                self.revisions.append(r)
                self.revisions.sort(key=lambda x: x["revision"])
                mine[rev] = r
                self._update("revision", {k: r[k] for k in ("revision", "cause", "mission_t")})
                self.alert("revision", f"revision {rev} in force ({r['cause']}), from the "
                           "broker's record (before this console heard it)", "info",
                           r["cause"], rev)
            if r is None or r.get("planned_by") is not None or who is None:
                continue
            r["planned_by"] = who
            self._update("revision", {k: r[k] for k in ("revision", "cause", "mission_t")})
            a = next((a for a in self.alerts if a.kind == "revision" and a.revision == rev),
                     None)
            if a is not None:
                a.text += f"; planned by {who}"
                self._update("alert", a.as_dict())

    def on_exec(self, command: str, reason: str, plan_revision: int) -> None:
        """The broker's execution control: the first ``hold`` for a revision names its
        cause (the holds that follow say what goes on meanwhile); a ``go`` with no revision
        says the repair failed; ``over`` ends the execution."""
        with self.lock:
            if command == "hold" and reason and self.pending_cause is None and \
                    plan_revision >= self.plan_revision and not FOLLOW_UP.match(reason):
                self.pending_cause = reason
                self.alert("hold", f"the plan cannot hold ({reason}): a revision is "
                           "being made", "warning", reason)
            elif command == "go" and reason == "no revision" and self.pending_cause:
                self.alert("repair", f"no revision for {self.pending_cause}: the plan in "
                           "force stays", "error", self.pending_cause)
                self.pending_cause = None
            elif command == "over" and not self.over_said:
                self.over_said = True
                self.alert("over", f"execution over: {reason}", "info", reason)

    def on_pose(self, robot: str, pose: list[float], status: str) -> None:
        """A robot's pose (x, y, heading) from its driver's controller (signed by it)."""
        with self.lock:
            if self.mission is None or robot not in self.mission.problem.robot_index:
                return
            if len(pose) == 3 and all(math.isfinite(v) for v in pose):
                self.poses[robot] = {"xy": [pose[0], pose[1]], "heading": pose[2],
                                     "status": status, "wall": time.time()}

    def on_fault(self, robot: str, action: str, at_s: float) -> None:
        self.alert("fault", f"the launcher applied {action} to {robot} at {at_s:.1f} s",
                   "error" if action == "kill" else "warning", f"{action} {robot}")

    def on_liveliness(self, robot: str, alive: bool, broker: bool = False) -> None:
        with self.lock:
            if broker:
                if self.broker_alive is True and not alive:
                    self.alert("broker", "the broker's token is gone", "error")
                elif self.broker_alive is False and alive:
                    self.alert("broker", "the broker is back", "info")
                self.broker_alive = alive
                return
            was = self.alive.get(robot)
            self.alive[robot] = alive
            if was is True and not alive:
                self.alert("lost", f"robot {robot} lost (its token is gone)", "error",
                           f"lost {robot}")
            elif was is False and alive:
                self.alert("back", f"robot {robot} is back", "info", f"back {robot}")
            self._update("robot", {"robot": robot, "alive": alive})

    def on_status(self, st: Any) -> None:
        """The broker's status (signed JSON, read as a :class:`StatusDoc`; anything else is
        no status): the phase, its run, and what it refused and why."""
        doc = StatusDoc.of(st)
        if doc is None:
            return
        with self.lock:
            old = self.status.status
            self.status = doc
            if doc.status != old:
                self._update("phase", {"status": doc.status})
            if self.signed_run is None and doc.run is not None:
                self.signed_run = doc.run
            ex = doc.execution
            if isinstance(ex, dict):
                self._refusals(ex)
                self._amendments(ex)

    def _refusals(self, ex: dict[str, Any]) -> None:
        by = ex.get("refused_from")
        if not isinstance(by, dict):
            return
        for robot, reasons in by.items():
            if not isinstance(reasons, dict):
                continue
            seen = self.refused_seen.setdefault(str(robot), {})
            for why, n in reasons.items():
                # repeats around a revision are an honest robot's: counted, not alerted
                if why in IMPOSSIBLE and isinstance(n, int) and n > seen.get(why, 0):
                    self.alert("refused", f"the broker refused {n - seen.get(why, 0)} "
                               f"event(s) of {robot}: {why}", "warning", str(why))
                    seen[why] = n
        for robot, oos in (ex.get("out_of_service") or {}).items():
            key = f"oos {robot}"
            if key not in self.amend_seen:
                self.amend_seen.add(key)
                why = oos.get("why", "impossible events") if isinstance(oos, dict) else ""
                self.alert("out_of_service", f"robot {robot} is out of service ({why})",
                           "error", f"out of service {robot}")

    def _amendments(self, ex: dict[str, Any]) -> None:
        for a in ex.get("amendments") or []:
            if not isinstance(a, dict) or str(a.get("request")) in self.amend_seen:
                continue
            self.amend_seen.add(str(a.get("request")))
            if a.get("ok"):
                self.alert("amend", f"amendment {a.get('request')} taken: "
                           f"{len(a.get('added') or [])} actions added, "
                           f"{len(a.get('cancelled') or [])} cancelled", "info",
                           f"amend {a.get('request')}")
            else:
                self.alert("amend", f"amendment {a.get('request')} refused: {a.get('error')}",
                           "error", f"amend {a.get('request')}")
