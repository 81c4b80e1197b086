"""Robot processes forked from the launcher (``agents.forkstart``) and the mission it compiles
for them before the fork (``agents.preload``)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from agents import forkstart, preload


def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONUNBUFFERED": "1"}


def test_a_child_is_popen_unless_it_may_be_forked(tmp_path: Path) -> None:
    with open(tmp_path / "log", "w", encoding="utf-8") as f:
        p = forkstart.start([sys.executable, "-m", "mrplan", "--version"], f, _env(), fork=False)
        assert isinstance(p, subprocess.Popen)
        assert p.wait(timeout=120) == 0
        # not ``python -m mrplan``: never forked
        q = forkstart.start([sys.executable, "-c", "pass"], f, _env(), fork=True)
        assert isinstance(q, subprocess.Popen) and q.wait(timeout=60) == 0
    os.environ[forkstart.FORK_ENV] = "0"
    try:
        assert not forkstart.can_fork()
    finally:
        del os.environ[forkstart.FORK_ENV]


@pytest.mark.skipif(not forkstart.can_fork(), reason="this process may not fork (threads, "
                    "a Zenoh session opened, not Linux)")
def test_a_forked_child_runs_the_command_in_its_own_session_with_its_log(tmp_path: Path) -> None:
    """The command's output is in its log, its status is the command's, it runs in a
    session of its own (a signal to its group reaches it alone), with the environment it
    was given, and SIGTERM ends it with 130 as any mrplan process."""
    log_path = tmp_path / "robot.log"
    from agents.runtime import NICE_ENV

    env = {**_env(), NICE_ENV: "3"}  # the robot lowers its priority by what it is given
    with open(log_path, "w", encoding="utf-8") as f:
        p = forkstart.Forked(["robot", "r1", "--mission-id", "m", "--connect",
                              "tcp/127.0.0.1:9", "--wait-timeout", "60"], f, env)
    assert p.pid != os.getpid() and p.poll() is None
    deadline = time.monotonic() + 300  # a crowded machine: its imports are loaded, not its kernels
    while "READY robot r1" not in log_path.read_text(encoding="utf-8"):
        assert p.poll() is None, log_path.read_text(encoding="utf-8")
        assert time.monotonic() < deadline, log_path.read_text(encoding="utf-8")
        time.sleep(0.05)
    assert os.getsid(p.pid) == p.pid  # its own session, as start_new_session
    assert Path(f"/proc/{p.pid}/comm").read_text().strip() == "mrplan r1"
    assert os.getpriority(os.PRIO_PROCESS, p.pid) == min(os.getpriority(os.PRIO_PROCESS, 0)
                                                          + 3, 19)
    with pytest.raises(subprocess.TimeoutExpired):
        p.wait(timeout=0.1)
    os.killpg(p.pid, signal.SIGTERM)
    assert p.wait(timeout=30) == 130, log_path.read_text(encoding="utf-8")
    assert p.poll() == 130 and p.returncode == 130


def test_a_forked_childs_status_and_signal_death(tmp_path: Path) -> None:
    if not forkstart.can_fork():
        pytest.skip("this process may not fork")
    with open(tmp_path / "log", "w", encoding="utf-8") as f:
        p = forkstart.Forked(["--version"], f, _env())
        assert p.wait(timeout=60) == 0
        q = forkstart.Forked(["robot", "r1", "--mission-id", "m", "--connect",
                              "tcp/127.0.0.1:9", "--wait-timeout", "60"], f, _env())
        os.kill(q.pid, signal.SIGKILL)
        assert q.wait(timeout=30) == -signal.SIGKILL
    assert (tmp_path / "log").read_text(encoding="utf-8").strip()  # --version's line


def test_the_launchers_compile_is_taken_for_that_mission_only() -> None:
    """``preload.prepare`` compiles the mission the broker publishes first; a robot takes it
    for exactly that digest and source, once; anything else it compiles itself."""
    from agents.roster import roster_mission
    from mission.problem import compile_mission
    from scenarios import load
    from transport.messages import mission_digest

    base = load("greenhouse", 4)
    robots = list(base.robot_ids)
    preload.prepare(base, robots, None)
    digest = mission_digest(roster_mission(base, robots), None)
    assert preload.take(digest, "elsewhere") is None
    assert preload.take(mission_digest(roster_mission(base, robots[:2]), None),
                        base.source) is None
    got = preload.take(digest, base.source)
    assert got is not None and preload.take(digest, base.source) is None  # once
    own = compile_mission(roster_mission(base, robots), base.source, None)
    assert got.robot_ids == own.robot_ids and got.action_ids == own.action_ids
    assert (got.leaf_of == own.leaf_of).all() and (got.earliest == own.earliest).all()
    preload.prepare(base, robots, {"makespan": 1.0, "cost": 0.0})  # another override
    assert preload.take(digest, base.source) is None

