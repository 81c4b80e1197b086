"""The maximum sequence number and floods, on an executing signed run (issue 22 items 2, 4,
7), with real processes and a rogue Zenoh session.

``mrplan run greenhouse --setup 4 --execute`` signs with a team of its own (``--team``), so
that the rogue holds the members' keys. Once the robots execute:

* one event signed by ugv-1's stolen key with sequence 2^63-1 (it used to make every later
  event of ugv-1 an ``old_sequence``): refused (``future_sequence``) by every process, and
  ugv-1 is still heard (its later actions are done and reported);
* floods on ugv-1's events key, of the kinds the cheap checks drop before any signature is
  verified: no envelope (``unsigned``), mm-1's real key on ugv-1's key (``wrong_key``), one
  event of ugv-1's captured and put again (``old_sequence``); and a few claiming ugv-1 with
  a made-up key (``bad_signature``, within the verification budget).

Every one of them is counted, by reason, in plan.json's ``stats.audit`` for the broker and
every robot (for the whole run, not frozen at consensus), the summary line names them, and
the plan as executed is valid by tests/validator.py.
"""

from __future__ import annotations

import json
import subprocess
import time
from pathlib import Path
from typing import Any

import msgpack
import pytest
from procutil import Procs, free_port, greenhouse_export, wait_until
from validator import check_plan

from benchmarks.bench_floods import Rogue
from transport.envelope import MAGIC
from transport.inbox import SHED_WINDOW_S
from transport.messages import Codec, EventMsg
from transport.teamkeys import write_signing_keys

MID = "greenhouse-4"
ROBOTS = ("ugv-1", "mm-1", "arm-1")
#: messages per cheap flood: each under the flood that sheds an inbox (``SHED_AT`` screened
#: out in a second, shown by its own test below), a second apart, so that every process
#: screens and counts them all
N = 150


def _max_sequence_event(rogue: Rogue, run: str) -> bytes:
    """An event of ugv-1's, signed with its stolen key, numbered 2^63-1."""
    c = rogue.codec("ugv-1", "ugv-1", run)
    body = Codec.encode(c, EventMsg(sender="ugv-1", mission_id=MID, event="started",
                                    action="x", mission_t=1.0))
    head = msgpack.packb(["event", "ugv-1", run, 2**63 - 1, body], use_bin_type=True)
    return bytes(MAGIC + head + c.identity.sign(MAGIC + head))


def _attack(rogue: Rogue, p: subprocess.Popen[str], ps: Procs) -> dict[str, Any]:
    """Everything, once the robots execute and ugv-1 has sent an event; what was sent."""
    st = wait_until(lambda: (lambda s: s if s.get("status") == "executing" or p.poll()
                             is not None else None)(rogue.status()), 240, "the execution",
                    ps.logs, poll=0.2)
    assert p.poll() is None, ps.logs()
    wait_until(lambda: rogue.captured or p.poll() is not None, 60, "an event of ugv-1's",
               ps.logs, poll=0.05)
    run = str(st["run"])
    at = float(rogue.status().get("execution", {}).get("mission_t_s", 0.0))
    for _ in range(3):
        rogue.node.session.put(rogue.node.keys.events("ugv-1"), _max_sequence_event(rogue, run))
    sent = {}
    for kind in ("unsigned", "stolen_key", "replay"):
        sent[kind] = rogue.flood(kind, run, N, 0.75)["sent"]
        time.sleep(SHED_WINDOW_S + 0.1)  # a window of its own
    sent["made_up_key"] = rogue.flood("made_up_key", run, 50, 0.5)["sent"]
    return {"sent": sent, "at_mission_s": at}


