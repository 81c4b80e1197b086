"""The `mrplan` command line: export and greedy plan for every greenhouse setup (each plan
checked by the independent validator), bad input ends with a message, never a traceback.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from validator import check_plan

from mrplan.cli import main

ROOT = Path(__file__).resolve().parents[2]
DATA = Path(__file__).resolve().parents[1] / "data"
TINY = str(DATA / "tiny.yaml")


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize("setup", [1, 2, 3, 4, 5])
def test_greenhouse_export_and_greedy_plan(
    setup: int, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    mission_file = tmp_path / "mission.json"
    plan_file = tmp_path / "out" / "plan.json"
    code, out, _ = run(capsys, "export", "greenhouse", "--setup", str(setup),
                       "--out", str(mission_file))
    assert code == 0 and out == ""
    code, out, _ = run(capsys, "plan", "greenhouse", "--setup", str(setup), "--solver", "greedy",
                       "--out", str(plan_file))
    assert code == 0 and out == ""
    mission = json.loads(mission_file.read_text())
    plan = json.loads(plan_file.read_text())
    assert mission["setup"] == setup
    assert plan["mission_id"] == f"greenhouse-{setup}" and plan["setup"] == setup
    assert check_plan(mission, plan) == []
    robots = {r["id"] for r in mission["robots"]}
    assert set(plan["schedules"]) == robots
    assert plan["makespan_s"] > 0 and plan["cost_kj"] > 0


def test_export_and_plan_to_standard_output(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run(capsys, "export", TINY)
    assert code == 0
    mission = json.loads(out)
    assert mission["name"] == "tiny"
    code, out, _ = run(capsys, "plan", TINY, "--solver", "greedy")
    assert code == 0
    plan = json.loads(out)
    assert plan["mission_id"] == "tiny"
    assert check_plan(mission, plan) == []


def test_mission_file_with_setup_and_mission_id(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run(capsys, "plan", TINY, "--solver", "greedy", "--setup", "7")
    assert code == 0 and json.loads(out)["mission_id"] == "tiny-7"
    code, out, _ = run(capsys, "plan", TINY, "--solver", "greedy", "--mission-id", "m42")
    assert code == 0 and json.loads(out)["mission_id"] == "m42"


def test_criteria_override(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run(capsys, "plan", TINY, "--solver", "greedy", "--criteria", "makespan=1,cost=0")
    assert code == 0
    assert json.loads(out)["criteria"] == {"makespan": 1.0, "cost": 0.0}
    code, out, _ = run(capsys, "export", TINY, "--criteria", "makespan=3,cost=1")
    assert code == 0
    assert json.loads(out)["criteria"] == pytest.approx({"makespan": 0.75, "cost": 0.25,
                                                         "quality": 0.0})


def test_bad_criteria(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = run(capsys, "plan", TINY, "--solver", "greedy",
                         "--criteria", "speed=1,cost=lots")
    assert code == 2 and out == ""
    assert "speed=1" in err and "cost=lots" in err and "Traceback" not in err


def test_bad_mission_file_lists_every_problem(capsys: pytest.CaptureFixture[str]) -> None:
    path = str(DATA / "bad_many.yaml")
    for command in (["plan", path, "--solver", "greedy"], ["export", path]):
        code, out, err = run(capsys, *command)
        assert code == 2 and out == ""
        assert "Traceback" not in err
        assert "7 problems" in err
        for needle in ("robots[1](r1): duplicate robot id", "robots[1](r1).start",
                       "'nowhere'", "actions[3](c): duplicate action id", "actions[1](b).at",
                       "'attic'", "'ghost'", "precedence[0]", "precedence[1]", "'zz'"):
            assert needle in err, needle
        assert err.count(path) >= 7  # every problem names the file


def test_bad_numbers_file(capsys: pytest.CaptureFixture[str]) -> None:
    code, _, err = run(capsys, "plan", str(DATA / "bad_numbers.json"), "--solver", "greedy")
    assert code == 2 and "Traceback" not in err
    for needle in ("speed_mps", "actions[0](a).by.ugv.duration_s",
                   "actions[1](b).by.ugv.duration_s", "actions[2](c).by.ugv.cost_kj"):
        assert needle in err


@pytest.mark.parametrize("name, line", [("malformed.yaml", 4), ("malformed.json", 3)])
def test_malformed_file_names_file_and_line(
    name: str, line: int, capsys: pytest.CaptureFixture[str]
) -> None:
    path = str(DATA / name)
    code, out, err = run(capsys, "export", path)
    assert code == 2 and out == ""
    assert f"{path}:{line}:" in err
    assert "Traceback" not in err


def test_missing_file(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    path = str(tmp_path / "nope.yaml")
    code, out, err = run(capsys, "plan", path, "--solver", "greedy")
    assert code != 0 and out == ""
    assert path in err and "no such file" in err
    assert "Traceback" not in err


def test_unknown_scenario_and_setup(capsys: pytest.CaptureFixture[str]) -> None:
    code, _, err = run(capsys, "export", "forest")
    assert code != 0
    assert "forest" in err and "greenhouse" in err and "Traceback" not in err
    code, _, err = run(capsys, "export", "greenhouse", "--setup", "9")
    assert code != 0
    assert "--setup" in err and "9" in err and "1, 2, 3, 4, 5" in err


def test_usage_errors_exit_non_zero(capsys: pytest.CaptureFixture[str]) -> None:
    for argv in ([], ["plan"], ["plan", TINY, "--solver", "magic"]):
        assert main(argv) == 2  # argparse's usage error, returned rather than raised
    capsys.readouterr()


def test_in_a_separate_process(tmp_path: Path) -> None:
    """The real entry point: JSON on stdout, a valid plan; bad input: status 2, no traceback."""
    exe = Path(sys.executable).parent / "mrplan"
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "mrplan"]

    def mrplan(*argv: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run([*cmd, *argv], cwd=ROOT, capture_output=True, text=True,
                              timeout=120)

    done = mrplan("plan", "greenhouse", "--setup", "4", "--solver", "greedy")
    assert done.returncode == 0, done.stderr
    plan = json.loads(done.stdout)
    exported = mrplan("export", "greenhouse", "--setup", "4", "--out", str(tmp_path / "m.json"))
    assert exported.returncode == 0, exported.stderr
    assert check_plan(json.loads((tmp_path / "m.json").read_text()), plan) == []

    bad = mrplan("plan", str(DATA / "bad_many.yaml"), "--solver", "greedy")
    assert bad.returncode == 2
    assert "Traceback" not in bad.stderr and "7 problems" in bad.stderr
    assert bad.stdout == ""
    missing = mrplan("export", str(tmp_path / "missing.json"))
    assert missing.returncode != 0 and "missing.json" in missing.stderr
    assert "Traceback" not in missing.stderr


def test_no_warning_noise_when_some_actions_are_impossible(capsys: pytest.CaptureFixture[str]) -> None:
    """Setup 1 has no mobile manipulator: 40 actions nobody can do, and no RuntimeWarning."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        code, out, err = run(capsys, "plan", "greenhouse", "--setup", "1", "--solver", "greedy")
    assert code == 0, err
    assert "Warning" not in err
