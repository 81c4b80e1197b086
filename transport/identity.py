"""Who is who in a mission team: Ed25519 key pairs and the team file.

A message's ``sender`` field means nothing by itself (anyone on the network can write
"broker" there); what counts is the key that signed it (:mod:`transport.envelope`). The
team file is the list of those keys, the same file on every host:

.. code-block:: json

    {"version": 1, "mission_id": "greenhouse-4",
     "broker": {"id": "broker", "public_key": "<base64 of 32 raw bytes>"},
     "robots": {"ugv-1": "<base64>", "mm-1": "<base64>"},
     "launcher": {"id": "launcher", "public_key": "<base64>"}}

``mission_id``, ``launcher`` and ``controllers`` are optional (the launcher of ``mrplan
run`` reports the process faults it applies; ``controllers``, robot id -> public key, are
the robots' controllers of the driver protocol, docs/robots.md: member id
:func:`controller_id`, e.g. ``ugv-1.controller``). Private keys are PKCS#8 PEM files, readable by their owner only.
Every problem with a file is collected and raised at once as a :class:`TeamFileError`
naming the file and the field, for the command line to print (exit 2).
"""

from __future__ import annotations

import base64
import binascii
import json
import os
import stat
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives import serialization
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey, Ed25519PublicKey

from .keys import check_chunk

TEAM_VERSION = 1
BROKER = "broker"
ROBOT = "robot"
LAUNCHER = "launcher"
CONTROLLER = "controller"
ROLES = (BROKER, ROBOT, LAUNCHER, CONTROLLER)
#: a controller's member id is its robot's id and this suffix
CONTROLLER_SUFFIX = ".controller"


def controller_id(robot_id: str) -> str:
    """The member id of ``robot_id``'s controller (the driver protocol's other end)."""
    return robot_id + CONTROLLER_SUFFIX


class TeamFileError(ValueError):
    """Every problem found in a key or team file, each as ``place: what``."""

    def __init__(self, problems: Iterable[str]) -> None:
        self.problems = list(problems)
        super().__init__("; ".join(self.problems))


# --------------------------------------------------------------------------- keys


def new_private_key() -> Ed25519PrivateKey:
    return Ed25519PrivateKey.generate()


def public_text(key: Ed25519PublicKey | Ed25519PrivateKey) -> str:
    """The team file's form of a public key: base64 of its 32 raw bytes."""
    pub = key.public_key() if isinstance(key, Ed25519PrivateKey) else key
    raw = pub.public_bytes(serialization.Encoding.Raw, serialization.PublicFormat.Raw)
    return base64.b64encode(raw).decode()


def parse_public(text: Any, place: str) -> Ed25519PublicKey:
    if not isinstance(text, str):
        raise TeamFileError([f"{place}: expected a base64 public key, got {type(text).__name__}"])
    try:
        raw = base64.b64decode(text, validate=True)
    except (binascii.Error, ValueError):
        raise TeamFileError([f"{place}: not base64"]) from None
    if len(raw) != 32:
        raise TeamFileError([f"{place}: an Ed25519 public key is 32 bytes, this is {len(raw)}"])
    return Ed25519PublicKey.from_public_bytes(raw)


def write_private_key(path: str | Path, key: Ed25519PrivateKey) -> Path:
    """PKCS#8 PEM, created with mode 0600 (never readable by others, not even briefly)."""
    path = Path(path)
    data = key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                             serialization.NoEncryption())
    write_secret(path, data)
    return path


