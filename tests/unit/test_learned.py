"""Estimates learned from execution (``mission.learned``): a report's actual against planned
durations per robot and action type, and ``mrplan plan --durations`` planning with them."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from mission.errors import MissionError
from mission.learned import apply_durations, duration_stats, read_durations
from mrplan.cli import main

TINY = str(Path(__file__).resolve().parents[1] / "data" / "tiny.yaml")


def _e(action: str, start: float, finish: float, p0: float, p1: float,
       attempts: int = 1) -> dict[str, object]:
    return {"action": action, "status": "done", "start_s": start, "finish_s": finish,
            "planned_start_s": p0, "planned_finish_s": p1, "attempts": attempts}


def test_stats_per_robot_and_type_from_first_attempts_only() -> None:
    stats = duration_stats({
        "ugv-1": [_e("o_A(1.0.0)", 0, 12, 0, 10), _e("o_A(2.0.0)", 20, 38, 20, 30),
                  _e("o_B(1.0.0)", 40, 45, 40, 50), _e("o_A(3.0.0)", 50, 90, 50, 60, 2)],
        "arm-1": [{"action": "x", "status": "waiting", "start_s": None, "finish_s": None,
                   "planned_start_s": 0, "planned_finish_s": 5}]})
    assert stats == {"ugv-1": {"o_A": {"n": 2, "planned_s": 20.0, "actual_s": 30.0,
                                       "ratio": 1.5},
                               "o_B": {"n": 1, "planned_s": 10.0, "actual_s": 5.0,
                                       "ratio": 0.5}}}


def test_a_robots_learned_ratio_becomes_its_own_estimate() -> None:
    mission = {"actions": [{"id": "move-1", "by": {"ugv": {"duration_s": 4, "cost_kj": 1},
                                                   "ugv-2": {"duration_s": 6}}},
                           {"id": "weld", "by": {"arm": {"duration_s": 10}}}]}
    out = apply_durations(mission, {"ugv-1": {"move-1": 1.5}, "ugv-2": {"move-1": 0.5},
                                    "arm-1": {"other": 2.0}},
                          {"ugv-1": "ugv", "ugv-2": "ugv", "arm-1": "arm"})
    by = out["actions"][0]["by"]
    assert by["ugv-1"] == {"duration_s": 6.0, "cost_kj": 1} and by["ugv-2"] == {"duration_s": 3.0}
    assert by["ugv"] == {"duration_s": 4, "cost_kj": 1}  # the others keep the mission's
    assert out["actions"][1]["by"] == {"arm": {"duration_s": 10}}
    assert mission["actions"][0]["by"]["ugv-2"] == {"duration_s": 6}  # not changed in place


def test_plan_with_durations_plans_with_the_learned_estimates(tmp_path: Path) -> None:
    report = tmp_path / "report.json"
    # every robot twice as slow at move-1 as planned, ugv-2 at scan too
    report.write_text(json.dumps({"execution": {"durations": {
        "ugv-1": {"move-1": {"n": 1, "ratio": 2.0}},
        "ugv-2": {"move-1": {"n": 1, "ratio": 2.0}, "scan": {"n": 1, "ratio": 2.0}}}}}))
    plain, learned = tmp_path / "plain.json", tmp_path / "learned.json"
    for out, extra in ((plain, []), (learned, ["--durations", str(report)])):
        assert main(["plan", TINY, "--solver", "greedy", "--out", str(out), *extra]) == 0
    durations = {}
    for name, path in (("plain", plain), ("learned", learned)):
        plan = json.loads(path.read_text())
        durations[name] = {e["action"]: (r, e["finish_s"] - e["start_s"])
                           for r, es in plan["schedules"].items() for e in es}
    robot, d = durations["learned"]["move-1"]
    assert d == pytest.approx({"ugv-1": 8.0, "ugv-2": 12.0}[robot])
    assert durations["plain"]["move-1"][1] in (4.0, 6.0)


def test_a_bad_report_is_named(tmp_path: Path) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"ugv-1": {"move-1": {"ratio": 99}}}))
    with pytest.raises(MissionError, match=r"ugv-1\.move-1\.ratio"):
        read_durations(bad)
    bad.write_text("[1]")
    with pytest.raises(MissionError, match="no execution.durations"):
        read_durations(bad)
