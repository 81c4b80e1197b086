"""The distributed commands of ``mrplan``: ``run``, ``broker``, ``robot`` and ``result``.

``mrplan.cli`` calls :func:`add_commands`; every module that opens a Zenoh session is imported
only when its command runs (``mrplan plan`` never loads zenoh).
"""

from __future__ import annotations

import argparse
import sys
import time
from typing import TYPE_CHECKING, Any

from agents.exits import Exit
from agents.phases import Phase

from .args import (
    broker_config,
    driver_args,
    mission_args,
    non_negative_float,
    non_negative_int,
    planning_args,
    positive_float,
    robot_config,
    run_config,
    transport_args,
    transport_config,
)

if TYPE_CHECKING:
    from agents.statusdoc import StatusDoc


def add_commands(sub: Any) -> None:
    p = sub.add_parser("run", help="broker + one robot process each, on Zenoh",
                       description="Start the broker and one OS process per robot on Zenoh, "
                       "show progress, end with the plan.")
    mission_args(p)
    planning_args(p)
    transport_args(p, listen_help="the broker's endpoint (default: 127.0.0.1, a free port)",
                       connect_help="also connect every process to this endpoint (a router)")
    p.add_argument("--logs", default=None, metavar="DIR",
                   help="log directory (default: out/<mission_id>/logs)")
    p.add_argument("--unsigned", action="store_true",
                   help="do not sign messages (default: keys made for the run in the logs "
                   "directory, or the --team directory's keys)")
    p.add_argument("--keys", default=None, metavar="DIR",
                   help="a mrplan keys init directory: TLS only, every process with its own "
                   "Zenoh config, certificate and signing key from DIR")
    p.add_argument("--console", type=non_negative_int, nargs="?", const=8080, default=None,
                   metavar="PORT", help="also start the operator's console (mrplan console) "
                   "on http://127.0.0.1:PORT/ (default 8080; 0: a free port) and print its URL")
    driver_args(p, run=True)
    p.set_defaults(func=_run)

    p = sub.add_parser("broker", help="the mission broker (stage 1, end of planning, consensus)")
    mission_args(p)
    planning_args(p)
    transport_args(p, listen_help="listen here (default tcp/127.0.0.1:7447)",
                       connect_help="connect to this endpoint")
    p.set_defaults(func=_broker)

    p = sub.add_parser("robot", help="one robot's planning process")
    p.add_argument("robot_id", help="this robot's id in the mission (ugv-1)")
    p.add_argument("--mission-id", required=True, help="the mission to join (greenhouse-4)")
    p.add_argument("--seed", type=non_negative_int, default=None,
                   help="override the broker's seed (robot i gets SeedSequence(seed).spawn(n)[i]; "
                   "default: the broker's)")
    p.add_argument("--serve", action="store_true",
                   help="after consensus, keep the token and serve my schedule")
    p.add_argument("--execute", action="store_true",
                   help="after consensus, carry my schedule out on the broker's mission clock")
    p.add_argument("--wait-timeout", type=positive_float, default=120.0, metavar="S",
                   help="how long to wait for the mission")
    driver_args(p, run=False)
    transport_args(p, listen_help="listen here (default tcp/127.0.0.1:0)",
                       connect_help="the broker's endpoint (default tcp/127.0.0.1:7447)",
                       mode="peer")
    p.set_defaults(func=_robot)

    p = sub.add_parser("router", help="a Zenoh router for robots on several hosts (no zenohd "
                       "needed)")
    p.add_argument("--seconds", type=positive_float, default=None, metavar="S",
                   help="stop after this long (default: until interrupted)")
    transport_args(p, listen_help="listen here (default tcp/0.0.0.0:7447)",
                       connect_help="connect to another router")
    p.set_defaults(func=_router)

    p = sub.add_parser("result", help="read the plan (or the status) of a running broker",
                       description="Ask a running broker for the mission's plan. Exit 0 with "
                       "the final plan; exit 3 with the status object while it is not final "
                       "(waiting, planning, consensus); exit 5 if nobody answers.")
    p.add_argument("mission_id", help="the mission's id (greenhouse-4)")
    p.add_argument("--timeout", type=positive_float, default=2.0, metavar="S",
                   help="seconds to wait for a reply")
    p.add_argument("--wait", type=non_negative_float, default=None, metavar="S",
                   help="ask again until the plan is final, at most S seconds (exit 3 if "
                   "not; default: ask once)")
    p.add_argument("--status", action="store_true",
                   help="the status object, even when done (exit 0 once done, else 3)")
    p.add_argument("--out", default=None, metavar="FILE",
                   help="write the JSON here instead of standard output")
    transport_args(p, listen_help="listen here (peer mode only)",
                       connect_help="the broker's or a router's endpoint (default "
                       "tcp/127.0.0.1:7447)", mode="client")
    p.set_defaults(func=_result)

    _execution_commands(sub)


