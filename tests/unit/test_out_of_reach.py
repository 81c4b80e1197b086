"""A robot out of reach during an execution (issue 21, the fault soak's findings): a robot
frozen or cut off never ends an action a revision gave away before it has checked in
(``agents.robot.execute``), and a task left out for want of a robot alive is planned again
when that robot comes back (``agents.broker.repair.awaited``). No process, no network."""

from __future__ import annotations

import threading
import time
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest

from mission.execution import Execution, precedence
from mission.plan import Plan, ReplanRecord, ScheduledAction
from mission.problem import Problem, compile_mission
from mission.replan import remaining_mission

TINY = Path(__file__).resolve().parents[1] / "data" / "tiny.yaml"

#: a robot's configuration as the executor reads it: the sim driver
SIM = SimpleNamespace(driver="sim", driver_lease=1.0)


@pytest.fixture(scope="module")
def tiny() -> Problem:
    from mission.io import read_mission_data

    return compile_mission(read_mission_data(TINY), str(TINY))


@pytest.fixture(scope="module")
def arm_only() -> Problem:
    """tiny with the weld the arm's alone (no mobile weld): only arm-1 can do it."""
    from mission.io import read_mission_data

    data = read_mission_data(TINY)
    data["tree"]["children"][1] = {"action": "weld"}
    data["actions"] = [a for a in data["actions"] if a["id"] != "weld-mobile"]
    data["precedence"] = [["move-1", "weld"]]
    return compile_mission(data, "tiny, arm-only weld")


def _plan(revision: int, **schedules: list[tuple[str, float, float]]) -> Plan:
    return Plan(mission="tiny", makespan_s=14.0, cost_kj=1.0, revision=revision,
                started_at=0.0,
                schedules={r: [ScheduledAction(action=a, start_s=s, finish_s=f)
                               for a, s, f in es] for r, es in schedules.items()})


def _scanning(tiny: Problem, check_in: Any) -> tuple[Any, Any, list[tuple[str, str, float]],
                                                     dict[str, float]]:
    """ugv-2's executor with its scan (1-6 s) started at 1 s; the robot, what it sent, and
    its mission clock."""
    from agents.robot.execute import Executor

    plan = _plan(0, **{"ugv-1": [("move-1", 0.0, 4.0)], "ugv-2": [("scan", 1.0, 6.0)],
                       "arm-1": [("weld", 4.0, 14.0)]})
    empty = SimpleNamespace(drain=lambda: [], stale=lambda: False)
    robot = SimpleNamespace(rid="ugv-2", config=SIM, problem=tiny, mission=None, amended=None, plan=plan,
                            plan_revision=0, events_box=empty, exec_box=empty, ignored=0,
                            check_in=check_in)
    ex = Executor(robot)  # type: ignore[arg-type]
    sent: list[tuple[str, str, float]] = []
    ex._publish = lambda event, action, t, quiet=False, **kw: sent.append((event, action, t))  # type: ignore[method-assign]
    clock = {"t": 1.0}
    ex.now = lambda: clock["t"]  # type: ignore[method-assign]
    ex.step()
    assert ("started", "scan", 1.0) in sent and ex.step_name == "run"
    return ex, robot, sent, clock


def test_a_robot_frozen_mid_action_takes_the_revision_that_gave_it_away_before_ending_it(
        tiny: Problem) -> None:
    """ugv-2 is frozen while it scans; the broker, taking it for lost, gives the scan to
    ugv-1 (revision 1). Back, its clock is past the scan's end, but it ends nothing before
    it has checked in: it fetches revision 1 and drops the scan, never reported finished
    (before: it reported it at once, and both robots had done it)."""
    moved = _plan(1, **{"ugv-1": [("move-1", 0.0, 4.0), ("scan", 5.0, 10.0)], "ugv-2": [],
                        "arm-1": [("weld", 4.0, 14.0)]})

    def check_in(wait_repair: bool = True) -> int:  # revision 1, and the robot fetches it
        robot.plan, robot.plan_revision = moved, 1
        return 1

    ex, robot, sent, clock = _scanning(tiny, check_in)
    ex.last_step = time.monotonic() - 30.0  # frozen for 30 s
    clock["t"] = 60.0
    ex.step()
    assert ex.revision == 0 and not [s for s in sent if s[0] == "finished"]
    ex.step()  # the fetched revision taken: the scan is ugv-1's now
    assert ex.revision == 1 and ex.cur is None
    assert not [s for s in sent if s[0] == "finished"], sent


