"""The command line's conventions in real processes (issue 11): -v/-q after the subcommand,
and reading a served plan with the `mrplan result` command that `mrplan run --serve` (and
`make run-greenhouse SERVE=1`) prints: exit 3 while planning, 0 with the final plan."""

from __future__ import annotations

import json
import os
import re
import shlex
import subprocess
import sys
import time
from pathlib import Path

from procutil import free_port, kill_groups
from validator import check_plan

ROOT = Path(__file__).resolve().parents[2]
TINY = str(ROOT / "tests" / "data" / "tiny.yaml")


def mrplan(*argv: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "mrplan", *argv], cwd=ROOT,
                          capture_output=True, text=True, timeout=timeout)


def test_verbosity_after_the_subcommand() -> None:
    plain = mrplan("plan", TINY, "--solver", "greedy")
    assert plain.returncode == 0 and "INFO mrplan: tiny: makespan" in plain.stderr
    quiet = mrplan("plan", TINY, "--solver", "greedy", "-q")
    assert quiet.returncode == 0 and "INFO" not in quiet.stderr and json.loads(quiet.stdout)
    loud = mrplan("plan", TINY, "--solver", "greedy", "-v")
    assert loud.returncode == 0 and "DEBUG" in loud.stderr


def _wait_for(path: Path, pattern: str, deadline: float) -> re.Match[str]:
    while time.monotonic() < deadline:
        m = re.search(pattern, path.read_text(errors="replace"))
        if m:
            return m
        time.sleep(0.2)
    raise AssertionError(f"no {pattern!r} in:\n{path.read_text(errors='replace')}")


def _printed(command: str) -> list[str]:
    """The command as pasted in the project's directory: ``mrplan`` where the one on the PATH
    is this venv's, else the venv's own script, run as printed (``.venv/bin/mrplan``)."""
    argv = shlex.split(command)
    if argv[0] == "mrplan":
        return [sys.executable, "-m", "mrplan", *argv[1:]]
    assert Path(argv[0]).name == "mrplan" and (ROOT / argv[0]).is_file(), argv[0]
    return argv


def test_run_serve_prints_result_commands_that_work(tmp_path: Path) -> None:
    ep = f"tcp/127.0.0.1:{free_port()}"
    log_path = tmp_path / "run.log"
    logs = tmp_path / "logs"
    with open(log_path, "w") as log:
        run = subprocess.Popen(
            [sys.executable, "-m", "mrplan", "run", TINY, "--time-limit", "8", "--serve",
             "--listen", ep, "--no-pictures", "--out", str(tmp_path / "plan.json"),
             "--logs", str(logs)], cwd=ROOT, stdout=log, stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL, start_new_session=True, text=True,
            env=dict(os.environ, PYTHONUNBUFFERED="1"))
    try:
        deadline = time.monotonic() + 120
        status_cmd = _wait_for(log_path, r"from another terminal: (\S*mrplan result tiny "
                               r"--status --connect \S+) \(while planning\)", deadline).group(1)
        assert ep in status_cmd
        # while planning: the status object, exit 3 (asked until the broker answers)
        while True:
            res = subprocess.run(_printed(status_cmd), cwd=ROOT, capture_output=True,
                                 text=True, timeout=60)
            if res.returncode != 5 or time.monotonic() > deadline:
                break
            time.sleep(0.2)
        status = json.loads(res.stdout)
        assert status["mission_id"] == "tiny"
        assert res.returncode == (0 if status["status"] == "done" else 3), res.stderr
        assert status["status"] in ("waiting", "planning", "consensus", "done")
        plain = subprocess.run(_printed(status_cmd.replace(" --status", "")), cwd=ROOT,
                               capture_output=True, text=True, timeout=60)
        if plain.returncode == 3:  # not final yet: the status object, and said so
            assert "schedules" not in json.loads(plain.stdout) and "not final" in plain.stderr
        else:
            assert plain.returncode == 0 and "schedules" in json.loads(plain.stdout)
        # after it: the command printed once the plan is written reads the final plan
        result_cmd = _wait_for(log_path, r"serving tiny on \S+: (\S*mrplan result tiny "
                               r"--connect \S+)", deadline).group(1)
        assert result_cmd.endswith(f"mrplan result tiny --connect {ep}")
        res = subprocess.run(_printed(result_cmd), cwd=ROOT, capture_output=True, text=True,
                             timeout=60)
        assert res.returncode == 0, res.stderr
        plan = json.loads(res.stdout)
        exported = json.loads(mrplan("export", TINY).stdout)
        assert check_plan(exported, plan) == []
        assert plan == json.loads((tmp_path / "plan.json").read_text())
        assert run.poll() is None  # still serving, until interrupted
    finally:
        kill_groups([run], [logs / "pids.json"])


def test_make_run_greenhouse_serve_listens_where_result_asks() -> None:
    """`make run-greenhouse SERVE=1` serves on the endpoint `mrplan result` asks by default,
    so the printed `mrplan result greenhouse-4` needs no --connect."""
    from transport.config import DEFAULT_BROKER_ENDPOINT

    dry = subprocess.run(["make", "-n", "run-greenhouse", "SERVE=1"], cwd=ROOT,
                         capture_output=True, text=True, timeout=60)
    assert dry.returncode == 0, dry.stderr
    line = next(ln for ln in dry.stdout.splitlines() if " run greenhouse " in ln)
    assert f"--serve --listen {DEFAULT_BROKER_ENDPOINT}" in line
    assert "--setup 4" in line
    plain = subprocess.run(["make", "-n", "run-greenhouse"], cwd=ROOT,
                           capture_output=True, text=True, timeout=60)
    assert "--serve" not in plain.stdout