def write_secret(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    try:
        os.fchmod(fd, 0o600)
        os.write(fd, data)
    finally:
        os.close(fd)


def load_private_key(path: str | Path) -> Ed25519PrivateKey:
    """A private key file; a missing, unreadable, wrong-type or world-readable file is named."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise TeamFileError([f"{path}: cannot read the key file ({exc.strerror})"]) from None
    try:
        key = serialization.load_pem_private_key(data, password=None)
    except (ValueError, TypeError) as exc:
        raise TeamFileError([f"{path}: not a PEM private key ({exc})"]) from None
    if not isinstance(key, Ed25519PrivateKey):
        raise TeamFileError([f"{path}: not an Ed25519 key ({type(key).__name__})"])
    mode = path.stat().st_mode
    if mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise TeamFileError([f"{path}: a private key must be readable by its owner only "
                             f"(mode {stat.S_IMODE(mode):04o}; chmod 600 it)"])
    return key


def verify(key: Ed25519PublicKey, signature: bytes, data: bytes) -> bool:
    try:
        key.verify(signature, data)
    except InvalidSignature:
        return False
    return True


# --------------------------------------------------------------------------- the team


@dataclass
class Member:
    id: str
    role: str
    key: Ed25519PublicKey


@dataclass
class Team:
    """The members of a mission team and their public keys."""

    broker: Member
    robots: dict[str, Member] = field(default_factory=dict)
    launcher: Member | None = None
    mission_id: str | None = None
    source: str = "<team>"
    #: robot id -> its controller (member id ``controller_id(robot id)``)
    controllers: dict[str, Member] = field(default_factory=dict)

    def member(self, sender: str) -> Member | None:
        if sender == self.broker.id:
            return self.broker
        if self.launcher is not None and sender == self.launcher.id:
            return self.launcher
        if sender.endswith(CONTROLLER_SUFFIX) and sender not in self.robots:
            ctl = self.controllers.get(sender[: -len(CONTROLLER_SUFFIX)])
            return ctl if ctl is not None and ctl.id == sender else None
        return self.robots.get(sender)

    @property
    def robot_ids(self) -> list[str]:
        return list(self.robots)

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"version": TEAM_VERSION}
        if self.mission_id is not None:
            out["mission_id"] = self.mission_id
        out["broker"] = {"id": self.broker.id, "public_key": public_text(self.broker.key)}
        out["robots"] = {rid: public_text(m.key) for rid, m in self.robots.items()}
        if self.launcher is not None:
            out["launcher"] = {"id": self.launcher.id,
                               "public_key": public_text(self.launcher.key)}
        if self.controllers:
            out["controllers"] = {r: public_text(m.key) for r, m in self.controllers.items()}
        return out

    def write(self, path: str | Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(self.to_json(), indent=1) + "\n", encoding="utf-8")
        return path


def make_team(broker_key: Ed25519PublicKey, robots: dict[str, Ed25519PublicKey], *,
              mission_id: str | None = None, broker_id: str = BROKER,
              launcher_key: Ed25519PublicKey | None = None,
              controller_keys: dict[str, Ed25519PublicKey] | None = None) -> Team:
    controllers = controller_keys or {}
    ids = [broker_id, *robots] + ([LAUNCHER] if launcher_key is not None else []) \
        + [controller_id(r) for r in controllers]
    problems = _check_ids(ids, "team")
    problems += [f"team: controller of {r!r}, not a robot of the team"
                 for r in controllers if r not in robots]
    if problems:
        raise TeamFileError(problems)
    return Team(broker=Member(broker_id, BROKER, broker_key),
                robots={r: Member(r, ROBOT, k) for r, k in robots.items()},
                launcher=(Member(LAUNCHER, LAUNCHER, launcher_key)
                          if launcher_key is not None else None),
                mission_id=mission_id,
                controllers={r: Member(controller_id(r), CONTROLLER, k)
                             for r, k in controllers.items()})


def _check_ids(ids: list[str], place: str) -> list[str]:
    problems: list[str] = []
    seen: set[str] = set()
    for i in ids:
        try:
            check_chunk(i, "member id")
        except ValueError as exc:
            problems.append(f"{place}: {exc}")
        if i in seen:
            problems.append(f"{place}: member id {i!r} appears twice")
        seen.add(i)
    return problems


def load_team(path: str | Path) -> Team:
    """Read and check a team file; every problem is listed in one :class:`TeamFileError`."""
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise TeamFileError([f"{path}: cannot read the team file ({exc.strerror})"]) from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise TeamFileError([f"{path}: not JSON ({exc})"]) from None
    return team_from_json(data, str(path))


def team_from_json(data: Any, source: str) -> Team:
    if not isinstance(data, dict):
        raise TeamFileError([f"{source}: expected a JSON object"])
    problems: list[str] = []
    if data.get("version", TEAM_VERSION) != TEAM_VERSION:
        problems.append(f"{source}: version: expected {TEAM_VERSION}, got {data.get('version')!r}")
    unknown = sorted(set(data) - {"version", "mission_id", "broker", "robots", "launcher",
                                  "controllers"})
    if unknown:
        problems.append(f"{source}: unknown fields {', '.join(unknown)}")
    mission_id = data.get("mission_id")
    if mission_id is not None:
        try:
            check_chunk(mission_id, "mission id")
        except ValueError as exc:
            problems.append(f"{source}: mission_id: {exc}")
    broker = _member(data.get("broker"), f"{source}: broker", BROKER, problems, required=True)
    launcher = _member(data.get("launcher"), f"{source}: launcher", LAUNCHER, problems,
                       required=False)
    robots: dict[str, Member] = {}
    raw_robots = data.get("robots")
    if not isinstance(raw_robots, dict) or not raw_robots:
        problems.append(f"{source}: robots: expected an object robot id -> public key")
    else:
        for rid, text in raw_robots.items():
            try:
                robots[rid] = Member(rid, ROBOT, parse_public(text, f"{source}: robots.{rid}"))
            except TeamFileError as exc:
                problems.extend(exc.problems)
    controllers = _controllers(data.get("controllers"), source, robots, problems)
    ids = ([broker.id] if broker else []) + list(raw_robots or {}) \
        + ([launcher.id] if launcher else []) + [m.id for m in controllers.values()]
    problems.extend(_check_ids(ids, source))
    if problems or broker is None:
        raise TeamFileError(problems)
    return Team(broker=broker, robots=robots, launcher=launcher,
                mission_id=mission_id, source=source, controllers=controllers)


def _controllers(raw: Any, source: str, robots: dict[str, Member],
                 problems: list[str]) -> dict[str, Member]:
    """The team file's ``controllers`` (robot id -> public key), each of a robot of it."""
    out: dict[str, Member] = {}
    if raw is None:
        return out
    if not isinstance(raw, dict):
        problems.append(f"{source}: controllers: expected an object robot id -> public key")
        return out
    for rid, text in raw.items():
        if rid not in robots:
            problems.append(f"{source}: controllers.{rid}: not a robot of the team")
            continue
        try:
            out[rid] = Member(controller_id(rid), CONTROLLER,
                              parse_public(text, f"{source}: controllers.{rid}"))
        except TeamFileError as exc:
            problems.extend(exc.problems)
    return out


def _member(raw: Any, place: str, role: str, problems: list[str],
            required: bool) -> Member | None:
    if raw is None and not required:
        return None
    if not isinstance(raw, dict):
        problems.append(f"{place}: expected an object with id and public_key")
        return None
    mid = raw.get("id", role)
    if not isinstance(mid, str):
        problems.append(f"{place}.id: expected a string")
        return None
    try:
        key = parse_public(raw.get("public_key"), f"{place}.public_key")
    except TeamFileError as exc:
        problems.extend(exc.problems)
        return None
    return Member(mid, role, key)


@dataclass
class Identity:
    """This process: its member id, its private key and the team it belongs to."""

    id: str
    key: Ed25519PrivateKey
    team: Team

    @property
    def role(self) -> str:
        member = self.team.member(self.id)
        assert member is not None
        return member.role

    def sign(self, data: bytes) -> bytes:
        return self.key.sign(data)


def load_identity(team_file: str | Path, key_file: str | Path, me: str) -> Identity:
    """The team, this process's key, and the check that the key is the team's key for ``me``
    (a key that is not ``me``'s would sign messages every receiver drops)."""
    problems: list[str] = []
    team: Team | None = None
    key: Ed25519PrivateKey | None = None
    for load in ("team", "key"):
        try:
            if load == "team":
                team = load_team(team_file)
            else:
                key = load_private_key(key_file)
        except TeamFileError as exc:
            problems.extend(exc.problems)
    if team is not None and key is not None:
        member = team.member(me)
        if member is None:
            problems.append(f"{team_file}: {me!r} is not a member of the team "
                            f"(members: {', '.join([team.broker.id, *team.robots])})")
        elif public_text(member.key) != public_text(key):
            problems.append(f"{key_file}: this is not the key of {me!r} in {team_file}")
    if problems or team is None or key is None:
        raise TeamFileError(problems)
    return Identity(me, key, team)
