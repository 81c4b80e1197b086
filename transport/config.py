"""Zenoh session configuration, the same in every mrplan process.

Defaults: peer mode, multicast scouting off, explicit endpoints only (``--listen``,
``--connect``), gossip on with the ``greater-zid`` autoconnect strategy (each pair of peers
holds one link), and a 1000 ms lease with keep-alive 4, so that a frozen process is noticed
in about a second. The lease that counts is the one the silent process announced: every
process must use the same setting, which is why it lives here and nowhere else.

``--zenoh-config FILE`` passes a Zenoh config file through: the file is the base, explicit
``--listen``/``--connect`` still win, and the lease and keep-alive are set to mrplan's unless
the file changed them from Zenoh's defaults.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

#: the broker's default endpoint when nobody says otherwise (Zenoh's usual port)
DEFAULT_BROKER_ENDPOINT = "tcp/127.0.0.1:7447"
#: a peer's default listen endpoint: loopback, any free port
DEFAULT_PEER_LISTEN = "tcp/127.0.0.1:0"
LEASE_MS = 1000
KEEP_ALIVE = 4
ZENOH_DEFAULT_LEASE_MS = 10000
ZENOH_DEFAULT_KEEP_ALIVE = 4
AUTOCONNECT = {"peer": {"to_router": "always", "to_peer": "greater-zid"}}
#: fewer Zenoh runtime threads (12-16 -> 8-9 per session, no loss measured); set in
#: children's environment by the launcher unless ZENOH_RUNTIME is already set
ZENOH_RUNTIME = ("(rx:(handover:app),acc:(handover:app),net:(handover:app),tx:(handover:app),"
                 "app:(worker_threads:1,max_blocking_threads:2))")


@dataclass
class SessionSettings:
    """What a process asks of its Zenoh session (from the command line)."""

    listen: list[str] = field(default_factory=list)
    connect: list[str] = field(default_factory=list)
    config_file: str | None = None
    mode: str = "peer"
    multicast: bool = False

    def entries(self) -> dict[str, Any]:
        """The config keys mrplan sets, as JSON values (what :func:`make_config` inserts)."""
        return {
            "mode": self.mode,
            "scouting/multicast/enabled": self.multicast,
            "scouting/gossip/enabled": True,
            "scouting/gossip/autoconnect_strategy": AUTOCONNECT,
            "listen/endpoints": list(self.listen),
            "connect/endpoints": list(self.connect),
            "transport/link/tx/lease": LEASE_MS,
            "transport/link/tx/keep_alive": KEEP_ALIVE,
        }


def check_endpoint(text: str) -> str:
    """``proto/address``: a cheap syntax check so a typo fails at once, with a message."""
    proto, sep, addr = text.partition("/")
    if not sep or not proto or not addr or proto not in ("tcp", "udp", "tls", "quic", "ws",
                                                          "unixsock-stream"):
        raise ValueError(f"{text!r} is not a Zenoh endpoint (e.g. tcp/127.0.0.1:7447)")
    return text


def make_config(settings: SessionSettings) -> Any:
    """A ``zenoh.Config`` for these settings (imports zenoh)."""
    import zenoh

    entries = settings.entries()
    if settings.config_file:
        if not os.path.isfile(settings.config_file):
            raise FileNotFoundError(f"no Zenoh config file {settings.config_file!r}")
        cfg = zenoh.Config.from_file(settings.config_file)
        keep: dict[str, Any] = {}
        if settings.listen:
            keep["listen/endpoints"] = entries["listen/endpoints"]
        if settings.connect:
            keep["connect/endpoints"] = entries["connect/endpoints"]
        if _get(cfg, "transport/link/tx/lease") in (None, ZENOH_DEFAULT_LEASE_MS):
            keep["transport/link/tx/lease"] = LEASE_MS
        if _get(cfg, "transport/link/tx/keep_alive") in (None, ZENOH_DEFAULT_KEEP_ALIVE):
            keep["transport/link/tx/keep_alive"] = KEEP_ALIVE
        entries = keep
    else:
        cfg = zenoh.Config()
    for key, value in entries.items():
        cfg.insert_json5(key, json.dumps(value))
    return cfg


def _get(cfg: Any, key: str) -> Any:
    try:
        return json.loads(cfg.get_json(key))
    except Exception:
        return None


def config_summary(cfg: Any) -> dict[str, Any]:
    """The settings that matter, read back from a ``zenoh.Config`` (for logs and tests)."""
    keys = ("mode", "scouting/multicast/enabled", "scouting/gossip/autoconnect_strategy",
            "listen/endpoints", "connect/endpoints", "transport/link/tx/lease",
            "transport/link/tx/keep_alive")
    return {k: _get(cfg, k) for k in keys}


def settings_from_args(args: Any, *, default_listen: Sequence[str] = (),
                       default_connect: Sequence[str] = ()) -> SessionSettings:
    """From argparse results with ``connect``, ``listen`` (lists) and ``zenoh_config``;
    a MissionError (a ValueError) names every bad endpoint and a missing config file."""
    from mission.errors import Issue, MissionError

    listen = list(getattr(args, "listen", None) or default_listen)
    connect = list(getattr(args, "connect", None) or default_connect)
    issues: list[Issue] = []
    for opt, items in (("--listen", listen), ("--connect", connect)):
        for e in items:
            try:
                check_endpoint(e)
            except ValueError as exc:
                issues.append(Issue(opt, str(exc)))
    config_file = getattr(args, "zenoh_config", None)
    if config_file and not os.path.isfile(config_file):
        issues.append(Issue("--zenoh-config", f"no such file {config_file!r}"))
    if issues:
        raise MissionError(issues)
    mode = getattr(args, "mode", None) or "peer"
    if mode == "client":
        listen = []  # a client listens nowhere
    return SessionSettings(listen=listen, connect=connect, config_file=config_file, mode=mode)
