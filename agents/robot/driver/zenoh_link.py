"""``--driver zenoh``: the robot's end of the driver protocol (docs/robots.md).

Commands go out on ``robots/<id>/driver/command`` (a ``drive`` message, signed by the robot
when the team signs); the controller answers on ``.../driver/events``, says its state on
``.../driver/state`` (5 Hz), its heartbeat on ``.../driver/heartbeat`` (4 Hz) and holds a
liveliness token on ``.../driver/alive``. What comes back is checked before it is used:

* only this robot's controller may speak (signed: the envelope's signer, and the role and
  key checks of ``transport.envelope``; unsigned: the ``sender`` field): anything else on
  these keys is dropped and counted (``wrong_key``), never taken as an event;
* an event must name the command in flight (a fresh id per command: another command's or a
  replayed event matches nothing) and make sense (``finished`` after ``started``);
  nonsense fails the command with the reason, as a refusal does;
* a command that has no valid answer within :data:`ANSWER_S` wall seconds fails (``no
  answer``): a controller that answers garbage, or none, is a failure, never a wait;
* the controller is *alive* while its token is there and its heartbeat (or state) came
  within the lease (``lease_s``, the Zenoh lease by default). Not alive: the executor
  treats the robot as frozen (``agents.robot.execute``).

Times: an event's ``stamp`` is the controller's wall clock; it becomes mission time on the
plan's clock, never later than the robot's own clock nor earlier than the command.
"""

from __future__ import annotations

import logging
import math
import secrets
import time
from dataclasses import dataclass
from typing import Any

from mission.clock import MissionClock
from transport.driver_msgs import DriveMsg
from transport.identity import controller_id

from . import DriverEvent, DriverState, Step

log = logging.getLogger("mrplan.robot")

#: a command with no valid answer from the controller this long (wall seconds) fails
ANSWER_S = 3.0
#: heartbeats and states kept waiting between two polls
BOX = 16


def _xy(xy: tuple[float, float] | None) -> list[float] | None:
    return None if xy is None else [xy[0], xy[1]]


@dataclass
class _Sent:
    command: str
    step: Step
    sent_t: float
    sent_wall: float
    accepted: bool = False
    started: bool = False
    done: bool = False


