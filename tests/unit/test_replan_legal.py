"""Revisions that keep every rule of the mission (issue 21, item 1), on a recorded plan of
greenhouse setup 4 (``tests/data/greenhouse4_plan.json``, a CBM plan of consensus).

The mobile manipulator mm-1 runs slow: at 600 s it has done plant 0.1.0's left side only
and is still on its right side, while the arm has already run group C's batch (``C(6.0.1)``,
500-580 s). mm-1 is lost then. Its plants of group C (0.1.1, 2.1.0, 3.1.1) can no longer go
through the workspace: the mission wants ``C_prep(X) -> C(6.0.1)`` and ``C(X) ->
C_ready(6.0.1)`` for every plant X of the group that goes there, and ``C(6.0.1)`` is done.
Before the fix the remaining mission dropped those pairs (``_precedence_left`` kept only
pairs among the remaining actions) and the replan put the plants into the workspace long
after the batch: the merged plan broke the mission's precedence."""

from __future__ import annotations

from pathlib import Path

import pytest
from procutil import greenhouse_export
from validator import check_plan, unexcused

from agents.exits import Exit
from agents.search.replan import replan
from mission.execution import Execution, precedence
from mission.plan import Plan
from mission.problem import Problem, compile_mission
from scenarios import resolve

PLAN = Path(__file__).resolve().parents[1] / "data" / "greenhouse4_plan.json"
ALIVE = ["ugv-1", "arm-1"]
AT = 600.0
#: what mm-1 has done (or started) by AT: it is slow
MM_DONE = ["l_D(4.1.1)", "r_D(4.1.1)", "l_C(0.1.1)"]
MM_RUNNING = "r_C(0.1.1)"
GROUP_C_ON_MM = ["0.1.1", "2.1.0", "3.1.1"]


@pytest.fixture(scope="module")
def greenhouse() -> tuple[Problem, Plan]:
    data, source = resolve("greenhouse", 4)
    return compile_mission(data, source), Plan.model_validate_json(PLAN.read_text())


def _executed(problem: Problem, plan: Plan) -> Plan:
    """The plan as executed at AT: ugv-1 and arm-1 on time, mm-1 slow (``MM_*``)."""
    ex = _state(problem, plan, AT)
    assert ex.actions["C(6.0.1)"].status == "done"  # group C's batch has run
    return ex.as_executed(AT)


def _state(problem: Problem, plan: Plan, at: float) -> Execution:
    """The execution at ``at``: ugv-1 and arm-1 on time, mm-1 slow (``MM_*``)."""
    ex = Execution(plan, precedence(problem))
    events = []
    for rid, es in plan.schedules.items():
        for e in es:
            if rid == "mm-1":
                if e.action in MM_DONE:
                    events += [(e.start_s, rid, "started", e.action),
                               (e.finish_s, rid, "finished", e.action)]
                elif e.action == MM_RUNNING:
                    events.append((e.start_s, rid, "started", e.action))
                continue
            events += [(t, rid, ev, e.action) for t, ev in ((e.start_s, "started"),
                                                            (e.finish_s, "finished"))
                       if t <= at]
    # at one instant a finish before the start it allows
    for t, rid, ev, a in sorted(events, key=lambda x: (x[0], x[2] != "finished")):
        assert ex.apply(rid, ev, a, t) is None
    return ex


def _unexcused_problems(plan: Plan, impossible: list[dict]) -> list[str]:
    """Every rule the revision breaks but the tree's incompleteness under a task it reports
    impossible (the validator names that task on each such line)."""
    return unexcused(check_plan(greenhouse_export(4), plan.to_json()),
                     [i["task"] for i in impossible])


