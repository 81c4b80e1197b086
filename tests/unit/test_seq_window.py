"""The sequence window and the verification budget (transport.envelope, issue 22 items 2, 4).

One message numbered 2^63-1 used to make every later message of its sender an
``old_sequence``; now a number ahead of the receiver's clock by more than SEQ_AHEAD_S is
refused and the sender is still heard. A restarted sender numbers from its clock again and
is taken at once; a replay to a receiver that holds no number of its sender is refused by
its age. The cheap checks drop before any signature is verified, and the budget caps how
many are verified a second per sender.
"""

from __future__ import annotations

import msgpack
import pytest

import transport.envelope as envelope
from transport.envelope import MAGIC, Budget, SignedCodec, clock_seq, new_run_id
from transport.identity import Identity, make_team, new_private_key
from transport.messages import Codec, ControlMsg, EventMsg

MID = "m-1"
ROBOTS = ("ugv-1", "mm-1")


@pytest.fixture(scope="module")
def keys() -> dict[str, object]:
    return {m: new_private_key() for m in ("broker", *ROBOTS, "rogue")}


@pytest.fixture()
def team(keys):  # type: ignore[no-untyped-def]
    return make_team(keys["broker"].public_key(), {r: keys[r].public_key() for r in ROBOTS},
                     mission_id=MID)


def codec(team, keys, me: str, run: str, key_of: str | None = None) -> SignedCodec:  # type: ignore[no-untyped-def]
    return SignedCodec(Identity(me, keys[key_of or me], team), MID, run)


def event(sender: str = "ugv-1", action: str = "a") -> EventMsg:
    return EventMsg(sender=sender, mission_id=MID, event="started", action=action,
                    mission_t=1.0)


def at_seq(c: SignedCodec, msg: object, seq: int) -> bytes:
    """``msg`` signed by ``c`` with the sequence number ``seq``."""
    body = Codec.encode(c, msg)  # type: ignore[arg-type]
    header = msgpack.packb([msg.kind, c.identity.id, c.run or "", seq, body],  # type: ignore[attr-defined]
                           use_bin_type=True)
    return MAGIC + header + c.identity.sign(MAGIC + header)


def test_max_sequence_is_refused_and_the_sender_still_heard(team, keys) -> None:  # type: ignore[no-untyped-def]
    run = new_run_id()
    ugv, broker = codec(team, keys, "ugv-1", run), codec(team, keys, "broker", run)
    assert broker.decode(ugv.encode(event(action="a")), ("event",)) is not None
    assert broker.decode(at_seq(ugv, event(action="x"), 2**63 - 1), ("event",)) is None
    assert broker.stats.dropped["future_sequence"] == 1
    # not adopted: ugv-1's next messages are taken
    assert broker.decode(ugv.encode(event(action="b")), ("event",)).action == "b"
    assert broker.stats.dropped["old_sequence"] == 0
    # the edge of the window: SEQ_AHEAD_S ahead is the limit
    ahead = clock_seq() + int(envelope.SEQ_AHEAD_S * 1e6)
    assert broker.decode(at_seq(ugv, event(action="c"), ahead + 2_000_000), ("event",)) is None
    assert broker.stats.dropped["future_sequence"] == 2
    # and inside it a number ahead (a sender whose clock runs a little fast) is taken
    other = codec(team, keys, "broker", run)
    inside = at_seq(ugv, event(action="e"), ahead - 2_000_000)
    assert other.decode(inside, ("event",)).action == "e"
    assert other.stats.dropped["future_sequence"] == 0


def test_a_restarted_sender_is_taken_and_old_numbers_refused(team, keys) -> None:  # type: ignore[no-untyped-def]
    run = new_run_id()
    broker = codec(team, keys, "broker", run)
    first = codec(team, keys, "ugv-1", run)
    captured = first.encode(event(action="a"))
    assert broker.decode(captured, ("event",)) is not None
    assert broker.decode(first.encode(event(action="b")), ("event",)) is not None
    # a restart: a new codec, no counter of the old one; it numbers from its clock
    again = codec(team, keys, "ugv-1", run)
    assert broker.decode(again.encode(event(action="c")), ("event",)).action == "c"
    assert broker.decode(captured, ("event",)) is None  # the old self's, replayed
    assert broker.stats.dropped["old_sequence"] == 1
    # a receiver that restarted holds no number: a replay older than SEQ_BEHIND_S is refused
    fresh = codec(team, keys, "broker", run)
    old = clock_seq() - int(envelope.SEQ_BEHIND_S * 1e6) - 1_000_000
    assert fresh.decode(at_seq(first, event(action="d"), old), ("event",)) is None
    assert fresh.stats.dropped["old_sequence"] == 1
    # replies to queries are not pushed messages: no window
    assert fresh.decode(at_seq(first, event(action="d"), old), ("event",),
                        fresh=False) is not None


