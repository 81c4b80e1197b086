"""The broker's stage 1 on the wire (``agents.stage1wire``): a robot that takes it has the
decomposition it would have made itself, and anything that is not stage 1 of its own
compile of the mission is refused (it runs stage 1 itself)."""

from __future__ import annotations

import pytest

from agents.runtime import alternatives_ids
from agents.stage1wire import _pairs, pack_stage1, unpack_stage1
from mission.decompose import decompose
from mission.problem import compile_mission
from scenarios.greenhouse import generate_greenhouse
from transport.messages import Codec, MissionMsg, Stage1, mission_digest


@pytest.fixture(scope="module")
def big():
    data = generate_greenhouse(60, 15, {"ugv": 2, "mobile_manipulator": 1,
                                        "stationary_manipulator": 1}, 1)
    data["name"] = "s1"
    problem = compile_mission(data, "s1")
    dec = decompose(problem, mu=10, k=5)
    return data, problem, dec, alternatives_ids(problem, dec.alternatives)


def test_the_same_decomposition_through_the_wire(big):
    data, problem, dec, alts = big
    msg = MissionMsg(sender="broker", mission_id="s1", mission=data,
                     digest=mission_digest(data, None), robots=list(problem.robot_ids),
                     seed=1, mu=10, k=5, alternatives=alts, stage1=pack_stage1(problem, dec))
    codec = Codec("s1")
    got = codec.decode(codec.encode(msg), ("mission",))
    assert got is not None and got.stage1 is not None
    mine = unpack_stage1(problem, got.stage1, 10, 5, alts)
    assert mine is not None
    for a, b in zip(dec.node_alts, mine.node_alts, strict=True):
        assert list(a.q) == list(b.q) and list(a.d) == list(b.d) and list(a.c) == list(b.c)
        assert list(a.score) == list(b.score)
        assert [_pairs(x) for x in a.links] == [_pairs(x) for x in b.links]
    assert [(x.actions, x.choices, x.score) for x in mine.alternatives] == \
        [(x.actions, x.choices, x.score) for x in dec.alternatives]
    # every task node's alternatives expand alike (what the operators use)
    task = next(nd.index for nd in problem.nodes if not nd.is_leaf and nd.index != problem.root)
    assert mine.expand(task, 0).actions == dec.expand(task, 0).actions


def _tampered(st: Stage1, case: str, problem) -> Stage1:
    d = st.model_dump()
    if case == "a count too many":
        d["counts"][problem.root] += 1
    elif case == "a node missing":
        d["counts"] = d["counts"][:-1]
    elif case == "a child out of range":
        d["pairs"][0] = 10_000
    elif case == "a child alternative out of range":
        d["pairs"][1] = 999
    elif case == "children out of order":
        i = next(i for i, n in enumerate(d["lengths"]) if n > 1)
        at = 2 * sum(d["lengths"][:i])
        d["pairs"][at], d["pairs"][at + 2] = d["pairs"][at + 2], d["pairs"][at]
    elif case == "too few children for its QAF":
        i = next(i for i, n in enumerate(d["lengths"]) if n > 1)
        at = 2 * sum(d["lengths"][:i])
        d["lengths"][i] -= 1
        del d["pairs"][at:at + 2]
    elif case == "a leaf no robot does":
        leaf = next(nd.index for nd in problem.nodes if nd.is_leaf)
        d["counts"][leaf] = 0
    elif case == "trailing pairs":
        d["pairs"] += [0, 0]
    return Stage1.model_validate(d)


@pytest.mark.parametrize("case", ["a count too many", "a node missing", "a child out of range",
                                  "a child alternative out of range", "children out of order",
                                  "too few children for its QAF", "a leaf no robot does",
                                  "trailing pairs"])
def test_what_is_not_its_stage1_is_refused(big, case):
    _, problem, dec, alts = big
    st = pack_stage1(problem, dec)
    assert unpack_stage1(problem, st, 10, 5, alts) is not None
    assert unpack_stage1(problem, _tampered(st, case, problem), 10, 5, alts) is None


def test_other_settings_or_alternatives_are_refused(big):
    _, problem, dec, alts = big
    st = pack_stage1(problem, dec)
    assert unpack_stage1(problem, None, 10, 5, alts) is None
    assert unpack_stage1(problem, st, 9, 5, alts) is None  # another mu
    assert unpack_stage1(problem, st, 10, 5, [alts[1], alts[0], *alts[2:]]) is None
    assert unpack_stage1(problem, st, 10, 5, alts[:-1]) is None
    with pytest.raises(ValueError):  # the schema: no negative index, no NaN estimate
        Stage1.model_validate({**st.model_dump(), "pairs": [-1, *st.pairs[1:]]})
    with pytest.raises(ValueError):
        Stage1.model_validate({**st.model_dump(), "est": [float("nan"), *st.est[1:]]})
