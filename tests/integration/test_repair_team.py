"""The repair by the team with real processes (``mrplan run --execute``): a robot killed
mid-execution, the remainder planned by the surviving robots' CBM agents together (seeded
with the plan in force repaired), the revision carried out to the end, each action done
once; while the revision is made, the survivors go on with what the loss does not touch."""

from __future__ import annotations

from procutil import greenhouse_export
from test_execution import _greenhouse_pairs, _starts_after_preds, assert_done_once, run
from test_faults import logs_text
from validator import check_plan


def test_a_robot_killed_mid_execution_the_survivors_plan_the_rest(procs, tmp_path):  # type: ignore[no-untyped-def]
    plan = run(procs, tmp_path, ["greenhouse", "--setup", "4"], "kill:ugv-1@m200", 150,
               "--replan-time", "1")
    ex = assert_done_once(plan)
    assert check_plan(greenhouse_export(4), plan) == []
    _starts_after_preds(ex, _greenhouse_pairs())
    rev = ex["revisions"][0]
    assert rev["cause"] == "lost ugv-1" and rev["alive"] == ["mm-1", "arm-1"]
    by = rev["planned_by"]
    # the survivors' plans, not the broker's fallback
    assert by["by"] == "team" and rev["solver"] == "cbm-team", (by, logs_text(tmp_path))
    assert by["asked"] == ["mm-1", "arm-1"] and by["chosen"] in ("mm-1", "arm-1")
    assert by["seeded"] is True
    for r in ("mm-1", "arm-1"):
        p = by["proposals"][r]
        assert p["plans"] >= 1 and p["valid"] == p["plans"] and p["seeded"] is True, p
        assert p["iterations"] > 0
        log = (tmp_path / "logs" / f"{r}.log").read_text()
        assert f"repair {by['repair_id']} (plan revision 1)" in log
        assert "seeded with the plan in force" in log
    assert by["team_s"] < rev["repair_s"] and rev["fault_to_revision_s"] < 5.0
    assert rev["acks"] == {"mm-1": "ok", "arm-1": "ok"}
    assert plan["revision"] >= 1 and plan["roster"] == ["mm-1", "arm-1"]
    assert all(e["finish_s"] <= rev["at_s"] + 1e-6 for e in ex["executed"]["ugv-1"])
    # while the revision was made, the robots alive started only its frozen horizon
    started = {e["action"] for es in ex["executed"].values() for e in es
               if rev["at_s"] + 1e-6 < e["start_s"] < rev["in_force_s"] - 1e-6}
    assert started <= set(rev["frozen"]), (started, rev["frozen"])
