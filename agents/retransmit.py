"""Sending again until answered: the one loop behind every retransmission of the broker.

A message over Zenoh may be lost (or dropped by a fault), so whatever needs an answer is
sent again every ``every`` seconds (``REPEAT_S``) until nobody is left waiting or a timeout
passes. :func:`retransmit_until` is that loop, written once: the caller says how to look at
its inboxes, who is still pending, what to send them and how to wait between two looks.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import TypeVar

#: everything the broker needs an answer to is sent again this often
REPEAT_S = 0.5

T = TypeVar("T")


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
    that long even when nobody is pending. ``clock`` is for tests."""
    start = clock()
    deadline = start + timeout
    last: float | None = start if sent else None
    got = 0
    while True:
        look()
        waiting = list(pending())
        now = clock()
        if answers is not None:
            n = answers()
            if n > got:
                got = n
                deadline = max(deadline, now + timeout)
        if not waiting and now - start >= at_least:
            return []
        if last is not None and now > deadline:
            return waiting
        if last is None or now - last >= every:
            send(waiting)
            last = now
        wait()
