"""The command line's conventions (issue 11): --version, -v/-q on either side of the
subcommand, help and defaults on every flag, bad flag values exit 2 naming the flag, --out
checked before the work starts and a finished plan never lost, the exit statuses documented.
All in one process (main() returns the exit status)."""

from __future__ import annotations

import argparse
import json
import re
import time
from pathlib import Path

import pytest

import mrplan.output
from mrplan.cli import build_parser, main
from mrplan.commands import _result_status
from mrplan.conventions import EXIT_STATUSES, every_subparser, log_level

ROOT = Path(__file__).resolve().parents[2]
TINY = str(ROOT / "tests" / "data" / "tiny.yaml")


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_version(capsys: pytest.CaptureFixture[str]) -> None:
    from importlib.metadata import version

    code, out, _ = run(capsys, "--version")
    assert code == 0 and out.strip() == f"mrplan {version('mrplan')}"


@pytest.mark.parametrize("argv, level", [
    (["plan", TINY], 20),
    (["-v", "plan", TINY], 10),
    (["plan", TINY, "-v"], 10),
    (["plan", "-q", TINY], 30),
    (["-q", "plan", TINY, "-q"], 40),
    (["-v", "plan", TINY, "-q"], 20),
    (["robot", "r1", "--mission-id", "m", "--verbose"], 10),
    (["result", "m", "--quiet"], 30),
])
def test_verbosity_on_either_side_of_the_subcommand(argv: list[str], level: int) -> None:
    assert log_level(build_parser().parse_args(argv)) == level


def test_debug_after_the_subcommand(capsys: pytest.CaptureFixture[str],
                                    monkeypatch: pytest.MonkeyPatch) -> None:
    import mrplan.cli

    def boom(args: argparse.Namespace) -> int:
        raise RuntimeError("a bug")

    monkeypatch.setattr(mrplan.cli, "cmd_export", boom)
    code, _, err = run(capsys, "export", TINY)
    assert code == 1 and "internal error: RuntimeError: a bug" in err
    with pytest.raises(RuntimeError):
        main(["export", TINY, "--debug"])


def every_parser() -> list[argparse.ArgumentParser]:
    parser = build_parser()
    return [parser, *every_subparser(parser)]


def test_every_flag_of_every_command_has_help() -> None:
    missing = [f"{p.prog} {a.option_strings or a.dest}" for p in every_parser()
               for a in p._actions if not a.help and not isinstance(a, (
                   argparse._HelpAction, argparse._SubParsersAction))]
    assert missing == []
    commands = {p.prog.split()[-1] for p in every_parser()}
    assert {"plan", "run", "broker", "robot", "replan", "result", "export"} <= commands


@pytest.mark.parametrize("command, flag, shown", [
    ("plan", "--agents", "(default: 3)"),
    ("plan", "--mu", "(default: 10)"),
    ("plan", "--solver", "(default: cbm)"),
    ("run", "--time-limit", "(default: 10.0)"),
    ("broker", "--ack-timeout", "(default: 5.0)"),
    ("robot", "--wait-timeout", "(default: 120.0)"),
    ("result", "--timeout", "(default: 2.0)"),
    ("result", "--mode", "(default: client)"),
])
def test_help_shows_defaults(capsys: pytest.CaptureFixture[str], command: str, flag: str,
                             shown: str) -> None:
    code, out, _ = run(capsys, command, "--help")
    assert code == 0
    text = " ".join(out[out.index("options:"):].split())  # argparse wraps the lines
    after = text[text.index(flag + " "):]
    assert shown in after[:400]


def test_mission_help_lists_every_scenario_form(capsys: pytest.CaptureFixture[str]) -> None:
    for command in ("plan", "export", "run", "broker", "replan"):
        _, out, _ = run(capsys, command, "--help")
        text = "".join(out.split())  # argparse wraps (and hyphenates) the lines
        for form in ("missionfile(JSONorYAML", "greenhouse(with--setup1..5)",
                     "jobshop:NAME|PATH", "fjsp:NAME|PATH", "cmdvrp:NAME|PATH[+prec]"):
            assert form in text, (command, form)


BAD_VALUES = [("--time-limit", "-1"), ("--time-limit", "0"), ("--time-limit", "soon"),
              ("--agents", "0"), ("--iterations", "-1"), ("--iterations", "0"),
              ("--mu", "0"), ("--seed", "-3"), ("--criteria", "makespan=x"),
              ("--criteria", "speed=1")]


