"""transport/: keys, message schemas and codec, session config, faults, and a loopback node pair."""

from __future__ import annotations

import json

import msgpack
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from procutil import free_port, wait_until

from transport.config import LEASE_MS, SessionSettings, check_endpoint, make_config
from transport.errors import TransportError
from transport.faults import FaultPlan, LinkFilter, Partition, parse_faults
from transport.keys import Keys, check_chunk
from transport.messages import (
    MAX_BYTES,
    AckMsg,
    Codec,
    ControlMsg,
    Elite,
    ElitesMsg,
    EntryMsg,
    FinalMsg,
    MissionMsg,
    ProgressMsg,
    ProposalMsg,
    mission_digest,
)

MID = "greenhouse-4"


# --------------------------------------------------------------------------- keys


def test_keys_follow_the_contract() -> None:
    k = Keys(MID)
    assert k.robot("ugv-1") == "mrplan/greenhouse-4/robots/ugv-1"
    assert k.robots == "mrplan/greenhouse-4/robots/*"
    assert k.result == "mrplan/greenhouse-4/result"
    own = [k.broker, k.mission, k.status, k.control, k.proposal, k.elites("mm-1"),
           k.progress("mm-1"), k.final("mm-1"), k.ack("mm-1"), k.schedule("mm-1"),
           k.elites(), k.progress()]
    assert all(x.startswith("mrplan/greenhouse-4/") for x in own)
    assert len(set(own)) == len(own)
    assert k.owns(k.elites("arm-1")) and not Keys("greenhouse-5").owns(k.elites("arm-1"))
    assert k.last_chunk(k.robot("arm-1")) == "arm-1"


@pytest.mark.parametrize("bad", ["", "a/b", "a*", "x$", "q?", "h#", "@hidden", "a b"])
def test_bad_key_chunks_are_refused(bad: str) -> None:
    with pytest.raises(ValueError):
        check_chunk(bad)
    with pytest.raises(ValueError):
        Keys(bad)
    with pytest.raises(ValueError):
        Keys(MID).robot(bad)


# --------------------------------------------------------------------------- messages


def _samples() -> list:
    base = {"sender": "ugv-1", "mission_id": MID, "seq": 3}
    return [
        MissionMsg(sender="broker", mission_id=MID, mission={"name": "x", "robots": []},
                   digest="abc", robots=["ugv-1"], seed=1, mu=10, k=5,
                   alternatives=[["a", "b"]], time_limit=5.0, faults="drop:0.1"),
        ElitesMsg(**base, best_score=1.5,
                  elites=[Elite(routes=[[0, 2], [1]], makespan=10.0, cost=2.0)],
                  weights={"diversification": {"swap": 0.5, "shift": 0.5},
                           "intensification": {"swap": 1.0, "shift": 0.0}}),
        ProgressMsg(**base, phase="searching", best_makespan=10.0, best_cost=2.0, iterations=7),
        ControlMsg(sender="broker", mission_id=MID, command="stop", robots=["ugv-1"]),
        FinalMsg(**base, archive=[Elite(routes=[[0]], makespan=1.0, cost=1.0)],
                 stats={"evaluations": 10}),
        ProposalMsg(sender="broker", mission_id=MID, digest="abc", routes=[[0], []],
                    makespan=1.0, cost=2.0,
                    schedules={"ugv-1": [EntryMsg(action="a", start_s=0.0, finish_s=1.0)]}),
        AckMsg(**base, proposal_seq=4, ok=True, reason="fine"),
    ]


@pytest.mark.parametrize("msg", _samples(), ids=lambda m: m.kind)
def test_every_message_round_trips(msg) -> None:  # type: ignore[no-untyped-def]
    codec = Codec(MID)
    data = codec.encode(msg)
    assert isinstance(data, bytes)
    back = codec.decode(data)
    assert back == msg
    assert back.v == 1 and back.sender and back.mission_id == MID
    assert codec.stats.ok == 1 and codec.stats.total_dropped == 0


def test_size_limit_is_checked_before_decoding() -> None:
    codec = Codec(MID, max_bytes=1000)
    big = ElitesMsg(sender="a", mission_id=MID, best_score=0.0,
                    elites=[Elite(routes=[list(range(500))], makespan=1, cost=1)])
    with pytest.raises(ValueError, match="limit"):
        codec.encode(big)
    payload = Codec(MID).encode(big)
    assert len(payload) > 1000
    assert codec.decode(payload) is None
    assert codec.stats.dropped["too_large"] == 1
    assert MAX_BYTES == 4 * 1024 * 1024


