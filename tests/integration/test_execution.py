"""Execution with real processes (``mrplan run --execute``): a late action, a failed one, a
robot killed mid-execution, a robot frozen and woken; every run ends with each action of
the plan in force done exactly once, or reported.

High speed-ups keep every run to seconds of execution; waits are on the processes and the
broker's status, never fixed sleeps; ports are free ones; every process group is killed at
teardown (``procs``)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from procutil import Procs, free_port, greenhouse_export, wait_until
from test_faults import assert_clean_logs, logs_text
from validator import check_plan

from transport.teamkeys import write_signing_keys

ROOT = Path(__file__).resolve().parents[2]
TINY = str(ROOT / "tests" / "data" / "tiny.yaml")
RUN_TIMEOUT = 180
RUNTIME_WAIT = 120


def run(procs: Procs, tmp: Path, mission: list[str], faults: str, speedup: float,
        *extra: str, watch: Any = None) -> dict[str, Any]:
    """``mrplan run ... --execute`` to its end (status 0); its final plan."""
    out, logs = tmp / "plan.json", tmp / "logs"
    procs.pid_files.append(logs / "pids.json")
    ep = f"tcp/127.0.0.1:{free_port()}"
    args = ["run", *mission, "--time-limit", "2", "--execute", "--speedup", str(speedup),
            "--replan-time", "0.5", "--no-pictures", "--listen", ep, "--out", str(out),
            "--logs", str(logs), *extra]
    if faults:
        args += ["--faults", faults]
    p = procs.start("run", *args)
    if watch is not None:
        watch(ep, p)
    try:
        rc = p.wait(timeout=RUN_TIMEOUT)
    except subprocess.TimeoutExpired:
        raise AssertionError(f"mrplan run did not end\n{logs_text(tmp)}") from None
    assert rc == 0, logs_text(tmp)
    assert_clean_logs(tmp)
    return json.loads(out.read_text())


def assert_done_once(plan: dict[str, Any]) -> dict[str, Any]:
    """Every action of the plan in force done exactly once, in the order precedence wants,
    or reported abandoned; the report."""
    ex = plan["execution"]
    assert ex["complete"] and ex["not_done"] == [] and ex["abandoned"] == [], ex["not_done"]
    assert ex["done_more_than_once"] == [] and ex["executed_once"]
    executed = {e["action"]: e for es in ex["executed"].values() for e in es}
    in_plan = {e["action"] for es in plan["schedules"].values() for e in es}
    assert set(executed) == in_plan
    assert all(e["status"] == "done" and e["finish_s"] >= e["start_s"] for e in executed.values())
    return ex


def _starts_after_preds(ex: dict[str, Any], pairs: list[tuple[str, str]]) -> None:
    """Every action started after its predecessors finished, by the reports, over the
    whole execution: a repair never plans an action that must come before one done or
    running (issue 21: it is impossible, and reported)."""
    executed = {e["action"]: e for es in ex["executed"].values() for e in es}
    for a, b in pairs:
        if a in executed and b in executed:
            assert executed[b]["start_s"] >= executed[a]["finish_s"] - 1e-6, (a, b)


def assert_keeps_every_rule(mission: dict[str, Any], plan: dict[str, Any]) -> None:
    """The plan as executed against the independent validator: no breach at all, but the
    task tree's where the report names the task impossible (with why); the report says
    every rule holds."""
    ex = plan["execution"]
    impossible = {i["task"]: i for i in ex.get("impossible") or []}
    for i in impossible.values():
        assert i["why"] and i["kept_successors"] or "no robot alive" in i["why"], i
    problems = check_plan(mission, plan)
    for p in problems:  # a tree line names its task quoted, or on its path ("> plant(..)(XOR)")
        assert p.startswith("tree: ") and any(
            f"'{t}'" in p or f"> {t}(" in p for t in impossible), problems
    assert ex["rules"]["hold"] is True and ex["rules"]["broken"] == {}, ex["rules"]
    assert sorted(ex["rules"]["excused"]["impossible"]) == sorted(impossible)


def test_a_late_action_shifts_its_successor_on_another_robot_without_a_revision(procs, tmp_path):  # type: ignore[no-untyped-def]
    plan = run(procs, tmp_path, [TINY], "late:ugv-1:move-1+30,late:ugv-2:move-1+30", 20,
               "--repair-delay", "100")
    ex = assert_done_once(plan)
    assert ex["revisions"] == [] and plan.get("revision") == 0
    move = next(e for es in ex["executed"].values() for e in es if e["action"] == "move-1")
    assert move["finish_s"] - move["start_s"] >= 30  # planned 4-6 s, plus 30
    process = next(e for es in ex["executed"].values() for e in es
                   if e["action"] in ("weld", "weld-mobile"))
    assert process["start_s"] >= move["finish_s"]  # from move-1's report, not the plan
    assert process["start_s"] > process["planned_start_s"] + 25
    # the plan as executed: its makespan is the execution's (move-1's robot may drive back
    # to its depot after it), the plan's own figure is beside it
    assert ex["completion_s"] > ex["planned"]["makespan_s"] + 25
    assert plan["makespan_s"] >= ex["completion_s"] - 1e-3  # completion_s: to the ms


def test_a_failed_action_is_done_again(procs, tmp_path):  # type: ignore[no-untyped-def]
    plan = run(procs, tmp_path, [TINY], "fail:ugv-1:move-1,fail:ugv-2:move-1", 20,
               "--repair-delay", "100")
    ex = assert_done_once(plan)
    move = next(e for es in ex["executed"].values() for e in es if e["action"] == "move-1")
    assert move["attempts"] == 2 and move["failures"] == 1 and ex["failures"] == 1
    _starts_after_preds(ex, [("move-1", "weld"), ("move-1", "weld-mobile")])


def _greenhouse_pairs() -> list[tuple[str, str]]:
    from mission.execution import precedence
    from mission.problem import compile_mission
    from scenarios import resolve

    data, source = resolve("greenhouse", 4)
    return [(p, a) for a, ps in precedence(compile_mission(data, source)).items() for p in ps]


def _whole_mission_figures(plan: dict[str, Any], ex: dict[str, Any]) -> None:
    """The final plan's figures are the execution's over the whole mission, not the last
    revision's: makespan the completion (no robot of the greenhouse drives back), cost every
    action done, lower bound that of the whole mission's actions from time 0."""
    from mission.bounds import lower_bound
    from mission.problem import compile_mission
    from scenarios import resolve

    data, source = resolve("greenhouse", 4)
    problem = compile_mission(data, source)
    assert abs(plan["makespan_s"] - ex["completion_s"]) < 1e-3, (plan["makespan_s"], ex)
    entries = [e for es in plan["schedules"].values() for e in es]
    assert abs(plan["makespan_s"] - max(e["finish_s"] for e in entries)) < 1e-6
    assert abs(plan["cost_kj"] - sum(e["cost_kj"] for e in entries)) < 1e-6
    lb = lower_bound(problem, [problem.action_index[e["action"]] for e in entries]).value
    assert abs(plan["stats"]["lower_bound_s"] - lb) < 1e-3
    assert abs(plan["stats"]["gap"] - (plan["makespan_s"] - lb) / lb) < 1e-3


