"""``mrplan keys init DIR --robots ugv-1,mm-1,arm-1``: a mission team's keys, certificates
and Zenoh configs (transport.teamkeys writes them; docs/security.md says how to use them)."""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path
from typing import Any

from agents.exits import Exit
from mission.errors import Issue, MissionError

log = logging.getLogger("mrplan")


def add_keys_command(sub: Any) -> None:
    p = sub.add_parser("keys", help="make a mission team's keys, certificates and configs")
    ksub = p.add_subparsers(dest="keys_command", required=True)
    k = ksub.add_parser("init", help="write signing keys, the team file, a CA, certificates "
                        "and one Zenoh config per process into DIR")
    k.add_argument("dir", help="output directory (must not hold a team.json)")
    k.add_argument("--robots", required=True, help="robot ids, comma-separated")
    k.add_argument("--mission-id", default=None,
                   help="bind the team and its access rules to this mission id")
    k.add_argument("--host", action="append", default=[], metavar="ID=HOST",
                   help="also name HOST (address or DNS name) in ID's certificate; repeatable")
    ca = k.add_mutually_exclusive_group()
    ca.add_argument("--ca-dir", default=None, metavar="CADIR",
                    help="where the CA's private key goes, apart from DIR (default: DIR-ca; "
                    "keep it offline, it only adds members)")
    ca.add_argument("--no-ca-key", action="store_true",
                    help="write no CA private key at all (the team cannot grow: a new member "
                    "needs a new team)")
    k.set_defaults(func=cmd_keys_init)


def _hosts(items: list[str], members: list[str]) -> tuple[dict[str, list[str]], list[Issue]]:
    hosts: dict[str, list[str]] = {}
    issues: list[Issue] = []
    for item in items:
        member, sep, host = item.partition("=")
        if not sep or not host or member not in members:
            issues.append(Issue("--host", f"{item!r}: expected ID=HOST with ID one of "
                                f"{', '.join(members)}"))
            continue
        hosts.setdefault(member, []).append(host)
    return hosts, issues


def cmd_keys_init(args: argparse.Namespace) -> int:
    from transport.keys import check_chunk
    from transport.teamkeys import KeysInit, parse_robots, write_keys

    issues: list[Issue] = []
    robots: list[str] = []
    try:
        robots = parse_robots(args.robots)
    except ValueError as exc:
        issues.append(Issue("--robots", str(exc)))
    if args.mission_id is not None:
        try:
            check_chunk(args.mission_id, "mission id")
        except ValueError as exc:
            issues.append(Issue("--mission-id", str(exc)))
    spec = KeysInit(out=Path(args.dir), robots=robots, mission_id=args.mission_id,
                    ca_dir=_ca_dir(args, issues))
    spec.hosts, bad = _hosts(args.host, spec.members)
    issues.extend(bad)
    if (spec.out / "team.json").exists():
        issues.append(Issue(str(spec.out), "holds a team.json already (keys init does not "
                            "overwrite a team; use another directory)"))
    if issues:
        raise MissionError(issues)
    written = write_keys(spec)
    sys.stdout.write(f"team file {written['team']}\n")
    for member, cfg in written["configs"].items():
        sys.stdout.write(f"{member}: --team {written['team']} --key {written['keys'][member]} "
                         f"--zenoh-config {cfg}\n")
    if written["ca_key"]:
        sys.stdout.write(f"CA private key {written['ca_key']} (apart from the team's files: "
                         "keep it offline)\n")
    else:
        sys.stdout.write("no CA private key written (--no-ca-key)\n")
    return Exit.OK


def _ca_dir(args: argparse.Namespace, issues: list[Issue]) -> Path | None:
    """Where ``ca.key`` goes: ``--ca-dir``, else ``DIR-ca``; None with ``--no-ca-key``. It
    may not be DIR nor inside it, nor hold a ca.key already, nor anything else (a directory
    of its own: ``--ca-dir ~`` would have made the home directory 0700)."""
    if args.no_ca_key:
        return None
    out = Path(args.dir).resolve()
    d = Path(args.ca_dir) if args.ca_dir else out.with_name(out.name + "-ca")
    full = d.resolve()
    if full == out or out in full.parents:
        issues.append(Issue("--ca-dir", f"{d} is inside {args.dir}: the CA's key is kept "
                            "apart from the members' files"))
    elif (full / "ca.key").exists():
        issues.append(Issue("--ca-dir", f"{d} holds a ca.key already (not overwritten)"))
    elif full.exists() and not full.is_dir():
        issues.append(Issue("--ca-dir", f"{d} is not a directory"))
    elif full.is_dir() and any(full.iterdir()):
        issues.append(Issue("--ca-dir", f"{d} is not empty: the CA's key goes in a "
                            "directory of its own (name a new or an empty one)"))
    return d
