"""The broker's transitions taken without a process: a roster change during consensus is
the consensus step's outcome (``RosterChanged``, a value) and ``main`` plans again."""

from __future__ import annotations

import threading
import time
from types import SimpleNamespace

import pytest

from agents.broker import consensus, transitions
from agents.broker.state import Heard, Phase, RosterChanged, Team


def _broker(robots: list[str], phases: list[Phase]) -> SimpleNamespace:
    return SimpleNamespace(
        planning=SimpleNamespace(ack_timeout=5.0), lock=threading.Lock(), heard=Heard(),
        team=Team(present=set(robots)), robots=robots,
        rs=SimpleNamespace(roster=robots, dirty=False, blocked=None, revision=3),
        live=lambda: robots, tick=lambda: time.sleep(0.001),
        set_phase=lambda p, detail="": phases.append(p),
        clock=SimpleNamespace(t_stop=None, end_reason=None))


def test_a_roster_change_in_consensus_is_its_outcome_and_the_phase_planning(monkeypatch):
    phases: list[Phase] = []
    b = _broker(["a", "b"], phases)
    sent: list[str] = []
    looks = {"n": 0}

    def poll(_b):
        looks["n"] += 1
        if looks["n"] == 3:  # a robot lost while "stop" goes out
            b.rs.dirty = True

    def reroster(_b):
        b.rs.revision = 4
        return True

    monkeypatch.setattr(consensus, "poll", poll)
    monkeypatch.setattr(consensus, "reroster", reroster)
    monkeypatch.setattr(consensus, "control", lambda b, c, w, r: sent.append(c))
    out = consensus.collect_finals(b, "time limit")  # type: ignore[arg-type]
    assert out == RosterChanged(4)
    assert phases == [Phase.CONSENSUS, Phase.PLANNING]
    assert sent == ["stop"] and looks["n"] == 3


def test_a_mission_blocked_in_consensus_ends_the_acks_with_a_roster_change(monkeypatch):
    phases: list[Phase] = []
    b = _broker(["a"], phases)
    b.rs.blocked = "nobody can do the arm's tasks"
    monkeypatch.setattr(consensus, "poll", lambda _b: None)
    published: list[str] = []
    b.net = SimpleNamespace(publish=lambda k, m, block=False: published.append(k),
                            keys=SimpleNamespace(proposal="proposal"))
    out = consensus.collect_acks(b, SimpleNamespace(seq=1))  # type: ignore[arg-type]
    assert out == RosterChanged(3)
    assert phases == [Phase.PLANNING] and published == []


def test_consensus_answered_is_not_a_roster_change(monkeypatch):
    b = _broker(["a"], [])

    def poll(_b):
        b.heard.finals["a"] = object()

    monkeypatch.setattr(consensus, "poll", poll)
    monkeypatch.setattr(consensus, "control", lambda *a: None)
    assert consensus.collect_finals(b, "budget") is None  # type: ignore[arg-type]


def _phased(calls: list[str], serve: bool = False, execute: bool = False,
            restored: bool = False) -> SimpleNamespace:
    """A stand-in broker whose phase the stand-in phase functions set as the real ones do."""
    b = SimpleNamespace(phase=Phase.WAITING, execution=None,
                        planning=SimpleNamespace(execute=execute, serve=serve),
                        served=SimpleNamespace(restored={"from": []} if restored else None,
                                               plan="plan"))

    def to(phase: Phase, name: str, out=None):  # type: ignore[no-untyped-def]
        def f(*args, **kw):  # type: ignore[no-untyped-def]
            calls.append(name)
            b.phase = phase
            return out
        return f

    b.to = to
    return b


