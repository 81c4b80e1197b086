"""The processes' one loop (:func:`run`): read the inboxes, take one step, wait; until the
step returns its outcome. The broker's phases that wait on the network
(``agents.broker.loop.run_until``), every retransmission (:class:`agents.retransmit.Retransmit`)
and the robot's loop are steps run by it, never a ``while`` of their own.

A step returns None to be taken again after ``wait``, :data:`AGAIN` to be taken again at
once (after ``look``), or the outcome (anything else: ``False`` and ``[]`` too)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Final, TypeVar

T = TypeVar("T")


class Again:
    """The type of :data:`AGAIN`."""

    def __repr__(self) -> str:
        return "AGAIN"


#: a step's answer: look at the inboxes again at once, without the wait
AGAIN: Final = Again()


def _nothing() -> None:
    return None


def run(step: Callable[[], T | Again | None], *, look: Callable[[], object] = _nothing,
        wait: Callable[[], object] = _nothing) -> T:
    """``look()``, ``step()``; again after ``wait()`` (None) or at once (:data:`AGAIN`),
    until the step returns its outcome."""
    while True:
        look()
        out = step()
        if out is None:
            wait()
        elif not isinstance(out, Again):
            return out
