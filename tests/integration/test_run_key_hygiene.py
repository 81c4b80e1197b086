"""A run's own keys (issue 22, item 6), with real processes: ``mrplan run`` (signed, no
``--team``) keeps its private keys in a private temporary directory (0700, under
``$TMPDIR``) while it runs and removes it when it ends, normally or on an interrupt; the
logs keep only the team file (public keys)."""

from __future__ import annotations

import signal
import stat
import subprocess
from pathlib import Path

import pytest
from procutil import ROOT, Procs, free_port, wait_until

from transport.identity import load_team

TINY = str(ROOT / "tests" / "data" / "tiny.yaml")
ROBOTS = ("ugv-1", "ugv-2", "arm-1")
#: the run's members with a private key: the broker, each robot and its controller (the
#: other end of the driver protocol, docs/robots.md), the launcher
MEMBERS = {"broker", "launcher", *ROBOTS, *(f"{r}.controller" for r in ROBOTS)}


def _start(procs: Procs, tmp: Path, monkeypatch: pytest.MonkeyPatch,
           time_limit: str) -> tuple[subprocess.Popen[str], Path, Path]:
    tmpdir = tmp / "t"
    tmpdir.mkdir()
    monkeypatch.setenv("TMPDIR", str(tmpdir))  # the children's environment (Procs.start)
    logs = tmp / "logs"
    procs.pid_files.append(logs / "pids.json")
    p = procs.start("run", "run", TINY, "--time-limit", time_limit, "--no-pictures",
                    "--listen", f"tcp/127.0.0.1:{free_port()}", "--out", str(tmp / "plan.json"),
                    "--logs", str(logs))
    def written() -> Path | None:
        d = next(iter(tmpdir.glob("mrplan-tiny-keys-*")), None)
        return d if d is not None and len(list(d.glob("*.key"))) == len(MEMBERS) else None

    key_dir = wait_until(written, 120, "the run's key directory", procs.logs)
    assert stat.S_IMODE(key_dir.stat().st_mode) == 0o700
    keys = sorted(key_dir.glob("*.key"))
    assert {k.stem for k in keys} == MEMBERS
    assert all(stat.S_IMODE(k.stat().st_mode) == 0o600 for k in keys)
    return p, key_dir, logs


def _only_the_team_is_left(key_dir: Path, logs: Path) -> None:
    assert not key_dir.exists(), sorted(key_dir.iterdir())
    assert not list(logs.rglob("*.key")) and not (logs / "keys").exists()
    team = load_team(logs / "team.json")
    assert team.robot_ids == list(ROBOTS) and team.launcher is not None


@pytest.mark.timeout(240)
def test_a_runs_keys_die_with_it(procs: Procs, tmp_path: Path,
                                 monkeypatch: pytest.MonkeyPatch) -> None:
    p, key_dir, logs = _start(procs, tmp_path, monkeypatch, "2")
    assert p.wait(timeout=180) == 0, procs.logs()
    _only_the_team_is_left(key_dir, logs)


@pytest.mark.timeout(240)
def test_an_interrupted_runs_keys_die_with_it(procs: Procs, tmp_path: Path,
                                              monkeypatch: pytest.MonkeyPatch) -> None:
    p, key_dir, logs = _start(procs, tmp_path, monkeypatch, "60")
    wait_until(lambda: "planning" in procs.log("run") or None, 90, "planning", procs.logs)
    p.send_signal(signal.SIGTERM)
    assert p.wait(timeout=60) != 0
    _only_the_team_is_left(key_dir, logs)
