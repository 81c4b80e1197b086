"""``mrplan controller ROBOT_ID``: the reference controller of the driver protocol.

A separate process that behaves like a robot's hardware for ``mrplan robot --driver zenoh``
(docs/robots.md): it takes ``drive`` commands on ``robots/<id>/driver/command`` from its
robot only, answers each with ``accepted`` and ``started`` (or ``failed``: busy, refused),
drives in a straight line at the robot's speed (``travel``), works for the expected
duration with seeded noise (``--noise F``: uniform within +-F, ``--seed``), moving from the
action's place to its target place while it works (a carry), and ends with ``finished`` (or
``failed``). It publishes its pose and status at 5 Hz (``.../driver/state``), a heartbeat at
4 Hz (``.../driver/heartbeat``), and holds a liveliness token (``.../driver/alive``).
With ``--ros2`` it speaks the same as the ROS 2 driver node behind zenoh-bridge-ros2dds
would (``mrplan robot --driver ros2``): CDR on the bridge's keys, ``ugv_1/driver/...``
(:mod:`agents.controller_ros2`); the rest is the same.

Faults (``--faults``, the grammar of ``mrplan run --faults`` where it fits; items for other
robots are ignored): ``fail:ROBOT:ACTION`` (its first attempt fails at its end),
``refuse:ROBOT:ACTION`` (its first attempt is refused), ``late:ROBOT:ACTION+S``,
``slow:ROBOT*F``, ``kill:ROBOT@mT`` (the controller dies, SIGKILL, at the first moment
from mission time T on when it carries a command out: mid-action), ``stop:ROBOT@mT1-mT2``
(it stops answering, heartbeat included, from the first such moment from T1 on until T2: a
hang). ``ACTION`` may be ``*``: the first action it is asked to do. Mission times come from
the commands (each carries the robot's mission time and the clock's scale).
"""

from __future__ import annotations

import logging
import math
import os
import random
import signal
import sys
import time
import zlib
from dataclasses import dataclass, field
from typing import Any

from transport.driver_msgs import DriverEventMsg, DriverStateMsg, HeartbeatMsg
from transport.faults import FaultPlan, parse_faults
from transport.identity import controller_id

from .config import ControllerConfig
from .exits import Exit
from .runtime import ParentWatch, terminate_on_sigterm

log = logging.getLogger("mrplan.controller")

#: progress events at most this often (wall seconds)
PROGRESS_S = 1.0


@dataclass
class ControllerFaults:
    """What ``--faults`` does to this controller (:func:`controller_faults`)."""

    plan: FaultPlan = field(default_factory=FaultPlan)
    refuse: set[str] = field(default_factory=set)
    die_at: float | None = None
    stalls: list[tuple[float, float]] = field(default_factory=list)


def controller_faults(spec: str | None, rid: str) -> ControllerFaults:
    """The items of ``spec`` for robot ``rid`` (MissionError naming a bad one)."""
    out = ControllerFaults()
    rest = []
    for item in (spec or "").split(","):
        kind, _, args = item.strip().partition(":")
        if kind == "refuse":
            robot, _, action = args.partition(":")
            if not robot or not action:
                from mission.errors import Issue, MissionError

                raise MissionError([Issue("--faults", f"{item.strip()!r}: expected "
                                          "refuse:ROBOT:ACTION")])
            if robot == rid:
                out.refuse.add(action)
        elif item.strip():
            rest.append(item.strip())
    out.plan = parse_faults(",".join(rest), None)
    kills = [k.at for k in out.plan.kills if k.robot == rid]
    out.die_at = min(kills) if kills else None
    out.stalls = [(s.start, s.end) for s in out.plan.stops if s.robot == rid]
    return out


def _xy(xy: list[float] | None) -> tuple[float, float] | None:
    return None if xy is None else (float(xy[0]), float(xy[1]))


@dataclass
class Job:
    """The command being carried out: from ``xy0`` to ``xy1`` over ``wall0``..``wall1``."""

    id: str
    action: str
    step: str
    wall0: float
    wall1: float
    xy0: tuple[float, float] | None
    xy1: tuple[float, float] | None
    fails: bool
    next_progress: float = 0.0


