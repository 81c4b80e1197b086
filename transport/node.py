"""One process's Zenoh session for one mission: publish, drain, liveliness, queryables.

No Python callback per sample: each subscriber puts its samples into a
``zenoh.handlers.RingChannel``, and the inbox's own thread screens what waits there a
batch at a time (:class:`Inbox`); the loop decodes what was kept between search cycles
(:meth:`Inbox.drain`). Screening passes every payload through the link filter (a
pass-through unless faults are set) and the cheap checks of the codec (size limit, form,
team, window, budget: counted and dropped). The CPU time of these calls (the calling
thread's: a wait is not counted, so that the figure means the same on a crowded machine) is
added to :attr:`Node.busy_s`, so that a process can report the share of its CPU that goes
to messaging.

Only the broker's queryables use callbacks: the broker does no search, and a queryable
must answer while the broker is busy.
"""

from __future__ import annotations

import atexit
import json
import logging
import threading
import time
import weakref
from collections import Counter, deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import zenoh
from pydantic import BaseModel

from .config import SessionSettings, make_config
from .envelope import PHASE_KINDS, SUPERSEDED_KINDS, Head, SignedCodec, new_nonce
from .faults import LinkFilter
from .identity import Identity
from .keys import Keys
from .links import ConnectWatch, open_error
from .messages import MAX_BYTES, Codec

log = logging.getLogger(__name__)

#: payload encodings, so that any Zenoh tool can tell: messages are msgpack (signed or not),
#: the replies that people and scripts read (status, result, schedules) are JSON
MSGPACK = zenoh.Encoding("application/msgpack")
JSON = zenoh.Encoding.APPLICATION_JSON
#: a queue of verified phase changes (the broker's control, plans, missions) is never cut to
#: an inbox's size; this bounds it against a broker gone mad
PHASE_QUEUE_MAX = 10_000
#: how often a process logs what it dropped since it last said (when it dropped anything)
DROPS_LOG_S = 10.0
#: a sample ring per inbox, between Zenoh's threads and the inbox's own (1,024 samples: a
#: flood must put more than that in one batch's time to overflow it, about 100,000 a second)
RING_SLOTS = 1024
#: an inbox's thread screens what waits at most this often (a flood, a batch at a time): the
#: most a message waits when they come faster
BATCH_S = 0.01
#: drops every run has (robots' "waiting" progress before they joined the run)
BENIGN_DROPS = frozenset({"no_run", "superseded"})
#: drops that are not a sample screened out (a queue's policy, a ring that filled, a shed)
_NOT_SCREENED = BENIGN_DROPS | {"overflow", "ring_full", "shed"}
#: a flood: an inbox that screened out this many samples within :data:`SHED_WINDOW_S`
#: (no run sends a process anything near it: a robot's events are a few a second) stops
#: being sent them: its subscriber is undeclared for :data:`SHED_S`, twice as long each time
#: the flood is still there when it comes back (up to :data:`SHED_MAX_S`)
SHED_AT = 200
SHED_WINDOW_S = 1.0
SHED_S = 1.0
SHED_MAX_S = 8.0


def encoding_of(payload: bytes) -> zenoh.Encoding:
    """A reply's encoding from its first byte: a JSON document here is an object or an array;
    a message (a msgpack map, or a signed envelope) never starts with ``{`` or ``[``."""
    return JSON if payload[:1] in (b"{", b"[") else MSGPACK


@dataclass
class Answer:
    """One reply to a query: its key, payload, the replier's Zenoh id and attachment."""

    key: str
    payload: bytes
    zid: str
    attachment: bytes | None


class Traffic:
    """Message and byte counters of one process (payload bytes, without Zenoh's framing)."""

    def __init__(self) -> None:
        self.msgs_out = 0
        self.bytes_out = 0
        self.msgs_in = 0
        self.bytes_in = 0
        self.by_kind_out: dict[str, int] = {}
        self.by_kind_in: dict[str, int] = {}

    def as_dict(self) -> dict[str, Any]:
        return {"msgs_out": self.msgs_out, "bytes_out": self.bytes_out,
                "msgs_in": self.msgs_in, "bytes_in": self.bytes_in,
                "out_by_kind": dict(self.by_kind_out), "in_by_kind": dict(self.by_kind_in)}


class _Subscribed:
    """A holder of one Zenoh subscriber (``self.sub``): closing it never raises."""

    sub: Any

    def close(self) -> None:
        try:
            self.sub.undeclare()
        except Exception:
            pass


