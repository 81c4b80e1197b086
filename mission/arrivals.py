"""Events as the network delivers them, into an execution state (the broker's and every
robot's, ``mission.execution``).

Two robots' events come over different links, so their order is not the order they were
sent in: robot B may start an action the moment it hears robot A finish its predecessor,
and B's ``started`` may reach the broker before A's ``finished`` (measured: 3 ms apart on
one host, the broker took B's first). An event refused only for what a message still on
its way may change (:data:`WAIT_REASONS`: a predecessor not reported done, an action not
reported started, the robot's running action not reported finished) waits, and is tried
again after every event taken; it is refused, and counted, only once it has waited longer
than the tolerance's waiting time (mission seconds, ``Tolerance.wait_s``). Every other
refusal is at once. No clock of its own: the caller gives the mission time ``now``.

With ``heals`` (the broker), an event that waited in vain is refused only after the caller
has tried to heal the state (:attr:`Arrivals.overdue`, then :meth:`Arrivals.healed`: the
broker asks the robots' own signed records, as a restarted broker does): the message it
waits for may be lost, not late (a ``drop``, a garbled one, a full inbox). A heal in which
a robot did not answer may have missed the very record: the event is refused after a heal
every robot answered, or after :data:`HEALS_TO_REFUSE` heals (a robot gone never answers).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from .execution import DONE, WAITING, Execution

#: refusals that an event still on its way may clear: such an event waits
WAIT_REASONS = frozenset({"predecessors not done", "not started", "robot busy"})
#: an action a robot did, as its next event carries it: (action, start, finish)
Done = tuple[str, float | None, float]
#: at most this many events wait at once (more: refused at once, as a flood is)
MAX_PENDING = 1024
#: what :meth:`Arrivals.receive` says of an event that waits
WAITS = "waits"
#: a waiting event is refused after this many heals later than its deadline, when none of
#: them had every robot's answer (measured in the soak: one heal whose answer of the robot
#: concerned was lost, and an honest robot's events were refused one after the other)
HEALS_TO_REFUSE = 3
#: the heals remembered (their mission times, and whether every robot answered)
_HEAL_LOG = 8


@dataclass(frozen=True)
class Refusal:
    """An event refused after it waited (or at once): who sent it, what, and why."""

    robot: str
    event: str
    action: str
    t: float
    why: str


@dataclass
class Arrivals:
    """The events on their way into ``state`` (see the module's docstring)."""

    state: Execution
    #: (mission time it waits until, robot, event, action, its time)
    pending: list[tuple[float, str, str, str, float]] = field(default_factory=list)
    #: refuse a waiting event only after a heal later than its deadline (the broker)
    heals: bool = False
    #: mission time of the last heal
    healed_at: float = -1.0
    #: the last heals: (mission time, whether every robot answered)
    heal_log: list[tuple[float, bool]] = field(default_factory=list)

    def overdue(self, now: float) -> bool:
        """Whether an event waited in vain and no heal that settles it came since
        (``heals`` only)."""
        return self.heals and any(until < now and not self._settled(until)
                                  for until, *_ in self.pending)

    def healed(self, now: float, complete: bool = True) -> None:
        """The caller tried to heal the state at ``now`` (the robots' records taken);
        ``complete``: every robot answered."""
        self.healed_at = now
        self.heal_log = [*self.heal_log, (now, complete)][-_HEAL_LOG:]

    def _settled(self, until: float) -> bool:
        """Whether the heals after ``until`` settle a waiting event: one every robot
        answered, or :data:`HEALS_TO_REFUSE` of them."""
        after = [complete for t, complete in self.heal_log if t >= until]
        return any(after) or len(after) >= HEALS_TO_REFUSE

    def receive(self, robot: str, event: str, action: str, t: float, now: float,
                started: float | None = None,
                prev: Done | None = None) -> str | None:
        """One event as it arrived: None when taken, :data:`WAITS` when it waits, else why
        it was refused (counted). What an event carries of the robot's own earlier events,
        for a receiver that lost them on the way (each taken first, as that event would
        have been, with the same checks):

        * ``started``, of a ``finished``: the attempt's start, when the action is not
          reported started here; the finish then waits on it;
        * ``prev``, of a ``started``: the robot's action done before it (action, start,
          finish), when it is not reported done here (the robot would look busy, or its
          successor's predecessor not done)."""
        st = self.state
        if event == "started" and prev is not None and 0.0 <= prev[2] <= t:
            done, began, ended = prev
            cur = st.actions.get(done)
            if cur is not None and cur.robot == robot and cur.status != DONE \
                    and not self._waiting(robot, "finished", done):
                # checked on its own: a refusal of it is counted, the start is still tried
                self.receive(robot, "finished", done, ended, now,
                             started=began if began is not None and began <= ended else None)
        if event == "finished" and started is not None and 0.0 <= started <= t:
            cur = st.actions.get(action)
            if cur is not None and cur.robot == robot and cur.status == WAITING \
                    and not self._waiting(robot, "started", action):
                why = self.receive(robot, "started", action, started, now)
                if why is not None and why != WAITS:
                    return why
        why = st.check(robot, event, action, t, now)
        if why in WAIT_REASONS and len(self.pending) < MAX_PENDING:
            self.pending.append((now + st.tolerance_of(robot).wait_s, robot, event, action, t))
            return WAITS
        if why is not None:
            st.count(robot, why, action, event)
            return why
        st.take(robot, event, action, t)
        return None

    def receive_msg(self, m: Any, now: float) -> str | None:
        """:meth:`receive` of an ``EventMsg`` (what it carries of earlier events too)."""
        return self.receive(m.sender, m.event, m.action, m.mission_t, now,
                            getattr(m, "started_t", None), carried_prev(m))

    def _waiting(self, robot: str, event: str, action: str) -> bool:
        return any(r == robot and e == event and a == action
                   for _, r, e, a, _ in self.pending)

    def expire(self, now: float) -> list[Refusal]:
        """Every waiting event that fits now taken (again and again, as one clears the way
        for another); those that cannot wait longer, or are refused for another reason
        now (a revision came), refused and counted. What was refused."""
        st = self.state
        out: list[Refusal] = []
        moved = True
        while moved and self.pending:
            moved = False
            keep: list[tuple[float, str, str, str, float]] = []
            for item in self.pending:
                until, robot, event, action, t = item
                why = st.check(robot, event, action, t, now)
                if why is None:
                    st.take(robot, event, action, t)
                    moved = True
                elif why in WAIT_REASONS and (now <= until or
                                              (self.heals and not self._settled(until))):
                    keep.append(item)
                else:
                    st.count(robot, why, action, event)
                    out.append(Refusal(robot, event, action, t, why))
            self.pending = keep
        return out


def carried_prev(m: Any) -> Done | None:
    """What an ``EventMsg`` carries of its robot's action done before (``prev`` of
    :meth:`Arrivals.receive`), or None."""
    done = getattr(m, "prev_action", "")
    ended = getattr(m, "prev_finished_t", None)
    if not done or ended is None:
        return None
    return done, getattr(m, "prev_started_t", None), ended


def carried_fields(t: float, started: float | None, prev: Done | None,
                   places: int) -> dict[str, Any]:
    """An event's fields for what it carries (``EventMsg.started_t`` of a ``finished``,
    ``prev_*`` of a ``started``), its times rounded to ``places``: the dual of
    :func:`carried_prev`."""
    out: dict[str, Any] = {}
    if started is not None:
        out["started_t"] = round(min(started, t), places)
    if prev is not None and prev[2] <= t:
        done, began, ended = prev
        out.update(prev_action=done, prev_finished_t=round(ended, places),
                   prev_started_t=None if began is None else round(min(began, ended), places))
    return out