@pytest.mark.parametrize("solver", ["greedy", "cbm"])
def test_a_replan_keeps_the_pairs_whose_successor_is_kept(
        greenhouse: tuple[Problem, Plan], solver: str) -> None:
    from agents.search.stop import MaxIterations

    problem, plan = greenhouse
    executed = _executed(problem, plan)
    merged, info = replan(problem, executed, AT, ALIVE, solver=solver,
                          stop=MaxIterations(30), seed=1, agents=1)
    assert _unexcused_problems(merged, info.split.impossible) == []
    # the plants of group C that mm-1 had not done: impossible now, and said why
    impossible = {i["task"]: i for i in info.split.impossible}
    for x in GROUP_C_ON_MM:
        rec = impossible.get(f"plant({x})")
        assert rec is not None, (x, sorted(impossible))
        assert "C(6.0.1)" in rec["why"] and "no robot alive" in rec["why"], rec
        assert not any(x in a for _, e in merged.entries() for a in [e.action]
                       if a.startswith(("o_C", "C_prep", "C(", "C_ready", "i_C"))
                       and e.start_s > AT)
    # every other plant of mm-1 is planned, through the workspace
    for x in ("1.1.0", "3.0.0", "3.0.1"):
        assert f"plant({x})" not in impossible
    assert merged.replan is not None and merged.replan.impossible == info.split.impossible


def test_nothing_left_to_do_must_come_before_a_kept_action(
        greenhouse: tuple[Problem, Plan]) -> None:
    """The pruner leaves out every action a kept one must come after (``C_prep`` of group
    C's plants on mm-1, the batch being done): no action of the remaining mission has a kept
    successor."""
    from mission.replan import remaining_mission

    problem, plan = greenhouse
    mission, split = remaining_mission(problem, _executed(problem, plan), AT, ALIVE)
    left = [a["id"] for a in mission["actions"]]
    assert left and "C_prep(0.1.1)" not in left
    ids = problem.action_ids
    late = {a: [ids[int(b)] for b in problem.succs(problem.action_index[a])
                if ids[int(b)] in split.kept_actions] for a in left}
    assert not any(late.values()), {a: k for a, k in late.items() if k}


# --------------------------------------------------------------------------- the check


SAMPLES = {
    "name": "samples",
    "robots": [{"id": "ugv-1", "type": "ugv", "start": [0, 0], "speed_mps": 1.0,
                "power_w": 10, "payload": 2},
               {"id": "ugv-2", "type": "ugv", "start": [0, 0], "speed_mps": 1.0,
                "power_w": 10, "payload": 2}],
    "locations": {},
    "tree": {"id": "mission", "q": "AND",
             "children": [{"action": "s1"}, {"action": "s2"}, {"action": "s3"}]},
    "actions": [{"id": f"s{i}", "at": [i, 0], "load": 1,
                 "by": {"ugv": {"duration_s": 10, "cost_kj": 0.1}}} for i in (1, 2, 3)],
    "criteria": {"makespan": 0.5, "cost": 0.5},
}


def test_a_revision_that_breaks_a_rule_is_never_answered() -> None:
    """ugv-1 has picked up s1's sample when ugv-2, which was to take s3's, is lost. The
    remaining mission does not know what ugv-1 carries (a robot's load is not part of a
    mission), so its plans give ugv-1 both s2 and s3: three samples on a payload of two.
    The check of the whole plan refuses each planner's (the CBM's, then the greedy
    build's), and the replan fails naming the rule."""
    from agents.search.replan import ReplanFailed, RevisionRejected
    from agents.search.stop import MaxIterations
    from mission.plan import ScheduledAction

    problem = compile_mission(SAMPLES, "samples")
    plan = Plan(mission="samples", makespan_s=34.0, cost_kj=1.0, actions=["s1", "s2", "s3"],
                schedules={"ugv-1": [ScheduledAction(action="s1", start_s=1.0, finish_s=11.0,
                                                     travel_s=1.0),
                                     ScheduledAction(action="s2", start_s=12.0, finish_s=22.0,
                                                     travel_s=1.0)],
                           "ugv-2": [ScheduledAction(action="s3", start_s=3.0, finish_s=13.0,
                                                     travel_s=3.0)]})
    rejected: list[dict] = []
    with pytest.raises(RevisionRejected) as err:
        replan(problem, plan, 2.0, ["ugv-1"], solver="cbm", stop=MaxIterations(10), seed=1,
               agents=1, rejected=rejected)
    assert isinstance(err.value, ReplanFailed)
    assert [r["solver"] for r in rejected] == ["cbm", "greedy"], rejected
    assert all(r["first"][0]["rule"] == "payload" for r in rejected), rejected
    assert "ugv-1 carries 3" in err.value.reason
    # at 12 s (s1 done, s2 started) the same: no revision is answered
    with pytest.raises(RevisionRejected):
        replan(problem, plan, 12.0, ["ugv-1"], solver="greedy")