class Inbox(_Subscribed):
    """A subscriber whose messages are screened in batches as they arrive and decoded when
    drained.

    Zenoh puts each sample into a ring of its own (``zenoh.handlers.RingChannel``, no Python
    on Zenoh's threads); one thread per inbox (:meth:`_receive`) wakes on the first sample,
    takes every sample waiting, and screens them in one go (:meth:`_take_samples`): through
    the link filter, then, signed, the envelope's cheap checks and the sender's verification
    budget (:meth:`transport.envelope.SignedCodec.open`), so that a flood is dropped and
    counted there, before anything is queued. It wakes at most every :data:`BATCH_S`: a
    flood is screened a batch at a time, with one handover of the GIL per batch instead of
    one Python callback per sample (2,000 samples a second: 13-17 % of a core with the
    callback, 10-14 % in batches, 8-11 % of it Zenoh's own receiving; docs/security.md),
    and past :data:`SHED_AT` screened out in a second it is not subscribed for a while
    (:meth:`_shed`), so that Zenoh stops sending it the flood. What is left waits in a queue per sender and kind of ``size`` messages; a
    full one drops its oldest (counted ``overflow``), except a verified phase change of the
    broker's (``PHASE_KINDS``), which is never dropped. :meth:`drain` decodes the bodies, in
    the order they came."""

    def __init__(self, node: Node, key: str, kinds: tuple[str, ...], size: int,
                 remote_only: bool = True, filtered: bool = True,
                 any_run: bool = False) -> None:
        self.node = node
        #: messages of any run (the driver protocol: a controller knows no broker's run)
        self.any_run = any_run
        self.key = key
        self.kinds = kinds
        self.filtered = filtered
        self.size = max(int(size), 1)
        #: per-robot keys (``elites/*``): the key's last chunk names the sender
        self.per_robot = key.endswith("/*")
        self.phase_only = all(k in PHASE_KINDS for k in kinds)
        self._queues: dict[tuple[str, str], deque[_Queued]] = {}
        self._n = 0
        #: messages waiting in the queues of kinds not in PHASE_KINDS (the inbox's size)
        self._waiting = 0
        self._origin = zenoh.Locality.REMOTE if remote_only else zenoh.Locality.ANY
        #: closing and shedding undeclare the subscriber from two threads
        self._sub_lock = threading.Lock()
        self._closed = False
        #: the flood's window: its start and the samples screened out since
        self._window = (time.monotonic(), 0)
        self._shed_for = SHED_S
        self.sub = self._declare()
        self._thread = threading.Thread(target=self._receive, args=(self.sub.handler,),
                                        name=f"inbox {key}", daemon=True)
        self._thread.start()

    def _declare(self) -> Any:
        return self.node.session.declare_subscriber(
            self.key, zenoh.handlers.RingChannel(RING_SLOTS), allowed_origin=self._origin)

    def _receive(self, handler: Any) -> None:
        """The inbox's thread: every sample waiting, a batch at a time, until the subscriber
        is undeclared (its ring then says it is closed); shed for a while in a flood."""
        last = -BATCH_S
        while True:
            try:
                first = handler.recv()  # blocks without the GIL
            except Exception:  # closed: the subscriber was undeclared
                return
            batch = [first]
            closed = False
            while len(batch) < RING_SLOTS:
                try:
                    s = handler.try_recv()
                except Exception:  # undeclared between two samples: take what came
                    closed = True
                    break
                if s is None:
                    break
                batch.append(s)
            flooded = self._flooded(self._take_samples(batch))
            if closed:
                return
            if flooded:
                handler = self._shed()
                if handler is None:
                    return
                continue
            if len(batch) >= RING_SLOTS:  # the ring was full: Zenoh may have dropped some
                self._ring_full(len(batch))
                continue
            now = time.monotonic()
            if now - last < BATCH_S:  # samples come fast: let them gather for a batch
                time.sleep(BATCH_S - (now - last))
            last = time.monotonic()

    def _flooded(self, screened_out: int) -> bool:
        """Whether the samples screened out in the window make a flood (see
        :data:`SHED_AT`); a window that ends calm makes the next shed short again."""
        now = time.monotonic()
        start, n = self._window
        if now - start > SHED_WINDOW_S:
            if n < SHED_AT:
                self._shed_for = SHED_S
            start, n = now, 0
        n += screened_out
        self._window = (start, n)
        return n >= SHED_AT

    def _shed(self) -> Any:
        """Not subscribed for a while: Zenoh does not send a session what it has no
        subscriber for (measured: 2,000 samples a second cost a process nothing then), so a
        flood stops costing this process; what honest senders put meanwhile is lost here and
        comes again as everything lost does (repeated until acknowledged, or fetched by
        query: the execution's records, the broker's state). The new subscriber's ring, or
        None once the inbox is closed."""
        node = self.node
        with self._sub_lock:
            if self._closed:
                return None
            super().close()
        period, n = self._shed_for, self._window[1]
        self._shed_for = min(2.0 * period, SHED_MAX_S)
        with node.rx_lock:
            node.codec._drop("shed", f"{self.key}: {n} screened out")
            node.shed_s += period
        log.warning("inbox %s: %d messages screened out in %.1f s (a flood): not subscribed "
                    "for %.0f s", self.key, n, SHED_WINDOW_S, period)
        until = time.monotonic() + period
        while time.monotonic() < until:
            if self._closed:
                return None
            time.sleep(min(0.1, max(until - time.monotonic(), 0.0)))
        with self._sub_lock:
            if self._closed:
                return None
            self.sub = self._declare()
        self._window = (time.monotonic(), 0)
        return self.sub.handler

    def close(self) -> None:
        """Undeclared, and its thread out of Zenoh's code before this returns (a thread
        still in it when the interpreter ends aborts the process)."""
        with self._sub_lock:
            self._closed = True
            super().close()
        if self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)

    def _ring_full(self, n: int) -> None:
        """Counted and said: a ring that filled between two batches drops its oldest in
        Zenoh, unseen (how many is unknown: ``ring_full`` counts the times it happened)."""
        node = self.node
        with node.rx_lock:
            node.codec._drop("ring_full", f"{self.key}: {n} samples at once")
        log.warning("inbox %s: %d samples waited at once (its ring's size): older ones may "
                    "have been lost unseen", self.key, n)

    def _take_samples(self, samples: list[Any]) -> int:
        """Samples, on the inbox's thread: counted, filtered, screened, queued; how many the
        screening dropped. Never raises (the thread must go on)."""
        t0 = time.thread_time()
        node = self.node
        out = 0
        try:
            with node.rx_lock:
                before = node.codec.stats.dropped.total() - _not_screened(node)
                filtering = self.filtered and node.link_filter.active
                traffic = node.traffic
                for s in samples:
                    payload = s.payload.to_bytes()
                    traffic.msgs_in += 1
                    traffic.bytes_in += len(payload)
                    # a subscriber on a concrete key gets samples of that key only
                    key = str(s.key_expr) if self.per_robot or filtering else self.key
                    if filtering:
                        att = s.attachment
                        sender = (att.to_bytes().decode("utf-8", "replace") if att is not None
                                  else key.rsplit("/", 1)[-1])
                        for _sender, p, k in node.link_filter.process(sender, payload,
                                                                       self.key, key):
                            self._take(p, k)
                    else:
                        self._take(payload, key)
                out = node.codec.stats.dropped.total() - _not_screened(node) - before
        except Exception as exc:  # the inbox's thread must not die
            log.warning("inbox %s: %s", self.key, exc)
        node.busy_s += time.thread_time() - t0
        return out

    def _take(self, payload: bytes, key: str) -> None:
        """Screen one payload that came on ``key`` and queue it (the caller holds
        ``node.rx_lock``)."""
        node = self.node
        signed = node.signed
        head = None
        if signed is not None:
            owner = key.rsplit("/", 1)[-1] if self.per_robot else None
            head = signed.open(payload, self.kinds, key_owner=owner, budget=True, chain=key,
                               any_run=self.any_run)
            if head is None:
                return
            qkey = (head[1], head[0])
        else:
            if len(payload) > node.codec.limit(self.kinds):
                node.codec._drop("too_large", f"{len(payload)} bytes")
                return
            qkey = ("", "")
        q = self._queues.setdefault(qkey, deque())
        self._n += 1
        q.append(_Queued(self._n, payload, head))
        counted = qkey[1] not in PHASE_KINDS
        self._waiting += counted
        kind = head[0] if head is not None else ""
        if kind in SUPERSEDED_KINDS:  # a mission repeated: the newest ones are enough
            while len(q) > self.size:
                q.popleft()
                self._waiting -= counted
                node.codec._drop("superseded", f"{self.key}: an older {kind}")
            return
        # unsigned, nothing tells a phase change from its forgery before decoding: an inbox
        # of phase changes only (control, plan, ...) keeps them all alike
        if (kind in PHASE_KINDS) if head is not None else self.phase_only:
            if len(q) > PHASE_QUEUE_MAX:
                q.popleft()
                self._waiting -= counted
                node.codec._drop("overflow", f"{self.key}: over {PHASE_QUEUE_MAX} {kind}")
            return
        # the inbox's size in all, as a Zenoh ring of that size was: the longest queue (a
        # flooding sender's own) gives up its oldest
        while self._waiting > self.size:
            qk, longest = max(((k, x) for k, x in self._queues.items()
                               if k[1] not in PHASE_KINDS and x), key=lambda kx: len(kx[1]))
            longest.popleft()
            self._waiting -= 1
            node.codec._drop("overflow", f"{self.key}: {qk[0] or 'a sender'}'s "
                             f"{qk[1] or 'messages'} over {self.size} waiting")

    def drain(self) -> list[Any]:
        """The messages queued since the last drain, decoded, in the order they came."""
        t0 = time.thread_time()
        node = self.node
        with node.rx_lock:
            if self.filtered and node.link_filter.active:
                for _sender, p, k in node.link_filter.due(self.key):
                    self._take(p, k)
            taken = [e for q in self._queues.values() for e in q]
            self._queues.clear()
            self._waiting = 0
        taken.sort(key=lambda e: e.n)
        out: list[Any] = []
        signed = node.signed
        for e in taken:
            msg = (signed.decode_opened(e.head, e.payload, self.kinds)
                   if signed is not None and e.head is not None
                   else node.codec.decode(e.payload, self.kinds))
            if msg is not None and self.filtered and node.link_filter.loses(msg):
                continue  # a ``lose`` fault: this one never arrived
            if msg is not None:
                node.traffic.by_kind_in[msg.kind] = node.traffic.by_kind_in.get(msg.kind, 0) + 1
                out.append(msg)
        node.busy_s += time.thread_time() - t0
        node.report_drops()
        return out


