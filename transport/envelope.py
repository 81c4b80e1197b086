"""Signed envelopes around the msgpack messages: who sent it, for which run, in what order.

On the wire a signed message is ``MAGIC + header + signature``: the header is the msgpack
array ``[kind, sender, run, seq, body]`` (``body`` the exact bytes :class:`Codec` makes) and
the 64-byte Ed25519 signature covers ``MAGIC + header``, byte for byte. JSON replies
(status, result, schedules) keep their payload as it is, for tools that know nothing of
signing; their signature travels in the reply's attachment, an envelope whose body is the
payload's SHA-256 (:meth:`SignedCodec.seal_detached`). A receiver (:class:`SignedCodec`) checks, in this order
and before it decodes the body:

* size (the kind's limit plus the envelope's overhead): ``too_large``;
* form: ``unsigned`` (no envelope, or not one of the right shape);
* ``unknown_sender``: the sender is not in the team file;
* ``wrong_role``: broker-only kinds (mission, control, proposal, plan, status, result)
  from anyone but the broker, robot kinds from anyone but a robot, faults from anyone but
  the launcher;
* ``bad_signature``: the signature is not the claimed sender's (a forged sender, a tampered
  byte);
* ``other_run``: the message is for another run of the broker's (a replay from another run);
  ``no_run`` when it is a robot's from before it got the mission (its "waiting" progress);
* ``old_sequence``: pushed messages carry a sequence number that grows with every message
  of a sender; one not above the last seen from that sender, of that kind, is a replay;
* then the body is decoded as :class:`Codec` always does, and its own ``sender`` and
  ``kind`` must be the envelope's (``sender_mismatch``).

Runs: the broker draws a run id per run and signs it into every message, its mission
included. A receiver that has no run yet (a robot starting) takes the run of the first
broker-signed mission; a broker-signed mission of another run with a higher sequence number
(a new run of the broker) replaces it. Sequence numbers start at the sender's clock in
microseconds, so that a restarted process (new counter) is still above its old self and an
older run's messages are below a newer run's.
"""

from __future__ import annotations

import hashlib
import logging
import secrets
import threading
import time
from collections import OrderedDict
from typing import Any

import msgpack
from pydantic import BaseModel

from .identity import BROKER, LAUNCHER, ROBOT, Identity, Team, verify
from .messages import MAX_BYTES, Codec

log = logging.getLogger(__name__)

MAGIC = b"MRS1"
SIG_BYTES = 64
#: how many decoded messages' signed bytes are kept for payload_of (one inbox drain's worth)
RAW_KEPT = 256
#: what the envelope adds to a body: magic, msgpack framing, ids, run, sequence, signature
OVERHEAD = 1024
#: who may send each kind
ROLE_OF_KIND = {
    "mission": BROKER, "control": BROKER, "proposal": BROKER, "plan": BROKER,
    "status": BROKER, "result": BROKER, "exec": BROKER, "execution": BROKER,
    "elites": ROBOT, "progress": ROBOT, "final": ROBOT, "ack": ROBOT, "state": ROBOT,
    "schedule": ROBOT, "event": ROBOT,
    "fault": LAUNCHER, "amend": LAUNCHER,
}
#: the reasons a signed codec adds to :class:`DecodeStats`
REASONS = ("unsigned", "unknown_sender", "wrong_role", "bad_signature", "other_run",
           "no_run", "old_sequence", "sender_mismatch")


def new_run_id() -> str:
    return secrets.token_hex(8)


def clock_seq() -> int:
    return time.time_ns() // 1000