def test_the_check_names_every_rule_it_breaks(greenhouse: tuple[Problem, Plan]) -> None:
    """``mission.rules.breaches`` on the recorded plan: none; with group C's batch moved
    before a preparation, one plant done twice and a robot's entries overlapping: each
    named by its rule."""
    from mission.rules import breaches

    problem, plan = greenhouse
    assert breaches(problem, plan) == []
    bad = plan.model_copy(deep=True)
    arm = bad.schedules["arm-1"]
    prep = next(e for e in arm if e.action == "C_prep(6.0.1)")
    prep.start_s, prep.finish_s = 900.0, 910.0  # after C(6.0.1), on top of other work
    bad.schedules["ugv-1"].append(bad.schedules["ugv-1"][0].model_copy())
    rules = {b.rule for b in breaches(problem, bad)}
    assert {"precedence", "plan", "robot"} <= rules, rules
    assert any("C_prep(6.0.1)" in b.actions and b.rule == "precedence"
               for b in breaches(problem, bad))
    # a task reported impossible is excused from the tree, nothing else is
    gone = plan.model_copy(deep=True)
    for rid in gone.schedules:
        gone.schedules[rid] = [e for e in gone.schedules[rid] if "(0.1.1)" not in e.action]
    assert [b.rule for b in breaches(problem, gone)] == ["tree"]
    assert breaches(problem, gone, excused=["plant(0.1.1)"]) == []


def test_a_revision_never_moves_what_has_moved_on_meanwhile() -> None:
    """``agents.broker.repair._conflicts``: an action the revision gives to another robot
    while the state says it is done (a late report of its finish: the snapshot had it
    waiting), or running on a robot alive, makes the revision be made again; an action
    running on the lost robot is the one a revision moves, and one it drops is no conflict."""
    from agents.broker.repair import _conflicts
    from agents.broker.supervision import Supervision
    from mission.plan import ScheduledAction

    def entry(a: str, t: float) -> ScheduledAction:
        return ScheduledAction(action=a, start_s=t, finish_s=t + 10.0)

    problem = compile_mission(SAMPLES, "samples")
    in_force = Plan(mission="samples", makespan_s=30.0, cost_kj=1.0,
                    schedules={"ugv-1": [entry("s1", 0.0)],
                               "ugv-2": [entry("s2", 0.0), entry("s3", 12.0)]})
    sup = Supervision(Execution(in_force, precedence(problem)), 1.0, 0.0, 30.0)
    new = Plan(mission="samples", makespan_s=40.0, cost_kj=1.0,
               schedules={"ugv-1": [entry("s1", 0.0), entry("s2", 12.0), entry("s3", 24.0)],
                          "ugv-2": []})
    assert sup.state.apply("ugv-2", "started", "s2", 1.0) is None
    assert _conflicts(sup, new, ["ugv-1"]) == []  # ugv-2 lost: its running s2 moves
    assert _conflicts(sup, new, ["ugv-1", "ugv-2"]) == ["s2"]  # ugv-2 alive: it runs s2
    assert sup.state.apply("ugv-2", "finished", "s2", 11.0) is None
    assert _conflicts(sup, new, ["ugv-1"]) == ["s2"]  # done by ugv-2: never given away
    dropped = new.model_copy(update={"schedules": {"ugv-1": [entry("s1", 0.0)]}})
    assert _conflicts(sup, dropped, ["ugv-1"]) == []


HOLDER = {
    "name": "holder",
    "robots": [{"id": f"r{i}", "type": "ugv", "start": [0, 0], "speed_mps": 0,
                "power_w": 0} for i in (1, 2)],
    "locations": {"p": {"xy": [0, 0], "capacity": 1}},
    "tree": {"id": "mission", "q": "AND", "children": [
        {"action": a} for a in ("in-1", "out-1", "in-2", "out-2")]},
    "actions": [
        {"id": "in-1", "at": "p", "claim": {"p": 1}, "by": {"r1": {"duration_s": 10, "cost_kj": 0}}},
        {"id": "out-1", "at": "p", "release": {"p": 1},
         "by": {"r1": {"duration_s": 20, "cost_kj": 0}}},
        {"id": "in-2", "at": "p", "claim": {"p": 1}, "by": {"r2": {"duration_s": 10, "cost_kj": 0}}},
        {"id": "out-2", "at": "p", "release": {"p": 1},
         "by": {"r2": {"duration_s": 10, "cost_kj": 0}}}],
    "precedence": [["in-1", "out-1"], ["in-2", "out-2"]],
    "criteria": {"makespan": 1, "cost": 0},
}


