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

Then, over TLS with the ``keys init`` configs, a rogue holding a member's credentials
(ugv-2's config and key) puts on the broker's and ugv-1's keys: access control drops it on
every receiver (only its puts on its own keys arrive); and, without access control, a rogue
squats a robot's liveliness token, unsigned and signed (what each gets: docs/security.md).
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
from validator import check_plan

from mission.export import export_mission
from mission.problem import compile_mission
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

    def __init__(self, ep: str, keys: dict[str, Path], config_file: str | None = None) -> None:
        proto = ep.split("/", 1)[0]  # with a member's TLS config (config_file): tls
        self.node = Node(SessionSettings(listen=[f"{proto}/127.0.0.1:0"], connect=[ep],
                                         config_file=config_file), "rogue", MID,
                         warn_connect=False)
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
            body = self.viewer.open_detached(a.payload, a.attachment, kind, b"")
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
    liar = rogue.as_("ugv-1", "ugv-1", rogue.run)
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


# --------------------------------------------------------------------------- a member's TLS


def _start_tls(ps: Procs, d: Path, ep: str, out: Path) -> None:
    """The keys init configs: TLS only, each process its own certificate and access control."""
    ps.start("broker", "broker", "tests/data/tiny.yaml", "--listen", ep, "--time-limit", "6",
             "--serve", "--no-pictures", "--out", str(out), "--team", str(d / "team.json"),
             "--key", str(d / "broker.key"), "--zenoh-config", str(d / "broker.json5"))
    for rid in ROBOTS:
        ps.start(rid, "robot", rid, "--mission-id", MID, "--connect", ep, "--listen",
                 "tls/127.0.0.1:0", "--serve", "--team", str(d / "team.json"), "--key",
                 str(d / f"{rid}.key"), "--zenoh-config", str(d / f"{rid}.json5"))


@pytest.mark.timeout(180)
def test_a_members_tls_credentials_reach_only_its_own_keys(procs: Procs, tmp_path: Path) -> None:
    """A rogue session with ugv-2's keys init config (its certificate and password) and its
    stolen signing key: what it puts on the broker's keys (a forged "done", a forged plan) and
    on ugv-1's keys (elites, progress) is dropped by access control on every receiver (never
    counted: no ``bad_signature`` anywhere), what it puts on ugv-2's own keys arrives and is
    dropped by its signature (``unsigned``); the run ends with the true consensus plan."""
    from mrplan.cli import main
    from transport.messages import ElitesMsg, ProgressMsg

    d = tmp_path / "keys"
    assert main(["keys", "init", str(d), "--robots", ",".join(ROBOTS), "--mission-id", MID]) == 0
    keys = {m: d / f"{m}.key" for m in ("broker", *ROBOTS)} | {"team": d / "team.json"}
    ep = f"tls/127.0.0.1:{free_port()}"
    _start_tls(procs, d, ep, tmp_path / "plan.json")
    rogue = Rogue(ep, keys, config_file=str(d / "ugv-2.json5"))
    k = rogue.node.keys
    try:
        until(lambda: (rogue.status() or {}).get("status") == "planning"
              and (rogue.status() or {}).get("search_s", 0) > 1.0, 90, "the search", procs)
        run = rogue.run
        done = ControlMsg(sender="broker", mission_id=MID, command="done", reason="forged")
        as_broker = rogue.as_("broker", "ugv-2", run)  # ugv-2's key, claiming the broker
        as_ugv1 = rogue.as_("ugv-1", "ugv-2", run)  # ugv-2's key, claiming ugv-1
        elites = ElitesMsg(sender="ugv-1", mission_id=MID, best_score=0.0, elites=[])
        prog = ProgressMsg(sender="ugv-1", mission_id=MID, phase="searching")
        rogue.put(k.control, as_broker.encode(done))  # the broker's key: access control
        rogue.put(k.elites("ugv-1"), as_ugv1.encode(elites))  # another robot's keys
        rogue.put(k.progress("ugv-1"), as_ugv1.encode(prog))
        own = elites.model_copy(update={"sender": "ugv-2"})  # its own keys: they arrive
        rogue.put(k.elites("ugv-2"), Codec(MID).encode(own))
        rogue.put(k.progress("ugv-2"), Codec(MID).encode(prog.model_copy(
            update={"sender": "ugv-2"})))
        plan = until(lambda: (lambda p: p if p and "schedules" in p else None)(_result(rogue)),
                     90, "the consensus plan", procs)
        assert plan["stats"]["consensus"]["acks"] == {r: "ok" for r in ROBOTS}
        assert check_plan(export_mission(compile_mission(ROOT / "tests/data/tiny.yaml")),
                          plan) == []
        broker = plan["stats"]["broker"]["decode"]
        assert broker.get("unsigned", 0) >= 1 and not broker.get("bad_signature"), broker
        for rid in ("ugv-1", "arm-1"):
            dec = plan["stats"]["per_robot"][rid]["decode"]
            assert dec.get("unsigned", 0) >= 1 and not dec.get("bad_signature"), (rid, dec)
        # after consensus: a forged plan on the broker's key, signed with ugv-2's key
        states = {rid: rogue.state(rid) for rid in ROBOTS}
        before = {rid: st for rid, st in states.items() if st is not None}
        assert len(before) == len(ROBOTS), states
        forged = PlanMsg(sender="broker", mission_id=MID, plan_revision=99,
                         plan={"schedules": {}, "revision": 99})
        rogue.put(k.plan, as_broker.encode(forged))
        rogue.put(k.elites("ugv-2"), Codec(MID).encode(own))
        until(lambda: all((lambda st: st is not None and st.stats["decode"].get("unsigned", 0)
                           > before[r].stats["decode"].get("unsigned", 0))(rogue.state(r))
                          for r in ("ugv-1", "arm-1")), 30, "the own-key put to arrive", procs)
        for rid in ROBOTS:
            st = rogue.state(rid)
            assert st is not None and st.plan_revision == before[rid].plan_revision
            assert not st.stats["decode"].get("bad_signature"), (rid, st.stats["decode"])
    finally:
        rogue.close()
    assert "Traceback" not in procs.logs()


# --------------------------------------------------------------------------- a squatted token


def _proposal_of(payload: bytes) -> Any:
    """A proposal as the rogue reads it (it can read a signed one: signing hides nothing)."""
    import msgpack

    from transport.envelope import MAGIC, SIG_BYTES

    if payload.startswith(MAGIC):
        payload = msgpack.unpackb(payload[len(MAGIC):-SIG_BYTES], raw=False)[4]
    return Codec(MID).decode(payload, ("proposal",))


@pytest.mark.timeout(240)
@pytest.mark.parametrize("signed", [False, True], ids=["unsigned", "signed"])
def test_a_squatted_robot_token_without_access_control(procs: Procs, tmp_path: Path,
                                                       signed: bool) -> None:
    """ugv-1 never starts; a rogue on the plain mesh declares ugv-1's liveliness token and
    acknowledges every proposal as ugv-1. Unsigned, the squatter passes for ugv-1: the
    consensus counts its "ok" for the phantom's schedule. Signed, its acknowledgements
    (unsigned, or signed with ugv-2's stolen key) are dropped and counted by the broker:
    ugv-1's acknowledgement is "missing" in the consensus, and ugv-1 is named as present by
    its token only (``stats.consensus.token_only``, a warning). (The token itself is believed in
    both: only access control, the keys init configs, keeps it off the mesh.)"""
    from transport.messages import AckMsg

    keys = write_signing_keys(tmp_path / "keys", ROBOTS, MID)
    ep = f"tcp/127.0.0.1:{free_port()}"
    sign = ["--team", str(keys["team"])] if signed else []
    procs.start("broker", "broker", "tests/data/tiny.yaml", "--listen", ep, "--time-limit",
                "4", "--ack-timeout", "3", "--serve", "--no-pictures", "--out",
                str(tmp_path / "plan.json"), *sign, *(["--key", str(keys["broker"])] * signed))
    for rid in ("ugv-2", "arm-1"):
        procs.start(rid, "robot", rid, "--mission-id", MID, "--connect", ep, "--serve", *sign,
                    *(["--key", str(keys[rid])] * signed))
    rogue = Rogue(ep, keys)
    k = rogue.node.keys
    rogue.node.token(k.robot("ugv-1"))
    acked: set[int] = set()

    def answer() -> dict[str, Any] | None:
        for key, payload in list(rogue.captured):
            p = _proposal_of(payload) if key == k.proposal else None
            if p is None or p.seq in acked:
                continue
            acked.add(p.seq)
            ack = AckMsg(sender="ugv-1", mission_id=MID, revision=p.revision,
                         proposal_seq=p.seq, ok=True)
            for _ in range(3):  # unsigned, and signed with ugv-2's stolen key
                rogue.put(k.ack("ugv-1"), Codec(MID).encode(ack), times=1)
                if signed:
                    rogue.put(k.ack("ugv-1"), rogue.as_("ugv-1", "ugv-2", rogue.run)
                              .encode(ack), times=1)
        got = rogue.signed_reply(k.result, "result") if signed else _plain_result(rogue)
        return got if got and "schedules" in got else None

    try:
        plan = until(answer, 120, "the consensus plan", procs)
    finally:
        rogue.close()
    acks = plan["stats"]["consensus"]["acks"]
    assert acked, "the rogue saw no proposal"
    assert acks["ugv-2"] == acks["arm-1"] == "ok"
    if signed:
        assert acks["ugv-1"] == "missing", acks
        assert plan["stats"]["consensus"]["token_only"] == ["ugv-1"]
        dec = plan["stats"]["broker"]["decode"]
        assert dec.get("unsigned", 0) >= 1 and dec.get("bad_signature", 0) >= 1, dec
    else:
        assert acks["ugv-1"] == "ok", acks  # the squatter passes for ugv-1
        assert plan["stats"]["consensus"]["token_only"] == []
    assert "ugv-1" in plan["roster"]  # the token is believed either way


def _plain_result(rogue: Rogue) -> dict[str, Any] | None:
    for _, payload in rogue.node.get(rogue.node.keys.result, timeout=1.0):
        try:
            return dict(json.loads(payload))
        except ValueError:
            return None
    return None