class ZenohLink:
    """The controller's end of the zenoh driver protocol (``robots/<id>/driver/...``)."""

    name = "zenoh"

    def __init__(self, node: Any, rid: str) -> None:
        self.node, self.rid = node, rid
        k = node.keys
        self.box = node.inbox(k.driver(rid, "command"), ("drive",), size=64, filtered=False,
                              any_run=True)
        node.token(k.driver(rid, "alive"))

    def _publish(self, what: str, msg: Any, block: bool = False) -> None:
        self.node.publish(self.node.keys.driver(self.rid, what), msg, block=block)

    def commands(self, ctl: Any) -> list[Any]:
        return self.box.drain()

    def event(self, cid: str, action: str, event: str, reason: str,
              fraction: float | None) -> None:
        n = self.node
        self._publish("events", DriverEventMsg(
            sender=n.me, mission_id=n.mission_id, seq=n.next_seq(), command=cid,
            action=action, event=event,  # type: ignore[arg-type]
            stamp=time.time(), reason=reason, fraction=fraction), block=True)

    def state(self, pose: tuple[float, float, float] | None, status: str, command: str) -> None:
        n = self.node
        self._publish("state", DriverStateMsg(
            sender=n.me, mission_id=n.mission_id, seq=n.next_seq(),
            pose=None if pose is None else list(pose), ready=True,
            status=status, command=command, stamp=time.time()))  # type: ignore[arg-type]

    def beat(self, n_beats: int, command: str) -> None:
        n = self.node
        self._publish("heartbeat", HeartbeatMsg(sender=n.me, mission_id=n.mission_id,
                                                seq=n.next_seq(), n=n_beats, command=command))


