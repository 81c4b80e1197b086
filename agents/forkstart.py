"""Robot processes forked from the launcher, which has already imported mrplan and loaded
its kernels: ``mrplan run`` on one machine.

A robot started as ``python -m mrplan robot ...`` spends about 1.3 s of CPU importing
numpy, numba, pydantic, Zenoh and mrplan and loading the schedule kernels before it says
it is there; 32 of them on 2 cores took 30 s of wall before the broker could even publish
the mission (and slowed the broker's own start as much). A child forked from the launcher
after ``agents.runtime.warm_all`` has all of that already (copy-on-write), and runs the
same command line in-process (``python -m mrplan ARGS``, through ``runpy``): the same
robot, its own process, its own session (``os.setsid``, as ``start_new_session``), its log
on standard output and error, its environment; it opens its Zenoh session itself, after
the fork. The broker's first start is forked too; a restarted one (the launcher has its
session open by then) is a fresh interpreter.

:func:`can_fork` says when it is safe: Linux, one Python thread in the launcher and no
Zenoh session opened yet, nor Zenoh's runtime threads there (a fork copies only the calling thread: a session's threads, or
any other thread's locks, would be left broken in the child), and ``MRPLAN_FORK`` not
``0``. Otherwise, and for the other children (a restarted broker, controllers, the
console), ``subprocess.Popen`` as before.

:class:`Forked` is the part of ``subprocess.Popen`` the launcher uses: ``pid``, ``poll``,
``wait`` (``subprocess.TimeoutExpired``) and ``returncode`` (negative: the signal).
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import time
from collections.abc import Mapping, Sequence
from typing import IO, Any

#: ``0``: never fork (every child a fresh interpreter, as before)
FORK_ENV = "MRPLAN_FORK"
#: set in a forked child's environment (its stats say ``forked``)
FORKED_ENV = "MRPLAN_FORKED"
#: the names of Zenoh's runtime threads (``app-0``, ``net-0``, ``rx-1``, ...): started by the
#: first session a process opens, by whatever opened it, and there for good after it closes
ZENOH_THREAD = re.compile(r"(app|net|rx|tx|acc)-\d+")


def forked() -> bool:
    """Whether this process was forked from its launcher."""
    return os.environ.get(FORKED_ENV) == "1"


def can_fork() -> bool:
    """Whether a child may be forked from this process now (see the module docstring):
    Linux, no Python thread but this one, no Zenoh session ever opened here
    (``transport.node.Node.opened``), and ``MRPLAN_FORK`` not ``0``. (numpy's BLAS keeps
    threads of its own from its import on: it is fork-safe, as ``multiprocessing``'s fork
    relies on.)"""
    import threading

    node = sys.modules.get("transport.node")
    return (sys.platform.startswith("linux") and hasattr(os, "fork")
            and os.environ.get(FORK_ENV, "1") != "0" and threading.active_count() == 1
            and (node is None or not node.Node.opened) and not zenoh_started())


def zenoh_started() -> bool:
    """Whether Zenoh's runtime threads are in this process: a session was opened here, by a
    ``Node`` or not (a test, a library), and a forked child's own session would be dead."""
    try:
        tasks = os.listdir("/proc/self/task")
    except OSError:
        return False
    for t in tasks:
        try:
            with open(f"/proc/self/task/{t}/comm", encoding="utf-8") as f:
                if ZENOH_THREAD.fullmatch(f.read().strip()):
                    return True
        except OSError:
            continue
    return False