def test_a_robot_killed_mid_execution_is_repaired_and_the_survivors_finish(procs, tmp_path):  # type: ignore[no-untyped-def]
    seen: dict[str, Any] = {}

    def watch(ep: str, p: subprocess.Popen[str]) -> None:
        """While it executes: ``mrplan status`` shows done / running / waiting per robot."""
        def executing() -> bool:
            r = subprocess.run([sys.executable, "-m", "mrplan", "status", "greenhouse-4",
                                "--connect", ep, "--timeout", "2", "--json"], cwd=ROOT,
                               capture_output=True, text=True, timeout=60)
            st = json.loads(r.stdout) if r.returncode == 0 and r.stdout.strip() else {}
            if st.get("status") == "executing":
                seen["status"] = st
                words = subprocess.run([sys.executable, "-m", "mrplan", "status",
                                        "greenhouse-4", "--connect", ep], cwd=ROOT,
                                       capture_output=True, text=True, timeout=60)
                seen["words"] = words.stdout
                return True
            return p.poll() is not None

        wait_until(executing, RUN_TIMEOUT, "the execution", lambda: logs_text(tmp_path),
                   poll=0.2)

    plan = run(procs, tmp_path, ["greenhouse", "--setup", "4"], "kill:ugv-1@m200", 100,
               watch=watch)
    ex = assert_done_once(plan)
    assert_keeps_every_rule(greenhouse_export(4), plan)  # the plan as executed, too
    _whole_mission_figures(plan, ex)
    line = f"greenhouse-4: executed in {plan['makespan_s']:.1f} s"
    assert line in procs.log("run"), procs.log("run")
    rev = ex["revisions"][0]
    assert rev["cause"] == "lost ugv-1" and rev["alive"] == ["mm-1", "arm-1"]
    assert rev["fault_to_revision_s"] < 5.0 and rev["acks"] == {"mm-1": "ok", "arm-1": "ok"}
    assert plan["revision"] >= 1 and plan["roster"] == ["mm-1", "arm-1"]
    assert all(e["finish_s"] <= rev["at_s"] + 1e-6 for e in ex["executed"]["ugv-1"])
    _starts_after_preds(ex, _greenhouse_pairs())
    st = seen.get("status")
    if st is not None and st.get("status") == "executing":  # the run may end first
        assert set(st["execution"]["robots"]) == {"ugv-1", "mm-1", "arm-1"}
        assert "ugv-1:" in seen["words"] and "waiting" in seen["words"]


