"""``mrplan console MISSION_ID --connect ENDPOINT [--team T --key K] [--port 8080]``: the
local web server of the operator's console (uvicorn), on 127.0.0.1 unless ``--host``.

Who it is decides what it can do: without ``--team`` it reads an unsigned run and may send
(anyone may, on an unsigned run); with ``--team`` and the launcher's key it verifies every
message and signs what it sends as ``mrplan amend`` does; with any other key (the viewer's)
it verifies and can send nothing. Control over HTTP needs a token besides: a random one,
or ``$MRPLAN_CONSOLE_TOKEN`` (``mrplan run --console`` passes its own so that it can print
the URL), carried in the page's URL after ``#token=``.
"""

from __future__ import annotations

import argparse
import logging
import os
import secrets
import sys
from typing import Any

from agents.exits import Exit

log = logging.getLogger("mrplan.console")

TOKEN_ENV = "MRPLAN_CONSOLE_TOKEN"
DEFAULT_PORT = 8080


def add_console_command(sub: Any) -> None:
    from mrplan.args import transport_args

    p = sub.add_parser("console", help="the operator's console: the live mission in a browser",
                       description="A local web server that subscribes to the mission's key "
                       "space and serves one page and an HTTP API (docs/console.md).")
    p.add_argument("mission_id", help="the mission's id (greenhouse-4)")
    p.add_argument("--port", type=int, default=DEFAULT_PORT,
                   help="HTTP port (0: a free one)")
    p.add_argument("--host", default="127.0.0.1",
                   help="HTTP address to bind (another than loopback exposes the console)")
    transport_args(p, listen_help="listen here (peer mode; default tcp/127.0.0.1:0)",
                       connect_help="the broker's or a router's endpoint (default "
                       "tcp/127.0.0.1:7447)", mode="peer")
    p.set_defaults(func=cmd_console)


def _identity(args: argparse.Namespace) -> tuple[Any, bool, str]:
    """(the session's identity, whether it may control, who it is)."""
    from mission.errors import Issue, MissionError
    from mrplan.trusted import viewer_identity

    if args.team is None:
        if args.key is not None:
            raise MissionError([Issue("--key", "--key needs --team")])
        return None, True, "unsigned"
    if args.key is None:
        return viewer_identity(args.team), False, "viewer"
    from transport.identity import TeamFileError, load_private_key, load_team, public_text

    try:
        team, key = load_team(args.team), load_private_key(args.key)
    except TeamFileError as exc:
        raise MissionError([Issue("--team/--key", p) for p in exc.problems]) from None
    if team.launcher is not None and public_text(team.launcher.key) == public_text(key):
        from transport.identity import Identity

        return Identity("launcher", key, team), True, "launcher"
    return viewer_identity(args.team), False, "viewer"


def cmd_console(args: argparse.Namespace) -> int:
    try:
        import uvicorn

        from .api import create_app
    except ImportError as exc:
        print(f"mrplan console: the console's dependencies are missing ({exc}): "
              "pip install 'mrplan[console]'", file=sys.stderr)
        return Exit.INPUT
    from mrplan.args import transport_config
    from transport.config import DEFAULT_BROKER_ENDPOINT
    from transport.keys import check_chunk
    from transport.node import Node

    from .control import Sender
    from .feed import Feed
    from .model import ConsoleModel

    try:
        check_chunk(args.mission_id, "mission id")
        settings = transport_config(args, mode=args.mode).settings(
            default_listen=["tcp/127.0.0.1:0"] if args.mode == "peer" else [],
            default_connect=[DEFAULT_BROKER_ENDPOINT])
    except ValueError as exc:
        print(f"mrplan console: {exc}", file=sys.stderr)
        return Exit.INPUT
    if not 0 <= args.port <= 65535:
        print(f"mrplan console: --port {args.port}: not a port", file=sys.stderr)
        return Exit.INPUT
    identity, may_control, who = _identity(args)
    node = Node(settings, identity.id if identity is not None else "console",
                args.mission_id, identity=identity, warn_connect=True)
    model = ConsoleModel(args.mission_id)
    feed = Feed(model, node)
    sender = Sender(model, node) if may_control else None
    token = (os.environ.get(TOKEN_ENV) or secrets.token_urlsafe(18)) if may_control else None
    app = create_app(model, sender, token, who)
    config = uvicorn.Config(app, host=args.host, port=args.port, log_level="warning",
                            access_log=False, lifespan="off")
    server = uvicorn.Server(config)
    feed.start()
    if sender is not None:
        sender.start()
    try:
        _serve(server, args, token, who)
    finally:
        feed.stop()
        if sender is not None:
            sender.stop()
        node.close()
    return Exit.OK


def _serve(server: Any, args: argparse.Namespace, token: str | None, who: str) -> None:
    """Bind, say the URL (the real port when 0 was asked), serve until interrupted."""
    import asyncio

    async def main() -> None:
        config = server.config
        if not config.loaded:
            config.load()
        server.lifespan = config.lifespan_class(config)
        await server.startup()
        if server.should_exit:
            raise SystemExit(Exit.INPUT)  # the port is in use: uvicorn said which
        port = server.servers[0].sockets[0].getsockname()[1]
        url = f"http://{args.host}:{port}/" + (f"#token={token}" if token else "")
        print(f"mrplan console: {args.mission_id} at {url} ({who}"
              f"{'' if token else ', view only'})", flush=True)
        log.info("console for %s on %s (%s)", args.mission_id, url.split("#")[0], who)
        await server.main_loop()
        await server.shutdown()

    # SIGTERM, SIGHUP and Ctrl-C end it as every command ends (exit 130: agents.interrupt)
    server.install_signal_handlers = lambda: None  # type: ignore[method-assign]
    asyncio.run(main())