def _execution_commands(sub: Any) -> None:
    """``status`` and ``amend``: looking at and changing a mission being carried out."""
    p = sub.add_parser("status", help="a running broker's status: the execution per robot",
                       description="Ask a running broker for its status; while the plan is "
                       "carried out (--execute), what each robot has done, runs and waits "
                       "for. Exit 0 when answered, 5 if nobody answers.")
    p.add_argument("mission_id", help="the mission's id (greenhouse-4)")
    p.add_argument("--timeout", type=positive_float, default=2.0, metavar="S",
                   help="seconds to wait for a reply")
    p.add_argument("--json", action="store_true", help="the status object as JSON")
    transport_args(p, listen_help="listen here (peer mode only)",
                       connect_help="the broker's or a router's endpoint (default "
                       "tcp/127.0.0.1:7447)", mode="client")
    p.set_defaults(func=_status)

    p = sub.add_parser("amend", help="add tasks to, or cancel a task of, a mission being "
                       "carried out (--execute)",
                       description="Send an amendment to the broker of a mission being "
                       "carried out; it makes a new revision of the plan. Exit 0 when taken, "
                       "2 when refused (the problems named), 5 if the broker does not answer.")
    p.add_argument("mission_id", help="the mission's id (greenhouse-4)")
    p.add_argument("--add", default=None, metavar="FILE",
                   help="a mission fragment (JSON or YAML): tree (tasks to add under the "
                   "root), actions, precedence, locations")
    p.add_argument("--cancel", default=None, metavar="TASK", help="a task id to cancel")
    p.add_argument("--wait", type=positive_float, default=15.0, metavar="S",
                   help="how long to wait for the broker to take it")
    transport_args(p, listen_help="listen here (peer mode only)",
                       connect_help="the broker's or a router's endpoint (default "
                       "tcp/127.0.0.1:7447)", mode="client")
    p.set_defaults(func=_amend)


def _timestamps() -> None:
    """Children's logs get wall-clock times (the launcher's own output stays terse)."""
    import logging

    fmt = logging.Formatter("%(asctime)s.%(msecs)03d %(levelname)s %(name)s: %(message)s",
                            "%H:%M:%S")
    for h in logging.getLogger().handlers:
        h.setFormatter(fmt)


def _run(args: argparse.Namespace) -> int:
    from agents.launcher import cmd_run

    return cmd_run(run_config(args))


def _broker(args: argparse.Namespace) -> int:
    from agents.broker import cmd_broker

    config = broker_config(args)
    _timestamps()
    return cmd_broker(config)


def _robot(args: argparse.Namespace) -> int:
    from agents.robot import cmd_robot

    config = robot_config(args)
    _timestamps()
    return cmd_robot(config)


def _router(args: argparse.Namespace) -> int:
    """A session in router mode routes between peers and clients: all a multi-host team needs."""
    import logging

    import zenoh

    from agents.runtime import terminate_on_sigterm
    from transport.config import make_config
    from transport.links import ConnectWatch, open_error

    try:
        settings = transport_config(args).settings(default_listen=["tcp/0.0.0.0:7447"])
    except ValueError as exc:
        print(f"mrplan router: {exc}", file=sys.stderr)
        return Exit.INPUT
    settings.mode = "router"
    _timestamps()
    terminate_on_sigterm()
    try:
        session = zenoh.open(make_config(settings))
    except Exception as exc:  # a --listen address in use: exit 2, the endpoint named
        in_use = open_error(exc, settings.listen)
        if in_use is None:
            raise
        raise in_use from None
    watch = ConnectWatch(session, settings.connect)
    logging.getLogger("mrplan.router").info("READY router zid %s listen %s connect %s",
                                             session.zid(), settings.listen, settings.connect)
    t_end = None if args.seconds is None else time.monotonic() + args.seconds
    try:
        while t_end is None or time.monotonic() < t_end:
            time.sleep(0.2)
    finally:
        watch.stop()
        session.close()
    return Exit.OK


