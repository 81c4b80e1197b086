"""``retransmit_until``: the one loop that sends again until answered, on a fake clock
(no process, no session): when it sends, to whom, and when it gives up."""

from __future__ import annotations

import pytest

from agents.retransmit import retransmit_until


class Clock:
    """A clock that moves only when the loop waits (``step`` per wait) or looks (``slow``)."""

    def __init__(self, step: float = 1.0) -> None:
        self.t = 0.0
        self.step = step

    def __call__(self) -> float:
        return self.t

    def wait(self) -> None:
        self.t += self.step


def _run(pending, *, clock: Clock, sends: list[tuple[float, list[str]]], **kw):
    def send(waiting: list[str]) -> None:
        sends.append((clock.t, waiting))

    return retransmit_until(pending, send, wait=clock.wait, clock=clock, every=5.0, **kw)


def test_sends_at_once_then_every_period_until_answered():
    clock, sends = Clock(), []
    left = _run(lambda: ["a", "b"] if clock.t < 12 else [], clock=clock, sends=sends,
                timeout=100.0)
    assert left == []
    assert [t for t, _ in sends] == [0.0, 5.0, 10.0]
    assert clock.t == 12.0  # ends at the first look that finds nobody waiting


def test_sends_to_whoever_is_still_pending():
    clock, sends = Clock(), []
    _run(lambda: ["a", "b"] if clock.t < 3 else ["b"] if clock.t < 8 else [], clock=clock,
         sends=sends, timeout=100.0)
    assert sends == [(0.0, ["a", "b"]), (5.0, ["b"])]


def test_gives_up_after_the_timeout_with_who_is_left():
    clock, sends = Clock(), []
    left = _run(lambda: ["a"], clock=clock, sends=sends, timeout=12.0)
    assert left == ["a"]
    assert [t for t, _ in sends] == [0.0, 5.0, 10.0]
    assert clock.t == 13.0  # the first look past the deadline


def test_a_first_look_slower_than_the_timeout_still_sends_once():
    clock, sends = Clock(), []

    def slow_look() -> None:
        if clock.t == 0.0:
            clock.t = 30.0  # the broker short of CPU: its first poll outlasts the timeout

    left = _run(lambda: ["a"], clock=clock, sends=sends, timeout=20.0, look=slow_look)
    assert left == ["a"]
    assert sends == [(30.0, ["a"])]


def test_each_new_answer_restarts_the_timeout():
    clock, sends = Clock(), []
    answered = {"n": 0}

    def pending() -> list[str]:
        if clock.t == 15.0:
            answered["n"] = 1  # one of two answers at 15: the other has 20 s more
        return ["b"]

    left = _run(pending, clock=clock, sends=sends, timeout=20.0,
                answers=lambda: answered["n"])
    assert left == ["b"]
    assert clock.t == 36.0  # not 21: the deadline moved to 15 + 20


def test_nobody_pending_at_the_start_sends_nothing():
    clock, sends = Clock(), []
    looks = []
    left = _run(lambda: [], clock=clock, sends=sends, timeout=10.0,
                look=lambda: looks.append(clock.t))
    assert left == [] and sends == [] and looks == [0.0]


def test_at_least_keeps_sending_to_a_team_that_answered():
    clock, sends = Clock(), []
    left = _run(lambda: [], clock=clock, sends=sends, timeout=30.0, at_least=10.0)
    assert left == []
    assert [t for t, _ in sends] == [0.0, 5.0]
    assert clock.t == 10.0


def test_already_sent_first_resend_one_period_later():
    clock, sends = Clock(), []
    left = _run(lambda: ["a"] if clock.t < 7 else [], clock=clock, sends=sends,
                timeout=30.0, sent=True)
    assert left == [] and [t for t, _ in sends] == [5.0]


def test_already_sent_times_out_without_sending_again():
    clock, sends = Clock(), []
    left = _run(lambda: ["a"], clock=clock, sends=sends, timeout=3.0, sent=True)
    assert left == ["a"] and sends == [] and clock.t == 4.0


def test_what_the_look_raises_ends_the_loop():
    class Changed(Exception):
        pass

    clock, sends = Clock(), []

    def look() -> None:
        if clock.t >= 6:
            raise Changed()

    with pytest.raises(Changed):
        _run(lambda: ["a"], clock=clock, sends=sends, timeout=100.0, look=look)
    assert [t for t, _ in sends] == [0.0, 5.0]