class SignedCodec(Codec):
    """A :class:`Codec` that signs what it encodes and verifies what it decodes.

    ``run`` is the run this process belongs to (the broker draws it; a robot leaves it None
    and adopts the first mission's). ``encode`` and ``decode`` keep :class:`Codec`'s
    contract (decode never raises; every drop is counted by reason)."""

    def __init__(self, identity: Identity, mission_id: str | None, run: str | None = None,
                 max_bytes: int = MAX_BYTES) -> None:
        super().__init__(mission_id, max_bytes)
        self.identity = identity
        self.team: Team = identity.team
        self.run = run
        self._seq = clock_seq()
        self._lock = threading.Lock()
        #: the highest sequence number seen from each sender, per kind (pushed messages
        #: only; each kind has its own inbox, drained in turn, so only within a kind is
        #: the order of decoding the order of sending)
        self.last_seq: dict[tuple[str, str], int] = {}
        #: the sequence number of the newest broker mission of the run in force: a mission
        #: of another run is a new run only above it
        self.run_seq = -1
        #: the signed bytes of the last messages decoded, by id() (see payload_of)
        self._raw: OrderedDict[int, bytes] = OrderedDict()
        #: (sender, seq, run) of the last message decode accepted
        self.last_envelope: tuple[str, int, str] | None = None

    # ------------------------------------------------------------------ sending

    def next_seq(self) -> int:
        with self._lock:
            self._seq = max(self._seq + 1, clock_seq())
            return self._seq

    def seal(self, kind: str, body: bytes) -> bytes:
        """Sign ``body`` (a message's bytes, or a JSON reply) as ``kind`` of this run."""
        header = msgpack.packb([kind, self.identity.id, self.run or "", self.next_seq(), body],
                               use_bin_type=True)
        signed = MAGIC + header
        return signed + self.identity.sign(signed)

    def encode(self, msg: BaseModel) -> bytes:
        return self.seal(str(getattr(msg, "kind", "")), super().encode(msg))

    def seal_detached(self, kind: str, body: bytes) -> bytes:
        """A signature for a reply whose payload stays as it is (the JSON of ``status``,
        ``result`` and ``schedules``, read by tools that know nothing of signing): an
        envelope around the body's SHA-256, sent as the reply's attachment."""
        return self.seal(kind, hashlib.sha256(body).digest())

    # ------------------------------------------------------------------ receiving

    def open(self, payload: bytes, kinds: tuple[str, ...] | None, *, fresh: bool = True,
             any_run: bool = False) -> tuple[str, str, str, int, bytes] | None:
        """(kind, sender, run, seq, body) of a verified envelope, or None (counted).
        ``fresh``: a pushed message (its sequence number must be new; query replies are
        not, the queryable serves what it made earlier). ``any_run``: a restarted broker
        reading back what robots hold from the run before its restart."""
        if len(payload) > self.limit(kinds) + OVERHEAD:
            self._drop("too_large", f"{len(payload)} bytes")
            return None
        head = _parse(payload)
        if head is None:
            self._drop("unsigned")
            return None
        kind, sender, run, seq, body = head
        if kinds is not None and kind not in kinds:
            self._drop("unexpected_kind", repr(kind)[:100])
            return None
        member = self.team.member(sender)
        if member is None:
            self._drop("unknown_sender", repr(sender)[:100])
            return None
        if ROLE_OF_KIND.get(kind) != member.role:
            self._drop("wrong_role", f"{kind} from {sender}")
            return None
        if not verify(member.key, payload[-SIG_BYTES:], payload[:-SIG_BYTES]):
            self._drop("bad_signature", f"{kind} claiming {sender}")
            return None
        if not any_run and not self._run_ok(kind, member.role, run, seq, sender):
            return None
        if fresh:
            last = self.last_seq.get((sender, kind))
            if last is not None and seq <= last:
                self._drop("old_sequence", f"{kind} from {sender}: {seq} <= {last}")
                return None
            self.last_seq[(sender, kind)] = seq
        self.last_envelope = (sender, seq, run)
        return kind, sender, run, seq, body

    def _run_ok(self, kind: str, role: str, run: str, seq: int, sender: str) -> bool:
        if run == self.run:
            if role == BROKER and kind == "mission":
                self.run_seq = max(self.run_seq, seq)
            return True
        if role == BROKER and kind == "mission":
            if self.run is None or seq > self.run_seq:
                log.info("run %s (was %s)", run, self.run)
                self.run, self.run_seq = run, seq
                return True
            self._drop("old_sequence", f"mission of run {run}: {seq} <= {self.run_seq}")
            return False
        if role == ROBOT and not run:  # a robot that has no mission yet ("waiting")
            self._drop("no_run", f"{kind} from {sender}")
        else:
            self._drop("other_run", f"{kind} from {sender}: run {run!r}, not {self.run!r}")
        return False

    def decode(self, payload: bytes, kinds: tuple[str, ...] | None = None,
               fresh: bool = True, any_run: bool = False) -> Any:
        opened = self.open(payload, kinds, fresh=fresh, any_run=any_run)
        if opened is None:
            return None
        kind, sender, _run, _seq, body = opened
        msg = super().decode(body, kinds)
        if msg is None:
            return None
        if msg.kind != kind or msg.sender != sender:
            self.stats.ok -= 1
            self._drop("sender_mismatch", f"{msg.kind}/{msg.sender} in {kind}/{sender}")
            return None
        self._raw[id(msg)] = payload
        while len(self._raw) > RAW_KEPT:
            self._raw.popitem(last=False)
        return msg

    def payload_of(self, msg: Any) -> bytes | None:
        """The signed bytes a message just decoded came in (a robot keeps the broker's
        signed plan to hand it back to a restarted broker, which verifies it again)."""
        return self._raw.get(id(msg))

    def open_detached(self, body: bytes, attachment: bytes | None, kind: str) -> bytes | None:
        """``body`` if ``attachment`` is a valid :meth:`seal_detached` signature of it as
        ``kind``, else None (counted). A process in no run yet (``mrplan result``, the
        launcher) takes the broker's reply of any run: the signature must still be the
        broker's."""
        if attachment is None:
            self._drop("unsigned", f"{kind} reply without a signature")
            return None
        if len(body) > self.limit(None):
            self._drop("too_large", f"{len(body)} bytes")
            return None
        opened = self.open(attachment, (kind,), fresh=False, any_run=self.run is None)
        if opened is None:
            return None
        if opened[4] != hashlib.sha256(body).digest():
            self._drop("bad_signature", f"{kind} reply: the signature is of another body")
            return None
        self.stats.ok += 1
        return body


def _parse(payload: bytes) -> tuple[str, str, str, int, bytes] | None:
    if len(payload) <= len(MAGIC) + SIG_BYTES or not payload.startswith(MAGIC):
        return None
    try:
        head = msgpack.unpackb(payload[len(MAGIC):-SIG_BYTES], raw=False, strict_map_key=True)
    except Exception:  # every msgpack failure means: not an envelope
        return None
    if not (isinstance(head, list) and len(head) == 5):
        return None
    kind, sender, run, seq, body = head
    if not (isinstance(kind, str) and isinstance(sender, str) and isinstance(run, str)
            and type(seq) is int and isinstance(body, bytes)):
        return None
    if len(kind) > 32 or not 0 < len(sender) <= 200 or len(run) > 64 or not 0 <= seq < 2**63:
        return None
    return kind, sender, run, seq, body


def peek_envelope(payload: bytes) -> tuple[str, str, str, int] | None:
    """(kind, sender, run, seq) of an envelope, unverified (for logs and tests)."""
    head = _parse(payload)
    return None if head is None else head[:4]
