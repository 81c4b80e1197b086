"""Operator input on the distributed commands (issue 12, item 7), with real processes: a
``--listen`` address in use is exit 2 naming it; a ``--connect`` that reaches nobody is
warned about within seconds while the process keeps trying; SIGTERM ends every command with
130 in every phase (start-up, waiting, planning, serving). (Negative or zero time limits:
tests/unit/test_cli_conventions.py.)"""

from __future__ import annotations

import json
import signal
import socket
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from procutil import ROOT, Procs, free_port, wait_until

from transport.config import SessionSettings
from transport.node import Node

TINY = str(ROOT / "tests" / "data" / "tiny.yaml")
ROBOTS = ("ugv-1", "ugv-2", "arm-1")


@pytest.fixture
def held_port() -> Iterator[int]:
    """A loopback port another process (this one) listens on."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        yield int(s.getsockname()[1])


@pytest.mark.parametrize("argv", [
    ["broker", TINY, "--wait-timeout", "5"],
    ["robot", "ugv-1", "--mission-id", "tiny", "--wait-timeout", "5"],
    ["run", TINY, "--wait-timeout", "5", "--no-pictures"],
    ["router"],
], ids=lambda a: a[0])
def test_a_listen_address_in_use_is_exit_2(argv: list[str], held_port: int,
                                           tmp_path: Path) -> None:
    ep = f"tcp/127.0.0.1:{held_port}"
    extra = ["--logs", str(tmp_path / "logs")] if argv[0] == "run" else []
    res = subprocess.run([sys.executable, "-m", "mrplan", *argv, "--listen", ep, *extra],
                         cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert res.returncode == 2, res.stderr
    assert f"--listen: {ep}: the address is in use" in res.stderr, res.stderr
    assert "Traceback" not in res.stderr and "internal error" not in res.stderr
    if argv[0] == "run":  # refused before any child started
        assert not (tmp_path / "logs" / "pids.json").exists()


@pytest.mark.timeout(120)
def test_a_connect_that_reaches_nobody_is_warned_about(procs: Procs) -> None:
    ep = f"tcp/127.0.0.1:{free_port()}"
    robot = procs.start("ugv-1", "robot", "ugv-1", "--mission-id", "tiny", "--connect", ep,
                        "--wait-timeout", "90")
    wait_until(lambda: "READY robot" in procs.log("ugv-1"), 60, "the robot", procs.logs)
    wait_until(lambda: f"--connect {ep}: nobody reached after" in procs.log("ugv-1"), 15,
               "the warning", procs.logs)
    assert robot.poll() is None  # it keeps trying: a broker that comes is reached
    procs.start("broker", "broker", TINY, "--listen", ep, "--wait-timeout", "60")
    wait_until(lambda: "--connect: linked after" in procs.log("ugv-1"), 60, "the link",
               procs.logs)


def _status(node: Node) -> dict[str, Any] | None:
    for _, payload in node.get("mrplan/tiny/status", timeout=1.0):
        try:
            return dict(json.loads(payload))
        except ValueError:
            return None
    return None


def _catches_sigterm(pid: int) -> bool:
    """Whether the process has a SIGTERM handler yet (``SigCgt`` in /proc)."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("SigCgt:"):
                return bool(int(line.split()[1], 16) >> (signal.SIGTERM - 1) & 1)
    except OSError:
        pass
    return False


def _term(p: subprocess.Popen[str]) -> int:
    p.send_signal(signal.SIGTERM)
    return p.wait(timeout=60)


@pytest.mark.timeout(300)
def test_sigterm_is_130_in_every_phase(procs: Procs, tmp_path: Path) -> None:
    got: dict[str, int] = {}
    # start-up: as soon as Python runs mrplan's first line, before the heavy imports
    p = procs.start("run0", "run", TINY, "--logs", str(tmp_path / "l0"), "--no-pictures")
    wait_until(lambda: _catches_sigterm(p.pid), 30, "the early handler", procs.logs,
               poll=0.005)
    got["run starting"] = _term(p)
    # waiting: a broker without robots, a robot without a broker, a router
    ep = f"tcp/127.0.0.1:{free_port()}"
    for name, argv, ready in [
            ("broker", ["broker", TINY, "--listen", ep], "READY broker"),
            ("robot", ["robot", "ugv-1", "--mission-id", "tiny", "--connect",
                       f"tcp/127.0.0.1:{free_port()}"], "READY robot"),
            ("router", ["router", "--listen", f"tcp/127.0.0.1:{free_port()}"], "READY router")]:
        p = procs.start(name, *argv)
        wait_until(lambda r=ready, n=name: r in procs.log(n), 60, name, procs.logs)
        got[f"{name} waiting"] = _term(p)
    # planning, then serving: mrplan run --serve
    ep = f"tcp/127.0.0.1:{free_port()}"
    node = Node(SessionSettings(listen=["tcp/127.0.0.1:0"], connect=[ep]), "test", "tiny")
    try:
        for phase in ("planning", "serving"):
            logs = tmp_path / f"l-{phase}"
            procs.pid_files.append(logs / "pids.json")
            p = procs.start(f"run-{phase}", "run", TINY, "--listen", ep, "--time-limit", "3",
                            "--serve", "--no-pictures", "--logs", str(logs),
                            "--out", str(tmp_path / f"{phase}.json"))
            if phase == "planning":
                wait_until(lambda: (_status(node) or {}).get("status") == "planning", 120,
                           "planning", procs.logs)
            else:
                wait_until(lambda: "serving tiny on" in procs.log("run-serving"), 120,
                           "serving", procs.logs)
            got[f"run {phase}"] = _term(p)
            procs.kill_all()  # the children end themselves; make sure before the next run
    finally:
        node.close()
    assert got == {k: 130 for k in got}, (got, procs.logs())
