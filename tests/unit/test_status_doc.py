"""The broker's status object as one typed document (``agents.report.StatusDoc``): what the
broker's ``status`` queryable writes reads back as the same document for every reader (the
launcher, the robots, ``mrplan result``/``status``), None fields left out, and a payload
that is not a status is no document. No process, no session: a broker state made here."""

from __future__ import annotations

import json
import math

import pytest

from agents.broker.state import BrokerState
from agents.broker.status import answer_result, answer_status, status
from agents.phases import Phase
from agents.statusdoc import StatusDoc
from mrplan.args import broker_config
from mrplan.cli import build_parser
from mrplan.commands import status_lines


@pytest.fixture(scope="module")
def broker() -> BrokerState:
    config = broker_config(build_parser().parse_args(["broker", "greenhouse", "--setup", "1"]))
    return BrokerState(config, config.source.load())


def test_waiting_broker_writes_what_it_knows_and_nothing_else(broker: BrokerState):
    data = json.loads(answer_status(broker))
    assert data["status"] == "waiting" and data["mission_id"] == broker.mid
    assert data["robots"] == {r: "missing" for r in broker.robots}
    assert data["missing"] == broker.robots  # while waiting: whose token never came
    assert data["roster"] == broker.robots and data["revision"] == 0
    # None fields are left out (no best, no clock, no plan yet)
    for absent in ("best", "planning_s", "search_s", "agents", "lost", "error",
                   "execution", "makespan_s", "cost_kj"):
        assert absent not in data
    # before a plan, ``result`` answers with the same document (elapsed_s moves on)
    result = json.loads(answer_result(broker))
    assert {k: v for k, v in result.items() if k != "elapsed_s"} == \
        {k: v for k, v in data.items() if k != "elapsed_s"}


def test_what_is_written_reads_back_as_the_same_document(broker: BrokerState):
    broker.best.claim, broker.best.sender = (None, 812.5, 301.25), "mm-1"
    broker.team.lost.add("arm-1")
    broker.error = "something"
    try:
        with broker.lock:
            doc = status(broker)
        data = json.loads(json.dumps(doc.dump()))
        back = StatusDoc.of(data)
        assert back is not None and back.dump() == data
        assert back.status is Phase.WAITING and back.status == "waiting"
        assert back.best is not None and back.best.makespan_s == 812.5
        assert data["best"] == {"makespan_s": 812.5, "cost_kj": 301.25, "from": "mm-1"}
        assert data["lost"] == ["arm-1"] and data["error"] == "something"
        assert back.robots["arm-1"] == "lost" and back.planning_s is None
        assert status_lines(back)[0] == f"{broker.mid}: waiting (plan revision 0)"
    finally:
        broker.best.reset()
        broker.team.lost.clear()
        broker.error = None


def test_readers_take_a_document_from_an_older_or_newer_broker():
    doc = StatusDoc.of({"status": "executing", "revision": 2, "planning_s": 1.5,
                        "execution": {"over": True, "repairing": False}, "newer": [1]})
    assert doc is not None and doc.status == Phase.EXECUTING and doc.over
    assert doc.model_extra == {"newer": [1]} and doc.dump()["newer"] == [1]
    assert StatusDoc.of({}) is not None and StatusDoc().status is None


@pytest.mark.parametrize("payload", [None, [], "done", {"status": "dancing"},
                                     {"status": "done", "revision": "two"},
                                     {"best": {"makespan_s": 1.0}}])
def test_what_is_not_a_status_is_no_document(payload: object):
    assert StatusDoc.of(payload) is None


def test_a_robot_phase_the_broker_never_heard_of_still_gives_a_status():
    doc = StatusDoc(status=Phase.PLANNING, agents={"ugv-1": {"phase": "dreaming",
                                                             "revision": 0,
                                                             "best_makespan_s": math.inf}})
    assert doc.dump()["agents"]["ugv-1"]["phase"] == "dreaming"


def test_mission_time_from_the_execution_clock():
    doc = StatusDoc(status=Phase.EXECUTING, execution={"t0": 1000.0, "speedup": 4})
    assert doc.mission_t(1010.0) == 40.0
    assert StatusDoc(status=Phase.DONE).mission_t(1010.0) is None
    assert StatusDoc(execution={"t0": "soon", "speedup": 4}).mission_t(1010.0) is None
