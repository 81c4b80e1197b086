"""``mrplan keys init``: everything a mission team needs to trust each other, in one directory.

For the broker, each robot, each robot's controller (``<robot>.controller``: the other end of
the driver protocol, ``mrplan controller``, docs/robots.md), a viewer (the identity ``mrplan
result`` uses) and the launcher (``mrplan run --keys``) it writes:

* ``<id>.key``: the Ed25519 signing key (0600; the launcher of ``mrplan run --team`` gets
  one too) and ``team.json`` with every public key (:mod:`transport.identity`);
* ``tls/ca.pem`` and ``tls/<id>.pem`` / ``tls/<id>.tls.key``: a mission CA and a certificate
  per process whose common name is the process's identity; the CA's private key is kept
  apart from the members' files: in its own directory (``KeysInit.ca_dir``: new, made
  0700, or empty, left as it is; the key 0600; keep it offline, it is only needed to add a
  member), or not written at all;
* ``users.txt``: one ``user:password`` a line, the user being the identity (0600);
* ``<id>.json5``: the process's Zenoh config: TLS only, mutual, user/password, and
  ``access_control`` (below).

Access control is Zenoh's, evaluated by every receiving session on ingress from each
remote, whose subject is matched by its TLS certificate's common name (not by username:
Zenoh 1.10 knows the username only on the listening side of a link, so a robot that dialled
another robot would not recognise it).
The default is allow (members only can link at all: TLS with the mission's CA and a
password); the rules deny what a member's role does not allow it to do:

* a robot may not put on the broker's keys (mission, control, proposal, plan), nor declare
  the broker's queryables (result, status, mission) or its liveliness token;
* a robot may not put on another robot's keys, declare its queryables or its token;
* the viewer may not put, declare a queryable or a token anywhere in the mission;
* the launcher (``mrplan run --keys``) may put its fault reports only;
* a controller may put on no broker's or robot's key (only its robot's ``driver/`` keys).

Nothing here imports zenoh or any project package but this one.
"""

from __future__ import annotations

import datetime
import ipaddress
import json
import os
import secrets
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from .identity import (
    BROKER,
    LAUNCHER,
    controller_id,
    make_team,
    new_private_key,
    write_private_key,
    write_secret,
)
from .keys import ROOT, check_chunk

VIEWER = "viewer"
#: the broker's keys under mrplan/<mission>/, by what may be done on them
BROKER_PUT = ("mission", "control", "proposal", "plan", "exec", "repair")
BROKER_QUERYABLES = ("result", "status", "mission", "execution")
BROKER_TOKEN = ("broker",)
#: a robot's keys: mrplan/<mission>/<chunk>/<robot id>
ROBOT_PUT = ("elites", "progress", "final", "acks", "events", "repair-elites", "repair-final")
ROBOT_QUERYABLES = ("schedules", "state")
ROBOT_TOKEN = ("robots",)
CERT_DAYS = 365


@dataclass
class KeysInit:
    """What ``keys init`` writes, and where."""

    out: Path
    robots: list[str]
    mission_id: str | None = None
    #: extra names each certificate is valid for (member id -> hosts or addresses)
    hosts: dict[str, list[str]] = field(default_factory=dict)
    broker_id: str = BROKER
    #: where the CA's private key goes (never among the members' files); None: nowhere,
    #: the team then cannot grow (a new member means a new team)
    ca_dir: Path | None = None

    @property
    def members(self) -> list[str]:
        """Every identity with a certificate and a Zenoh config (the launcher of ``mrplan
        run --keys`` included: it reports faults and watches progress)."""
        return [self.broker_id, *self.robots, *map(controller_id, self.robots), VIEWER,
                LAUNCHER]


