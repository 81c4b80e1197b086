"""``--driver ros2``'s wire (``agents.robot.driver.ros2_wire``, ``ros2_link``): the keys
zenoh-bridge-ros2dds gives the driver's topics, the signature carried in the message, and
what bad payloads become: refused by name, and on the events' key a failed command with the
reason (two real Zenoh sessions on loopback for the robot's end; about 1 s)."""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from procutil import free_port, wait_until

from agents.robot.driver import Step
from agents.robot.driver import ros2_cdr as C
from agents.robot.driver.ros2_wire import (
    Ros2Wire,
    WireError,
    bridge_key,
    check_namespaces,
    keys_of,
    ros_namespace,
)
from transport.identity import load_identity
from transport.teamkeys import write_signing_keys

MID = "m"
ROBOTS = ["ugv-1", "mm-1"]
EVENT = "mrplan_msgs/msg/DriverEvent"
STATUS = "mrplan_msgs/msg/DriverStatus"


def test_a_robot_id_becomes_a_ros_namespace() -> None:
    assert ros_namespace("ugv-1") == "/ugv_1"
    assert ros_namespace("arm_2") == "/arm_2"
    assert ros_namespace("a--b.c") == "/a_b_c"
    assert ros_namespace("-x-") == "/x"
    assert ros_namespace("1st") == "/r_1st"
    assert check_namespaces(["ugv-1", "mm-1"]) == []
    assert check_namespaces(["ugv-1", "ugv_1"]) == [
        "robots 'ugv-1' and 'ugv_1' would share the ROS namespace /ugv_1"]


def test_a_topic_is_its_bare_name_under_the_bridges_namespace() -> None:
    # as zenoh-bridge-ros2dds routes them: no leading '/', the namespace in front, also of
    # an absolute topic name; no namespace ("/"): the bare name
    assert bridge_key("/ugv_1", "/driver/command") == "ugv_1/driver/command"
    assert bridge_key("/ugv_1", "driver/events") == "ugv_1/driver/events"
    assert bridge_key("/", "/chatter") == "chatter"
    assert bridge_key("/fleet/ugv_1", "/tf") == "fleet/ugv_1/tf"
    with pytest.raises(ValueError, match="empty"):
        bridge_key("/ugv_1", "/")
    assert keys_of("mm-1") == {"command": "mm_1/driver/command", "events": "mm_1/driver/events",
                               "state": "mm_1/driver/state", "pose": "mm_1/driver/pose",
                               "heartbeat": "mm_1/driver/heartbeat"}