def _not_screened(node: Node) -> int:
    d = node.codec.stats.dropped
    return sum(d.get(k, 0) for k in _NOT_SCREENED)


@dataclass
class _Queued:
    """A payload waiting in an inbox: its arrival number and, signed, its verified head."""

    n: int
    payload: bytes
    head: Head | None


class LivelinessWatch(_Subscribed):
    """Liveliness tokens under a key expression, existing ones included (history)."""

    def __init__(self, node: Node, keyexpr: str, size: int = 256) -> None:
        self.node = node
        self.sub = node.session.liveliness().declare_subscriber(
            keyexpr, zenoh.handlers.RingChannel(size), history=True)

    def drain(self) -> list[tuple[str, bool]]:
        """(key, alive) changes since the last call, in order."""
        t0 = time.thread_time()
        out: list[tuple[str, bool]] = []
        while True:
            s = self.sub.try_recv()
            if s is None:
                break
            out.append((str(s.key_expr), s.kind == zenoh.SampleKind.PUT))
        self.node.busy_s += time.thread_time() - t0
        return out



class Node:
    """A Zenoh session for process ``me`` in mission ``mission_id``.

    With an ``identity`` (team file and key) every message it sends is signed and every one
    it takes in is verified (:class:`transport.envelope.SignedCodec`); ``run`` is the
    broker's run id (a robot leaves it None and takes the first mission's)."""

    def __init__(self, settings: SessionSettings, me: str, mission_id: str,
                 link_filter: LinkFilter | None = None, max_bytes: int = MAX_BYTES,
                 identity: Identity | None = None, run: str | None = None,
                 warn_connect: bool = True) -> None:
        self.me = me
        self.keys = Keys(mission_id)
        self.mission_id = mission_id
        self.codec: Codec = (SignedCodec(identity, mission_id, run, max_bytes)
                             if identity is not None else Codec(mission_id, max_bytes))
        self.link_filter = link_filter or LinkFilter(me)
        self.traffic = Traffic()
        self.busy_s = 0.0
        #: seconds its inboxes were not subscribed, shed in a flood (:meth:`Inbox._shed`)
        self.shed_s = 0.0
        self.seq = 0
        self._attachment = me.encode()
        self._publishers: dict[tuple[str, bool], Any] = {}
        self._tokens: dict[str, Any] = {}
        self._closeables: list[Any] = []
        self._lock = threading.Lock()
        self._send_lock = threading.Lock()
        #: inboxes take samples on their own threads: counters, link filter and queues
        self.rx_lock = threading.RLock()
        self._drops_said: Counter[str] = Counter()
        self._drops_at = time.monotonic()
        self.config = make_config(settings)
        try:
            self.session = zenoh.open(self.config)
        except Exception as exc:  # a --listen address in use is the operator's input: exit 2
            in_use = open_error(exc, settings.listen)
            if in_use is not None:
                raise in_use from None
            raise
        #: a --connect that reaches nobody is warned about (Zenoh keeps trying)
        self.connect_watch = ConnectWatch(self.session,
                                          settings.connect if warn_connect else ())
        self._closed = False
        # a session left open at exit aborts the process ("exception not rethrown": its
        # subscribers' threads wake in Zenoh's code while the interpreter ends)
        ref = weakref.ref(self)

        def at_exit() -> None:
            node = ref()
            if node is not None:
                node.close()
        self._at_exit = at_exit
        atexit.register(at_exit)

    @property
    def zid(self) -> str:
        return str(self.session.zid())

    # ------------------------------------------------------------------ publishing

    def _publisher(self, key: str, block: bool) -> Any:
        pub = self._publishers.get((key, block))
        if pub is None:
            cc = zenoh.CongestionControl.BLOCK if block else zenoh.CongestionControl.DROP
            pub = self.session.declare_publisher(key, congestion_control=cc, encoding=MSGPACK)
            self._publishers[(key, block)] = pub
        return pub

    def next_seq(self) -> int:
        with self._lock:
            self.seq += 1
            return self.seq

    def encode(self, msg: BaseModel) -> bytes:
        return self.codec.encode(msg)

    def publish(self, key: str, msg: BaseModel, block: bool = False) -> int:
        """Encode and put ``msg`` (its sender and mission id are the caller's job)."""
        t0 = time.thread_time()
        signed = self.signed
        with self._send_lock:  # signed sequence numbers go out in the order drawn
            payload = signed.encode_on(msg, key) if signed is not None else self.codec.encode(msg)
            self._publisher(key, block).put(payload, attachment=self._attachment)
        self.traffic.msgs_out += 1
        self.traffic.bytes_out += len(payload)
        kind = getattr(msg, "kind", "?")
        self.traffic.by_kind_out[kind] = self.traffic.by_kind_out.get(kind, 0) + 1
        self.busy_s += time.thread_time() - t0
        return len(payload)

    # ------------------------------------------------------------------ receiving

    def inbox(self, key: str, kinds: tuple[str, ...], size: int = 256,
              remote_only: bool = True, filtered: bool = True, any_run: bool = False) -> Inbox:
        box = Inbox(self, key, kinds, size, remote_only, filtered, any_run)
        self._closeables.append(box)
        return box

    def watch(self, keyexpr: str, size: int = 256) -> LivelinessWatch:
        w = LivelinessWatch(self, keyexpr, size)
        self._closeables.append(w)
        return w

    def get(self, key: str, timeout: float = 1.0) -> list[tuple[str, bytes]]:
        """(key, payload) of every reply; empty at once when nobody serves ``key``."""
        t0 = time.thread_time()
        out: list[tuple[str, bytes]] = []
        try:
            for reply in self.session.get(key, timeout=timeout):
                if reply.ok is not None:
                    out.append((str(reply.ok.key_expr), reply.ok.payload.to_bytes()))
        finally:
            self.busy_s += time.thread_time() - t0
        return out

    @property
    def signed(self) -> SignedCodec | None:
        return self.codec if isinstance(self.codec, SignedCodec) else None

    def report_drops(self) -> None:
        """Log, at most every DROPS_LOG_S, what was dropped since the last such line, by
        reason (a flood or a forgery shows in every process's log, not only in the plan)."""
        now = time.monotonic()
        if now - self._drops_at < DROPS_LOG_S:
            return
        self._drops_at = now
        with self.rx_lock:
            total = Counter(self.codec.stats.dropped)
        new = total - self._drops_said
        if new:
            self._drops_said = total
            # a robot's progress from before it had the mission is expected at the start
            level = logging.INFO if set(new) <= BENIGN_DROPS else logging.WARNING
            log.log(level, "%s dropped %d messages in the last %.0f s: %s", self.me,
                    sum(new.values()), DROPS_LOG_S,
                    ", ".join(f"{n} {why}" for why, n in new.most_common()))

    def get_message(self, key: str, kinds: tuple[str, ...], timeout: float = 1.0) -> Any:
        """The first reply to ``key`` that decodes to one of ``kinds``, or None."""
        signed = self.signed
        for a in self.replies(key, timeout):  # every reply: a rogue's must not hide the real one
            msg = (signed.decode(a.payload, kinds, fresh=False) if signed is not None
                   else self.codec.decode(a.payload, kinds))
            if msg is not None:
                return msg
        return None

    def replies(self, key: str, timeout: float = 1.0, nonce: bytes = b"") -> list[Answer]:
        """Every reply, none merged (Zenoh's default consolidation keeps one reply per key:
        a rogue queryable's may be the one kept). ``nonce``: sent as the query's
        attachment; a signing queryable binds it into its reply's signature."""
        t0 = time.thread_time()
        out: list[Answer] = []
        try:
            for reply in self.session.get(key, timeout=timeout,
                                          consolidation=zenoh.ConsolidationMode.NONE,
                                          attachment=nonce or None):
                if reply.ok is not None:
                    rid, att = reply.replier_id, reply.ok.attachment
                    out.append(Answer(str(reply.ok.key_expr), reply.ok.payload.to_bytes(),
                                      str(rid.zid) if rid is not None else "?",
                                      att.to_bytes() if att is not None else None))
        finally:
            self.busy_s += time.thread_time() - t0
        return out

    def get_raw(self, key: str, kind: str, timeout: float = 1.0) -> list[tuple[str, bytes]]:
        """(key, payload) of every reply to ``key``; signed: only the replies of ``kind``
        whose signature (the attachment) verifies (the others are counted and dropped)."""
        signed = self.signed
        out = []
        nonce = new_nonce() if signed is not None else b""
        for a in self.replies(key, timeout, nonce):
            body = (a.payload if signed is None
                    else signed.open_detached(a.payload, a.attachment, kind, nonce))
            if body is not None:
                out.append((a.key, body))
        return out

    # ------------------------------------------------------------------ declaring

    def token(self, key: str) -> Any:
        """Declare a liveliness token and keep it (an unreferenced token is undeclared)."""
        tok = self.session.liveliness().declare_token(key)
        self._tokens[key] = tok
        return tok

    def drop_token(self, key: str) -> None:
        tok = self._tokens.pop(key, None)
        if tok is not None:
            try:
                tok.undeclare()
            except Exception:
                pass

    def queryable(self, key: str, answer: Callable[[], bytes | None],
                  kind: str | None = None) -> Any:
        """Serve ``key``: ``answer()`` gives the payload (None: no reply). Replies go on the
        concrete key, never on the query's expression. ``kind``: a reply that is not a
        message (JSON), signed as that kind when this node signs."""
        signed = self.signed

        def on_query(query: Any) -> None:
            try:
                payload = answer()
                if payload is not None and kind is not None and signed is not None:
                    att = query.attachment  # the asker's nonce, bound into the signature
                    nonce = att.to_bytes() if att is not None else b""
                    query.reply(key, payload, encoding=encoding_of(payload),
                                attachment=signed.seal_detached(kind, payload, nonce))
                elif payload is not None:
                    query.reply(key, payload, encoding=encoding_of(payload))
            except Exception as exc:  # never let a callback die silently
                log.warning("queryable %s: %s", key, exc)

        q = self.session.declare_queryable(key, on_query, complete=True)
        self._closeables.append(q)
        return q

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        atexit.unregister(self._at_exit)
        self.connect_watch.stop()
        for c in reversed(self._closeables):
            try:
                c.close() if hasattr(c, "close") else c.undeclare()
            except Exception:
                pass
        self._closeables.clear()
        for key in list(self._tokens):
            self.drop_token(key)
        for pub in self._publishers.values():
            try:
                pub.undeclare()
            except Exception:
                pass
        self._publishers.clear()
        try:
            self.session.close()
        except Exception:
            pass


def json_bytes(obj: Any) -> bytes:
    return json.dumps(obj, indent=1).encode()
