"""Faults: robots killed (SIGKILL) and frozen (SIGSTOP) mid-planning, a frozen robot woken up,
the broker killed and restarted, a robot lost after consensus, lossy and partitioned links.

Every process runs in its own session; process groups are killed in the finalizer, whatever
happens. Waits are on results, statuses and liveliness with deadlines, never fixed sleeps.
No log may hold a traceback. The unit tests at the end need no network.
"""

from __future__ import annotations

import json
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from procutil import Procs, free_port, greenhouse_export, wait_until
from validator import check_plan

ROOT = Path(__file__).resolve().parents[2]
PY = sys.executable
#: generous: a loaded 2-core box takes 2-3 s to start a robot and compile its mission
RUN_TIMEOUT = 120


def logs_text(tmp: Path) -> str:
    return "\n".join(f"--- {f}\n{f.read_text(errors='replace')[-4000:]}"
                     for f in sorted(tmp.rglob("*.log")))


def assert_clean_logs(tmp: Path) -> None:
    for f in tmp.rglob("*.log"):
        text = f.read_text(errors="replace")
        assert "Traceback" not in text, f"{f}:\n{text[-4000:]}"
        assert "internal error" not in text, f"{f}:\n{text[-4000:]}"
    out = ROOT / "out"
    if out.is_dir():  # runs of the project's own commands log there
        for f in out.rglob("*.log"):
            assert "Traceback" not in f.read_text(errors="replace"), f


def until(fn: Callable[[], Any], timeout: float, what: str, tmp: Path) -> Any:
    return wait_until(fn, timeout, what, lambda: logs_text(tmp), poll=0.1)


def run(procs: Procs, tmp: Path, setup: int, faults: str, time_limit: float = 6,
        seed: int = 1, *extra: str) -> dict[str, Any]:
    """`mrplan run` with faults; its plan (the launcher must end with status 0)."""
    out, logs = tmp / "plan.json", tmp / "logs"
    procs.pid_files.append(logs / "pids.json")
    p = procs.start("run", "run", "greenhouse", "--setup", str(setup), "--seed", str(seed),
                    "--time-limit", str(time_limit), "--faults", faults, "--no-pictures",
                    "--listen", f"tcp/127.0.0.1:{free_port()}", "--out", str(out),
                    "--logs", str(logs), *extra)
    try:
        rc = p.wait(timeout=RUN_TIMEOUT)
    except subprocess.TimeoutExpired:
        raise AssertionError(f"mrplan run did not end\n{logs_text(tmp)}") from None
    assert rc == 0, logs_text(tmp)
    assert_clean_logs(tmp)
    return json.loads(out.read_text())


def rosters(plan: dict[str, Any]) -> list[dict[str, Any]]:
    return plan["stats"]["faults"]["rosters"]


# --------------------------------------------------------------------------- process faults


def test_kill_of_the_mobile_manipulator_mid_planning_switches_every_plant(procs, tmp_path):  # type: ignore[no-untyped-def]
    """Setup 5 (makespan only) plans every plant through the mobile manipulator; SIGKILL it
    while planning: the survivors' plan sends every plant through the stationary branch."""
    plan = run(procs, tmp_path, 5, "kill:mm-1@4")
    assert check_plan(greenhouse_export(5), plan) == []
    assert plan["schedules"]["mm-1"] == []
    assert not [a for a in plan["actions"] if a.startswith(("l_", "r_"))]
    assert all(b[0].startswith("stationary") for b in plan["branches"].values())
    f = plan["stats"]["faults"]
    kill = f["process"][0]
    assert kill["robot"] == "mm-1" and kill["action"] == "kill"
    assert 0 <= kill["detected_after_s"] < 1.0  # the kernel closes its sockets: milliseconds
    assert rosters(plan)[-1]["robots"] == ["ugv-1", "arm-1"] and rosters(plan)[-1]["revision"] == 1
    assert plan["roster"] == ["ugv-1", "arm-1"] and plan["stats"]["agents"] == 2
    assert plan["stats"]["consensus"]["acks"]["mm-1"] == "lost"
    assert plan["stats"]["consensus"]["not_agreed"] == []


