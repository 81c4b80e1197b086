"""``mrplan keys init DIR --robots ugv-1,mm-1,arm-1``: a mission team's keys, certificates
and Zenoh configs (transport.teamkeys writes them; docs/security.md says how to use them)."""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path
from typing import Any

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
    spec = KeysInit(out=Path(args.dir), robots=robots, mission_id=args.mission_id)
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
    return 0
