"""The execution model's checks that an event makes sense (issue 22, item 1): a signed
event says who sent it, not that it is true. No process, no network."""

from __future__ import annotations

from pathlib import Path

import pytest

from mission.execution import DONE, RUNNING, WAITING, Execution, Tolerance, precedence
from mission.plan import Plan, ScheduledAction
from mission.problem import Problem, compile_mission

TINY = Path(__file__).resolve().parents[1] / "data" / "tiny.yaml"


@pytest.fixture(scope="module")
def tiny() -> Problem:
    from mission.io import read_mission_data

    return compile_mission(read_mission_data(TINY), str(TINY))


def _plan() -> Plan:
    """ugv-1: move-1 (4 s) then scan (5 s); arm-1: weld (10 s) after move-1."""
    schedules = {"ugv-1": [("move-1", 0.0, 4.0), ("scan", 8.0, 13.0)],
                 "ugv-2": [], "arm-1": [("weld", 4.0, 14.0)]}
    return Plan(mission="tiny", makespan_s=14.0, cost_kj=1.0, revision=0,
                schedules={r: [ScheduledAction(action=a, start_s=s, finish_s=f)
                               for a, s, f in es] for r, es in schedules.items()})


def _ex(tiny: Problem, **tol: float) -> Execution:
    return Execution(_plan(), precedence(tiny), tolerance=Tolerance(**tol))


def _refused(ex: Execution, robot: str, event: str, action: str, t: float, why: str,
             now: float | None = None) -> None:
    before = ex.actions[action].status
    assert ex.apply(robot, event, action, t, now) == why
    assert ex.actions[action].status == before  # nothing moved
    assert ex.refused[why] >= 1 and ex.refused_from[robot][why] >= 1


def test_a_finished_never_started_is_refused_the_insiders_one_event(tiny: Problem) -> None:
    """The issue's attack: ugv-1's key says ugv-1 finished an action it never started."""
    ex = _ex(tiny)
    _refused(ex, "ugv-1", "finished", "scan", 20.0, "not started")
    _refused(ex, "ugv-1", "finished", "move-1", 4.0, "not started")
    assert ex.actions["scan"].status == WAITING and not ex.ready("weld")
    assert ex.impossible("ugv-1") == 2 and not ex.events


def test_a_started_waits_for_its_predecessors_reported_finished(tiny: Problem) -> None:
    ex = _ex(tiny)
    _refused(ex, "arm-1", "started", "weld", 5.0, "predecessors not done")
    assert ex.apply("ugv-1", "started", "move-1", 0.0) is None
    _refused(ex, "arm-1", "started", "weld", 5.0, "predecessors not done")  # running: not done
    assert ex.apply("ugv-1", "finished", "move-1", 4.0) is None
    _refused(ex, "arm-1", "started", "weld", 2.0, "before its predecessors")
    assert ex.apply("arm-1", "started", "weld", 4.0) is None


def test_a_robot_runs_one_action_at_a_time(tiny: Problem) -> None:
    ex = _ex(tiny)
    assert ex.apply("ugv-1", "started", "move-1", 0.0) is None
    _refused(ex, "ugv-1", "started", "scan", 1.0, "robot busy")
    assert ex.apply("ugv-1", "finished", "move-1", 6.0) is None
    assert ex.apply("ugv-1", "started", "scan", 6.0) is None


def test_no_action_finishes_sooner_than_its_duration_allows(tiny: Problem) -> None:
    """move-1 takes 4 s: with 10 % early, 3.6 s after its start is the soonest (its start and
    finish come from one clock: no clock slack between them, however large)."""
    ex = _ex(tiny, early=0.1, clock_s=50.0)
    ex.apply("ugv-1", "started", "move-1", 10.0)
    assert ex.earliest_finish("move-1") == pytest.approx(13.6, abs=2e-3)
    _refused(ex, "ugv-1", "finished", "move-1", 13.5, "too soon")
    _refused(ex, "ugv-1", "finished", "move-1", 5.0, "too soon")  # before its start
    assert ex.actions["move-1"].status == RUNNING
    assert ex.apply("ugv-1", "finished", "move-1", 13.6) is None
    assert ex.actions["move-1"].status == DONE