def test_freeze_mid_planning_is_noticed_within_the_lease(procs, tmp_path):  # type: ignore[no-untyped-def]
    """SIGSTOP, never continued: noticed when the 1 s lease runs out; the plan leaves it out."""
    plan = run(procs, tmp_path, 4, "stop:ugv-1@3-1000")
    assert check_plan(greenhouse_export(4), plan) == []
    assert plan["schedules"]["ugv-1"] == []
    stop = plan["stats"]["faults"]["process"][0]
    assert stop["action"] == "stop" and stop["robot"] == "ugv-1"
    assert 0.2 < stop["detected_after_s"] < 3.5
    assert rosters(plan)[-1]["robots"] == ["mm-1", "arm-1"]
    # without the ugv nobody carries plants to the arm: every plant goes the mobile way
    assert all(b[0].startswith("mobile") for b in plan["branches"].values())


def test_a_frozen_robot_that_wakes_up_is_taken_back(procs, tmp_path):  # type: ignore[no-untyped-def]
    plan = run(procs, tmp_path, 4, "stop:mm-1@2-4", 7)
    assert check_plan(greenhouse_export(4), plan) == []
    f = plan["stats"]["faults"]
    assert [p["action"] for p in f["process"]] == ["stop", "cont"]
    assert all("detected_after_s" in p for p in f["process"])
    rs = rosters(plan)
    full = ["ugv-1", "mm-1", "arm-1"]
    assert rs[0]["robots"] == full and ["ugv-1", "arm-1"] in [r["robots"] for r in rs]
    assert rs[-1]["robots"] == full and "back mm-1" in rs[-1]["reason"]
    assert plan["roster"] == ["ugv-1", "mm-1", "arm-1"]
    assert plan["stats"]["consensus"]["acks"] == {"ugv-1": "ok", "mm-1": "ok", "arm-1": "ok"}


# --------------------------------------------------------------------------- links


def test_lossy_garbling_partitioned_links_still_end_with_a_plan(procs, tmp_path):  # type: ignore[no-untyped-def]
    plan = run(procs, tmp_path, 4, "drop:0.3,corrupt:0.05,partition:ugv-1|mm-1+arm-1@1-5")
    assert check_plan(greenhouse_export(4), plan) == []
    st = plan["stats"]
    link = st["faults"]["link"]
    assert link["broker"]["dropped"] > 0  # the broker's receive path is filtered too
    assert sum(c["dropped"] for c in link.values()) > 0
    assert sum(c["partitioned"] for c in link.values()) > 0
    assert st["consensus"]["not_agreed"] == []


# --------------------------------------------------------------------------- the broker


def _get(node: Any, key: str) -> dict[str, Any] | None:
    for _, payload in node.get(key, timeout=2.0):
        try:
            return json.loads(payload)
        except ValueError:
            return None
    return None


