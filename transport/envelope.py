"""Signed envelopes around the msgpack messages: who sent it, for which run, in what order.

On the wire a signed message is ``MAGIC + header + signature``: the header is the msgpack
array ``[kind, sender, run, seq, body]`` (``body`` the exact bytes :class:`Codec` makes) and
the 64-byte Ed25519 signature covers ``MAGIC + header``, byte for byte. JSON replies
(status, result, schedules) keep their payload as it is, for tools that know nothing of
signing; their signature travels in the reply's attachment, an envelope whose body is the
payload's SHA-256 (:meth:`SignedCodec.seal_detached`). A receiver (:class:`SignedCodec`)
checks, in this order, the cheap things first (:meth:`SignedCodec.screen`: no signature
verified, no body decoded), so that a flood costs little:

* size (the kind's limit plus the envelope's overhead): ``too_large``;
* form: ``unsigned`` (no envelope, or not one of the right shape);
* ``unknown_sender``: the sender is not in the team file;
* ``wrong_role``: broker-only kinds (mission, control, proposal, plan, status, result)
  from anyone but the broker, robot kinds from anyone but a robot, faults from anyone but
  the launcher;
* ``wrong_key``: a robot's message on another robot's key (``events/ugv-1`` carries only
  ugv-1's);
* ``other_run``: the message is for another run of the broker's (a replay from another run);
  ``no_run`` when it is a robot's from before it got the mission (its "waiting" progress);
* the sequence window of pushed messages: ``old_sequence`` (not above the last one verified
  from that sender, of that kind: a replay; or older than :data:`SEQ_BEHIND_S`),
  ``future_sequence`` (more than :data:`SEQ_AHEAD_S` ahead of this receiver's clock:
  refused, never adopted, so that one message numbered 2^63-1 cannot silence its sender);

then, for an inbox, the sender's budget of verifications (:class:`Budget`: ``over_budget``,
dropped unverified), then ``bad_signature`` (the signature is not the claimed sender's: a
forged sender, a tampered byte), and only then is the body decoded as :class:`Codec` always
does; its own ``sender`` and ``kind`` must be the envelope's (``sender_mismatch``). A
detached reply signature binds the asker's nonce (the query's attachment): a reply signed
for another query, of this run or another, replayed by a rogue queryable, is
``stale_reply``.

Runs: the broker draws a run id per run and signs it into every message, its mission
included. A receiver that has no run yet (a robot starting) takes the run of the first
broker-signed mission; a broker-signed mission of another run with a higher sequence number
(a new run of the broker) replaces it.

Sequence numbers: every sender numbers its messages from its clock in microseconds, one
more per message at least (``max(last + 1, now)``). A restarted process needs no counter of
its old self: every receiver refuses numbers ahead of its own clock by more than
:data:`SEQ_AHEAD_S`, so the last number it holds of a sender is at most that much ahead
of the time it was taken, and the restarted sender, numbering from its clock, is above it
within :data:`SEQ_AHEAD_S` (at once, when the clocks agree). A replay is below the last
number seen, or, for a receiver that restarted and holds none, older than
:data:`SEQ_BEHIND_S`; messages of another run are refused by their run id. What this asks
of the hosts: clocks within :data:`SEQ_AHEAD_S` of each other (NTP), and no clock stepped
back by more than that across a restart.
"""

from __future__ import annotations

import hashlib
import logging
import secrets
import threading
import time
from collections import OrderedDict
from typing import Any, NamedTuple

import msgpack
from pydantic import BaseModel

