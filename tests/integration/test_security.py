"""Who may take part: Zenoh's own TLS (mutual) and user/password authentication, from the
config file every process takes (``--zenoh-config``; docs/security.md).

The test makes its own certificate authority and certificates with the ``openssl`` command
(the ``cryptography`` package is not a dependency; skipped where ``openssl`` is missing), all
on loopback. Members hold a certificate signed by the mission's CA and a user/password from
the dictionary; every link is ``tls/`` (``transport/link/protocols: ["tls"]``), mTLS on.

Intruders, each tried against the same sessions a member succeeds with:

* ``plain``: no config file at all, plain ``tcp/`` to the TLS port;
* ``no-cert``: TLS trusting the right CA, the right password, no certificate of its own;
* ``rogue-ca``: a certificate of its own making (another CA), the right password;
* ``no-password`` / ``wrong-password``: a member's (stolen) certificate and key, without the
  password or with a wrong one.

None of them can read the mission's keys (``get`` on ``mrplan/<id>/result`` answers nothing,
a subscriber on ``mrplan/<id>/**`` sees nothing, the robots' liveliness tokens are invisible)
or inject into them (garbage and well-formed messages it puts are not received: the
legitimate side's decode counters do not move; its liveliness token is never seen), while a
member with the credentials can do all of it.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from procutil import Procs, free_port, wait_until
from validator import check_plan

from transport.config import SessionSettings, make_config, security_summary
from transport.messages import Codec, ControlMsg, ProgressMsg

ROOT = Path(__file__).resolve().parents[2]
MID = "gh-sec"
INTRUDERS = ("plain", "no-cert", "rogue-ca", "no-password", "wrong-password")


# --------------------------------------------------------------------------- certificates


def _openssl(*args: str, cwd: Path) -> None:
    res = subprocess.run(["openssl", *args], cwd=cwd, capture_output=True, text=True,
                         timeout=30)
    if res.returncode != 0:
        raise RuntimeError(f"openssl {' '.join(args)}: {res.stderr.strip()}")


def make_ca(d: Path, name: str) -> None:
    _openssl("req", "-x509", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1",
             "-nodes", "-keyout", f"{name}.key", "-out", f"{name}.pem", "-days", "2",
             "-subj", f"/CN={name}", "-addext", "basicConstraints=critical,CA:TRUE",
             "-addext", "keyUsage=critical,keyCertSign,cRLSign", cwd=d)


def make_cert(d: Path, ca: str, name: str) -> None:
    """A member's certificate: for the links it accepts and those it opens, on loopback."""
    (d / f"{name}.ext").write_text(
        "basicConstraints=CA:FALSE\nkeyUsage=critical,digitalSignature\n"
        "extendedKeyUsage=serverAuth,clientAuth\nsubjectAltName=IP:127.0.0.1,DNS:localhost\n")
    _openssl("req", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes",
             "-keyout", f"{name}.key", "-out", f"{name}.csr", "-subj", f"/CN={name}", cwd=d)
    _openssl("x509", "-req", "-in", f"{name}.csr", "-CA", f"{ca}.pem", "-CAkey", f"{ca}.key",
             "-CAcreateserial", "-out", f"{name}.pem", "-days", "2", "-extfile",
             f"{name}.ext", cwd=d)


class Pki:
    """The mission's CA, members' certificates, the password dictionary and config files."""

    def __init__(self, d: Path) -> None:
        self.d = d
        make_ca(d, "ca")
        for name in ("broker", "robot", "observer"):
            make_cert(d, "ca", name)
        make_ca(d, "rogue-ca")
        make_cert(d, "rogue-ca", "rogue")
        self.users = {"broker": "b-9f2c41", "robot": "r-77ad0e", "observer": "o-5b13c8"}
        (d / "users.txt").write_text("".join(f"{u}:{p}\n" for u, p in self.users.items()))
        os.chmod(d / "users.txt", 0o600)

    def config(self, name: str, *, cert: str | None = None, ca: str = "ca",
               user: str | None = None, password: str | None = None,
               dictionary: bool = True) -> str:
        """A JSON5 config file like docs/security.md's; None fields are left out."""
        tls: dict[str, Any] = {"root_ca_certificate": str(self.d / f"{ca}.pem"),
                               "enable_mtls": True, "verify_name_on_connect": True}
        if cert is not None:
            for side in ("listen", "connect"):
                tls[f"{side}_private_key"] = str(self.d / f"{cert}.key")
                tls[f"{side}_certificate"] = str(self.d / f"{cert}.pem")
        auth: dict[str, Any] = {}
        if user is not None:
            auth = {"user": user, "password": password}
            if dictionary:
                auth["dictionary_file"] = str(self.d / "users.txt")
        # listen only where the command line says (Zenoh's own default: tcp on every
        # interface, refused here by the protocol whitelist)
        cfg: dict[str, Any] = {"listen": {"endpoints": []},
                               "transport": {"link": {"protocols": ["tls"], "tls": tls}}}
        if auth:
            cfg["transport"]["auth"] = {"usrpwd": auth}
        path = self.d / f"{name}.json5"
        path.write_text(json.dumps(cfg, indent=2))
        return str(path)

    def member(self, name: str) -> str:
        return self.config(name, cert=name, user=name, password=self.users[name])

    def intruder(self, kind: str) -> str | None:
        """The config file of an intruder (None: no file, plain tcp)."""
        right = self.users["robot"]
        if kind == "plain":
            return None
        if kind == "no-cert":
            return self.config(kind, cert=None, user="robot", password=right, dictionary=False)
        if kind == "rogue-ca":
            return self.config(kind, cert="rogue", ca="rogue-ca", user="robot", password=right,
                               dictionary=False)
        if kind == "no-password":
            return self.config(kind, cert="robot")
        if kind == "wrong-password":
            return self.config(kind, cert="robot", user="robot", password="guess",
                               dictionary=False)
        raise ValueError(kind)


