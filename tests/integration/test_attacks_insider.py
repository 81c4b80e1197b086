"""Attacks from inside the trust boundary while the robots work (issue 22), with real
processes: ``mrplan run tiny --execute --team K/team.json`` (the team's keys, written here:
what ``mrplan run`` makes for a run), and a rogue Zenoh session on the same mesh that signs
with those keys, as a robot's stolen key or a buggy driver would.

* A robot's key says the robot finished an action it never started (the issue's one
  event), then started it before its predecessor was done: every event refused and counted
  by reason, by the broker and by every robot; after three the robot is put out of service
  and a revision gives its work to the others; the executed plan is valid.
* ``done`` lost (``lose:`` faults): one robot misses the first ``done``, another every
  one; both still execute their schedules (the broker repeats ``done``, a robot asks the
  status). Two amendments arrive in one batch (the broker frozen meanwhile): both are
  planned by one revision.
* ``--unsigned``, a forged ``exec over``: every robot leaves; the broker ends within a
  bound, exit 4, and its report says nobody is left.
"""

from __future__ import annotations

import json
import signal
import subprocess
import time
from pathlib import Path
from typing import Any

import pytest
from procutil import ROOT, Procs, free_port, wait_until
from test_faults import logs_text
from validator import check_plan

from mission.amend import add_tasks
from mission.export import export_mission
from mission.io import read_mission_data
from mission.problem import compile_mission
from transport.config import SessionSettings
from transport.envelope import SignedCodec
from transport.identity import Identity, load_private_key, load_team, new_private_key
from transport.messages import AmendMsg, Codec, EventMsg, ExecMsg
from transport.node import Node
from transport.teamkeys import write_signing_keys

MID = "tiny"
ROBOTS = ("ugv-1", "ugv-2", "arm-1")
TINY = ROOT / "tests" / "data" / "tiny.yaml"
RUN_TIMEOUT = 180


def slow_tiny() -> dict[str, Any]:
    """The tiny mission with a move-1 of 40 s (60 s on ugv-2): the process task waits on it
    for seconds of wall time at speed-up 10 (a ``late`` fault would do the same, but the
    executed plan would not be one of the mission: its durations are not the mission's)."""
    data = read_mission_data(TINY)
    move = next(a for a in data["actions"] if a["id"] == "move-1")
    move["by"] = {"ugv": {"duration_s": 40, "cost_kj": 0.12},
                  "ugv-2": {"duration_s": 60, "cost_kj": 0.3}}
    return dict(data)


def _run(procs: Procs, tmp: Path, speedup: float, faults: str, *extra: str
         ) -> tuple[subprocess.Popen[str], str]:
    """``mrplan run`` of :func:`slow_tiny` with ``--execute``, started (not waited for),
    signed with the team keys of ``tmp/keys`` unless ``--unsigned``; its endpoint."""
    mission = tmp / "tiny.json"
    mission.write_text(json.dumps(slow_tiny()))
    if "--unsigned" not in extra:
        write_signing_keys(tmp / "keys", ROBOTS, MID)
        extra = (*extra, "--team", str(tmp / "keys" / "team.json"))
    logs = tmp / "logs"
    procs.pid_files.append(logs / "pids.json")
    ep = f"tcp/127.0.0.1:{free_port()}"
    args = ["run", str(mission), "--time-limit", "2", "--execute", "--speedup", str(speedup),
            "--replan-time", "0.5", "--no-pictures", "--listen", ep, "--out",
            str(tmp / "plan.json"), "--logs", str(logs), *extra]
    if faults:
        args += ["--faults", faults]
    return procs.start("run", *args), ep


def _ended(p: subprocess.Popen[str], tmp: Path) -> int:
    try:
        return p.wait(timeout=RUN_TIMEOUT)
    except subprocess.TimeoutExpired:
        raise AssertionError(f"mrplan run did not end\n{logs_text(tmp)}") from None


class Insider:
    """A session on the mesh that signs with the run's keys (``<logs>/keys``)."""

    def __init__(self, ep: str, keys: Path | None) -> None:
        self.node = Node(SessionSettings(listen=["tcp/127.0.0.1:0"], connect=[ep]), "rogue",
                         MID, warn_connect=False)
        self.keys = keys
        self.team = load_team(keys / "team.json") if keys is not None else None
        self.viewer = (SignedCodec(Identity("viewer", new_private_key(), self.team), MID)
                       if self.team is not None else None)

    def signer(self, member: str, run: str | None) -> SignedCodec:
        assert self.keys is not None and self.team is not None
        return SignedCodec(Identity(member, load_private_key(self.keys / f"{member}.key"),
                                    self.team), MID, run)

    def ask(self, key: str, kind: str) -> dict[str, Any] | None:
        for a in self.node.replies(key, timeout=1.0):
            body = (a.payload if self.viewer is None
                    else self.viewer.open_detached(a.payload, a.attachment, kind, b""))
            if body is not None:
                return dict(json.loads(body))
        return None

    def status(self) -> dict[str, Any]:
        return self.ask(self.node.keys.status, "status") or {}

    def execution(self) -> dict[str, Any]:
        return self.ask(self.node.keys.execution, "execution") or {}

    def state_stats(self, rid: str) -> dict[str, Any]:
        assert self.viewer is not None
        for _, payload in self.node.get(self.node.keys.state(rid), timeout=1.0):
            m = self.viewer.decode(payload, ("state",), fresh=False, any_run=True)
            if m is not None:
                return dict(m.stats)
        return {}

    def close(self) -> None:
        self.node.close()


