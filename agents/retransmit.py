"""Sending again until answered: every retransmission of the broker, written once.

A message over Zenoh may be lost (or dropped by a fault), so whatever needs an answer is
sent again every ``every`` seconds (``REPEAT_S``) until nobody is left waiting or a timeout
passes. :class:`Retransmit` is that rule as a step of the processes' one loop
(:func:`agents.loop.run`), and :func:`retransmit_until` runs it: the caller says how to look
at its inboxes, who is still pending, what to send them and how to wait between two looks.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Generic, TypeVar

from .loop import run

#: everything the broker needs an answer to is sent again this often
REPEAT_S = 0.5

T = TypeVar("T")


class Retransmit(Generic[T]):
    """One retransmission as a step of :func:`agents.loop.run`: :meth:`step` after each look
    at the inboxes; None while it goes on, what is still pending when it ends (empty:
    answered). See :func:`retransmit_until` for the rules."""

    def __init__(self, pending: Callable[[], Sequence[T]], send: Callable[[list[T]], object],
                 *, timeout: float, every: float = REPEAT_S,
                 answers: Callable[[], int] | None = None, at_least: float = 0.0,
                 sent: bool = False, clock: Callable[[], float] = time.perf_counter) -> None:
        self.pending, self.send, self.timeout, self.every = pending, send, timeout, every
        self.answers, self.at_least, self.clock = answers, at_least, clock
        self.start = clock()
        self.deadline = self.start + timeout
        self.last: float | None = self.start if sent else None
        self.got = 0

    def step(self) -> list[T] | None:
        waiting = list(self.pending())
        now = self.clock()
        if self.answers is not None:
            n = self.answers()
            if n > self.got:
                self.got = n
                self.deadline = max(self.deadline, now + self.timeout)
        if not waiting and now - self.start >= self.at_least:
            return []
        if self.last is not None and now > self.deadline:
            return waiting
        if self.last is None or now - self.last >= self.every:
            self.send(waiting)
            self.last = now
        return None


def _nothing() -> None:
    return None


def retransmit_until(
    pending: Callable[[], Sequence[T]],
    send: Callable[[list[T]], object],
    *,
    timeout: float,
    look: Callable[[], object] = _nothing,
    wait: Callable[[], object] = _nothing,
    every: float = REPEAT_S,
    answers: Callable[[], int] | None = None,
    at_least: float = 0.0,
    sent: bool = False,
    clock: Callable[[], float] = time.perf_counter,
) -> list[T]:
    """``send(pending)`` every ``every`` seconds until ``pending()`` is empty or
    ``timeout`` seconds have passed; what is still pending at the end (empty: answered).

    Each round: ``look()`` (the inboxes), ``pending()``, then the end checks, then the
    send when one is due, then ``wait()``. The first send is at once (``sent``: the caller
    has just sent it, so the first resend comes ``every`` after the start), and the timeout
    only ends the loop once something went out: a process so short of CPU that its first
    look took longer than the timeout still sends. ``answers`` (a count of the answers so
    far): whenever it grows (from 0), the timeout counts again from then, so that a large
    team answering over seconds is waited for. ``at_least``: the loop goes on (and sends)
    that long even when nobody is pending. ``clock`` is for tests. The loop is
    :func:`agents.loop.run`'s, with :class:`Retransmit` as its step."""
    r = Retransmit(pending, send, timeout=timeout, every=every, answers=answers,
                   at_least=at_least, sent=sent, clock=clock)
    return run(r.step, look=look, wait=wait)
