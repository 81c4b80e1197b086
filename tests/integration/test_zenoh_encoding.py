"""Payloads carry their encoding (issue 11): messages are ``application/msgpack``, the JSON
replies (status, result, schedules) ``application/json``, so any Zenoh tool can tell."""

from __future__ import annotations

import threading

import zenoh
from procutil import free_port, wait_until

from transport.config import SessionSettings
from transport.messages import Codec, ElitesMsg
from transport.node import Node

MID = "enc-1"


def test_published_messages_and_replies_carry_their_encoding() -> None:
    port = free_port()
    a = Node(SessionSettings(listen=[f"tcp/127.0.0.1:{port}"]), "broker", MID)
    b = Node(SessionSettings(listen=["tcp/127.0.0.1:0"], connect=[f"tcp/127.0.0.1:{port}"]),
             "ugv-1", MID)
    try:
        seen: list[str] = []
        lock = threading.Lock()

        def on_sample(sample: zenoh.Sample) -> None:
            with lock:
                seen.append(str(sample.encoding))

        sub = b.session.declare_subscriber(a.keys.elites("mm-1"), on_sample)
        msg = ElitesMsg(sender="mm-1", mission_id=MID, best_score=0.0, elites=[])

        def delivered() -> bool:
            a.publish(a.keys.elites("mm-1"), msg)
            with lock:
                return bool(seen)

        wait_until(delivered, 10.0, "a published message", poll=0.05)
        assert seen[0] == "application/msgpack"
        sub.undeclare()

        a.queryable(a.keys.status, lambda: b'{\n "status": "planning"\n}')
        a.queryable(a.keys.mission, lambda: Codec(MID).encode(msg))

        def encodings(key: str) -> list[str]:
            return [str(r.ok.encoding) for r in b.session.get(key, timeout=1.0)
                    if r.ok is not None]

        assert wait_until(lambda: encodings(a.keys.status), 10.0) == ["application/json"]
        assert wait_until(lambda: encodings(a.keys.mission), 10.0) == ["application/msgpack"]
    finally:
        b.close()
        a.close()
