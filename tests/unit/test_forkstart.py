"""Robot processes forked from the launcher (``agents.forkstart``) and the mission it compiles
for them before the fork (``agents.preload``)."""

from __future__ import annotations

import multiprocessing
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

from agents import forkstart, preload


def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONUNBUFFERED": "1"}


def _fresh(scenario: Callable[[Path], None], tmp_path: Path) -> None:
    """``scenario`` in a fresh interpreter (``spawn``): a fork is safe only where no Zenoh
    session was ever opened, and this test process may have opened one in another test."""
    ctx = multiprocessing.get_context("spawn")
    p = ctx.Process(target=scenario, args=(tmp_path,))
    p.start()
    p.join(timeout=600)
    if p.is_alive():
        p.kill()
        p.join()
    out = (tmp_path / "scenario.txt").read_text(encoding="utf-8") \
        if (tmp_path / "scenario.txt").exists() else "no result"
    assert p.exitcode == 0 and out == "ok", out


def _report(tmp_path: Path, body: Callable[[], None]) -> None:
    """The scenario's result into its file: ``ok``, or the failure's text."""
    import traceback

    try:
        body()
        text = "ok"
    except BaseException:  # the parent's assertion shows it
        text = traceback.format_exc()
    (tmp_path / "scenario.txt").write_text(text, encoding="utf-8")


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


def test_a_forked_child_runs_the_command_in_its_own_session_with_its_log(tmp_path: Path) -> None:
    """The command's output is in its log, its status is the command's, it runs in a
    session of its own (a signal to its group reaches it alone), with the environment it
    was given, and SIGTERM ends it with 130 as any mrplan process."""
    _fresh(_own_session, tmp_path)


def _own_session(tmp_path: Path) -> None:
    _report(tmp_path, lambda: _check_own_session(tmp_path))


def _check_own_session(tmp_path: Path) -> None:
    assert forkstart.can_fork()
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
    try:
        p.wait(timeout=0.1)
        raise AssertionError("the child ended at once")
    except subprocess.TimeoutExpired:
        pass
    os.killpg(p.pid, signal.SIGTERM)
    assert p.wait(timeout=30) == 130, log_path.read_text(encoding="utf-8")
    assert p.poll() == 130 and p.returncode == 130


def test_a_forked_childs_status_and_signal_death(tmp_path: Path) -> None:
    _fresh(_status_and_death, tmp_path)


def _status_and_death(tmp_path: Path) -> None:
    _report(tmp_path, lambda: _check_status_and_death(tmp_path))


def _check_status_and_death(tmp_path: Path) -> None:
    assert forkstart.can_fork()
    with open(tmp_path / "log", "w", encoding="utf-8") as f:
        p = forkstart.Forked(["--version"], f, _env())
        assert p.wait(timeout=60) == 0
        q = forkstart.Forked(["robot", "r1", "--mission-id", "m", "--connect",
                              "tcp/127.0.0.1:9", "--wait-timeout", "60"], f, _env())
        os.kill(q.pid, signal.SIGKILL)
        assert q.wait(timeout=30) == -signal.SIGKILL
    assert (tmp_path / "log").read_text(encoding="utf-8").strip()  # --version's line


def test_no_fork_once_zenohs_runtime_runs_here_whoever_opened_a_session(tmp_path: Path) -> None:
    """A session opened outside ``Node`` (``Node.opened`` does not know of it) still starts
    Zenoh's runtime threads, which outlive it: a child forked then would have a dead session."""
    _fresh(_after_a_session, tmp_path)


def _after_a_session(tmp_path: Path) -> None:
    def body() -> None:
        import zenoh

        assert forkstart.can_fork() and not forkstart.zenoh_started()
        cfg = zenoh.Config()
        cfg.insert_json5("scouting/multicast/enabled", "false")
        zenoh.open(cfg).close()
        assert forkstart.zenoh_started() and not forkstart.can_fork()
    _report(tmp_path, body)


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



