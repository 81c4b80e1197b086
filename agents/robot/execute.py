"""A robot carrying out its schedule on the mission clock (``mrplan robot --execute``).

After consensus the robot executes the plan in force through its driver
(``agents.robot.driver``: ``--driver sim``, the simulation, or ``zenoh``, a controller
process): it has the driver drive to its next action's place, waits until every predecessor
of the action has been *reported* finished (the others' ``events/<robot_id>``, never the
plan's times) and, for an action that claims units of a place's capacity, until there is
room there as the others' events tell (:meth:`mission.execution.Execution.room_for`: claims
in the plan's order), then has the driver do the action, and publishes ``started``,
``finished`` or ``failed`` at the mission times the driver's events say (the actual
durations are the driver's; ``agents.robot.driving``: a driver that stops answering). The mission clock is
the plan's ``started_at`` (the broker's wall clock at consensus) times the broker's speed-up
(``plan.execution.speedup``). A new revision of the plan (``plan``) is acknowledged
(``ack``) and replaces the one in force (:meth:`mission.execution.Execution.revise`); while the
broker makes one (``exec`` ``hold``) the robot finishes what it runs but starts nothing new
(but the actions the hold allows: the repair's frozen horizon), until ``go``. ``over``:
execution ended, the robot leaves.

Events received are checked by the execution model (only the robot the plan gives an action
to may report it; an action moves only forward) and counted when refused.
"""

from __future__ import annotations

import json
import logging
import time
from typing import TYPE_CHECKING, Any

from mission.arrivals import WAITS, Arrivals, Done, carried_fields
from mission.clock import MissionClock
from mission.execution import (
    DONE,
    RUNNING,
    Capacities,
    Execution,
    Tolerance,
    capacities,
    precedence,
)
from mission.plan import Plan
from mission.problem import Problem, compile_mission
from transport.faults import FaultPlan, parse_faults
from transport.messages import ActionRecord, EventMsg

from ..runtime import BROKER, amended_in, compile_amended
from .driver import Driver, DriverEvent
from .driving import (
    MAX_REFUSALS,
    Liveness,
    make_driver,
    robot_speed,
    start_xy,
    step_of,
    work_duration,
)
from .state import Doing, Drive, Hold, Joining, Room

if TYPE_CHECKING:
    from .main import Robot

log = logging.getLogger("mrplan.robot")

#: a hold that no ``go`` lifts ends by itself after this many wall seconds
HOLD_MAX_S = 15.0
#: decimals of the mission times an event (and a record of one) carries
TIME_PLACES = 4
#: waiting this long (wall) for a predecessor, the robot asks the broker's execution state
#: (an event may have been lost)
ASK_AFTER_S = 1.0
#: the same while this robot's events inbox is stale (shed in a flood: ``Inbox.stale``): the
#: others' ``finished`` may have been lost here, and the broker's state has them (it fetches
#: the robots' records meanwhile, ``supervision.HEAL_STALE_S``)
ASK_STALE_S = 0.25
#: out of touch: a step this long after the last (wall seconds: the process was frozen, or
#: starved), or no control from the broker this long (it sends ``go`` every second; its
#: messages may have been cut off): the robot checks in before it starts or ends an action
GAP_S = 1.0
SILENT_S = 3.0
#: how often (wall seconds) a robot out of touch asks the broker again
CHECK_EVERY_S = 0.5


def _t(t: float | None) -> float | None:
    return None if t is None else round(t, TIME_PLACES)


def amended_problem(r: Robot, data: dict[str, Any]) -> Problem | None:
    """The amended mission a revision carries (``execution.mission``, after ``mrplan
    amend``), compiled here (once per content); None when it carries none. A mission that
    does not compile is a MissionError, as a bad plan is."""
    mission = amended_in(data)
    if mission is None or r.mission is None:
        return None
    r.amended = compile_amended(mission, r.mission.source or r.mid,
                                r.mission.criteria_override, r.amended)
    return r.amended[1]


