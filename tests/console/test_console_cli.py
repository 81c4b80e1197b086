"""How the console is started: ``mrplan console``'s defaults (loopback, port 8080), ``mrplan
run --console [PORT]`` and ``make run-greenhouse CONSOLE=1`` (what make would run, not
run), and the command line of the child the launcher starts (the launcher's key, the
token kept off it)."""

from __future__ import annotations

import subprocess
from pathlib import Path

from agents.console_child import console_command
from mrplan.cli import build_parser

ROOT = Path(__file__).resolve().parents[2]


def test_mrplan_console_binds_loopback_on_8080_by_default() -> None:
    a = build_parser().parse_args(["console", "greenhouse-4"])
    assert (a.mission_id, a.host, a.port) == ("greenhouse-4", "127.0.0.1", 8080)
    a = build_parser().parse_args(["console", "m", "--port", "0", "--team", "t.json",
                                   "--key", "viewer.key"])
    assert (a.port, a.team, a.key) == (0, "t.json", "viewer.key")


def test_mrplan_run_console_flag() -> None:
    p = build_parser()
    assert p.parse_args(["run", "greenhouse"]).console is None
    assert p.parse_args(["run", "greenhouse", "--console"]).console == 8080
    assert p.parse_args(["run", "greenhouse", "--console=9001"]).console == 9001


def test_make_run_greenhouse_console() -> None:
    def dry(*args: str) -> str:
        return subprocess.run(["make", "-n", "run-greenhouse", *args], cwd=ROOT, check=True,
                              capture_output=True, text=True, timeout=30).stdout

    out = dry("CONSOLE=1", "EXECUTE=1")
    assert "--console=8080" in out and "--execute" in out
    assert "--console=9002" in dry("CONSOLE=9002")
    assert "--console" not in dry()


def test_the_console_child_signs_with_the_launchers_key(tmp_path: Path) -> None:
    key = tmp_path / "launcher.key"
    key.write_text("k")
    cmd, token, port = console_command("m", 8123, "tcp", ["tcp/127.0.0.1:7447"],
                                       {"team": str(tmp_path / "team.json"), "key": str(key)},
                                       None)
    assert port == 8123 and len(token) >= 20 and token not in " ".join(cmd)
    i = cmd.index("console")
    assert cmd[i:i + 4] == ["console", "m", "--port", "8123"]
    assert cmd[cmd.index("--key") + 1] == str(key) and "--connect" in cmd
    assert cmd[cmd.index("--listen") + 1] == "tcp/127.0.0.1:0"
