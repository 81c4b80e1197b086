"""The console's Zenoh side: it subscribes to the mission's key space and feeds the model.

One session (a peer that listens on loopback by default, like the launcher; ``--mode
client`` through a router), inboxes on the keys the page shows (events, progress, elites,
control, proposal, acks, plan, exec, faults, mission, every robot's ``driver/state``: its
pose from its controller), liveliness of the robots and the
broker, and queries of the broker's ``status`` (every second), ``mission`` and ``result``
(until it has them) and ``execution`` (every few seconds: what the events missed, the final
report). Inboxes are drained by one thread of the console's own, never in Zenoh's
callbacks. With a team file every message is verified as every process verifies it
(``transport.envelope.SignedCodec``); the JSON replies are taken only when the broker's
signature binds this query's nonce (``mrplan.trusted.read_answer``).
"""

from __future__ import annotations

import logging
import threading
import time
from typing import Any

from agents.phases import Phase
from transport.identity import CONTROLLER_SUFFIX

from .model import ConsoleModel

log = logging.getLogger("mrplan.console")

#: how often (seconds) the broker's status and execution record are asked
STATUS_EVERY_S = 1.0
EXECUTION_EVERY_S = 3.0
#: the drain loop's period
TICK_S = 0.1
#: how long a query waits for its replies (a crowded machine answers late)
QUERY_S = 3.0


class Feed:
    """The session and the thread that feed ``model`` (see the module's docstring)."""

    def __init__(self, model: ConsoleModel, node: Any) -> None:
        self.model = model
        self.node = node
        keys = node.keys
        self.boxes = [
            node.inbox(keys.events("*"), ("event",), size=8192, filtered=False),
            node.inbox(keys.progress("*"), ("progress",), size=1024, filtered=False),
            node.inbox(keys.elites("*"), ("elites",), size=256, filtered=False),
            node.inbox(keys.control, ("control",), size=64, filtered=False),
            node.inbox(keys.proposal, ("proposal",), size=16, filtered=False),
            node.inbox(keys.ack("*"), ("ack",), size=1024, filtered=False),
            node.inbox(keys.plan, ("plan",), size=16, filtered=False),
            node.inbox(keys.exec, ("exec",), size=256, filtered=False),
            node.inbox(keys.faults, ("fault",), size=64, filtered=False),
            node.inbox(keys.mission, ("mission",), size=2, filtered=False),
            # the robots' poses from their drivers' controllers (``--driver zenoh``: 5 Hz
            # each; a controller is another process, of another run id)
            node.inbox(keys.driver("*", "state"), ("driver_state",), size=512,
                       filtered=False, any_run=True),
        ]
        self.robots = node.watch(keys.robots)
        self.broker = node.watch(keys.broker, size=16)
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._loop, name="console-feed", daemon=True)
        self.asked: dict[str, float] = {}
        #: CPU seconds of this thread (the bench's figure includes Zenoh's and the server's)
        self.cpu_s = 0.0

    def start(self) -> None:
        self.thread.start()

    def stop(self) -> None:
        self._stop.set()
        self.thread.join(timeout=5.0)

    def _loop(self) -> None:
        while not self._stop.is_set():
            t0 = time.thread_time()
            try:
                self.step()
            except Exception:  # the console must outlive a bug in one message's handling
                log.exception("console feed")
            self.cpu_s += time.thread_time() - t0
            self._stop.wait(TICK_S)

    def step(self) -> None:
        """Drain every inbox and watch into the model; ask what is due."""
        m = self.model
        for key, alive in self.robots.drain():
            m.on_liveliness(key.rsplit("/", 1)[-1], alive)
        for _key, alive in self.broker.drain():
            m.on_liveliness("broker", alive, broker=True)
        for box in self.boxes:
            for msg in box.drain():
                self._take(msg)
        m.tick()
        self._ask()

    def _take(self, msg: Any) -> None:
        """One verified message into the model, by kind."""
        m, k = self.model, msg.kind
        if k == "event":
            m.on_event(msg.sender, msg.event, msg.action, msg.mission_t, msg.plan_revision)
        elif k == "progress":
            m.on_progress(msg.sender, msg.model_dump(exclude={"drops", "refused"}))
        elif k == "elites":
            m.on_elites(msg.sender, [(e.makespan, e.cost) for e in msg.elites])
        elif k == "control":
            m.on_control(msg.command, msg.reason)
        elif k == "proposal":
            m.on_proposal(msg.seq, msg.makespan, msg.cost)
        elif k == "ack":
            m.on_ack(msg.sender, msg.proposal_seq, msg.ok, msg.reason)
        elif k == "plan":
            m.on_plan(msg.plan, msg.plan_revision)
        elif k == "exec":
            m.on_exec(msg.command, msg.reason, msg.plan_revision)
        elif k == "fault":
            m.on_fault(msg.robot, msg.action, msg.at_s)
        elif k == "mission" and msg.repair is None:
            m.on_mission(msg.mission, msg.digest, msg.revision, msg.source)
        elif k == "driver_state" and msg.sender.endswith(CONTROLLER_SUFFIX):
            # whose pose: the controller's own id says (signed, its key; a state on another
            # robot's key is still its own robot's)
            if msg.pose is not None:
                m.on_pose(msg.sender[: -len(CONTROLLER_SUFFIX)], msg.pose, msg.status)

    def _due(self, what: str, every: float) -> bool:
        now = time.monotonic()
        if now - self.asked.get(what, 0.0) < every:
            return False
        self.asked[what] = now
        return True

    def _ask(self) -> None:
        """The broker's queryables: status always; the mission and the plan until they are
        here (a console started late hears no put); the execution record every few
        seconds while executing, and once more when it is over."""
        from mrplan.trusted import Untrusted, read_answer

        m, keys = self.model, self.node.keys
        try:
            if self._due("status", STATUS_EVERY_S):
                st, _ = read_answer(self.node, keys.status, "status", QUERY_S)
                m.on_status(st)
            if m.mission is None and self._due("mission", 1.0):
                msg = self.node.get_message(keys.mission, ("mission",), timeout=QUERY_S)
                if msg is not None:
                    m.on_mission(msg.mission, msg.digest, msg.revision, msg.source)
            phase = m.status.status
            if m.mission is not None and m.plan is None and phase not in (
                    None, Phase.WAITING, Phase.PLANNING, Phase.CONSENSUS) \
                    and self._due("result", 1.0):
                plan, _ = read_answer(self.node, keys.result, "result", QUERY_S)
                if isinstance(plan, dict) and "schedules" in plan:
                    m.on_plan(plan, int(plan.get("revision") or 0))
            executing = phase == Phase.EXECUTING or (m.exe is not None and m.report is None
                                                      and phase == Phase.DONE)
            if executing and self._due("execution", EXECUTION_EVERY_S):
                ex, _ = read_answer(self.node, keys.execution, "execution", QUERY_S)
                if isinstance(ex, dict):
                    m.on_execution(ex)
        except Untrusted as exc:
            if self._due("untrusted", 30.0):
                m.alert("untrusted", str(exc), "error")
