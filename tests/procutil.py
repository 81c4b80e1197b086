"""Teardown shared by the tests that spawn processes: every child's group is ended."""

from __future__ import annotations

import json
import os
import signal
import subprocess
from collections.abc import Iterable, Sequence
from pathlib import Path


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
