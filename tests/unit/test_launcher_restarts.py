"""The launcher's rule for a broker that ended (``Launcher.restart_broker``): its own
outcomes end the run, any other end (a signal, an internal error) starts it again, at most
``MAX_BROKER_RESTARTS`` times."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

import agents.launcher as launcher
from agents.launcher import BROKER_OUTCOMES, MAX_BROKER_RESTARTS, Launcher


class FakeChild:
    started: list[FakeChild] = []

    def __init__(self, name: str, cmd: list[str], log_path: Path, env: dict[str, str],
                 mode: str = "w") -> None:
        self.name, self.mode, self.rc, self.pid = name, mode, None, 1000 + len(self.started)
        self.started.append(self)

    def poll(self) -> int | None:
        return self.rc

    def stop(self, grace: float) -> None:
        pass


def _launcher(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Any:
    monkeypatch.setattr(launcher, "Child", FakeChild)
    FakeChild.started = []
    la = Launcher.__new__(Launcher)
    la.logs, la.children, la.broker_deaths, la.tty = tmp_path, {}, [], False
    la.broker_cmd = lambda: ["mrplan", "broker"]  # type: ignore[method-assign]
    la._env = lambda: {}  # type: ignore[method-assign]
    la.children["broker"] = FakeChild("broker", [], tmp_path / "b.log", {})  # type: ignore[assignment]
    return la


@pytest.mark.parametrize("rc", BROKER_OUTCOMES)
def test_the_brokers_own_outcome_ends_the_run(rc: int, tmp_path: Path,
                                              monkeypatch: pytest.MonkeyPatch) -> None:
    la = _launcher(tmp_path, monkeypatch)
    la.children["broker"].rc = rc
    assert la.restart_broker() is False and len(FakeChild.started) == 1


def test_a_running_broker_is_not_restarted(tmp_path: Path,
                                           monkeypatch: pytest.MonkeyPatch) -> None:
    la = _launcher(tmp_path, monkeypatch)
    assert la.restart_broker() is False


@pytest.mark.parametrize("rc", [-9, -15, 1, 130, 247])
def test_a_dead_broker_is_restarted_a_bounded_number_of_times(
        rc: int, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    la = _launcher(tmp_path, monkeypatch)
    for n in range(MAX_BROKER_RESTARTS):
        la.children["broker"].rc = rc
        assert la.restart_broker() is True
        assert la.children["broker"].mode == "a"  # the same log, appended to
        assert f"starting it again ({n + 1} of {MAX_BROKER_RESTARTS})" in capsys.readouterr().err
        assert (tmp_path / "pids.json").read_text().count(str(la.children["broker"].pid)) == 1
    la.children["broker"].rc = rc
    assert la.restart_broker() is False
    assert "restarts used up" in capsys.readouterr().err
    assert len(FakeChild.started) == MAX_BROKER_RESTARTS + 1


def test_the_launcher_says_when_the_robots_outnumber_the_cores():
    from agents.runtime import crowding, usable_cores

    assert usable_cores() >= 1
    assert crowding(2, cores=2) is None and crowding(1, cores=4) is None
    text = crowding(32, cores=2)
    assert text is not None and "32 robot processes" in text and "2 cores" in text
    assert "1/16 of a core" in text


def test_crowded_cores_give_every_process_a_longer_lease(monkeypatch):
    """Above LEASE_CROWD processes a core (robots and the broker) the launcher's children
    take a lease of a second per LEASE_CROWD processes a core (starved of CPU, a process
    misses its keep-alives); the robot processes' crowding message says so."""
    from agents.runtime import crowded_lease_ms, crowding
    from transport.config import LEASE_ENV, LEASE_MS, SessionSettings, lease_ms

    assert crowded_lease_ms(3, cores=2) is None and crowded_lease_ms(7, cores=2) is None
    assert crowded_lease_ms(16, cores=2) == 3000 and crowded_lease_ms(32, cores=2) == 5000
    assert crowded_lease_ms(500, cores=2) == 10000  # at most Zenoh's default
    assert "lease 5 s" in (crowding(32, cores=2) or "")
    assert "lease" not in (crowding(4, cores=2) or "")
    monkeypatch.delenv(LEASE_ENV, raising=False)
    assert lease_ms() == LEASE_MS
    for value, want in (("5000", 5000), ("10", LEASE_MS), ("99999", 10000), ("x", LEASE_MS)):
        monkeypatch.setenv(LEASE_ENV, value)
        assert lease_ms() == want
    monkeypatch.setenv(LEASE_ENV, "5000")
    assert SessionSettings().entries()["transport/link/tx/lease"] == 5000
