"""Attacks on a signed mission (issue 12), with real processes and a rogue Zenoh peer.

A broker and three robots (the tiny mission) sign every message with the keys of a team
file; a rogue session in this process, on the same plain-TCP mesh (no TLS here: the point is
what signatures do for a peer that can reach the mesh; tests/integration/test_keys.py shows
what access control adds), tries to take the mission over:

* during planning: a forged ``control`` "done" claiming to be the broker, unsigned and
  signed with a robot's key (a member's credentials); the same from the robot's own name
  (a kind only the broker may send); a "done" the broker signed in another run (a replay
  from another run);
* after consensus: a forged ``plan`` (revision 99, empty schedules) in the same three forms,
  the malformed plan (``schedules: {"ugv-1": "notalist"}``) signed by a robot and by the
  broker's own key (signed, but not a plan: not kept either), the broker's
  own messages of this run captured and put again (an old sequence), and a rogue ``result``
  queryable.

Each is dropped and counted by reason (the robots' decode counters), the robots hold the
consensus plan, and ``mrplan result --team`` serves the broker's plan and names it; without
the team file it refuses when two processes answer.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from procutil import ROOT, Procs, free_port, wait_until

from transport.config import SessionSettings
from transport.envelope import SignedCodec, new_run_id
from transport.identity import Identity, load_private_key, load_team, new_private_key
from transport.messages import Codec, ControlMsg, PlanMsg, StateMsg
from transport.node import Node
from transport.teamkeys import write_signing_keys

MID = "tiny"
ROBOTS = ("ugv-1", "ugv-2", "arm-1")


def until(fn: Callable[[], Any], timeout: float, what: str, ps: Procs) -> Any:
    return wait_until(fn, timeout, what, ps.logs)


class Rogue:
    """A peer on the mesh with no key of its own: what it can sign, it signs with keys it
    stole (a robot's) or with the broker's key of another run (a capture)."""

    def __init__(self, ep: str, keys: dict[str, Path]) -> None:
        self.node = Node(SessionSettings(listen=["tcp/127.0.0.1:0"], connect=[ep]), "rogue",
                         MID)
        self.team = load_team(keys["team"])
        self.keys = keys
        self.viewer = SignedCodec(Identity("viewer", new_private_key(), self.team), MID)
        self.captured: list[tuple[str, bytes]] = []
        k = self.node.keys
        for key in (k.control, k.plan, k.proposal):
            self.node.session.declare_subscriber(
                key, lambda s: self.captured.append((str(s.key_expr), s.payload.to_bytes())))

    def as_(self, claimed: str, key_of: str, run: str | None) -> SignedCodec:
        return SignedCodec(Identity(claimed, load_private_key(self.keys[key_of]), self.team),
                           MID, run)

    def put(self, key: str, payload: bytes, times: int = 3) -> None:
        for _ in range(times):
            self.node.session.put(key, payload)
            time.sleep(0.02)

    def forgeries(self, msg: Any) -> dict[str, bytes]:
        """The same message: unsigned, claiming the broker with a robot's key, from the
        robot's own name, and signed by the broker in another run."""
        run = self.run or ""
        as_robot = msg.model_copy(update={"sender": "ugv-2"})
        return {
            "unsigned": Codec(MID).encode(msg),
            "bad_signature": self.as_("broker", "ugv-2", run).encode(msg),
            "wrong_role": self.as_("ugv-2", "ugv-2", run).encode(as_robot),
            "other_run": self.as_("broker", "broker", new_run_id()).encode(msg),
        }

    @property
    def run(self) -> str | None:
        st = self.status()
        return st.get("run") if st else None

    def signed_reply(self, key: str, kind: str) -> dict[str, Any] | None:
        for a in self.node.replies(key, timeout=1.0):
            body = self.viewer.open_detached(a.payload, a.attachment, kind)
            if body is not None:
                return dict(json.loads(body))
        return None

    def status(self) -> dict[str, Any] | None:
        return self.signed_reply(self.node.keys.status, "status")

    def state(self, rid: str) -> StateMsg | None:
        for _, payload in self.node.get(self.node.keys.state(rid), timeout=1.0):
            m = self.viewer.decode(payload, ("state",), fresh=False, any_run=True)
            if m is not None:
                return m
        return None

    def close(self) -> None:
        self.node.close()


def _broker(ps: Procs, keys: dict[str, Path], ep: str, out: Path, name: str = "broker") -> None:
    ps.start(name, "broker", "tests/data/tiny.yaml", "--listen", ep, "--time-limit",
                "4", "--serve", "--no-pictures", "--out", str(out), "--team", str(keys["team"]),
                "--key", str(keys["broker"]))


def _start(ps: Procs, keys: dict[str, Path], ep: str, out: Path) -> None:
    team = str(keys["team"])
    _broker(ps, keys, ep, out)
    for rid in ROBOTS:
        ps.start(rid, "robot", rid, "--mission-id", MID, "--connect", ep, "--serve",
                    "--team", team, "--key", str(keys[rid]))


@pytest.mark.timeout(120)
def test_attacks_on_a_signed_mission(procs: Procs, tmp_path: Path) -> None:
    keys = write_signing_keys(tmp_path / "keys", ROBOTS, MID)
    ep = f"tcp/127.0.0.1:{free_port()}"
    _start(procs, keys, ep, tmp_path / "plan.json")
    rogue = Rogue(ep, keys)
    try:
        plan = _attack(rogue, procs, ep, keys)
        _forged_state(rogue, procs, ep, keys, plan, tmp_path / "plan2.json")
    finally:
        rogue.close()


def _attack(rogue: Rogue, ps: Procs, ep: str, keys: dict[str, Path]) -> dict[str, Any]:
    k = rogue.node.keys
    until(lambda: (rogue.status() or {}).get("status") == "planning", 60, "planning", ps)
    done = ControlMsg(sender="broker", mission_id=MID, command="done", reason="forged")
    for payload in rogue.forgeries(done).values():
        rogue.put(k.control, payload)
    plan = until(lambda: (lambda p: p if p and "schedules" in p else None)(_result(rogue)),
                 60, "the consensus plan", ps)
    assert plan["stats"]["consensus"]["acks"] == {r: "ok" for r in ROBOTS}
    for rid in ROBOTS:  # the forged "done" reached every robot while it planned: counted
        dec = plan["stats"]["per_robot"][rid]["decode"]
        for why in ("unsigned", "bad_signature", "wrong_role", "other_run"):
            assert dec.get(why, 0) >= 1, (rid, why, dec)
    true_plan = {r: [e["action"] for e in s] for r, s in plan["schedules"].items()}
    # after consensus: forged plans, the malformed plan, replays of this run's messages
    before = {rid: rogue.state(rid) for rid in ROBOTS}
    forged = PlanMsg(sender="broker", mission_id=MID, plan_revision=99,
                     plan={"schedules": {}, "revision": 99})
    for payload in rogue.forgeries(forged).values():
        rogue.put(k.plan, payload)
    bad = PlanMsg(sender="broker", mission_id=MID, plan_revision=100,
                  plan={"schedules": {"ugv-1": "notalist"}})
    rogue.put(k.plan, rogue.as_("broker", "ugv-1", rogue.run).encode(bad))
    # the same signed with the broker's own key (a broker bug): signed, but not a plan
    rogue.put(k.plan, rogue.as_("broker", "broker", rogue.run).encode(bad))
    assert rogue.captured, "the rogue heard none of the broker's messages"
    for key, payload in list(rogue.captured):
        rogue.put(key, payload, times=1)
    time.sleep(1.0)
    for rid in ROBOTS:
        st = rogue.state(rid)
        assert st is not None and st.plan is not None
        assert st.plan_revision == before[rid].plan_revision  # type: ignore[union-attr]
        mine = [e["action"] for e in st.plan["schedules"][rid]]
        assert mine == true_plan[rid]
        dec, was = st.stats["decode"], before[rid].stats["decode"]  # type: ignore[union-attr]
        for why in ("unsigned", "bad_signature", "wrong_role", "other_run", "old_sequence"):
            assert dec.get(why, 0) > was.get(why, 0), (rid, why, dec, was)
    _rogue_result(rogue, ep, keys, plan)
    return plan


def _result(rogue: Rogue) -> dict[str, Any] | None:
    return rogue.signed_reply(rogue.node.keys.result, "result")


def _rogue_result(rogue: Rogue, ep: str, keys: dict[str, Path], plan: dict[str, Any]) -> None:
    fake = json.dumps({"schedules": {}, "makespan_s": 0.0, "cost_kj": 0.0}).encode()
    key = rogue.node.keys.result
    q = rogue.node.session.declare_queryable(key, lambda query: query.reply(key, fake),
                                             complete=True)
    try:
        time.sleep(0.3)
        cmd = [sys.executable, "-m", "mrplan", "result", MID, "--connect", ep]
        res = subprocess.run([*cmd, "--team", str(keys["team"])], cwd=ROOT,
                             capture_output=True, text=True, timeout=60)
        assert res.returncode == 0, res.stderr
        assert json.loads(res.stdout)["makespan_s"] == plan["makespan_s"]
        assert "answered by broker (signed" in res.stderr
        res = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=60)
        assert res.returncode == 5 and "2 processes answer" in res.stderr, res.stderr
    finally:
        q.undeclare()


