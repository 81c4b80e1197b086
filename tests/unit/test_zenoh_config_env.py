"""``ZENOH_CONFIG`` is honoured like ``--zenoh-config`` (the flag wins), as Zenoh's own tools
do; a missing file it names is bad input that names the variable (issue 11)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from mrplan.cli import main
from transport.config import SessionSettings, config_summary, make_config, session_settings
from transport.errors import TransportError


def config_file(path: Path, lease: int) -> str:
    path.write_text(json.dumps({"mode": "peer", "scouting": {"multicast": {"enabled": False}},
                                "transport": {"link": {"tx": {"lease": lease}}}}))
    return str(path)


def test_the_variable_is_the_config_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("ZENOH_CONFIG", config_file(tmp_path / "env.json5", 3100))
    got = config_summary(make_config(session_settings()))
    assert got["transport/link/tx/lease"] == 3100  # the file's own lease is kept
    flag = config_file(tmp_path / "flag.json5", 3200)
    got = config_summary(make_config(session_settings(config_file=flag)))
    assert got["transport/link/tx/lease"] == 3200  # --zenoh-config wins
    monkeypatch.delenv("ZENOH_CONFIG")
    got = config_summary(make_config(SessionSettings()))
    assert got["transport/link/tx/lease"] not in (3100, 3200)


def test_a_missing_file_names_the_variable(tmp_path: Path,
                                           monkeypatch: pytest.MonkeyPatch,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    missing = str(tmp_path / "none.json5")
    monkeypatch.setenv("ZENOH_CONFIG", missing)
    with pytest.raises(TransportError) as info:
        session_settings()
    assert "ZENOH_CONFIG" in str(info.value) and missing in str(info.value)
    session_settings(config_file=config_file(tmp_path / "flag.json5", 3200))  # the flag wins
    assert main(["run", "greenhouse", "--logs", str(tmp_path / "logs")]) == 2
    err = capsys.readouterr().err
    assert "ZENOH_CONFIG" in err and missing in err and "Traceback" not in err
    assert not (tmp_path / "logs").exists()
