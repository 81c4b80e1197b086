"""``mrplan run --keys DIR`` (issue 12, item 6): a run over TLS only from a ``keys init``
directory, every process with its own Zenoh config (certificate, password, access control)
and signing key. The tiny mission ends with a valid plan, every robot's acknowledgement
signed, and the launcher's fault report (access control lets it put on ``faults`` only)
reaches the broker."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest
from procutil import ROOT, Procs, free_port
from validator import check_plan

from mission.export import export_mission
from mission.problem import compile_mission
from mrplan.cli import main

TINY = ROOT / "tests" / "data" / "tiny.yaml"
ROBOTS = ("ugv-1", "ugv-2", "arm-1")


@pytest.mark.timeout(240)
def test_mrplan_run_over_tls_from_a_keys_directory(procs: Procs, tmp_path: Path) -> None:
    keys = tmp_path / "keys"
    assert main(["keys", "init", str(keys), "--robots", ",".join(ROBOTS),
                 "--mission-id", "tiny"]) == 0
    out, logs = tmp_path / "plan.json", tmp_path / "logs"
    procs.pid_files.append(logs / "pids.json")
    ep = f"tls/127.0.0.1:{free_port()}"
    run = procs.start("run", "run", str(TINY), "--keys", str(keys), "--listen", ep,
                      "--time-limit", "5", "--faults", "kill:ugv-2@1", "--no-pictures",
                      "--out", str(out), "--logs", str(logs))
    try:
        rc = run.wait(timeout=200)
    except subprocess.TimeoutExpired:
        raise AssertionError(f"mrplan run --keys did not end\n{procs.logs()}") from None
    assert rc == 0, procs.logs()
    plan = json.loads(out.read_text())
    assert check_plan(export_mission(compile_mission(TINY)), plan) == []
    assert plan["stats"]["consensus"]["acks"] == {"ugv-1": "ok", "ugv-2": "lost", "arm-1": "ok"}
    # the launcher's signed fault report went through access control to the broker
    (fault,) = plan["stats"]["faults"]["process"]
    assert fault["robot"] == "ugv-2" and fault["detected_after_s"] is not None
    broker = (logs / "broker.log").read_text()
    assert f"listen ['{ep}']" in broker and "signed run" in broker, broker
    for rid in ("ugv-1", "arm-1"):
        text = (logs / f"{rid}.log").read_text()
        assert f"listen ['tls/127.0.0.1:0'] connect ['{ep}']" in text, text
        decode = plan["stats"]["per_robot"][rid]["decode"]
        assert decode.get("ok", 0) > 0 and not decode.get("unsigned"), decode
    assert "Traceback" not in procs.logs()