class Forked:
    """A child forked from this process running ``python -m mrplan ARGV`` in-process."""

    def __init__(self, argv: Sequence[str], log_file: IO[str], env: Mapping[str, str]) -> None:
        self.args = list(argv)
        self.returncode: int | None = None
        sys.stdout.flush()
        sys.stderr.flush()
        pid = os.fork()
        if pid == 0:  # the child: never returns
            _child(self.args, log_file.fileno(), env)
        self.pid = pid

    def poll(self) -> int | None:
        if self.returncode is None:
            try:
                pid, status = os.waitpid(self.pid, os.WNOHANG)
            except ChildProcessError:  # reaped elsewhere: its status is lost
                self.returncode = -1
                return self.returncode
            if pid == self.pid:
                self.returncode = os.waitstatus_to_exitcode(status)
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        end = None if timeout is None else time.monotonic() + timeout
        delay = 0.001
        while (rc := self.poll()) is None:
            if end is not None and time.monotonic() >= end:
                raise subprocess.TimeoutExpired(self.args, timeout or 0.0)
            time.sleep(delay)
            delay = min(delay * 2, 0.05)
        return rc


def _child(argv: list[str], log_fd: int, env: Mapping[str, str]) -> None:
    """In the forked child: a session of its own, the log as standard output and error,
    nothing on standard input, the child's environment, the launcher's logging, signal
    handlers and exit handlers dropped; then the command. Ends the process."""
    rc = 1
    try:
        import atexit
        import logging
        import signal

        os.setsid()
        _name(argv)
        devnull = os.open(os.devnull, os.O_RDONLY)
        os.dup2(devnull, 0)
        os.dup2(log_fd, 1)
        os.dup2(log_fd, 2)
        os.closerange(3, 1 << 16)  # the launcher's: other logs, pipes (as close_fds)
        sys.stdin = open(0, encoding="utf-8", closefd=False)  # noqa: SIM115
        sys.stdout = open(1, "w", encoding="utf-8", buffering=1, closefd=False)  # noqa: SIM115
        sys.stderr = open(2, "w", encoding="utf-8", buffering=1, closefd=False)  # noqa: SIM115
        os.environ.clear()
        os.environ.update(env)
        os.environ[FORKED_ENV] = "1"
        atexit._clear()  # the launcher's (its keys' temporary directory, ...)
        root = logging.getLogger()
        for h in list(root.handlers):
            root.removeHandler(h)
        signal.signal(signal.SIGINT, signal.default_int_handler)
        import runpy

        # what ``python -m mrplan ARGS`` runs (its __main__ installs ``early``, then the
        # command line ends with SystemExit and the command's status)
        sys.argv = ["mrplan", *argv]
        runpy.run_module("mrplan", run_name="__main__", alter_sys=True)
        rc = 0
    except SystemExit as exc:
        rc = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    except BaseException:
        import traceback

        traceback.print_exc()
        rc = 1
    finally:
        try:
            import atexit

            atexit._run_exitfuncs()  # the child's own (its Zenoh session's close)
            import logging

            logging.shutdown()
            sys.stdout.flush()
            sys.stderr.flush()
        except BaseException:
            pass
        os._exit(rc & 0xFF if rc >= 0 else 1)


def _name(argv: list[str]) -> None:
    """The thread name ``top`` and ``ps -o comm`` show: ``mrplan ugv-1``, ``mrplan broker``
    (its command line stays the launcher's: ``ps -o args`` shows ``mrplan run ...``)."""
    who = argv[1] if argv[:1] == ["robot"] and len(argv) > 1 else (argv[0] if argv else "")
    try:
        with open("/proc/self/comm", "w", encoding="utf-8") as f:
            f.write(f"mrplan {who}"[:15])
    except OSError:
        pass


def start(cmd: Sequence[str], log_file: IO[str], env: Mapping[str, str],
          fork: bool) -> Any:
    """The child: forked when ``fork`` and :func:`can_fork` (``cmd`` is ``python -m
    mrplan ARGS``: its ARGS run in-process), else ``subprocess.Popen``."""
    if fork and can_fork() and list(cmd[1:3]) == ["-m", "mrplan"]:
        return Forked(cmd[3:], log_file, env)
    return subprocess.Popen(cmd, stdout=log_file, stderr=subprocess.STDOUT,
                            stdin=subprocess.DEVNULL, env=dict(env), start_new_session=True)
