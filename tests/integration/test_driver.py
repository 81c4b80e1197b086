"""Robots in the loop (``mrplan run --execute --driver zenoh``): every robot process drives a
separate controller process (``mrplan controller``) over the driver protocol
(docs/robots.md), with real processes and real signals.

Three runs of greenhouse setup 4 at a high speed-up, each shared by the tests below it:

* *noisy*: ``--noise 0.2``, the controller of arm-1 refuses its first action, ugv-1's stops
  answering for a while mid-action (and answers again), and this test process, holding
  mm-1's controller's key, forges a ``finished`` for a command of ugv-1's;
* *killed*: ugv-1's controller dies (SIGKILL) mid-action;
* *ros2*: ``--driver ros2``, the same protocol as ROS 2 messages on the keys
  zenoh-bridge-ros2dds gives the driver node's topics (``ugv_1/driver/command``, ...), each
  robot's controller ``mrplan controller --ros2``, with ``--noise 0.1``.

Waits are on the processes, never fixed sleeps; ports are free ones; every process group is
killed at teardown."""

from __future__ import annotations

import json
import re
import subprocess
import threading
import time
from collections.abc import Iterator
from datetime import datetime
from pathlib import Path
from typing import Any

import msgpack
import pytest
from procutil import Procs, free_port, greenhouse_export
from test_execution import assert_done_once
from test_faults import assert_clean_logs, logs_text
from validator import check_plan

from transport.teamkeys import write_signing_keys

MID = "greenhouse-4"
ROBOTS = ["ugv-1", "mm-1", "arm-1"]
RUN_TIMEOUT = 240
LEASE_S = 1.0


class Watch:
    """A session of this test process in the run: it records every driver state it hears
    (pose, status, command) and, holding mm-1's controller's key, forges a ``finished`` for
    the first work command it sees ugv-1's robot send."""

    def __init__(self, ep: str, keys: Path) -> None:
        from transport.config import SessionSettings
        from transport.identity import load_identity
        from transport.node import Node

        me = "mm-1.controller"
        self.node = Node(SessionSettings(listen=["tcp/127.0.0.1:0"], connect=[ep]), me, MID,
                         identity=load_identity(keys / "team.json", keys / f"{me}.key", me),
                         warn_connect=False)
        self.lock = threading.Lock()
        self.states: list[tuple[float, str, dict[str, Any]]] = []
        self.forged: dict[str, Any] | None = None
        s = self.node.session
        k = self.node.keys
        self.subs = [s.declare_subscriber(f"{k.prefix}/robots/*/driver/state", self._state),
                     s.declare_subscriber(k.driver("ugv-1", "command"), self._command)]

    @staticmethod
    def _body(payload: bytes) -> dict[str, Any] | None:
        from transport.envelope import _parse

        head = _parse(payload)
        if head is None:
            return None
        body = msgpack.unpackb(head[4], raw=False)
        return body if isinstance(body, dict) else None

    def _state(self, sample: Any) -> None:
        body = self._body(sample.payload.to_bytes())
        if body is not None:
            with self.lock:
                self.states.append((time.time(), str(sample.key_expr), body))

    def _command(self, sample: Any) -> None:
        body = self._body(sample.payload.to_bytes())
        if body is None or body.get("step") != "work" or self.forged is not None:
            return
        self.forged = body
        threading.Thread(target=self._forge, args=(body,), daemon=True).start()

    def _forge(self, body: dict[str, Any]) -> None:
        from transport.driver_msgs import DriverEventMsg

        events = self.node.keys.driver("ugv-1", "events")
        for sender in ("mm-1.controller", "ugv-1.controller"):  # own name, then ugv-1's
            self.node.publish(events, DriverEventMsg(
                sender=sender, mission_id=MID, seq=self.node.next_seq(),
                command=body["id"], action=body["action"], event="finished",
                stamp=time.time()), block=True)

    def close(self) -> None:
        for sub in self.subs:
            sub.undeclare()
        self.node.close()


