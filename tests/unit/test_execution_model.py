"""The execution-state model (``mission.execution``) and the execution faults' grammar: no
process, no network."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest

from mission.execution import DONE, RUNNING, WAITING, Execution, precedence
from mission.plan import Plan, ScheduledAction
from mission.problem import Problem, compile_mission
from mission.replan import remaining_mission

TINY = Path(__file__).resolve().parents[1] / "data" / "tiny.yaml"

#: a robot's configuration as the executor reads it: the sim driver
SIM = SimpleNamespace(driver="sim", driver_lease=1.0)


@pytest.fixture(scope="module")
def tiny() -> Problem:
    from mission.io import read_mission_data

    return compile_mission(read_mission_data(TINY), str(TINY))


def _plan(revision: int = 0, **schedules: list[tuple[str, float, float]]) -> Plan:
    return Plan(mission="tiny", makespan_s=14.0, cost_kj=1.0, revision=revision,
                schedules={r: [ScheduledAction(action=a, start_s=s, finish_s=f)
                               for a, s, f in es] for r, es in schedules.items()})


def _executor(rid: str, problem: Problem, plan: Plan,
              sent: list[tuple[str, str, float]] | None = None) -> Any:
    """An executor of robot ``rid`` on a stand-in robot (the sim driver), its plan taken;
    what it publishes into ``sent``."""
    from agents.robot.execute import Executor

    robot = SimpleNamespace(rid=rid, config=SIM, problem=problem, mission=None, amended=None,
                            plan=plan, plan_revision=plan.revision or 0)
    ex = Executor(robot)  # type: ignore[arg-type]
    out = sent if sent is not None else []
    ex._publish = lambda event, action, t, quiet=False, **kw: out.append((event, action, t))  # type: ignore[method-assign, misc, assignment]
    ex._ask_broker = lambda: None  # type: ignore[method-assign, misc, assignment]
    ex._take_plan()
    assert ex.state is not None
    return ex


def _three(revision: int = 0) -> Plan:
    return _plan(revision, **{"ugv-1": [("move-1", 0.0, 4.0)], "ugv-2": [("scan", 1.0, 6.0)],
                              "arm-1": [("weld", 4.0, 14.0)]})


def test_precedence_of_the_mission(tiny: Problem) -> None:
    preds = precedence(tiny)
    assert preds["weld"] == {"move-1"} and preds["weld-mobile"] == {"move-1"}
    assert "scan" not in preds


def test_an_action_waits_for_its_predecessor_on_another_robot_reported_done(tiny: Problem) -> None:
    ex = Execution(_three(), precedence(tiny))
    assert ex.next_for("arm-1") == "weld" and not ex.ready("weld")
    assert ex.apply("ugv-1", "started", "move-1", 0.0) is None
    assert not ex.ready("weld")  # running is not done
    assert ex.apply("ugv-1", "finished", "move-1", 4.5) is None
    assert ex.ready("weld") and ex.counts("ugv-1") == {WAITING: 0, RUNNING: 0, DONE: 1}
    assert not ex.complete()
    for robot, a, t, d in (("ugv-2", "scan", 1.0, 5.0), ("arm-1", "weld", 4.5, 10.0)):
        assert ex.apply(robot, "started", a, t) is None
        assert ex.apply(robot, "finished", a, t + d) is None
    assert ex.complete() and ex.report()["completion_s"] == 14.5
    assert ex.report()["done_more_than_once"] == [] and ex.report()["not_done"] == []


@pytest.mark.parametrize(("robot", "event", "action", "t", "why"), [
    ("ugv-2", "started", "move-1", 1.0, "not its action"),
    ("ugv-1", "started", "weld-mobile", 1.0, "not in the plan in force"),
    ("ugv-1", "started", "move-1", float("nan"), "bad time"),
    ("ugv-1", "started", "move-1", -1.0, "bad time"),
    ("ugv-1", "exploded", "move-1", 1.0, "unknown event"),
    ("ugv-1", "failed", "move-1", 1.0, "not running"),
])
def test_events_that_do_not_fit_are_refused_and_counted(tiny: Problem, robot: str, event: str,
                                                        action: str, t: float, why: str) -> None:
    ex = Execution(_three(), precedence(tiny))
    assert ex.apply(robot, event, action, t) == why
    assert ex.refused[why] == 1 and ex.actions["move-1"].status == WAITING and not ex.events


def test_a_done_action_is_never_done_again_and_a_failure_sends_it_back(tiny: Problem) -> None:
    ex = Execution(_three(), precedence(tiny))
    ex.apply("ugv-1", "started", "move-1", 0.0)
    assert ex.apply("ugv-1", "started", "move-1", 0.1) == "repeat"
    assert ex.apply("ugv-1", "failed", "move-1", 4.0) is None
    assert ex.actions["move-1"].status == WAITING and ex.next_for("ugv-1") == "move-1"
    ex.apply("ugv-1", "started", "move-1", 4.0)
    ex.apply("ugv-1", "finished", "move-1", 8.0)
    assert ex.apply("ugv-1", "finished", "move-1", 9.0) == "already done"
    st = ex.actions["move-1"]
    assert (st.attempts, st.failures, st.finished, st.start) == (2, 1, 1, 4.0)


def test_a_late_action_shifts_the_projected_end(tiny: Problem) -> None:
    ex = Execution(_three(), precedence(tiny))
    assert ex.projected_end(0.0) == pytest.approx(14.0)
    ex.apply("ugv-1", "started", "move-1", 0.0)
    assert ex.projected_end(12.0) == pytest.approx(22.0)  # move-1 still runs at 12 s


def test_a_revision_keeps_what_stays_and_starts_over_what_moves(tiny: Problem) -> None:
    ex = Execution(_three(), precedence(tiny))
    ex.apply("ugv-1", "started", "move-1", 0.0)
    ex.apply("ugv-1", "finished", "move-1", 4.0)
    ex.apply("ugv-2", "started", "scan", 1.0)
    ex.apply("arm-1", "started", "weld", 4.0)
    # arm-1 lost: the move stays done, the scan keeps running, the weld goes mobile
    new = _plan(1, **{"ugv-1": [("move-1", 0.0, 4.0), ("weld-mobile", 8.0, 38.0)],
                      "ugv-2": [("scan", 1.0, 6.0)], "arm-1": []})
    ex.revise(new)
    assert ex.revision == 1
    assert ex.actions["move-1"].status == DONE and ex.actions["scan"].status == RUNNING
    assert ex.actions["weld-mobile"].status == WAITING and "weld" in ex.dropped
    assert ex.apply("arm-1", "finished", "weld", 14.0) == "not in the plan in force"
    assert ex.next_for("ugv-1") == "weld-mobile" and ex.ready("weld-mobile")


def test_the_plan_as_executed_is_what_a_repair_starts_from(tiny: Problem) -> None:
    ex = Execution(_three(), precedence(tiny))
    ex.apply("ugv-1", "started", "move-1", 0.0)
    ex.apply("ugv-1", "finished", "move-1", 5.0)  # one second late
    ex.apply("arm-1", "started", "weld", 5.0)
    ex.apply("ugv-2", "started", "scan", 2.0)
    executed = ex.as_executed(8.0)
    by = {e.action: e for _, e in executed.entries()}
    assert (by["move-1"].start_s, by["move-1"].finish_s) == (0.0, 5.0)
    assert by["weld"].start_s == 5.0 and by["weld"].finish_s == 15.0
    # arm-1 dies at 8 s: its running weld is to be done again, by the ugvs (weld-mobile)
    mission, split = remaining_mission(tiny, executed, 8.0, ["ugv-1", "ugv-2"])
    assert split.lost == ["weld"] and split.kept_actions == {"move-1", "scan"}
    assert mission["tree"] is not None
    left = {a["id"] for a in mission["actions"]}
    assert "weld-mobile" in left and "move-1" not in left


def test_execution_faults_grammar() -> None:
    from transport.errors import TransportError
    from transport.faults import Fail, Late, Slow, parse_faults

    p = parse_faults("late:ugv-1:move-1+5,slow:arm-1*1.5,fail:arm-1:weld,kill:ugv-2@m30,"
                     "stop:arm-1@m10-m20,kill:ugv-1@3", ["ugv-1", "ugv-2", "arm-1"])
    assert p.late == [Late("ugv-1", "move-1", 5.0)] and p.slow == [Slow("arm-1", 1.5)]
    assert p.fail == [Fail("arm-1", "weld")] and p.has_execution_faults
    assert [(k.at, k.mission) for k in p.kills] == [(30.0, True), (3.0, False)]
    assert (p.stops[0].start, p.stops[0].end, p.stops[0].mission) == (10.0, 20.0, True)
    assert p.describe()["kill"][0]["clock"] == "mission"
    with pytest.raises(TransportError) as err:
        parse_faults("late:ugv-1:move-1,slow:ugv-1*0,fail:ugv-1,late:robot-9:x+1",
                     ["ugv-1"])
    text = str(err.value)
    for bit in ("expected late:ROBOT:ACTION+S", "a factor must be > 0",
                "expected fail:ROBOT:ACTION", "'robot-9' is not a robot"):
        assert bit in text


# --------------------------------------------------------------------------- amendments

ADD = {"tree": {"action": "scan-2"},
       "actions": [{"id": "scan-2", "at": [0, 2], "by": {"ugv": {"duration_s": 5,
                                                                "cost_kj": 0.1}}}],
       "precedence": [["move-1", "scan-2"]]}


def _tiny_data(tiny: Problem) -> dict:  # type: ignore[type-arg]
    return tiny.mission.model_dump(mode="json", exclude_none=True)


def test_an_addition_compiles_into_the_mission_with_its_precedence(tiny: Problem) -> None:
    from mission.amend import add_tasks

    data = add_tasks(_tiny_data(tiny), ADD)
    p = compile_mission(data, "amended")
    assert "scan-2" in p.action_ids and precedence(p)["scan-2"] == {"move-1"}
    assert _tiny_data(tiny)["tree"]["children"][-1] != {"action": "scan-2"}  # a copy


def test_a_cancelled_task_leaves_the_mission_with_its_actions(tiny: Problem) -> None:
    from mission.amend import cancel_task

    data, gone = cancel_task(_tiny_data(tiny), "process")
    assert gone == ["weld", "weld-mobile"]
    p = compile_mission(data, "amended")
    assert set(p.action_ids) == {"move-1", "scan"}


@pytest.mark.parametrize(("add", "cancel", "bit"), [
    ({"actions": []}, None, "no tree"),
    ({"tree": {"action": "scan"}, "actions": [{"id": "scan"}]}, None, "already an action"),
    ({"tree": {"action": "x"}, "bogus": 1}, None, "unknown key"),
    (None, "mission", "the whole mission"),
    (None, "nowhere", "no task 'nowhere'"),
])
def test_bad_amendments_name_their_problem(tiny: Problem, add: object, cancel: str | None,
                                           bit: str) -> None:
    from mission.amend import add_tasks, cancel_task
    from mission.errors import MissionError

    with pytest.raises(MissionError, match=bit):
        if add is not None:
            add_tasks(_tiny_data(tiny), add)
        else:
            cancel_task(_tiny_data(tiny), str(cancel))


def test_the_plan_as_executed_has_the_whole_missions_figures_not_a_revisions(
        tiny: Problem) -> None:
    from mission.bounds import lower_bound
    from mission.execution import executed_plan, planned_figures

    ex = Execution(_three(), precedence(tiny))
    ex.apply("ugv-1", "started", "move-1", 0.0)
    ex.apply("ugv-1", "finished", "move-1", 9.0)  # five seconds late
    ex.apply("ugv-2", "started", "scan", 1.0)
    # a repair at 9 s: revision 1 plans the rest, its figures are its own (a remainder)
    rest = _plan(1, **{"ugv-1": [("move-1", 0.0, 9.0)], "ugv-2": [("scan", 1.0, 6.0)],
                       "arm-1": [("weld", 9.0, 19.0)]})
    rest.makespan_s, rest.cost_kj = 10.0, 1.0
    for _, e in rest.entries():
        e.cost_kj = {"move-1": 0.12, "scan": 0.1, "weld": 1.0}[e.action]
    ex.revise(rest)
    ex.apply("ugv-2", "finished", "scan", 6.0)
    ex.apply("arm-1", "started", "weld", 9.5)
    ex.apply("arm-1", "finished", "weld", 19.5)
    assert ex.complete() and ex.report()["completion_s"] == 19.5
    plan = executed_plan(tiny, ex)
    times = {e.action: (e.start_s, e.finish_s) for _, e in plan.entries()}
    assert times == {"move-1": (0.0, 9.0), "scan": (1.0, 6.0), "weld": (9.5, 19.5)}
    assert plan.makespan_s == pytest.approx(19.5)  # ugv-1 back at its depot at 13 s
    # every action done at its cost, ugv-2's drive to the scan (sqrt 2 m at 1 m/s, 20 W)
    # and ugv-1's way back to its depot (2 m at 0.5 m/s, 30 W)
    assert plan.cost_kj == pytest.approx(0.12 + 0.1 + 1.0 + 20 * 2 ** 0.5 / 1000 + 0.12)
    lb = lower_bound(tiny, [tiny.action_index[a] for a in ("move-1", "scan", "weld")]).value
    assert plan.stats.lower_bound_s == pytest.approx(lb, abs=1e-3) and lb > 0
    assert plan.stats.gap == pytest.approx((19.5 - lb) / lb, abs=1e-4)
    assert plan.actions == ["move-1", "scan", "weld"] and plan.revision == 1
    assert planned_figures(rest)["makespan_s"] == 10.0


def test_the_plan_as_executed_leaves_out_what_was_not_done(tiny: Problem) -> None:
    from mission.execution import executed_plan

    ex = Execution(_three(), precedence(tiny))
    ex.apply("ugv-1", "started", "move-1", 0.0)
    ex.apply("ugv-1", "finished", "move-1", 4.0)
    ex.apply("arm-1", "started", "weld", 4.0)  # still running: not in the plan as executed
    plan = executed_plan(tiny, ex)
    assert plan.actions == ["move-1"] and plan.schedules["arm-1"] == []
    assert plan.makespan_s == pytest.approx(8.0)  # 4 s, then 4 s back to the depot


def test_the_runs_summary_says_what_was_executed_and_what_was_planned(tiny: Problem) -> None:
    from agents.report import executed_line
    from mission.execution import executed_plan, planned_figures

    ex = Execution(_three(), precedence(tiny))
    for robot, a, t, f in (("ugv-1", "move-1", 0.0, 9.0), ("ugv-2", "scan", 1.0, 6.0),
                           ("arm-1", "weld", 9.0, 19.0)):
        ex.apply(robot, "started", a, t)
        ex.apply(robot, "finished", a, f)
    plan = executed_plan(tiny, ex)
    assert executed_line(plan) is None  # no report: not a plan as executed
    plan = plan.model_copy(update={"mission_id": "tiny"}).with_execution(
        **ex.report(), planned_makespan_s=14.0, planned=planned_figures(ex.plan),
        revisions=[{"revision": 1, "cause": "lost arm-1", "error": "none feasible"}])
    line = executed_line(plan)
    assert line is not None and line.startswith("tiny: executed in 19.0 s (lower bound ")
    assert "3 actions done (ugv-1: 1, ugv-2: 1, arm-1: 1)" in line
    assert line.endswith("planned 14.0 s at consensus; 0 revisions")  # a failed one: none


def _state(sender: str, **records: tuple[str, str, float | None, float | None]):  # type: ignore[no-untyped-def]
    from transport.messages import ActionRecord, StateMsg

    return StateMsg(sender=sender, mission_id="tiny", seq=1, revision=0, phase="serving",
                    execution={a: ActionRecord(robot=r, status=s, start_s=t, finish_s=f)
                               for a, (r, s, t, f) in records.items()})


def test_a_restarted_broker_takes_the_execution_back_from_the_robots_records(
        tiny: Problem) -> None:
    from agents.broker.restore import take_records

    ex = Execution(_three(), precedence(tiny))
    robots = ["ugv-1", "ugv-2", "arm-1"]
    states = [
        # ugv-1: its move done; it claims the scan (ugv-2's) done at another time
        _state("ugv-1", **{"move-1": ("ugv-1", "done", 0.0, 4.0),
                           "scan": ("ugv-2", "done", 1.0, 9.0)}),
        # ugv-2 answers for itself: its scan runs; it saw the move done
        _state("ugv-2", scan=("ugv-2", "running", 1.0, None),
               **{"move-1": ("ugv-1", "done", 0.0, 4.0)}),
    ]
    # arm-1 did not answer (dead meanwhile): its weld, done, is known from ugv-2's record
    states[1].execution["weld"] = states[0].execution["move-1"].model_copy(
        update={"robot": "arm-1", "start_s": 4.0, "finish_s": 14.0})
    assert take_records(ex, states, robots) == 3
    assert ex.actions["move-1"].status == DONE and ex.actions["move-1"].finish == 4.0
    assert ex.actions["scan"].status == RUNNING  # its own robot's word, not another's
    assert ex.actions["weld"].status == DONE and ex.actions["weld"].start == 4.0
    # records that do not fit the plan in force are refused and counted, as events are
    ex2 = Execution(_three(), precedence(tiny))
    bad = [_state("ugv-1", **{"weld": ("ugv-1", "done", 0.0, 3.0),
                              "weld-mobile": ("ugv-1", "done", 0.0, 30.0)}),
           _state("mallory", **{"move-1": ("ugv-1", "done", 0.0, 1.0)})]
    assert take_records(ex2, bad, robots) == 0
    assert ex2.refused == {"not its action": 1, "not in the plan in force": 1}
    assert all(s.status == WAITING for s in ex2.actions.values())


@pytest.fixture(scope="module")
def cell() -> Problem:
    """Two robots, one cell that holds one part: each loads a part in (claim) and takes it
    out (release)."""
    def act(aid: str, **extra: object) -> dict:  # type: ignore[type-arg]
        return {"id": aid, "at": "cell", "by": {"arm": {"duration_s": 5, "cost_kj": 0.1}},
                **extra}

    data = {"name": "cell",
            "robots": [{"id": r, "type": "arm", "start": "cell", "speed_mps": 0,
                        "power_w": 10} for r in ("arm-1", "arm-2")],
            "locations": {"cell": {"xy": [0, 0], "capacity": 1}},
            "tree": {"id": "m", "q": "AND", "children": [
                {"action": a} for a in ("in-a", "out-a", "in-b", "out-b")]},
            "actions": [act("in-a", claim={"cell": 1}), act("out-a", release={"cell": 1}),
                        act("in-b", claim={"cell": 1}), act("out-b", release={"cell": 1})],
            "precedence": [["in-a", "out-a"], ["in-b", "out-b"]]}
    return compile_mission(data, "cell")


def test_an_action_starts_only_when_its_place_has_room_in_the_plans_order(cell: Problem) -> None:
    from mission.execution import capacities

    caps = capacities(cell)
    assert caps.cap == {"cell": 1} and caps.claims["in-a"] == {"cell": 1}
    assert caps.releases["out-b"] == {"cell": 1} and caps.users["cell"] == [
        "in-a", "in-b", "out-a", "out-b"]
    plan = Plan(mission="cell", makespan_s=20.0, cost_kj=0.4, schedules={
        "arm-1": [ScheduledAction(action="in-a", start_s=0.0, finish_s=5.0),
                  ScheduledAction(action="out-a", start_s=5.0, finish_s=10.0)],
        "arm-2": [ScheduledAction(action="in-b", start_s=10.0, finish_s=15.0),
                  ScheduledAction(action="out-b", start_s=15.0, finish_s=20.0)]})
    ex = Execution(plan, precedence(cell))
    # in-b is planned after in-a: it waits for in-a to start, even with the cell empty
    assert ex.room_for("in-a", caps) and not ex.room_for("in-b", caps)
    ex.apply("arm-1", "started", "in-a", 0.0)
    assert not ex.room_for("in-b", caps)  # the part of a is in the cell
    ex.apply("arm-1", "finished", "in-a", 5.0)
    ex.apply("arm-1", "started", "out-a", 5.0)
    assert not ex.room_for("in-b", caps)  # given back at out-a's finish, not its start
    assert ex.room_for("out-a", caps) and ex.room_for("out-b", caps)  # no claim: no wait
    ex.apply("arm-1", "finished", "out-a", 12.0)  # late: in-b waited for it
    assert ex.room_for("in-b", caps)


def test_a_robot_does_not_fill_a_place_whose_capacity_is_taken(cell: Problem) -> None:
    """The executor's wait: arm-2 arrives at in-b while a's part is in the cell; it starts
    only once arm-1's out-a is reported finished, at that moment."""
    plan = Plan(mission="cell", makespan_s=20.0, cost_kj=0.4, started_at=0.0, schedules={
        "arm-1": [ScheduledAction(action="in-a", start_s=0.0, finish_s=5.0),
                  ScheduledAction(action="out-a", start_s=5.0, finish_s=10.0)],
        "arm-2": [ScheduledAction(action="in-b", start_s=10.0, finish_s=15.0),
                  ScheduledAction(action="out-b", start_s=15.0, finish_s=20.0)]})
    sent: list[tuple[str, str, float]] = []
    ex = _executor("arm-2", cell, plan, sent)
    state = ex.state
    state.apply("arm-1", "started", "in-a", 0.0)
    state.apply("arm-1", "finished", "in-a", 5.0)
    state.apply("arm-1", "started", "out-a", 5.0)
    clock = {"t": 11.0}
    ex.now = lambda: clock["t"]  # type: ignore[method-assign]
    ex._advance()  # arm-2 is at the cell (no travel): in-b would start now, but a is in
    assert ex.step_name == "wait" and not any(e == "started" for e, _, _ in sent)
    clock["t"] = 14.0
    state.apply("arm-1", "finished", "out-a", 14.0)
    ex._advance()
    assert ("started", "in-b", 14.0) in sent and ex.step_name == "run"