def _patch(monkeypatch, b, calls, *, states, restore_done, consensus):  # type: ignore[no-untyped-def]
    t = transitions
    monkeypatch.setattr(t, "open_session", b.to(Phase.WAITING, "open_session"))
    monkeypatch.setattr(t, "open_events", b.to(Phase.WAITING, "open_events"))
    monkeypatch.setattr(t, "wait_robots", b.to(Phase.WAITING, "wait_robots", states))
    monkeypatch.setattr(t, "restore", b.to(Phase.DONE if restore_done else Phase.WAITING,
                                           "restore", restore_done))
    monkeypatch.setattr(t, "start_planning", b.to(Phase.PLANNING, "start_planning"))
    monkeypatch.setattr(t, "plan_until_done", b.to(Phase.PLANNING, "plan", "time limit"))
    outcomes = iter(consensus)

    def collect_finals(_b, reason):  # type: ignore[no-untyped-def]
        calls.append("finals")
        out = next(outcomes)
        b.phase = Phase.PLANNING if out is not None else Phase.CONSENSUS
        return out

    monkeypatch.setattr(t, "collect_finals", collect_finals)
    monkeypatch.setattr(t, "merge", b.to(Phase.CONSENSUS, "merge", ("archive", {"x": 1})))
    monkeypatch.setattr(t, "propose", b.to(Phase.CONSENSUS, "propose", ("sched", "prop")))
    monkeypatch.setattr(t, "collect_acks", b.to(Phase.CONSENSUS, "acks", {"acks": {}}))
    monkeypatch.setattr(t, "build_stats", lambda b, extra, cons: calls.append("stats"))
    monkeypatch.setattr(t, "finish", b.to(Phase.DONE, "finish"))
    monkeypatch.setattr(t, "resume_execution", b.to(Phase.EXECUTING, "resume", "sup"))
    monkeypatch.setattr(t, "execute", lambda b_, sup=None: calls.append(f"execute {sup}")
                        or setattr(b, "phase", Phase.DONE))
    monkeypatch.setattr(t, "write", b.to(Phase.DONE, "write"))
    for name in ("draw", "serve_forever", "linger"):  # the phase stays (done, executing)
        monkeypatch.setattr(t, name, lambda b_, name=name: calls.append(name))


def test_a_fresh_run_plans_again_after_a_roster_change_then_finishes_once(monkeypatch):
    calls: list[str] = []
    b = _phased(calls)
    _patch(monkeypatch, b, calls, states=[], restore_done=False,
           consensus=[RosterChanged(1), None])
    assert transitions.run_phases(b) == 0  # type: ignore[arg-type]
    assert calls == ["open_session", "wait_robots", "start_planning", "plan", "finals",
                     "plan", "finals", "merge", "propose", "acks", "stats", "finish",
                     "linger", "draw"]


def test_a_restarted_broker_executes_the_plan_handed_back_from_where_it_was(monkeypatch):
    calls: list[str] = []
    b = _phased(calls, execute=True)
    _patch(monkeypatch, b, calls, states=["a state"], restore_done=True, consensus=[])
    assert transitions.run_phases(b) == 0  # type: ignore[arg-type]
    assert calls == ["open_session", "open_events", "wait_robots", "restore", "resume",
                     "execute sup", "linger", "draw"]


def test_a_restarted_broker_writes_the_plan_handed_back_unless_serving(monkeypatch):
    for serve, ending in ((False, ["write", "linger", "draw"]), (True, ["draw", "serve_forever"])):
        calls: list[str] = []
        b = _phased(calls, serve=serve)
        _patch(monkeypatch, b, calls, states=["a state"], restore_done=True, consensus=[])
        assert transitions.run_phases(b) == 0  # type: ignore[arg-type]
        assert calls == ["open_session", "wait_robots", "restore", *ending]


def test_a_restarted_broker_with_the_search_in_hand_does_not_start_planning(monkeypatch):
    calls: list[str] = []
    b = _phased(calls, restored=True)
    _patch(monkeypatch, b, calls, states=["a state"], restore_done=False, consensus=[None])
    monkeypatch.setattr(transitions, "restore", b.to(Phase.PLANNING, "restore", False))
    assert transitions.run_phases(b) == 0  # type: ignore[arg-type]
    assert calls[:5] == ["open_session", "wait_robots", "restore", "plan", "finals"]


def test_a_phase_with_no_transition_for_an_outcome_is_named():
    b = SimpleNamespace(phase=Phase.DONE)
    with pytest.raises(RuntimeError, match="no transition from 'done' on Started"):
        transitions.run_phases(b)  # type: ignore[arg-type]


def test_every_transition_starts_from_a_phase_its_step_can_be_in():
    """The table's keys: each outcome type is taken in the phases listed in
    docs/architecture.md's broker table, and only there."""
    keys = {(p.value, e.__name__) for p, e in transitions.TRANSITIONS}
    assert keys == {("waiting", "Started"), ("waiting", "TokensIn"),
                    ("planning", "Searching"), ("planning", "RosterChanged"),
                    ("planning", "PlanningOver"), ("consensus", "Agreed"),
                    ("done", "Served"), ("done", "ExecutionOver"),
                    ("executing", "ExecutionOver")}
