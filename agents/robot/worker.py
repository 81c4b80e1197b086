"""The robot's search on a thread of its own.

One operator application on a large mission takes seconds of CPU (a crossover on the
1,000-plant greenhouse: 5-12 s), and 32 robot processes on two cores each get a sixteenth
of a core: a robot whose loop waited for its cycle would answer "stop" or a proposal
minutes late. So the agent runs here, and the main thread (messages, consensus, progress)
stays within milliseconds of its inboxes: it holds the GIL only for its short steps.

The agent is this thread's alone while it searches. The main thread hands it peers'
messages (:meth:`SearchWorker.offer`, applied between cycles), takes the newest elites
message it made (:meth:`take_elites`), and reads what the last finished cycle left
(:meth:`snapshot`: archive and elites, taken by this thread): exactly what a robot that
searched on its main thread would have had between two cycles. Counters (iterations,
evaluations, best) are plain attribute reads. Rebuilding the agent for a new roster first
waits until this thread is idle (:meth:`pause`).
"""

from __future__ import annotations

import logging
import os
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from mission.schedule import Interrupted

from ..search.cbm import CBMAgent, Message
from ..search.fitness import Entry

log = logging.getLogger("mrplan.robot")

#: a cycle's intensification stops this long after it began (one operator application in
#: flight is not interrupted); the main thread is never waiting on it
CYCLE_SLICE_S = 1.0
#: the elites in the snapshot (what a restarted broker gets) are refreshed this often
ELITES_EVERY_S = 0.5
#: the longest the idle search thread waits before it looks again whether to search (the
#: robot wakes it when it may: :meth:`SearchWorker.wake`); it looked 20 times a second
IDLE_WAIT_S = 0.5
#: the search thread's niceness while the robot does not search (:meth:`SearchWorker.lower`)
IDLE_NICE = 19


@dataclass
class Snapshot:
    """What the last finished cycle left: the agent's archive and its best plans."""

    agent: CBMAgent | None = None
    archive: list[Entry] = field(default_factory=list)
    elites: list[tuple[Any, float, float]] = field(default_factory=list)
    t: float = 0.0


