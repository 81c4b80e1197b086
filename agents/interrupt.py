"""One exit status for an interrupted process: SIGTERM and SIGHUP, like Ctrl-C, end any
``mrplan`` command with 130, in every phase (the README's exit statuses).

``python -m mrplan`` installs :func:`early` before it imports anything heavy (a signal
during start-up exits 130 at once: nothing to clean up yet); the command line then
installs :func:`install`, whose handler raises KeyboardInterrupt in the main thread once
(the clean shutdown path: children stopped, sessions closed; a second signal during that
cleanup does not break it) and remembers it (:func:`interrupted`), so that whatever the
command returns afterwards, or if a library swallowed the KeyboardInterrupt on the way,
the status is 130. Nothing here imports a project package.
"""

from __future__ import annotations

import signal
import sys
import threading
from typing import Any

from agents.exits import Exit

SIGNALS = (signal.SIGTERM, signal.SIGHUP)
_got = threading.Event()


def _early(signum: int, frame: Any) -> None:
    sys.exit(Exit.INTERRUPTED)


def early() -> None:
    """Before the imports: a signal exits 130 at once."""
    for sig in SIGNALS:
        signal.signal(sig, _early)


def _raise(signum: int, frame: Any) -> None:
    first = not _got.is_set()
    _got.set()
    if first:
        raise KeyboardInterrupt(f"signal {signum}")


def install() -> None:
    """SIGTERM and SIGHUP raise KeyboardInterrupt in the main thread (once) and are
    remembered; a no-op outside the main thread."""
    if threading.current_thread() is not threading.main_thread():
        return
    for sig in SIGNALS:
        signal.signal(sig, _raise)


def interrupted() -> bool:
    """Whether SIGTERM or SIGHUP arrived (since :func:`install`)."""
    return _got.is_set()