def test_bad_payloads_are_counted_not_raised() -> None:
    codec = Codec(MID)
    good = msgpack.packb(_samples()[2].model_dump())
    cases = {
        "garbage": [b"", b"\xc1\xc1\xc1", b"\x92\x01", msgpack.packb([1, 2, 3]), b"\xff" * 50],
        "version": [msgpack.packb({**msgpack.unpackb(good), "v": 2}),
                    msgpack.packb({"kind": "progress"})],
        "schema": [msgpack.packb({**msgpack.unpackb(good), "iterations": "many"}),
                   msgpack.packb({"v": 1, "kind": "nonsense", "sender": "x", "mission_id": MID}),
                   msgpack.packb({"v": 1, "kind": "elites", "sender": "x", "mission_id": MID})],
    }
    for why, payloads in cases.items():
        for p in payloads:
            assert codec.decode(p) is None, (why, p)
        assert codec.stats.dropped[why] == len(payloads), why
    assert codec.decode(good) is not None


def test_unexpected_kinds_are_dropped() -> None:
    codec = Codec(MID)
    data = codec.encode(_samples()[2])
    assert codec.decode(data, ("elites",)) is None
    assert codec.stats.dropped["unexpected_kind"] == 1
    assert codec.decode(data, ("progress",)) is not None


def test_other_missions_messages_are_dropped_and_counted() -> None:
    other = ProgressMsg(sender="ugv-1", mission_id="greenhouse-5", phase="searching")
    codec = Codec(MID)
    assert codec.decode(Codec("greenhouse-5").encode(other)) is None
    assert codec.stats.dropped["other_mission"] == 1
    assert Codec(None).decode(Codec("greenhouse-5").encode(other)) is not None


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=600))
def test_random_bytes_never_raise(data: bytes) -> None:
    codec = Codec(MID)
    codec.decode(data)
    assert codec.stats.ok + codec.stats.total_dropped == 1


def test_mission_digest_depends_on_content_and_override() -> None:
    a = mission_digest({"name": "x", "n": 1}, None)
    assert a == mission_digest({"n": 1, "name": "x"}, None)
    assert a != mission_digest({"name": "x", "n": 2}, None)
    assert a != mission_digest({"name": "x", "n": 1}, {"makespan": 1.0})


# --------------------------------------------------------------------------- config


def test_config_is_peer_with_explicit_endpoints_and_no_multicast() -> None:
    from transport.config import config_summary

    s = SessionSettings(listen=["tcp/127.0.0.1:7001"], connect=["tcp/127.0.0.1:7002"])
    got = config_summary(make_config(s))
    assert got["mode"] == "peer"
    assert got["scouting/multicast/enabled"] is False
    assert got["listen/endpoints"] == ["tcp/127.0.0.1:7001"]
    assert got["connect/endpoints"] == ["tcp/127.0.0.1:7002"]
    assert got["transport/link/tx/lease"] == LEASE_MS == 1000
    assert got["transport/link/tx/keep_alive"] == 4
    assert got["scouting/gossip/autoconnect_strategy"] == {
        "peer": {"to_router": "always", "to_peer": "greater-zid"}}