class BridgeWatch:
    """A plain Zenoh session in a ``--driver ros2`` run, as a ROS 2 tool behind the bridge
    would be: it counts the CDR payloads on each robot's bridge keys (``ugv_1/driver/...``).
    It listens on ``ep`` and the run's processes connect to it (``mrplan run --connect``): in
    the mesh from the first message on, however late its own connection attempts would be."""

    def __init__(self, ep: str) -> None:
        import zenoh

        from transport.config import SessionSettings, make_config

        self.ep = ep
        self.session = zenoh.open(make_config(SessionSettings(listen=[ep])))
        self.lock = threading.Lock()
        self.seen: dict[str, int] = {}
        self.sub = self.session.declare_subscriber("*/driver/*", self._sample)

    def _sample(self, sample: Any) -> None:
        with self.lock:
            key = str(sample.key_expr)
            self.seen[key] = self.seen.get(key, 0) + 1

    def close(self) -> None:
        self.sub.undeclare()
        self.session.close()


def _run(procs: Procs, tmp: Path, speedup: float, *extra: str, watch: bool = False,
         driver: str = "zenoh") -> tuple[dict[str, Any], Any]:
    """``mrplan run greenhouse --setup 4 --execute --driver zenoh ...`` to its end (status
    0): its final plan, and the watch that ran beside it (``--driver ros2``: a
    :class:`BridgeWatch`)."""
    keys = tmp / "keys"
    write_signing_keys(keys, ROBOTS, MID)
    out, logs = tmp / "plan.json", tmp / "logs"
    procs.pid_files.append(logs / "pids.json")
    ep = f"tcp/127.0.0.1:{free_port()}"
    w: Any = None
    if watch:
        w = Watch(ep, keys) if driver == "zenoh" else BridgeWatch(f"tcp/127.0.0.1:{free_port()}")
    if isinstance(w, BridgeWatch):
        extra = (*extra, "--connect", w.ep)
    try:
        p = procs.start("run", "run", "greenhouse", "--setup", "4", "--time-limit", "2",
                        "--execute", "--speedup", str(speedup), "--replan-time", "0.5",
                        "--no-pictures", "--listen", ep, "--out", str(out), "--logs",
                        str(logs), "--team", str(keys / "team.json"), "--driver", driver,
                        *extra)
        try:
            rc = p.wait(timeout=RUN_TIMEOUT)
        except subprocess.TimeoutExpired:
            raise AssertionError(f"mrplan run did not end\n{logs_text(tmp)}") from None
    finally:
        if w is not None:
            w.close()
    assert rc == 0, logs_text(tmp)
    assert_clean_logs(tmp)
    return json.loads(out.read_text()), w


@pytest.fixture(scope="module")
def noisy(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[dict[str, Any], Watch, Path]]:
    tmp = tmp_path_factory.mktemp("noisy")
    procs = Procs(tmp)
    try:
        plan, w = _run(procs, tmp, 50, "--noise", "0.2", "--controller-faults",
                       "refuse:arm-1:*,stop:ugv-1@m150-m400", watch=True)
        assert w is not None
        yield plan, w, tmp
    finally:
        procs.kill_all()


@pytest.fixture(scope="module")
def killed(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[dict[str, Any], Path]]:
    tmp = tmp_path_factory.mktemp("killed")
    procs = Procs(tmp)
    try:
        plan, _ = _run(procs, tmp, 100, "--controller-faults", "kill:ugv-1@m200")
        yield plan, tmp
    finally:
        procs.kill_all()


@pytest.fixture(scope="module")
def ros2(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[dict[str, Any], Any, Path]]:
    tmp = tmp_path_factory.mktemp("ros2")
    procs = Procs(tmp)
    try:
        plan, w = _run(procs, tmp, 50, "--noise", "0.1", watch=True, driver="ros2")
        yield plan, w, tmp
    finally:
        procs.kill_all()


