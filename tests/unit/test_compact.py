"""Packed routes on the wire (transport.compact): what is sent comes back the same, small
messages stay plain, and a packed stream that lies about itself is dropped, never raised."""

from __future__ import annotations

import zlib

import msgpack
import numpy as np
import pytest

from transport import compact
from transport.messages import Codec, Elite, ElitesMsg, FinalMsg


def _plans(n_plans: int, n_actions: int, n_robots: int, seed: int = 0) -> list[list[list[int]]]:
    """Plans like a search's: the actions mostly in order, some swapped, cut among robots."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n_plans):
        perm = np.arange(n_actions)
        for i, j in rng.integers(0, n_actions, size=(n_actions // 20, 2)):
            perm[i], perm[j] = perm[j], perm[i]
        cuts = np.sort(rng.choice(np.arange(1, n_actions), n_robots - 1, replace=False))
        out.append([part.tolist() for part in np.split(perm, cuts)])
    return out


def _elites(plans: list[list[list[int]]]) -> ElitesMsg:
    return ElitesMsg(sender="r", mission_id="m", best_score=0.5,
                     weights={"diversification": {"swap": 0.5}, "intensification": {"swap": 0.5}},
                     elites=[Elite(routes=p, makespan=10.0 + i, cost=1.0)
                             for i, p in enumerate(plans)])


@pytest.mark.parametrize(("n_plans", "n_actions"), [(3, 3533), (1, 70_000)])
def test_large_plans_travel_packed_and_come_back_the_same(n_plans: int, n_actions: int) -> None:
    plans = _plans(n_plans, n_actions, 32)
    codec = Codec("m")
    data = codec.encode(_elites(plans))
    raw = msgpack.unpackb(data, raw=False)
    assert compact.FIELD in raw and all("routes" not in e for e in raw["elites"])
    plain = msgpack.packb(_elites(plans).model_dump(mode="python"), use_bin_type=True)
    assert len(data) < 0.8 * len(plain)
    back = codec.decode(data, ("elites",))
    assert back is not None and [e.routes for e in back.elites] == plans
    assert [e.makespan for e in back.elites] == [10.0 + i for i in range(n_plans)]


def test_an_archive_is_packed_too_and_small_messages_stay_plain() -> None:
    codec = Codec("m")
    big = FinalMsg(sender="r", mission_id="m", archive=[Elite(routes=p, makespan=1.0, cost=2.0)
                                                        for p in _plans(5, 3000, 8)])
    assert codec.decode(codec.encode(big), ("final",)) == big
    small = _elites(_plans(3, 60, 3))
    raw = msgpack.unpackb(codec.encode(small), raw=False)
    assert compact.FIELD not in raw and raw["elites"][0]["routes"] == small.elites[0].routes


def _packed_raw(n_actions: int = 3533, n_plans: int = 3) -> dict:
    codec = Codec("m")
    return msgpack.unpackb(codec.encode(_elites(_plans(n_plans, n_actions, 4))), raw=False)


def _decode(raw: dict) -> tuple[object, Codec]:
    codec = Codec("m")
    return codec.decode(msgpack.packb(raw, use_bin_type=True), ("elites",)), codec


def test_a_zip_bomb_is_refused_without_inflating_it() -> None:
    raw = _packed_raw()
    raw[compact.FIELD] = zlib.compress(b"\x02" + b"\x00" * (64 * 1024 * 1024), 9)
    assert len(raw[compact.FIELD]) < 128 * 1024
    msg, codec = _decode(raw)
    assert msg is None and codec.stats.dropped["schema"] == 1


@pytest.mark.parametrize("spoil", ["plans", "bytes", "garbage", "type", "routes", "tail"])
def test_a_stream_that_does_not_match_its_message_is_dropped(spoil: str) -> None:
    raw = _packed_raw()
    blob = zlib.decompress(raw[compact.FIELD])
    if spoil == "plans":
        raw["elites"] = raw["elites"][:2]  # three plans packed for two
    elif spoil == "bytes":
        raw[compact.FIELD] = zlib.compress(blob[:-2])
    elif spoil == "garbage":
        raw[compact.FIELD] = b"not zlib at all"
    elif spoil == "type":
        raw[compact.FIELD] = "a string"
    elif spoil == "routes":
        raw["elites"][0]["routes"] = [[1, 2]]
    else:
        raw[compact.FIELD] = raw[compact.FIELD] + b"x"
    msg, codec = _decode(raw)
    assert msg is None and codec.stats.dropped["schema"] == 1


def test_packed_indices_are_checked_by_the_schema_as_plain_ones() -> None:
    raw = _packed_raw(70_000, 1)
    blob = bytearray(zlib.decompress(raw[compact.FIELD]))
    assert blob[0] == 4
    blob[-4:] = (10**6).to_bytes(4, "little")  # an action index beyond MAX_ACTIONS
    raw[compact.FIELD] = zlib.compress(bytes(blob))
    msg, codec = _decode(raw)
    assert msg is None and codec.stats.dropped["schema"] == 1


def test_mutated_packed_messages_never_raise() -> None:
    data = bytearray(Codec("m").encode(_elites(_plans(3, 3533, 4))))
    rng = np.random.default_rng(1)
    codec = Codec("m")
    for _ in range(300):
        bad = bytearray(data)
        for i in rng.integers(0, len(bad), size=4):
            bad[int(i)] ^= 1 << int(rng.integers(8))
        codec.decode(bytes(bad), ("elites",))  # None or a message, never an exception


def test_a_large_mission_travels_packed_and_a_garbled_one_is_dropped() -> None:
    from scenarios.greenhouse import generate_greenhouse
    from transport.messages import MissionMsg, mission_digest

    data = generate_greenhouse(300, 75, {"ugv": 4, "mobile_manipulator": 2}, seed=1)
    msg = MissionMsg(sender="broker", mission_id="m", mission=data, digest=mission_digest(
        data, None), robots=["ugv-1"], seed=1, mu=10, k=5, alternatives=[])
    codec = Codec("m")
    payload = codec.encode(msg)
    raw = msgpack.unpackb(payload, raw=False)
    assert compact.MAP_FIELD in raw and "mission" not in raw
    assert len(payload) < len(msgpack.packb(data)) / 4
    back = codec.decode(payload, ("mission",))
    assert back == msg and mission_digest(back.mission, None) == msg.digest
    for spoil in (b"garbage", zlib.compress(b"\xc1not msgpack"),
                  zlib.compress(b"\x00" * (64 * 1024 * 1024))):
        bad = {**raw, compact.MAP_FIELD: spoil}
        c = Codec("m")
        assert c.decode(msgpack.packb(bad, use_bin_type=True), ("mission",)) is None
        assert c.stats.dropped["schema"] == 1
