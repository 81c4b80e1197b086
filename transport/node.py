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
from collections import Counter, defaultdict
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import zenoh
from pydantic import BaseModel

from .config import SessionSettings, make_config
from .envelope import SignedCodec, new_nonce
from .faults import LinkFilter
from .identity import Identity
from .inbox import BENIGN_DROPS, Inbox, _Subscribed
from .keys import Keys
from .links import ConnectWatch, open_error
from .messages import MAX_BYTES, Codec

log = logging.getLogger(__name__)

#: payload encodings, so that any Zenoh tool can tell: messages are msgpack (signed or not),
#: the replies that people and scripts read (status, result, schedules) are JSON
MSGPACK = zenoh.Encoding("application/msgpack")
JSON = zenoh.Encoding.APPLICATION_JSON
#: how often a process logs what it dropped since it last said (when it dropped anything)
DROPS_LOG_S = 10.0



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
        dt = time.thread_time() - t0
        self.node.busy_s += dt
        self.node.busy_by["watch"] += dt
        return out



class Node:
    """A Zenoh session for process ``me`` in mission ``mission_id``.

    With an ``identity`` (team file and key) every message it sends is signed and every one
    it takes in is verified (:class:`transport.envelope.SignedCodec`); ``run`` is the
    broker's run id (a robot leaves it None and takes the first mission's)."""

    #: sessions this process opened (one, and it is not forked from: ``agents.forkstart``)
    opened = 0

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
        #: of ``busy_s``, the inboxes' own threads' (screening: ``Inbox._take_samples``); a
        #: process's CPU outside its main and search threads counts it already
        self.screen_s = 0.0
        #: ``busy_s`` by call: publish, drain (decoding), screen, watch, query
        self.busy_by: defaultdict[str, float] = defaultdict(float)
        #: seconds its inboxes were not subscribed, shed in a flood (:meth:`Inbox._shed`)
        self.shed_s = 0.0
        #: set by every inbox that queues a message: a loop with nothing to do waits on it
        self.arrived = threading.Event()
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
            Node.opened += 1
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
        dt = time.thread_time() - t0
        self.busy_s += dt
        self.busy_by["publish"] += dt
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
            dt = time.thread_time() - t0
            self.busy_s += dt
            self.busy_by["query"] += dt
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
            dt = time.thread_time() - t0
            self.busy_s += dt
            self.busy_by["query"] += dt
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

    def __enter__(self) -> Node:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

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