def test_broker_killed_and_restarted_then_a_robot_lost_after_consensus(procs, tmp_path):  # type: ignore[no-untyped-def]
    """The broker dies mid-planning (SIGKILL) and a new one takes over from the robots; it
    dies again after consensus and the next one serves the same plan; then a robot dies and
    the broker replans what is left as revision 1."""
    from transport.config import SessionSettings
    from transport.node import Node

    ep = f"tcp/127.0.0.1:{free_port()}"
    mid = "gh-restart"
    broker = ["broker", "greenhouse", "--setup", "4", "--mission-id", mid, "--time-limit", "6",
              "--listen", ep, "--serve", "--no-pictures", "--replan-at", "300",
              "--replan-time", "1"]
    procs.start("broker", *broker, "--out", str(tmp_path / "plan-1.json"))
    for rid in ("ugv-1", "mm-1", "arm-1"):
        procs.start(rid, "robot", rid, "--mission-id", mid, "--connect", ep, "--serve")
    node = Node(SessionSettings(listen=["tcp/127.0.0.1:0"], connect=[ep]), "test", mid)
    try:
        def searching() -> bool:
            st = _get(node, f"mrplan/{mid}/status")
            return bool(st and st.get("status") == "planning" and st.get("best")
                        and st.get("search_s", 0) > 1.0)

        until(searching, 90, "the search", tmp_path)
        procs.kill("broker")
        # the robots keep searching without a broker
        def progress_without_broker() -> bool:
            return all("going on" in (tmp_path / f"{r}.log").read_text() for r in
                       ("ugv-1", "mm-1", "arm-1"))

        until(progress_without_broker, 10, "the robots to notice the broker's death", tmp_path)
        procs.start("broker", *broker, "--out", str(tmp_path / "plan-2.json"))

        def plan() -> dict[str, Any] | None:
            p = _get(node, f"mrplan/{mid}/result")
            return p if p and "schedules" in p else None

        first = until(plan, 90, "the restarted broker's plan", tmp_path)
        assert check_plan(greenhouse_export(4), first) == []
        restored = first["stats"]["faults"]["restored"]
        assert sorted(restored["from"]) == ["arm-1", "mm-1", "ugv-1"]
        assert restored["searched_s"] > 1.0 and restored["best"] is not None
        st = _get(node, f"mrplan/{mid}/status")
        assert st is not None and st["status"] == "done" and st["revision"] == 0

        # killed after consensus: the robots hand the plan to the next broker
        procs.kill("broker")
        until(lambda: _get(node, f"mrplan/{mid}/result") is None, 10, "the broker gone",
              tmp_path)
        procs.start("broker", *broker, "--out", str(tmp_path / "plan-3.json"))
        again = until(plan, 60, "the plan served again", tmp_path)
        assert again == first
        st = until(lambda: _get(node, f"mrplan/{mid}/status"), 10, "a status", tmp_path)
        assert st["restored"]["plan_revision"] == 0

        # a robot dies after consensus: revision 1, planned from 300 s into the plan
        procs.kill("arm-1")

        def revised() -> dict[str, Any] | None:
            p = plan()
            return p if p and p.get("revision") == 1 else None

        new = until(revised, 60, "revision 1 of the plan", tmp_path)
        assert check_plan(greenhouse_export(4), new) == []
        assert new["roster"] == ["ugv-1", "mm-1"]
        assert all(e["start_s"] <= 300 for e in new["schedules"]["arm-1"])
        for rid, entries in first["schedules"].items():
            done = [e for e in entries if e["finish_s"] <= 300]
            assert [e["action"] for e in new["schedules"][rid][: len(done)]] == \
                [e["action"] for e in done] or new["replan"]["abandoned"]
        info = new["stats"]["replans"][-1]
        assert info["dead"] == ["arm-1"] and info["at_s"] == 300
        st = _get(node, f"mrplan/{mid}/status")
        assert st is not None and st["revision"] == 1 and st["replanned"]["dead"] == ["arm-1"]
        # the robots keep the revision (for the next broker)
        until(lambda: "plan revision 1 kept" in (tmp_path / "ugv-1.log").read_text(), 15,
              "ugv-1 to keep revision 1", tmp_path)
    finally:
        node.close()
    assert_clean_logs(tmp_path)


# --------------------------------------------------------------------------- units


def test_faults_grammar_allows_the_broker_in_a_partition() -> None:
    from transport.errors import TransportError
    from transport.faults import parse_faults

    plan = parse_faults("partition:broker+ugv-1|mm-1@1-2,drop:0.1", ["ugv-1", "mm-1"])
    assert plan.partitions[0].separates("broker", "mm-1")
    assert plan.describe()["drop"] == 0.1
    with pytest.raises(TransportError, match="robot-9"):
        parse_faults("kill:robot-9@1", ["ugv-1"])
    with pytest.raises(TransportError, match="broker"):
        parse_faults("kill:broker@1", ["ugv-1"])