@pytest.mark.parametrize("command", ["plan", "replan", "run", "broker"])
@pytest.mark.parametrize("flag, value", BAD_VALUES)
def test_bad_flag_values_exit_2_naming_the_flag(
    capsys: pytest.CaptureFixture[str], command: str, flag: str, value: str
) -> None:
    if flag == "--agents" and command in ("run", "broker"):
        pytest.skip("one agent per robot there")
    code, out, err = run(capsys, command, TINY, f"{flag}={value}")
    assert code == 2 and out == ""
    assert f"mrplan {command}: {flag}: " in err and value in err
    assert "internal error" not in err and "in the mission" not in err


@pytest.mark.parametrize("argv, flag", [
    (["robot", "r1", "--mission-id", "m", "--wait-timeout", "0"], "--wait-timeout"),
    (["robot", "r1", "--mission-id", "m", "--seed", "-1"], "--seed"),
    (["run", TINY, "--stall", "-2"], "--stall"),
    (["run", TINY, "--replan-at", "-5"], "--replan-at"),
    (["broker", TINY, "--replan-time", "-1"], "--replan-time"),
    (["replan", TINY, "--plan", "p.json", "--at", "-1"], "--at"),
    (["result", "m", "--timeout", "0"], "--timeout"),
    (["result", "m", "--wait", "-1"], "--wait"),
])
def test_more_bad_values(capsys: pytest.CaptureFixture[str], argv: list[str], flag: str) -> None:
    code, _, err = run(capsys, *argv)
    assert code == 2 and f"mrplan {argv[0]}: {flag}: " in err