def parse_robots(text: str) -> list[str]:
    """``ugv-1,mm-1`` -> the ids, each a valid key chunk, none twice (ValueError names them)."""
    ids = [r.strip() for r in text.split(",") if r.strip()]
    problems = []
    for r in ids:
        try:
            check_chunk(r, "robot id")
        except ValueError as exc:
            problems.append(str(exc))
    dup = sorted({r for r in ids if ids.count(r) > 1})
    if dup:
        problems.append(f"robot ids given twice: {', '.join(dup)}")
    if not ids:
        problems.append("no robot ids")
    if {BROKER, VIEWER} & set(ids):
        problems.append(f"{BROKER!r} and {VIEWER!r} are not robot ids")
    if problems:
        raise ValueError("; ".join(problems))
    return ids


def write_keys(spec: KeysInit) -> dict[str, Any]:
    """Write everything into ``spec.out`` (which must not hold a team already)."""
    out = spec.out
    if (out / "team.json").exists():
        raise FileExistsError(f"{out / 'team.json'} exists: keys init does not overwrite a "
                              "team (use another directory)")
    if spec.ca_dir is not None and spec.ca_dir.exists() and (
            not spec.ca_dir.is_dir() or any(spec.ca_dir.iterdir())):
        raise FileExistsError(f"{spec.ca_dir} is not an empty directory: the CA's key goes "
                              "in a directory of its own")
    out.mkdir(parents=True, exist_ok=True)
    # the launcher of `mrplan run --team` signs the fault reports it sends the broker
    signing = {m: new_private_key() for m in spec.members}
    for m, key in signing.items():
        write_private_key(out / f"{m}.key", key)
    team = make_team(signing[spec.broker_id].public_key(),
                     {r: signing[r].public_key() for r in spec.robots},
                     mission_id=spec.mission_id, broker_id=spec.broker_id,
                     launcher_key=signing[LAUNCHER].public_key(),
                     controller_keys={r: signing[controller_id(r)].public_key()
                                      for r in spec.robots})
    team.write(out / "team.json")
    tls = out / "tls"
    ca_key, ca_cert = _make_ca(tls, spec.ca_dir)
    passwords = {m: secrets.token_urlsafe(18) for m in spec.members}
    users = out / "users.txt"
    write_secret(users, "".join(f"{m}:{p}\n" for m, p in passwords.items()).encode())
    configs = {}
    for m in spec.members:
        _make_cert(tls, m, ca_key, ca_cert, spec.hosts.get(m, []))
        cfg = zenoh_config(spec, m, passwords[m], tls.resolve(), users.resolve())
        path = out / f"{m}.json5"
        write_secret(path, (json.dumps(cfg, indent=1) + "\n").encode())
        configs[m] = str(path)
    return {"team": str(out / "team.json"), "configs": configs,
            "keys": {m: str(out / f"{m}.key") for m in spec.members},
            "ca_key": str(spec.ca_dir / "ca.key") if spec.ca_dir is not None else None}


def write_signing_keys(out: Path, robots: Sequence[str], mission_id: str | None = None,
                       broker_id: str = BROKER) -> dict[str, Path]:
    """Signing keys only (no TLS): ``<id>.key`` for the broker, each robot, each robot's
    controller (``<robot>.controller.key``) and the launcher, and ``team.json``; what ``mrplan
    run`` makes for each run. Member id -> key file, and ``"team"`` -> the team file."""
    members = [broker_id, *robots, *map(controller_id, robots), LAUNCHER]
    keys = {m: new_private_key() for m in members}
    paths: dict[str, Path] = {m: write_private_key(out / f"{m}.key", k) for m, k in keys.items()}
    team = make_team(keys[broker_id].public_key(), {r: keys[r].public_key() for r in robots},
                     mission_id=mission_id, broker_id=broker_id,
                     launcher_key=keys[LAUNCHER].public_key(),
                     controller_keys={r: keys[controller_id(r)].public_key() for r in robots})
    paths["team"] = team.write(out / "team.json")
    return paths


# --------------------------------------------------------------------------- certificates


def _ec_pem(key: ec.EllipticCurvePrivateKey) -> bytes:
    return key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                             serialization.NoEncryption())