@pytest.mark.timeout(420)
def test_max_sequence_and_floods_are_refused_counted_and_the_run_valid(
        procs: Procs, tmp_path: Path) -> None:
    keys = write_signing_keys(tmp_path / "keys", ROBOTS, MID)
    ep = f"tcp/127.0.0.1:{free_port()}"
    out, logs = tmp_path / "plan.json", tmp_path / "logs"
    procs.pid_files.append(logs / "pids.json")
    p = procs.start("run", "run", "greenhouse", "--setup", "4", "--time-limit", "2",
                    "--execute", "--speedup", "60", "--listen", ep, "--team",
                    str(keys["team"]), "--logs", str(logs), "--out", str(out),
                    "--no-pictures")
    rogue = Rogue(ep, keys["team"].parent)
    try:
        attack = _attack(rogue, p, procs)
    finally:
        rogue.close()
    assert p.wait(timeout=300) == 0, procs.logs()
    plan = json.loads(out.read_text())
    assert check_plan(greenhouse_export(4), plan) == []
    ex = plan["execution"]
    assert ex["complete"] and ex["not_done"] == [], ex
    # ugv-1 still heard after the maximum sequence number: actions of its done after it
    later = [e for e in ex["executed"]["ugv-1"] if e["finish_s"] > attack["at_mission_s"] + 1]
    assert later, (attack, ex["executed"]["ugv-1"])
    audit = plan["stats"]["audit"]
    sent = attack["sent"]
    for proc in ("broker", *ROBOTS):
        d = audit[proc]["dropped"]
        assert d.get("future_sequence", 0) >= 1, (proc, d)
        # the cheap floods, each counted under its reason (a few may be lost on the way)
        for why, kind in (("unsigned", "unsigned"), ("wrong_key", "stolen_key"),
                          ("old_sequence", "replay")):
            assert d.get(why, 0) >= 0.9 * sent[kind], (proc, why, d, sent)
        assert d.get("bad_signature", 0) + d.get("over_budget", 0) >= 0.9 * sent["made_up_key"]
    assert plan["stats"]["broker"]["decode"].get("unsigned", 0) >= 0.9 * sent["unsigned"]
    assert audit["total_dropped"] >= 4 * 0.9 * sum(sent.values())
    line = next(x for x in procs.log("run").splitlines() if "executed in" in x)
    assert "dropped" in line and "future_sequence" in line and "wrong_key" in line, line
    assert "dropped" in (logs / "broker.log").read_text()  # the periodic drops line


def test_a_full_inbox_counts_its_overflow_and_keeps_every_phase_change(tmp_path: Path) -> None:
    """Two sessions in this process: the broker's control messages (phase changes) are all
    kept however many wait; a robot's elites beyond the inbox's size drop the oldest, counted
    (a 64-slot inbox used to lose them without a trace), the newest kept."""
    from transport.config import SessionSettings
    from transport.identity import load_identity
    from transport.node import Node

    keys = write_signing_keys(tmp_path / "keys", ROBOTS, MID)
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    broker = Node(SessionSettings(listen=[ep]), "broker", MID,
                  identity=load_identity(keys["team"], keys["broker"], "broker"), run="r1")
    ugv = Node(SessionSettings(listen=["tcp/127.0.0.1:0"], connect=[ep]), "ugv-1", MID,
               identity=load_identity(keys["team"], keys["ugv-1"], "ugv-1"), run="r1")
    mm = Node(SessionSettings(listen=["tcp/127.0.0.1:0"], connect=[ep]), "mm-1", MID,
              identity=load_identity(keys["team"], keys["mm-1"], "mm-1"), run="r1")
    try:
        control = ugv.inbox(ugv.keys.control, ("control",), size=2)
        elites = ugv.inbox(ugv.keys.elites("*"), ("elites",), size=4)
        # probes on other keys, declared after the inboxes: once one is heard, the links
        # are up and the inboxes' subscriptions known on the other side
        probes = (ugv.inbox(ugv.keys.exec, ("control",)),
                  ugv.inbox(ugv.keys.repair_elites("*"), ("elites",)))
        wait_until(lambda: _heard(broker, broker.keys.exec, probes[0], _control("probe")),
                   20, "broker -> ugv-1")
        wait_until(lambda: _heard(mm, mm.keys.repair_elites("mm-1"), probes[1],
                                  _elites(-1.0)), 20, "mm-1 -> ugv-1")
        dropped = ugv.codec.stats.dropped["overflow"]
        for i in range(12):
            broker.publish(broker.keys.control, _control(str(i)), block=True)
        for i in range(10):
            mm.publish(mm.keys.elites("mm-1"), _elites(float(i)), block=True)
        wait_until(lambda: ugv.codec.stats.dropped["overflow"] >= dropped + 6, 20,
                   "the overflow")
        got = [m.reason for m in control.drain()]
        assert got == [str(i) for i in range(12)]  # none dropped, in order
        assert [m.best_score for m in elites.drain()] == [6.0, 7.0, 8.0, 9.0]  # the newest
        assert ugv.codec.stats.dropped["overflow"] == dropped + 6
    finally:
        for n in (mm, ugv, broker):
            n.close()


def _control(reason: str) -> Any:
    from transport.messages import ControlMsg

    return ControlMsg(sender="broker", mission_id=MID, command="stop", reason=reason)


