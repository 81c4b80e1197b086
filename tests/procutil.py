"""Helpers shared by the tests that spawn processes or open sessions: free ports, waiting
for a condition, the children of a test (``Procs``) and the teardown that ends every child's
group, and the expanded greenhouse mission the plans are checked against."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]


def free_port() -> int:
    """A TCP port free on loopback right now (the OS picks it)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def wait_until(fn: Callable[[], Any], timeout: float, what: str | None = None,
               logs: Callable[[], str] | None = None, poll: float = 0.05) -> Any:
    """``fn()`` once it is truthy, polled every ``poll`` seconds; after ``timeout`` seconds an
    AssertionError naming what was awaited, with the logs that may say why."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        got = fn()
        if got:
            return got
        time.sleep(poll)
    if what is None:
        raise AssertionError("timed out")
    raise AssertionError(f"timed out waiting for {what}\n{logs() if logs else ''}")


def greenhouse_export(setup: int) -> dict[str, Any]:
    """The greenhouse setup as ``mrplan export`` writes it: what a plan is checked against."""
    from mission.plan import export_mission
    from mission.problem import compile_mission
    from scenarios import resolve

    data, source = resolve("greenhouse", setup)
    return export_mission(compile_mission(data, source))


class Procs:
    """``python -m mrplan`` children of one test, each in a new session with its log in
    ``tmp/<name>.log`` (a restarted name appends to it); everything they started is killed
    at teardown (``kill_all``)."""

    def __init__(self, tmp: Path) -> None:
        self.tmp = tmp
        self.procs: list[subprocess.Popen[str]] = []
        #: the last child started under each name
        self.by_name: dict[str, subprocess.Popen[str]] = {}
        #: files of pids the children started (the launcher's pids.json), killed too
        self.pid_files: list[Path] = []

    def start(self, name: str, *args: str) -> subprocess.Popen[str]:
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        env.pop("MRPLAN_PARENT_PID", None)  # a child of the test, not of an mrplan process
        with open(self.tmp / f"{name}.log", "a") as log:
            p = subprocess.Popen([sys.executable, "-m", "mrplan", *args], cwd=ROOT, env=env,
                                 stdout=log, stderr=subprocess.STDOUT,
                                 stdin=subprocess.DEVNULL, start_new_session=True, text=True)
        self.procs.append(p)
        self.by_name[name] = p
        return p

    def kill(self, name: str, sig: int = signal.SIGKILL) -> None:
        """Signal the process group of the child last started as ``name``; a SIGKILL is
        waited for."""
        try:
            os.killpg(self.by_name[name].pid, sig)
        except (ProcessLookupError, PermissionError):
            pass
        if sig == signal.SIGKILL:
            self.by_name[name].wait(timeout=10)

    def log(self, name: str) -> str:
        return (self.tmp / f"{name}.log").read_text(errors="replace")

    def logs(self) -> str:
        """The tail of every log below ``tmp``, for a failure message."""
        return "\n".join(f"--- {f.name}\n{f.read_text(errors='replace')[-3000:]}"
                         for f in sorted(self.tmp.rglob("*.log")))

    def kill_all(self) -> None:
        kill_groups(self.procs, self.pid_files)


def kill_groups(procs: Sequence[subprocess.Popen], pid_files: Iterable[Path] = ()) -> None:
    """SIGCONT then SIGKILL to the process group of every child (and of every pid listed in
    ``pid_files``, e.g. the launcher's pids.json), then reap the children. A frozen child is
    woken first so that nothing is left stopped."""
    pids = [p.pid for p in procs]
    for f in pid_files:
        try:
            pids += list(json.loads(f.read_text()).values())
        except (OSError, ValueError):
            pass
    for pid in pids:
        for sig in (signal.SIGCONT, signal.SIGKILL):
            try:
                os.killpg(pid, sig)
            except (ProcessLookupError, PermissionError):
                pass
    for p in procs:
        try:
            p.wait(timeout=5)
        except subprocess.TimeoutExpired:
            pass
