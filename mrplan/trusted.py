"""Whom ``mrplan result`` believes: with ``--team``, only a reply signed by the broker's
key for this very query (its nonce); without, only when one process answers (a second queryable on the key, a rogue's or
not, makes the answer untrustworthy: refused, both named)."""

from __future__ import annotations

import json
from typing import Any

from mission.errors import Issue, MissionError


def viewer_identity(team_file: str | None) -> Any:
    """An identity that verifies the team's messages (it signs nothing anyone takes)."""
    if team_file is None:
        return None
    from transport.identity import Identity, TeamFileError, load_team, new_private_key

    try:
        team = load_team(team_file)
    except TeamFileError as exc:
        raise MissionError([Issue("--team", p) for p in exc.problems]) from None
    return Identity("viewer", new_private_key(), team)


class Untrusted(Exception):
    """Several processes answered and nothing tells the broker's reply from the others."""


def read_answer(node: Any, key: str, kind: str, timeout: float) -> tuple[Any, str | None]:
    """The JSON object answered on ``key`` and who answered it (None, None: nobody).

    With ``--team`` the query carries a fresh random nonce and only a reply whose broker
    signature binds it is taken (a reply captured in one run and served again
    by a rogue queryable in another is refused as ``stale_reply``); "who" names the run
    the broker signed."""
    from transport.envelope import new_nonce

    signed = node.signed
    answers: list[tuple[Any, str]] = []
    repliers: set[str] = set()
    nonce = new_nonce() if signed is not None else b""
    for a in node.replies(key, timeout=timeout, nonce=nonce):
        zid, body = a.zid, a.payload
        repliers.add(zid)
        if signed is not None:
            if signed.open_detached(a.payload, a.attachment, kind, nonce) is None:
                continue
            run = signed.last_envelope[2] if signed.last_envelope else "?"
            who = f"{signed.team.broker.id} (signed, run {run}, Zenoh id {zid})"
        else:
            who = f"Zenoh id {zid} (unsigned)"
        try:
            obj = json.loads(body)
        except ValueError:
            continue
        if isinstance(obj, dict):
            answers.append((obj, who))
    if signed is None and len(repliers) > 1:
        raise Untrusted(f"{len(repliers)} processes answer {key} ({', '.join(sorted(repliers))}): "
                        "without --team nothing tells the broker's reply from the others")
    if not answers:
        return None, None
    return answers[-1] if signed is not None else answers[0]
