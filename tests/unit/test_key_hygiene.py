"""Key hygiene (issue 22, item 6): ``keys init`` keeps the CA's private key apart from the
members' files, and a run's own keys live in a private directory that dies with the run."""

from __future__ import annotations

import stat
from pathlib import Path

import pytest

from agents.runkeys import private_run_keys, remove_run_keys
from mrplan.cli import main
from transport.identity import load_identity

ROBOTS = ["ugv-1", "arm-1"]


def _mode(p: Path) -> int:
    return stat.S_IMODE(p.stat().st_mode)


def _init(*args: str) -> int:
    return main(["keys", "init", *args, "--robots", ",".join(ROBOTS)])


def test_the_ca_key_is_kept_apart_by_default(tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    d = tmp_path / "team"
    assert _init(str(d)) == 0
    assert not list(d.rglob("ca.key")), "the CA's key among the members' files"
    ca = tmp_path / "team-ca"
    assert _mode(ca) == 0o700 and _mode(ca / "ca.key") == 0o600
    assert (ca / "ca.pem").read_bytes() == (d / "tls" / "ca.pem").read_bytes()
    assert f"CA private key {ca / 'ca.key'}" in capsys.readouterr().out
    # and the members' files still work as they did
    assert load_identity(d / "team.json", d / "ugv-1.key", "ugv-1").id == "ugv-1"


def test_the_ca_key_where_asked_or_nowhere(tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    assert _init(str(tmp_path / "a"), "--ca-dir", str(tmp_path / "offline")) == 0
    assert (tmp_path / "offline" / "ca.key").is_file()
    assert not (tmp_path / "a-ca").exists() and not list((tmp_path / "a").rglob("ca.key"))
    assert _init(str(tmp_path / "b"), "--no-ca-key") == 0
    assert "no CA private key written" in capsys.readouterr().out
    assert not list(tmp_path.glob("b*/**/ca.key")) and not (tmp_path / "b-ca").exists()
    assert (tmp_path / "b" / "tls" / "ca.pem").is_file()


def test_a_ca_dir_inside_the_team_or_holding_a_key_is_refused(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert _init(str(tmp_path / "c"), "--ca-dir", str(tmp_path / "c" / "tls")) == 2
    assert "--ca-dir" in capsys.readouterr().err and not (tmp_path / "c").exists()
    assert _init(str(tmp_path / "d"), "--ca-dir", str(tmp_path / "offline")) == 0
    assert _init(str(tmp_path / "e"), "--ca-dir", str(tmp_path / "offline")) == 2
    assert "holds a ca.key already" in capsys.readouterr().err


def test_a_ca_dir_of_the_users_is_left_as_it_is(tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    """``--ca-dir ~`` made the home directory 0700; ``--ca-dir /tmp`` failed after the
    team's files were written. A directory that holds anything is refused before anything
    is written; an empty one is used, its mode left as it is."""
    home = tmp_path / "home"
    home.mkdir(mode=0o755)
    (home / "notes.txt").write_text("x")
    home.chmod(0o755)
    assert _init(str(tmp_path / "f"), "--ca-dir", str(home)) == 2
    err = capsys.readouterr().err
    assert "--ca-dir" in err and "not empty" in err
    assert _mode(home) == 0o755 and not (tmp_path / "f").exists()
    assert [p.name for p in home.iterdir()] == ["notes.txt"]
    empty = tmp_path / "empty"
    empty.mkdir()
    empty.chmod(0o750)
    assert _init(str(tmp_path / "g"), "--ca-dir", str(empty)) == 0
    assert _mode(empty) == 0o750 and _mode(empty / "ca.key") == 0o600


def test_a_runs_own_keys_are_private_and_removed(tmp_path: Path,
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("TMPDIR", str(tmp_path / "tmp"))
    (tmp_path / "tmp").mkdir()
    import tempfile

    monkeypatch.setattr(tempfile, "tempdir", None)  # read TMPDIR again
    logs = tmp_path / "logs"
    d, team, keys = private_run_keys(logs, ROBOTS, "tiny")
    assert d.parent == tmp_path / "tmp" and _mode(d) == 0o700
    assert set(keys) == {"broker", *ROBOTS, "launcher", *(f"{r}.controller" for r in ROBOTS)}
    assert all(p.parent == d and _mode(p) == 0o600 for p in keys.values())
    assert team == logs / "team.json" and [p.name for p in logs.iterdir()] == ["team.json"]
    assert load_identity(team, keys["broker"], "broker").id == "broker"
    remove_run_keys(d)
    assert not d.exists() and team.is_file()


@pytest.mark.parametrize("command", ["result", "status"])
def test_a_bad_team_file_is_bad_input_not_nobody(command: str, tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    # docs/security.md: a bad team file is named, exit 2 (it was exit 5, "nobody answers")
    rc = main([command, "tiny", "--team", str(tmp_path / "none.json"), "--connect",
               "tcp/127.0.0.1:1", "--timeout", "0.5"])
    assert rc == 2 and "none.json" in capsys.readouterr().err