from .identity import BROKER, CONTROLLER, LAUNCHER, ROBOT, Identity, Member, Team, verify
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
    # the driver protocol (docs/robots.md): a robot commands, its controller answers
    "drive": ROBOT, "driver_event": CONTROLLER, "driver_state": CONTROLLER,
    "heartbeat": CONTROLLER,
}
#: kinds whose message moves a receiver to another phase (done, go, a revision, exec over):
#: once verified, an inbox never drops one to make room (``transport.inbox.Inbox``)
PHASE_KINDS = frozenset({"control", "plan", "exec", "proposal"})
#: kinds whose newest message supersedes the older ones (the broker repeats its mission):
#: an inbox keeps the newest of its size, the older ones counted ``superseded``
SUPERSEDED_KINDS = frozenset({"mission"})
#: the reasons a signed codec adds to :class:`DecodeStats` (``overflow``: an inbox full;
#: ``ring_full``: an inbox's Zenoh ring filled between two batches, see transport.node)
REASONS = ("unsigned", "unknown_sender", "wrong_role", "wrong_key", "bad_signature",
           "other_run", "no_run", "old_sequence", "future_sequence", "sender_mismatch",
           "over_budget", "overflow", "ring_full", "stale_reply")
#: how far ahead of this receiver's clock a sequence number may be (the hosts' clocks may
#: differ by that much): a jump beyond it is refused, not adopted
SEQ_AHEAD_S = 10.0
#: how old a pushed message may be by its number (a replay to a receiver that restarted)
SEQ_BEHIND_S = 60.0
#: verifications a second per sender in an inbox, for the messages that do not come on
#: their chain (a sender's first on a key, the one after a loss; the others need none): a
#: verification costs 0.1-0.6 ms of a core
VERIFY_RATE = 20.0
#: verifications a sender may have at once (the bucket's depth)
VERIFY_BURST = 50.0

Head = tuple[str, str, str, int, bytes]
#: bytes of a chain token and of its commitment
CHAIN_BYTES = 16
#: bytes of a query's nonce (the most a queryable binds into its reply's signature)
NONCE_BYTES = 32


def commitment(token: bytes) -> bytes:
    return hashlib.sha256(token).digest()[:CHAIN_BYTES]


class Screened(NamedTuple):
    """An envelope that passed the cheap checks: its fields, its sender's team entry and
    its chain (token, commitment of the next; empty without one)."""

    head: Head
    member: Member
    token: bytes
    nxt: bytes


class Budget:
    """A token bucket per sender: ``rate`` verifications a second, ``burst`` at once. A
    flood that claims a sender can spend only that sender's budget (what is over it is
    dropped unverified, ``over_budget``): one process never verifies more than
    ``rate`` x team size a second."""

    def __init__(self, rate: float = VERIFY_RATE, burst: float = VERIFY_BURST) -> None:
        if rate <= 0 or burst < 1:
            raise ValueError(f"a verification budget needs a rate > 0 and a burst >= 1, "
                             f"not {rate} and {burst}")
        self.rate = rate
        self.burst = burst
        self._left: dict[str, tuple[float, float]] = {}

    def take(self, sender: str, now: float | None = None) -> bool:
        """One verification for ``sender`` if its budget has one left."""
        t = time.monotonic() if now is None else now
        left, since = self._left.get(sender, (self.burst, t))
        left = min(self.burst, left + (t - since) * self.rate)
        ok = left >= 1.0
        self._left[sender] = (left - 1.0 if ok else left, t)
        return ok


def new_run_id() -> str:
    return secrets.token_hex(8)


