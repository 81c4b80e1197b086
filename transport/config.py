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
import logging
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from .errors import Issue, TransportError

log = logging.getLogger(__name__)

#: the broker's default endpoint when nobody says otherwise (Zenoh's usual port)
DEFAULT_BROKER_ENDPOINT = "tcp/127.0.0.1:7447"
#: a peer's default listen endpoint: loopback, any free port
DEFAULT_PEER_LISTEN = "tcp/127.0.0.1:0"
LEASE_MS = 1000
KEEP_ALIVE = 4
#: a longer lease than LEASE_MS for every process of a run (``mrplan run`` sets it in its
#: children's environment when they crowd the cores: ``agents.runtime.crowded_lease_ms``)
LEASE_ENV = "MRPLAN_LEASE_MS"
ZENOH_DEFAULT_LEASE_MS = 10000
ZENOH_DEFAULT_KEEP_ALIVE = 4
AUTOCONNECT = {"peer": {"to_router": "always", "to_peer": "greater-zid"}}
#: fewer Zenoh runtime threads (12-16 -> 11-12 per session, no loss measured); set in
#: children's environment by the launcher unless ZENOH_RUNTIME is already set.
#: Four app workers, not one: Zenoh sets SO_LINGER 10 s on its TCP links and closes an
#: expired link inside a runtime worker, so a link whose peer vanished with data unsent (a
#: pulled cable, tests/test_netns.py) blocks one worker for up to 10 s. With a single worker
#: every other link of the process stalled with it: the broker lost all robots, not just the
#: cut one. Each worker covers one link cut at the same moment (measured: 1 worker, 1 cut:
#: stall; 2 workers, 1 cut: none; 2 workers, 2 cuts: stall; 4 workers, 2 cuts: none).
ZENOH_RUNTIME = ("(rx:(handover:app),acc:(handover:app),net:(handover:app),tx:(handover:app),"
                 "app:(worker_threads:4,max_blocking_threads:2))")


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
            "transport/link/tx/lease": lease_ms(),
            "transport/link/tx/keep_alive": KEEP_ALIVE,
        }


def lease_ms() -> int:
    """The lease of this process's links: LEASE_MS, or ``$MRPLAN_LEASE_MS`` when that is a
    longer one (at most Zenoh's default, 10 s)."""
    value = os.environ.get(LEASE_ENV, "")
    if value.isdigit():
        return min(max(int(value), LEASE_MS), ZENOH_DEFAULT_LEASE_MS)
    return LEASE_MS


def check_endpoint(text: str) -> str:
    """``proto/address``: a cheap syntax check so a typo fails at once, with a message."""
    proto, sep, addr = text.partition("/")
    if not sep or not proto or not addr or proto not in ("tcp", "udp", "tls", "quic", "ws",
                                                          "unixsock-stream"):
        raise ValueError(f"{text!r} is not a Zenoh endpoint (e.g. tcp/127.0.0.1:7447)")
    return text


#: the environment variable Zenoh's own tools read a config file from; ``--zenoh-config`` wins
ZENOH_CONFIG_ENV = "ZENOH_CONFIG"


def config_file_of(config_file: str | None) -> str | None:
    """The config file a process uses: ``--zenoh-config`` if given, else ``$ZENOH_CONFIG``."""
    return config_file or os.environ.get(ZENOH_CONFIG_ENV) or None


def make_config(settings: SessionSettings) -> Any:
    """A ``zenoh.Config`` for these settings (imports zenoh); without a config file in the
    settings, ``$ZENOH_CONFIG``'s is taken."""
    import zenoh

    entries = settings.entries()
    config_file = config_file_of(settings.config_file)
    if config_file:
        if not os.path.isfile(config_file):
            raise FileNotFoundError(f"no Zenoh config file {config_file!r}")
        cfg = zenoh.Config.from_file(config_file)
        keep: dict[str, Any] = {}
        if settings.listen:
            keep["listen/endpoints"] = entries["listen/endpoints"]
        if settings.connect:
            keep["connect/endpoints"] = entries["connect/endpoints"]
        if settings.mode != "peer":
            keep["mode"] = settings.mode  # `mrplan router`, `--mode client`, `mrplan result`
        if _get(cfg, "transport/link/tx/lease") in (None, ZENOH_DEFAULT_LEASE_MS):
            keep["transport/link/tx/lease"] = lease_ms()
        if _get(cfg, "transport/link/tx/keep_alive") in (None, ZENOH_DEFAULT_KEEP_ALIVE):
            keep["transport/link/tx/keep_alive"] = KEEP_ALIVE
        entries = keep
    else:
        cfg = zenoh.Config()
    for key, value in entries.items():
        cfg.insert_json5(key, json.dumps(value))
    if config_file:
        _check_security(cfg, config_file)
    return cfg