def _log(tmp: Path, name: str) -> str:
    return (tmp / "logs" / f"{name}.log").read_text(errors="replace")


def _wall(line: str) -> float:
    """The wall clock (seconds of the day) of a child's log line ``HH:MM:SS.mmm ...``."""
    t = datetime.strptime(line.split(" ", 1)[0], "%H:%M:%S.%f")
    return t.hour * 3600 + t.minute * 60 + t.second + t.microsecond / 1e6


def valid_but_durations(plan: dict[str, Any]) -> list[float]:
    """Every rule of the mission holds in the plan as executed (the independent validator),
    every action done once, but the durations: those are the controllers' (noise, and the
    events' lag: tens of wall milliseconds are mission seconds at these speed-ups). The
    relative differences of the durations from the mission's."""
    ex = assert_done_once(plan)
    impossible = [i["task"] for i in ex.get("impossible") or []]
    lasts = re.compile(r"lasts ([\d.]+) s .* but its duration for robot '[^']+' is ([\d.]+) s")
    off = []
    for p in check_plan(greenhouse_export(4), plan):
        m = lasts.search(p)
        if m:
            off.append(abs(float(m.group(1)) / float(m.group(2)) - 1))
        else:  # a tree line may only name a task the report says is impossible
            assert p.startswith("tree: ") and any(f"'{t}'" in p or f"> {t}(" in p
                                                  for t in impossible), p
    assert ex["rules"]["hold"] is True, ex["rules"]
    return off


