"""A broker short of CPU: its first look at the inboxes may take longer than
``--ack-timeout``. The proposal (and "stop") must still go out, and the robots' answers
count; measured, 32 robots on 2 cores at 1,000 plants got no proposal (0 of 32 acks)."""

from __future__ import annotations

import threading
import time
from types import SimpleNamespace

from agents.broker import consensus
from agents.broker.state import Heard, Team
from transport.messages import AckMsg


def _broker(robots: list[str], published: list[str]) -> SimpleNamespace:
    def publish(key, msg, block=False):
        published.append(key)

    def control(b, command, waiting, reason):
        published.append(command)

    return SimpleNamespace(
        planning=SimpleNamespace(ack_timeout=0.2), lock=threading.Lock(), heard=Heard(),
        team=Team(present=set(robots)), robots=robots, rs=SimpleNamespace(roster=robots),
        net=SimpleNamespace(publish=publish, keys=SimpleNamespace(proposal="proposal"),
                            signed=None),
        live=lambda: robots, tick=lambda: time.sleep(0.01), set_phase=lambda p: None,
        clock=SimpleNamespace(t_stop=None, end_reason=None), _control=control)


def test_proposal_goes_out_when_the_first_poll_is_slower_than_the_timeout(monkeypatch):
    robots = ["a", "b"]
    published: list[str] = []
    b = _broker(robots, published)
    polls = {"n": 0}

    def slow_poll(_b):
        polls["n"] += 1
        if polls["n"] == 1:
            time.sleep(0.3)  # longer than --ack-timeout (0.2 s)
        elif "proposal" in published:  # the robots answer what they got
            for r in robots:
                b.heard.acks[r] = AckMsg(sender=r, mission_id="m", revision=0,
                                         proposal_seq=7, ok=True, reason="")
                b.heard.ack_count[r] = 1

    monkeypatch.setattr(consensus, "_consensus_poll", slow_poll)
    out = consensus.collect_acks(b, SimpleNamespace(seq=7))
    assert "proposal" in published
    assert out["agreed"] == robots and out["not_agreed"] == []


def test_stop_goes_out_when_the_first_poll_is_slower_than_the_timeout(monkeypatch):
    robots = ["a"]
    published: list[str] = []
    b = _broker(robots, published)

    def slow_poll(_b):
        time.sleep(0.3)

    monkeypatch.setattr(consensus, "_consensus_poll", slow_poll)
    monkeypatch.setattr(consensus, "control", b._control)
    consensus.collect_finals(b, "time limit")  # nobody answers: ends after the timeout
    assert published and published[0] == "stop"
