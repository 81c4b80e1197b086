"""A large team over the network (issue 13): ``mrplan run`` with 16 robot processes on a
generated greenhouse ends with a plan that the independent validator accepts, every robot
having sent its archive and acknowledged its schedule, and the gossip budget holding.

The machine may be crowded (16 robot processes, the broker and the launcher on two cores,
other jobs besides): the test waits on the run's end with a generous deadline, not on
timings; everything the launcher started is killed at teardown (its pids.json)."""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

from procutil import Procs, wait_until
from validator import check_plan


def _mission(tmp: Path, plants: int = 48, team: dict[str, int] | None = None,
             name: str = "scale16") -> tuple[Path, dict]:
    from mission.plan import export_mission
    from mission.problem import compile_mission
    from scenarios.greenhouse import generate_greenhouse

    team = team or {"ugv": 8, "mobile_manipulator": 5, "stationary_manipulator": 3}
    data = generate_greenhouse(plants, math.ceil(plants / 4), team, seed=1)
    data["name"] = name
    path = tmp / f"{name}.json"
    path.write_text(json.dumps(data))
    return path, export_mission(compile_mission(data, name))


def test_a_large_missions_first_plans_come_from_the_broker(procs: Procs, tmp_path: Path) -> None:
    """Over ``CBMConfig.big`` (400) actions the broker builds the first plan of each stage 1
    alternative once, and the relaxation's split as a plan, and every robot takes them
    (after checking them) instead of building them itself: 60 plants, 420 actions, 4
    robots. The robots are released before the pictures are drawn."""
    mission, exported = _mission(tmp_path, 60, {"ugv": 2, "mobile_manipulator": 1,
                                                 "stationary_manipulator": 1}, "big4")
    out, logs = tmp_path / "plan.json", tmp_path / "logs"
    procs.pid_files.append(logs / "pids.json")
    run = procs.start("run", "run", str(mission), "--time-limit", "2", "--seed", "1",
                      "--out", str(out), "--logs", str(logs))
    wait_until(lambda: run.poll() is not None, 240, "mrplan run to end", procs.logs, poll=0.5)
    assert run.returncode == 0, procs.logs()
    plan = json.loads(out.read_text())
    assert check_plan(exported, plan) == []
    stats = plan["stats"]
    robots = [r["id"] for r in exported["robots"]]
    # the robots are released before the pictures are drawn: every robot's last log line
    # (its exit) and the broker's "released" come before the first picture is written
    pictures = [tmp_path / n for n in ("gantt.png", "front.png", "tree.png")]
    assert all(p.is_file() for p in pictures), procs.logs()
    first_picture = min(p.stat().st_mtime for p in pictures)
    for r in robots:
        assert (logs / f"{r}.log").stat().st_mtime <= first_picture, (r, procs.logs())
    broker_log = (logs / "broker.log").read_text()
    drawn = broker_log.index("pictures: ")
    assert broker_log.index("robots released") < drawn
    assert all(broker_log.index(f"robot {r} left") < drawn for r in robots), broker_log
    assert stats["consensus"]["acks"] == {r: "ok" for r in robots}
    roster = stats["faults"]["rosters"][0]
    assert roster["first_plans"] == roster["alternatives"] > 0
    assert roster["split_plans"] == 1  # the relaxation's split, taken by every robot
    assert {r: stats["per_robot"][r]["split_plans_taken"] for r in robots} == \
        {r: 1 for r in robots}
    # stage 1 came with the mission too: no robot ran it again
    assert all(stats["per_robot"][r]["stage1_taken"] for r in robots)
    assert all(stats["per_robot"][r]["ready_s"] > 0 and stats["per_robot"][r]["ready_cpu_s"] > 0
               for r in robots)
    assert {r: stats["per_robot"][r]["first_plans_taken"] for r in robots} == \
        {r: roster["alternatives"] for r in robots}


def test_sixteen_robot_processes_end_with_a_valid_plan(procs: Procs, tmp_path: Path) -> None:
    mission, exported = _mission(tmp_path)
    out, logs = tmp_path / "plan.json", tmp_path / "logs"
    procs.pid_files.append(logs / "pids.json")
    t0 = time.monotonic()
    run = procs.start("run", "run", str(mission), "--time-limit", "4", "--seed", "1",
                      "--out", str(out), "--logs", str(logs), "--no-pictures")
    wait_until(lambda: run.poll() is not None, 240, "mrplan run to end", procs.logs, poll=0.5)
    assert run.returncode == 0, procs.logs()
    plan = json.loads(out.read_text())
    assert check_plan(exported, plan) == []
    stats = plan["stats"]
    robots = [r["id"] for r in exported["robots"]]
    assert len(robots) == 16 and stats["agents"] == 16
    assert sorted(stats["merge"]["archives_from"]) == sorted(robots)
    assert stats["consensus"]["acks"] == {r: "ok" for r in robots}
    per = stats["per_robot"]
    assert all(per[r]["evaluations"] > 0 for r in robots)
    # the gossip budget: no robot sent elites more often than the team's budget allows
    from agents.robot.phase import TEAM_ELITES_PER_S

    for r in robots:
        elites = per[r].get("out_by_kind", {}).get("elites", 0)
        assert elites <= 1 + per[r]["search_wall_s"] * TEAM_ELITES_PER_S / 16 + 1, (r, elites)
    assert time.monotonic() - t0 < 240
