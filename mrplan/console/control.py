"""An operator's changes sent from the console, signed as ``mrplan amend`` signs them.

Only a console that holds the team's launcher key (``--team T --key launcher.key``, or the
run's own under ``mrplan run --console``) or one on an unsigned run can send anything: the
broker takes an ``amend`` message only from the launcher's key when signing is on
(``transport.envelope.ROLE_OF_KIND``). A viewer's console has no sender at all. Every
request is sent again (as ``mrplan amend`` does) until the broker's status lists it, or
for ``SEND_FOR_S``; what the broker made of it is in the status's amendments, which the
model turns into alerts.
"""

from __future__ import annotations

import logging
import secrets
import threading
import time
from dataclasses import dataclass, field
from typing import Any

from .model import ConsoleModel

log = logging.getLogger("mrplan.console")

#: how long a request is sent again while the broker does not list it
SEND_FOR_S = 15.0
RESEND_S = 0.3
#: requests in flight at once (an HTTP client must not make the console flood the broker)
MAX_PENDING = 16


@dataclass
class Request:
    """One amendment in flight: what, since when, and what the broker said."""

    request: str
    add: dict[str, Any] | None = None
    cancel: str | None = None
    out_of_service: str | None = None
    since: float = field(default_factory=time.monotonic)
    answer: dict[str, Any] | None = None

    def as_dict(self) -> dict[str, Any]:
        return {"request": self.request, "cancel": self.cancel,
                "out_of_service": self.out_of_service, "add": self.add is not None,
                "answer": self.answer,
                "state": "answered" if self.answer is not None else
                ("sending" if time.monotonic() - self.since < SEND_FOR_S else "unanswered")}


class Sender:
    """Sends the operator's requests on ``amend`` (see the module's docstring)."""

    def __init__(self, model: ConsoleModel, node: Any) -> None:
        self.model = model
        self.node = node
        self.lock = threading.Lock()
        self.requests: dict[str, Request] = {}
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._loop, name="console-sender", daemon=True)

    def start(self) -> None:
        self.thread.start()

    def stop(self) -> None:
        self._stop.set()
        self.thread.join(timeout=5.0)

    def submit(self, *, add: dict[str, Any] | None = None, cancel: str | None = None,
               out_of_service: str | None = None) -> Request:
        """A new request (ValueError when too many are in flight)."""
        with self.lock:
            pending = [r for r in self.requests.values() if r.answer is None
                       and time.monotonic() - r.since < SEND_FOR_S]
            if len(pending) >= MAX_PENDING:
                raise ValueError(f"{len(pending)} requests are still in flight: wait for "
                                 "the broker's answers")
            r = Request(secrets.token_hex(4), add, cancel, out_of_service)
            self.requests[r.request] = r
        log.info("operator request %s: add=%s cancel=%s out_of_service=%s", r.request,
                 add is not None, cancel, out_of_service)
        return r

    def _loop(self) -> None:
        while not self._stop.is_set():
            try:
                self._send_due()
            except Exception:
                log.exception("console sender")
            self._stop.wait(RESEND_S)

    def _send_due(self) -> None:
        from transport.messages import AmendMsg

        amendments = (self.model.status.execution or {}).get("amendments") or []
        answers = {str(a.get("request")): a for a in amendments if isinstance(a, dict)}
        with self.lock:
            due = []
            for r in self.requests.values():
                if r.answer is None and r.request in answers:
                    r.answer = answers[r.request]
                if r.answer is None and time.monotonic() - r.since < SEND_FOR_S:
                    due.append(r)
        node = self.node
        run = self.model.signed_run
        if node.signed is not None and isinstance(run, str):
            node.signed.run = run  # the broker's run, as mrplan amend takes it from the status
        for r in due:
            node.publish(node.keys.amend, AmendMsg(
                sender=node.me, mission_id=self.model.mission_id, seq=node.next_seq(),
                request=r.request, add=r.add, cancel=r.cancel,
                out_of_service=r.out_of_service), block=True)