def test_link_filter_repeats_with_its_seed() -> None:
    from transport.faults import LinkFilter, parse_faults

    plan = parse_faults("drop:0.3,corrupt:0.2")
    outs = []
    for _ in range(2):
        f = LinkFilter("a", plan, seed=7, clock=lambda: 10.0)
        f.start(0.0)
        outs.append([tuple(f.process("b", bytes(range(100)))) for _ in range(200)])
        assert f.dropped > 30 and f.corrupted > 10
    assert outs[0] == outs[1]


@pytest.fixture(scope="module")
def setup5_agent():  # type: ignore[no-untyped-def]
    from agents.search.cbm import CBMAgent
    from mission.decompose import decompose
    from mission.problem import compile_mission
    from scenarios import resolve

    data, source = resolve("greenhouse", 5)
    p = compile_mission(data, source)
    agent = CBMAgent("a", p, decompose(p), np.random.default_rng(1))
    agent.initialise()
    for _ in range(5):
        agent.run_cycle()
    return agent


def test_repaired_elites_leave_the_dead_robot_nothing(setup5_agent) -> None:  # type: ignore[no-untyped-def]
    from agents.roster import carried_seeds, quick_initialise, roster_problem
    from agents.search.cbm import CBMAgent
    from mission.check import completes_tree
    from mission.decompose import decompose

    old = setup5_agent
    assert any(old.problem.action_ids[a].startswith("l_") for r in old.best[0] for a in r)
    new_p = roster_problem(old.problem, ["ugv-1", "arm-1"])
    agent = CBMAgent("a", new_p, decompose(new_p), np.random.default_rng(2))
    seeds = carried_seeds(old, agent.ctx, np.random.default_rng(3))
    assert seeds
    for routes in seeds:
        assert len(routes) == 2
        acts = [a for r in routes for a in r]
        assert completes_tree(new_p, acts)
        assert not [a for a in acts if new_p.action_ids[a].startswith(("l_", "r_"))]
    quick_initialise(agent, seeds)
    assert agent.best is not None and 2 <= len(agent.population) <= agent.config.population
    # a robot coming back: the same genotypes, with an empty route for it
    back = roster_problem(old.problem, ["ugv-1", "mm-1", "arm-1"])
    agent3 = CBMAgent("b", back, decompose(back), np.random.default_rng(4))
    seeds3 = carried_seeds(agent, agent3.ctx, np.random.default_rng(5))
    assert seeds3 and all(len(r) == 3 and r[1] == () for r in seeds3)


def test_roster_of_robots_that_cannot_complete_the_mission() -> None:
    from agents.roster import roster_problem
    from mission.errors import MissionError
    from mission.problem import compile_mission
    from scenarios import resolve

    data, source = resolve("greenhouse", 4)
    p = compile_mission(data, source)
    with pytest.raises(MissionError):
        roster_problem(p, ["ugv-1"])


def test_merged_plan_with_abandoned_actions_is_valid() -> None:
    """``mission.replan.merge`` drops abandoned entries; the broker's tidy-up makes the
    travel after them and the totals true again."""
    from agents.broker import tidy_merged
    from agents.search.greedy import solve_greedy
    from mission.plan import Plan
    from mission.problem import compile_mission
    from mission.replan import merge, remaining_mission
    from scenarios import resolve

    data, source = resolve("greenhouse", 4)
    p = compile_mission(data, source)
    plan = Plan.from_json(solve_greedy(p).plan())
    found = False
    for at in (200.0, 300.0, 400.0, 600.0):
        mission, split = remaining_mission(p, plan, at, ["mm-1", "arm-1"])
        new = Plan.from_json(solve_greedy(compile_mission(mission)).plan()) \
            if mission["tree"] else None
        merged = tidy_merged(p, merge(p, split, new, 1))
        assert check_plan(greenhouse_export(4), merged.to_json()) == [], at
        found = found or bool(split.abandoned)
    assert found  # the case that needs the tidy-up came up