def test_a_robot_that_checked_in_on_the_revision_in_force_ends_its_action(
        tiny: Problem) -> None:
    """No broker answers: the robot waits; the broker answers its own revision: it goes on
    and reports the scan finished."""
    answers: list[int | None] = [None, 0]
    ex, robot, sent, clock = _scanning(tiny, lambda wait_repair=True: answers.pop(0))
    ex.last_step = time.monotonic() - 30.0
    clock["t"] = 60.0
    ex.step()
    assert not [s for s in sent if s[0] == "finished"] and ex.unsure
    ex.next_check = 0.0
    ex.step()
    assert ("finished", "scan", 6.0) in sent and not ex.unsure and not answers


def test_silence_from_the_broker_makes_a_robot_check_in(tiny: Problem) -> None:
    calls: list[int] = []

    def check_in(wait_repair: bool = True) -> None:  # nobody answers
        calls.append(1)

    ex, robot, sent, clock = _scanning(tiny, check_in)
    ex.heard_at = time.monotonic() - 10.0  # no "go" for 10 s: cut off
    clock["t"] = 7.0
    ex.step()
    assert calls and not [s for s in sent if s[0] == "finished"]


@pytest.mark.parametrize("frozen", [True, False])
def test_only_a_robot_that_was_frozen_waits_out_a_repair_under_way(tiny: Problem,
                                                                   frozen: bool) -> None:
    """The broker is making a revision (its status: repairing). A robot that was frozen (it
    may be taken for lost, its scan given away) waits for it; one that was only cut off
    (no "go" for a while: the repair asked its records, it knows the scan runs) ends its
    scan (held through every long repair, the robots made the next one: soak seed 10029)."""
    def check_in(wait_repair: bool = True) -> int | None:  # revision 0, while repairing
        return None if wait_repair else 0

    ex, robot, sent, clock = _scanning(tiny, check_in)
    if frozen:
        ex.last_step = time.monotonic() - 30.0
    else:
        ex.heard_at = time.monotonic() - 10.0
    clock["t"] = 7.0
    ex.step()
    assert bool([s for s in sent if s[0] == "finished"]) is not frozen, sent


def _broker(problem: Problem, plan: Plan, lost: set[str], serving: set[str],
            wait_s: float = 60.0) -> tuple[Any, Any]:
    from agents.broker.state import Heard, Team
    from agents.broker.supervision import Supervision

    heard = Heard()
    heard.progress = {r: SimpleNamespace(phase="serving") for r in serving}  # type: ignore[misc]
    robots = list(problem.robot_ids)
    b = SimpleNamespace(base=problem, robots=robots, served=SimpleNamespace(plan=plan),
                        team=Team(present=set(robots) - lost, lost=set(lost)), heard=heard,
                        planning=SimpleNamespace(wait_timeout=wait_s, repair_delay=0.5),
                        lock=threading.Lock())
    sup = Supervision(Execution(plan, precedence(problem)), 1.0, 0.0, plan.makespan_s)
    return b, sup


def test_a_task_left_out_for_want_of_a_lost_robot_is_planned_again_when_it_is_back(
        arm_only: Problem) -> None:
    """arm-1 is lost after the move: the weld (the arm's alone) is reported impossible,
    `no robot alive can do weld`; the rest is done. The execution does not end: it waits
    for arm-1 (``awaited``), and arm-1 back makes a revision (``back arm-1``) that plans the
    weld again (before: 'every action is done' at once, and the weld was never done)."""
    from agents.broker.execution import _awaiting
    from agents.broker.repair import awaited, repair_cause

    done = _plan(0, **{"ugv-1": [("move-1", 0.0, 4.0)], "ugv-2": [("scan", 1.0, 6.0)],
                       "arm-1": [("weld", 4.0, 14.0)]})
    _, split = remaining_mission(arm_only, done, 5.0, ["ugv-1", "ugv-2"])
    assert [i["task"] for i in split.impossible] == ["weld"]
    assert split.impossible[0]["no_robot"] == ["weld"]
    in_force = _plan(1, **{"ugv-1": [("move-1", 0.0, 4.0)], "ugv-2": [("scan", 1.0, 6.0)]})
    in_force = in_force.model_copy(update={
        "roster": ["ugv-1", "ugv-2"],
        "replan": ReplanRecord(at_s=5.0, alive=["ugv-1", "ugv-2"],
                               impossible=split.impossible)})
    b, sup = _broker(arm_only, in_force, lost={"arm-1"}, serving=set())
    for r, a, s, f in (("ugv-1", "move-1", 0.0, 4.0), ("ugv-2", "scan", 1.0, 6.0)):
        sup.state.apply(r, "started", a, s)
        sup.state.apply(r, "finished", a, f)
    assert sup.state.complete()
    assert awaited(b, sup) == ["arm-1"] and _awaiting(b, sup)
    assert repair_cause(b, sup) is None  # arm-1 still away
    b.team.lost.clear()
    b.team.present.add("arm-1")
    b.heard.progress["arm-1"] = SimpleNamespace(phase="serving")
    assert repair_cause(b, sup) == "back arm-1"