def _viewer_link(args: argparse.Namespace, command: str) -> tuple[Any, Any] | None:
    """(the mission's keys, the session settings) of a command that only asks the broker
    (``result``, ``status``); None (the problem printed) on bad input."""
    from transport.config import DEFAULT_BROKER_ENDPOINT
    from transport.keys import Keys

    try:
        return Keys(args.mission_id), transport_config(args, mode=args.mode).settings(
            default_connect=[DEFAULT_BROKER_ENDPOINT])
    except ValueError as exc:
        print(f"mrplan {command}: {exc}", file=sys.stderr)
        return None


def _result(args: argparse.Namespace) -> int:
    from .output import write_json

    link = _viewer_link(args, "result")
    if link is None:
        return Exit.INPUT
    keys, settings = link
    from transport.node import Node

    from .trusted import Untrusted, read_answer, viewer_identity

    identity = viewer_identity(args.team)  # a bad team file: exit 2, not "nobody answers"
    t_end = time.monotonic() + (args.wait or 0.0)
    while True:
        try:
            # a client by default: no listener, no gossip, just a link to the broker or router
            node = Node(settings, "result-cli", args.mission_id, identity=identity)
            break
        except Exception as exc:  # zenoh.ZError: nothing listens at the endpoint yet
            if time.monotonic() >= t_end:
                print(f"mrplan result: nobody answers at {', '.join(settings.connect)} "
                      f"({str(exc).split(' at ')[0]}); is a broker for {args.mission_id!r} "
                      "running, with --serve?", file=sys.stderr)
                return Exit.NOBODY
            time.sleep(0.2)
    with node:
        key = keys.status if args.status else keys.result
        # a fresh session may not have heard the broker's declarations yet: ask a few times
        t_first = time.monotonic() + max(args.timeout, 0.5)
        obj: Any = None
        while True:
            try:
                obj, who = read_answer(node, key, key.rsplit("/", 1)[-1], args.timeout)
            except Untrusted as exc:
                print(f"mrplan result: {exc}", file=sys.stderr)
                return Exit.NOBODY
            now = time.monotonic()
            final = isinstance(obj, dict) and "schedules" in obj
            if obj is not None and (final or args.status or args.wait is None or now >= t_end):
                break
            if obj is None and now >= max(t_first, t_end):
                print(f"mrplan result: nobody answers {key} (connect: "
                      f"{', '.join(settings.connect)}); is a broker for {args.mission_id!r} "
                      "running, with --serve?", file=sys.stderr)
                return Exit.NOBODY
            time.sleep(0.1)
        print(f"mrplan result: answered by {who}", file=sys.stderr)
        write_json(obj, args.out)
        return _result_status(obj, args)


def _status(args: argparse.Namespace) -> int:
    """``mrplan status ID``: the status object, and the execution's Gantt in words."""
    import json

    from transport.node import Node

    from .trusted import Untrusted, read_answer, viewer_identity

    link = _viewer_link(args, "status")
    if link is None:
        return Exit.INPUT
    keys, settings = link
    identity = viewer_identity(args.team)  # a bad team file: exit 2, not "nobody answers"
    try:
        node = Node(settings, "status-cli", args.mission_id, identity=identity)
    except Exception as exc:  # zenoh.ZError: nothing listens there
        print(f"mrplan status: nobody answers at {', '.join(settings.connect)} "
              f"({str(exc).split(' at ')[0]})", file=sys.stderr)
        return Exit.NOBODY
    with node:
        t_end = time.monotonic() + args.timeout
        obj: Any = None
        while obj is None and time.monotonic() < t_end:
            try:
                obj, _who = read_answer(node, keys.status, "status", args.timeout)
            except Untrusted as exc:
                print(f"mrplan status: {exc}", file=sys.stderr)
                return Exit.NOBODY
            if obj is None:
                time.sleep(0.1)
    from agents.statusdoc import StatusDoc

    doc = StatusDoc.of(obj) if isinstance(obj, dict) else None
    if doc is None:
        print(f"mrplan status: nobody answers {keys.status}", file=sys.stderr)
        return Exit.NOBODY
    print(json.dumps(obj, indent=1) if args.json else "\n".join(status_lines(doc)))
    return Exit.OK