def test_the_mobile_manipulator_killed_mid_execution_every_rule_of_the_mission_holds(  # type: ignore[no-untyped-def]
        procs, tmp_path):
    """Issue 21: with mm-1 lost, its plants can only go through the workspace, where their
    groups' batches may have run already. The plan as executed keeps every precedence pair
    of the exported mission: each such plant is planned a legal way (its group's batch not
    started yet) or reported impossible, with the kept batch actions named."""
    # mm-1 does not come back: the broker waits --wait-timeout for it before it reports a
    # task that only mm-1 could still do impossible (the default, 60 s, is long for a test)
    plan = run(procs, tmp_path, ["greenhouse", "--setup", "4", "--seed", "2"],
               "kill:mm-1@m150", 200, "--wait-timeout", "15")
    ex = assert_done_once(plan)
    assert_keeps_every_rule(greenhouse_export(4), plan)
    _starts_after_preds(ex, _greenhouse_pairs())
    assert "every rule of the mission holds" in procs.log("run"), procs.log("run")
    if not ex["revisions"]:  # a run that never repaired is a skip with its reason, or fails
        left = [e["action"] for e in plan["schedules"].get("mm-1", []) if e["finish_s"] > 150]
        assert not left, f"mm-1 killed at 150 s with {left} to do, and no revision"
        pytest.skip("the plan of consensus left mm-1 nothing after its kill at 150 s: "
                    "no repair to check")
    # the first revision for the loss in force; an attempt before it may have failed and not
    # been published (it says why), as a revision that fails the checks must not be
    assert ex["revisions"][0]["cause"] == "lost mm-1", ex["revisions"]
    failed = [r for r in ex["revisions"] if "error" in r]
    assert all(r["cause"] == "lost mm-1" and r["error"] for r in failed), failed
    rev = next(r for r in ex["revisions"] if r["cause"] == "lost mm-1" and "error" not in r)
    assert rev["impossible"] == ex["impossible"]


def test_a_frozen_robot_that_comes_back_gets_work_again(procs, tmp_path):  # type: ignore[no-untyped-def]
    plan = run(procs, tmp_path, ["greenhouse", "--setup", "4"], "stop:ugv-1@m100-m600", 100)
    ex = assert_done_once(plan)
    causes = [r["cause"] for r in ex["revisions"]]
    assert "lost ugv-1" in causes and "back ugv-1" in causes, causes
    back = next(r for r in ex["revisions"] if r["cause"] == "back ugv-1")
    assert "ugv-1" in back["alive"] and "ugv-1" in plan["roster"]
    assert any(e["start_s"] >= back["at_s"] for e in ex["executed"]["ugv-1"])
    _starts_after_preds(ex, _greenhouse_pairs())


def _broker_pid(pids: Path) -> int | None:
    try:
        return int(json.loads(pids.read_text())["broker"])
    except (OSError, ValueError, KeyError):
        return None


def _kill_broker(tmp: Path, p: subprocess.Popen[str]) -> None:
    """SIGKILL of the broker (in a session of its own); until the launcher starts it again."""
    import os
    import signal

    pids = tmp / "logs" / "pids.json"
    first = _broker_pid(pids)
    assert first is not None and p.poll() is None, logs_text(tmp)
    os.killpg(first, signal.SIGKILL)
    wait_until(lambda: _broker_pid(pids) not in (None, first), 30,
               "the launcher to start the broker again", lambda: logs_text(tmp))


def _amend(ep: str, keys: Path, *what: str) -> dict[str, Any]:
    r = subprocess.run([sys.executable, "-m", "mrplan", "amend", "tiny", *what, "--connect", ep,
                        "--team", str(keys / "team.json"), "--key", str(keys / "launcher.key")],
                       cwd=ROOT, capture_output=True, text=True, timeout=90)
    return {"rc": r.returncode, "out": r.stdout, "err": r.stderr}