def test_good_criteria_still_reach_the_mission(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run(capsys, "plan", TINY, "--solver", "greedy", "--criteria",
                       "makespan=1,cost=0")
    assert code == 0 and json.loads(out)["criteria"] == {"makespan": 1.0, "cost": 0.0}


# --------------------------------------------------------------------------- --out


def test_unwritable_out_fails_before_the_search(capsys: pytest.CaptureFixture[str],
                                                tmp_path: Path) -> None:
    blocker = tmp_path / "a-file"
    blocker.write_text("x")
    for out, why in ((blocker / "plan.json", "is not a directory"),
                     (tmp_path, "is a directory"),
                     (blocker / "deeper" / "plan.json", "is not a directory")):
        t0 = time.perf_counter()
        code, stdout, err = run(capsys, "plan", TINY, "--time-limit", "30", "--out", str(out))
        assert time.perf_counter() - t0 < 10  # not after 30 s of search
        assert code == 2 and stdout == ""
        assert f"mrplan plan: --out: cannot write {out}" in err and why in err
        assert "internal error" not in err and "in the mission" not in err


def test_out_check_leaves_nothing_behind(capsys: pytest.CaptureFixture[str],
                                         tmp_path: Path) -> None:
    out = tmp_path / "new" / "dirs" / "plan.json"
    code, _, _ = run(capsys, "plan", str(tmp_path / "missing.yaml"), "--out", str(out))
    assert code == 2 and not (tmp_path / "new").exists()  # the check made and removed them
    code, _, _ = run(capsys, "plan", TINY, "--solver", "greedy", "--out", str(out))
    assert code == 0 and json.loads(out.read_text())["mission_id"] == "tiny"


def test_other_commands_check_out_too(capsys: pytest.CaptureFixture[str],
                                      tmp_path: Path) -> None:
    for argv in (["export", TINY], ["schema"], ["run", TINY], ["broker", TINY],
                 ["result", "m"], ["replan", TINY, "--plan", "p.json", "--at", "1"]):
        code, _, err = run(capsys, *argv, "--out", str(tmp_path))
        assert code == 2 and "--out: cannot write" in err, argv


def test_a_plan_that_cannot_be_written_is_printed(capsys: pytest.CaptureFixture[str],
                                                  monkeypatch: pytest.MonkeyPatch,
                                                  tmp_path: Path) -> None:
    def refuse(self: Path, *args: object, **kwargs: object) -> int:
        raise OSError(28, "No space left on device")

    # the check passes, the write itself fails (a disk that filled up during the search)
    monkeypatch.setattr(mrplan.output.Path, "write_text", refuse)
    out = tmp_path / "plan.json"
    code, stdout, err = run(capsys, "plan", TINY, "--solver", "greedy", "--out", str(out))
    assert code == 6
    assert f"could not write {out} (No space left on device)" in err
    plan = json.loads(stdout)
    assert plan["mission_id"] == "tiny" and plan["schedules"]


# --------------------------------------------------------------------------- exit statuses


def test_exit_statuses_in_help_and_readme(capsys: pytest.CaptureFixture[str]) -> None:
    _, out, _ = run(capsys, "--help")
    assert "exit statuses:" in out
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    section = readme[readme.index("## Exit statuses"):]
    section = section[:section.find("\n## ", 5)]
    for code, _ in EXIT_STATUSES:
        assert re.search(rf"^\s+{code}\s", out, re.M), code
        assert re.search(rf"^\| {code} \|", section, re.M), code


def test_result_status_is_0_only_with_the_final_plan(capsys: pytest.CaptureFixture[str]) -> None:
    plain = argparse.Namespace(status=False, wait=None)
    status = argparse.Namespace(status=True, wait=None)
    assert _result_status({"mission_id": "m", "schedules": {}}, plain) == 0
    assert _result_status({"status": "waiting"}, plain) == 3
    assert _result_status({"status": "planning", "planning_s": 2.0}, plain) == 3
    assert _result_status({"status": "planning"}, argparse.Namespace(status=False, wait=5.0)) == 3
    assert _result_status({"status": "planning"}, status) == 3
    assert _result_status({"status": "done"}, status) == 0
    assert "not final" in capsys.readouterr().err


# --------------------------------------------------------------------------- progress


class FakeTerminal:
    def __init__(self, tty: bool) -> None:
        self.tty = tty
        self.text = ""

    def isatty(self) -> bool:
        return self.tty

    def fileno(self) -> int:
        raise ValueError("no file")

    def write(self, s: str) -> int:
        self.text += s
        return len(s)

    def flush(self) -> None:
        pass


@pytest.mark.parametrize("tty, enabled, shown", [
    (True, None, True), (False, None, False), (False, True, True), (True, False, True)])
def test_progress_only_on_a_terminal_or_when_asked(tty: bool, enabled: bool | None,
                                                   shown: bool) -> None:
    from mrplan.progress import Progress

    stream = FakeTerminal(tty)
    with Progress(stream, enabled=enabled, period=0.05) as progress:  # type: ignore[arg-type]
        progress.on_progress(0.1, 92.1, 3.25)
        for _ in range(7):
            assert progress.ticker(1.0) is False  # counts, never stops
        time.sleep(0.3)
    if not shown:
        assert stream.text == ""
        return
    lines = [line for line in re.split(r"[\r\n]", stream.text) if line.strip()]
    assert len(lines) >= 3  # one a period, and the last state at the end
    assert re.search(r"\[\s+0\.\d s\] planning\s+\| best 92\.1 s 3\.25 kJ \| 7 it$", lines[-1])
    assert ("\033[K" in stream.text) == tty  # redrawn in place on a terminal only


def test_plan_progress_lines(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = run(capsys, "plan", TINY, "--time-limit", "1.5", "--progress")
    assert code == 0 and json.loads(out)["mission_id"] == "tiny"
    lines = re.findall(r"^\[\s+(\d+\.\d) s\] planning\s+\| best [\d.]+ s [\d.]+ kJ \| (\d+) it$",
                       err, re.M)
    assert len(lines) >= 2 and int(lines[-1][1]) > 0
    code, out, err = run(capsys, "plan", TINY, "--iterations", "20")
    assert code == 0 and " it\n" not in err  # not a terminal, not asked: silent


def test_plot_out_is_a_directory_and_may_exist(capsys: pytest.CaptureFixture[str],
                                               tmp_path: Path) -> None:
    plan = tmp_path / "plan.json"
    assert main(["plan", TINY, "--solver", "greedy", "--out", str(plan)]) == 0
    (tmp_path / "pics").mkdir()
    code, _, err = run(capsys, "plot", str(plan), "--mission", TINY, "--out",
                       str(tmp_path / "pics"))
    assert code == 0, err


def test_plot_refuses_a_plan_of_another_setup(capsys: pytest.CaptureFixture[str],
                                              tmp_path: Path) -> None:
    """A greenhouse-4 plan drawn as setup 5 (whose robots and actions include setup 4's) is
    refused, headed as a problem in the plan, not in the mission."""
    plan = ROOT / "tests" / "data" / "greenhouse4_plan.json"
    code, _, err = run(capsys, "plot", str(plan), "--mission", "greenhouse", "--setup", "5",
                       "--out", str(tmp_path))
    assert code == 2, err
    assert "1 problem in the plan:" in err and "the plan is of setup 4, --setup 5" in err
    assert not list(tmp_path.glob("*.png"))
