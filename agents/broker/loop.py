"""The broker's loop (:func:`run_until`): every phase that waits on the network is a step
(what to do after the inboxes were read, and whether the phase is over) run by
:func:`agents.loop.run` with the broker's inboxes and tick, never a ``while`` of its own; the
resends are :func:`agents.retransmit.retransmit_until`'s, steps of the same loop. A step
returns None to be taken again after the broker's tick, :data:`AGAIN` to be taken again at
once (after the inboxes), or the phase's outcome."""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, TypeVar

from ..loop import AGAIN, Again, run

if TYPE_CHECKING:
    from .state import BrokerState

T = TypeVar("T")

__all__ = ["AGAIN", "Again", "run_until"]


def run_until(b: BrokerState, step: Callable[[], T | Again | None], *,
              look: Callable[[], None] | None = None,
              wait: Callable[[], None] | None = None) -> T:
    """Read the inboxes (``look``: ``receive.poll`` by default), take one ``step``; again,
    after ``wait`` (the broker's tick, which ends a broker whose launcher died) unless the
    step said :data:`AGAIN`, until the step returns its outcome."""
    from .receive import poll

    reading = look if look is not None else (lambda: poll(b))
    pause = b.tick if wait is None else wait
    return run(step, look=reading, wait=pause)
