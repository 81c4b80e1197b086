"""One child process of ``mrplan run`` (the broker, a robot, a controller): forked or started
(``agents.forkstart``) in a session of its own (Ctrl-C reaches the launcher only; a fault
stops its whole process group), its output in its log file, ended on the way out (``stop``,
or a ``with``)."""

from __future__ import annotations

import os
import signal
import subprocess
from pathlib import Path

from . import forkstart

#: how long a child told to end (SIGTERM) has before it is killed, when a ``with`` ends
STOP_GRACE_S = 3.0


class Child:
    def __init__(self, name: str, cmd: list[str], log_path: Path, env: dict[str, str],
                 mode: str = "w", fork: bool = False) -> None:
        self.name = name
        self.cmd = cmd
        self.log_path = log_path
        self.log_file = open(log_path, mode, encoding="utf-8")  # noqa: SIM115 (closed in stop)
        self.proc = forkstart.start(cmd, self.log_file, env, fork)  # fork: agents/forkstart.py
        self.reported = False
        self.killed = False
        self.stopped = False

    @property
    def pid(self) -> int:
        return self.proc.pid

    def poll(self) -> int | None:
        return self.proc.poll()

    def signal(self, sig: int) -> None:
        try:
            os.killpg(self.proc.pid, sig)
        except (ProcessLookupError, PermissionError):
            pass

    def terminate(self) -> None:
        """SIGTERM to a child still running (woken first if frozen); ``stop`` waits."""
        if self.proc.poll() is None:
            if self.stopped:
                self.signal(signal.SIGCONT)
                self.stopped = False
            self.signal(signal.SIGTERM)

    def __enter__(self) -> Child:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop(grace=STOP_GRACE_S)

    def stop(self, grace: float) -> None:
        if self.proc.poll() is None:
            if self.stopped:
                self.signal(signal.SIGCONT)
            self.signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=grace)
            except subprocess.TimeoutExpired:
                pass
        # the group too: anything the child left behind
        self.signal(signal.SIGKILL)
        try:
            self.proc.wait(timeout=2.0)
        except subprocess.TimeoutExpired:
            pass
        self.log_file.close()

    def tail(self, n: int = 12) -> str:
        try:
            lines = self.log_path.read_text(encoding="utf-8", errors="replace").splitlines()
        except OSError:
            return ""
        return "\n".join(f"  {self.name}| {line}" for line in lines[-n:])
