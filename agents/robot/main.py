"""A robot's process: its session, its loop, and serving its schedule.

``receive`` takes every message in, ``build`` makes the agent for a revision of the
mission, ``report`` sends what the robot says about itself; this module holds the robot's
state and strings the loop together.
"""

from __future__ import annotations

import logging
import sys
import threading
import time
from typing import Any

from agents.exits import Exit
from mission.plan import Plan
from mission.problem import Problem
from transport.keys import check_chunk
from transport.messages import MissionMsg

from ..config import RobotConfig
from ..loop import run
from ..runtime import nice_from_env, terminate_on_sigterm
from ..search.cbm import CBMAgent
from . import repairing
from .execute import Executor
from .phase import SEARCHING, Leave, RobotFailure, RobotPhase, elites_interval
from .receive import (
    ask_broker,
    check_alive,
    check_in,
    controls,
    on_mission,
    plans,
    proposals,
    take_elites,
)
from .report import answer_state, progress, publish_elites
from .session import RobotSession
from .state import Agreement, BrokerContact, Gossip, RunRecord
from .worker import SearchWorker

log = logging.getLogger("mrplan.robot")

#: the longest a robot's loop naps with nothing to do (``Robot._nap``): messages and the
#: search's elites wake it at once; its own clock needs no more (progress is 2 Hz). It was
#: 20 looks a second at every inbox while searching and 50 while not: 32 robots on 2 cores
#: spent about 4 % of a core each on looking
NAP_S = 0.25
#: how often a robot waiting for the mission asks the broker for it once the broker's
#: token is there (0.5 s before)
MISSION_ASK_S = 2.0


