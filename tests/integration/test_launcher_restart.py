"""``mrplan run`` starts a dead broker again (issue 12): a broker killed with SIGKILL while
the robots search is restarted by the launcher, takes the run back from the robots
(``agents.broker.restore``) and the run ends with a valid plan, exit 0."""

from __future__ import annotations

import json
import os
import signal
from pathlib import Path
from typing import Any

import pytest
from procutil import ROOT, Procs, free_port, wait_until
from validator import check_plan

from mission.export import export_mission
from mission.problem import compile_mission
from transport.config import SessionSettings
from transport.node import Node

TINY = ROOT / "tests" / "data" / "tiny.yaml"
ROBOTS = ["arm-1", "ugv-1", "ugv-2"]


def _status(node: Node) -> dict[str, Any] | None:
    for _, payload in node.get("mrplan/tiny/status", timeout=1.0):
        try:
            return dict(json.loads(payload))
        except ValueError:
            return None
    return None


def _pid(pids: Path, name: str) -> int | None:
    try:
        return int(json.loads(pids.read_text())[name])
    except (OSError, ValueError, KeyError):
        return None


@pytest.mark.timeout(240)
def test_a_broker_killed_under_mrplan_run_is_started_again(procs: Procs, tmp_path: Path) -> None:
    ep = f"tcp/127.0.0.1:{free_port()}"
    out, logs = tmp_path / "plan.json", tmp_path / "logs"
    pids = logs / "pids.json"
    procs.pid_files.append(pids)
    run = procs.start("run", "run", str(TINY), "--time-limit", "8", "--no-pictures",
                      "--listen", ep, "--out", str(out), "--logs", str(logs))
    node = Node(SessionSettings(listen=["tcp/127.0.0.1:0"], connect=[ep]), "test", "tiny")
    try:
        def searching() -> bool:
            st = _status(node)
            return bool(st and st.get("status") == "planning" and st.get("search_s", 0) > 1.0)

        wait_until(searching, 120, "the search", procs.logs, poll=0.1)
        first = _pid(pids, "broker")
        assert first is not None
        os.killpg(first, signal.SIGKILL)  # the broker runs in a session of its own
        wait_until(lambda: _pid(pids, "broker") not in (None, first), 30,
                   "the launcher to start the broker again", procs.logs)
        rc = run.wait(timeout=180)
    finally:
        node.close()
    assert rc == 0, procs.logs()
    plan = json.loads(out.read_text())
    assert check_plan(export_mission(compile_mission(TINY)), plan) == []
    assert sorted(plan["stats"]["faults"]["restored"]["from"]) == ROBOTS
    text = procs.log("run")
    assert "the broker killed by signal 9: starting it again (1 of 3)" in text, text
    assert "Traceback" not in procs.logs()