def test_the_bound_is_the_duration_the_action_was_given_with_not_a_revisions_times(
        tiny: Problem) -> None:
    """A revision that keeps move-1 running re-times its entry; the bound stays 4 s."""
    ex = _ex(tiny, early=0.0, clock_s=0.0)
    ex.apply("ugv-1", "started", "move-1", 0.0)
    new = _plan().model_copy(deep=True, update={"revision": 1})
    new.schedules["ugv-1"][0] = ScheduledAction(action="move-1", start_s=0.0, finish_s=0.5)
    ex.revise(new)
    _refused(ex, "ugv-1", "finished", "move-1", 1.0, "too soon")
    assert ex.apply("ugv-1", "finished", "move-1", 4.0) is None


def test_a_drivers_own_tolerance_replaces_the_default_for_its_robot(tiny: Problem) -> None:
    ex = _ex(tiny, early=0.0, clock_s=0.0)
    ex.drivers["ugv-1"] = Tolerance(early=0.5, clock_s=0.0)
    ex.apply("ugv-1", "started", "move-1", 0.0)
    assert ex.apply("ugv-1", "finished", "move-1", 2.0) is None  # half of 4 s: allowed


def test_an_event_later_than_the_receivers_clock_is_refused(tiny: Problem) -> None:
    ex = _ex(tiny, clock_s=1.0)
    _refused(ex, "ugv-1", "started", "move-1", 12.0, "in the future", now=10.0)
    assert ex.apply("ugv-1", "started", "move-1", 10.9, now=10.0) is None
    _refused(ex, "ugv-1", "failed", "move-1", 5.0, "bad time")  # before its start


def test_only_impossible_refusals_count_against_a_robot(tiny: Problem) -> None:
    """Repeats, another robot's action, an action no longer planned: an honest robot sends
    those around a revision; they are counted by reason but are not impossible."""
    ex = _ex(tiny)
    ex.apply("ugv-1", "started", "move-1", 0.0)
    assert ex.apply("ugv-1", "started", "move-1", 0.0) == "repeat"
    assert ex.apply("ugv-1", "started", "weld", 5.0) == "not its action"
    assert ex.apply("ugv-1", "started", "weld-mobile", 5.0) == "not in the plan in force"
    ex.apply("ugv-1", "finished", "move-1", 4.0)
    assert ex.apply("ugv-1", "finished", "move-1", 4.0) == "already done"
    assert ex.impossible("ugv-1") == 0 and sum(ex.refused.values()) == 4
    ex.apply("ugv-1", "finished", "scan", 20.0)
    assert ex.impossible("ugv-1") == 1 and ex.impossible("arm-1") == 0


def test_the_brokers_record_settles_an_action_a_robot_missed(tiny: Problem) -> None:
    """A robot that missed move-1's events takes it done from the broker's signed state
    (no checks of an event: nothing was started here), forward only, on its own robot."""
    ex = _ex(tiny)
    assert not ex.settle("arm-1", "move-1", 0.0, 4.0)  # not arm-1's action
    assert ex.settle("ugv-1", "move-1", 0.0, 4.0)
    st = ex.actions["move-1"]
    assert (st.status, st.start, st.finish, st.attempts) == (DONE, 0.0, 4.0, 1)
    assert not ex.settle("ugv-1", "move-1", 0.0, 5.0)  # done already
    assert ex.ready("weld") and ex.apply("arm-1", "started", "weld", 4.0) is None
    assert not ex.settle("ugv-1", "scan", None, float("nan"))