def test_a_robots_refusals_are_counted_once_and_said_alike(tiny: Problem) -> None:
    """What a robot refused is one count: its progress (``report.refused``) and its state
    reply (``Executor.summary``) say the same, the refusals of the execution model and the
    executor's own (an event in my name, a sender outside the plan) alike."""
    from types import SimpleNamespace

    from agents.robot.execute import Executor
    from agents.robot.report import refused

    robot = SimpleNamespace(rid="arm-1", config=SIM, problem=tiny, mission=None, amended=None,
                            plan=_three(), plan_revision=0)
    ex = Executor(robot)  # type: ignore[arg-type]
    robot.executor = ex
    ex._publish = lambda event, action, t, quiet=False, **kw: None  # type: ignore[method-assign]
    ex.now = lambda: 10.0  # type: ignore[method-assign]
    ex._take_plan()
    for sender, event, action in (("ugv-2", "started", "move-1"),
                                  ("arm-1", "started", "weld"), ("ugv-9", "started", "scan")):
        ex._take_event(SimpleNamespace(sender=sender, event=event, action=action,  # type: ignore[arg-type]
                                       mission_t=1.0, started_t=None))
    want = {"not its action": 1, "sent in my name": 1, "not a robot of the plan": 1}
    assert refused(robot) == ex.summary()["refused"] == want  # type: ignore[arg-type]


def test_an_action_is_driven_for_its_own_duration_not_its_entrys_span(tiny: Problem) -> None:
    """A revision's entry for an action running at its snapshot spans from its start to the
    snapshot's projection (soak seed 10128: 93.8 s for a 50-s action, whose failed attempt
    was then redone for that span times the robot's slowness): the driver is asked for the
    mission's duration of the action on this robot, from the start it kept."""
    plan = _plan(1, **{"ugv-1": [("move-1", 0.0, 4.0)], "arm-1": [("weld", 4.0, 30.0)]})
    ex = _executor("arm-1", tiny, plan)
    state = ex.state
    state.apply("ugv-1", "started", "move-1", 0.0)
    state.apply("ugv-1", "finished", "move-1", 4.0)
    state.apply("arm-1", "started", "weld", 4.0)  # kept running across the revision
    ex.now = lambda: 5.0  # type: ignore[method-assign]
    ex._advance()
    cur = ex.driver.cur
    assert cur is not None and cur.step.expected_s == 10.0 and (cur.start, cur.end) == (4.0, 14.0)