def test_a_place_a_running_action_gives_back_is_not_claimed_before_it_does() -> None:
    """r1's out-1 runs at 15 s and gives the place back at 30 s: the remaining mission saw
    the place free at once (a kept release counted as given back), so r2's in-2 was planned
    at 15 s, two units in a place of one. Claims wait for the kept releases now."""
    from mission.plan import ScheduledAction
    from mission.rules import breaches

    problem = compile_mission(HOLDER, "holder")
    plan = Plan(mission="holder", makespan_s=50.0, cost_kj=0.0,
                actions=["in-1", "in-2", "out-1", "out-2"],
                schedules={"r1": [ScheduledAction(action="in-1", start_s=0.0, finish_s=10.0),
                                  ScheduledAction(action="out-1", start_s=10.0, finish_s=30.0)],
                           "r2": [ScheduledAction(action="in-2", start_s=30.0, finish_s=40.0),
                                  ScheduledAction(action="out-2", start_s=40.0, finish_s=50.0)]})
    assert breaches(problem, plan) == []
    merged, _ = replan(problem, plan, 15.0, ["r1", "r2"], solver="greedy")
    assert breaches(problem, merged) == []
    in2 = next(e for _, e in merged.entries() if e.action == "in-2")
    assert in2.start_s >= 30.0 - 1e-9


def test_the_summary_line_and_the_exit_status_say_whether_the_rules_hold(
        greenhouse: tuple[Problem, Plan]) -> None:
    """What the launcher says and returns of a plan as executed (``execution.rules``): a
    breach of a rule the report does not name is exit 7, never a silent 0."""
    from agents.report import executed_line, execution_breaks_rules
    from mission.rules import breaches, summary

    problem, plan = greenhouse
    assert Exit.RULES == 7
    report = {"complete": True, "not_done": [], "revisions": [], "planned_makespan_s": 1.0}
    imp = [{"task": "plant(0.1.1)", "why": "C_prep(0.1.1) must finish before C(6.0.1) (done)",
            "kept_successors": ["C(6.0.1)"]}]
    ok = plan.model_copy(update={"mission_id": "greenhouse-4"}).with_execution(
        **report, impossible=imp, rules=summary([]))
    line = executed_line(ok)
    assert line is not None and "1 task impossible: plant(0.1.1)" in line
    assert "every rule of the mission holds" in line and execution_breaks_rules(ok) == []
    bad = plan.model_copy(deep=True)
    arm = bad.schedules["arm-1"]
    prep = next(e for e in arm if e.action == "C_prep(6.0.1)")
    prep.start_s, prep.finish_s = 900.0, 910.0
    found = breaches(problem, bad)
    broken = bad.model_copy(update={"mission_id": "greenhouse-4"}).with_execution(
        **report, rules=summary(found))
    assert execution_breaks_rules(broken) == [f"{r} ({n})" for r, n in
                                              {b.rule: sum(x.rule == b.rule for x in found)
                                               for b in found}.items()]
    line = executed_line(broken) or ""
    assert "BREAKS the mission's rules: " in line and "precedence (1)" in line



@pytest.mark.parametrize("rc", [0, 7])
def test_the_launcher_reports_a_plan_that_breaks_a_rule_and_returns_7(
        greenhouse: tuple[Problem, Plan], tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        rc: int) -> None:
    """A broker that ends with status 7 (its plan as executed breaks a rule) wrote its plan:
    the launcher reports it and says which rules, as for status 0, and returns 7."""
    from types import SimpleNamespace

    import agents.launcher as launcher_mod
    from agents.launcher import Launcher

    _, plan = greenhouse
    broken = plan.with_execution(rules={
        "hold": False, "broken": {"precedence": {"count": 1}}})
    out = tmp_path / "plan.json"
    out.write_text(broken.dumps())
    monkeypatch.setattr(launcher_mod, "terminate_on_sigterm", lambda: None)
    la = object.__new__(Launcher)
    reported: list[Plan] = []
    la.config = SimpleNamespace(planning=SimpleNamespace(serve=False))  # type: ignore[assignment]
    la.children = {"broker": SimpleNamespace(poll=lambda: rc, tail=lambda n=20: "")}  # type: ignore[dict-item]
    la.out = out
    for name in ("start", "open", "cleanup"):
        setattr(la, name, lambda: None)
    la.watch = lambda: None  # type: ignore[method-assign]
    la.report = reported.append  # type: ignore[method-assign]
    assert la.run() == 7 and len(reported) == 1