def _executing(ins: Insider, tmp: Path, p: subprocess.Popen[str]) -> dict[str, Any]:
    return wait_until(lambda: (lambda s: s if s.get("status") == "executing" else None)(
        ins.status()) or (p.poll() is not None and {"ended": p.returncode}),
        RUN_TIMEOUT, "the execution", lambda: logs_text(tmp), poll=0.2)


def _victim(ex: dict[str, Any]) -> tuple[str, str, str]:
    """An action waiting on a predecessor not done (the process task, after the late
    move-1): its robot, the action, and the predecessor."""
    acts = ex["actions"]
    move = acts["move-1"]
    assert move["status"] != "done", "move-1 is done already: the run went too fast"
    for a in ("weld", "weld-mobile"):
        if a in acts and acts[a]["status"] == "waiting":
            return acts[a]["robot"], a, "move-1"
    raise AssertionError(f"no action waits on move-1: {acts}")


@pytest.mark.timeout(360)
def test_a_robots_stolen_key_cannot_mark_its_actions_done(procs: Procs, tmp_path: Path
                                                          ) -> None:
    p, ep = _run(procs, tmp_path, 10, "")
    ins = Insider(ep, tmp_path / "keys")
    try:
        st = _executing(ins, tmp_path, p)
        assert "ended" not in st, logs_text(tmp_path)
        robot, action, pred = _victim(ins.execution())
        liar = ins.signer(robot, st["run"])
        now = ins.execution()["mission_t_s"]
        k = ins.node.keys
        # a made-up finish twice (never started), then a start before move-1: each impossible
        for event in ("finished", "finished", "started"):
            ins.node.session.put(k.events(robot), liar.encode(EventMsg(
                sender=robot, mission_id=MID, event=event, action=action,  # type: ignore[arg-type]
                mission_t=now, plan_revision=0)))
            time.sleep(0.05)
        ex = wait_until(lambda: (lambda e: e if robot in e.get("out_of_service", {})
                                 else None)(ins.execution()), 30,
                        f"{robot} out of service", lambda: logs_text(tmp_path), poll=0.2)
        assert ex["refused_from"][robot] == {"not started": 2, "predecessors not done": 1}
        assert ex["actions"][action]["status"] != "done"
        others = [r for r in ROBOTS if r != robot]
        for r in others:  # every robot checked the same events against its own state
            refused = wait_until(lambda r=r: (ins.state_stats(r).get("execution") or {}).get(
                "refused", {}).get("not started"), 20, f"{r}'s refusals",
                lambda: logs_text(tmp_path), poll=0.3)
            assert refused == 2
        mine = wait_until(lambda: (ins.state_stats(robot).get("execution") or {}).get(
            "refused", {}).get("sent in my name"), 20, f"{robot}'s own refusals",
            lambda: logs_text(tmp_path), poll=0.3)
        assert mine == 3
    finally:
        ins.close()
    assert _ended(p, tmp_path) == 0, logs_text(tmp_path)
    plan = json.loads((tmp_path / "plan.json").read_text())
    rep = plan["execution"]
    assert rep["complete"] and rep["not_done"] == [], rep
    assert [r["cause"] for r in rep["revisions"]] == [f"lost {robot}"], rep["revisions"]
    assert robot not in rep["revisions"][0]["alive"]
    assert rep["out_of_service"][robot]["refused"] == {"not started": 2,
                                                       "predecessors not done": 1}
    done_by = {e["action"]: r for r, es in rep["executed"].items() for e in es}
    assert action not in done_by or done_by[action] != robot
    assert done_by.get(pred) is not None
    assert check_plan(export_mission(compile_mission(slow_tiny(), "slow tiny")), plan) == []