@pytest.fixture(scope="module")
def pki(tmp_path_factory: pytest.TempPathFactory) -> Pki:
    if shutil.which("openssl") is None:
        pytest.skip("no `openssl` command to make the test's certificates")
    return Pki(tmp_path_factory.mktemp("pki"))


# --------------------------------------------------------------------------- sessions


def _node(me: str, cfg: str | None, listen: list[str], connect: list[str]) -> Any:
    from transport.node import Node

    return Node(SessionSettings(listen=listen, connect=connect, config_file=cfg), me, MID)


class Probe:
    """What one session can see of and do to the mission's keys."""

    def __init__(self, node: Any) -> None:
        self.node = node
        self.seen: list[str] = []
        import zenoh

        # remote samples only: a session always hears its own puts
        self.sub = node.session.declare_subscriber(
            node.keys.everything, lambda s: self.seen.append(str(s.key_expr)),
            allowed_origin=zenoh.Locality.REMOTE)

    def read(self) -> dict[str, Any]:
        k = self.node.keys
        got = self.node.get(k.result, timeout=1.0)
        tokens = [str(r.ok.key_expr) for r in
                  self.node.session.liveliness().get(k.robots, timeout=1.0) if r.ok is not None]
        return {"result": got, "tokens": tokens, "seen": list(self.seen)}

    def inject(self, tag: str) -> None:
        k = self.node.keys
        codec = Codec(MID)
        self.node.session.put(k.progress("ugv-1"), b"\xc1garbage-from-" + tag.encode())
        self.node.session.put(k.progress("ugv-1"), codec.encode(ProgressMsg(
            sender="ugv-1", mission_id=MID, phase="searching", error=f"injected-{tag}")))
        self.node.session.put(k.control, codec.encode(ControlMsg(
            sender="broker", mission_id=MID, command="stop", reason=f"injected-{tag}")))

    def close(self) -> None:
        try:
            self.sub.undeclare()
        except Exception:
            pass
        self.node.close()


def test_config_builder_reads_the_security_settings_back(pki: Pki, tmp_path: Path) -> None:
    cfg = make_config(SessionSettings(listen=["tls/127.0.0.1:0"],
                                      connect=["tls/127.0.0.1:7447"],
                                      config_file=pki.member("broker")))
    s = security_summary(cfg)
    assert s["tls"] and s["mtls"] and s["verify_name"] and s["usrpwd"] and s["dictionary"]
    assert s["protocols"] == ["tls"] and s["plain_endpoints"] == []
    s = security_summary(make_config(SessionSettings(listen=["tcp/127.0.0.1:0"])))
    assert not (s["tls"] or s["mtls"] or s["usrpwd"]) and s["plain_endpoints"]
    # a client (mrplan result, --mode client) stays a client with a config file
    cfg = make_config(SessionSettings(connect=["tls/127.0.0.1:7447"], mode="client",
                                      config_file=pki.member("observer")))
    assert json.loads(cfg.get_json("mode")) == "client"
    # missing files are all named at once
    bad = tmp_path / "bad.json5"
    bad.write_text(json.dumps({"transport": {
        "link": {"tls": {"root_ca_certificate": "/nonexistent/ca.pem",
                         "listen_certificate": "/nonexistent/me.pem"}},
        "auth": {"usrpwd": {"user": "x", "password": "y",
                            "dictionary_file": "/nonexistent/users.txt"}}}}))
    with pytest.raises(FileNotFoundError) as err:
        make_config(SessionSettings(config_file=str(bad)))
    for what in ("root_ca_certificate", "listen_certificate", "dictionary_file"):
        assert what in str(err.value)