class Executor:
    """One robot's execution of the plan in force (see the module's docstring)."""

    def __init__(self, r: Robot) -> None:
        self.r = r
        self.rid = r.rid
        self.problem: Problem | None = None
        self.state: Execution | None = None
        #: others' events on their way into the state (``mission.arrivals``)
        self.arrivals: Arrivals | None = None
        self.faults: FaultPlan = FaultPlan()
        self.clock = MissionClock(time.time())
        self.revision = -1
        #: the broker's hold (``exec`` ``hold``) while it makes a revision
        self.hold = Hold()
        #: my action in progress: its id and its step (travel, wait, run); the rest of it
        self.cur: str | None = None
        self.step_name = ""
        self.doing = Doing()
        #: the driver (made with the first plan: it runs on its clock), and what it was asked
        self.driver: Driver | None = None
        self.live = Liveness(r)
        self.drive = Drive()
        self.over = False
        self.next_ask = 0.0
        self.room = Room()
        #: out of touch (:meth:`_out_of_touch`): the last step, the last control from the
        #: broker, whether I must check in, and when I may ask next (monotonic)
        self.last_step = self.heard_at = time.monotonic()
        self.unsure = False
        self.next_check = 0.0
        self.join = Joining()

    def now(self) -> float:
        return self.clock.now()

    def _capacities(self) -> Capacities:
        """The locations' capacities of the mission in force (amended, if a revision
        carried an amended mission)."""
        amended = self.r.amended
        problem = amended[1] if amended is not None else self._problem()
        if self.room.caps is None or self.room.caps[0] is not problem:
            self.room.caps = (problem, capacities(problem))
        return self.room.caps[1]

    def _problem(self) -> Problem:
        if self.problem is None:
            r = self.r
            if r.problem is not None:
                self.problem = r.problem
            else:  # benched at consensus: the mission of the broker's message
                assert r.mission is not None
                self.problem = compile_mission(r.mission.mission, r.mission.source or r.mid,
                                               r.mission.criteria_override)
            if r.mission is not None and r.mission.faults:
                self.faults = parse_faults(r.mission.faults, None)
        return self.problem

    # ------------------------------------------------------------------ one look

    def step(self) -> bool:
        """Everything due now; True once the broker said the execution is over."""
        now = time.monotonic()
        if now - self.last_step > GAP_S and not self.join.wait_repair:
            log.warning("%.1f s since my last step (frozen?): I check in with the broker "
                        "before I start or end anything", now - self.last_step)
            self.unsure = self.join.wait_repair = True
        self.last_step = now
        self._take_plan()
        if self.state is None:
            return self.over
        for m in self.r.events_box.drain():
            self._take_event(m)
        for late in self.arrivals.expire(self.now()) if self.arrivals is not None else []:
            log.debug("event refused: %s %s %s: %s", late.robot, late.event, late.action,
                      late.why)
        for c in self.r.exec_box.drain():
            self._take_control(c)
        if self.hold.since is not None and time.monotonic() - self.hold.since > HOLD_MAX_S:
            log.warning("held for %.0f s without a new revision: going on", HOLD_MAX_S)
            self.hold.since = None
        self._advance()
        return self.over

    def _take_plan(self) -> None:
        r = self.r
        plan = r.plan
        if plan is None or r.plan_revision == self.revision:
            return
        rev = r.plan_revision
        if self.state is None:
            self.clock = plan.clock()
            early = plan.execution.early_or() if plan.execution is not None else 0.1
            self.state = Execution(plan, precedence(self._problem()),
                                   tolerance=Tolerance.for_speedup(self.clock.speedup,
                                                                   early=early))
            self.driver = make_driver(r, self.clock, self.faults,
                                      robot_speed(self._problem(), self.rid))
            self.drive.where = start_xy(self._problem(), self.rid)
            self.arrivals = Arrivals(self.state)
            log.info("executing plan revision %d: %d actions for me, speed-up %g", rev,
                     len(self.state.queues.get(self.rid, [])), self.clock.speedup)
            # joining an execution under way (restarted, or benched and back): what is
            # done already comes from the broker before anything starts (_out_of_touch)
            self.join.joining = self.unsure = self.join.wait_repair = rev > 0
        else:
            self.state.revise(plan)
            self._take_preds(plan)
            mine = self.state.queues.get(self.rid, [])
            if self.cur is not None and self._stale_current(mine):
                log.warning("revision %d: %s is not my next action any more", rev, self.cur)
                self._cancel()
            log.info("revision %d in force: %d actions for me (%d done)", rev, len(mine),
                     self.state.counts(self.rid)[DONE])
        self.revision = rev
        self._publish("ack", "", self.now())
        self._tell_again()

    def _tell_again(self) -> None:
        """After a revision: what I did or run of my actions said again (an event lost while
        I was cut off would leave the others waiting; a repeat is refused, nothing more)."""
        assert self.state is not None
        for a in self.state.queues.get(self.rid, []):
            st = self.state.actions[a]
            if st.status in (RUNNING, DONE) and st.start is not None:
                self._publish("started", a, st.start, quiet=True)
            if st.status == DONE and st.finish is not None:
                self._publish("finished", a, st.finish, quiet=True, started=st.start)

    def _take_preds(self, plan: Plan) -> None:
        """A revision's precedence (``execution.preds``: an amendment may add actions this
        robot's mission does not have), for the actions of the plan only."""
        assert self.state is not None
        preds = plan.execution.preds if plan.execution is not None else None
        for a, ps in (preds or {}).items():
            if a in self.state.actions:
                self.state.preds[a] = {p for p in ps if p in self.state.actions}

    def _stale_current(self, mine: list[str]) -> bool:
        """After a revision: whether my action in progress is no longer mine to go on with
        (given to another robot, started over, or no longer my next one)."""
        assert self.state is not None and self.cur is not None
        if self.cur not in mine:
            return True
        if self.step_name == "run":
            return self.state.actions[self.cur].status != RUNNING
        return self.state.next_for(self.rid) != self.cur

    def _take_event(self, m: EventMsg) -> None:
        assert self.state is not None
        if m.event == "ack":
            return
        if m.sender == self.rid:  # not mine (the inbox takes only others'): my key is used
            self.state.count(m.sender, "sent in my name")
            log.error("an event in my name that I did not send (%s %s): refused", m.event,
                      m.action)
            return
        if m.sender not in self.state.queues:
            self.state.count(m.sender, "not a robot of the plan")
            return
        assert self.arrivals is not None
        why = self.arrivals.receive_msg(m, self.now())
        if why is not None and why != WAITS:
            log.debug("event refused: %s %s %s: %s", m.sender, m.event, m.action, why)

    def _take_control(self, c: Any) -> None:
        if c.sender != BROKER:
            self.r.ignored += 1
            return
        self.heard_at = time.monotonic()
        if c.command == "over":
            self.over = True
        elif c.command == "hold" and c.plan_revision >= self.revision:
            if c.plan_revision == self.revision:  # the broker may not have my ack yet
                self._publish("ack", "", self.now())
            if self.hold.since is None:
                log.info("hold: %s", c.reason or "a revision is being made")
            self.hold.since = time.monotonic()
            self.hold.allow = set(c.allow)
        elif c.command == "go" and c.plan_revision <= self.revision:
            if self.hold.since is not None:
                self.hold.released_at = self.now()
            self.hold.since = None
            self.hold.allow = set()

    # ------------------------------------------------------------------ the driver

    def _mission_problem(self) -> Problem:
        amended = self.r.amended
        return amended[1] if amended is not None else self._problem()

    def _drive(self, kind: str, a: str, start_at: float, expected: float) -> None:
        assert self.driver is not None
        problem = self._mission_problem()
        if kind == "work":
            expected = work_duration(problem, self.rid, a, expected)
        step = step_of(problem, self.rid, kind, a,  # type: ignore[arg-type]
                       expected, start_at, self.drive.where)
        self.drive.cmd = (self.driver.start(step, self.now()), kind)
        self.drive.where = step.target_xy or self.drive.where

    def _cancel(self) -> None:
        """My action in progress is not mine any more: the driver stops it."""
        if self.drive.cmd is not None and self.driver is not None:
            self.driver.cancel(self.drive.cmd[0], self.now())
        self.drive.cmd, self.cur, self.drive.finish_at = None, None, None

    def _travel(self, action: str) -> float:
        assert self.state is not None
        entry = next((e for e in self.state.plan.schedules.get(self.rid, [])
                      if e.action == action), None)
        return entry.travel_s if entry is not None else 0.0

    def _advance(self) -> None:
        state, driver = self.state, self.driver
        assert state is not None and driver is not None
        now = self.now()
        if self.cur is not None and self.step_name != "travel" and self._out_of_touch():
            return  # nothing starts or ends: the driver's events wait
        events = driver.poll(now)
        if not self.live.ok(driver, now):
            if self.cur is not None:
                self._cancel()  # what it ran stays running: a revision decides
            return
        self._take_driver(events)
        if self.cur is None:
            a = state.next_for(self.rid)
            if a is None:
                return
            st = state.actions[a]
            self.cur = a
            if st.status == RUNNING and st.start is not None:  # kept running across a revision
                self.step_name = "run"
                self._drive("work", a, st.start, st.planned_duration)
                return
            self.step_name, self.doing.waited = "travel", False
            self._drive("travel", a, now, self._travel(a))
            self._take_driver(driver.poll(now))  # no drive at all: there at once
        a = self.cur
        if a is None or (self.step_name != "travel" and self._out_of_touch()):
            return
        if self.step_name == "wait" and state.actions[a].status == DONE:
            self.cur = None  # done already, as the broker told me (joining, or missed)
            return
        if self.step_name == "wait":
            self._try_start(a, now)
            self._take_driver(driver.poll(now))  # an action of no duration ends at once
        if self.step_name == "run" and self.drive.finish_at is not None and now >= self.drive.finish_at \
                and self.cur is not None:
            self._end(self.cur, self.drive.finish_at)

    def _take_driver(self, events: list[DriverEvent]) -> None:
        """The driver's events of the command in flight (others' are stale: ignored)."""
        for ev in events:
            if self.drive.cmd is None or ev.command != self.drive.cmd[0] or self.cur is None:
                continue
            a, kind = self.cur, self.drive.cmd[1]
            if ev.event == "started" and kind == "work":
                self._started(a, ev.t)
            elif ev.event == "finished":
                self.drive.cmd = None
                if kind == "travel":
                    self.step_name, self.doing.t_end = "wait", ev.t
                else:
                    self._end(a, ev.t)
            elif ev.event == "failed":
                self.drive.cmd = None
                self._failed(a, kind, ev.t, ev.reason)

    def _out_of_touch(self) -> bool:
        """Whether I may not start nor end an action now: I was frozen or cut off from the
        broker (``GAP_S``, ``SILENT_S``) and have not checked in since. Out of reach, the
        broker may have given my running action to another robot (a frozen robot looks
        lost); its revision may still be on its way, behind messages that waited while I
        was away. So I ask the broker's plan revision (a fresh answer), fetch the plan
        when it is newer than mine (its revision then stops an action it gave away,
        :meth:`_stale_current`), and go on only once I hold the revision in force; frozen,
        I also wait while the broker makes a revision (it may be giving my action away).
        Only cut off (silence), I do not: the repair asked my records, it knows what I run,
        and a robot held through every long repair would make the next one. A robot
        that joins an execution under way (restarted: it remembers nothing) checks in too,
        and takes what is done from the broker's state first (else it would do it again)."""
        now = time.monotonic()
        if not self.unsure and now - self.heard_at > SILENT_S:
            log.warning("no word from the broker for %.1f s: I check in before I start or "
                        "end anything", now - self.heard_at)
            self.unsure = True
        if not self.unsure:
            return False
        if now < self.next_check:
            return True
        self.next_check = now + CHECK_EVERY_S
        rev = self.r.check_in(self.join.wait_repair)
        if rev is None or rev > self.r.plan_revision or self.r.plan_revision != self.revision:
            return True  # no answer, or a newer plan to take first (the next step)
        if self.join.joining:  # what the execution has done, from the broker's state
            if not self._ask_broker(force=True):
                return True
            self.join.joining = False
        log.info("checked in: revision %d is in force", rev)
        self.unsure = self.join.wait_repair = False
        self.heard_at = time.monotonic()
        return False

    def _try_start(self, a: str, now: float) -> None:
        state = self.state
        assert state is not None
        if (self.hold.since is not None and a not in self.hold.allow) or not state.ready(a):
            self.doing.waited = True
            self._ask_broker()
            return
        if not state.room_for(a, self._capacities()):
            if self.room.full != a:
                self.room.full = a
                log.info("%s waits for room at its place (capacity)", a)
            self.doing.waited = True
            self._ask_broker()  # a release it missed
            return
        if self.doing.waited:
            start = now
        else:  # ready on arrival: start when the robot got there
            pred_ends = [state.actions[p].finish or 0.0 for p in state.preds.get(a, ())
                         if p in state.actions]
            start = min(max([self.doing.t_end, *pred_ends, self.hold.released_at]), now)
        self.step_name = "starting"
        self._drive("work", a, start, state.actions[a].planned_duration)

    def _started(self, a: str, t: float) -> None:
        state = self.state
        assert state is not None
        self.step_name = "run"
        if state.actions[a].status == RUNNING:  # already reported (kept across a revision)
            return
        state.apply(self.rid, "started", a, t)
        self._publish("started", a, t, prev=self.doing.last_done)

    def _failed(self, a: str, kind: str, t: float, reason: str) -> None:
        """A step failed (the driver's reason): an action reported failed (started first
        when the driver refused it before it started) and done again; a drive tried again;
        the same action refused MAX_REFUSALS times: the driver is given up."""
        state = self.state
        assert state is not None
        self.drive.finish_at = None
        self.drive.refusals[a] = self.drive.refusals.get(a, 0) + (kind == "travel")
        if kind == "travel":
            log.warning("the drive to %s failed at %.1f s (%s): trying again", a, t, reason)
            self.step_name, self.cur = "travel", None
        else:
            if state.actions[a].status != RUNNING:  # refused before it started
                self.drive.refusals[a] = self.drive.refusals.get(a, 0) + 1
                state.apply(self.rid, "started", a, t)
                self._publish("started", a, t, quiet=True)
            state.apply(self.rid, "failed", a, t)
            self._publish("failed", a, t, reason=reason)
            log.warning("%s failed at %.1f s (%s): doing it again", a, t, reason)
            self.step_name, self.doing.waited, self.doing.t_end = "wait", False, t
        if self.drive.refusals.get(a, 0) >= MAX_REFUSALS:
            self.live.withdraw(t, f"my driver refused {a} {MAX_REFUSALS} times ({reason})",
                               for_good=True)
            self._cancel()

    def _end(self, a: str, t: float) -> None:
        state = self.state
        assert state is not None
        soonest = state.earliest_finish(a)
        if t < soonest:  # my driver says sooner than the action can take: not believed
            if self.drive.finish_at is None:
                log.warning("%s: finished at %.1f s is sooner than its duration allows: "
                            "reported at %.1f s", a, t, soonest)
            self.drive.finish_at = soonest  # it ends there (a report ahead of the clock is refused)
            return
        self.drive.finish_at = None
        began = state.actions[a].start
        why = state.apply(self.rid, "finished", a, t)
        if why is not None:
            log.error("my own finished %s at %.1f s refused here: %s", a, t, why)
        self._publish("finished", a, t, started=began)
        self.doing.last_done = (a, began, t)
        self.cur = None

    def _ask_broker(self, force: bool = False) -> bool:
        """Waiting long for a predecessor (or, ``force``, joining an execution under way):
        the broker's execution state fills in any ``finished`` this robot missed (taken as
        the same events, checked the same way). Whether the broker answered."""
        state = self.state
        assert state is not None
        now = time.monotonic()
        box = self.r.events_box
        every = ASK_STALE_S if box is not None and box.stale() else ASK_AFTER_S
        if not force:
            if now < self.next_ask:
                return False
            if self.next_ask == 0.0:
                self.next_ask = now + every
                return False
        self.next_ask = now + every
        answered = False
        node = self.r.node
        for _, payload in node.get_raw(node.keys.execution, "execution", timeout=0.5):
            try:
                obj = json.loads(payload)
            except ValueError:
                continue
            acts = obj.get("actions") if isinstance(obj, dict) else None
            if not isinstance(acts, dict):
                continue
            answered = True
            for aid, st in list(acts.items())[: len(state.actions) + 1]:
                if isinstance(st, dict) and st.get("status") == DONE and aid in state.actions \
                        and state.actions[aid].status != DONE:
                    t, t0 = st.get("finish_s"), st.get("start_s")
                    state.settle(str(st.get("robot")), aid,
                                 t0 if isinstance(t0, (int, float)) else None,
                                 t if isinstance(t, (int, float)) else self.now())
        return answered

    def _publish(self, event: str, action: str, t: float, quiet: bool = False,
                 reason: str = "", started: float | None = None, prev: Done | None = None) -> None:
        node = self.r.node
        node.publish(node.keys.events(self.rid),
                     EventMsg(sender=self.rid, mission_id=self.r.mid, seq=node.next_seq(),
                              revision=self.r.revision, event=event, action=action,  # type: ignore[arg-type]
                              mission_t=round(t, TIME_PLACES),
                              plan_revision=max(self.revision, 0), reason=reason[:1000],
                              **carried_fields(t, started, prev, TIME_PLACES)),
                     block=True)
        if event != "ack" and not quiet:
            log.info("%s %s at %.1f s (revision %d)", event, action, t, self.revision)

    def snapshot(self) -> dict[str, ActionRecord]:
        """What this robot knows of the plan in force, running or done (its own actions and
        the others' from their events): for a broker that restarts (``StateMsg.execution``)."""
        st = self.state
        if st is None:
            return {}
        out: dict[str, ActionRecord] = {}
        for a, s in list(st.actions.items()):  # on the queryable's thread: a copy
            if s.status in (RUNNING, DONE):
                # the times as its events carried them (a broker mixes both: a start from
                # an event, the finish from this record)
                out[a] = ActionRecord(robot=s.robot, status=s.status,  # type: ignore[arg-type]
                                      start_s=_t(s.start), finish_s=_t(s.finish))
        return out

    def summary(self) -> dict[str, Any]:
        st = self.state
        if st is None:
            return {}
        out = {"revision": self.revision, **st.counts(self.rid), "refused": dict(st.refused)}
        if self.driver is not None:
            ds = self.driver.state()
            out["driver"] = {"name": self.driver.name, "alive": ds.alive,
                             "pose": ds.pose, "status": ds.status,
                             "refusals": dict(self.drive.refusals), "lost": list(self.live.lost),
                             "forged": getattr(self.driver, "forged", 0),
                             "poses": getattr(self.driver, "poses", 0)}
        return out