def _make_ca(tls: Path, ca_dir: Path | None) -> tuple[ec.EllipticCurvePrivateKey,
                                                      x509.Certificate]:
    key = ec.generate_private_key(ec.SECP256R1())
    name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "mrplan mission CA")])
    now = datetime.datetime.now(datetime.timezone.utc)
    cert = (x509.CertificateBuilder().subject_name(name).issuer_name(name)
            .public_key(key.public_key()).serial_number(x509.random_serial_number())
            .not_valid_before(now - datetime.timedelta(minutes=5))
            .not_valid_after(now + datetime.timedelta(days=CERT_DAYS))
            .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
            .add_extension(x509.KeyUsage(digital_signature=False, content_commitment=False,
                                         key_encipherment=False, data_encipherment=False,
                                         key_agreement=False, key_cert_sign=True,
                                         crl_sign=True, encipher_only=False,
                                         decipher_only=False), critical=True)
            .sign(key, hashes.SHA256()))
    pem = cert.public_bytes(serialization.Encoding.PEM)
    if ca_dir is not None:  # apart from the members' files, in a directory of its own
        if not ca_dir.exists():  # one the user made (empty) keeps the mode they gave it
            ca_dir.mkdir(parents=True)
            os.chmod(ca_dir, 0o700)  # not mkdir's mode: the umask would mask it
        write_secret(ca_dir / "ca.key", _ec_pem(key))
        (ca_dir / "ca.pem").write_bytes(pem)
    tls.mkdir(parents=True, exist_ok=True)
    (tls / "ca.pem").write_bytes(pem)
    return key, cert


def _san(hosts: Sequence[str], member: str) -> list[x509.GeneralName]:
    names: list[x509.GeneralName] = [x509.IPAddress(ipaddress.ip_address("127.0.0.1")),
                                     x509.DNSName("localhost"), x509.DNSName(member)]
    for h in hosts:
        try:
            names.append(x509.IPAddress(ipaddress.ip_address(h)))
        except ValueError:
            names.append(x509.DNSName(h))
    return names


def _make_cert(tls: Path, member: str, ca_key: ec.EllipticCurvePrivateKey,
               ca_cert: x509.Certificate, hosts: Sequence[str]) -> None:
    """A certificate named after the member (common name), good for both sides of a link."""
    key = ec.generate_private_key(ec.SECP256R1())
    now = datetime.datetime.now(datetime.timezone.utc)
    cert = (x509.CertificateBuilder()
            .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, member)]))
            .issuer_name(ca_cert.subject).public_key(key.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(now - datetime.timedelta(minutes=5))
            .not_valid_after(now + datetime.timedelta(days=CERT_DAYS))
            .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
            .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH,
                                                  ExtendedKeyUsageOID.CLIENT_AUTH]),
                           critical=False)
            .add_extension(x509.SubjectAlternativeName(_san(hosts, member)), critical=False)
            .sign(ca_key, hashes.SHA256()))
    write_secret(tls / f"{member}.tls.key", _ec_pem(key))
    (tls / f"{member}.pem").write_bytes(cert.public_bytes(serialization.Encoding.PEM))


# --------------------------------------------------------------------------- Zenoh configs


def zenoh_config(spec: KeysInit, member: str, password: str, tls: Path,
                 users: Path) -> dict[str, Any]:
    """One process's Zenoh config (JSON, which JSON5 reads)."""
    cert, key = str(tls / f"{member}.pem"), str(tls / f"{member}.tls.key")
    return {
        "listen": {"endpoints": []},
        "transport": {
            "link": {
                "protocols": ["tls"],
                "tls": {"root_ca_certificate": str(tls / "ca.pem"),
                        "listen_certificate": cert, "listen_private_key": key,
                        "connect_certificate": cert, "connect_private_key": key,
                        "enable_mtls": True, "verify_name_on_connect": True},
            },
            "auth": {"usrpwd": {"user": member, "password": password,
                                "dictionary_file": str(users)}},
        },
        "access_control": access_control(spec),
    }