def test_cheap_checks_come_before_verification(team, keys, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    run = new_run_id()
    broker = codec(team, keys, "broker", run)
    verified: list[bytes] = []
    real = envelope.verify

    def counting(key, sig, data):  # type: ignore[no-untyped-def]
        verified.append(sig)
        return real(key, sig, data)

    monkeypatch.setattr(envelope, "verify", counting)
    ugv, mm = codec(team, keys, "ugv-1", run), codec(team, keys, "mm-1", run)
    stranger = SignedCodec(Identity("arm-9", keys["rogue"], team), MID, run)
    drops = {
        "unsigned": Codec(MID).encode(event()),
        "unknown_sender": stranger.encode(event("arm-9")),
        # a kind only the broker may send, from a robot
        "wrong_role": ugv.encode(ControlMsg(sender="ugv-1", mission_id=MID, command="done")),
        "other_run": codec(team, keys, "ugv-1", new_run_id()).encode(event()),
        "future_sequence": at_seq(ugv, event(), 2**63 - 1),
    }
    for why, payload in drops.items():
        kinds = ("event",) if why != "wrong_role" else ("event", "control")
        assert broker.open(payload, kinds, key_owner="ugv-1") is None, why
    assert broker.stats.dropped["unexpected_kind"] == 0
    # a robot's message on another robot's key
    assert broker.open(mm.encode(event("mm-1")), ("event",), key_owner="ugv-1") is None
    assert broker.stats.dropped["wrong_key"] == 1
    for why in drops:
        assert broker.stats.dropped[why] >= 1, (why, broker.stats.dropped)
    assert verified == [], "a signature was verified for a message the cheap checks drop"
    assert broker.open(ugv.encode(event()), ("event",), key_owner="ugv-1") is not None
    assert len(verified) == 1


def test_the_budget_caps_verifications_per_sender(team, keys) -> None:  # type: ignore[no-untyped-def]
    b = Budget(rate=10.0, burst=5.0)
    assert [b.take("ugv-1", now=0.0) for _ in range(7)] == [True] * 5 + [False] * 2
    assert b.take("mm-1", now=0.0)  # another sender's budget is its own
    assert not b.take("ugv-1", now=0.05)  # half a token back
    assert b.take("ugv-1", now=0.1)  # one back after 1/rate
    assert sum(b.take("ugv-1", now=10.0) for _ in range(50)) == 5  # never above the burst
    with pytest.raises(ValueError, match="rate > 0"):
        Budget(rate=0.0)
    # in the codec: forgeries claiming ugv-1 beyond its budget are dropped unverified
    run = new_run_id()
    broker = codec(team, keys, "broker", run)
    broker.budget = Budget(rate=1.0, burst=3.0)
    forger = codec(team, keys, "ugv-1", run, key_of="rogue")
    for _ in range(10):
        assert broker.open(forger.encode(event()), ("event",), budget=True) is None
    assert broker.stats.dropped["bad_signature"] == 3
    assert broker.stats.dropped["over_budget"] == 7
    # mm-1 is not held back by the flood that claims ugv-1
    mm = codec(team, keys, "mm-1", run)
    assert broker.open(mm.encode(event("mm-1")), ("event",), budget=True) is not None


def test_a_chained_sender_is_heard_through_a_flood_in_its_name(team, keys) -> None:  # type: ignore[no-untyped-def]
    """Pushed messages carry a chain per key: the next one's token is committed to in the
    one before, so a receiver takes its sender's next message without its budget, while
    forgeries in the sender's name (a made-up key) spend the budget and are dropped."""
    run = new_run_id()
    key = "mrplan/m-1/events/ugv-1"
    broker = codec(team, keys, "broker", run)
    broker.budget = Budget(rate=1.0, burst=2.0)
    ugv = codec(team, keys, "ugv-1", run)
    forger = codec(team, keys, "ugv-1", run, key_of="rogue")

    def take(payload: bytes) -> bool:
        return broker.open(payload, ("event",), budget=True, chain=key) is not None

    assert take(ugv.encode_on(event(action="a0"), key))  # the first: on the budget
    heard = 0
    for i in range(1, 21):
        for _ in range(5):  # the flood spends the budget before each of ugv-1's messages
            assert not take(forger.encode_on(event(action="f"), key))
        heard += take(ugv.encode_on(event(action=f"a{i}"), key))
    assert heard == 20
    assert broker.stats.dropped["over_budget"] >= 95
    # a forger replaying the token it saw: the commitment has moved on, so it is on the
    # budget (spent): dropped unverified
    seen = ugv.encode_on(event(action="b"), key)
    assert take(seen)
    assert not take(seen)  # the same again: old_sequence
    # a message that missed its chain (one lost) goes on the budget, then chains again
    ugv.encode_on(event(action="lost"), key)
    broker.budget = Budget(rate=1.0, burst=1.0)
    assert take(ugv.encode_on(event(action="c"), key))  # the budget's one
    for _ in range(3):
        assert not take(forger.encode_on(event(action="f"), key))
    assert take(ugv.encode_on(event(action="d"), key))  # chained again: no budget needed
    # an envelope without a chain (5 fields) is still one
    assert broker.decode(ugv.encode(event(action="e")), ("event",)) is not None


def test_a_forger_holding_an_expected_token_is_verified_once(team, keys, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    """A token the receiver still expects (the message that carried it lost on the way
    here, seen elsewhere) lets a forgery skip the budget once: the failed verification
    drops the link's commitment, so the next forgeries spend the budget (empty here)."""
    run = new_run_id()
    key = "mrplan/m-1/events/ugv-1"
    broker = codec(team, keys, "broker", run)
    ugv = codec(team, keys, "ugv-1", run)
    rogue = codec(team, keys, "ugv-1", run, key_of="rogue")
    assert broker.open(ugv.encode_on(event(action="a"), key), ("event",), budget=True,
                       chain=key) is not None
    lost = ugv.encode_on(event(action="lost"), key)  # never reaches the broker
    tok = msgpack.unpackb(lost[len(MAGIC):-envelope.SIG_BYTES])[5]
    broker.budget = Budget(rate=1e-6, burst=1.0)
    assert broker.budget.take("ugv-1")  # the budget spent
    verified: list[bytes] = []
    real = envelope.verify

    def counting(key_, sig, data):  # type: ignore[no-untyped-def]
        verified.append(sig)
        return real(key_, sig, data)

    monkeypatch.setattr(envelope, "verify", counting)
    body = Codec.encode(rogue, event(action="f"))
    for _ in range(20):
        header = msgpack.packb(["event", "ugv-1", run, rogue.next_seq(), body, tok,
                                envelope.commitment(b"x" * envelope.CHAIN_BYTES)],
                               use_bin_type=True)
        forged = MAGIC + header + rogue.identity.sign(MAGIC + header)
        assert broker.open(forged, ("event",), budget=True, chain=key) is None
    assert len(verified) == 1
    assert broker.stats.dropped["bad_signature"] == 1
    assert broker.stats.dropped["over_budget"] == 19


def test_a_delayed_message_is_screened_by_the_key_it_came_on(team, keys) -> None:  # type: ignore[no-untyped-def]
    """``delay:`` holds messages and releases them with a later sample (maybe another
    sender's) or at a drain: each is screened by its own key (ugv-1's event released with
    mm-1's is no ``wrong_key``), and one released at a drain keeps its chain (no budget)."""
    import threading
    from collections import defaultdict
    from types import SimpleNamespace

    from transport.faults import FaultPlan, LinkFilter
    from transport.keys import Keys
    from transport.node import Inbox, Traffic

    run = new_run_id()
    clock = [0.0]
    lf = LinkFilter("broker", FaultPlan(delay=1.0), clock=lambda: clock[0])
    lf.start()
    broker = codec(team, keys, "broker", run)

    def closed() -> None:  # the inbox's thread ends at once: the samples come by hand
        raise RuntimeError("closed")

    sub = SimpleNamespace(handler=SimpleNamespace(recv=closed))
    node = SimpleNamespace(
        session=SimpleNamespace(declare_subscriber=lambda *a, **k: sub), link_filter=lf,
        rx_lock=threading.RLock(), traffic=Traffic(), busy_s=0.0, screen_s=0.0,
        busy_by=defaultdict(float), signed=broker, codec=broker, report_drops=lambda: None, arrived=threading.Event())
    box = Inbox(node, Keys(MID).events("*"), ("event",), 16)  # type: ignore[arg-type]
    ugv, mm = codec(team, keys, "ugv-1", run), codec(team, keys, "mm-1", run)

    def sample(c: SignedCodec, action: str) -> None:
        key = Keys(MID).events(c.identity.id)
        box._take_samples([SimpleNamespace(
            payload=SimpleNamespace(to_bytes=lambda: c.encode_on(event(c.identity.id, action),
                                                                 key)),
            key_expr=key, attachment=None)])

    sample(ugv, "u1")
    sample(mm, "m1")
    clock[0] = 1.5
    sample(mm, "m2")  # releases u1 and m1, holds m2
    assert broker.stats.dropped["wrong_key"] == 0
    broker.budget = Budget(rate=1e-6, burst=1.0)
    assert broker.budget.take("mm-1")  # mm-1's budget spent: m2 must come on its chain
    clock[0] = 3.0
    assert [m.action for m in box.drain()] == ["u1", "m1", "m2"]
    assert broker.stats.dropped["over_budget"] == 0