class ZenohDriver:
    """The zenoh driver of robot ``rid`` over the robot's own session ``node``; ``clock``:
    the mission clock (or its origin and speed-up); ``speed_mps``: the robot's speed."""

    name = "zenoh"

    def __init__(self, node: Any, rid: str, clock: MissionClock | tuple[float, float],
                 speed_mps: float,
                 lease_s: float = 1.0) -> None:
        self.node = node
        self.rid = rid
        self.ctl = controller_id(rid)
        self.clock = clock if isinstance(clock, MissionClock) else MissionClock(*clock)
        self.speedup = self.clock.speedup
        self.speed = float(speed_mps)
        self.lease_s = lease_s
        self.token = False
        self.heard: float | None = None
        self.cur: _Sent | None = None
        self.last = DriverState(alive=False)
        #: messages on these keys from anyone but this robot's controller
        self.forged = 0
        self.events_taken = 0
        self.poses = 0
        self._open()

    def _open(self) -> None:
        """The protocol's keys (a subclass speaks it on others)."""
        k, rid = self.node.keys, self.rid
        self.cmd_key = k.driver(rid, "command")
        self.events_box = self.node.inbox(k.driver(rid, "events"), ("driver_event",), size=256,
                                          filtered=False, any_run=True)
        self.state_box = self.node.inbox(k.driver(rid, "state"), ("driver_state",), size=BOX,
                                         filtered=False, any_run=True)
        self.beat_box = self.node.inbox(k.driver(rid, "heartbeat"), ("heartbeat",), size=BOX,
                                        filtered=False, any_run=True)
        self.token_watch = self.node.watch(k.driver(rid, "alive"))

    # ------------------------------------------------------------------ commands

    def _mission(self, stamp: float, now: float) -> float:
        return min(self.clock.at(stamp), now)

    def _send(self, msg: DriveMsg) -> None:
        self.node.publish(self.cmd_key, msg, block=True)

    def start(self, step: Step, now: float) -> str:
        cid = secrets.token_hex(8)
        self.cur = _Sent(cid, step, now, time.monotonic())
        self._send(DriveMsg(sender=self.rid, mission_id=self.node.mission_id,
                            seq=self.node.next_seq(), command="start", id=cid,
                            action=step.action, step=step.kind, place=step.place,
                            place_xy=_xy(step.place_xy), target=step.target,
                            target_xy=_xy(step.target_xy), expected_s=round(step.expected_s, 6),
                            time_scale=self.speedup, mission_t=round(now, 6),
                            speed_mps=self.speed, params=dict(step.params)))
        return cid

    def cancel(self, command: str, now: float) -> None:
        if self.cur is not None and self.cur.command == command:
            self.cur = None
        self._send(DriveMsg(sender=self.rid, mission_id=self.node.mission_id,
                            seq=self.node.next_seq(), command="cancel", id=command,
                            mission_t=round(now, 6), time_scale=self.speedup))

    # ------------------------------------------------------------------ answers

    def _mine(self, m: Any) -> bool:
        if m.sender == self.ctl:
            return True
        self.forged += 1
        self.node.codec._drop("wrong_key", f"{m.kind} from {m.sender} on {self.rid}'s driver")
        log.warning("dropped a %s from %s on my driver's keys (not my controller %s)",
                    m.kind, m.sender, self.ctl)
        return False

    def _incoming(self) -> tuple[int, list[Any], list[Any]]:
        """What came from my controller since the last poll: heartbeats (how many), states
        and events (an event may be a text: garbage that was meant as one, and why)."""
        for key, alive in self.token_watch.drain():
            self.token = alive
            if not alive:
                log.warning("my controller's token %s is gone", key)
        beats = sum(1 for m in self.beat_box.drain() if self._mine(m))
        states = [m for m in self.state_box.drain() if self._mine(m)]
        events = [m for m in self.events_box.drain() if self._mine(m)]
        return beats, states, events

    def poll(self, now: float) -> list[DriverEvent]:
        beats, states, events = self._incoming()
        if beats or states:
            self.heard = time.monotonic()
        for m in states:
            self._take_state(m)
        out: list[DriverEvent] = []
        for m in events:
            if isinstance(m, str):  # garbage on the events' key: the command fails at once
                c = self.cur
                if c is not None:
                    self.cur = None
                    out.append(DriverEvent(c.command, "failed", now, m))
                continue
            self.heard = time.monotonic()
            ev = self._take_event(m, now)
            if ev is not None:
                out.append(ev)
        c = self.cur
        if c is not None and not c.accepted and time.monotonic() - c.sent_wall > ANSWER_S:
            self.cur = None
            out.append(DriverEvent(c.command, "failed", now,
                                   f"no answer from the driver within {ANSWER_S:g} s"))
        return out

    def _take_state(self, m: Any) -> None:
        pose = None if m.pose is None else (m.pose[0], m.pose[1], m.pose[2])
        if pose is not None and not all(math.isfinite(v) for v in pose):
            pose = None
        if pose is not None:
            self.poses += 1
        self.last = DriverState(pose=pose, ready=m.ready, battery=m.battery, error=m.error,
                                alive=True, status=m.status)

    def _take_event(self, m: Any, now: float) -> DriverEvent | None:
        """The protocol's event as the executor's, or None (another command's: ignored)."""
        c = self.cur
        if c is None or m.command != c.command:
            log.debug("driver event for command %s, not the one in flight: ignored",
                      m.command)
            return None
        t = max(self._mission(m.stamp, now), c.sent_t)
        self.events_taken += 1
        ev = m.event
        if ev == "accepted":
            c.accepted = True
            return DriverEvent(c.command, "accepted", t)
        if ev == "progress":
            return DriverEvent(c.command, "progress", t, fraction=m.fraction)
        c.accepted = True
        if ev == "started":
            if c.started:
                return None  # a repeat
            c.started = True
            return DriverEvent(c.command, "started", t)
        self.cur = None
        if ev == "finished" and not c.started:
            return DriverEvent(c.command, "failed", t, "the driver said finished before "
                               "started (nonsense: the command fails)")
        return DriverEvent(c.command, ev, t, m.reason if ev == "failed" else "")

    def state(self) -> DriverState:
        fresh = self.heard is not None and time.monotonic() - self.heard <= self.lease_s
        self.last.alive = self.token and fresh
        return self.last

    def close(self) -> None:
        c = self.cur
        if c is not None:
            try:
                self.cancel(c.command, 0.0)
            except Exception:  # the session may be closing
                pass
