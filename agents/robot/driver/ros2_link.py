"""``--driver ros2``: the driver protocol as ROS 2 messages for zenoh-bridge-ros2dds
(docs/robots.md).

The same commands, events and states as ``--driver zenoh`` (:mod:`.zenoh_link`, whose
checks and timing it keeps: one command in flight, an answer within ``ANSWER_S``, events
of that command only, ``finished`` only after ``started``), but on the keys the bridge gives
the ROS 2 driver node's topics (:func:`.ros2_wire.keys_of`: ``ugv_1/driver/command``, ...) and
as CDR of the declared types (:mod:`.ros2_cdr`), signed in the message in a signed team
(:mod:`.ros2_wire`). What comes back:

* garbage on ``driver/events`` (not a ``DriverEvent``, or one whose fields break the
  protocol's bounds) fails the command in flight at once with the reason; garbage on the
  other topics is dropped and counted (``garbage``), as are payloads too large
  (``too_large``);
* a message not signed by the robot's controller (signed team) is dropped and counted
  (``wrong_key``), logged; a replayed one (a stamp not after the last) too (``replay``);
* the controller is *alive* while its status (signed team) or its heartbeat or status
  (unsigned) came within the lease: the bridge holds no mrplan liveliness token.
"""

from __future__ import annotations

import json
import logging
import time
from typing import Any

from pydantic import ValidationError

from transport.driver_msgs import DriveMsg, DriverStateMsg

from . import DriverState
from . import ros2_cdr as C
from .ros2_wire import Ros2Wire, WireError, keys_of
from .zenoh_link import BOX, ZenohDriver

log = logging.getLogger("mrplan.robot")

#: samples each subscriber keeps between two polls
RINGS = {"events": 256, "state": BOX, "pose": BOX, "heartbeat": BOX}
#: a dropped payload is logged at most this often per key (wall seconds)
SAY_S = 2.0


def bad_fields(exc: ValidationError) -> str:
    """A pydantic error as one short line: each field and what is wrong with it."""
    return "; ".join(f"{'.'.join(str(x) for x in e['loc'])}: {e['msg']}"
                     for e in exc.errors()[:4])