class Controller:
    """One robot's reference controller (see the module's docstring)."""

    def __init__(self, config: ControllerConfig) -> None:
        self.config = config
        self.rid = config.robot_id
        self.me = controller_id(self.rid)
        self.identity = config.transport.identity(self.me)
        self.faults = controller_faults(config.faults, self.rid)
        self.rng = random.Random(config.seed * 1_000_003 + zlib.crc32(self.rid.encode()))
        self.pose: tuple[float, float, float] | None = None
        self.job: Job | None = None
        #: the robot's mission clock as its last command said: (mission t, wall, scale)
        self.clock: tuple[float, float, float] | None = None
        self.attempts: dict[str, int] = {}
        self.seen: set[str] = set()
        self.parent = ParentWatch()
        self.node: Any = None
        self.beats = 0
        self.last_command = time.monotonic()
        self.stalled = False

    def open(self) -> None:
        from transport.config import DEFAULT_BROKER_ENDPOINT, DEFAULT_PEER_LISTEN
        from transport.node import Node

        settings = self.config.transport.settings(default_listen=[DEFAULT_PEER_LISTEN],
                                                  default_connect=[DEFAULT_BROKER_ENDPOINT])
        self.node = Node(settings, self.me, self.config.mission_id, identity=self.identity)
        if self.config.ros2:
            from .controller_ros2 import Ros2Link

            self.link: Any = Ros2Link(self.node, self.rid)
        else:
            self.link = ZenohLink(self.node, self.rid)
        log.info("READY controller of %s, mission %s, noise %g, %s, zid %s", self.rid,
                 self.config.mission_id, self.config.noise, self.link.name, self.node.zid)

    # ------------------------------------------------------------------ time

    def mission_now(self, wall: float) -> float | None:
        if self.clock is None:
            return None
        t, w, scale = self.clock
        return t + (wall - w) * scale

    def _stalled(self, mt: float | None) -> bool:
        """In a stall: from the first moment at or after its start with a command in flight
        (its start moved there) until its end."""
        if mt is None:
            return False
        return any(a <= mt < b and (self.job is not None or self.stalled)
                   for a, b in self.faults.stalls)

    # ------------------------------------------------------------------ answers

    def _event(self, cid: str, action: str, event: str, reason: str = "",
               fraction: float | None = None) -> None:
        self.link.event(cid, action, event, reason, fraction)
        if event != "progress":
            log.info("%s %s %s%s", event, cid, action, f" ({reason})" if reason else "")

    def _say_state(self) -> None:
        j = self.job
        status = "idle" if j is None else ("moving" if j.step == "travel" else "working")
        self.link.state(self.pose, status, "" if j is None else j.id)

    def _beat(self) -> None:
        self.beats += 1
        self.link.beat(self.beats, "" if self.job is None else self.job.id)

    # ------------------------------------------------------------------ commands

    def take(self, m: Any) -> None:
        """One command, from my robot only."""
        if m.sender != self.rid:
            self.node.codec._drop("wrong_key", f"drive from {m.sender} to {self.rid}'s driver")
            log.warning("a command from %s, not my robot %s: ignored", m.sender, self.rid)
            return
        self.last_command = time.monotonic()
        self.clock = (m.mission_t, time.time(), m.time_scale)
        if m.command == "cancel":
            if self.job is not None and self.job.id == m.id:
                self.job = None
                self._event(m.id, m.action, "failed", "cancelled")
            return
        if m.id in self.seen:
            return  # a repeat of a command already taken
        self.seen.add(m.id)
        if self.job is not None:
            self._event(m.id, m.action, "failed", f"refused: busy with {self.job.id}")
            return
        self._start(m)

    def _start(self, m: Any) -> None:
        plan = self.faults.plan
        first = True
        if m.step == "work":
            n = self.attempts.get(m.action, 0) + 1
            self.attempts[m.action] = n
            first = n == 1
            if first and (m.action in self.faults.refuse or "*" in self.faults.refuse):
                self.faults.refuse.discard("*")
                self._event(m.id, m.action, "failed", "refused: the controller will not do "
                            f"{m.action} (fault refuse)")
                return
        slow = math.prod(s.factor for s in plan.slow if s.robot == self.rid)
        frm = m.params.get("from_x"), m.params.get("from_y")
        if self.pose is None and all(isinstance(v, (int, float)) for v in frm):
            self.pose = (float(frm[0]), float(frm[1]), 0.0)  # type: ignore[arg-type]
        here = None if self.pose is None else (self.pose[0], self.pose[1])
        place, target = _xy(m.place_xy), _xy(m.target_xy)
        if m.step == "travel":
            xy0, xy1 = here or place, place
            dist = math.dist(xy0, xy1) if xy0 is not None and xy1 is not None else None
            mission_s = (dist / m.speed_mps if dist is not None and m.speed_mps > 0
                         else m.expected_s) * slow
        else:
            xy0, xy1 = place or here, target or place or here
            noise = self.config.noise
            factor = self.rng.uniform(1 - noise, 1 + noise) if noise > 0 else 1.0
            mission_s = m.expected_s * factor * slow
            if first:
                mission_s += sum(x.by for x in plan.late
                                 if x.robot == self.rid and x.action == m.action)
        fails = m.step == "work" and first and any(
            f.robot == self.rid and f.action == m.action for f in plan.fail)
        now = time.time()
        self.job = Job(m.id, m.action, m.step, now, now + mission_s / m.time_scale, xy0, xy1,
                       fails, now + PROGRESS_S)
        self._event(m.id, m.action, "accepted")
        self._event(m.id, m.action, "started")

    def advance(self, now: float) -> None:
        """The job in progress: its pose, its progress, its end."""
        j = self.job
        if j is None:
            return
        span = j.wall1 - j.wall0
        f = 1.0 if span <= 0 else min(max((now - j.wall0) / span, 0.0), 1.0)
        if j.xy0 is not None and j.xy1 is not None:
            x = j.xy0[0] + (j.xy1[0] - j.xy0[0]) * f
            y = j.xy0[1] + (j.xy1[1] - j.xy0[1]) * f
            heading = math.atan2(j.xy1[1] - j.xy0[1], j.xy1[0] - j.xy0[0]) \
                if j.xy0 != j.xy1 else (self.pose[2] if self.pose else 0.0)
            self.pose = (x, y, heading)
        if f >= 1.0:
            self.job = None
            if j.fails:
                self._event(j.id, j.action, "failed", "fault: the action failed at its end")
            else:
                self._event(j.id, j.action, "finished")
        elif now >= j.next_progress:
            j.next_progress = now + PROGRESS_S
            self._event(j.id, j.action, "progress", fraction=round(f, 4))

    # ------------------------------------------------------------------ the loop

    def loop(self) -> None:
        c = self.config
        next_state = next_beat = 0.0
        while True:
            if self.parent.gone():
                log.info("the launcher is gone: leaving")
                return
            now = time.time()
            mt = self.mission_now(now)
            if self.faults.die_at is not None and mt is not None and \
                    mt >= self.faults.die_at and self.job is not None:
                log.warning("fault: dying at mission time %.1f s", mt)
                os.kill(os.getpid(), signal.SIGKILL)
            stalled = self._stalled(mt)
            if stalled != self.stalled:
                self.stalled = stalled
                log.warning("fault: %s at mission time %.1f s",
                            "not answering" if stalled else "answering again", mt or 0.0)
            if stalled:
                time.sleep(0.02)
                continue
            for m in self.link.commands(self):
                self.take(m)
            self.advance(now)
            if now >= next_state:
                next_state = now + 1.0 / c.state_hz
                self._say_state()
            if now >= next_beat:
                next_beat = now + 1.0 / c.heartbeat_hz
                self._beat()
            if c.idle_exit is not None and self.job is None and \
                    time.monotonic() - self.last_command > c.idle_exit:
                log.info("no command for %g s: leaving", c.idle_exit)
                return
            time.sleep(0.02)

    def run(self) -> int:
        terminate_on_sigterm()
        try:
            self.open()
            self.loop()
            return Exit.OK
        finally:
            if self.node is not None:
                self.node.close()


def cmd_controller(config: ControllerConfig) -> int:
    try:
        return Controller(config).run()
    except ValueError as exc:
        print(f"mrplan controller: {exc}", file=sys.stderr)
        return Exit.INPUT
