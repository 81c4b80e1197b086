"""Strict broker messages (issue 12, item 5): every field of every message kind the broker
and the robots receive is checked for type and range before anything is kept. Each bad
field below is dropped as ``schema`` by the codec, and the problem names its place (the
kind, then the field)."""

from __future__ import annotations

import copy
import math
from typing import Any

import msgpack
import pytest

from transport import messages as M
from transport.messages import KINDS, Codec, schema_problems

MID = "bounds"
ELITE = {"routes": [[0, 1], [2]], "makespan": 12.5, "cost": 3.25}
ENTRY = {"action": "a", "start_s": 0.0, "finish_s": 4.0}
PROPOSAL = {"v": 1, "kind": "proposal", "sender": "broker", "mission_id": MID, "seq": 4,
            "digest": "0123456789abcdef", "routes": [[0, 1], [2]], "makespan": 12.5,
            "cost": 3.25, "schedules": {"ugv-1": [ENTRY]}}
GOOD: dict[str, dict[str, Any]] = {
    "mission": {"v": 1, "kind": "mission", "sender": "broker", "mission_id": MID, "seq": 1,
                "mission": {"name": "x"}, "source": "g", "criteria_override": {"cost": 1.0},
                "digest": "0123456789abcdef", "robots": ["ugv-1", "arm-1"], "seed": 3,
                "mu": 10, "k": 5, "alternatives": [["a", "b"]], "time_limit": 8.0,
                "iterations": 100, "faults": "drop:0.1",
                "config": {"population": 8, "rho": 0.3},
                "repair": {"id": 2, "plan_revision": 1, "at_s": 220.5, "seed": [[0, 1], [2]]}},
    "elites": {"v": 1, "kind": "elites", "sender": "ugv-1", "mission_id": MID, "seq": 2,
               "best_score": 0.5, "elites": [ELITE], "weights": {
                   "diversification": {"swap": 0.5, "shift": 0.5},
                   "intensification": {"swap": 1.0, "shift": 0.0}},
               "repair": 2},
    "progress": {"v": 1, "kind": "progress", "sender": "arm-1", "mission_id": MID,
                 "phase": "searching", "best_makespan": 100.0, "best_cost": 20.0,
                 "best_score": 0.7, "iterations": 40, "elapsed_s": 1.5, "error": None},
    "control": {"v": 1, "kind": "control", "sender": "broker", "mission_id": MID,
                "command": "stop", "robots": ["ugv-1"], "reason": "time limit"},
    "final": {"v": 1, "kind": "final", "sender": "ugv-1", "mission_id": MID,
              "archive": [ELITE], "stats": {"iterations": 3}, "repair": 2},
    "proposal": PROPOSAL,
    "ack": {"v": 1, "kind": "ack", "sender": "arm-1", "mission_id": MID, "proposal_seq": 4,
            "ok": False, "reason": "times differ"},
    "plan": {"v": 1, "kind": "plan", "sender": "broker", "mission_id": MID,
             "plan_revision": 1, "plan": {"schedules": {}}},
    "state": {"v": 1, "kind": "state", "sender": "ugv-1", "mission_id": MID,
              "phase": "searching", "digest": "0123456789abcdef", "robots": ["ugv-1"],
              "elites": [ELITE], "archive": [ELITE], "search_s": 3.5, "proposal": PROPOSAL,
              "plan_revision": 1, "plan_envelope": b"x"},
    "fault": {"v": 1, "kind": "fault", "sender": "launcher", "mission_id": MID,
              "robot": "mm-1", "action": "kill", "at_s": 5.0},
    "event": {"v": 1, "kind": "event", "sender": "ugv-1", "mission_id": MID,
              "event": "finished", "action": "a", "mission_t": 12.5, "plan_revision": 1},
    "exec": {"v": 1, "kind": "exec", "sender": "broker", "mission_id": MID,
             "command": "hold", "plan_revision": 1, "reason": "mm-1 lost", "allow": ["a"]},
    "amend": {"v": 1, "kind": "amend", "sender": "launcher", "mission_id": MID,
              "request": "r1", "add": {"tree": {"action": "x"}}, "cancel": None},
    # the driver protocol (docs/robots.md): from a controller, maybe another program
    "drive": {"v": 1, "kind": "drive", "sender": "ugv-1", "mission_id": MID,
              "command": "start", "id": "c0ffee01", "action": "a", "step": "travel",
              "place": "ws", "place_xy": [2.0, 0.5], "expected_s": 4.0, "time_scale": 20.0,
              "speed_mps": 0.5, "params": {"from_x": 0.0, "from_y": 0.0}},
    "driver_event": {"v": 1, "kind": "driver_event", "sender": "ugv-1.controller",
                     "mission_id": MID, "command": "c0ffee01", "action": "a",
                     "event": "progress", "stamp": 1.7e9, "fraction": 0.5},
    "driver_state": {"v": 1, "kind": "driver_state", "sender": "ugv-1.controller",
                     "mission_id": MID, "pose": [1.0, 2.0, 0.0], "ready": True,
                     "battery": 0.5, "status": "moving", "stamp": 1.7e9},
    "heartbeat": {"v": 1, "kind": "heartbeat", "sender": "ugv-1.controller",
                  "mission_id": MID, "n": 3, "command": ""},
}
LONG_ID, LONG_TEXT = "x" * (M.MAX_ID + 1), "x" * (M.MAX_TEXT + 1)
COMMON: list[tuple[str, Any]] = [
    ("seq", -1), ("seq", 1.0), ("revision", -1), ("revision", 2**31), ("t", math.nan),
    ("t", math.inf), ("t", -1.0), ("sender", ""), ("sender", LONG_ID), ("mission_id", LONG_ID),
]
#: (kind, field path, bad value)
BAD: list[tuple[str, str, Any]] = [
    ("mission", "seed", -1), ("mission", "mu", 0), ("mission", "k", -1),
    ("mission", "digest", ""), ("mission", "digest", "f" * 65),
    ("mission", "robots", [""]), ("mission", "robots", [LONG_ID]),
    ("mission", "robots", ["r"] * (M.MAX_ROBOTS + 1)), ("mission", "time_limit", -1.0),
    ("mission", "time_limit", math.nan), ("mission", "iterations", -1),
    ("mission", "criteria_override", {"cost": math.nan}),
    ("mission", "criteria_override", {"cost": -1.0}), ("mission", "alternatives", [[""]]),
    ("mission", "source", LONG_TEXT), ("mission", "faults", LONG_TEXT),
    ("mission", "mission", [1]), ("mission", "config", {"population": 1}),
    ("mission", "config", {"rho": 2.0}), ("mission", "config", {"unknown": 1}),
    ("mission", "config", {"sigma1": math.inf}),
    ("mission", "repair", {"id": 1}), ("mission", "repair.id", -1),
    ("mission", "repair.plan_revision", 2**31), ("mission", "repair.at_s", math.nan),
    ("mission", "repair.at_s", -1.0), ("mission", "repair.seed", [[-1]]),
    ("mission", "repair.seed", [[0]] * (M.MAX_ROBOTS + 1)), ("mission", "repair", [1]),
    ("elites", "repair", -1), ("elites", "repair", 1.5), ("final", "repair", -1),
    ("final", "repair", "1"),
    ("elites", "best_score", math.nan), ("elites", "elites.0.makespan", -1.0),
    ("elites", "elites.0.cost", math.inf), ("elites", "elites.0.routes", [[-1]]),
    ("elites", "elites.0.routes", [[M.MAX_ACTIONS]]),
    ("elites", "elites.0.routes", [[]] * (M.MAX_ROBOTS + 1)),
    ("elites", "weights", {"diversification": {"swap": math.nan}}),
    ("elites", "weights", {"diversification": {"swap": -0.5}}),
    ("elites", "weights", {"diversification": {"": 0.5}}),
    ("elites", "weights", {f"s{i}": {"swap": 0.5} for i in range(9)}),
    ("elites", "weights", {"diversification": {f"op{i}": 0.5 for i in range(1001)}}),
    ("elites", "weights", [[0.5, 0.5], [1.0, 0.0]]),  # a matrix: which operator is which?
    ("progress", "phase", ""), ("progress", "phase", "Searching!"),
    ("progress", "phase", "a" * 33), ("progress", "iterations", -1),
    ("progress", "evaluations", 2.5), ("progress", "best_makespan", math.inf),
    ("progress", "best_cost", -1.0), ("progress", "best_score", math.inf),
    ("progress", "elapsed_s", math.nan), ("progress", "error", LONG_TEXT),
    ("control", "command", "go"), ("control", "robots", [""]),
    ("control", "reason", LONG_TEXT),
    ("final", "archive.0.makespan", math.nan), ("final", "archive.0.routes", [["0"]]),
    ("final", "stats", [1]),
    ("proposal", "makespan", math.inf), ("proposal", "cost", -1.0),
    ("proposal", "routes", [[-1]]), ("proposal", "digest", ""),
    ("proposal", "schedules.ugv-1.0.action", ""),
    ("proposal", "schedules.ugv-1.0.start_s", math.nan),
    ("proposal", "schedules.ugv-1.0.finish_s", -1.0),
    ("proposal", "schedules.ugv-1.0", {"action": "a", "start_s": 5.0, "finish_s": 4.0}),
    ("ack", "proposal_seq", -1), ("ack", "ok", 1), ("ack", "reason", LONG_TEXT),
    ("plan", "plan_revision", -1), ("plan", "plan", "notaplan"),
    ("state", "phase", ""), ("state", "search_s", -1.0), ("state", "plan_revision", -1),
    ("state", "digest", ""), ("state", "robots", [""]),
    ("state", "elites.0.routes", [[-1]]), ("state", "archive.0.makespan", math.nan),
    ("state", "proposal.makespan", math.nan), ("state", "plan_envelope", "x"),
    ("fault", "action", "explode"), ("fault", "at_s", -1.0), ("fault", "robot", ""),
    ("event", "event", "exploded"), ("event", "mission_t", math.nan),
    ("event", "mission_t", -1.0), ("event", "action", LONG_ID),
    ("event", "plan_revision", -1), ("exec", "command", "stop"),
    ("exec", "reason", LONG_TEXT), ("exec", "allow", [""]), ("exec", "allow", "a"),
    ("exec", "allow", [LONG_ID]), ("amend", "request", ""), ("amend", "cancel", ""),
    ("amend", "add", [1]),
    ("drive", "command", "explode"), ("drive", "id", ""), ("drive", "id", "a/b"),
    ("drive", "id", "x" * 65), ("drive", "step", "fly"), ("drive", "place_xy", [1.0]),
    ("drive", "place_xy", [math.nan, 0.0]), ("drive", "place_xy", [1e8, 0.0]),
    ("drive", "expected_s", -1.0), ("drive", "expected_s", math.inf),
    ("drive", "time_scale", 0.0), ("drive", "speed_mps", -1.0),
    ("drive", "params", {"k": [1]}), ("drive", "params", {"k": "x" * 201}),
    ("drive", "params", {str(i): 1 for i in range(33)}),
    ("driver_event", "event", "exploded"), ("driver_event", "stamp", -1.0),
    ("driver_event", "fraction", 1.5), ("driver_event", "reason", "x" * 1001),
    ("driver_event", "command", ""),
    ("driver_state", "pose", [1.0, 2.0]), ("driver_state", "pose", [1.0, math.inf, 0.0]),
    ("driver_state", "battery", 2.0), ("driver_state", "status", "flying"),
    ("driver_state", "ready", 1), ("heartbeat", "n", -1), ("heartbeat", "command", "x" * 65),
]
CASES = BAD + [(kind, field, value) for kind in KINDS for field, value in COMMON]