def test_noisy_run_ends_valid_with_every_action_done_once(noisy) -> None:  # type: ignore[no-untyped-def]
    plan, _w, tmp = noisy
    off = valid_but_durations(plan)
    # the noise shows, within its bound for most actions (the lag adds to some)
    assert off and max(off) > 0.02 and sorted(off)[len(off) // 2] <= 0.2, off
    ex = plan["execution"]
    redone = {e["action"] for es in ex["executed"].values() for e in es if e["failures"]}
    assert len(redone) <= 3, redone  # the refused one, and what the stall cut short
    durations = ex["durations"]  # learned: actual against planned, per robot and type
    assert set(durations) <= set(ROBOTS) and all(
        t["n"] >= 1 and 0.5 < t["ratio"] < 2 for ts in durations.values() for t in ts.values())
    for rid in ROBOTS:
        assert "READY controller of " + rid in _log(tmp, f"{rid}.controller")


def test_poses_arrive_during_travel(noisy) -> None:  # type: ignore[no-untyped-def]
    _plan, w, _tmp = noisy
    moving: dict[tuple[str, str], set[tuple[float, float]]] = {}
    for _t, key, body in w.states:
        if body.get("status") == "moving" and body.get("pose"):
            x, y = body["pose"][:2]
            moving.setdefault((key, body["command"]), set()).add((round(x, 3), round(y, 3)))
    # some drive was seen at two places or more on its way (5 Hz; a drive lasts a few
    # tenths of a wall second at this speed-up)
    assert max((len(v) for v in moving.values()), default=0) >= 2, moving


def test_a_refused_action_is_reported_failed_and_done_again(noisy) -> None:  # type: ignore[no-untyped-def]
    plan, _w, tmp = noisy
    ex = plan["execution"]
    arm = _log(tmp, "arm-1")
    m = re.search(r"(\S+) failed at [\d.]+ s \(refused: the controller will not do", arm)
    assert m, arm[-3000:]
    action = m.group(1)
    # done again after the refusal (kept in the plan as executed, or in ``dropped`` when a
    # later revision switched its plant to another way)
    entries = {e["action"]: e for es in ex["executed"].values() for e in es}
    entry = entries.get(action) or ex["dropped"][action]
    assert entry["status"] == "done" and entry["failures"] >= 1 and entry["attempts"] >= 2, \
        entry


def test_a_controller_that_stops_answering_is_caught_within_the_lease(noisy) -> None:  # type: ignore[no-untyped-def]
    plan, _w, tmp = noisy
    ex = plan["execution"]
    ctl = next((ln for ln in _log(tmp, "ugv-1.controller").splitlines()
                if "fault: not answering" in ln), None)
    # the stall begins at the first moment from 150 s on with a command in flight: none
    # there is a plan that gave ugv-1 nothing in 150-400 s (said, for the next look)
    assert ctl is not None, (
        "ugv-1's controller never stalled; ugv-1 executed "
        f"{[(e['action'], e['start_s'], e['finish_s']) for e in ex['executed'].get('ugv-1', [])]}"
        f", revisions {[(r['cause'], r.get('at_s')) for r in ex['revisions']]}\n"
        f"{_log(tmp, 'ugv-1.controller')[-3000:]}")
    robot = next(ln for ln in _log(tmp, "ugv-1").splitlines()
                 if "my driver stopped answering" in ln)
    caught = _wall(robot) - _wall(ctl)
    assert 0 < caught <= LEASE_S + 1.0, (ctl, robot)
    causes = [r["cause"] for r in ex["revisions"]]
    assert "lost ugv-1" in causes, causes
    # it answered again, and its robot came back into the plan
    assert "my driver answers again" in _log(tmp, "ugv-1")
    assert "back ugv-1" in causes, causes


def test_a_forged_driver_event_is_dropped(noisy) -> None:  # type: ignore[no-untyped-def]
    plan, w, tmp = noisy
    assert w.forged is not None, "no work command of ugv-1 seen"
    ugv = _log(tmp, "ugv-1")
    assert "dropped a driver_event from mm-1.controller on my driver's keys" in ugv, ugv[-3000:]
    # the one signed by mm-1.controller in ugv-1.controller's name: not even decoded
    action = w.forged["action"]
    assert f"{action}: finished at" not in ugv  # no finish was ever taken too soon
    ex = plan["execution"]
    done = {e["action"]: e for es in ex["executed"].values() for e in es}
    dropped = {d["action"] if isinstance(d, dict) else d for d in ex.get("dropped") or []}
    assert action in done or action in dropped, (action, sorted(done))


def test_a_controller_killed_mid_action_gives_a_revision_the_survivors_finish(killed) -> None:  # type: ignore[no-untyped-def]
    plan, tmp = killed
    valid_but_durations(plan)
    ex = plan["execution"]
    assert "fault: dying at mission time" in _log(tmp, "ugv-1.controller")
    assert "my controller's token" in _log(tmp, "ugv-1")
    rev = ex["revisions"][0]
    assert rev["cause"] == "lost ugv-1" and rev["alive"] == ["mm-1", "arm-1"], rev
    assert plan["roster"] == ["mm-1", "arm-1"]
    assert all(e["finish_s"] <= rev["at_s"] + 1e-6 for e in ex["executed"]["ugv-1"])


def test_ros2_driver_run_ends_valid_with_every_action_done_once(ros2) -> None:  # type: ignore[no-untyped-def]
    plan, w, tmp = ros2
    off = valid_but_durations(plan)
    assert off and max(off) > 0.01, off  # the controllers' noise shows
    assert plan["execution"]["durations"]  # learned from the ROS 2 driver's events
    # every robot's commands and its controller's answers went on the bridge's keys, as CDR
    for rid in ROBOTS:
        ns = rid.replace("-", "_")
        for what in ("command", "events", "state", "pose", "heartbeat"):
            assert w.seen.get(f"{ns}/driver/{what}", 0) >= 1, (rid, what, w.seen)
        assert "READY controller of " + rid in _log(tmp, f"{rid}.controller")
        assert ", ros2, zid" in _log(tmp, f"{rid}.controller")
        assert "dropped a payload" not in _log(tmp, rid)
    assert min(w.seen[f"{r.replace('-', '_')}/driver/pose"] for r in ROBOTS) >= 5, w.seen