def _elites(score: float) -> Any:
    from transport.messages import ElitesMsg

    return ElitesMsg(sender="mm-1", mission_id=MID, best_score=score, elites=[])


def _heard(sender: Any, key: str, box: Any, msg: Any) -> bool:
    """Put ``msg`` from ``sender`` on ``key``; whether ``box`` has anything yet."""
    if box.drain():
        return True
    sender.publish(key, msg)
    return False


def test_unsigned_an_inbox_of_phase_changes_keeps_them_all() -> None:
    """Unsigned (``--unsigned``): nothing tells a phase change from its forgery before
    decoding, so a control inbox keeps every message; an elites inbox drops its oldest."""
    from transport.config import SessionSettings
    from transport.node import Node

    ep = f"tcp/127.0.0.1:{free_port()}"
    broker = Node(SessionSettings(listen=[ep]), "broker", MID)
    ugv = Node(SessionSettings(listen=["tcp/127.0.0.1:0"], connect=[ep]), "ugv-1", MID)
    try:
        control = ugv.inbox(ugv.keys.control, ("control",), size=2)
        elites = ugv.inbox(ugv.keys.elites("*"), ("elites",), size=3)
        probe = ugv.inbox(ugv.keys.exec, ("control",))
        wait_until(lambda: _heard(broker, broker.keys.exec, probe, _control("probe")), 20,
                   "broker -> ugv-1")
        for i in range(12):
            broker.publish(broker.keys.control, _control(str(i)), block=True)
        for i in range(8):  # the broker's session putting elites: what a rogue could
            broker.publish(broker.keys.elites("mm-1"), _elites(float(i)), block=True)
        wait_until(lambda: ugv.codec.stats.dropped["overflow"] >= 5, 20, "the overflow")
        assert [m.reason for m in control.drain()] == [str(i) for i in range(12)]
        assert [m.best_score for m in elites.drain()] == [5.0, 6.0, 7.0]
    finally:
        ugv.close()
        broker.close()


def test_a_flood_sheds_the_inbox_and_it_listens_again(tmp_path: Path,
                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    """2,000 unsigned events a second on ugv-1's key: once an inbox has screened out
    ``SHED_AT`` in a second it is no longer subscribed for a while, so Zenoh stops sending
    it the flood (most of the flood never reaches the process), counted ``shed``; it is
    subscribed again after it and hears mm-1's honest event; stale (``Inbox.stale``: its
    reader fetches what it must not miss by query) while shed and a moment after."""
    import transport.inbox as node_mod
    from transport.config import SessionSettings
    from transport.identity import load_identity
    from transport.node import Node

    monkeypatch.setattr(node_mod, "SHED_S", 0.5)
    keys = write_signing_keys(tmp_path / "keys", ROBOTS, MID)
    ep = f"tcp/127.0.0.1:{free_port()}"
    ugv = Node(SessionSettings(listen=[ep]), "ugv-1", MID,
               identity=load_identity(keys["team"], keys["ugv-1"], "ugv-1"), run="r1")
    mm = Node(SessionSettings(listen=["tcp/127.0.0.1:0"], connect=[ep]), "mm-1", MID,
              identity=load_identity(keys["team"], keys["mm-1"], "mm-1"), run="r1")
    rogue = Rogue(ep, keys["team"].parent, victim="mm-1")
    try:
        events = ugv.inbox(ugv.keys.events("*"), ("event",), size=64)
        wait_until(lambda: _heard(mm, mm.keys.events("mm-1"), events, _event("probe")), 20,
                   "mm-1 -> ugv-1")
        rogue.flood("unsigned", "r1", 3000, 1.5)
        d = ugv.codec.stats.dropped
        assert d["shed"] >= 1 and ugv.shed_s >= 0.5, d
        assert node_mod.SHED_AT <= d["unsigned"] < 2000, d  # most never sent to it
        assert events.stale()  # what was put meanwhile may be lost: its reader asks for it
        got = wait_until(lambda: [m for m in events.drain() if m.action == "after"] or
                         (mm.publish(mm.keys.events("mm-1"), _event("after")) and None),
                         20, "mm-1's event after the shed", poll=0.2)
        assert got and got[0].sender == "mm-1"
        wait_until(lambda: not events.stale(), 20, "the inbox no longer stale")
    finally:
        for n in (rogue, mm, ugv):
            n.close()


def _event(action: str) -> Any:
    return EventMsg(sender="mm-1", mission_id=MID, event="started", action=action,
                    mission_t=1.0)
