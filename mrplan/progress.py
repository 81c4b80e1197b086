"""``mrplan plan``'s progress on standard error, like ``mrplan run``'s: a line about every second
with the elapsed time, the best makespan and cost so far and the iterations made.

Shown only on a terminal (one line redrawn in place) or with ``--progress`` (a line per
second, for logs); silent otherwise. The search knows nothing of it: it reads the best plan
through the solver's ``on_progress`` hook and counts iterations with a stopping criterion that
never stops (the search asks its criteria once per iteration).
"""

from __future__ import annotations

import os
import sys
import threading
import time
from types import TracebackType
from typing import TextIO


class Ticker:
    """A stopping criterion that never stops: it counts the iterations it is asked about."""

    def __init__(self) -> None:
        self.count = 0

    def __call__(self, best_score: float) -> bool:
        self.count += 1
        return False


class Progress:
    """A context manager: a thread draws the line while the search runs in this one."""

    def __init__(self, stream: TextIO | None = None, *, enabled: bool | None = None,
                 period: float = 1.0, label: str = "planning") -> None:
        self.stream = stream if stream is not None else sys.stderr
        self.tty = _isatty(self.stream)
        self.enabled = self.tty if enabled is None else (enabled or self.tty)
        self.period = period
        self.label = label
        self.ticker = Ticker()
        self.best: tuple[float, float] | None = None
        self.t0 = time.perf_counter()
        self._done = threading.Event()
        self._thread: threading.Thread | None = None

    def on_progress(self, seconds: float, makespan: float, cost: float) -> None:
        """The solver's hook: a better plan was found."""
        self.best = (makespan, cost)

    def line(self) -> str:
        # before the first plan: stage 1 and the greedy seeds (and numba's compiling)
        label = self.label if self.best is not None else "starting"
        parts = [f"[{time.perf_counter() - self.t0:6.1f} s] {label:<9}"]
        if self.best is not None:
            parts.append(f"best {self.best[0]:.1f} s {self.best[1]:.2f} kJ")
        parts.append(f"{self.ticker.count} it")
        return " | ".join(parts)

    def _draw(self) -> None:
        text = self.line()
        if self.tty:
            try:
                width = os.get_terminal_size(self.stream.fileno()).columns - 1
            except (OSError, ValueError):
                width = 79
            self.stream.write("\r\033[K" + text[: max(width, 40)])
        else:
            self.stream.write(text + "\n")
        self.stream.flush()

    def _loop(self) -> None:
        while not self._done.wait(self.period):
            self._draw()

    def __enter__(self) -> Progress:
        self.t0 = time.perf_counter()
        if self.enabled:
            self._thread = threading.Thread(target=self._loop, name="mrplan-progress",
                                            daemon=True)
            self._thread.start()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self._done.set()
        if self._thread is not None:
            self._thread.join()
            self._draw()  # the last state; on a terminal the line stays, logs go below it
            if self.tty:
                self.stream.write("\n")
                self.stream.flush()


def _isatty(stream: TextIO) -> bool:
    try:
        return stream.isatty()
    except (AttributeError, ValueError):
        return False
