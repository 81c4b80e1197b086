"""An inbox does not decode a large payload again when exactly its bytes come again (the
broker repeats a 688-kB mission to the robots that have not said they have it: each decode
was 0.1-0.17 CPU-s of a robot's, issue 27); other payloads are decoded as they come."""

from __future__ import annotations

import threading
from collections import defaultdict
from types import SimpleNamespace

import pytest

import transport.inbox as inbox_mod
from transport.faults import LinkFilter
from transport.keys import Keys
from transport.messages import Codec, ControlMsg
from transport.node import Inbox, Traffic

MID = "reuse"


def _box() -> tuple[Inbox, Codec, list[bytes]]:
    codec = Codec(MID)
    decoded: list[bytes] = []
    plain = codec.decode

    def counting(payload: bytes, kinds=None):  # type: ignore[no-untyped-def]
        decoded.append(payload)
        return plain(payload, kinds)

    codec.decode = counting  # type: ignore[method-assign]

    def closed() -> None:  # the inbox's thread ends at once: the samples come by hand
        raise RuntimeError("closed")

    sub = SimpleNamespace(handler=SimpleNamespace(recv=closed))
    node = SimpleNamespace(
        session=SimpleNamespace(declare_subscriber=lambda *a, **k: sub),
        link_filter=LinkFilter("r1"), rx_lock=threading.RLock(), traffic=Traffic(),
        busy_s=0.0, screen_s=0.0, busy_by=defaultdict(float), signed=None, codec=codec,
        report_drops=lambda: None, arrived=threading.Event())
    box = Inbox(node, Keys(MID).control, ("control",), 16)  # type: ignore[arg-type]
    return box, codec, decoded


def _put(box: Inbox, payload: bytes) -> None:
    box._take_samples([SimpleNamespace(payload=SimpleNamespace(to_bytes=lambda: payload),
                                       key_expr=box.key, attachment=None)])


def _control(codec: Codec, seq: int, command: str = "stop") -> bytes:
    return codec.encode(ControlMsg(sender="broker", mission_id=MID, seq=seq, command=command,
                                   reason="test"))


def test_a_byte_identical_repeat_of_a_large_payload_is_not_decoded_again(
        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(inbox_mod, "REUSE_FROM", 0)  # every payload counts as large here
    box, codec, decoded = _box()
    a, b = _control(codec, 1), _control(codec, 2, "done")
    _put(box, a)
    _put(box, a)
    first = box.drain()
    assert [m.command for m in first] == ["stop", "stop"] and len(decoded) == 1
    assert first[0] is first[1]  # the same message
    _put(box, a)
    _put(box, b)  # other bytes: decoded (and remembered in turn)
    _put(box, a)
    got = box.drain()
    assert [m.command for m in got] == ["stop", "done", "stop"]
    assert len(decoded) == 3  # b, then a again after b


def test_small_payloads_are_decoded_every_time() -> None:
    box, codec, decoded = _box()
    a = _control(codec, 1)
    assert len(a) < inbox_mod.REUSE_FROM
    for _ in range(3):
        _put(box, a)
    assert len(box.drain()) == 3 and len(decoded) == 3


def test_signed_the_same_message_in_a_new_envelope_is_not_decoded_again(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """Signed, each put is a new envelope around the same message bytes: the repeat is the
    message decoded last (its newest signed bytes kept for ``payload_of``)."""
    from transport.envelope import SignedCodec, new_run_id
    from transport.identity import Identity, make_team, new_private_key

    monkeypatch.setattr(inbox_mod, "REUSE_FROM", 0)
    keys = {m: new_private_key() for m in ("broker", "ugv-1")}
    team = make_team(keys["broker"].public_key(), {"ugv-1": keys["ugv-1"].public_key()},
                     mission_id=MID)
    run = new_run_id()
    me = SignedCodec(Identity("ugv-1", keys["ugv-1"], team), MID, run)
    broker = SignedCodec(Identity("broker", keys["broker"], team), MID, run)
    box, _, _ = _box()
    box.node.signed = me  # type: ignore[attr-defined]
    box.node.codec = me  # type: ignore[attr-defined]
    decoded: list[bytes] = []
    plain = me.decode_opened

    def counting(opened, payload, kinds=None):  # type: ignore[no-untyped-def]
        decoded.append(payload)
        return plain(opened, payload, kinds)

    me.decode_opened = counting  # type: ignore[method-assign]
    msg = ControlMsg(sender="broker", mission_id=MID, seq=1, command="stop", reason="test")
    first, second = (broker.encode_on(msg, box.key) for _ in range(2))
    assert first != second  # two envelopes
    _put(box, first)
    _put(box, second)
    got = box.drain()
    assert [m.command for m in got] == ["stop", "stop"] and len(decoded) == 1
    assert me.payload_of(got[1]) == second
