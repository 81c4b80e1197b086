"""An inbox: one subscriber whose samples are screened in batches on a thread of its own
and decoded when drained (:class:`Inbox`, made by :meth:`transport.node.Node.inbox`)."""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import zenoh

from .envelope import PHASE_KINDS, SUPERSEDED_KINDS, Head

if TYPE_CHECKING:
    from .node import Node

log = logging.getLogger(__name__)

#: a queue of verified phase changes (the broker's control, plans, missions) is never cut to
#: an inbox's size; this bounds it against a broker gone mad
PHASE_QUEUE_MAX = 10_000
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
#: an inbox shed is *stale* while shed and this long after it listens again: what honest
#: senders put meanwhile was lost here, and its reader fetches it by query until then
STALE_AFTER_S = 1.0


class _Subscribed:
    """A holder of one Zenoh subscriber (``self.sub``): closing it never raises."""

    sub: Any

    def close(self) -> None:
        try:
            self.sub.undeclare()
        except Exception:
            pass


#: payloads this large or larger are remembered by ``Inbox.drain``: a byte-identical repeat
#: is the message decoded last, not decoded again
REUSE_FROM = 64 * 1024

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
        #: until when (monotonic) what was put on the key may have been lost here (:meth:`stale`)
        self.stale_until = 0.0
        #: the last large message decoded here (by its bytes) and the message: a repeat of
        #: exactly those bytes (the broker repeats a 688-kB mission to robots that have not
        #: said they have it; each decode was 0.1-0.17 CPU-s of a robot's) is not decoded
        #: again
        self._last: tuple[Any, Any] | None = None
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
        self.stale_until = until + STALE_AFTER_S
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

    def stale(self) -> bool:
        """Whether messages put on the key may have been lost here in a shed (while shed and
        :data:`STALE_AFTER_S` after): a reader that must not miss one fetches what it needs by
        query meanwhile, at its fast pace, instead of waiting for a message to be overdue."""
        return time.monotonic() < self.stale_until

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
        if self._waiting or any(self._queues.values()):
            node.arrived.set()  # the loop naps on it
        dt = time.thread_time() - t0
        node.busy_s += dt
        node.screen_s += dt
        node.busy_by["screen"] += dt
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
            # signed: the message's own bytes (the envelope's differ from one put to the
            # next) and who the envelope says sent what; unsigned: the payload
            same: Any = ((e.head[0], e.head[1], bytes(e.head[4]))
                         if signed is not None and e.head is not None else e.payload)
            last = self._last
            if last is not None and len(e.payload) >= REUSE_FROM and same == last[0]:
                msg = last[1]  # the very message decoded last, come again
                if signed is not None:
                    signed.remember(msg, e.payload)
            else:
                msg = (signed.decode_opened(e.head, e.payload, self.kinds)
                       if signed is not None and e.head is not None
                       else node.codec.decode(e.payload, self.kinds))
                if msg is not None and len(e.payload) >= REUSE_FROM:
                    self._last = (same, msg)
            if msg is not None and self.filtered and node.link_filter.loses(msg):
                continue  # a ``lose`` fault: this one never arrived
            if msg is not None:
                node.traffic.by_kind_in[msg.kind] = node.traffic.by_kind_in.get(msg.kind, 0) + 1
                out.append(msg)
        dt = time.thread_time() - t0
        node.busy_s += dt
        node.busy_by["drain"] += dt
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