def _set(raw: dict[str, Any], path: str, value: Any) -> None:
    *parents, last = path.split(".")
    node: Any = raw
    for p in parents:
        node = node[int(p)] if p.isdigit() else node[p]
    node[int(last) if last.isdigit() else last] = value


def test_every_kind_has_a_good_sample_that_decodes() -> None:
    assert set(GOOD) == set(KINDS)
    for kind, raw in GOOD.items():
        c = Codec(MID)
        assert c.decode(msgpack.packb(raw, use_bin_type=True), (kind,)) is not None, kind
        assert schema_problems(raw) == []


@pytest.mark.parametrize("kind, path, value", CASES,
                         ids=[f"{k}.{p}={str(v)[:12]}" for k, p, v in CASES])
def test_a_bad_field_is_dropped_and_named(kind: str, path: str, value: Any) -> None:
    raw = copy.deepcopy(GOOD[kind])
    _set(raw, path, value)
    c = Codec(MID)
    assert c.decode(msgpack.packb(raw, use_bin_type=True), (kind,)) is None
    assert c.stats.dropped == {"schema": 1}, c.stats.as_dict()
    problems = schema_problems(raw)
    field = path.split(".")[0]
    assert any(p.startswith(f"{kind}.{field}") for p in problems), problems


def test_every_problem_of_a_message_is_named() -> None:
    raw = dict(GOOD["progress"], iterations=-1, best_cost=math.nan, phase="")
    problems = schema_problems(raw)
    for field in ("iterations", "best_cost", "phase"):
        assert any(p.startswith(f"progress.{field}:") for p in problems), problems