def _forged_state(rogue: Rogue, ps: Procs, ep: str, keys: dict[str, Path],
                  plan: dict[str, Any], out: Path) -> None:
    """The broker dies; a robot's stolen key answers a restarted broker with a plan of its
    own (revision 99, the broker's signature missing): the true plan is restored."""
    import signal

    k = rogue.node.keys
    st = rogue.state("ugv-1")
    assert st is not None
    forged_plan = dict(plan, schedules={r: [] for r in ROBOTS}, makespan_s=0.0, cost_kj=0.0)
    lie = st.model_copy(update={"plan": forged_plan, "plan_revision": 99,
                                "plan_envelope": None})
    liar = rogue.as_("ugv-1", "ugv-1", st and rogue.run)
    payload = liar.encode(lie)
    key = k.state("ugv-1")
    q = rogue.node.session.declare_queryable(key, lambda query: query.reply(key, payload),
                                             complete=True)
    try:
        broker = ps.procs[0]
        broker.send_signal(signal.SIGKILL)
        broker.wait(timeout=10)
        _broker(ps, keys, ep, out, name="broker2")
        got = until(lambda: (lambda s: s if s and s.get("status") == "done" and
                             s.get("restored") else None)(rogue.status()),
                    60, "the restarted broker's status", ps)
        assert got["restored"].get("untrusted_plans", 0) >= 1, got["restored"]
        again = until(lambda: (lambda p: p if p and "schedules" in p else None)(
            _result(rogue)), 30, "the restored plan", ps)
        assert again["makespan_s"] == plan["makespan_s"]
        assert again["schedules"] == plan["schedules"]
    finally:
        q.undeclare()