# --------------------------------------------------------------------------- security
#
# Who may take part is Zenoh's own business, set in the config file every process takes
# (docs/security.md): TLS links (``tls/HOST:PORT`` endpoints; ``transport/link/tls``: the
# CA that signs every member's certificate, this process's certificate and key for the
# links it accepts and for those it opens, ``enable_mtls`` so that a listener accepts only
# certificates signed by that CA) and user/password authentication
# (``transport/auth/usrpwd``: this process's user and password, and the dictionary of the
# users it admits). Nothing of it is mrplan's code: these helpers only read it back (for
# logs and tests) and catch the mistakes that would silently weaken it.

TLS_FILE_KEYS = ("root_ca_certificate", "listen_private_key", "listen_certificate",
                 "connect_private_key", "connect_certificate")
SECURE_PROTOCOLS = ("tls", "quic")


def security_summary(cfg: Any) -> dict[str, Any]:
    """What the session requires of its peers, read back from a ``zenoh.Config`` (no secret
    is included): ``tls`` (a CA or a certificate is set), ``mtls``, ``verify_name``,
    ``usrpwd`` (a user is set), ``dictionary`` (it admits users from a file), ``protocols``
    (the whitelist, or None) and ``plain_endpoints`` (endpoints that are neither tls nor
    quic)."""
    tls = _get(cfg, "transport/link/tls") or {}
    usr = _get(cfg, "transport/auth/usrpwd") or {}
    mode = _get(cfg, "mode") or "peer"
    endpoints = _endpoints(_get(cfg, "connect/endpoints"), mode)
    if mode != "client":  # a client listens nowhere
        endpoints = _endpoints(_get(cfg, "listen/endpoints"), mode) + endpoints
    return {
        "tls": any(tls.get(k) for k in TLS_FILE_KEYS),
        "mtls": bool(tls.get("enable_mtls")),
        "verify_name": tls.get("verify_name_on_connect") is not False,
        "usrpwd": bool(usr.get("user")),
        "dictionary": bool(usr.get("dictionary_file")),
        "protocols": _get(cfg, "transport/link/protocols"),
        "plain_endpoints": [e for e in endpoints
                            if e.partition("/")[0] not in SECURE_PROTOCOLS],
    }


def _endpoints(value: Any, mode: str) -> list[str]:
    """Endpoints are a list, or a map per mode ({"peer": [...], "router": [...]})."""
    if isinstance(value, dict):
        value = value.get(mode)
    return [str(e) for e in value] if isinstance(value, list) else []


def _check_security(cfg: Any, source: str) -> None:
    """Missing certificate, key or dictionary files are named (FileNotFoundError) where
    Zenoh would report only the first, when the session opens; TLS settings next to plain ``tcp/`` endpoints (links over
    them are neither encrypted nor certificate-checked) are logged as a warning."""
    tls = _get(cfg, "transport/link/tls") or {}
    usr = _get(cfg, "transport/auth/usrpwd") or {}
    paths = [(f"transport/link/tls/{k}", tls.get(k)) for k in TLS_FILE_KEYS]
    paths.append(("transport/auth/usrpwd/dictionary_file", usr.get("dictionary_file")))
    missing = [f"{key}: {path!r}" for key, path in paths
               if isinstance(path, str) and path and not os.path.isfile(path)]
    if missing:
        raise FileNotFoundError(f"{source}: no such file for " + "; ".join(missing))
    summary = security_summary(cfg)
    if summary["tls"] and summary["plain_endpoints"]:
        log.warning("%s sets TLS, but these endpoints are not tls/: %s (links over them are "
                    "not encrypted)", source, ", ".join(summary["plain_endpoints"]))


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


def session_settings(listen: Sequence[str] = (), connect: Sequence[str] = (),
                     config_file: str | None = None, mode: str = "peer", *,
                     default_listen: Sequence[str] = (),
                     default_connect: Sequence[str] = ()) -> SessionSettings:
    """Checked settings (a TransportError names every bad endpoint and a missing config
    file); empty ``listen``/``connect`` take the defaults; a client listens nowhere."""
    listen = list(listen or default_listen)
    connect = list(connect or default_connect)
    issues: list[Issue] = []
    for opt, items in (("--listen", listen), ("--connect", connect)):
        for e in items:
            try:
                check_endpoint(e)
            except ValueError as exc:
                issues.append(Issue(opt, str(exc)))
    if config_file and not os.path.isfile(config_file):
        issues.append(Issue("--zenoh-config", f"no such file {config_file!r}"))
    env_file = None if config_file else config_file_of(None)
    if env_file and not os.path.isfile(env_file):
        issues.append(Issue(ZENOH_CONFIG_ENV, f"no such file {env_file!r} (the environment "
                            "variable; --zenoh-config overrides it)"))
    if issues:
        raise TransportError(issues)
    mode = mode or "peer"
    if mode == "client":
        listen = []  # a client listens nowhere
    return SessionSettings(listen=listen, connect=connect, config_file=config_file, mode=mode)