def test_the_lose_fault_loses_the_first_messages_of_a_kind_or_command_to_one_process() -> None:
    from transport.faults import LinkFilter, parse_faults
    from transport.messages import ControlMsg, ExecMsg

    plan = parse_faults("lose:ugv-1:done,lose:ugv-2:done*all,lose:ugv-1:exec*2",
                        ["ugv-1", "ugv-2"])
    assert plan.has_link_faults
    assert plan.describe()["lose"] == [{"to": "ugv-1", "what": "done", "count": 1},
                                       {"to": "ugv-2", "what": "done", "count": None},
                                       {"to": "ugv-1", "what": "exec", "count": 2}]
    done = ControlMsg(sender="broker", mission_id="m", command="done")
    stop = ControlMsg(sender="broker", mission_id="m", command="stop")
    go = ExecMsg(sender="broker", mission_id="m", command="go")
    one, two, three = (LinkFilter(r, plan) for r in ("ugv-1", "ugv-2", "arm-1"))
    assert [one.loses(done), one.loses(done), one.loses(stop)] == [True, False, False]
    assert [one.loses(go), one.loses(go), one.loses(go)] == [True, True, False]
    assert all(two.loses(done) for _ in range(50)) and not two.loses(stop)
    assert not three.loses(done)
    assert one.stats()["lost"] == 3 and two.stats()["lost"] == 50


@pytest.mark.parametrize(("spec", "why"), [
    ("lose:ugv-1", "expected lose:TO:WHAT"),
    ("lose:ugv-1:nothing", "neither a message kind"),
    ("lose:ugv-1:done*0", "whole number >= 1 or 'all'"),
    ("lose:robot-9:done", "'robot-9' is not a robot of the mission"),
])
def test_a_bad_lose_fault_is_named(spec: str, why: str) -> None:
    from transport.errors import TransportError
    from transport.faults import parse_faults

    with pytest.raises(TransportError, match=why):
        parse_faults(spec, ["ugv-1"])
    assert parse_faults("lose:broker:event*3", ["ugv-1"]).lose[0].to == "broker"


def test_an_event_ahead_of_the_one_it_follows_waits_for_it(tiny: Problem) -> None:
    """arm-1's started weld reaches the broker before ugv-1's finished move-1 (two links):
    it waits, and is taken when the finish comes; nothing is counted."""
    from mission.arrivals import WAITS, Arrivals

    ex = _ex(tiny, wait_s=2.0)
    arr = Arrivals(ex)
    assert arr.receive("ugv-1", "started", "move-1", 0.0, now=0.1) is None
    assert arr.receive("arm-1", "started", "weld", 4.0, now=4.1) == WAITS
    assert arr.expire(now=4.2) == [] and ex.actions["weld"].status == WAITING
    assert arr.receive("ugv-1", "finished", "move-1", 4.0, now=4.3) is None
    assert arr.expire(now=4.4) == [] and not arr.pending
    assert ex.actions["weld"].status == RUNNING and ex.actions["weld"].start == 4.0
    assert not ex.refused


def test_an_event_that_waited_in_vain_is_refused_and_counted(tiny: Problem) -> None:
    from mission.arrivals import WAITS, Arrivals

    ex = _ex(tiny, wait_s=2.0)
    arr = Arrivals(ex)
    assert arr.receive("arm-1", "finished", "weld", 5.0, now=5.0) == WAITS
    assert arr.receive("arm-1", "started", "weld", 5.0, now=5.0) == WAITS
    assert arr.expire(now=6.9) == []  # within the clock slack: still waiting
    late = arr.expire(now=7.1)
    assert [(r.event, r.why) for r in late] == [("finished", "not started"),
                                                 ("started", "predecessors not done")]
    assert ex.impossible("arm-1") == 2 and not arr.pending
    # refused at once: what no message on its way can change
    assert arr.receive("arm-1", "started", "weld", 50.0, now=5.0) == "in the future"