def test_amendments_add_and_cancel_tasks_and_a_restarted_broker_goes_on_with_them(  # type: ignore[no-untyped-def]
        procs, tmp_path):
    """While move-1 runs (60 s late at speed-up 2): scan-2 added after it, the process task
    cancelled (its weld, waiting on move-1, never started), then the broker killed: the
    launcher starts it again, it takes back the amended mission, the revision in force, what
    is done and what runs from the robots, and carries the execution to its end."""
    add = tmp_path / "add.yaml"
    add.write_text("tree: {action: scan-2}\n"
                   "actions:\n  - {id: scan-2, at: [0, 2], by: {ugv: {duration_s: 5, "
                   "cost_kj: 0.1}}}\n"
                   "precedence: [[move-1, scan-2]]\n")
    # the operator amends with the team's launcher key (a run's own keys die with it and
    # never sit in the logs: issue 22)
    keys = tmp_path / "keys"
    write_signing_keys(keys, ["ugv-1", "ugv-2", "arm-1"], "tiny")
    answers: list[dict[str, Any]] = []

    def watch(ep: str, p: subprocess.Popen[str]) -> None:
        def executing() -> bool:
            r = subprocess.run([sys.executable, "-m", "mrplan", "status", "tiny", "--connect",
                                ep, "--json"], cwd=ROOT, capture_output=True, text=True,
                               timeout=60)
            if r.returncode == 0 and '"executing"' in r.stdout:
                return True
            return p.poll() is not None

        def revision_2() -> bool:  # the cancel's revision in force
            r = subprocess.run([sys.executable, "-m", "mrplan", "status", "tiny", "--connect",
                                ep, "--json"], cwd=ROOT, capture_output=True, text=True,
                               timeout=60)
            st = json.loads(r.stdout) if r.returncode == 0 and r.stdout.strip() else {}
            return (st.get("execution") or {}).get("revision") == 2 or p.poll() is not None

        wait_until(executing, RUN_TIMEOUT, "the execution", lambda: logs_text(tmp_path),
                   poll=0.2)
        answers.append(_amend(ep, keys, "--add", str(add)))
        answers.append(_amend(ep, keys, "--cancel", "process"))
        wait_until(revision_2, 60, "revision 2", lambda: logs_text(tmp_path), poll=0.2)
        _kill_broker(tmp_path, p)

    plan = run(procs, tmp_path, [TINY], "late:ugv-1:move-1+60,late:ugv-2:move-1+60", 2,
               "--repair-delay", "100", "--team", str(keys / "team.json"), watch=watch)
    assert [a["rc"] for a in answers] == [0, 0], answers
    ex = assert_done_once(plan)
    executed = {e["action"]: e for es in ex["executed"].values() for e in es}
    move = executed["move-1"]
    # the amendments: scan-2 done after move-1; the cancelled process's weld never started
    assert executed["scan-2"]["status"] == "done"
    assert executed["scan-2"]["start_s"] >= move["finish_s"]
    assert not {"weld", "weld-mobile"} & set(executed), executed
    assert not {"weld", "weld-mobile"} & {e["action"] for es in plan["schedules"].values()
                                          for e in es}
    assert ex["cancelled"] == [{"action": a, "status": "not done", "robot": None}
                               for a in ("weld", "weld-mobile")], ex["cancelled"]
    # the restart: after the amendments, while move-1 ran
    assert "starting it again (1 of 3)" in procs.log("run")
    back = ex["restarts"][0]
    # move-1 running at the kill; how much else is done by then depends on the machine's speed
    assert back["revision"] == 2 and back["running"] >= 1, back
    # the robots that answered the restarted broker (all three, unless one reconnects late)
    assert back["from"] and set(back["from"]) <= {"ugv-1", "ugv-2", "arm-1"}, back
    assert back["taken"] >= 1, back
    assert move["attempts"] == 1 and move["finish_s"] - move["start_s"] >= 60
    assert move["start_s"] < back["at_s"] < move["finish_s"]
    # the amended mission went on: revision 2 (add, cancel) from the plan held
    assert plan["revision"] == 2 and ex["revisions"] == []  # their records died with it
    assert ex["amendments"] == [{"request": "(before the restart)", "from": "the plan held",
                                 "ok": True, "added": ["scan-2"],
                                 "cancelled": ["weld", "weld-mobile"]}], ex["amendments"]