@pytest.fixture(scope="module")
def keys(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("keys")
    write_signing_keys(d, ROBOTS, MID)
    return d


def _identity(keys: Path, me: str) -> Any:
    return load_identity(keys / "team.json", keys / f"{me}.key", me)


def _event(cid: str, event: str) -> dict[str, Any]:
    return {"command": cid, "action": "a", "event": event, "fraction": -1.0, "reason": ""}


def test_a_signed_message_is_taken_from_its_sender_on_its_key_once(keys: Path) -> None:
    ctl = _identity(keys, "ugv-1.controller")
    other = _identity(keys, "mm-1.controller")
    peer = ctl.team.controllers["ugv-1"].key
    k = keys_of("ugv-1")
    sender = Ros2Wire(ctl, peer, "ugv-1.controller")
    robot = Ros2Wire(None, peer, "ugv-1.controller")
    payload = sender.seal(k["events"], EVENT, _event("c1", "started"), 100.0)
    v = robot.open(k["events"], "events", payload)
    assert v["event"] == "started" and len(v["signature"]) == 64
    with pytest.raises(WireError, match="not after") as err:  # the same bytes again
        robot.open(k["events"], "events", payload)
    assert err.value.reason == "replay"
    # another controller's key; ugv-1's own message moved to another key; a byte changed
    forged = Ros2Wire(other, None, "").seal(k["events"], EVENT, _event("c1", "finished"), 200)
    moved = sender.seal(keys_of("mm-1")["events"], EVENT, _event("c1", "finished"), 201)
    good = sender.seal(k["events"], EVENT, _event("c1", "finished"), 202)
    tampered = good.replace(b"finished", b"failed\x00\x00")
    for bad, key in ((forged, k["events"]), (moved, k["events"]), (tampered, k["events"])):
        with pytest.raises(WireError, match="not signed by ugv-1.controller") as err:
            robot.open(key, "events", bad)
        assert err.value.reason == "forged"
    assert robot.open(k["events"], "events", good)["event"] == "finished"
    # stamps sent on one key always increase, however the clock says
    a = sender.seal(k["state"], STATUS, {"ready": True, "battery": -1.0, "status": "idle",
                                         "error": "", "command": ""}, 5.0)
    b = sender.seal(k["state"], STATUS, {"ready": True, "battery": -1.0, "status": "idle",
                                         "error": "", "command": ""}, 5.0)
    assert C.seconds(robot.open(k["state"], "state", b)["stamp"]) > \
        C.seconds(C.decode(STATUS, a)["stamp"])


def test_unsigned_the_schema_only_and_bad_bytes_refused_by_name() -> None:
    k = keys_of("ugv-1")["events"]
    w = Ros2Wire(None, None, "ugv-1.controller")
    payload = w.seal(k, EVENT, _event("c1", "accepted"), 1.0)
    assert w.open(k, "events", payload)["signature"] == b""
    assert w.open(k, "events", payload + b"\x00\x00")["event"] == "accepted"  # padding
    cases = {b"": "encapsulation header missing", b"\x00\x01\x00\x00\x07": "ends at byte",
             b"\x01\x00\x00\x00" + payload[4:]: "not little-endian",
             payload[:-3]: "ends at byte", payload + b"junk": "4 bytes after the message",
             payload + b"\x00" * 5000: "too_large"}
    for bad, why in cases.items():
        with pytest.raises(WireError) as err:
            w.open(k, "events", bad)
        assert why in f"{err.value.reason} {err.value.detail}", (bad[:16], err.value.detail)
        assert err.value.reason in ("garbage", "too_large")


def test_mutated_payloads_are_refused_or_taken_never_a_crash(keys: Path) -> None:
    """Seeded mutations of every topic's valid payload (bytes changed, cut, added): each is
    a WireError naming a reason, or a message; and a taken event or status is then checked
    against the protocol's bounds (ValidationError) as the robot does."""
    import numpy as np
    from pydantic import ValidationError

    rng = np.random.default_rng(24)
    k = keys_of("ugv-1")
    for signed in (False, True):
        ctl = _identity(keys, "ugv-1.controller") if signed else None
        peer = ctl.team.controllers["ugv-1"].key if ctl is not None else None
        sender = Ros2Wire(ctl, None, "")
        valid = {"events": sender.seal(k["events"], EVENT, _event("c1", "started"), 1.0),
                 "state": sender.seal(k["state"], STATUS, {
                     "ready": True, "battery": 0.5, "status": "idle", "error": "e",
                     "command": ""}, 1.0),
                 "pose": sender.seal(k["pose"], "geometry_msgs/msg/PoseStamped",
                                     C.pose_stamped(1.0, 2.0, 0.3, 1.0), 1.0),
                 "heartbeat": sender.seal(k["heartbeat"], "std_msgs/msg/Header",
                                          {"stamp": C.stamp(1.0), "frame_id": "c1"}, 1.0)}
        reasons: set[str] = set()
        for what, good in valid.items():
            for _ in range(300):
                b = bytearray(good)
                op = rng.integers(3)
                if op == 0:
                    for i in rng.integers(0, len(b), size=rng.integers(1, 4)):
                        b[i] = int(rng.integers(256))
                elif op == 1:
                    del b[int(rng.integers(0, len(b))):]
                else:
                    b += rng.bytes(int(rng.integers(1, 64)))
                robot = Ros2Wire(None, peer, "ugv-1.controller")
                try:
                    v = robot.open(k[what], what, bytes(b))
                except WireError as err:
                    reasons.add(err.reason)
                    continue
                try:
                    if what == "events":
                        C.driver_event(v, "ugv-1.controller", MID)
                    elif what == "pose":
                        C.planar(v)
                except (ValidationError, C.CdrError):
                    reasons.add("bounds")
        assert "garbage" in reasons, reasons
        assert ("forged" in reasons) == signed, reasons


# ---------------------------------------------------------------------------- the robot's end


class Bridge:
    """The ROS 2 side as the robot sees it through the bridge: a plain Zenoh session that
    takes the robot's commands and puts what it is given on the driver's keys."""

    def __init__(self, ep: str, wire: Ros2Wire) -> None:
        import zenoh

        from transport.config import SessionSettings, make_config

        self.session = zenoh.open(make_config(SessionSettings(connect=[ep])))
        self.keys = keys_of("ugv-1")
        self.wire = wire
        self.commands: list[dict[str, Any]] = []
        self.sub = self.session.declare_subscriber(self.keys["command"], self._command)

    def _command(self, sample: Any) -> None:
        self.commands.append(C.decode("mrplan_msgs/msg/DriveCommand",
                                      sample.payload.to_bytes()))

    def put(self, what: str, payload: bytes) -> None:
        self.session.put(self.keys[what], payload)

    def seal(self, what: str, value: dict[str, Any]) -> bytes:
        return self.wire.seal(self.keys[what], C.TOPICS[what][1], value, time.time())

    def close(self) -> None:
        self.sub.undeclare()
        self.session.close()


@pytest.fixture(scope="module")
def ends(keys: Path) -> Iterator[tuple[Any, Bridge]]:
    from agents.robot.driver.ros2_link import Ros2Driver
    from transport.config import SessionSettings
    from transport.node import Node

    ep = f"tcp/127.0.0.1:{free_port()}"
    node = Node(SessionSettings(listen=[ep]), "ugv-1", MID,
                identity=_identity(keys, "ugv-1"), warn_connect=False)
    ctl = _identity(keys, "ugv-1.controller")
    bridge = Bridge(ep, Ros2Wire(ctl, None, ""))
    driver = Ros2Driver(node, "ugv-1", (time.time(), 1.0), 0.5, lease_s=1.0)
    try:
        yield driver, bridge
    finally:
        driver.close()
        bridge.close()
        node.close()


def _start(driver: Any, bridge: Bridge) -> str:
    """A command the bridge has seen (sent again until it is: the routes take a moment)."""
    step = Step("work", "o_A(1.1.0)", "depot", (0.0, 1.0), "ws", (2.0, 1.0), 4.0, 0.0)

    def seen() -> str | None:
        cid = driver.start(step, 0.0)
        return cid if wait_until_quick(lambda: any(c["id"] == cid for c in bridge.commands)) \
            else None
    return str(wait_until(seen, 10, "a command through the bridge"))


def wait_until_quick(fn: Any) -> bool:
    try:
        wait_until(fn, 0.3)
        return True
    except AssertionError:
        return False


def _events_until(driver: Any, bridge: Bridge, what: str, payload: bytes,
                  done: Any) -> list[Any]:
    """Put ``payload`` on ``what`` until ``done(events so far)`` (the subscriber's route
    may not be there at first)."""
    got: list[Any] = []

    def step() -> bool:
        bridge.put(what, payload)
        got.extend(driver.poll(1.0))
        return bool(done(got))
    wait_until(step, 10, f"the driver's answer to a payload on {what}")
    return got


def test_a_forged_event_is_dropped_and_a_signed_one_taken(ends: Any, keys: Path) -> None:
    driver, bridge = ends
    cid = _start(driver, bridge)
    before = driver.forged
    other = Ros2Wire(_identity(keys, "mm-1.controller"), None, "")
    forged = other.seal(bridge.keys["events"], EVENT, _event(cid, "finished"), time.time())
    got = _events_until(driver, bridge, "events", forged, lambda g: driver.forged > before)
    assert got == [] and driver.node.codec.stats.dropped["wrong_key"] >= 1
    for ev in ("accepted", "started", "finished"):
        bridge.put("events", bridge.seal("events", _event(cid, ev)))
    got = []
    wait_until(lambda: got.extend(driver.poll(2.0)) or len(got) >= 3, 10, "three events")
    assert [(e.command, e.event) for e in got] == [(cid, "accepted"), (cid, "started"),
                                                   (cid, "finished")]


def test_signed_a_heartbeat_alone_keeps_nobody_alive(ends: Any) -> None:
    driver, bridge = ends
    driver.heard = None
    header = bridge.seal("heartbeat", {"stamp": C.stamp(time.time()), "frame_id": ""})
    for _ in range(5):
        bridge.put("heartbeat", header)
        driver.poll(3.0)
    assert not driver.state().alive
    status = {"ready": True, "battery": 0.5, "status": "moving", "error": "", "command": ""}
    pose = C.pose_stamped(1.0, 2.0, 0.5, time.time())

    def alive() -> bool:
        bridge.put("pose", bridge.seal("pose", pose))
        bridge.put("state", bridge.seal("state", status))
        driver.poll(3.0)
        return driver.state().alive
    wait_until(alive, 10, "alive by its signed status")
    s = driver.state()
    assert s.status == "moving" and s.battery == 0.5 and s.pose is not None
    assert s.pose[:2] == (1.0, 2.0)


def test_garbage_on_the_events_fails_the_command_with_the_reason(ends: Any) -> None:
    # (the last of the robot's end: garbage put in a loop may still be on its way after)
    driver, bridge = ends
    cid = _start(driver, bridge)
    got = _events_until(driver, bridge, "events", b"\x00\x01\x00\x00garbage", lambda g: g)
    assert [(e.command, e.event) for e in got] == [(cid, "failed")]
    assert got[0].reason.startswith("garbage from the driver: ugv_1/driver/events: not a "
                                    "mrplan_msgs/msg/DriverEvent"), got[0].reason

    def out_of_bounds() -> Any:
        """A DriverEvent whose fields break the protocol's bounds: the same (a command
        failed by garbage still on its way is tried again with another)."""
        cid = _start(driver, bridge)
        bad = bridge.seal("events", dict(_event(cid, "exploded")))
        got = _events_until(driver, bridge, "events", bad, lambda g: g)
        assert [(e.command, e.event) for e in got] == [(cid, "failed")], got
        return got[0] if "out of bounds: event:" in got[0].reason else None
    ev = wait_until(out_of_bounds, 20, "an out-of-bounds event failing its command")
    assert ev.reason.startswith("garbage from the driver: ugv_1/driver/events: a DriverEvent "
                                "out of bounds: event: Input should be"), ev.reason


# ---------------------------------------------------------------------------- the controller's end


def test_the_controller_answers_a_bad_command_and_drops_a_forged_one(keys: Path) -> None:
    import zenoh

    from agents.config import ControllerConfig, TransportConfig
    from agents.controller import Controller
    from transport.config import SessionSettings, make_config
    from transport.driver_msgs import DriveMsg

    ep = f"tcp/127.0.0.1:{free_port()}"
    robot = zenoh.open(make_config(SessionSettings(listen=[ep])))
    k = keys_of("ugv-1")
    events: list[dict[str, Any]] = []
    sub = robot.declare_subscriber(k["events"], lambda s: events.append(
        C.decode(EVENT, s.payload.to_bytes())))
    ctl = Controller(ControllerConfig("ugv-1", MID, TransportConfig(
        listen=("tcp/127.0.0.1:0",), connect=(ep,), team=str(keys / "team.json"),
        key=str(keys / "ugv-1.controller.key")), ros2=True))
    try:
        ctl.open()
        mine = Ros2Wire(_identity(keys, "ugv-1"), None, "")
        theirs = Ros2Wire(_identity(keys, "mm-1"), None, "")

        def command(wire: Ros2Wire, cid: str, **change: Any) -> bytes:
            v = C.drive_command(DriveMsg(sender="ugv-1", mission_id=MID, command="start",
                                         id=cid, action="a", step="work", expected_s=1.0,
                                         time_scale=10.0))
            return wire.seal(k["command"], "mrplan_msgs/msg/DriveCommand", dict(v, **change),
                             time.time())

        def taken(payload: bytes, done: Any) -> list[Any]:
            got: list[Any] = []

            def step() -> bool:
                robot.put(k["command"], payload)
                got.extend(ctl.link.commands(ctl))
                return bool(done(got))
            wait_until(step, 10, "the controller's answer")
            return got

        # breaks the bounds (a step the protocol has not): answered failed, with the reason
        assert taken(command(mine, "c1", step="fly"), lambda g: events) == []
        assert events[0]["command"] == "c1" and events[0]["event"] == "failed"
        assert events[0]["reason"].startswith("refused: a bad command (step:"), events[0]
        assert len(events[0]["signature"]) == 64
        # signed by another robot: dropped, counted
        drops = ctl.node.codec.stats.dropped
        n = drops["wrong_key"]
        assert taken(command(theirs, "c2"), lambda g: drops["wrong_key"] > n) == []
        got = taken(command(mine, "c3"), lambda g: g)
        assert [(m.sender, m.id, m.step, m.time_scale) for m in got] == [
            ("ugv-1", "c3", "work", 10.0)]
    finally:
        if ctl.node is not None:
            ctl.node.close()
        sub.undeclare()
        robot.close()