def test_a_large_missions_start_is_made_once_and_taken_only_when_it_is_the_brokers() -> None:
    """Above ``CBMConfig.big`` actions the launcher also makes the mission's start (stage 1,
    the first plans, the split: ``agents.broker.rosters.start_of``) before the fork; the
    broker takes it for the same mu, k and big; a robot takes the stage 1 only when the
    broker's is exactly it, and a plan unchecked only when it is one made and checked here."""
    import math

    from agents.broker.rosters import start_of
    from agents.roster import roster_mission
    from agents.stage1wire import pack_stage1
    from mission.check import valid_genotype
    from mission.decompose import decompose
    from mission.problem import compile_mission
    from scenarios.greenhouse import generate_greenhouse
    from transport.messages import mission_digest

    data = generate_greenhouse(60, math.ceil(60 / 4), {"ugv": 2, "mobile_manipulator": 1,
                                                      "stationary_manipulator": 1}, 1)
    data["name"] = "big4"
    base = compile_mission(data, "big4")
    robots = list(base.robot_ids)
    preload.prepare(base, robots, None, lambda p: start_of(p, 10, 5, None))
    digest = mission_digest(roster_mission(base, robots), None)
    assert preload.take_start(digest, base.source, 10, 4, None) is None  # another k
    pre = preload.take_start(digest, base.source, 10, 5, None)
    assert pre is not None and pre.start is not None and pre.start.first_plans
    assert pre.start.split_plans and pre.start.stage1 is not None
    assert preload.take_start(digest, base.source, 10, 5, None) is None  # once
    start = pre.start
    # a robot (its own copy of the launcher's memory): the compile, then the start
    preload.prepare(base, robots, None, lambda p: start_of(p, 10, 5, None))
    problem = preload.take(digest, base.source)
    assert problem is not None
    own = compile_mission(roster_mission(base, robots), base.source, None)
    broker_stage1 = pack_stage1(own, decompose(own, mu=10, k=5))  # the broker's, on the wire
    dec = preload.stage1_for(problem, broker_stage1, 10, 5)
    assert dec is not None and dec.problem is problem
    assert preload.stage1_for(problem, broker_stage1, 10, 4) is None
    other = broker_stage1.model_copy(update={"est": [x + 1.0 for x in broker_stage1.est]})
    assert preload.stage1_for(problem, other, 10, 5) is None  # not exactly it: checked
    assert preload.stage1_for(own, broker_stage1, 10, 5) is None  # not the compile taken
    plan = start.first_plans[0].routes
    assert preload.known_plan(problem, plan) == valid_genotype(problem, plan)
    changed = [list(r) for r in plan]
    moved = next(i for i, r in enumerate(changed) if r)
    changed[(moved + 1) % len(changed)].append(changed[moved].pop())
    assert preload.known_plan(problem, changed) is None  # not one made here: checked
    assert preload.known_plan(own, plan) is None


def test_the_kernels_warmed_before_the_fork_include_the_routing_fast_paths() -> None:
    """``warm_all``'s routing mission is one the fast path applies to (route search, O(1)
    moves): else a routing run's robots, or the test workers, each compile those kernels at
    the same moment (a unit test under xdist ran past pytest-timeout's 300 s compiling)."""
    import numpy as np

    from agents import runtime
    from agents.search.cbm import CBMAgent, CBMConfig
    from agents.search.routing import routing_applicable
    from mission.decompose import decompose
    from mission.problem import compile_mission

    p = compile_mission(runtime._warm_routing(np.random.default_rng(0)), "warm-up routing")
    agent = CBMAgent("w", p, decompose(p, mu=10, k=5), np.random.default_rng(0),
                     CBMConfig(population=4))
    agent.initialise()
    assert routing_applicable(agent.ctx)
    assert "route_search" in {op.name for op in agent.ops if op.applicable(agent.ctx)}
    # the launcher warms them only for a mission they may serve: not a greenhouse
    from scenarios import load

    assert runtime.routing_possible(p) and not runtime.routing_possible(load("greenhouse", 4))