def test_the_repair_does_not_freeze_a_batch_action_a_plant_may_still_join(
        greenhouse: tuple[Problem, Plan]) -> None:
    """At 470 s ugv-1 brings plant 6.0.1 into the workspace (o_C, running); the arm's
    C_prep(6.0.1) and C(6.0.1) would start within the repair's horizon. Frozen, C(6.0.1)
    would make mm-1's plants of group C impossible (their preparations must come before
    it), which they are not yet: the repair's horizon leaves it out."""
    from agents.broker.repair import frozen_keep
    from mission.horizon import frozen_horizon, with_frozen
    from mission.replan import remaining_mission

    problem, plan = greenhouse
    at = 470.0
    ex = _state(problem, plan, at)
    assert ex.actions["o_C(6.0.1)"].status == "running"
    every = frozen_horizon(ex, ALIVE, at, 400.0)
    assert "C(6.0.1)" in every  # what the horizon alone would freeze
    _, split = remaining_mission(problem, with_frozen(ex.as_executed(at), every), at, ALIVE,
                                 set(every))
    assert {f"plant({x})" for x in GROUP_C_ON_MM} <= {i["task"] for i in split.impossible}
    keep = frozen_keep(problem, ex, at, ALIVE, 400.0)
    assert "C(6.0.1)" not in keep
    _, split = remaining_mission(problem, with_frozen(ex.as_executed(at), keep), at, ALIVE,
                                 set(keep))
    assert split.impossible == []



def test_an_impossible_task_excuses_only_its_tree_lines() -> None:
    """The helper the checks above use: a tree line under the task is excused, a tree line
    of another task and a precedence line naming the task are not."""
    lines = ["tree: XOR node 'plant(0.1.1)' has no chosen branch (mission(AND) > plant(0.1.1)(XOR))",
             "tree: action 'r_C(0.1.1)' is required but not chosen (mission(AND) > "
             "plant(0.1.1)(XOR) > mobile(0.1.1)(AND) > r_C(0.1.1))",
             "tree: XOR node 'plant(0.1.10)' has no chosen branch (mission(AND) > plant(0.1.10)(XOR))",
             "precedence: 'C_prep(0.1.1)' (plant(0.1.1)) finishes after 'C(2.1.0)' starts"]
    assert unexcused(lines, ["plant(0.1.1)"]) == lines[2:]


