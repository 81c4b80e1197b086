"""The broker's one loop (``agents.broker.loop.run_until``) and a phase's step taken
without a process: the inboxes read before every step, the tick between steps unless the
step says AGAIN, the step's outcome returned; the waiting phase's step on a fake broker."""

from __future__ import annotations

import time
from types import SimpleNamespace

import pytest

from agents.broker.loop import AGAIN, run_until
from agents.broker.state import BrokerFailure
from agents.broker.waiting import WaitingRound


def test_run_until_looks_before_every_step_and_ticks_between_unless_again():
    calls: list[str] = []
    answers = iter([None, AGAIN, None, "over"])
    b = SimpleNamespace(tick=lambda: calls.append("tick"))

    def step():  # type: ignore[no-untyped-def]
        calls.append("step")
        return next(answers)

    out = run_until(b, step, look=lambda: calls.append("look"))  # type: ignore[arg-type]
    assert out == "over"
    assert calls == ["look", "step", "tick", "look", "step", "look", "step", "tick",
                     "look", "step"]
    waits: list[int] = []
    assert run_until(b, lambda: False, look=lambda: None,  # type: ignore[arg-type]
                     wait=lambda: waits.append(1)) is False  # False is an outcome
    assert waits == []


def _broker(present: set[str], wait_timeout: float = 60.0) -> SimpleNamespace:
    return SimpleNamespace(
        robots=["ugv-1", "arm-1"], team=SimpleNamespace(present=present),
        planning=SimpleNamespace(wait_timeout=wait_timeout), mid="m",
        clock=SimpleNamespace(t0=time.perf_counter()))


def test_the_waiting_step_ends_when_everyone_is_there_and_settled_or_at_the_timeout(
        monkeypatch: pytest.MonkeyPatch):
    import agents.broker.waiting as waiting

    monkeypatch.setattr(waiting, "STATE_SETTLE_S", 0.0)
    present: set[str] = {"ugv-1"}
    w = WaitingRound(_broker(present), states=False)  # type: ignore[arg-type]
    assert w.step() is None  # arm-1 missing
    present.add("arm-1")
    assert w.step() is None  # arrived just now: its arrival is after the last look
    w.next_q = 0.0
    assert w.step() == []
    late = WaitingRound(_broker({"ugv-1"}, wait_timeout=0.0), states=False)  # type: ignore[arg-type]
    time.sleep(0.01)
    with pytest.raises(BrokerFailure, match="arm-1 did not show up"):
        late.step()