def _keys(mission: str, chunks: Sequence[str], tail: str | None = None) -> list[str]:
    base = f"{ROOT}/{mission}"
    return [f"{base}/{c}" if tail is None else f"{base}/{c}/{tail}" for c in chunks]


def access_control(spec: KeysInit) -> dict[str, Any]:
    """The ``access_control`` section: the same in every process's config."""
    mission = spec.mission_id or "*"
    rules: list[dict[str, Any]] = []
    subjects: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []

    def deny(rule_id: str, messages: list[str], key_exprs: list[str]) -> str:
        rules.append({"id": rule_id, "permission": "deny", "flows": ["ingress"],
                      "messages": messages, "key_exprs": key_exprs})
        return rule_id

    broker_rules = [
        deny("broker-puts", ["put", "delete"], _keys(mission, BROKER_PUT)),
        deny("broker-queryables", ["declare_queryable", "reply"],
             _keys(mission, BROKER_QUERYABLES)),
        deny("broker-token", ["liveliness_token"], _keys(mission, BROKER_TOKEN)),
    ]
    for robot in spec.robots:
        subjects.append(_subject(robot))
        own = [deny(f"not-{robot}-puts", ["put", "delete"], _keys(mission, ROBOT_PUT, robot)),
               deny(f"not-{robot}-queryables", ["declare_queryable", "reply"],
                    _keys(mission, ROBOT_QUERYABLES, robot)),
               deny(f"not-{robot}-token", ["liveliness_token"],
                    _keys(mission, ROBOT_TOKEN, robot))]
        others = [s["id"] for s in _subjects_of(spec.robots, exclude=robot)]
        if others:
            policies.append({"rules": own, "subjects": others})
    robot_subjects = [s["id"] for s in _subjects_of(spec.robots)]
    policies.append({"rules": broker_rules, "subjects": robot_subjects + [VIEWER]})
    subjects.append(_subject(VIEWER))
    viewer_rules = [deny("viewer-nothing", ["put", "delete", "declare_queryable", "reply",
                                            "liveliness_token"],
                         [f"{ROOT}/{mission}/**"])]
    policies.append({"rules": viewer_rules, "subjects": [VIEWER]})
    # the launcher puts its fault reports (faults) and nothing else of anyone's
    subjects.append(_subject(LAUNCHER))
    launcher_rules = [
        deny("launcher-puts", ["put", "delete"],
             _keys(mission, BROKER_PUT) + _keys(mission, ROBOT_PUT, "*")),
        deny("launcher-declares", ["declare_queryable", "reply", "liveliness_token"],
             [f"{ROOT}/{mission}/**"])]
    policies.append({"rules": launcher_rules, "subjects": [LAUNCHER]})
    # a controller puts on its robot's driver/ keys only (its events are signed: a
    # controller's for another robot is dropped by the robot)
    controllers = [controller_id(r) for r in spec.robots]
    subjects += [_subject(c) for c in controllers]
    controller_rules = [
        deny("controller-puts", ["put", "delete"],
             _keys(mission, BROKER_PUT) + _keys(mission, ROBOT_PUT, "*")),
        deny("controller-declares", ["declare_queryable", "reply"], [f"{ROOT}/{mission}/**"])]
    policies.append({"rules": controller_rules, "subjects": controllers})
    return {"enabled": True, "default_permission": "allow", "rules": rules,
            "subjects": subjects, "policies": policies}


def _subject(member: str) -> dict[str, Any]:
    # by certificate only: Zenoh 1.10 knows a remote's username only on the side that
    # accepted the link (user/password authenticates the connecting side to the listener),
    # and a subject naming both matches only where both are known; a certificate's common
    # name is seen on both sides of a mutual TLS link (measured: tests/integration/test_keys.py)
    return {"id": member, "cert_common_names": [member]}


def _subjects_of(robots: Sequence[str], exclude: str | None = None) -> list[dict[str, Any]]:
    return [_subject(r) for r in robots if r != exclude]
