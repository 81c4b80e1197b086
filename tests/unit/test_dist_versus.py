"""The targets of the team-against-one-process rows (benchmarks/dist_versus.py)."""

from __future__ import annotations

from benchmarks.dist_versus import idle_arms_wait, targets

MISSION = {"robots": [{"id": "mm-1", "type": "mobile_manipulator"},
                      {"id": "mm-2", "type": "mobile_manipulator"},
                      {"id": "arm-1", "type": "stationary_manipulator"}]}


def _plan(mm1: float, mm2: float, arm: float) -> dict:
    def one(f: float) -> list[dict]:
        return [{"action": "x", "start_s": 0.0, "finish_s": f}] if f else []
    return {"makespan_s": max(mm1, mm2, arm), "cost_kj": 1.0,
            "schedules": {"mm-1": one(mm1), "mm-2": one(mm2), "arm-1": one(arm)}}


def test_a_mobile_manipulator_done_early_while_the_arm_works_is_idle():
    assert idle_arms_wait(MISSION, _plan(30.0, 90.0, 100.0)) == ["mm-1"]
    assert idle_arms_wait(MISSION, _plan(0.0, 60.0, 100.0)) == ["mm-1"]  # never used
    assert idle_arms_wait(MISSION, _plan(60.0, 90.0, 100.0)) == []
    # the arms done early too: nothing waits for them
    assert idle_arms_wait(MISSION, _plan(30.0, 100.0, 40.0)) == []


def test_the_targets_of_a_comparison():
    rec = {"plants": 1000, "time_limit_s": 10.0, "team_wall_s": 35.0, "team_ok": True,
           "one_ok": True, "team_score": 0.52, "one_score": 0.50,
           "idle_mobile_manipulators": []}
    wall, score, idle = targets([rec], 1000)
    assert wall.passed and score.passed and idle.passed  # +4 %: within 5 %
    worse = {**rec, "team_wall_s": 41.0, "team_score": 0.53, "idle_mobile_manipulators": ["mm-1"]}
    wall, score, idle = targets([worse], 1000)
    assert not wall.passed and not score.passed and not idle.passed
    assert targets([rec], 48)[2].passed is None  # the idle target: the 1,000-plant mission only