def test_with_heals_an_event_that_waited_is_refused_only_after_a_heal(tiny: Problem) -> None:
    """The broker's Arrivals: the finish a start waits for may be lost, not late; the
    robots' records (a heal) are asked first, and they bring it."""
    from mission.arrivals import WAITS, Arrivals

    ex = _ex(tiny, wait_s=2.0)
    arr = Arrivals(ex, heals=True)
    arr.receive("ugv-1", "started", "move-1", 0.0, now=0.1)
    assert arr.receive("arm-1", "started", "weld", 4.0, now=4.1) == WAITS  # finish lost
    assert not arr.overdue(5.0) and arr.overdue(7.0)
    assert arr.expire(now=9.0) == [] and arr.pending  # overdue, but no heal yet
    ex.apply("ugv-1", "finished", "move-1", 4.0)  # the record the heal took
    arr.healed(9.0)
    assert arr.expire(now=9.1) == [] and ex.actions["weld"].status == RUNNING
    # a heal that brings nothing: refused then
    assert arr.receive("arm-1", "finished", "scan", 9.5, now=9.5) == "not its action"
    arr.receive("ugv-1", "finished", "scan", 10.0, now=10.0)
    assert arr.overdue(12.5)
    arr.healed(12.5)
    assert [r.why for r in arr.expire(now=12.6)] == ["not started"]


def test_a_forged_finish_waiting_for_the_true_start_is_refused_when_it_comes(
        tiny: Problem) -> None:
    """Measured on greenhouse setup 4 at speed-up 100 (a 200-s slack then): a forged
    ``finished`` waited, the true ``started`` came, and the finish was taken. The bound is
    the start that came: a finish before it plus the duration is impossible."""
    from mission.arrivals import WAITS, Arrivals

    ex = _ex(tiny, clock_s=5.0, wait_s=200.0)
    arr = Arrivals(ex, heals=True)
    assert arr.receive("ugv-1", "finished", "move-1", 10.0, now=10.0) == WAITS  # forged
    assert arr.receive("ugv-1", "started", "move-1", 12.0, now=12.0) is None  # the robot's
    assert [r.why for r in arr.expire(now=12.1)] == ["too soon"]
    assert ex.actions["move-1"].status == RUNNING and ex.impossible("ugv-1") == 1
    # a forged finish dated ahead of the clock: refused at once beyond the clock slack
    assert arr.receive("ugv-1", "finished", "move-1", 30.0, now=12.2) == "in the future"


def test_a_lost_finish_counts_once_against_the_robot_whose_events_follow_it(
        tiny: Problem) -> None:
    """Measured in the soak (greenhouse 4, 7 % of messages dropped): ugv-1's ``finished``
    lost and not healed, arm-1's next start refused, then its finish (never started, as
    far as the broker knows), then every start after it: 13 refusals, and an honest arm-1
    put out of service. What follows a refused event is counted as such, not as another
    impossible event; a robot's own unrelated impossible events still count."""
    from mission.arrivals import Arrivals
    from mission.execution import AFTER_REFUSAL

    ex = _ex(tiny, wait_s=2.0)
    arr = Arrivals(ex)
    assert ex.apply("ugv-1", "started", "move-1", 0.0) is None  # its finish is lost
    arr.receive("arm-1", "started", "weld", 4.0, now=4.1)
    arr.receive("arm-1", "finished", "weld", 14.0, now=14.0)
    late = arr.expire(now=20.0)
    assert [r.why for r in late] == ["predecessors not done", "not started"]
    assert ex.refused[AFTER_REFUSAL] == 1 and ex.impossible("arm-1") == 1
    assert ex.apply("arm-1", "finished", "weld", 15.0) == "not started"
    assert ex.impossible("arm-1") == 1  # a repeat of the same: still after the refusal
    _refused(ex, "ugv-1", "finished", "scan", 20.0, "not started")  # its own: counted
    assert ex.impossible("ugv-1") == 1


def test_a_made_up_finish_repeated_counts_each_time(tiny: Problem) -> None:
    """A finish of an action never started is a consequence only of its refused start: a
    robot (or a thief of its key) that repeats a made-up finish is counted each time, and
    the third impossible event puts it out of service as before."""
    ex = _ex(tiny)
    for n in (1, 2):
        _refused(ex, "arm-1", "finished", "weld", 5.0 * n, "not started")
        assert ex.impossible("arm-1") == n
    _refused(ex, "arm-1", "started", "weld", 11.0, "predecessors not done")
    assert ex.impossible("arm-1") == 3
    # its finish after that refused start is the start's consequence, not a fourth
    _refused(ex, "arm-1", "finished", "weld", 21.0, "not started")
    assert ex.impossible("arm-1") == 3