def _amendment(ins: Insider, run: str, request: str, action: str, xy: list[int]) -> bytes:
    add = {"tree": {"action": action},
           "actions": [{"id": action, "at": xy, "by": {"ugv": {"duration_s": 5,
                                                                "cost_kj": 0.1}}}],
           "precedence": [["move-1", action]]}
    return ins.signer("launcher", run).encode(AmendMsg(
        sender="launcher", mission_id=MID, request=request, add=add))


def _broker_pid(tmp: Path) -> int:
    pids = json.loads((tmp / "logs" / "pids.json").read_text())
    return int(pids["broker"])


@pytest.mark.timeout(360)
def test_done_lost_and_amendments_in_one_batch(procs: Procs, tmp_path: Path) -> None:
    """ugv-1 loses the first ``done`` (the broker repeats it), ugv-2 every one (it asks the
    status); both execute. Two amendments, put while the broker is frozen, are one batch."""
    p, ep = _run(procs, tmp_path, 10, "lose:ugv-1:done,lose:ugv-2:done*all")
    ins = Insider(ep, tmp_path / "keys")
    try:
        st = _executing(ins, tmp_path, p)
        assert "ended" not in st, logs_text(tmp_path)
        pid = _broker_pid(tmp_path)
        k = ins.node.keys
        first = _amendment(ins, st["run"], "a-one", "scan-2", [0, 2])
        second = _amendment(ins, st["run"], "a-two", "scan-3", [2, 1])
        import os

        os.kill(pid, signal.SIGSTOP)
        try:
            ins.node.session.put(k.amend, first)
            ins.node.session.put(k.amend, second)
            time.sleep(0.3)
        finally:
            os.kill(pid, signal.SIGCONT)
        got = wait_until(lambda: (lambda a: a if len(a) >= 2 else None)(
            (ins.status().get("execution") or {}).get("amendments", [])), 30,
            "both amendments", lambda: logs_text(tmp_path), poll=0.2)
        assert [(a["request"], a["ok"]) for a in got] == [("a-one", True), ("a-two", True)]
    finally:
        ins.close()
    assert _ended(p, tmp_path) == 0, logs_text(tmp_path)
    plan = json.loads((tmp_path / "plan.json").read_text())
    rep = plan["execution"]
    assert rep["complete"] and rep["not_done"] == [] and rep["abandoned"] == [], rep
    assert [r["cause"] for r in rep["revisions"]] == ["amend a-one, a-two"], rep["revisions"]
    done = {e["action"] for es in rep["executed"].values() for e in es}
    assert {"move-1", "scan", "scan-2", "scan-3"} <= done
    # every robot executed: those that lost "done" got it again, or asked for it
    ugv1, ugv2 = (tmp_path / "logs" / f"{r}.log" for r in ("ugv-1", "ugv-2"))
    assert "the broker is done (consensus reached (again))" in ugv1.read_text()
    assert "the broker is past consensus (its status): done" in ugv2.read_text()
    for rid in ROBOTS:
        assert "executing plan revision 0" in (tmp_path / "logs" / f"{rid}.log").read_text()
    data = slow_tiny()
    for request, action, xy in (("a-one", "scan-2", [0, 2]), ("a-two", "scan-3", [2, 1])):
        data = add_tasks(data, {"tree": {"action": action}, "actions": [
            {"id": action, "at": xy, "by": {"ugv": {"duration_s": 5, "cost_kj": 0.1}}}],
            "precedence": [["move-1", action]]}, request)
    assert check_plan(export_mission(compile_mission(data, "amended")), plan) == []


@pytest.mark.timeout(360)
def test_a_broker_with_nobody_left_ends_and_says_so(procs: Procs, tmp_path: Path) -> None:
    """--unsigned: a forged ``exec over`` sends every robot home; the broker, with work
    left and nobody to do it, ends (exit 4) within a bound, its report saying why."""
    p, ep = _run(procs, tmp_path, 10, "", "--unsigned")
    ins = Insider(ep, None)
    try:
        st = _executing(ins, tmp_path, p)
        assert "ended" not in st, logs_text(tmp_path)
        forged = Codec(MID).encode(ExecMsg(sender="broker", mission_id=MID, command="over",
                                           reason="forged"))
        for _ in range(3):
            ins.node.session.put(ins.node.keys.exec, forged)
            time.sleep(0.05)
        t0 = time.monotonic()
        rc = _ended(p, tmp_path)
        took = time.monotonic() - t0
    finally:
        ins.close()
    assert rc == 4, logs_text(tmp_path)
    assert took < 60, took  # STUCK_S after the last robot is lost, the report, the end
    run_log = (tmp_path / "run.log").read_text()
    assert "the execution cannot go on: nobody is left" in run_log, run_log[-3000:]
    rep = json.loads((tmp_path / "plan.json").read_text())["execution"]
    assert rep["why"].startswith("nobody is left") and not rep["complete"], rep
    assert rep["not_done"], rep
