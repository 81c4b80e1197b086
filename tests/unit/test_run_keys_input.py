"""``mrplan run --keys DIR``: what is wrong with the directory or the flags beside it is
named before anything starts (exit 2)."""

from __future__ import annotations

from pathlib import Path

import pytest

from mrplan.cli import main

ROOT = Path(__file__).resolve().parents[2]
TINY = str(ROOT / "tests" / "data" / "tiny.yaml")


@pytest.fixture(scope="module")
def keys(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("k") / "keys"
    assert main(["keys", "init", str(d), "--robots", "ugv-1,ugv-2,arm-1"]) == 0
    return d


def _run(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str]:
    rc = main(["run", TINY, "--no-pictures", *args])
    return rc, capsys.readouterr().err


def test_keys_init_writes_the_launchers_config(keys: Path) -> None:
    import json

    cfg = json.loads((keys / "launcher.json5").read_text())
    assert cfg["transport"]["auth"]["usrpwd"]["user"] == "launcher"
    policy = [p for p in cfg["access_control"]["policies"] if p["subjects"] == ["launcher"]]
    assert policy, cfg["access_control"]["policies"]


def test_a_directory_that_is_not_there(capsys: pytest.CaptureFixture[str],
                                       tmp_path: Path) -> None:
    rc, err = _run(capsys, "--keys", str(tmp_path / "nowhere"))
    assert rc == 2 and "--keys" in err and "not a directory" in err


def test_a_team_without_this_missions_robots(capsys: pytest.CaptureFixture[str],
                                             tmp_path: Path) -> None:
    d = tmp_path / "other"
    assert main(["keys", "init", str(d), "--robots", "ugv-1"]) == 0
    capsys.readouterr()
    rc, err = _run(capsys, "--keys", str(d))
    assert rc == 2 and "ugv-2.json5" in err and "arm-1.key" in err


def test_flags_that_the_directory_replaces_and_plain_endpoints(
        capsys: pytest.CaptureFixture[str], keys: Path) -> None:
    rc, err = _run(capsys, "--keys", str(keys), "--unsigned", "--zenoh-config", "x.json5",
                   "--listen", "tcp/127.0.0.1:7999", "--connect", "tcp/127.0.0.1:7998")
    assert rc == 2
    for named in ("without --unsigned", "without --zenoh-config", "tcp/127.0.0.1:7999",
                  "tcp/127.0.0.1:7998"):
        assert named in err, err
