"""The broker's transitions taken without a process: a roster change during consensus is
the consensus step's outcome (``RosterChanged``, a value) and ``main`` plans again."""

from __future__ import annotations

import threading
import time
from types import SimpleNamespace

from agents.broker import consensus, main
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


def test_main_plans_again_after_a_roster_change_then_finishes_once(monkeypatch):
    planned: list[int] = []
    finished: list[tuple] = []
    outcomes = iter([RosterChanged(1), RosterChanged(2),
                     ("sched", "archive", {"extra": 1}, {"acks": {}})])
    monkeypatch.setattr(main, "plan_until_done", lambda b: planned.append(1) or "time limit")
    monkeypatch.setattr(main, "_consensus", lambda b, reason: next(outcomes))
    monkeypatch.setattr(main, "build_stats", lambda b, extra, cons: (extra, cons))
    monkeypatch.setattr(main, "finish", lambda b, s, a, stats: finished.append((s, a, stats)))
    main.Broker._plan(SimpleNamespace())  # type: ignore[arg-type]
    assert len(planned) == 3
    assert len(finished) == 1
    sched, archive, (extra, cons) = finished[0]
    assert (sched, archive, extra) == ("sched", "archive", {"extra": 1})
    assert "at" in cons