def test_what_a_revision_gave_up_stays_done_for_the_next() -> None:
    """ugv-1 is lost at 445 s, after group B's batch has run with plant 5.0.0 in it
    (``B(5.0.0)`` done) but before it brings the plant back (``i_B(5.0.0)``): the survivors
    cannot finish that branch, so revision 1 gives it up (its done actions are not
    counted) and the plant goes another way. ugv-1 is back at 460 s. Revision 2 used to
    start from the plan in force alone, which no longer has ``B(5.0.0)``: a plant could go
    to group B's batch again, ``B_prep(X)`` long after ``B(5.0.0)`` (the mission wants it
    before), and the execution said the batch was done (a dropped action planned again
    keeps its done state). What was done stays done now (``Execution.history``): no action
    left must come before it, none of it is planned again."""
    from agents.search.replan import check_revision, remainder
    from mission.replan import remaining_mission

    data, source = resolve("greenhouse", 4)
    problem = compile_mission(data, source)
    plan = Plan.model_validate_json(PLAN.read_text())
    ex = Execution(plan, precedence(problem))
    events = [(t, rid, ev, e.action) for rid, es in plan.schedules.items() for e in es
              for t, ev in ((e.start_s, "started"), (e.finish_s, "finished")) if t <= 445.0]
    for t, rid, ev, a in sorted(events, key=lambda x: (x[0], x[2] != "finished")):
        assert ex.apply(rid, ev, a, t) is None
    assert ex.actions["B(5.0.0)"].status == "done"
    rev1, info = replan(problem, ex.as_executed(445.0), 445.0, ["mm-1", "arm-1"],
                        solver="greedy", seed=1)
    assert "B(5.0.0)" in info.split.history and "B(5.0.0)" in info.split.abandoned
    ex.revise(rev1)
    assert "B(5.0.0)" not in ex.actions and "B(5.0.0)" in ex.history()
    later = ex.as_executed(460.0)
    ids = problem.action_ids

    def before_history(history: set[str]) -> list[str]:
        mission, split = remaining_mission(problem, later, 460.0, ["ugv-1", "mm-1", "arm-1"],
                                           history=history)
        done = split.kept_actions | ex.history()
        return [a["id"] for a in mission["actions"]
                if a["id"] in done or any(ids[int(b)] in done for b in
                                          problem.succs(problem.action_index[a["id"]]))]

    assert before_history(set()), "without the history some action left precedes it"
    assert before_history(ex.history()) == []
    rem = remainder(problem, later, 460.0, ["ugv-1", "mm-1", "arm-1"], history=ex.history())
    rev2, _ = replan(problem, later, 460.0, ["ugv-1", "mm-1", "arm-1"], solver="greedy",
                     seed=1, rem=rem)
    assert check_revision(problem, rev2, rem.split) == []
    planned = {e.action for _, e in rev2.entries()}
    assert not planned & ex.history()
    # the check sees both: an action of the history planned again, one planned before it
    again = rev2.model_copy(deep=True)
    last = again.schedules["arm-1"][-1]
    again.schedules["arm-1"].append(last.model_copy(update={
        "action": "B(5.0.0)", "start_s": last.finish_s + 1.0, "finish_s": last.finish_s + 61.0}))
    found = check_revision(problem, again, rem.split)
    assert any(b.rule == "history" and b.actions == ("B(5.0.0)",) for b in found), found
    # a pair of new actions p -> h: with h taken for done and not counted, p is a breach
    new = [a for a in planned if a not in rem.split.status]
    p, h = next((ids[x], ids[int(y)]) for x in (problem.action_index[a] for a in new)
                for y in problem.succs(x) if ids[int(y)] in new)
    rem.split.history.add(h)
    late = rev2.model_copy(deep=True)
    late.schedules = {r: [e for e in es if e.action != h] for r, es in late.schedules.items()}
    assert any(b.rule == "precedence" and b.actions == (p, h)
               for b in check_revision(problem, late, rem.split))


def test_an_action_started_under_a_late_hold_before_a_new_predecessor_is_a_conflict() -> None:
    """Measured in the soak (generated greenhouse of 140 plants, 0.28 s of delay, an
    amendment, seed 10038): the hold came late, arm-1 ran group C's batch ``C(29.0.0)``
    while the revision was made, and the revision put a plant's ``C_prep`` (a plant that
    switched to group C) long after it. An action started since the snapshot that waits on
    one the revision plans anew makes the revision be made again."""
    from agents.broker.repair import _conflicts
    from agents.broker.supervision import Supervision
    from mission.plan import ScheduledAction
    from mission.replan import split_plan

    def entry(a: str, t: float, d: float = 10.0) -> ScheduledAction:
        return ScheduledAction(action=a, start_s=t, finish_s=t + d)

    problem = compile_mission(HOLDER, "holder")
    in_force = Plan(mission="holder", makespan_s=25.0, cost_kj=0.0,
                    schedules={"r1": [entry("out-1", 5.0, 20.0)], "r2": []})
    sup = Supervision(Execution(in_force, precedence(problem)), 1.0, 0.0, 30.0)
    split = split_plan(problem, in_force, 0.0, ["r1", "r2"])  # out-1 waiting then
    new = Plan(mission="holder", makespan_s=40.0, cost_kj=0.0,
               schedules={"r1": [entry("in-1", 1.0), entry("out-1", 12.0, 20.0)], "r2": []})
    assert _conflicts(sup, new, ["r1", "r2"], split, precedence(problem)) == []
    assert sup.state.apply("r1", "started", "out-1", 2.0) is None  # the hold came late
    assert _conflicts(sup, new, ["r1", "r2"]) == []  # on its own robot: no move
    assert _conflicts(sup, new, ["r1", "r2"], split, precedence(problem)) == ["out-1"]