class SearchWorker:
    """Runs ``agent.run_cycle`` while ``searching()`` says so; see the module docstring."""

    def __init__(self, searching: Callable[[], bool], budget: Callable[[], int | None],
                 nudge: Callable[[], None] | None = None) -> None:
        self._searching = searching
        self._budget = budget
        #: called when a cycle left something for the main thread (elites, the budget used)
        self._nudge = nudge
        self._agent: CBMAgent | None = None
        #: the ``searching`` and ``budget`` of the agent in use, if it has its own
        self._for_agent: tuple[Callable[[], bool] | None, Callable[[], int | None] | None] = \
            (None, None)
        self._until: float | None = None
        self._slice = CYCLE_SLICE_S
        self._cond = threading.Condition()
        self._busy = False
        self._paused = False
        self._closed = False
        self._peers: deque[Message] = deque(maxlen=256)
        self._elites: deque[Message] = deque(maxlen=1)
        self._snap = Snapshot()
        #: seconds in run_cycle, in agent.receive, and this thread's CPU
        self.search_s = 0.0
        self.receive_s = 0.0
        self.cpu_s = 0.0
        #: the iteration budget of the agent searching is used
        self.budget_used = False
        self.error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="mrplan-search", daemon=True)
        #: the thread's niceness before :meth:`lower`, while lowered
        self._nice: int | None = None
        #: the cycle in flight is given up at its next evaluation (:meth:`lower`)
        self._give_up = False
        #: cycles given up so far
        self.given_up = 0

    # ------------------------------------------------------------------ main thread

    def use(self, agent: CBMAgent, searching: Callable[[], bool] | None = None,
            budget: Callable[[], int | None] | None = None,
            until: float | None = None, slice_s: float = CYCLE_SLICE_S) -> None:
        """Search with ``agent`` from now on (the caller paused the worker if one ran);
        ``searching`` and ``budget``, if given, say when and how long for this agent (a
        repair's, while the robot executes) instead of the robot's; ``until``
        (``perf_counter``): no cycle of it runs past that; ``slice_s``: its cycles' length."""
        with self._cond:
            self._agent = agent
            self._for_agent = (searching, budget)
            self._until, self._slice = until, slice_s
            self.budget_used = False
            self._peers.clear()
            self._elites.clear()
            self._snap = _snapshot(agent)
            self._paused = False
            self._give_up = False  # this agent's search is wanted
            self._cond.notify_all()
        if not self._thread.is_alive() and not self._closed:
            self._thread.start()

    def pause(self, timeout: float | None = None) -> bool:
        """Stop after the cycle in flight and wait for it (False: still busy at ``timeout``)."""
        with self._cond:
            self._paused = True
            return self._cond.wait_for(lambda: not self._busy, timeout)

    def wake(self) -> None:
        with self._cond:
            self._cond.notify_all()

    def lower(self) -> None:
        """The search is over for now (its archive sent): the cycle in flight, whose result
        nobody takes, is given up at its next evaluation (the agent's evaluator raises
        ``Interrupted``: one operator application in flight is seconds of CPU at 1,000
        plants, and 32 robots on 2 cores spent 1.5-2.8 CPU-s each on them during
        consensus, which left the broker's merge 11-13 s of wall for 0.3 s of CPU where
        the kernel's autogroups share the CPU between sessions first: docs/distributed.md);
        until then it runs at :data:`IDLE_NICE`, behind this robot's own loop and Zenoh
        threads (its proposal check, its keep-alives). :meth:`resume` searches again, from
        what the last finished cycle left."""
        self._give_up = True
        tid = self._thread.native_id
        if tid is None or self._nice is not None:
            return
        try:
            self._nice = os.getpriority(os.PRIO_PROCESS, tid)
            os.setpriority(os.PRIO_PROCESS, tid, max(self._nice, IDLE_NICE))
        except OSError:
            self._nice = None

    def resume(self) -> None:
        """Searching again: the thread's niceness back (where the system allows lowering
        it: otherwise it stays low) and the thread woken."""
        self._give_up = False
        tid, nice = self._thread.native_id, self._nice
        if tid is not None and nice is not None:
            self._nice = None
            try:
                os.setpriority(os.PRIO_PROCESS, tid, nice)
            except OSError:
                log.info("the search goes on at niceness %d (lowering it is not allowed)",
                         IDLE_NICE)
        self.wake()

    def offer(self, msg: Message) -> None:
        """A peer's message, for the agent to take in before its next cycle."""
        self._peers.append(msg)

    def take_elites(self) -> Message | None:
        """The newest elites message the agent made since the last call (older ones are
        superseded by it)."""
        try:
            return self._elites.pop()
        except IndexError:
            return None

    def snapshot(self) -> Snapshot:
        return self._snap

    def thread_cpu_s(self) -> float:
        """The search thread's CPU seconds so far (read from this thread, as it runs)."""
        tid = self._thread.native_id
        if tid is not None and self._thread.is_alive():
            try:  # utime and stime of the thread, in clock ticks (Linux)
                with open(f"/proc/self/task/{tid}/stat", encoding="ascii") as f:
                    fields = f.read().rsplit(")", 1)[1].split()
                return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
            except (OSError, ValueError, IndexError):
                pass
        return self.cpu_s

    def __enter__(self) -> SearchWorker:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify_all()

    # ------------------------------------------------------------------ search thread

    def _ready(self) -> bool:
        searching = self._for_agent[0] or self._searching
        return self._closed or (not self._paused and self._agent is not None
                                and not self.budget_used and searching())

    def _run(self) -> None:
        c0 = time.thread_time()
        try:
            while True:
                with self._cond:
                    self._busy = False
                    self._cond.notify_all()
                    while not self._ready():  # notified by use, pause, wake and close
                        self._cond.wait(IDLE_WAIT_S)
                    if self._closed:
                        return
                    self._busy = True
                    agent = self._agent
                assert agent is not None
                self._cycle(agent)
                self.cpu_s = time.thread_time() - c0
        except BaseException as exc:  # the main thread reports it and ends the robot
            log.exception("the search failed")
            self.error = exc
        finally:
            self.cpu_s = time.thread_time() - c0
            with self._cond:
                self._busy = False
                self._cond.notify_all()

    def take_in(self, agent: CBMAgent) -> None:
        """The peers' messages offered so far, into ``agent`` (re-evaluated there); the
        search thread calls it before every cycle."""
        t0 = time.perf_counter()
        while self._peers:
            agent.receive(self._peers.popleft())
        self.receive_s += time.perf_counter() - t0

    def _check(self) -> None:
        """The agent's evaluator's ``check`` during a cycle: the cycle is given up once
        :meth:`lower` said so (at an evaluation's entry: the agent and its evaluators stay
        as the last call that returned left them)."""
        if self._give_up:
            raise Interrupted("the search is over for now")

    def _cycle(self, agent: CBMAgent) -> None:
        ev = agent.ctx.evaluator
        ev.check = self._check
        t1 = time.perf_counter()
        try:
            self.take_in(agent)
            t1 = time.perf_counter()
            deadline = t1 + self._slice
            agent.run_cycle(deadline=deadline if self._until is None
                            else min(deadline, self._until))
        except Interrupted:
            # nobody takes this cycle's result: what the last finished one left stands
            # (the snapshot, the outbox); the agent's population and archive hold only
            # what whole steps added
            self.given_up += 1
            self.search_s += time.perf_counter() - t1
            log.info("the cycle in flight given up after %.2f s (the search is over for now)",
                     time.perf_counter() - t1)
            return
        finally:
            ev.check = None
        self.search_s += time.perf_counter() - t1
        out, agent.outbox = agent.outbox, []
        if out:
            self._elites.append(out[-1])
        budget = (self._for_agent[1] or self._budget)()
        if budget is not None and agent.iterations >= budget:
            self.budget_used = True
            log.info("iteration budget %d used", budget)
        if (out or self.budget_used) and self._nudge is not None:
            self._nudge()
        snap = self._snap
        elites = snap.elites
        if time.perf_counter() - snap.t >= ELITES_EVERY_S or self.budget_used or not elites:
            return self._set_snapshot(agent)
        self._snap = Snapshot(agent, list(agent.archive.entries), elites, snap.t)

    def _set_snapshot(self, agent: CBMAgent) -> None:
        self._snap = _snapshot(agent)


def _snapshot(agent: CBMAgent) -> Snapshot:
    elites = agent.elites(5) if agent.population else []
    return Snapshot(agent, list(agent.archive.entries), elites, time.perf_counter())