def new_nonce() -> bytes:
    """A query's nonce (its attachment), bound into a signed reply (:func:`reply_digest`)."""
    return secrets.token_bytes(NONCE_BYTES)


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
        #: inboxes open envelopes on their own threads: one at a time
        self._rx = threading.RLock()
        self.budget = Budget()
        #: (sender, kind, key) -> the commitment of its next token (verified messages')
        self.commits: dict[tuple[str, str, str], bytes] = {}
        #: key -> the token this sender's next message on it carries
        self._tokens: dict[str, bytes] = {}
        #: sender -> when its clock was last warned about
        self._warned: dict[str, float] = {}

    # ------------------------------------------------------------------ sending

    def next_seq(self) -> int:
        with self._lock:
            self._seq = max(self._seq + 1, clock_seq())
            return self._seq

    def seal(self, kind: str, body: bytes, chain: str | None = None) -> bytes:
        """Sign ``body`` (a message's bytes, or a JSON reply) as ``kind`` of this run.

        ``chain``: the key a pushed message goes on. Each message on it then carries the
        token whose commitment (SHA-256, 16 bytes) the previous one carried, and the
        commitment of the next token: a receiver that verified the previous one knows, by
        one hash, that this one is its sender's next (no forger has the token before the
        sender sends it), and verifies it without spending the sender's budget, however
        many forgeries in its name come with it."""
        tok, nxt = b"", b""
        if chain is not None:
            with self._lock:
                tok = self._tokens.get(chain, b"")
                new = secrets.token_bytes(CHAIN_BYTES)
                self._tokens[chain] = new
            nxt = commitment(new)
        fields: list[Any] = [kind, self.identity.id, self.run or "", self.next_seq(), body]
        if chain is not None:
            fields += [tok, nxt]
        signed = MAGIC + msgpack.packb(fields, use_bin_type=True)
        return signed + self.identity.sign(signed)

    def encode_on(self, msg: BaseModel, key: str) -> bytes:
        """``msg`` signed as the next message of ``key``'s chain (a pushed message)."""
        return self.seal(str(getattr(msg, "kind", "")), Codec.encode(self, msg), chain=key)

    def encode(self, msg: BaseModel) -> bytes:
        return self.seal(str(getattr(msg, "kind", "")), super().encode(msg))

    def seal_detached(self, kind: str, body: bytes, nonce: bytes = b"") -> bytes:
        """A signature for a reply whose payload stays as it is (the JSON of ``status``,
        ``result`` and ``schedules``, read by tools that know nothing of signing): an
        envelope (with this run's id) around the body's digest bound to the query's
        ``nonce`` (:func:`reply_digest`), sent as the reply's attachment."""
        return self.seal(kind, reply_digest(body, nonce))

    # ------------------------------------------------------------------ receiving

    def screen(self, payload: bytes, kinds: tuple[str, ...] | None, *, fresh: bool = True,
               any_run: bool = False, key_owner: str | None = None) -> Screened | None:
        """The envelope if every cheap check passes, else None (counted): size,
        form, kind, team, role, key, run and the sequence window, in that order; nothing
        verified, nothing decoded, nothing changed (``key_owner``: the robot whose key the
        message came on, for per-robot keys)."""
        if len(payload) > self.limit(kinds) + OVERHEAD:
            self._drop("too_large", f"{len(payload)} bytes")
            return None
        full = _parse_full(payload)
        if full is None:
            self._drop("unsigned")
            return None
        head, tok, nxt = full
        kind, sender, run, seq, _body = head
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
        if key_owner is not None and member.role == ROBOT and key_owner != sender:
            self._drop("wrong_key", f"{kind} from {sender} on {key_owner}'s key")
            return None
        if not any_run and run != self.run and not self._may_be_new_run(kind, member.role,
                                                                        run, seq, sender):
            return None
        if fresh and not self._in_window(kind, sender, seq):
            return None
        return Screened(head, member, tok, nxt)

    def _may_be_new_run(self, kind: str, role: str, run: str, seq: int, sender: str) -> bool:
        """A message of another run: only a broker's mission above the run in force may
        start a new run (it is verified next); anything else is counted and dropped."""
        if role == BROKER and kind == "mission":
            if self.run is None or seq > self.run_seq:
                return True
            self._drop("old_sequence", f"mission of run {run}: {seq} <= {self.run_seq}")
        elif role == ROBOT and not run:  # a robot that has no mission yet ("waiting")
            self._drop("no_run", f"{kind} from {sender}")
        else:
            self._drop("other_run", f"{kind} from {sender}: run {run!r}, not {self.run!r}")
        return False

    def _in_window(self, kind: str, sender: str, seq: int) -> bool:
        """A pushed message's number: above the last verified of its sender and kind, not
        older than SEQ_BEHIND_S, not ahead of this clock by more than SEQ_AHEAD_S."""
        now = clock_seq()
        if seq > now + int(SEQ_AHEAD_S * 1e6):
            self._drop("future_sequence", f"{kind} from {sender}: {seq} is "
                       f"{(seq - now) / 1e6:.3g} s ahead of this clock")
            self._warn_clock(sender, (seq - now) / 1e6)
            return False
        last = self.last_seq.get((sender, kind))
        if last is not None and seq <= last:
            self._drop("old_sequence", f"{kind} from {sender}: {seq} <= {last}")
            return False
        if seq < now - int(SEQ_BEHIND_S * 1e6):
            self._drop("old_sequence", f"{kind} from {sender}: {(now - seq) / 1e6:.3g} s old")
            self._warn_clock(sender, (seq - now) / 1e6)
            return False
        return True

    def _warn_clock(self, sender: str, off_s: float) -> None:
        """A member's numbers outside the window: a replay, or its clock off (said once a
        minute per sender, so that a skewed host is found from the log)."""
        now = time.monotonic()
        if now - self._warned.get(sender, -1e9) >= 60.0:
            self._warned[sender] = now
            log.warning("%s's sequence numbers are %+.1f s off this clock: refused (a replay "
                        "or a forgery, or that host's clock is off)", sender, off_s)

    def open(self, payload: bytes, kinds: tuple[str, ...] | None, *, fresh: bool = True,
             any_run: bool = False, key_owner: str | None = None,
             budget: bool = False, chain: str | None = None) -> Head | None:
        """(kind, sender, run, seq, body) of a verified envelope, or None (counted).
        ``fresh``: a pushed message (its sequence number must be in the window; query
        replies are not, the queryable serves what it made earlier). ``any_run``: a
        restarted broker reading back what robots hold from the run before its restart.
        ``budget``: spend one of the sender's verifications (an inbox's messages), unless
        the message is the next of its ``chain`` (the key it came on: see :meth:`seal`)."""
        with self._rx:
            screened = self.screen(payload, kinds, fresh=fresh, any_run=any_run,
                                   key_owner=key_owner)
            if screened is None:
                return None
            head, member, tok, nxt = screened
            kind, sender, run, seq, _body = head
            link = (sender, kind, chain) if chain is not None else None
            chained = bool(tok) and link is not None and \
                self.commits.get(link) == commitment(tok)
            if budget and not chained and not self.budget.take(sender):
                self._drop("over_budget", f"{kind} claiming {sender}")
                return None
            if not verify(member.key, payload[-SIG_BYTES:], payload[:-SIG_BYTES]):
                self._drop("bad_signature", f"{kind} claiming {sender}")
                if chained and link is not None:  # a forger knows its token: the link's
                    self.commits.pop(link, None)  # next messages go on the budget again
                return None
            if not any_run and not self._run_ok(kind, member.role, run, seq, sender):
                return None
            if fresh:  # screen() checked it under the same lock: nothing moved it since
                self.last_seq[(sender, kind)] = seq
            if link is not None and nxt:
                self.commits[link] = nxt
            self.last_envelope = (sender, seq, run)
            return head

    def _run_ok(self, kind: str, role: str, run: str, seq: int, sender: str) -> bool:
        if run == self.run:
            if role == BROKER and kind == "mission":
                self.run_seq = max(self.run_seq, seq)
            return True
        if not self._may_be_new_run(kind, role, run, seq, sender):
            return False
        log.info("run %s (was %s)", run, self.run)
        self.run, self.run_seq = run, seq
        return True

    def decode(self, payload: bytes, kinds: tuple[str, ...] | None = None,
               fresh: bool = True, any_run: bool = False) -> Any:
        opened = self.open(payload, kinds, fresh=fresh, any_run=any_run)
        if opened is None:
            return None
        return self.decode_opened(opened, payload, kinds)

    def decode_opened(self, opened: Head, payload: bytes,
                      kinds: tuple[str, ...] | None = None) -> Any:
        """The body of an envelope :meth:`open` verified, decoded and checked against it."""
        kind, sender, _run, _seq, body = opened
        msg = super().decode(body, kinds)
        if msg is None:
            return None
        if msg.kind != kind or msg.sender != sender:
            self._count_ok(-1)
            self._drop("sender_mismatch", f"{msg.kind}/{msg.sender} in {kind}/{sender}")
            return None
        self.remember(msg, payload)
        return msg

    def remember(self, msg: Any, payload: bytes) -> None:
        """``payload`` as the signed bytes ``msg`` came in (:meth:`payload_of`)."""
        self._raw[id(msg)] = payload
        self._raw.move_to_end(id(msg))
        while len(self._raw) > RAW_KEPT:
            self._raw.popitem(last=False)

    def payload_of(self, msg: Any) -> bytes | None:
        """The signed bytes a message just decoded came in (a robot keeps the broker's
        signed plan to hand it back to a restarted broker, which verifies it again)."""
        return self._raw.get(id(msg))

    def open_detached(self, body: bytes, attachment: bytes | None, kind: str,
                      nonce: bytes) -> bytes | None:
        """``body`` if ``attachment`` is a valid :meth:`seal_detached` signature of it as
        ``kind`` for the query that sent ``nonce`` (``b""``: a query that sent none), else
        None (counted; ``stale_reply``: not signed for this query's nonce, a replay). A
        process in no run yet (``mrplan result``, the launcher) takes the broker's reply of
        any run: the signature must still be the broker's, and the nonce its own query's
        (the run is then :attr:`last_envelope`'s)."""
        if attachment is None:
            self._drop("unsigned", f"{kind} reply without a signature")
            return None
        if len(body) > self.limit(None):
            self._drop("too_large", f"{len(body)} bytes")
            return None
        opened = self.open(attachment, (kind,), fresh=False, any_run=self.run is None)
        if opened is None:
            return None
        if opened[4] != reply_digest(body, nonce):
            if nonce:
                self._drop("stale_reply", f"{kind} reply not signed for this query's nonce "
                           "(another query's, none, or another body)")
            else:
                self._drop("bad_signature", f"{kind} reply: the signature is of another body")
            return None
        self._count_ok()
        return body


