"""Hostile input: random and mutated bytes into every decoder, hostile genotypes into agents.

The decoders (``transport.messages.Codec.decode``, for every message kind and for any kind)
must never raise: an unusable payload is dropped and counted under one of the documented
reasons, and whatever is returned is a message of an expected kind, of this mission, that
passes its own schema again. Inputs start from a valid encoding of every schema and are
mutated (bits flipped, bytes set, cut, inserted, appended, slices repeated), or are valid
msgpack with wrong types, out-of-range and huge numbers, deep nesting, a wrong ``v``, a wrong
``kind``, another mission's id, missing and extra fields, and oversized payloads.

At the agent level, a peer's genotype that breaks precedence (or is no plan at all) is
rejected and counted, and one that lies about its objectives is taken, if at all, at what
this agent computes for it: the lie reaches neither the agent's best, nor the coalition
best it believes, nor its weights. The same is checked from bytes through the robot's
own receive path (``agents.robot.receive.take_elites``, fed by a stand-in for its Zenoh inbox).
"""

from __future__ import annotations

import math
import struct
from typing import Any

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from pydantic import BaseModel

from transport import messages as M
from transport.messages import KINDS, MAX_BYTES, Codec

MID = "gh-fuzz"
REASONS = {"too_large", "garbage", "version", "schema", "other_mission", "unexpected_kind"}
#: derandomized: the same examples on every run (CI-stable); ~15 s for all decoder tests
FUZZ = dict(deadline=None, derandomize=True,
            suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


def _elite(n: int = 3) -> M.Elite:
    return M.Elite(routes=[[0, 1], [2], []][:n], makespan=12.5, cost=3.25)


def _proposal() -> M.ProposalMsg:
    return M.ProposalMsg(sender="broker", mission_id=MID, seq=4, digest="0123456789abcdef",
                         routes=[[0, 1], [2]], makespan=12.5, cost=3.25,
                         schedules={"ugv-1": [M.EntryMsg(action="a", start_s=0.0,
                                                         finish_s=4.0)]})


def samples() -> dict[str, BaseModel]:
    """One valid message of every schema (a new kind must be added here to be fuzzed)."""
    out: dict[str, BaseModel] = {
        "mission": M.MissionMsg(
            sender="broker", mission_id=MID, seq=1,
            mission={"name": "x", "robots": [{"id": "ugv-1"}], "tree": {"id": "m"}},
            source="greenhouse", criteria_override={"makespan": 1.0}, digest="0123456789abcdef",
            robots=["ugv-1", "arm-1"], seed=3, mu=10, k=5, alternatives=[["a", "b"], ["c"]],
            time_limit=8.0, iterations=None, config={"population": 8}, faults="drop:0.1"),
        "elites": M.ElitesMsg(sender="ugv-1", mission_id=MID, seq=2, best_score=0.5,
                              elites=[_elite(), _elite(2)], weights={"diversification": {"swap": 0.5}, "intensification": {"swap": 1.0}}),
        "progress": M.ProgressMsg(sender="arm-1", mission_id=MID, seq=3, phase="searching",
                                  best_makespan=100.0, best_cost=20.0, best_score=0.7,
                                  iterations=40, evaluations=1000),
        "control": M.ControlMsg(sender="broker", mission_id=MID, command="stop",
                                robots=["ugv-1"], reason="time limit"),
        "final": M.FinalMsg(sender="ugv-1", mission_id=MID, archive=[_elite()],
                            stats={"iterations": 3, "weights": {"d": {"x": 0.5}}}),
        "proposal": _proposal(),
        "ack": M.AckMsg(sender="arm-1", mission_id=MID, proposal_seq=4, ok=False,
                        reason="times differ"),
    }
    if "plan" in KINDS:
        out["plan"] = M.PlanMsg(sender="broker", mission_id=MID, plan_revision=1,
                                plan={"makespan_s": 12.5, "schedules": {"ugv-1": []}})
    if "state" in KINDS:
        out["state"] = M.StateMsg(sender="ugv-1", mission_id=MID, phase="searching",
                                  digest="0123456789abcdef", robots=["ugv-1"],
                                  elites=[_elite()], archive=[_elite(2)], search_s=3.5,
                                  proposal=_proposal(), plan={"x": 1}, plan_revision=1)
    if "fault" in KINDS:
        out["fault"] = M.FaultMsg(sender="launcher", mission_id=MID, robot="mm-1",
                                  action="kill", at_s=5.0)
    if "event" in KINDS:
        out["event"] = M.EventMsg(sender="ugv-1", mission_id=MID, event="finished",
                                  action="a", mission_t=12.5, plan_revision=1)
        out["exec"] = M.ExecMsg(sender="broker", mission_id=MID, command="hold",
                                plan_revision=1, reason="mm-1 lost")
        out["amend"] = M.AmendMsg(sender="launcher", mission_id=MID, request="r1",
                                  add={"tree": {"action": "x"}, "actions": [{"id": "x"}]},
                                  cancel=None)
    if "drive" in KINDS:  # the driver protocol (docs/robots.md)
        out["drive"] = M.DriveMsg(sender="ugv-1", mission_id=MID, command="start",
                                  id="c0ffee01", action="a", step="work", place="depot",
                                  place_xy=[0.0, 1.5], target="ws", target_xy=[2.0, 0.0],
                                  expected_s=8.0, time_scale=20.0, mission_t=3.5,
                                  speed_mps=0.5, params={"from_x": 0.0, "tool": "gripper"})
        out["driver_event"] = M.DriverEventMsg(sender="ugv-1.controller", mission_id=MID,
                                               command="c0ffee01", action="a",
                                               event="failed", stamp=1.7e9,
                                               reason="refused: busy")
        out["driver_state"] = M.DriverStateMsg(sender="ugv-1.controller", mission_id=MID,
                                               pose=[1.0, 2.0, 0.5], battery=0.8,
                                               status="moving", command="c0ffee01",
                                               stamp=1.7e9)
        out["heartbeat"] = M.HeartbeatMsg(sender="ugv-1.controller", mission_id=MID, n=7)
    return out


SAMPLES = samples()
ENCODED = {k: Codec(MID).encode(m) for k, m in SAMPLES.items()}
RAW = {k: msgpack.unpackb(b, raw=False) for k, b in ENCODED.items()}


def test_every_kind_has_a_sample_and_round_trips() -> None:
    assert set(SAMPLES) == set(KINDS), f"add a sample for {set(KINDS) - set(SAMPLES)}"
    for kind, payload in ENCODED.items():
        c = Codec(MID)
        got = c.decode(payload, (kind,))
        assert got == SAMPLES[kind] and c.stats.ok == 1 and c.stats.total_dropped == 0


# --------------------------------------------------------------------------- the property


def _codecs() -> list[tuple[Codec, tuple[str, ...] | None]]:
    """Every decoder: any kind, each single kind, with and without a mission filter."""
    out: list[tuple[Codec, tuple[str, ...] | None]] = [(Codec(MID), None), (Codec(None), None)]
    out += [(Codec(MID), (k,)) for k in KINDS]
    out.append((Codec(MID), ("elites", "progress")))
    return out


def check_decoders(payload: bytes) -> list[Any]:
    """The contract of every decoder on one payload; the messages they adopted."""
    adopted = []
    for codec, kinds in _codecs():
        before_ok, before_drop = codec.stats.ok, codec.stats.total_dropped
        msg = codec.decode(payload, kinds)  # never raises: that is the first check
        assert set(codec.stats.dropped) <= REASONS, codec.stats.dropped
        if msg is None:
            assert codec.stats.total_dropped == before_drop + 1
            assert codec.stats.ok == before_ok
            continue
        assert codec.stats.ok == before_ok + 1 and codec.stats.total_dropped == before_drop
        _check_adopted(msg, codec, kinds)
        adopted.append(msg)
    return adopted


def _check_adopted(msg: Any, codec: Codec, kinds: tuple[str, ...] | None) -> None:
    assert isinstance(msg, BaseModel) and msg.kind in KINDS
    if kinds is not None:
        assert msg.kind in kinds
    if codec.mission_id is not None:
        assert msg.mission_id == codec.mission_id
    assert type(msg.v) is int and msg.v == M.VERSION
    # it passes its own schema again, strictly, and survives a round trip unchanged
    again = type(msg).model_validate(msg.model_dump(mode="python"), strict=True)
    a, b = Codec(None).encode(msg), Codec(None).encode(again)
    assert a == b
    assert Codec(None).encode(Codec(None).decode(a)) == a


# --------------------------------------------------------------------------- strategies

INT64 = st.integers(min_value=-(2**63), max_value=2**64 - 1)
HOSTILE_SCALARS = st.one_of(
    st.none(), st.booleans(), INT64, st.sampled_from([2**63 - 1, -(2**63), 2**64 - 1, 0, -1]),
    st.floats(allow_nan=True, allow_infinity=True), st.sampled_from([math.nan, math.inf,
                                                                     -math.inf, -0.0, 1e308]),
    st.text(max_size=40), st.sampled_from(["", "x" * 5000, "\x00", "💥", MID, "other-mission"]),
    st.binary(max_size=40), st.builds(msgpack.ExtType, st.integers(0, 127), st.binary(max_size=8)),
)
HOSTILE = st.recursive(HOSTILE_SCALARS,
                       lambda kids: st.one_of(st.lists(kids, max_size=4),
                                              st.dictionaries(st.text(max_size=8), kids,
                                                              max_size=4)),
                       max_leaves=20)
WRONG_V = st.sampled_from([0, 2, -1, True, False, 1.0, "1", b"\x01", None, [1], {"v": 1},
                           2**64 - 1])


def _pack(obj: Any) -> bytes | None:
    try:
        return bytes(msgpack.packb(obj, use_bin_type=True))
    except (OverflowError, ValueError, TypeError):
        return None


@st.composite
def mutated(draw: st.DrawFn) -> bytes:
    data = bytearray(ENCODED[draw(st.sampled_from(sorted(ENCODED)))])
    for _ in range(draw(st.integers(1, 4))):
        op = draw(st.sampled_from(["flip", "set", "cut", "insert", "append", "repeat",
                                   "delete"]))
        if not data:
            data += draw(st.binary(min_size=1, max_size=8))
            continue
        i = draw(st.integers(0, len(data) - 1))
        if op == "flip":
            data[i] ^= 1 << draw(st.integers(0, 7))
        elif op == "set":
            data[i] = draw(st.sampled_from([0x00, 0xFF, 0xC1, 0xDC, 0xDD, 0xDE, 0xDF, 0xC4,
                                            0xC6, 0xD9, 0xDB, 0xCF, 0xD3, 0xCB, 0xC7, 0xC9,
                                            0xD4, 0x7F, 0x80, 0x90, 0xA0]))
        elif op == "cut":
            del data[i:]
        elif op == "insert":
            data[i:i] = draw(st.binary(min_size=1, max_size=16))
        elif op == "append":
            data += draw(st.binary(min_size=1, max_size=64))
        elif op == "repeat":
            j = draw(st.integers(i, min(len(data), i + 64)))
            data[i:i] = data[i:j] * draw(st.integers(1, 8))
        else:
            del data[i:draw(st.integers(i, min(len(data), i + 16)))]
    return bytes(data)


def _paths(obj: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    """Every place in a decoded message where a value lives (map values, list items)."""
    out = [prefix] if prefix else []
    if isinstance(obj, dict):
        for k, v in obj.items():
            out += _paths(v, (*prefix, k))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            out += _paths(v, (*prefix, i))
    return out


def _set(obj: Any, path: tuple[Any, ...], value: Any) -> None:
    for p in path[:-1]:
        obj = obj[p]
    obj[path[-1]] = value


def _delete(obj: Any, path: tuple[Any, ...]) -> None:
    for p in path[:-1]:
        obj = obj[p]
    del obj[path[-1]]


@st.composite
def wrong_types(draw: st.DrawFn) -> bytes:
    """Valid msgpack shaped like a real message, with hostile values in some places."""
    import copy

    raw = copy.deepcopy(RAW[draw(st.sampled_from(sorted(RAW)))])
    for _ in range(draw(st.integers(1, 3))):
        paths = _paths(raw)
        path = draw(st.sampled_from(paths)) if paths else None
        op = draw(st.sampled_from(["replace", "replace", "delete", "extra", "v", "kind",
                                   "mission"]))
        if op == "replace" and path:
            _set(raw, path, draw(HOSTILE))
        elif op == "delete" and path:
            _delete(raw, path)
        elif op == "extra":
            raw[draw(st.text(min_size=1, max_size=8))] = draw(HOSTILE)
        elif op == "v":
            raw["v"] = draw(WRONG_V)
        elif op == "kind":
            raw["kind"] = draw(st.one_of(st.sampled_from(list(KINDS)), HOSTILE))
        elif op == "mission":
            raw["mission_id"] = draw(st.one_of(st.sampled_from(["other", "", "x" * 300]),
                                               HOSTILE))
    packed = _pack(raw)
    assume(packed is not None)
    assert packed is not None
    return packed


# --------------------------------------------------------------------------- decoders


@settings(max_examples=500, **FUZZ)
@given(st.binary(max_size=4096))
def test_random_bytes(payload: bytes) -> None:
    check_decoders(payload)


@settings(max_examples=1500, **FUZZ)
@given(mutated())
def test_mutated_valid_messages(payload: bytes) -> None:
    check_decoders(payload)


@settings(max_examples=800, **FUZZ)
@given(wrong_types())
def test_valid_msgpack_with_wrong_types(payload: bytes) -> None:
    check_decoders(payload)


@settings(max_examples=300, **FUZZ)
@given(HOSTILE)
def test_any_msgpack_value(value: Any) -> None:
    packed = _pack(value)
    assume(packed is not None)
    assert packed is not None
    assert check_decoders(packed) == []  # none of them is a message


@pytest.mark.parametrize("v", [0, 2, -1, True, False, 1.0, 1.5, "1", None, [1], 2**64 - 1])
def test_wrong_version_is_dropped(v: Any) -> None:
    for kind, raw in RAW.items():
        c = Codec(MID)
        assert c.decode(msgpack.packb({**raw, "v": v}), (kind,)) is None, (kind, v)
        assert c.stats.dropped["version"] == 1, (kind, v, c.stats.dropped)


def test_wrong_types_are_dropped_not_coerced() -> None:
    """Numbers as strings, floats for counts, strings as bytes: a schema drop, not a guess."""
    cases = [("progress", "seq", "7"), ("progress", "iterations", 3.5),
             ("progress", "iterations", "40"), ("progress", "sender", b"arm-1"),
             ("ack", "ok", 1), ("ack", "ok", "true"), ("control", "command", "STOP"),
             ("elites", "elites", [{"routes": [["0", 1]], "makespan": 1.0, "cost": 1.0}]),
             ("elites", "elites", [{"routes": [[0.0, 1]], "makespan": 1.0, "cost": 1.0}]),
             ("elites", "best_score", "0.5"), ("mission", "seed", 3.0),
             ("mission", "robots", "ugv-1"), ("proposal", "schedules", {"ugv-1": ["a"]})]
    for kind, field, value in cases:
        c = Codec(MID)
        raw = {**RAW[kind], field: value}
        assert c.decode(msgpack.packb(raw, use_bin_type=True)) is None, (kind, field, value)
        assert c.stats.dropped["schema"] == 1, (kind, field, value, c.stats.dropped)


def test_another_mission_and_unexpected_kinds_are_dropped() -> None:
    for kind, raw in RAW.items():
        c = Codec(MID)
        assert c.decode(msgpack.packb({**raw, "mission_id": "other-1"})) is None
        assert c.stats.dropped == {"other_mission": 1}
        other = next(k for k in KINDS if k != kind)
        assert c.decode(ENCODED[kind], (other,)) is None
        assert c.stats.dropped["unexpected_kind"] == 1
        assert Codec(None).decode(msgpack.packb({**raw, "mission_id": "other-1"})) is not None


def test_huge_numbers() -> None:
    for value in (2**63 - 1, -(2**63), 2**64 - 1, 1e308, -1e308, math.inf, -math.inf, math.nan):
        for field in ("seq", "t", "iterations", "best_score", "elapsed_s", "revision"):
            raw = {**RAW["progress"], field: value}
            got = check_decoders(msgpack.packb(raw))
            for m in got:  # adopted only where the schema allows the value as it is
                kept = getattr(m, field)
                assert kept == value or float(kept) == float(value) or (
                    math.isnan(value) and math.isnan(kept))


def test_deep_nesting_and_huge_declared_lengths() -> None:
    for depth in (100, 1000, 10_000, 100_000):
        check_decoders(b"\x91" * depth + b"\xc0")  # [[[...[nil]...]]]
        check_decoders(b"\x81\xa1k" * depth + b"\xc0")  # {"k": {"k": ...}}
        nested = {**RAW["final"], "stats": {}}
        inner: Any = nested["stats"]
        for _ in range(min(depth, 500)):  # msgpack's packer stops deeper than 511
            inner["k"] = {}
            inner = inner["k"]
        for m in check_decoders(msgpack.packb(nested)):
            assert m.kind == "final"
    for head in (b"\xdd", b"\xdf", b"\xdb", b"\xc6"):  # array32, map32, str32, bin32
        check_decoders(head + struct.pack(">I", 0xFFFFFFFF))
        check_decoders(b"\x81\xa1v" + head + struct.pack(">I", 0xFFFFFFF0) + b"\x00" * 64)
    # a map with 2^16 keys, a list of 2^18 routes: decoded within the size limit, or dropped
    wide = {**RAW["final"], "stats": {str(i): i for i in range(1 << 16)}}
    assert check_decoders(msgpack.packb(wide))
    long_routes = {**RAW["elites"], "elites": [{"routes": [[0]] * (1 << 16), "makespan": 1.0,
                                               "cost": 1.0}]}
    check_decoders(msgpack.packb(long_routes))


def test_oversized_payloads_are_dropped_before_decoding() -> None:
    c = Codec(MID)
    assert c.decode(b"\x00" * (MAX_BYTES + 1)) is None
    assert c.stats.dropped == {"too_large": 1}
    big = msgpack.packb({**RAW["final"], "stats": {"blob": b"x" * (MAX_BYTES + 10)}})
    check_decoders(big)
    assert Codec(MID).decode(big) is None
    small = Codec(MID, max_bytes=64)
    assert small.decode(ENCODED["mission"]) is None and small.stats.dropped == {"too_large": 1}
    with pytest.raises(ValueError, match="message limit"):
        small.encode(SAMPLES["mission"])
    # per kind: an elites message of 2 MB (a million tiny routes: 5 s to unpack and validate)
    # is dropped unread by an inbox that expects elites
    import time

    flood = msgpack.packb({**RAW["elites"], "elites": [
        {"routes": [[0]] * (1 << 20), "makespan": 1.0, "cost": 1.0}]})
    c = Codec(MID)
    t0 = time.perf_counter()
    assert c.decode(flood, ("elites",)) is None and c.stats.dropped == {"too_large": 1}
    assert time.perf_counter() - t0 < 0.05
    assert Codec(MID).limit(("elites",)) == M.KIND_MAX_BYTES["elites"] < MAX_BYTES
    assert Codec(MID).limit(("elites", "mission")) == MAX_BYTES
    assert Codec(MID, max_bytes=1000).limit(("elites",)) == 1000
    with pytest.raises(ValueError, match="message limit"):
        Codec(MID).encode(M.ElitesMsg(sender="a", mission_id=MID, best_score=0, elites=[
            M.Elite(routes=[np.random.default_rng(0).permutation(100_000).tolist()],
                    makespan=1, cost=1)]))  # packed (transport.compact), still too large
    # memoryview and bytearray payloads (what a transport may hand over) work alike
    assert Codec(MID).decode(memoryview(ENCODED["ack"])) == SAMPLES["ack"]
    assert Codec(MID).decode(bytearray(ENCODED["ack"])) == SAMPLES["ack"]


# --------------------------------------------------------------------------- agents


@pytest.fixture(scope="module")
def greenhouse() -> Any:
    from mission.problem import compile_mission
    from scenarios.greenhouse import build_greenhouse

    return compile_mission(build_greenhouse(4))


def _agent(problem: Any, seed: int = 0) -> Any:
    from agents.search.cbm import CBMAgent, CBMConfig
    from mission.decompose import decompose

    a = CBMAgent("a", problem, decompose(problem), np.random.default_rng(seed),
                 CBMConfig(population=8))
    a.initialise()
    return a


def _true(agent: Any, routes: Any) -> tuple[int, float, float]:
    return agent.ctx.evaluate(tuple(tuple(int(x) for x in r) for r in routes))


def _check_agent(agent: Any) -> None:
    """Everything the agent holds is a plan of the mission, at its true objectives."""
    from mission.schedule import OK

    assert agent.best is not None
    st_, mk, c = _true(agent, agent.best[0])
    assert st_ == OK and (mk, c) == pytest.approx(agent.best[1:])
    assert agent.best_score == pytest.approx(agent.ctx.score(mk, c))
    for routes, objs in zip(agent.population, agent.objs):
        assert agent.valid_genotype(routes) is not None
        st_, mk, c = _true(agent, routes)
        assert st_ == OK and (mk, c) == pytest.approx(tuple(objs))
    assert not math.isnan(agent.coalition_best) and agent.coalition_best > -1e8  # no lie


@st.composite
def hostile_genotypes(draw: st.DrawFn, base: Any, n_actions: int) -> Any:
    """A good genotype broken in plan-like ways, or garbage shaped like a genotype."""
    routes = [list(r) for r in base]
    kind = draw(st.sampled_from(["reverse", "swap", "move", "drop", "dup", "foreign",
                                 "garbage", "shape"]))
    nonempty = [i for i, r in enumerate(routes) if r]
    i = draw(st.sampled_from(nonempty))
    if kind == "reverse":
        routes[i] = routes[i][::-1]
    elif kind == "swap" and len(routes[i]) > 1:
        a, b = draw(st.integers(0, len(routes[i]) - 1)), draw(st.integers(0, len(routes[i]) - 1))
        routes[i][a], routes[i][b] = routes[i][b], routes[i][a]
    elif kind == "move":
        j = draw(st.integers(0, len(routes) - 1))
        routes[j].insert(draw(st.integers(0, len(routes[j]))), routes[i].pop())
    elif kind == "drop":
        routes[i].pop(draw(st.integers(0, len(routes[i]) - 1)))
    elif kind == "dup":
        routes[i].append(routes[i][0])
    elif kind == "foreign":
        routes[i][0] = draw(st.sampled_from([-1, n_actions, n_actions + 7, 2**63 - 1]))
    elif kind == "garbage":
        return draw(HOSTILE)
    else:
        return routes[:-1] if draw(st.booleans()) else routes + [[]]
    return routes


def test_agent_drops_hostile_genotypes_and_lies(greenhouse: Any) -> None:
    from agents.search.cbm import Message
    from mission.schedule import OK

    a = _agent(greenhouse)
    good = _agent(greenhouse, seed=1).best[0]
    st_, mk, c = _true(a, good)
    assert st_ == OK
    true_score = a.ctx.score(mk, c)

    @settings(max_examples=100, **FUZZ)
    @given(st.lists(hostile_genotypes(good, greenhouse.n_actions), min_size=1, max_size=4),
           st.floats(allow_nan=True, allow_infinity=True))
    def run(genotypes: list[Any], claimed: float) -> None:
        before = (a.accepted, a.rejected, a.lies)
        w = a.weights.copy()
        best = a.best_score
        # the valid ones among them, as this agent computes it
        valid = [r for r in map(a.valid_genotype, genotypes)
                 if r is not None and _true(a, r)[0] == OK]
        # every one claims to be perfect: a lie even about a valid plan
        a.receive(Message("liar", -1e9, [(g, claimed, claimed) for g in genotypes],
                          np.full_like(w, 5.0)))
        assert a.accepted == before[0]
        assert a.rejected - before[1] == len(genotypes)
        assert a.lies - before[2] == len(valid)
        _check_agent(a)
        assert a.best_score == best  # nothing adopted
        assert np.allclose(a.weights, w)  # and nobody imitated

    run()

    # the lie about a real plan is dropped and counted; the truth about it is taken
    peer = _agent(greenhouse, seed=2)
    w = peer.weights.copy()
    own, coalition = peer.best_score, peer.coalition_best
    peer.receive(Message("liar", -1e9, [(good, 0.0, 0.0)], np.full_like(w, 5.0)))
    _check_agent(peer)
    assert peer.lies == 1 and peer.best_score == own and np.allclose(peer.weights, w)
    peer.receive(Message("honest", true_score, [(good, mk, c)], None))
    assert peer.best_score == pytest.approx(min(own, true_score))
    assert peer.coalition_best == pytest.approx(min(coalition, true_score))


def _mission_msg(problem: Any) -> Any:
    data = problem.mission.model_dump(mode="json", exclude_none=True)
    return M.MissionMsg(sender="broker", mission_id=MID, mission=data, digest=M.mission_digest(
        data, None), robots=list(problem.robot_ids), seed=1, mu=10, k=5, alternatives=[])


class _Inbox:
    """What the robot's Zenoh inbox does to payloads (size limit, decode, count), no network."""

    def __init__(self, codec: Codec, kinds: tuple[str, ...]) -> None:
        self.codec, self.kinds = codec, kinds
        self.payloads: list[bytes] = []

    def drain(self, limit: int = 1000) -> list[Any]:
        out = [m for m in (self.codec.decode(p, self.kinds) for p in self.payloads)
               if m is not None]
        self.payloads = []
        return out


def test_robot_receive_path_drops_what_is_not_a_plan(greenhouse: Any) -> None:
    """Bytes -> the robot's inbox codec -> ``agents.robot.receive.take_elites`` -> its agent."""
    from agents.robot import Robot, RobotPhase
    from agents.robot.receive import take_elites
    from mrplan.args import robot_config
    from mrplan.cli import build_parser

    robot = Robot(robot_config(build_parser().parse_args(["robot", "ugv-1", "--mission-id",
                                                          MID])))
    robot.mission = _mission_msg(greenhouse)
    robot.agent = _agent(greenhouse)
    robot.phase = RobotPhase.SEARCHING
    codec = Codec(MID)
    robot.elites_box = _Inbox(codec, ("elites",))
    a = robot.agent
    good = _agent(greenhouse, seed=1).best[0]
    arm = greenhouse.robot_ids.index("arm-1")
    reversed_arm = [list(r) for r in good]
    reversed_arm[arm] = reversed_arm[arm][::-1]  # breaks precedence against the deliveries

    def elites(sender: str, routes: Any, claim: float = 0.0) -> bytes:
        return Codec(MID).encode(M.ElitesMsg(
            sender=sender, mission_id=MID, best_score=-1e9,
            elites=[M.Elite(routes=routes, makespan=claim, cost=claim)],
            weights=a.named_weights(np.full_like(a.weights, 5.0))))

    w = a.weights.copy()
    best = a.best_score
    acc0, rej0 = a.accepted, a.rejected
    robot.elites_box.payloads = [
        elites("mm-1", reversed_arm),                       # breaks precedence: rejected
        elites("mm-1", [[0, 0]] + [[]] * (len(good) - 1)),  # not a plan: rejected
        elites("intruder", good),                           # not a robot of the mission
        elites("ugv-1", good),                              # its own echo
        b"\x93garbage",                                     # not a message
        elites("mm-1", good)[:-3],                          # cut in transit
        Codec("other").encode(M.ElitesMsg(sender="mm-1", mission_id="other", best_score=0,
                                          elites=[])),     # another mission
    ]
    take_elites(robot)
    robot.worker.take_in(a)  # what the search thread does before its next cycle
    assert a.rejected - rej0 == 2 and a.accepted == acc0
    assert robot.ignored == 2
    assert codec.stats.dropped == {"garbage": 2, "other_mission": 1}
    assert a.best_score == best and np.allclose(a.weights, w)
    _check_agent(a)
    # the same plan with a lie about its objectives: dropped and counted as a lie
    robot.elites_box.payloads = [elites("mm-1", good, claim=0.0)]
    take_elites(robot)
    robot.worker.take_in(a)
    assert a.accepted == acc0 and a.lies == 1
    _check_agent(a)
    assert a.coalition_best > -1e9 and a.best_score == best