def test_config_file_is_the_base(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from transport.config import config_summary

    f = tmp_path / "zenoh.json5"
    f.write_text(json.dumps({
        "mode": "peer",
        "listen": {"endpoints": ["tcp/127.0.0.1:7100"]},
        "connect": {"endpoints": ["tcp/127.0.0.1:7200"]},
        "scouting": {"multicast": {"enabled": False}},
        "transport": {"link": {"tx": {"lease": 3000}}},
    }))
    got = config_summary(make_config(SessionSettings(config_file=str(f))))
    assert got["listen/endpoints"] == ["tcp/127.0.0.1:7100"]
    assert got["connect/endpoints"] == ["tcp/127.0.0.1:7200"]
    assert got["transport/link/tx/lease"] == 3000  # the file's own lease is kept
    got = config_summary(make_config(SessionSettings(config_file=str(f),
                                                     connect=["tcp/10.0.0.1:7447"])))
    assert got["connect/endpoints"] == ["tcp/10.0.0.1:7447"]  # explicit endpoints win
    with pytest.raises(FileNotFoundError):
        make_config(SessionSettings(config_file=str(tmp_path / "missing.json5")))


@pytest.mark.parametrize("bad", ["127.0.0.1:7447", "tcp/", "foo/127.0.0.1:1", ""])
def test_bad_endpoints_are_refused(bad: str) -> None:
    with pytest.raises(ValueError):
        check_endpoint(bad)


# --------------------------------------------------------------------------- faults


def test_fault_grammar() -> None:
    plan = parse_faults("kill:mm-1@5,stop:ugv-1@2-4.5,drop:0.1,delay:0.5,"
                        "partition:ugv-1+mm-1|arm-1@1-3,corrupt:0.01",
                        ["ugv-1", "mm-1", "arm-1"])
    assert plan.kills[0].robot == "mm-1" and plan.kills[0].at == 5
    assert (plan.stops[0].start, plan.stops[0].end) == (2, 4.5)
    assert plan.drop == 0.1 and plan.delay == 0.5 and plan.corrupt == 0.01
    assert plan.partitions[0].separates("ugv-1", "arm-1")
    assert not plan.partitions[0].separates("ugv-1", "mm-1")
    assert plan.has_link_faults and plan
    assert not parse_faults(None) and not parse_faults("")


@pytest.mark.parametrize("spec, words", [
    ("explode:mm-1", "unknown fault kind"),
    ("kill:mm-1", "kill:ROBOT@T"),
    ("kill:mm-1@soon", "not a number"),
    ("drop:1.5", "[0, 1]"),
    ("delay:-1", ">= 0"),
    ("stop:mm-1@5-2", "ends before it starts"),
    ("partition:mm-1@1-2", "two or more"),
    ("kill:robot-9@1", "not a robot of the mission"),
    ("drop:0.1,,delay:1", "empty item"),
])
def test_bad_fault_specs_name_the_problem(spec: str, words: str) -> None:
    with pytest.raises(TransportError) as exc:
        parse_faults(spec, ["ugv-1", "mm-1", "arm-1"])
    assert words in str(exc.value)


def test_bad_fault_specs_name_every_problem() -> None:
    with pytest.raises(TransportError) as exc:
        parse_faults("drop:2,kill:x@1,bogus:1", ["a"])
    assert len(exc.value.issues) == 3


class FakeClock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def test_link_filter_passes_through_by_default() -> None:
    f = LinkFilter("me")
    assert f.process("peer", b"x", key="k") == [("peer", b"x", "k")]
    f.start()
    assert f.process("peer", b"x") == [("peer", b"x", "")]


def test_link_filter_drop_is_seeded_and_about_right() -> None:
    def run(seed: int) -> list[int]:
        f = LinkFilter("me", FaultPlan(drop=0.3), seed=seed)
        f.start()
        return [len(f.process("peer", b"x")) for _ in range(2000)]

    a = run(7)
    assert a == run(7)
    assert 0.25 < 1 - sum(a) / len(a) < 0.35


def test_link_filter_delay_partition_corrupt() -> None:
    clock = FakeClock()
    f = LinkFilter("a", FaultPlan(delay=1.0), clock=clock)
    assert f.process("b", b"early") == [("b", b"early", "")]  # before planning: untouched
    f.start()
    assert f.process("b", b"m1") == []
    clock.t = 0.5
    assert f.due() == []
    assert f.process("b", b"c1", channel="control", key="control/b") == []
    clock.t = 1.0
    assert f.due() == [("b", b"m1", "")]  # each channel gets its own back
    assert f.due("control") == []
    clock.t = 1.5
    assert f.due("control") == [("b", b"c1", "control/b")]  # with the key it came on

    clock = FakeClock()
    part = Partition((frozenset({"a"}), frozenset({"b"})), 1.0, 2.0)
    f = LinkFilter("a", FaultPlan(partitions=[part]), clock=clock)
    f.start()
    assert f.process("b", b"x") == [("b", b"x", "")]
    clock.t = 1.5
    assert f.process("b", b"x") == [] and f.process("c", b"y") == [("c", b"y", "")]
    clock.t = 2.0
    assert f.process("b", b"x") == [("b", b"x", "")]

    f = LinkFilter("a", FaultPlan(corrupt=1.0), seed=1)
    f.start()
    payload = Codec(MID).encode(_samples()[2])
    [(_, garbled, _)] = f.process("b", payload)
    assert garbled != payload and len(garbled) == len(payload)
    Codec(MID).decode(garbled)  # whatever it decodes to, it does not raise


# --------------------------------------------------------------------------- nodes on loopback


@pytest.fixture
def pair():  # type: ignore[no-untyped-def]
    from transport.node import Node

    port = free_port()
    a = Node(SessionSettings(listen=[f"tcp/127.0.0.1:{port}"]), "broker", MID)
    b = Node(SessionSettings(listen=["tcp/127.0.0.1:0"], connect=[f"tcp/127.0.0.1:{port}"]),
             "ugv-1", MID)
    yield a, b
    b.close()
    a.close()


def _until(fn, timeout: float = 10.0):  # type: ignore[no-untyped-def]
    return wait_until(fn, timeout, poll=0.01)


def test_nodes_exchange_messages_and_drop_strangers(pair) -> None:  # type: ignore[no-untyped-def]
    a, b = pair
    k = a.keys
    box = b.inbox(k.elites("*"), ("elites",), size=64)
    watch = a.watch(k.robots)
    b.token(k.robot("ugv-1"))
    assert _until(watch.drain) == [(k.robot("ugv-1"), True)]
    msg = _samples()[1]
    got: list = []

    def deliver() -> list:
        # the subscription may take a moment to reach the publisher: publish until it does
        a.publish(k.elites("mm-1"), msg)
        got.extend(box.drain())
        return got

    _until(deliver)
    assert got[0] == msg
    assert a.traffic.msgs_out >= 1 and b.traffic.msgs_in >= 1 and b.traffic.bytes_in > 0
    # another mission's message on this mission's key, garbage, and a too large payload
    import zenoh

    block = zenoh.CongestionControl.BLOCK
    before = dict(b.codec.stats.dropped)
    a.session.put(k.elites("mm-1"), Codec("greenhouse-5").encode(
        ElitesMsg(sender="mm-1", mission_id="greenhouse-5", best_score=0.0, elites=[])),
        congestion_control=block)
    a.session.put(k.elites("mm-1"), b"\x00garbage\xff", congestion_control=block)
    a.session.put(k.elites("mm-1"), b"\x00" * (MAX_BYTES + 1), congestion_control=block)
    got2: list = []

    def counted() -> bool:
        got2.extend(box.drain())
        d = b.codec.stats.dropped
        return all(d[w] > before.get(w, 0) for w in ("other_mission", "garbage", "too_large"))

    _until(counted)
    assert all(m == msg for m in got2)  # none of them came through (only late repeats)
    d = b.codec.stats.dropped
    assert d["other_mission"] == before.get("other_mission", 0) + 1
    assert d["garbage"] == before.get("garbage", 0) + 1
    assert d["too_large"] == before.get("too_large", 0) + 1
    # liveliness: dropping the token is seen
    b.drop_token(k.robot("ugv-1"))
    assert _until(watch.drain) == [(k.robot("ugv-1"), False)]


def test_queryable_replies_on_its_key(pair) -> None:  # type: ignore[no-untyped-def]
    a, b = pair
    a.queryable(a.keys.result, lambda: b'{"status": "waiting"}')
    replies = _until(lambda: b.get(b.keys.result, timeout=2.0))
    assert replies == [(a.keys.result, b'{"status": "waiting"}')]
    wild = _until(lambda: b.get("mrplan/greenhouse-4/*", timeout=2.0))
    assert (a.keys.result, b'{"status": "waiting"}') in wild
    assert b.get("mrplan/nobody/result", timeout=0.5) == []


def test_session_settings_name_every_problem(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from transport.config import session_settings

    s = session_settings(["tcp/127.0.0.1:0"], ["tcp/127.0.0.1:7447"], None, "client")
    assert s.mode == "client" and s.listen == [] and s.connect == ["tcp/127.0.0.1:7447"]
    s = session_settings(default_listen=["tcp/127.0.0.1:0"])
    assert s.mode == "peer" and s.listen == ["tcp/127.0.0.1:0"] and s.connect == []
    with pytest.raises(TransportError) as exc:
        session_settings(["nowhere"], ["127.0.0.1:1"], str(tmp_path / "none.json5"))
    text = str(exc.value)
    assert len(exc.value.issues) == 3
    assert "--listen" in text and "--connect" in text and "--zenoh-config" in text