def reply_digest(body: bytes, nonce: bytes = b"") -> bytes:
    """What a detached reply signature covers: the body's SHA-256, and with a query's nonce
    SHA-256(nonce-tag, nonce, SHA-256(body)), so that a reply signed for one query (of
    this run or another) is no answer to the next (a rogue replaying run A's signed
    replies in run B)."""
    inner = hashlib.sha256(body).digest()
    if not nonce:
        return inner
    return hashlib.sha256(b"mrplan-reply-nonce\0" + nonce[:NONCE_BYTES] + inner).digest()


def _parse(payload: bytes) -> tuple[str, str, str, int, bytes] | None:
    full = _parse_full(payload)
    return None if full is None else full[0]


def _parse_full(payload: bytes) -> tuple[Head, bytes, bytes] | None:
    """The header's fields and its chain (token, commitment; empty without one)."""
    if len(payload) <= len(MAGIC) + SIG_BYTES or not payload.startswith(MAGIC):
        return None
    try:
        head = msgpack.unpackb(payload[len(MAGIC):-SIG_BYTES], raw=False, strict_map_key=True)
    except Exception:  # every msgpack failure means: not an envelope
        return None
    if not (isinstance(head, list) and len(head) in (5, 7)):
        return None
    kind, sender, run, seq, body = head[:5]
    tok, nxt = head[5:] if len(head) == 7 else (b"", b"")
    if not (isinstance(kind, str) and isinstance(sender, str) and isinstance(run, str)
            and type(seq) is int and isinstance(body, bytes) and isinstance(tok, bytes)
            and isinstance(nxt, bytes)):
        return None
    if len(kind) > 32 or not 0 < len(sender) <= 200 or len(run) > 64 or not 0 <= seq < 2**63:
        return None
    if len(tok) not in (0, CHAIN_BYTES) or len(nxt) not in (0, CHAIN_BYTES):
        return None
    return (kind, sender, run, seq, body), tok, nxt


def peek_envelope(payload: bytes) -> tuple[str, str, str, int] | None:
    """(kind, sender, run, seq) of an envelope, unverified (for logs and tests)."""
    head = _parse(payload)
    return None if head is None else head[:4]