class Robot:
    """``mrplan robot ROBOT_ID``: one robot's CBM agent, gossiping over Zenoh."""

    def __init__(self, config: RobotConfig) -> None:
        self.rid = check_chunk(config.robot_id, "robot id")
        self.mid = check_chunk(config.mission_id, "mission id")
        self.config = config
        #: the Zenoh session, the inboxes, signing (``session``)
        self.session = RobotSession(config, self.rid, self.mid)
        self.phase: RobotPhase = RobotPhase.WAITING
        #: the mission's revision in force, compiled, and its agent
        self.mission: MissionMsg | None = None
        self.problem: Problem | None = None
        self.agent: CBMAgent | None = None
        #: the agent's search, on a thread of its own (started with the first agent)
        self.worker = SearchWorker(lambda: self.phase in SEARCHING, self._budget,
                                   self._nudge)
        self.gossip = Gossip()
        #: the plan in force (the last consensus or revision), its revision, and my entries
        #: of it, as served on ``schedules/<robot_id>``
        self.plan: Plan | None = None
        self.plan_revision = -1
        self.own_schedule: list[dict[str, Any]] = []
        #: the amended mission of the plan in force (``mrplan amend``): its digest, compiled
        self.amended: tuple[str, Problem] | None = None
        self.agreed = Agreement()
        self.contact = BrokerContact()
        #: ``--execute``: carrying out my schedule (from "done" on)
        self.executor: Executor | None = None
        #: messages ignored (malformed, not for me), of another revision of the mission,
        #: and missions whose digest is wrong
        self.ignored = 0
        self.stale = 0
        self.bad_missions = 0
        self.record = RunRecord()
        self.state_lock = threading.Lock()
        #: the repairs by the team it searches or searched for (``repairing``)
        self.repairs = repairing.Repairs()

    @property
    def serve(self) -> bool:
        """Whether the robot stays after consensus: serving, or executing."""
        return self.config.serve or self.config.execute

    @property
    def node(self) -> Any:
        """The session's node (None before :meth:`open`)."""
        return self.session.node

    @property
    def events_box(self) -> Any:
        return self.session.boxes.events

    @property
    def exec_box(self) -> Any:
        return self.session.boxes.exec

    @property
    def elites_box(self) -> Any:
        return self.session.boxes.elites

    @elites_box.setter
    def elites_box(self, box: Any) -> None:
        self.session.boxes.elites = box

    @property
    def revision(self) -> int:
        return self.mission.revision if self.mission is not None else 0

    def check_in(self, wait_repair: bool = True) -> int | None:
        """The broker's plan revision in force, asked now (``receive.check_in``)."""
        return check_in(self, wait_repair)

    @property
    def search_s(self) -> float:
        """Seconds in ``run_cycle`` (the search thread's)."""
        return self.worker.search_s

    @property
    def receive_s(self) -> float:
        """Seconds in ``agent.receive``: re-evaluating peers' elites (search thread)."""
        return self.worker.receive_s

    def _nudge(self) -> None:
        """The search has elites out, or its budget is used: the loop wakes."""
        if self.node is not None:
            self.node.arrived.set()

    def _budget(self) -> int | None:
        return self.mission.iterations if self.mission is not None else None

    def set_phase(self, phase: RobotPhase) -> None:
        """The one place the robot's phase changes (what its progress says); logged when
        it does."""
        if phase != self.phase:
            log.info("phase: %s", phase.value)
        self.phase = phase

    def open(self) -> None:
        self.session.open()
        k = self.node.keys
        self.node.queryable(k.state(self.rid), lambda: answer_state(self))
        self.node.token(k.robot(self.rid))
        log.info("READY robot %s mission %s zid %s listen %s connect %s (kernels %.2f s)",
                 self.rid, self.mid, self.node.zid, self.session.settings.listen,
                 self.session.settings.connect, self.session.warm_s)

    def loop(self) -> None:
        """Everything until the broker says "done" (or, with --serve, until interrupted):
        :meth:`_step` run by the processes' one loop (``agents.loop.run``; it naps itself)."""
        self.contact.deadline = time.monotonic() + self.config.wait_timeout
        self.contact.next_get = 0.0
        run(self._step)

    def _step(self) -> bool | None:
        """One look at everything: True when the robot leaves."""
        k = self.node.keys
        check_alive(self)
        for m in self.session.boxes.mission.drain():
            on_mission(self, m)
        now = time.monotonic()
        if self.mission is None:
            if now >= self.contact.next_get:
                m = self.node.get_message(k.mission, ("mission",), timeout=1.0)
                if m is not None:
                    on_mission(self, m)
                # the broker there repeats its mission to whoever lacks it: asking
                # is for a broker not heard of yet (32 robots asking a broker that
                # prepares a large mission took its GIL 30 times a second)
                self.contact.next_get = time.monotonic() + (MISSION_ASK_S if self.contact.present
                                                     else 0.5)
            if self.contact.present:  # alive, preparing: --wait-timeout counts from
                self.contact.deadline = now + self.config.wait_timeout  # when it was last there
            if self.mission is None and now > self.contact.deadline:
                raise RobotFailure(f"robot {self.rid}: no mission {self.mid!r} from a "
                                   f"broker within {self.config.wait_timeout:g} s (connect: "
                                   f"{', '.join(self.session.settings.connect) or 'none'})",
                                   Exit.LOST)
        elif self.agent is None and now > self.contact.deadline:
            raise RobotFailure(f"robot {self.rid} is in no roster of mission {self.mid} "
                               f"within {self.config.wait_timeout:g} s (roster: "
                               f"{', '.join(self.mission.robots)})")
        if not repairing.step(self):  # a repair's search paces the loop itself
            self._search_step()
        take_elites(self)
        controls(self)
        proposals(self)
        plans(self)
        if self.contact.done_seen:
            if not self.serve:
                self.set_phase(RobotPhase.LEAVING)
                progress(self, force=True)
                return True
            if not self.contact.serving:
                self._start_serving()
            if self.executor is not None and self.executor.step():
                log.info("the broker says the execution is over")
                self.set_phase(RobotPhase.LEAVING)
                progress(self, force=True)
                return True
        ask_broker(self)
        progress(self)
        return None

    def _search_step(self) -> None:
        """The search runs on the worker's thread: here its elites go out, its budget ends
        it, and this thread sleeps a little (it holds the GIL only for its short steps)."""
        w = self.worker
        if w.error is not None:
            raise RobotFailure(f"robot {self.rid}: the search failed: {w.error!r}")
        searching = self.phase in SEARCHING and self.agent is not None
        out = w.take_elites()
        if searching and w.budget_used:
            self.set_phase(RobotPhase.DONE)
            progress(self, force=True)
            searching = False
        if out is not None:
            self.gossip.pending = out  # the newest supersedes older ones
        now = time.monotonic()
        if not searching:
            self.gossip.pending = None
        elif self.gossip.pending is not None and now >= self.gossip.next_at:
            size = publish_elites(self, self.gossip.pending)
            self.gossip.pending = None
            team = len(self.mission.robots) if self.mission is not None else 1
            self.gossip.next_at = now + elites_interval(team, size)
        t0 = time.perf_counter()
        self._nap(searching)
        if not searching:
            self.record.idle_s += time.perf_counter() - t0

    def _nap(self, searching: bool) -> None:
        """Until something is for this loop: a message in an inbox or the search's elites
        (``Node.arrived``), or :data:`NAP_S` for what the loop does on its own
        clock (progress at 2 Hz, the parent's watch, asking for the mission). A robot that
        executes, or whose links are faulted (held messages come due on the clock), looks at
        its inboxes 20 (searching) or 50 times a second as before."""
        if self.executor is not None or self.node.link_filter.active:
            time.sleep(0.05 if searching or self.mission is None else 0.02)
        else:  # cleared on the way out: what is queued from now on wakes the next nap
            self.node.arrived.wait(NAP_S)
            self.node.arrived.clear()

    def _start_serving(self) -> None:
        from transport.node import json_bytes

        self.contact.serving = True
        self.set_phase(RobotPhase.SERVING)
        if self.record.t_search_end == 0.0:
            self.record.t_search_end = time.perf_counter()

        def answer() -> bytes:
            return json_bytes({"robot": self.rid, "mission_id": self.mid,
                               "acknowledged": self.agreed.ok,
                               "plan_revision": max(self.plan_revision, 0),
                               "schedule": self.own_schedule})

        self.node.queryable(self.node.keys.schedule(self.rid), answer, kind="schedule")
        if self.config.execute:
            self.executor = Executor(self)
        progress(self, force=True)
        log.info("serving my schedule on %s until interrupted", self.node.keys.schedule(self.rid))

    def run(self) -> int:
        terminate_on_sigterm()
        try:
            self.open()
            self.loop()
            return Exit.OK
        except Leave:
            return Exit.OK
        except RobotFailure as exc:
            self.record.error = str(exc)
            self.set_phase(RobotPhase.ERROR)
            print(f"mrplan robot {self.rid}: {exc}", file=sys.stderr)
            if self.node is not None:
                try:
                    progress(self, force=True)
                except Exception:
                    pass
            return exc.code
        finally:
            self.worker.close()
            self.session.close()


def cmd_robot(config: RobotConfig) -> int:
    nice_from_env()
    try:
        robot = Robot(config)
    except ValueError as exc:
        print(f"mrplan robot: {exc}", file=sys.stderr)
        return Exit.INPUT
    return robot.run()