class Ros2Driver(ZenohDriver):
    """The ros2 driver of robot ``rid`` over the robot's session ``node`` (as
    :class:`.zenoh_link.ZenohDriver`)."""

    name = "ros2"

    def _open(self) -> None:
        import zenoh

        node = self.node
        signed = node.signed
        team = signed.identity.team if signed is not None else None
        ctl = team.controllers.get(self.rid) if team is not None else None
        if signed is not None and ctl is None:
            raise ValueError(f"--driver ros2: the team has no controller key for {self.rid}")
        self.wire = Ros2Wire(signed.identity if signed is not None else None,
                             ctl.key if ctl is not None else None, self.ctl)
        self.keys = keys_of(self.rid)
        self.cmd_key = self.keys["command"]
        self.pub = node.session.declare_publisher(
            self.cmd_key, congestion_control=zenoh.CongestionControl.BLOCK,
            encoding=zenoh.Encoding.APPLICATION_CDR)
        self.subs = {what: node.session.declare_subscriber(
            self.keys[what], zenoh.handlers.RingChannel(n)) for what, n in RINGS.items()}
        self.pose: tuple[float, float, float] | None = None
        self.dropped: dict[str, int] = {}
        self._said: dict[str, float] = {}

    def _send(self, msg: DriveMsg) -> None:
        payload = self.wire.seal(self.cmd_key, "mrplan_msgs/msg/DriveCommand",
                                 C.drive_command(msg), msg.t)
        self.pub.put(payload)
        self.node.traffic.msgs_out += 1
        self.node.traffic.bytes_out += len(payload)

    def _drop(self, what: str, err: WireError) -> None:
        reason = "wrong_key" if err.reason == "forged" else err.reason
        self.dropped[reason] = self.dropped.get(reason, 0) + 1
        if err.reason == "forged":
            self.forged += 1
        self.node.codec._drop(reason, err.detail)
        now = time.monotonic()
        if now - self._said.get(what, -SAY_S) >= SAY_S:
            self._said[what] = now
            log.warning("dropped a payload on my driver's %s: %s", what, err.detail)

    def _samples(self, what: str) -> list[dict[str, Any]]:
        """The messages on ``what``'s key since the last poll, checked (others dropped;
        garbage on events kept as a :class:`WireError` for :meth:`_incoming`)."""
        out: list[Any] = []
        key, handler = self.keys[what], self.subs[what].handler
        while True:
            s = handler.try_recv()
            if s is None:
                return out
            payload = s.payload.to_bytes()
            self.node.traffic.msgs_in += 1
            self.node.traffic.bytes_in += len(payload)
            try:
                out.append(self.wire.open(key, what, payload))
            except WireError as err:
                self._drop(what, err)
                if what == "events" and err.reason in ("garbage", "too_large"):
                    out.append(err)

    def _incoming(self) -> tuple[int, list[Any], list[Any]]:
        for p in self._samples("pose"):
            try:
                self.pose = C.planar(p)
            except C.CdrError as exc:
                self._drop("pose", WireError("garbage", f"{self.keys['pose']}: {exc}"))
                continue
            self.poses += 1
        beats = len(self._samples("heartbeat"))
        if self.wire.signed:  # a heartbeat carries no signature: the signed status counts
            beats = 0
        states = [m for m in (self._state(v) for v in self._samples("state")) if m is not None]
        events = [self._event(v) for v in self._samples("events")]
        return beats, states, events

    def _state(self, v: dict[str, Any]) -> DriverStateMsg | None:
        try:
            return DriverStateMsg(
                sender=self.ctl, mission_id=self.node.mission_id,
                pose=None if self.pose is None else list(self.pose), ready=v["ready"],
                battery=None if v["battery"] < 0 else v["battery"], status=v["status"],
                error=v["error"], command=v["command"], stamp=C.seconds(v["stamp"]))
        except ValidationError as exc:
            self._drop("state", WireError("garbage", f"{self.keys['state']}: a DriverStatus "
                                          f"out of bounds: {bad_fields(exc)}"))
            return None

    def _event(self, v: dict[str, Any] | WireError) -> Any:
        """A ``DriverEvent`` as the protocol's, or the reason it is garbage (a text)."""
        if isinstance(v, WireError):
            return f"garbage from the driver: {v.detail}"
        try:
            return C.driver_event(v, self.ctl, self.node.mission_id)
        except ValidationError as exc:
            why = f"{self.keys['events']}: a DriverEvent out of bounds: {bad_fields(exc)}"
            self._drop("events", WireError("garbage", why))
            return f"garbage from the driver: {why}"

    def _take_state(self, m: Any) -> None:
        super()._take_state(m)
        self.poses -= m.pose is not None  # counted when the pose came

    def state(self) -> DriverState:
        fresh = self.heard is not None and time.monotonic() - self.heard <= self.lease_s
        self.last.alive = fresh
        if self.pose is not None:
            self.last.pose = self.pose
        return self.last

    def close(self) -> None:
        super().close()
        for sub in self.subs.values():
            try:
                sub.undeclare()
            except Exception:  # the session may be closing
                pass
        try:
            self.pub.undeclare()
        except Exception:
            pass


def command_of(v: dict[str, Any], robot_id: str, mission_id: str) -> DriveMsg:
    """A ``DriveCommand`` as the protocol's ``drive`` (ValidationError, or ValueError for
    parameters that are not a JSON object)."""
    try:
        params = json.loads(v["params_json"]) if v["params_json"] else {}
    except ValueError:
        raise ValueError("params_json: not JSON") from None
    if not isinstance(params, dict):
        raise ValueError("params_json: not a JSON object")
    return DriveMsg(sender=robot_id, mission_id=mission_id, t=C.seconds(v["stamp"]),
                    command=v["command"], id=v["id"], action=v["action"], step=v["step"],
                    place=v["place"],
                    place_xy=[v["place_x"], v["place_y"]] if v["has_place_xy"] else None,
                    target=v["target"],
                    target_xy=[v["target_x"], v["target_y"]] if v["has_target_xy"] else None,
                    expected_s=v["expected_s"], time_scale=v["time_scale"],
                    mission_t=v["mission_t"], speed_mps=v["speed_mps"], params=params)
