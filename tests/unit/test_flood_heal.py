"""What a process does while its events inbox is shed in a flood (``Inbox.stale``): the
broker fetches the robots' records at its fast pace and judges a delay only on them, the
robot asks the broker's execution state at its fast pace. Without it a flood made the
execution 30 % longer and two revisions for delays that were events lost in the shed (the
flood bench: each robot +11 to +14 % of a core, mostly the revisions' searches). Stand-ins,
no process, no network."""

from __future__ import annotations

import threading
import time
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest

from mission.execution import Execution, precedence
from mission.plan import Plan, ScheduledAction
from mission.problem import Problem, compile_mission

TINY = Path(__file__).resolve().parents[1] / "data" / "tiny.yaml"


@pytest.fixture(scope="module")
def tiny() -> Problem:
    from mission.io import read_mission_data

    return compile_mission(read_mission_data(TINY), str(TINY))


class Box:
    """An events inbox as its readers see it: nothing queued, stale or not."""

    def __init__(self, stale: bool) -> None:
        self.is_stale = stale

    def stale(self) -> bool:
        return self.is_stale

    def drain(self) -> list[Any]:
        return []


def _plan() -> Plan:
    schedules = {"ugv-1": [("move-1", 0.0, 4.0)], "ugv-2": [("scan", 1.0, 6.0)],
                 "arm-1": [("weld", 4.0, 14.0)]}
    return Plan(mission="tiny", makespan_s=14.0, cost_kj=1.0, revision=0,
                schedules={r: [ScheduledAction(action=a, start_s=s, finish_s=f)
                               for a, s, f in es] for r, es in schedules.items()})


def _broker(problem: Problem, stale: bool, t0: float) -> tuple[Any, Any]:
    from agents.broker.state import Heard, Team
    from agents.broker.supervision import Supervision

    plan = _plan()
    robots = list(problem.robot_ids)
    b = SimpleNamespace(base=problem, robots=robots, served=SimpleNamespace(plan=plan),
                        team=Team(present=set(robots), lost=set()), heard=Heard(),
                        planning=SimpleNamespace(wait_timeout=60.0, repair_delay=0.5),
                        lock=threading.Lock(), exec_box=Box(stale))
    sup = Supervision(Execution(plan, precedence(problem)), 1.0, t0, plan.makespan_s)
    return b, sup


def test_a_stale_events_inbox_has_the_records_fetched_with_no_event_overdue(
        tiny: Problem, monkeypatch: pytest.MonkeyPatch) -> None:
    import agents.broker.receive as receive
    from agents.broker.supervision import HEAL_STALE_S, _records_if_overdue

    asked: list[float] = []

    def ask_states(b: Any) -> list[Any]:
        asked.append(time.monotonic())
        return []

    monkeypatch.setattr(receive, "ask_states", ask_states)
    b, sup = _broker(tiny, stale=True, t0=time.time())
    assert not sup.arrivals.overdue(sup.now())
    assert _records_if_overdue(b, sup) == [] and len(asked) == 1
    assert _records_if_overdue(b, sup) is None and len(asked) == 1  # at most every 0.25 s
    sup.last_heal -= HEAL_STALE_S
    assert _records_if_overdue(b, sup) == [] and len(asked) == 2
    b.exec_box.is_stale = False  # listening again, nothing overdue: nothing asked
    sup.last_heal -= 10.0
    assert _records_if_overdue(b, sup) is None and len(asked) == 2


def _late(tiny: Problem) -> tuple[Any, Any]:
    """40 s into a 14-s plan whose every action the robots did in time, the broker having
    heard only the move: the weld and the scan look late by far (a delay)."""
    b, sup = _broker(tiny, stale=True, t0=time.time() - 40.0)
    sup.state.apply("ugv-1", "started", "move-1", 0.0)
    sup.state.apply("ugv-1", "finished", "move-1", 4.0)
    return b, sup


def test_a_delay_that_was_events_lost_in_a_shed_is_healed_not_repaired(
        tiny: Problem, monkeypatch: pytest.MonkeyPatch) -> None:
    import agents.broker.repair as repair

    b, sup = _late(tiny)
    assert (repair.repair_cause(b, sup) or "").startswith("delay: projected end")
    healed: list[int] = []

    def heal_now(b: Any, s: Any) -> None:  # the robots' records: the scan and weld done
        healed.append(1)
        for r, a, t0, t1 in (("ugv-2", "scan", 1.0, 6.0), ("arm-1", "weld", 4.0, 14.0)):
            s.state.apply(r, "started", a, t0)
            s.state.apply(r, "finished", a, t1)
        s.last_heal = time.monotonic()

    monkeypatch.setattr(repair, "heal_now", heal_now)
    assert repair.confirmed_cause(b, sup) is None and healed == [1]


def test_a_delay_the_records_confirm_is_repaired_and_fresh_records_are_not_asked_again(
        tiny: Problem, monkeypatch: pytest.MonkeyPatch) -> None:
    import agents.broker.repair as repair

    b, sup = _late(tiny)
    healed: list[int] = []

    def heal_now(b: Any, s: Any) -> None:  # the records say nothing more: the delay is real
        healed.append(1)
        s.last_heal = time.monotonic()

    monkeypatch.setattr(repair, "heal_now", heal_now)
    assert (repair.confirmed_cause(b, sup) or "").startswith("delay: projected end")
    assert (repair.confirmed_cause(b, sup) or "").startswith("delay: projected end")
    assert healed == [1]  # the second judged on the records of a moment ago


def test_a_robot_with_a_stale_events_inbox_asks_the_broker_at_its_fast_pace(
        tiny: Problem) -> None:
    import json

    from agents.robot.execute import ASK_AFTER_S, ASK_STALE_S, Executor

    asked: list[float] = []

    def get_raw(key: str, kind: str, timeout: float) -> list[tuple[None, bytes]]:
        asked.append(time.monotonic())
        return [(None, json.dumps({"actions": {}}).encode())]

    box = Box(stale=True)
    robot = SimpleNamespace(rid="arm-1", config=SimpleNamespace(driver="sim", driver_lease=1.0),
                            problem=tiny, mission=None, amended=None, plan=_plan(),
                            plan_revision=0, events_box=box, exec_box=box, ignored=0,
                            node=SimpleNamespace(get_raw=get_raw,
                                                 keys=SimpleNamespace(execution="ex")))
    ex = Executor(robot)  # type: ignore[arg-type]
    ex._publish = lambda event, action, t, quiet=False, **kw: None  # type: ignore[method-assign]
    ex._take_plan()
    assert not ex._ask_broker() and not asked  # the first wait: not yet
    assert ex.next_ask - time.monotonic() <= ASK_STALE_S
    ex.next_ask = 0.001
    assert ex._ask_broker() and len(asked) == 1
    assert ex.next_ask - time.monotonic() <= ASK_STALE_S < ASK_AFTER_S
    box.is_stale = False
    ex.next_ask = 0.001
    assert ex._ask_broker() and len(asked) == 2
    assert ex.next_ask - time.monotonic() > ASK_STALE_S