def _amend(args: argparse.Namespace) -> int:
    """``mrplan amend ID --add FILE | --cancel TASK``: sent (again) until the broker's status
    says what it made of it."""
    import json
    import secrets

    from mission.errors import Issue, MissionError
    from mission.io import read_mission_data
    from transport.config import DEFAULT_BROKER_ENDPOINT
    from transport.messages import AmendMsg
    from transport.node import Node

    if args.add is None and args.cancel is None:
        raise MissionError([Issue("mrplan amend", "give --add FILE or --cancel TASK")])
    add = read_mission_data(args.add) if args.add else None
    if add is not None and not isinstance(add, dict):
        raise MissionError([Issue(args.add, "an addition is a mapping with tree and actions")])
    config = transport_config(args, mode=args.mode)
    settings = config.settings(default_connect=[DEFAULT_BROKER_ENDPOINT])
    identity = config.identity("launcher")  # an operator signs with the team's launcher key
    node = Node(settings, "launcher" if identity else "operator", args.mission_id,
                identity=identity)
    request = secrets.token_hex(4)
    with node:
        t_end = time.monotonic() + args.wait
        while time.monotonic() < t_end:
            st = _status_of(node)
            for a in ((st.execution if st is not None else None) or {}).get("amendments", []):
                if isinstance(a, dict) and a.get("request") == request:
                    print(json.dumps(a, indent=1))
                    return Exit.OK if a.get("ok") else Exit.INPUT
            if st is not None:
                if node.signed is not None and st.run is not None:
                    node.signed.run = st.run
                node.publish(node.keys.amend, AmendMsg(
                    sender=node.me, mission_id=args.mission_id, seq=node.next_seq(),
                    request=request, add=add, cancel=args.cancel), block=True)
            time.sleep(0.3)
    print(f"mrplan amend: the broker of {args.mission_id} did not take the amendment within "
          f"{args.wait:g} s (is it executing?)", file=sys.stderr)
    return Exit.NOBODY


def _status_of(node: Any) -> StatusDoc | None:
    import json

    from agents.statusdoc import StatusDoc

    for _, payload in node.get_raw(node.keys.status, "status", timeout=1.0):
        try:
            obj = json.loads(payload)
        except ValueError:
            continue
        doc = StatusDoc.of(obj)
        if doc is not None:
            return doc
    return None


def status_lines(st: StatusDoc) -> list[str]:
    """The status in words: the phase, and per robot done / running / waiting."""
    lines = [f"{st.mission_id}: {st.status} (plan revision {st.revision})"]
    ex = st.execution
    if isinstance(ex, dict) and isinstance(ex.get("robots"), dict):
        lines[0] += f", mission time {ex.get('mission_t_s')} s"
        for rid, c in ex["robots"].items():
            if isinstance(c, dict):
                run = c.get("current")
                lines.append(f"  {rid}: {c.get('done')} done, "
                             f"{'running ' + str(run) if run else 'idle'}, "
                             f"{c.get('waiting')} waiting")
    else:
        for rid, state in st.robots.items():
            lines.append(f"  {rid}: {state}")
    return lines


def _result_status(obj: Any, args: argparse.Namespace) -> int:
    """0 with the final plan (or, with --status, once the broker is done); else 3."""
    if isinstance(obj, dict) and "schedules" in obj:
        return Exit.OK
    from agents.statusdoc import StatusDoc

    doc = StatusDoc.of(obj)
    status = doc.status.value if doc is not None and doc.status is not None else None
    if args.status and status == Phase.DONE:
        return Exit.OK
    why = f"no plan within {args.wait:g} s" if args.wait is not None else "the plan is not final"
    print(f"mrplan result: {why} (status {status!r})", file=sys.stderr)
    return Exit.NO_PLAN
