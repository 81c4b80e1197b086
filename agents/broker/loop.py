"""The broker's one loop (:func:`run_until`): every phase that waits on the network is a
step (what to do after the inboxes were read, and whether the phase is over) run by it,
never a ``while`` of its own; the resends are :func:`agents.retransmit.retransmit_until`'s.
A step returns None to be taken again after the broker's tick, :data:`AGAIN` to be taken
again at once (after the inboxes), or the phase's outcome."""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Final, TypeVar

if TYPE_CHECKING:
    from .state import BrokerState

T = TypeVar("T")


class Again:
    """The type of :data:`AGAIN`."""

    def __repr__(self) -> str:
        return "AGAIN"


#: a step's answer: look at the inboxes again at once, without the tick
AGAIN: Final = Again()


def run_until(b: BrokerState, step: Callable[[], T | Again | None], *,
              look: Callable[[], None] | None = None,
              wait: Callable[[], None] | None = None) -> T:
    """Read the inboxes (``look``: ``receive.poll`` by default), take one ``step``; again,
    after ``wait`` (the broker's tick, which ends a broker whose launcher died) unless the
    step said :data:`AGAIN`, until the step returns its outcome."""
    from .receive import poll

    reading = look if look is not None else (lambda: poll(b))
    pause = b.tick if wait is None else wait
    while True:
        reading()
        out = step()
        if out is None:
            pause()
        elif not isinstance(out, Again):
            return out