def test_a_later_start_of_a_running_action_is_a_new_attempt_whose_failure_was_lost(
        tiny: Problem) -> None:
    """Measured in the soak (greenhouse 5, 16 % dropped, seed 10017): mm-1 failed an action
    at 1,371.7 s and started it again; the ``failed`` was lost, the new start refused as a
    repeat, and the action done 'from 1,341.7 s': 60 s for a 30-s action in the report.
    The new start is taken as a new attempt (a failure counted); the same start is a
    repeat."""
    ex = _ex(tiny)
    assert ex.apply("ugv-1", "started", "move-1", 0.0) is None
    assert ex.apply("ugv-1", "started", "move-1", 0.0) == "repeat"
    assert ex.apply("ugv-1", "started", "move-1", 2.0) is None  # 'failed at 2.0' was lost
    st = ex.actions["move-1"]
    assert (st.status, st.start, st.attempts, st.failures) == (RUNNING, 2.0, 2, 1)
    _refused(ex, "ugv-1", "finished", "move-1", 4.0, "too soon")  # 4 s from the new start
    assert ex.apply("ugv-1", "finished", "move-1", 6.0) is None
    assert ex.impossible("ugv-1") == 1


def test_a_heal_some_robot_did_not_answer_does_not_refuse_what_waits(tiny: Problem) -> None:
    """Measured in the soak (greenhouse 1, 4.4 % of messages garbled, seed 10004): arm-1's
    events of one action and its answer to a heal were garbled; the heal without it refused
    arm-1's next events one after the other. A heal refuses what waits only when every
    robot answered it, or after three heals."""
    from mission.arrivals import HEALS_TO_REFUSE, WAITS, Arrivals

    ex = _ex(tiny, wait_s=2.0)
    arr = Arrivals(ex, heals=True)
    arr.receive("ugv-1", "started", "move-1", 0.0, now=0.1)
    assert arr.receive("arm-1", "started", "weld", 4.0, now=4.1) == WAITS
    for i in range(HEALS_TO_REFUSE - 1):
        arr.healed(7.0 + i, complete=False)
        assert arr.overdue(7.5 + i) and arr.expire(now=7.5 + i) == [] and arr.pending
    arr.healed(7.0 + HEALS_TO_REFUSE, complete=False)
    assert [r.why for r in arr.expire(now=7.5 + HEALS_TO_REFUSE)] == ["predecessors not done"]
    # a complete heal refuses at once
    assert arr.receive("ugv-1", "finished", "scan", 20.0, now=20.0) == WAITS
    arr.healed(23.0, complete=False)
    assert arr.expire(now=23.1) == []
    arr.healed(24.0)
    assert [r.why for r in arr.expire(now=24.1)] == ["not started"]


def test_a_finish_carrying_its_start_is_taken_when_the_start_was_lost(tiny: Problem) -> None:
    """Soak seed 10166: a robot's ``started`` lost on the way, its ``finished`` arrives, and
    the robot freezes before anyone can ask its record. The finish carries its start: taken
    as the robot's own ``started`` would have been, then the finish."""
    from mission.arrivals import Arrivals

    ex = _ex(tiny, wait_s=2.0)
    arr = Arrivals(ex, heals=True)
    assert arr.receive("ugv-1", "finished", "move-1", 4.0, now=4.1, started=0.0) is None
    st = ex.actions["move-1"]
    assert (st.status, st.start, st.finish) == (DONE, 0.0, 4.0) and not ex.refused
    # the start on its way after all: a repeat of a done action, not an impossible event
    assert arr.receive("ugv-1", "started", "move-1", 0.0, now=4.2) == "already done"
    assert ex.impossible("ugv-1") == 0


