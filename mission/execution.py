"""The execution state of a plan: which action is waiting, running or done, from the robots'
events, with no network and no clock (the broker and every robot hold one, ``--execute``).

A plan in force assigns every action to one robot, in an order per robot. Events
(``started``, ``finished``, ``failed``, at a mission time) come from the robots; an event is
taken only from the robot the plan in force gives the action to, and only when it moves the
action forward (waiting -> running -> done; ``failed``: running -> waiting, to be done again).
Anything else (another robot's action, an unknown action, a repeat, a time that is not a
finite number >= 0) is refused with a reason and counted: nothing received is trusted, and a
done action is never done again. An event must also make sense (a signed event only says who
sent it, not that it is true: a robot's stolen key, or a buggy driver): ``started`` only once
every predecessor is reported finished, not before their finish, and while the robot runs
nothing else; ``finished`` only after ``started``, and
not sooner than the action's duration allows (:class:`Tolerance`); no event later than the
receiver's mission clock (``now``, when it is given) allows. The refusals that an honest
robot never causes (:data:`IMPOSSIBLE`) are counted per robot too (``refused_from``): the
broker puts a robot that keeps sending them out of service. A new revision of the plan
(:meth:`Execution.revise`) keeps what it keeps on the same robot and starts over the actions
it gives to another.

:meth:`Execution.as_executed` is the plan as it went up to a mission time: the input of a
repair (``mission.replan.remaining_mission`` keeps what is done or running there).
:func:`executed_plan` is the plan as it went over the whole mission, once it is over: its
figures (makespan, cost, lower bound) are the execution's, not a revision's plan.
:meth:`Execution.room_for` tells a robot whether a place it claims has room (the locations'
capacities, :func:`capacities`, as the events say they are taken and given back).
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field
from typing import Any

from .bounds import lower_bound
from .plan import FrontPoint, Plan, ScheduledAction
from .problem import Problem
from .replan import retotal

WAITING, RUNNING, DONE = "waiting", "running", "done"
EVENTS = ("started", "finished", "failed")
#: more events than this for one plan is not an execution, it is a flood
MAX_EVENTS = 100_000
#: the reasons of refusal that an honest robot's own events never give (lost messages
#: aside): an event that cannot be true. Repeats, another robot's action and actions no
#: longer planned are not among them (an honest robot sends those around a revision).
IMPOSSIBLE = frozenset({
    "unknown event", "bad time", "not started", "too soon", "predecessors not done",
    "robot busy", "before its predecessors", "in the future"})
#: the refusal of an event that waits on an action whose own event was refused (a lost
#: ``finished`` of one robot refuses the next robot's ``started``, which refuses its
#: ``finished``, which refuses its next ``started``...): one fault, counted once, at its root
AFTER_REFUSAL = "after a refused event"
_CASCADE = frozenset({"not started", "predecessors not done", "before its predecessors",
                      "robot busy"})


#: mission seconds of rounding between an event's two times (a robot's start and finish
#: come from its own clock: no other slack between them)
ROUND_S = 1e-3


@dataclass(frozen=True)
class Tolerance:
    """How far an event's times may stray from what the plan and the clocks allow.

    ``early``: the fraction of its duration by which an action may finish sooner than its
    start plus that duration (a real driver is not exact; the simulation is, up to ``slow``
    faults); a start and a finish come from the same robot's clock, so nothing else is
    allowed between them (:data:`ROUND_S`). ``clock_s``: mission seconds by which two
    processes' mission clocks may differ (an event later than the receiver's clock, a start
    before another robot's finish). ``wait_s``: mission seconds an event that only a message
    still on its way can make fit waits for it (``mission.arrivals``). A driver's own
    tolerance, once drivers report events, goes in :attr:`Execution.drivers` (robot id ->
    its Tolerance)."""

    early: float = 0.1
    clock_s: float = 0.5
    wait_s: float = 2.0

    @classmethod
    def for_speedup(cls, speedup: float, skew_wall_s: float = 0.05,
                    wait_wall_s: float = 2.0, early: float = 0.1) -> Tolerance:
        """The default tolerance on a mission clock running ``speedup`` times wall time:
        ``skew_wall_s`` wall seconds between two processes' clocks (one host: the same
        clock; hosts: NTP), ``wait_wall_s`` wall seconds of waiting for a message on its
        way (a wall second is ``speedup`` mission seconds); ``early``: as the class says
        (the run's ``--early``: drivers whose actions may end sooner than planned)."""
        return cls(early=early, clock_s=max(0.5, skew_wall_s * speedup),
                   wait_s=max(2.0, wait_wall_s * speedup))


def _time(t: Any) -> bool:
    """A mission time as an event may carry it: a finite number >= 0."""
    return isinstance(t, (int, float)) and not isinstance(t, bool) and math.isfinite(t) \
        and t >= 0


def precedence(problem: Problem) -> dict[str, set[str]]:
    """Action id -> the ids of its predecessors (the mission's precedence pairs)."""
    out: dict[str, set[str]] = {}
    for a in range(problem.n_actions):
        for b in problem.succs(a):
            out.setdefault(problem.action_ids[int(b)], set()).add(problem.action_ids[a])
    return out


@dataclass(frozen=True)
class Capacities:
    """The locations' capacities as the execution checks them (:func:`capacities`): at
    most ``cap`` units per location, ``init`` held at the start, each action's claims (taken
    at its start) and releases (given back at its finish) by action id, and per location the
    actions that claim or release there."""

    cap: dict[str, int] = field(default_factory=dict)
    init: dict[str, int] = field(default_factory=dict)
    claims: dict[str, dict[str, int]] = field(default_factory=dict)
    releases: dict[str, dict[str, int]] = field(default_factory=dict)
    users: dict[str, list[str]] = field(default_factory=dict)


def capacities(problem: Problem) -> Capacities:
    """The capacities of ``problem``'s locations, by name and action id."""
    names = problem.res_names
    init = problem.res_init if problem.res_init.size else [0] * len(names)

    def csr(ptr: Any, res: Any, amt: Any) -> dict[str, dict[str, int]]:
        out: dict[str, dict[str, int]] = {}
        for a, aid in enumerate(problem.action_ids):
            for k in range(int(ptr[a]), int(ptr[a + 1])):
                per = out.setdefault(aid, {})
                per[names[int(res[k])]] = per.get(names[int(res[k])], 0) + int(amt[k])
        return out

    claims = csr(problem.claim_ptr, problem.claim_res, problem.claim_amt)
    releases = csr(problem.release_ptr, problem.release_res, problem.release_amt)
    users: dict[str, list[str]] = {}
    for per in (claims, releases):
        for a, places in per.items():
            for place in places:
                users.setdefault(place, []).append(a)
    return Capacities({n: int(problem.res_cap[i]) for i, n in enumerate(names)},
                      {n: int(init[i]) for i, n in enumerate(names)}, claims, releases,
                      {p: sorted(set(us)) for p, us in users.items()})


@dataclass
class ActionState:
    """One action of the plan in force, as executed so far."""

    action: str
    robot: str
    planned_start: float
    planned_finish: float
    status: str = WAITING
    start: float | None = None
    finish: float | None = None
    #: times started, and times it failed
    attempts: int = 0
    failures: int = 0
    #: finished events taken (1 at most: a repeat is refused)
    finished: int = 0
    #: the action's duration when it was given to this robot (the bound of ``too soon``;
    #: the planned times of a kept action change with each revision, this does not)
    duration: float = -1.0

    def __post_init__(self) -> None:
        if self.duration < 0:
            self.duration = self.planned_duration

    @property
    def planned_duration(self) -> float:
        return max(self.planned_finish - self.planned_start, 0.0)

    def as_dict(self) -> dict[str, Any]:
        return {"action": self.action, "robot": self.robot, "status": self.status,
                "start_s": self.start, "finish_s": self.finish, "attempts": self.attempts,
                "failures": self.failures, "planned_start_s": self.planned_start,
                "planned_finish_s": self.planned_finish}


@dataclass
class Execution:
    """The execution state of the plan in force (see the module's docstring)."""

    plan: Plan
    preds: dict[str, set[str]]
    actions: dict[str, ActionState] = field(default_factory=dict)
    #: robot id -> its actions in the plan's order
    queues: dict[str, list[str]] = field(default_factory=dict)
    #: actions of an earlier revision that the plan in force no longer has
    dropped: dict[str, ActionState] = field(default_factory=dict)
    #: refused events by reason
    refused: Counter[str] = field(default_factory=Counter)
    #: every event taken: {"robot", "event", "action", "t_s", "revision"}
    events: list[dict[str, Any]] = field(default_factory=list)
    tolerance: Tolerance = field(default_factory=Tolerance)
    #: robot id -> its driver's own tolerance (none yet: every robot is simulated)
    drivers: dict[str, Tolerance] = field(default_factory=dict)
    #: robot -> its refusals by reason (the refused events it sent, as far as it names it)
    refused_from: dict[str, Counter[str]] = field(default_factory=dict)
    #: actions an event of which was refused as impossible (see :data:`AFTER_REFUSAL`)
    refused_actions: set[str] = field(default_factory=set)
    #: actions whose ``started`` was refused as impossible: only then is their ``finished``
    #: refused as ``not started`` a consequence (a made-up finish repeated is not)
    refused_starts: set[str] = field(default_factory=set)

    def __post_init__(self) -> None:
        self._assign(self.plan, keep={})

    @property
    def revision(self) -> int:
        return self.plan.revision or 0

    def _assign(self, plan: Plan, keep: dict[str, ActionState]) -> None:
        self.plan = plan
        self.actions, self.queues = {}, {}
        for rid, entries in plan.schedules.items():
            self.queues[rid] = [e.action for e in entries]
            for e in entries:
                old = keep.get(e.action)
                if old is not None and (old.robot == rid or old.status == DONE):
                    old.robot, old.planned_start, old.planned_finish = \
                        rid, e.start_s, e.finish_s
                    self.actions[e.action] = old
                else:
                    self.actions[e.action] = ActionState(e.action, rid, e.start_s, e.finish_s)

    def revise(self, plan: Plan) -> None:
        """A new revision: what it keeps on the same robot keeps its state; an action given
        to another robot starts over; an action no longer planned is ``dropped``. A dropped
        action planned again keeps its state only if it was done: one dropped while it ran
        was stopped by its robot (or its robot was lost), so it starts over."""
        old = {**{a: s for a, s in self.dropped.items() if s.status == DONE}, **self.actions}
        self._assign(plan, old)
        self.dropped = {a: s for a, s in {**self.dropped, **old}.items()
                        if a not in self.actions}

    # ------------------------------------------------------------------ events

    def apply(self, robot: str, event: str, action: str, t: float,
              now: float | None = None) -> str | None:
        """Take one event; None when taken, else why it was refused (and counted).
        ``now``: the receiver's mission time (an event later than it is refused)."""
        why = self.check(robot, event, action, t, now)
        if why is not None:
            self.count(robot, why, action, event)
            return why
        self.take(robot, event, action, t)
        return None

    def count(self, robot: str, why: str, action: str | None = None,
              event: str | None = None) -> None:
        """One refusal of an ``event`` naming ``robot``, for ``why``; with the ``action`` it
        names, an impossible refusal that only follows one already counted (what it waits
        on had an event refused) is counted as :data:`AFTER_REFUSAL` instead."""
        if action is not None and why in _CASCADE and self._after_refusal(action, why):
            why = AFTER_REFUSAL
        self.refused[why] += 1
        self.refused_from.setdefault(robot, Counter())[why] += 1
        if action is not None and (why in IMPOSSIBLE or why == AFTER_REFUSAL):
            self.refused_actions.add(action)
            if event == "started":
                self.refused_starts.add(action)

    def _after_refusal(self, action: str, why: str) -> bool:
        """Whether what ``action``'s refused event waits on had an event refused: its own
        start (``not started``: its ``started`` refused), a predecessor not done, or its robot's
        running action."""
        st = self.actions.get(action)
        if st is None:
            return False
        if why == "not started":
            return action in self.refused_starts
        if why == "robot busy":
            return any(self.actions[a].status == RUNNING and a in self.refused_actions
                       for a in self.queues.get(st.robot, ()))
        return any(p in self.refused_actions for p in self.preds.get(action, ())
                   if p in self.actions and self.actions[p].status != DONE)

    def take(self, robot: str, event: str, action: str, t: float) -> None:
        """Take an event :meth:`check` has just passed, without checking it again."""
        st = self.actions[action]
        if event == "started":
            if st.status == RUNNING:  # a new attempt: the failure was lost (``check``)
                st.failures += 1
            st.status, st.start, st.finish = RUNNING, t, None
            st.attempts += 1
        elif event == "finished":
            st.status, st.finish, st.finished = DONE, t, st.finished + 1
        else:
            st.status, st.failures = WAITING, st.failures + 1
        if len(self.events) < MAX_EVENTS:
            self.events.append({"robot": robot, "event": event, "action": action,
                                "t_s": round(t, 3), "revision": self.revision})

    def settle(self, robot: str, action: str, start: float | None, finish: float) -> bool:
        """An action done as the broker's own execution state says (its signed reply: an
        event this robot missed), taken without the checks of an event; only forward, only
        on the robot the plan gives it to, at finite times. Whether it moved."""
        st = self.actions.get(action)
        if st is None or st.robot != robot or st.status == DONE or not _time(finish):
            return False
        begin = start if start is not None and _time(start) and start <= finish else finish
        if st.status != RUNNING:
            st.start, st.attempts = begin, st.attempts + 1
        st.status, st.finish, st.finished = DONE, finish, st.finished + 1
        return True

    def impossible(self, robot: str) -> int:
        """How many events naming ``robot`` were refused as impossible (:data:`IMPOSSIBLE`)."""
        got = self.refused_from.get(robot)
        return 0 if got is None else sum(n for why, n in got.items() if why in IMPOSSIBLE)

    def tolerance_of(self, robot: str) -> Tolerance:
        return self.drivers.get(robot, self.tolerance)

    def earliest_finish(self, action: str) -> float:
        """The soonest ``action``, running, may be reported finished (its start plus its
        duration, less the tolerance): ``finished`` sooner is refused (``too soon``)."""
        st = self.actions[action]
        tol = self.tolerance_of(st.robot)
        return (st.start or 0.0) + st.duration * (1.0 - tol.early) - ROUND_S

    def check(self, robot: str, event: str, action: str, t: float,
              now: float | None = None) -> str | None:
        """Why the event would be refused now, or None (nothing counted, nothing moved)."""
        if event not in EVENTS:
            return "unknown event"
        if not _time(t):
            return "bad time"
        st = self.actions.get(action)
        if st is None:
            return "not in the plan in force"
        if st.robot != robot:
            return "not its action"
        if st.status == DONE:
            return "already done"
        if event == "started" and st.status == RUNNING:
            tol = self.tolerance_of(robot)
            if st.start is None or t <= st.start + tol.clock_s:
                return "repeat"
            # a later start of a running action: a new attempt, whose robot's ``failed``
            # was lost on its way (else the action's times would span both attempts)
            if now is not None and t > now + tol.clock_s:
                return "in the future"
            if any(self.actions[a].status == RUNNING and a != action
                   for a in self.queues.get(robot, ())):
                return "robot busy"
            return None
        if event == "failed" and st.status != RUNNING:
            return "not running"
        if len(self.events) >= MAX_EVENTS:
            return "too many events"
        return self._sense(st, event, t, now)

    def _sense(self, st: ActionState, event: str, t: float, now: float | None) -> str | None:
        """Whether an event that moves ``st`` forward can be true (see the module's
        docstring); None when it can."""
        tol = self.tolerance_of(st.robot)
        if now is not None and t > now + tol.clock_s:
            return "in the future"
        if event == "finished":
            if st.status != RUNNING:
                return "not started"
            if t < self.earliest_finish(st.action):
                return "too soon"
            return None
        if event == "failed":
            return "bad time" if st.start is not None and t < st.start - ROUND_S else None
        preds = [self.actions[p] for p in self.preds.get(st.action, ()) if p in self.actions]
        if any(p.status != DONE for p in preds):
            return "predecessors not done"
        if any(p.finish is not None and t < p.finish - tol.clock_s for p in preds):
            return "before its predecessors"
        if any(self.actions[a].status == RUNNING for a in self.queues.get(st.robot, ())):
            return "robot busy"
        return None

    # ------------------------------------------------------------------ questions

    def next_for(self, robot: str) -> str | None:
        """The robot's first action of the plan in force that is not done."""
        for a in self.queues.get(robot, []):
            if self.actions[a].status != DONE:
                return a
        return None

    def ready(self, action: str) -> bool:
        """Every predecessor of ``action`` that the plan in force has is done."""
        return all(self.actions[p].status == DONE for p in self.preds.get(action, ())
                   if p in self.actions)

    def room_for(self, action: str, caps: Capacities) -> bool:
        """Whether ``action`` may start as far as the locations' capacities go: at every
        location it claims, every other robot's action of the plan in force planned to
        claim there before it (an earlier planned start) has started, and the units held
        (at the start, plus the claims of the actions started, less the releases of the
        actions done) leave room for its claim. Claims are so taken in the plan's order,
        which the plan showed to fit: no place is overfilled, and no wait is on an action
        planned at the same time or later (none deadlocks)."""
        claims = caps.claims.get(action)
        if not claims:
            return True
        me = self.actions[action]
        for place, units in claims.items():
            held = caps.init.get(place, 0)
            for a in caps.users.get(place, ()):
                st = self.actions.get(a)
                if st is None or a == action:
                    continue
                claim = caps.claims.get(a, {}).get(place, 0)
                if st.status == WAITING:
                    if claim and st.robot != me.robot and st.planned_start < me.planned_start:
                        return False
                    continue
                held += claim
                if st.status == DONE:
                    held -= caps.releases.get(a, {}).get(place, 0)
            if place in caps.cap and held + units > caps.cap[place]:
                return False
        return True

    def complete(self) -> bool:
        return all(s.status == DONE for s in self.actions.values())

    def counts(self, robot: str) -> dict[str, int]:
        c = Counter(self.actions[a].status for a in self.queues.get(robot, []))
        return {WAITING: c[WAITING], RUNNING: c[RUNNING], DONE: c[DONE]}

    def running(self, robot: str) -> str | None:
        return next((a for a in self.queues.get(robot, [])
                     if self.actions[a].status == RUNNING), None)

    def expected_finish(self, action: str, now: float) -> float:
        """When ``action`` should end: done, its finish; running, its start plus its
        planned duration (not before ``now``); waiting, ``now`` plus its duration."""
        st = self.actions[action]
        if st.status == DONE and st.finish is not None:
            return st.finish
        if st.status == RUNNING and st.start is not None:
            return max(st.start + st.planned_duration, now)
        return now + st.planned_duration

    def projected_end(self, now: float) -> float:
        """The plan's end as the execution projects it at ``now``: every robot's remaining
        actions one after another, none before its predecessors' projected finish (the
        planned durations; travel as planned)."""
        done: dict[str, float] = {}
        free = {r: now for r in self.queues}
        pending = {r: [a for a in q if self.actions[a].status != DONE]
                   for r, q in self.queues.items()}
        for a, st in self.actions.items():
            if st.status == DONE:
                done[a] = st.finish if st.finish is not None else now
        moved = True
        while moved:
            moved = False
            for r, q in pending.items():
                while q and all(p in done for p in self.preds.get(q[0], ())
                                if p in self.actions):
                    a = q.pop(0)
                    st = self.actions[a]
                    release = max([done[p] for p in self.preds.get(a, ()) if p in done],
                                  default=0.0)
                    if st.status == RUNNING and st.start is not None:
                        end = max(st.start + st.planned_duration, now)
                    else:
                        e = self._entry(a)
                        end = max(free[r] + e.travel_s, release) + st.planned_duration
                    done[a] = free[r] = end
                    moved = True
        if any(pending.values()):
            return math.inf
        return max([now, *done.values()])

    def _entry(self, action: str) -> ScheduledAction:
        st = self.actions[action]
        return next(e for e in self.plan.schedules[st.robot] if e.action == action)

    # ------------------------------------------------------------------ the plan as it went

    def history(self) -> set[str]:
        """The actions done that the plan in force no longer has (an earlier revision gave
        their branch up): a replan must know them (``mission.replan.Split.history``)."""
        return {a for a, s in self.dropped.items() if s.status == DONE}

    def as_executed(self, at_s: float) -> Plan:
        """The plan in force with the times as they went up to ``at_s``: done actions at
        their times (before ``at_s``), running ones from their start to their expected end
        (after ``at_s``), the rest after ``at_s`` (``remaining_mission`` plans them again)."""
        schedules: dict[str, list[ScheduledAction]] = {}
        for rid, entries in self.plan.schedules.items():
            out = []
            for e in entries:
                st = self.actions[e.action]
                dur = st.planned_duration
                if st.status == DONE:
                    f = min(st.finish if st.finish is not None else at_s, at_s)
                    s = min(st.start if st.start is not None else f, f)
                elif st.status == RUNNING:
                    s = min(st.start if st.start is not None else at_s, at_s)
                    f = max(s + dur, at_s + 1e-3)
                else:
                    s = at_s + 1.0
                    f = s + dur
                out.append(e.model_copy(update={"start_s": s, "finish_s": f}))
            out.sort(key=lambda x: x.start_s)
            schedules[rid] = out
        return self.plan.model_copy(update={"schedules": schedules})

    def report(self) -> dict[str, Any]:
        """The plan as executed: per robot its actions with their times and attempts, every
        action's state, what was not done and what an earlier revision dropped."""
        executed = {r: [self.actions[a].as_dict() for a in q]
                    for r, q in self.queues.items()}
        not_done = sorted(a for a, s in self.actions.items() if s.status != DONE)
        ends = [s.finish for s in self.actions.values() if s.finish is not None]
        return {
            "revision": self.revision,
            "complete": not not_done,
            "completion_s": round(max(ends), 3) if ends and not not_done else None,
            "executed": executed,
            "not_done": not_done,
            "done_more_than_once": sorted(a for a, s in self.actions.items() if s.finished > 1),
            "dropped": {a: s.as_dict() for a, s in sorted(self.dropped.items())},
            "failures": sum(s.failures for s in self.actions.values()),
            "refused": dict(self.refused),
            "events": len(self.events),
        }


def executed_plan(problem: Problem, state: Execution) -> Plan:
    """The plan as executed over the whole mission (at its end): every robot's actions that
    were done, at the times they ran (``start_s`` of the attempt that finished, ``finish_s``),
    in the order they ran; travel and cost true to that order (``mission.replan.retotal``),
    so ``makespan_s`` is the last finish (plus a robot's way back to its end place, when it
    has one), ``cost_kj`` the whole mission's, and the lower bound and gap in ``stats`` those
    of every action done, over the whole mission from time 0. Actions not done are not in
    it (the report lists them); the planned figures are the plan in force's."""
    plan = state.plan
    schedules: dict[str, list[ScheduledAction]] = {}
    for rid, entries in plan.schedules.items():
        out = []
        for e in entries:
            st = state.actions[e.action]
            if st.status != DONE or st.finish is None:
                continue
            start = st.start if st.start is not None and st.start <= st.finish else st.finish
            out.append(e.model_copy(update={"start_s": start, "finish_s": st.finish}))
        out.sort(key=lambda x: (x.start_s, x.finish_s))
        schedules[rid] = out
    done = sorted(e.action for es in schedules.values() for e in es)
    executed = retotal(problem, plan.model_copy(deep=True, update={
        "schedules": schedules, "actions": done}))
    lb = lower_bound(problem, [problem.action_index[a] for a in done
                               if a in problem.action_index])
    stats = executed.stats.model_copy(update={
        "lower_bound_s": round(lb.value, 3), "gap": round(lb.gap(executed.makespan_s), 4)})
    return executed.model_copy(update={
        "stats": stats, "pareto_front": [FrontPoint(makespan_s=executed.makespan_s,
                                                    cost_kj=executed.cost_kj)]})


def planned_figures(plan: Plan) -> dict[str, Any]:
    """A plan's own figures (what the plan in force planned, for the report beside the
    executed ones)."""
    return {"revision": plan.revision or 0, "makespan_s": round(plan.makespan_s, 3),
            "cost_kj": round(plan.cost_kj, 3), "lower_bound_s": plan.stats.lower_bound_s}
