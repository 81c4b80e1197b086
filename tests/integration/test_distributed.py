"""The distributed runtime end to end: OS processes on loopback Zenoh, explicit endpoints.

Every child runs in its own session and its process group is killed in the fixture's
finalizer, whatever happens. Readiness is awaited on liveliness tokens and results with
deadlines, never with fixed sleeps.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from procutil import Procs, free_port, wait_until
from validator import check_plan

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def session(procs: Procs) -> Iterator[Callable[[str], Any]]:
    """A Zenoh session of the test itself, opened after the children it watches started."""
    opened: list[Any] = []

    def open_(connect: str) -> Any:
        from transport.config import SessionSettings
        from transport.node import Node

        node = Node(SessionSettings(listen=["tcp/127.0.0.1:0"], connect=[connect]), "test",
                    "test")
        opened.append(node)
        return node

    yield open_
    for n in opened:
        n.close()


def until(fn: Callable[[], Any], timeout: float, what: str, procs: Procs | None = None) -> Any:
    return wait_until(fn, timeout, what, procs.logs if procs is not None else None)


def tokens(node: Any, keyexpr: str) -> set[str]:
    out: set[str] = set()
    for reply in node.session.liveliness().get(keyexpr, timeout=1.0):
        if reply.ok is not None:
            out.add(str(reply.ok.key_expr).rsplit("/", 1)[-1])
    return out


def get_json(node: Any, key: str) -> dict[str, Any] | None:
    for _, payload in node.get(key, timeout=2.0):
        return json.loads(payload)
    return None


def greenhouse_export(setup: int = 4) -> dict[str, Any]:
    from mission.plan import export_mission
    from mission.problem import compile_mission
    from scenarios import resolve

    data, source = resolve("greenhouse", setup)
    return export_mission(compile_mission(data, source))


def test_run_broker_and_three_robots_plan_over_zenoh(procs: Procs, session, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    logs = tmp_path / "logs"
    out = tmp_path / "out" / "plan.json"
    procs.pid_files.append(logs / "pids.json")
    run = procs.start("run", "run", "greenhouse", "--setup", "4", "--seed", "3",
                      "--time-limit", "6", "--listen", ep, "--serve", "--no-pictures",
                      "--out", str(out), "--logs", str(logs))
    node = session(ep)
    # readiness: the three robots' liveliness tokens, then the plan on the result key
    robots = until(lambda: tokens(node, "mrplan/greenhouse-4/robots/*") == {"ugv-1", "mm-1", "arm-1"},
                   60, "the robots' liveliness tokens", procs)
    assert robots
    status = until(lambda: get_json(node, "mrplan/greenhouse-4/status"), 30, "a status", procs)
    assert status["status"] in ("waiting", "planning", "consensus", "done")
    plan = until(lambda: (lambda p: p if p and "schedules" in p else None)(
        get_json(node, "mrplan/greenhouse-4/result")), 90, "the plan on the result key", procs)
    assert run.poll() is None  # --serve: still up

    assert check_plan(greenhouse_export(4), plan) == []
    assert plan["mission_id"] == "greenhouse-4" and plan["seed"] == 3
    st = plan["stats"]
    assert st["agents"] == 3 and st["evaluations"] > 0 and st["wall_s"] > 0
    assert st["messages"] >= 1 and st["bytes"] > 0
    assert st["consensus"]["acks"] == {"ugv-1": "ok", "mm-1": "ok", "arm-1": "ok"}
    assert st["merge"]["archives_from"] == ["ugv-1", "mm-1", "arm-1"]
    for rid in ("ugv-1", "mm-1", "arm-1"):
        r = st["per_robot"][rid]
        assert r["msgs_out_per_s"] > 0 and r["bytes_out_per_s"] > 0
        assert r["iterations"] > 0 and 0 <= r["messaging_cpu_share"] < 1
    # the same plan from `mrplan result`, a separate process
    res = subprocess.run([sys.executable, "-m", "mrplan", "result", "greenhouse-4",
                          "--connect", ep], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    assert json.loads(res.stdout)["makespan_s"] == plan["makespan_s"]
    assert json.loads(out.read_text())["cost_kj"] == plan["cost_kj"]
    # the broker's plan is a Plan of the contract: read and written back, the same text
    from mission.plan import Plan

    assert Plan.model_validate(plan).dumps() + "\n" == out.read_text()
    # Ctrl-C ends the launcher and every child
    children = json.loads((logs / "pids.json").read_text())
    os.kill(run.pid, signal.SIGINT)
    assert run.wait(timeout=30) == 130
    for name, pid in children.items():
        until(lambda pid=pid: not _alive(pid), 15, f"{name} to exit")


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie (exited, not reaped by a dead parent yet) counts as gone
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(")")[-1].split()[0] != "Z"
    except OSError:
        return False


def test_robots_of_another_mission_are_ignored(procs: Procs, session) -> None:  # type: ignore[no-untyped-def]
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    procs.start("broker", "broker", "greenhouse", "--setup", "4", "--mission-id", "gh-a",
                "--listen", ep, "--wait-timeout", "4", "--serve", "--no-pictures")
    # a robot of the same name for another mission, and a stranger claiming this mission
    procs.start("other", "robot", "ugv-1", "--mission-id", "gh-b", "--connect", ep,
                "--wait-timeout", "60")
    procs.start("stranger", "robot", "intruder", "--mission-id", "gh-a", "--connect", ep,
                "--wait-timeout", "60")
    node = session(ep)
    until(lambda: tokens(node, "mrplan/gh-b/robots/*") == {"ugv-1"}, 60, "gh-b's robot", procs)
    until(lambda: tokens(node, "mrplan/gh-a/robots/*") == {"intruder"}, 60, "the stranger", procs)
    # a message of mission gh-b on gh-a's keys is dropped and counted by the broker
    from transport.messages import Codec, ProgressMsg

    stray = Codec("gh-b").encode(ProgressMsg(sender="ugv-1", mission_id="gh-b", phase="searching"))

    def dropped() -> bool:
        node.session.put("mrplan/gh-a/progress/ugv-1", stray)
        st = get_json(node, "mrplan/gh-a/status")
        return bool(st and st.get("dropped", {}).get("other_mission"))

    until(dropped, 30, "the broker to drop gh-b's message", procs)
    st = until(lambda: (lambda s: s if s and s["status"] == "failed" else None)(
        get_json(node, "mrplan/gh-a/status")), 60, "the broker to give up", procs)
    assert st["missing"] == ["ugv-1", "mm-1", "arm-1"]
    assert st["ignored"] == ["intruder"]
    assert st["robots"] == {"ugv-1": "missing", "mm-1": "missing", "arm-1": "missing"}
    res = get_json(node, "mrplan/gh-a/result")
    assert res is not None and res["status"] == "failed" and "schedules" not in res
    assert "did not show up" in procs.log("broker") and "ugv-1, mm-1, arm-1" in procs.log("broker")
    # gh-b's robot never joined gh-a: it is still waiting for its own mission
    assert tokens(node, "mrplan/gh-b/robots/*") == {"ugv-1"}


def test_robots_reach_the_broker_through_a_router(procs: Procs) -> None:
    """The multi-host layout on one host: robots know only the router's endpoint."""
    router = f"tcp/127.0.0.1:{free_port()}"
    procs.start("router", "router", "--listen", router)
    for rid in ("ugv-1", "mm-1", "arm-1"):
        procs.start(rid, "robot", rid, "--mission-id", "gh-r", "--connect", router)
    procs.start("broker", "broker", "greenhouse", "--setup", "4", "--mission-id", "gh-r",
                "--iterations", "40", "--connect", router,
                "--listen", f"tcp/127.0.0.1:{free_port()}", "--serve", "--no-pictures")
    res = subprocess.run([sys.executable, "-m", "mrplan", "result", "gh-r", "--connect",
                          router, "--wait", "90"], cwd=ROOT, capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 0, res.stderr + procs.log("broker")
    plan = json.loads(res.stdout)
    assert check_plan(greenhouse_export(4), plan) == []
    assert plan["stats"]["end"] == "every agent is done"
    assert plan["stats"]["consensus"]["not_agreed"] == []


def test_result_command_says_when_nobody_answers() -> None:
    ep = f"tcp/127.0.0.1:{free_port()}"
    res = subprocess.run([sys.executable, "-m", "mrplan", "result", "nobody-1",
                          "--connect", ep, "--timeout", "0.5"], cwd=ROOT, capture_output=True,
                         text=True, timeout=60)
    assert res.returncode == 5  # the README's exit statuses
    assert "nobody answers" in res.stderr and ep in res.stderr
    assert "Traceback" not in res.stderr


def test_run_rejects_bad_input_before_starting(tmp_path: Path) -> None:
    for cmd, args, words in (
            ("run", ["--faults", "explode:mm-1@3"], "unknown fault kind"),
            ("run", ["--faults", "kill:robot-9@3"], "not a robot of the mission"),
            ("run", ["--setup", "9"], "--setup"),
            ("run", ["--listen", "127.0.0.1:7447"], "not a Zenoh endpoint"),
            ("run", ["--zenoh-config", str(tmp_path / "none.json5")], "no such file"),
            ("broker", ["--setup", "9"], "--setup"),
            ("broker", ["--robots", "ugv-1,robot-9"], "robot-9: not robots of the mission"),
            ("broker", ["--connect", "nowhere"], "not a Zenoh endpoint")):
        res = subprocess.run([sys.executable, "-m", "mrplan", cmd, "greenhouse", *args,
                              *(["--logs", str(tmp_path / "logs")] if cmd == "run" else [])],
                             cwd=ROOT, capture_output=True, text=True, timeout=60)
        assert res.returncode == 2, (args, res.stderr)
        assert words in res.stderr and "Traceback" not in res.stderr
        assert not (tmp_path / "logs").exists()