def test_a_finish_carrying_its_start_keeps_the_starts_checks(tiny: Problem) -> None:
    """The start a finish carries is checked as a ``started``: before its predecessors'
    finish it is refused; one that waits on a predecessor's finish still on its way is
    taken with it; a finish shorter than the duration from it is too soon."""
    from mission.arrivals import WAITS, Arrivals

    ex = _ex(tiny, wait_s=2.0)
    arr = Arrivals(ex)
    assert arr.receive("ugv-1", "started", "move-1", 0.0, now=0.1) is None
    # weld's start waits for move-1's finish, and weld's finish waits for weld's start
    assert arr.receive("arm-1", "finished", "weld", 14.0, now=14.0, started=4.0) == WAITS
    assert ex.actions["weld"].status == WAITING
    assert arr.receive("ugv-1", "finished", "move-1", 4.0, now=14.1) is None
    assert arr.expire(now=14.2) == [] and not arr.pending
    assert (ex.actions["weld"].status, ex.actions["weld"].start) == (DONE, 4.0)
    ex2 = _ex(tiny, wait_s=2.0)
    arr2 = Arrivals(ex2)
    arr2.receive("ugv-1", "started", "move-1", 0.0, now=0.1)
    arr2.receive("ugv-1", "finished", "move-1", 4.0, now=4.0)
    assert arr2.receive("arm-1", "finished", "weld", 6.0, now=6.0, started=2.0) == \
        "before its predecessors"
    assert arr2.receive("arm-1", "finished", "weld", 6.0, now=6.0, started=4.0) == "too soon"
    assert ex2.actions["weld"].status == RUNNING  # the start was true, the finish is not


def test_a_finish_without_its_start_is_still_the_insiders_event(tiny: Problem) -> None:
    """A start later than the finish, or none, proves nothing: refused as before."""
    from mission.arrivals import WAITS, Arrivals

    ex = _ex(tiny, wait_s=1.0)
    arr = Arrivals(ex)
    assert arr.receive("ugv-1", "finished", "move-1", 4.0, now=4.0, started=5.0) == WAITS
    assert [r.why for r in arr.expire(now=5.1)] == ["not started"]
    assert ex.actions["move-1"].status == WAITING and ex.impossible("ugv-1") == 1


def test_a_start_carrying_the_robots_last_finish_is_taken_when_that_finish_was_lost(
        tiny: Problem) -> None:
    """Soak seed 10078 (23 % of messages dropped): a robot's ``finished`` lost, its next
    ``started`` refused as ``robot busy`` three heals later, the robot put out of service and
    its work done again. A start carries the robot's action done before it: taken first."""
    from mission.arrivals import Arrivals

    ex = _ex(tiny, wait_s=2.0)
    arr = Arrivals(ex, heals=True)
    assert arr.receive("ugv-1", "started", "move-1", 0.0, now=0.1) is None
    assert arr.receive("ugv-1", "started", "scan", 8.0, now=8.1,
                       prev=("move-1", 0.0, 4.0)) is None
    assert ex.actions["move-1"].status == DONE and ex.actions["move-1"].finish == 4.0
    assert ex.actions["scan"].status == RUNNING and not ex.refused
    # the start and the finish of move-1 both lost: the start carries both
    ex2 = _ex(tiny, wait_s=2.0)
    arr2 = Arrivals(ex2, heals=True)
    assert arr2.receive("ugv-1", "started", "scan", 8.0, now=8.1,
                        prev=("move-1", 0.0, 4.0)) is None
    assert [ex2.actions[a].status for a in ("move-1", "scan")] == [DONE, RUNNING]
    assert arr2.receive("arm-1", "started", "weld", 4.5, now=8.2) is None  # move-1 done
    assert not ex2.refused


def test_a_carried_finish_is_checked_as_a_finish(tiny: Problem) -> None:
    """The finish a start carries passes the checks of a ``finished``: one sooner than its
    duration allows is refused and counted, and the start is then refused on its own."""
    from mission.arrivals import WAITS, Arrivals

    ex = _ex(tiny, wait_s=1.0)
    arr = Arrivals(ex)
    assert arr.receive("ugv-1", "started", "move-1", 0.0, now=0.1) is None
    assert arr.receive("ugv-1", "started", "scan", 8.0, now=8.1,
                       prev=("move-1", 0.0, 1.0)) == WAITS  # robot busy: it may come
    assert ex.refused["too soon"] == 1 and ex.actions["move-1"].status == RUNNING
    assert [r.why for r in arr.expire(now=9.2)] == ["robot busy"]
