"""The broker's side of an execution (``--execute``), shared by ``execution`` (the loop)
and ``repair`` (new revisions): the state kept, the ``exec`` control, the events taken in."""

from __future__ import annotations

import json
import logging
import time
from collections import Counter
from dataclasses import dataclass, field
from typing import Any

from mission.arrivals import WAITS, Arrivals, Refusal
from mission.clock import MissionClock
from mission.execution import Execution

from .records import take_records
from .state import BrokerState

log = logging.getLogger("mrplan.broker")

#: after a revision, no delay repair for this many wall seconds
DELAY_QUIET_S = 2.0
#: a robot that sent this many impossible events (``mission.execution.IMPOSSIBLE``: a
#: ``finished`` never started, sooner than its duration, a ``started`` before its
#: predecessors...) is put out of service: lost for the execution, and a revision follows
OUT_OF_SERVICE_AFTER = 3
#: the robots' records are asked at most this often (wall seconds) to heal lost events
HEAL_EVERY_S = 1.0
#: while the events inbox is stale (shed in a flood: ``Inbox.stale``), the robots' records
#: are fetched this often whether or not an event is overdue, so that the state the broker
#: judges delays by and serves to the robots (``execution``) misses nothing for long
HEAL_STALE_S = 0.25


@dataclass
class History:
    """What happened to the plan while it was carried out (the report's and the status's
    records)."""

    revisions: list[dict[str, Any]] = field(default_factory=list)
    abandoned: list[dict[str, Any]] = field(default_factory=list)
    #: operators' amendments: {"request", "from", "ok", "error" | "added", "cancelled"}
    amendments: list[dict[str, Any]] = field(default_factory=list)
    #: this broker restarted mid-execution: what it took back (``restore.resume_execution``)
    restarts: list[dict[str, Any]] = field(default_factory=list)


@dataclass
class RepairWatch:
    """The repairs while executing (``repair``): what they handled, how they fare."""

    #: robots lost or back already handled by a revision
    handled_lost: set[str] = field(default_factory=set)
    #: the last revision made (monotonic)
    last_revision: float = 0.0
    #: repairs failed in a row, and the wall time (monotonic) of the first of them
    failed: int = 0
    failing_since: float = 0.0
    #: the last revision that went in force (monotonic; a failed repair is not one)
    last_in_force: float = field(default_factory=time.monotonic)
    #: a repair is under way (the status says so: a robot that was out of touch waits for
    #: its revision before it starts or ends anything, ``agents.robot.execute``)
    under_way: bool = False


@dataclass
class Supervision:
    """The broker's side of the execution."""

    state: Execution
    speedup: float
    #: wall time of the mission clock's origin (the plan's ``started_at``)
    t0: float
    #: the plan of revision 0, as planned (the fault-free figures)
    planned_makespan: float
    #: robot -> the last plan revision it acknowledged
    acks: dict[str, int] = field(default_factory=dict)
    last_taken: float = field(default_factory=time.monotonic)
    over: bool = False
    report: dict[str, Any] | None = None
    #: robots put out of service for impossible events: robot -> {"at_s", "refused"}
    out_of_service: dict[str, dict[str, Any]] = field(default_factory=dict)
    #: since when nobody of the mission is alive with work left (monotonic), or None
    nobody_since: float | None = None
    #: since when the plan in force is done while a robot out of it could still do a task
    #: it left out as impossible (monotonic), or None (``execution.awaited``)
    awaiting_since: float | None = None
    history: History = field(default_factory=lambda: History())
    repairs: RepairWatch = field(default_factory=lambda: RepairWatch())

    def __post_init__(self) -> None:
        #: events on their way (an event that a message still in flight may clear waits;
        #: one that waited in vain is refused only after the robots' records were asked)
        self.arrivals = Arrivals(self.state, heals=True)
        #: when the robots' records were last asked (monotonic)
        self.last_heal = 0.0

    @property
    def clock(self) -> MissionClock:
        return MissionClock(self.t0, self.speedup)

    def now(self) -> float:
        return self.clock.now()

    def summary(self) -> dict[str, Any]:
        """The status object's ``execution``: per robot done / running / waiting."""
        st = self.state
        return {"revision": st.revision, "mission_t_s": round(self.now(), 3),
                "speedup": self.speedup, "t0": self.t0, "over": self.over,
                "robots": {r: {**st.counts(r), "current": st.running(r)}
                           for r in st.queues},
                "revisions": len(self.history.revisions), "repairing": self.repairs.under_way,
                "refused": dict(st.refused),
                "refused_from": {r: dict(c) for r, c in st.refused_from.items()},
                "out_of_service": dict(self.out_of_service),
                "amendments": list(self.history.amendments), "restarts": list(self.history.restarts)}

    def answer(self) -> dict[str, Any]:
        """The ``execution`` queryable: the report once over, else every action's state
        and every revision's record (cause, times, who planned it: a console started late
        gets them)."""
        if self.report is not None:
            return self.report
        return {**self.summary(), "revision_records": list(self.history.revisions),
                "actions": {a: s.as_dict() for a, s in self.state.actions.items()}}


