"""``mrplan keys init``: the files it writes, and that its Zenoh configs work: TLS sessions
open on loopback, and Zenoh's access control (subjects by certificate common name and
username) keeps a robot off the broker's keys and off another robot's keys.

Real Zenoh sessions in this process, on free ports, multicast scouting off."""

from __future__ import annotations

import json
import stat
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import zenoh
from procutil import free_port

from mrplan.cli import main
from transport.config import SessionSettings, make_config, security_summary
from transport.identity import load_identity, load_team
from transport.keys import Keys

MID = "gh-keys"
ROBOTS = ("ugv-1", "mm-1")


@pytest.fixture(scope="module")
def team_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("team") / "keys"
    assert main(["keys", "init", str(d), "--robots", ",".join(ROBOTS),
                 "--mission-id", MID, "--host", "broker=10.0.0.5"]) == 0
    return d


def test_files(team_dir: Path) -> None:
    team = load_team(team_dir / "team.json")
    assert team.mission_id == MID and team.robot_ids == list(ROBOTS)
    # each robot's controller (the other end of the driver protocol) has its own identity
    controllers = [f"{r}.controller" for r in ROBOTS]
    for member in ("broker", *ROBOTS, *controllers, "viewer", "launcher"):
        for secret in (f"{member}.key", f"tls/{member}.tls.key", f"{member}.json5"):
            mode = stat.S_IMODE((team_dir / secret).stat().st_mode)
            assert mode == 0o600, (secret, oct(mode))
        assert (team_dir / f"tls/{member}.pem").is_file()
        if member not in ("viewer", "launcher", *controllers):
            assert load_identity(team_dir / "team.json", team_dir / f"{member}.key",
                                 member).id == member
    assert load_identity(team_dir / "team.json", team_dir / "launcher.key",
                         "launcher").role == "launcher"  # mrplan run --team's fault reports
    assert stat.S_IMODE((team_dir / "users.txt").stat().st_mode) == 0o600
    users = (team_dir / "users.txt").read_text().split()
    assert sorted(u.split(":")[0] for u in users) == sorted(["broker", *ROBOTS, *controllers,
                                                              "viewer", "launcher"])
    from cryptography import x509

    cert = x509.load_pem_x509_certificate((team_dir / "tls/broker.pem").read_bytes())
    assert cert.subject.rfc4514_string() == "CN=broker"
    san = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert "10.0.0.5" in [str(ip) for ip in san.get_values_for_type(x509.IPAddress)]
    cfg = json.loads((team_dir / "ugv-1.json5").read_text())
    assert cfg["transport"]["auth"]["usrpwd"]["user"] == "ugv-1"
    assert cfg["access_control"]["enabled"] is True


def test_bad_input_exit_2(tmp_path: Path, team_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["keys", "init", str(tmp_path / "x"), "--robots", "a/b,ugv,ugv,broker",
                 "--mission-id", "a b", "--host", "nobody=1.2.3.4"]) == 2
    err = capsys.readouterr().err
    for part in ("--robots", "may not contain /", "given twice: ugv", "'broker'",
                 "--mission-id", "--host", "'nobody=1.2.3.4'"):
        assert part in err, part
    assert not (tmp_path / "x").exists()
    assert main(["keys", "init", str(team_dir), "--robots", "r1"]) == 2
    assert "holds a team.json already" in capsys.readouterr().err


class Member:
    """One member's session, opened from the config keys init wrote for it."""

    def __init__(self, team_dir: Path, who: str, listen: list[str],
                 connect: list[str]) -> None:
        cfg = make_config(SessionSettings(listen=listen, connect=connect,
                                          config_file=str(team_dir / f"{who}.json5")))
        self.summary = security_summary(cfg)
        self.session = zenoh.open(cfg)
        self.got: list[tuple[str, bytes]] = []
        self.tokens: list[str] = []
        self._keep: list[Any] = []

    def listen_all(self, keyexpr: str) -> None:
        self._keep.append(self.session.declare_subscriber(
            keyexpr, lambda s: self.got.append((str(s.key_expr), s.payload.to_bytes())),
            allowed_origin=zenoh.Locality.REMOTE))
        self._keep.append(self.session.liveliness().declare_subscriber(
            keyexpr, lambda s: self.tokens.append(str(s.key_expr)), history=True))

    def serve(self, key: str, answer: bytes) -> None:
        self._keep.append(self.session.declare_queryable(
            key, lambda q: q.reply(key, answer), complete=True))

    def token(self, key: str) -> None:
        self._keep.append(self.session.liveliness().declare_token(key))

    def get(self, key: str) -> list[bytes]:
        return [r.ok.payload.to_bytes() for r in self.session.get(key, timeout=2.0)
                if r.ok is not None]

    def close(self) -> None:
        for k in self._keep:
            k.undeclare()
        self.session.close()


