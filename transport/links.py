"""What an operator is told about the endpoints they gave: a ``--listen`` address that
another process holds (exit 2, the endpoint named) and a ``--connect`` that reaches
nobody (a warning on standard error within a few seconds, while Zenoh keeps trying).

Nothing here imports a project package; :class:`ConnectWatch` takes the session and only
reads its peers and routers.
"""

from __future__ import annotations

import logging
import re
import socket
import threading
import time
from collections.abc import Sequence
from typing import Any

from .errors import Issue, TransportError

log = logging.getLogger("mrplan.transport")

#: seconds before a --connect that reached nobody is warned about
CONNECT_WARN_S = 3.0
_IN_USE = re.compile(r"address already in use|os error 98|addrinuse", re.I)


def in_use_issue(endpoint: str) -> Issue:
    return Issue("--listen", f"{endpoint}: the address is in use (another process listens "
                             "there): give another port, or :0 for any free one")


def listen_in_use(endpoints: Sequence[str]) -> list[Issue]:
    """The ``tcp/``/``tls/`` listen endpoints with a fixed port that another process
    holds, tried by binding them here (as Zenoh does, with SO_REUSEADDR)."""
    out = []
    for ep in endpoints:
        proto, _, addr = ep.partition("/")
        host, _, port = addr.rpartition(":")
        if proto not in ("tcp", "tls") or not port.isdigit() or int(port) == 0:
            continue
        host = host.strip("[]") or "0.0.0.0"
        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        try:
            with socket.socket(family, socket.SOCK_STREAM) as s:
                s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                s.bind((host, int(port)))
        except OSError as exc:
            if exc.errno == 98:  # EADDRINUSE (other errors are Zenoh's to report)
                out.append(in_use_issue(ep))
    return out


def open_error(exc: Exception, listen: Sequence[str]) -> TransportError | None:
    """A session that did not open because a listen address is in use: the operator's
    input (exit 2), with the endpoint named; None for any other failure."""
    text = str(exc)
    if not _IN_USE.search(text):
        return None
    named = [ep for ep in listen if ep.partition("/")[2] in text] or list(listen)
    return TransportError([in_use_issue(ep) for ep in named])


class ConnectWatch:
    """Warns once when the session has linked to nobody ``after`` seconds after it opened
    with ``connect`` endpoints (Zenoh goes on trying), and says so when a link comes."""

    def __init__(self, session: Any, connect: Sequence[str],
                 after: float = CONNECT_WARN_S) -> None:
        self.session = session
        self.connect = list(connect)
        self.after = after
        self.warned_at: float | None = None
        self._stop = threading.Event()
        self._t0 = time.monotonic()
        self._thread = threading.Thread(target=self._run, name="connect-watch", daemon=True)
        if self.connect:
            self._thread.start()

    def linked(self) -> bool:
        try:
            info = self.session.info
            return bool(list(info.peers_zid()) or list(info.routers_zid()))
        except Exception:  # a closing session
            return True

    def _run(self) -> None:
        if self._stop.wait(self.after):
            return
        while not self._stop.is_set():
            if self.linked():
                if self.warned_at is not None:
                    log.warning("--connect: linked after %.1f s", time.monotonic() - self._t0)
                return
            if self.warned_at is None:
                self.warned_at = time.monotonic()
                log.warning("--connect %s: nobody reached after %.0f s; still trying (is the "
                            "broker or router there, at that address?)",
                            ", ".join(self.connect), self.after)
            self._stop.wait(1.0)

    def stop(self) -> None:
        self._stop.set()