def open_events(b: BrokerState) -> None:
    """The events inbox and the ``execution`` queryable, opened with the session (a robot
    may report its first action at once after consensus)."""
    node = b.net
    b.session.exec_box = node.inbox(node.keys.events("*"), ("event",), size=4096)
    b.session.amend_box = node.inbox(node.keys.amend, ("amend",), size=16, filtered=False)
    node.queryable(node.keys.execution, lambda: _answer(b), kind="execution")


def _answer(b: BrokerState) -> bytes | None:
    sup = b.execution
    if sup is None:
        return None
    with b.lock:
        return json.dumps(sup.answer(), indent=1).encode()


def take_events(b: BrokerState) -> None:
    """Every event in the inbox into the state (refusals counted there, by reason and by
    robot); a robot that keeps sending impossible events is put out of service."""
    sup = b.execution
    assert sup is not None
    states = _records_if_overdue(b, sup)  # outside the lock: a query of up to a second
    with b.lock:
        taken = len(sup.state.events)
        if states is not None:
            _heal(b, sup, states)
        for m in b.exec_box.drain():
            if m.sender not in b.robots:
                sup.state.refused["not a robot of the mission"] += 1
                continue
            if m.event == "ack":
                sup.acks[m.sender] = max(sup.acks.get(m.sender, -1), m.plan_revision)
                continue
            if m.sender in sup.out_of_service:
                sup.state.refused["out of service"] += 1
                continue
            why = sup.arrivals.receive_msg(m, sup.now())
            if why is None and m.event == "failed":
                log.warning("%s failed on %s at %.1f s: it does it again", m.action,
                            m.sender, m.mission_t)
            elif why is not None and why != WAITS:
                _refused(b, sup, Refusal(m.sender, m.event, m.action, m.mission_t, why))
        for r in sup.arrivals.expire(sup.now()):
            _refused(b, sup, r)
        if len(sup.state.events) != taken:
            sup.last_taken = time.monotonic()


def poll_events(b: BrokerState) -> None:
    """One look at the inboxes, then every execution event into the state."""
    from .receive import poll

    poll(b)
    take_events(b)


def _records_if_overdue(b: BrokerState, sup: Supervision) -> list[Any] | None:
    """The robots' own signed records (their ``state``), when an event waited in vain: the
    message it waits for may be lost (at most every HEAL_EVERY_S), or while the events inbox
    is stale (at most every HEAL_STALE_S)."""
    since = time.monotonic() - sup.last_heal
    if b.exec_box is not None and b.exec_box.stale():
        if since < HEAL_STALE_S:
            return None
    elif not sup.arrivals.overdue(sup.now()) or since < HEAL_EVERY_S:
        return None
    from .receive import ask_states

    sup.last_heal = time.monotonic()
    return [s for s in ask_states(b) if s.sender not in sup.out_of_service]


def heal_now(b: BrokerState, sup: Supervision) -> None:
    """The robots' own records into the state now: before a repair takes its snapshot (a
    ``started`` or ``finished`` lost on its way would let the revision give away an action
    its robot runs or did, and both robots would do it)."""
    from .receive import ask_states

    states = [s for s in ask_states(b) if s.sender not in sup.out_of_service]
    sup.last_heal = time.monotonic()
    with b.lock:
        _heal(b, sup, states)


def _heal(b: BrokerState, sup: Supervision, states: list[Any]) -> None:
    """What the robots' records say they did, into the state (each record checked as an
    event is, in the order they ran: ``records.take_records``), before a waiting event is
    refused."""
    now = sup.now()
    st = sup.state
    # a record refused is not an event the robot sent: nothing counted against it
    refused, by = Counter(st.refused), {r: Counter(c) for r, c in st.refused_from.items()}
    asked = [r for r in b.robots if r not in sup.out_of_service]
    moved = take_records(st, states, asked)
    st.refused, st.refused_from = refused, by
    sup.arrivals.healed(now, complete=set(asked) <= {s.sender for s in states})
    if moved:
        log.warning("events lost on their way: %d actions taken from the robots' records",
                    moved)


def _refused(b: BrokerState, sup: Supervision, r: Refusal) -> None:
    log.warning("event refused: %s %s %s at %.1f s: %s", r.robot, r.event, r.action, r.t,
                r.why)
    if r.robot not in sup.out_of_service and \
            sup.state.impossible(r.robot) >= OUT_OF_SERVICE_AFTER:
        out_of_service(b, sup, r.robot)


def out_of_service(b: BrokerState, sup: Supervision, robot: str,
                   why: str = "impossible events") -> None:
    """``robot`` sent impossible events (a stolen key, a broken driver), or an operator
    took it out (``why``): it is lost for the execution (its token present or not), and
    ``repair_cause`` makes the revision that gives its work to the others."""
    refused = dict(sup.state.refused_from.get(robot, {}))
    sup.out_of_service[robot] = {"at_s": round(sup.now(), 3), "refused": refused, "why": why}
    b.team.lost.add(robot)
    b.team.events.append({"robot": robot, "event": "lost", "t_s": b.t(), "wall": time.time(),
                          "phase": b.phase.value, "why": "out of service"})
    log.error("robot %s is out of service (%s): %d impossible events (%s)", robot, why,
              sup.state.impossible(robot), refused)