def test_the_wait_for_a_robot_that_does_not_come_back_ends(arm_only: Problem) -> None:
    """Nobody out of the plan can do a task left out (or the wait is over): it ends."""
    from agents.broker.execution import _awaiting
    from agents.broker.repair import awaited

    record = {"task": "weld", "why": "no robot alive can do weld", "kept_successors": [],
              "no_robot": ["weld"]}
    plan = _plan(1, **{"ugv-1": [("move-1", 0.0, 4.0)]}).model_copy(update={
        "roster": ["ugv-1", "ugv-2"],
        "replan": ReplanRecord(at_s=5.0, alive=["ugv-1", "ugv-2"], impossible=[record])})
    b, sup = _broker(arm_only, plan, lost={"arm-1"}, serving=set(), wait_s=0.05)
    assert _awaiting(b, sup)  # the first look starts the wait
    time.sleep(0.1)
    assert not _awaiting(b, sup)
    sup.out_of_service["arm-1"] = {"at_s": 5.0, "refused": {}}
    assert awaited(b, sup) == []  # a robot out of service is not waited for


def test_an_action_dropped_while_it_ran_starts_over_when_it_is_planned_again(
        tiny: Problem) -> None:
    """arm-1's weld runs when arm-1 is lost: revision 1 drops it (nobody alive can do it);
    arm-1 is back (a new process) and revision 2 plans the weld on it again. It starts over:
    the old start is not its start (before: it ran 'since' the old start, and its finish
    made it last for the whole absence), and a dropped action done stays done."""
    ex = Execution(_plan(0, **{"ugv-1": [("move-1", 0.0, 4.0)], "ugv-2": [("scan", 1.0, 6.0)],
                               "arm-1": [("weld", 4.0, 14.0)]}), precedence(tiny))
    for r, e, a, t in (("ugv-1", "started", "move-1", 0.0), ("ugv-1", "finished", "move-1", 4.0),
                       ("ugv-2", "started", "scan", 1.0), ("arm-1", "started", "weld", 4.0),
                       ("ugv-2", "finished", "scan", 6.0)):
        assert ex.apply(r, e, a, t) is None
    ex.revise(_plan(1, **{"ugv-1": [("move-1", 0.0, 4.0)], "arm-1": []}))
    assert set(ex.dropped) == {"weld", "scan"}
    ex.revise(_plan(2, **{"ugv-1": [("move-1", 0.0, 4.0)], "ugv-2": [("scan", 1.0, 6.0)],
                          "arm-1": [("weld", 900.0, 910.0)]}))
    assert ex.actions["weld"].status == "waiting" and ex.actions["weld"].start is None
    assert ex.actions["scan"].status == "done" and ex.actions["move-1"].status == "done"
    assert not ex.dropped


def test_a_robot_joining_an_execution_under_way_does_not_do_again_what_is_done(
        tiny: Problem) -> None:
    """arm-1 restarted (it remembers nothing) gets revision 2, which keeps its weld done:
    it asks the broker's execution state before it starts anything, and does not weld
    again (before: it did every action of its queue again)."""
    import json

    from agents.robot.execute import Executor

    plan = _plan(2, **{"ugv-1": [("move-1", 0.0, 4.0)], "ugv-2": [("scan", 1.0, 6.0)],
                       "arm-1": [("weld", 4.0, 14.0)]})
    state = {"actions": {"move-1": {"robot": "ugv-1", "status": "done", "start_s": 0.0,
                                    "finish_s": 4.0},
                         "weld": {"robot": "arm-1", "status": "done", "start_s": 4.0,
                                  "finish_s": 14.0}}}
    asked: list[str] = []

    def get_raw(key: str, kind: str, timeout: float) -> list[tuple[None, bytes]]:
        asked.append(kind)
        return [(None, json.dumps(state).encode())]

    empty = SimpleNamespace(drain=lambda: [], stale=lambda: False)
    robot = SimpleNamespace(rid="arm-1", config=SIM, problem=tiny, mission=None, amended=None, plan=plan,
                            plan_revision=2, events_box=empty, exec_box=empty, ignored=0,
                            check_in=lambda wait_repair=True: 2,
                            node=SimpleNamespace(get_raw=get_raw,
                                                 keys=SimpleNamespace(execution="ex")))
    ex = Executor(robot)  # type: ignore[arg-type]
    sent: list[tuple[str, str, float]] = []
    ex._publish = lambda event, action, t, quiet=False, **kw: sent.append((event, action, t))  # type: ignore[method-assign]
    ex.now = lambda: 20.0  # type: ignore[method-assign]
    for _ in range(3):
        ex.step()
    assert asked == ["execution"] and ex.state is not None
    assert ex.state.actions["weld"].status == "done" and ex.cur is None
    assert not [s for s in sent if s[0] in ("started", "finished")], sent