@pytest.fixture()
def team(team_dir: Path) -> Iterator[dict[str, Member]]:
    port = free_port()
    broker_ep = f"tls/127.0.0.1:{port}"
    members: dict[str, Member] = {}
    try:
        members["broker"] = Member(team_dir, "broker", [broker_ep], [])
        for who in (*ROBOTS, "viewer"):
            members[who] = Member(team_dir, who, [f"tls/127.0.0.1:{free_port()}"],
                                  [broker_ep])
        yield members
    finally:
        for m in members.values():
            m.close()


def _until(cond: Any, timeout: float = 5.0) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.05)
    return bool(cond())


def test_tls_sessions_and_access_control(team: dict[str, Member]) -> None:
    keys = Keys(MID)
    broker, ugv, mm, viewer = team["broker"], team["ugv-1"], team["mm-1"], team["viewer"]
    assert broker.summary["tls"] and broker.summary["mtls"] and broker.summary["usrpwd"]
    assert broker.summary["plain_endpoints"] == []
    for m in (broker, mm):
        m.listen_all(keys.everything)
    broker.serve(keys.result, b"broker's result")
    ugv.serve(keys.result, b"ugv-1's result")      # denied: the broker's queryable
    ugv.serve(keys.state("ugv-1"), b"ugv-1 state")  # its own
    ugv.serve(keys.state("mm-1"), b"forged state")  # denied: another robot's
    ugv.token(keys.robot("ugv-1"))
    ugv.token(keys.robot("mm-1"))  # a squatted token: denied
    ugv.token(keys.broker)         # denied
    assert _until(lambda: keys.robot("ugv-1") in broker.tokens)
    # a robot that is a member (TLS, the CA's certificate, a password) tries the broker's keys
    time.sleep(0.3)
    ugv.session.put(keys.control, b"forged done")
    ugv.session.put(keys.plan, b"forged plan")
    ugv.session.put(keys.elites("mm-1"), b"forged elites")
    ugv.session.put(keys.elites("ugv-1"), b"own elites")
    viewer.session.put(keys.progress("viewer"), b"viewer put")
    broker.session.put(keys.control, b"true stop")
    for m in (broker, mm):
        assert _until(lambda m=m: (keys.elites("ugv-1"), b"own elites") in m.got)
    assert (keys.control, b"true stop") in mm.got
    time.sleep(0.3)
    for m in (broker, mm):
        payloads = [p for _, p in m.got]
        assert b"forged done" not in payloads and b"forged plan" not in payloads
        assert b"forged elites" not in payloads and b"viewer put" not in payloads
    assert keys.robot("mm-1") not in broker.tokens and keys.broker not in broker.tokens
    assert keys.robot("mm-1") not in mm.tokens
    assert viewer.get(keys.result) == [b"broker's result"]
    assert mm.get(keys.result) == [b"broker's result"]
    assert broker.get(keys.state("ugv-1")) == [b"ugv-1 state"]
    assert broker.get(keys.state("mm-1")) == []


@pytest.mark.parametrize("listener", ["ugv-1", "mm-1"])
def test_access_control_both_ways_of_a_link(team_dir: Path, listener: str) -> None:
    """Whichever robot dialled the other, neither takes the other's (or the broker's) puts:
    the subject is matched by certificate, which both sides of a mutual TLS link see."""
    keys = Keys(MID)
    ep = f"tls/127.0.0.1:{free_port()}"
    other = "mm-1" if listener == "ugv-1" else "ugv-1"
    a = Member(team_dir, listener, [ep], [])
    b = Member(team_dir, other, [], [ep])
    try:
        for m in (a, b):
            m.listen_all(keys.everything)
        time.sleep(0.5)
        for m, peer in ((a, other), (b, listener)):
            who = listener if m is a else other
            m.session.put(keys.control, f"forged by {who}".encode())
            m.session.put(keys.elites(peer), f"{who} as {peer}".encode())
            m.session.put(keys.elites(who), f"{who} own".encode())
        assert _until(lambda: (keys.elites(other), f"{other} own".encode()) in a.got)
        assert _until(lambda: (keys.elites(listener), f"{listener} own".encode()) in b.got)
        time.sleep(0.3)
        assert len(a.got) == 1 and len(b.got) == 1, (a.got, b.got)
    finally:
        a.close()
        b.close()