def test_only_members_read_and_write_the_mission_keys(pki: Pki) -> None:
    """Two member sessions through the project's config builder, then each intruder."""
    port = free_port()
    ep = f"tls/127.0.0.1:{port}"
    broker = _node("broker", pki.member("broker"), [ep], [])
    opened: list[Any] = [broker]
    try:
        k = broker.keys
        broker.queryable(k.result, lambda: b'{"status": "planning"}')
        broker.token(k.robot("ugv-1"))
        progress = broker.inbox(k.progress("*"), ("progress",), filtered=False)
        control = broker.inbox(k.control, ("control",), filtered=False)

        def try_as(name: str, cfg: str | None, endpoint: str) -> dict[str, Any]:
            node = _node(name, cfg, [], [endpoint])
            opened.append(node)
            probe = Probe(node)
            time.sleep(0.6)  # what a member needs to link up (measured: < 0.1 s)
            before = broker.codec.stats.as_dict()
            probe.inject(name)
            broker.publish(k.status, ProgressMsg(sender="broker", mission_id=MID,
                                                 phase="waiting", error="status"))
            got = probe.read()
            time.sleep(0.3)
            got["received"] = [m.error for m in progress.drain()] + \
                [m.reason for m in control.drain()]
            got["broker_decode"] = {key: v - before.get(key, 0)
                                    for key, v in broker.codec.stats.as_dict().items()}
            probe.close()
            opened.remove(node)
            return got

        member = try_as("robot", pki.member("robot"), ep)
        assert member["result"] and member["result"][0][1] == b'{"status": "planning"}'
        assert member["tokens"] == [k.robot("ugv-1")]
        assert k.status in member["seen"]
        assert member["received"] == ["injected-robot", "injected-robot"]
        assert member["broker_decode"].get("garbage") == 1  # it got through, and was dropped

        for kind in INTRUDERS:
            endpoint = f"tcp/127.0.0.1:{port}" if kind == "plain" else ep
            got = try_as(kind, pki.intruder(kind), endpoint)
            assert got["result"] == [], kind
            assert got["tokens"] == [], kind
            assert k.status not in got["seen"], (kind, got["seen"])
            assert got["received"] == [], kind
            assert not any(got["broker_decode"].values()), (kind, got["broker_decode"])
    finally:
        for n in opened:
            n.close()


# --------------------------------------------------------------------------- processes


def _until(fn: Callable[[], Any], timeout: float, what: str, procs: Procs) -> Any:
    return wait_until(fn, timeout, what, procs.logs, poll=0.1)


def _status(node: Any) -> dict[str, Any] | None:
    for _, payload in node.get(node.keys.status, timeout=1.0):
        return dict(json.loads(payload))
    return None


def test_a_mission_over_tls_and_passwords_keeps_intruders_out(pki: Pki, procs: Procs) -> None:
    """The real processes, every one with its own config file; an intruder with a stolen
    certificate but no password tries while they plan."""
    from mission.plan import export_mission
    from mission.problem import compile_mission
    from scenarios import resolve

    ep = f"tls/127.0.0.1:{free_port()}"
    procs.start("broker", "broker", "greenhouse", "--setup", "4", "--mission-id", MID,
                "--time-limit", "6", "--listen", ep, "--zenoh-config", pki.member("broker"),
                "--serve", "--no-pictures", "--wait-timeout", "40")
    robot_cfg = pki.member("robot")
    for rid in ("ugv-1", "mm-1", "arm-1"):
        procs.start(rid, "robot", rid, "--mission-id", MID, "--connect", ep,
                    "--listen", "tls/127.0.0.1:0", "--zenoh-config", robot_cfg,
                    "--wait-timeout", "60")
    observer = _node("observer", pki.member("observer"), ["tls/127.0.0.1:0"], [ep])
    intruder = _node("intruder", pki.intruder("no-password"), [], [ep])
    probe = Probe(intruder)
    try:
        _until(lambda: "search_s" in (_status(observer) or {}), 45,
               "the robots to be searching", procs)
        watch = Probe(observer)
        read = probe.read()
        intruder.token(intruder.keys.robot("intruder"))
        probe.inject("intruder")
        time.sleep(1.0)
        st = _status(observer) or {}
        assert read["result"] == [] and read["tokens"] == [] and read["seen"] == []
        assert "dropped" not in st, st.get("dropped")  # nothing it put arrived
        assert "intruder" not in st.get("ignored", [])  # its token was never seen
        assert any("/progress/" in s for s in watch.seen)  # members do see the traffic
        # what a member puts does reach the broker: garbage is dropped and counted there, a
        # token of a robot outside the mission is seen and ignored
        observer.session.put(observer.keys.progress("ugv-1"), b"\xc1member-garbage")
        observer.token(observer.keys.robot("observer"))
        _until(lambda: (lambda st: (st.get("dropped") or {}).get("garbage") == 1
                        and "observer" in st.get("ignored", []))(_status(observer) or {}),
               10, "the broker to count the member's garbage and see its token", procs)
        plan = _until(lambda: (lambda r: json.loads(r[0][1]) if r and b"schedules" in r[0][1]
                               else None)(observer.get(observer.keys.result, timeout=1.0)),
                      45, "the plan", procs)
        data, source = resolve("greenhouse", 4)
        assert check_plan(export_mission(compile_mission(data, source)), plan) == []
        assert set(plan["stats"]["consensus"]["acks"]) == {"ugv-1", "mm-1", "arm-1"}
        assert intruder.get(intruder.keys.result, timeout=1.0) == []  # still nothing
        assert "Traceback" not in procs.logs()
        watch.close()
    finally:
        probe.close()
        observer.close()
