"""The one place each process's phase changes: the broker's ``BrokerState.phase_change``
(with ``set_phase``) and ``Robot.set_phase``, without a process: the change is logged once,
the block's writes land with the phase under the lock, a failing block changes nothing."""

from __future__ import annotations

import logging
import threading
from types import SimpleNamespace

import pytest

from agents.broker.state import BrokerState, Phase
from agents.robot import Robot, RobotPhase


def _broker() -> SimpleNamespace:
    b = SimpleNamespace(lock=threading.Lock(), phase=Phase.WAITING, execution=None)
    b.phase_change = lambda phase, detail="": BrokerState.phase_change(b, phase, detail)
    return b


def test_broker_phase_change_sets_with_the_block_and_logs_once(caplog):
    b = _broker()
    with caplog.at_level(logging.INFO, logger="mrplan.broker"):
        with b.phase_change(Phase.EXECUTING, "speed-up 4"):
            assert b.lock.locked()  # the block runs under the lock: a status read waits
            assert b.phase == Phase.WAITING
            b.execution = "sup"
        assert b.phase == Phase.EXECUTING and b.execution == "sup"
        assert not b.lock.locked()
        BrokerState.set_phase(b, Phase.EXECUTING, "again")  # no change: not logged
        BrokerState.set_phase(b, Phase.DONE)
    assert [r.getMessage() for r in caplog.records] == ["phase: executing (speed-up 4)",
                                                        "phase: done"]


def test_broker_phase_unchanged_when_the_block_fails():
    b = _broker()
    with pytest.raises(RuntimeError):
        with b.phase_change(Phase.PLANNING):
            raise RuntimeError("stage 1 failed")
    assert b.phase == Phase.WAITING and not b.lock.locked()


def test_robot_set_phase_logs_each_change_once(caplog):
    r = SimpleNamespace(phase=RobotPhase.WAITING)
    with caplog.at_level(logging.INFO, logger="mrplan.robot"):
        for p in (RobotPhase.SEARCHING, RobotPhase.SEARCHING, RobotPhase.FINAL):
            Robot.set_phase(r, p)  # type: ignore[arg-type]
    assert r.phase == RobotPhase.FINAL
    assert [x.getMessage() for x in caplog.records] == ["phase: searching", "phase: final"]


def test_the_wire_knows_the_robots_phases_and_no_other():
    """``ProgressMsg.phase`` and ``StateMsg.phase`` are typed: the robot's phases exactly
    (transport's ``RobotPhaseName`` equal to ``RobotPhase``), anything else dropped by the
    codec as a bad message."""
    from typing import get_args

    from transport.messages import Codec, ProgressMsg, RobotPhaseName, StateMsg

    assert set(get_args(RobotPhaseName)) == {p.value for p in RobotPhase}
    for p in RobotPhase:
        assert ProgressMsg(sender="ugv-1", mission_id="m", phase=p).phase == p
    codec = Codec("m")
    good = codec.encode(ProgressMsg(sender="ugv-1", mission_id="m", phase="searching"))
    assert codec.decode(good) is not None
    bad = good.replace(b"searching", b"searchinx")
    assert codec.decode(bad) is None
    with pytest.raises(ValueError):
        StateMsg(sender="ugv-1", mission_id="m", revision=0, phase="injected")
