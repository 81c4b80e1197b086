"""``mrplan controller ROBOT_ID``: the reference controller of the driver protocol
(``agents.controller``, docs/robots.md)."""

from __future__ import annotations

import argparse
from typing import Any

from .args import fraction, non_negative_int, positive_float, transport_args, transport_config


def add_controller_command(sub: Any) -> None:
    p = sub.add_parser("controller", help="a robot's reference controller (--driver zenoh)",
                       description="A separate process that speaks the driver protocol "
                       "(docs/robots.md) for one robot: it drives in a straight line at the "
                       "robot's speed, works for the expected duration with seeded noise, "
                       "publishes its pose at 5 Hz and a heartbeat.")
    p.add_argument("robot_id", help="the robot it drives (ugv-1)")
    p.add_argument("--mission-id", required=True, help="the mission (greenhouse-4)")
    p.add_argument("--noise", type=fraction, default=0.0, metavar="F",
                   help="each action's duration drawn uniformly within +-F of the expected")
    p.add_argument("--seed", type=non_negative_int, default=1, help="the noise's seed")
    p.add_argument("--faults", default=None, metavar="SPEC",
                   help="fail:ROBOT:ACTION, refuse:ROBOT:ACTION, late:ROBOT:ACTION+S, "
                   "slow:ROBOT*F, kill:ROBOT@mT (dies), stop:ROBOT@mT1-mT2 (stops answering); "
                   "items for other robots are ignored")
    p.add_argument("--state-hz", type=positive_float, default=5.0, metavar="HZ",
                   help="how often it says its state (pose)")
    p.add_argument("--heartbeat-hz", type=positive_float, default=4.0, metavar="HZ",
                   help="how often it says it is alive")
    p.add_argument("--ros2", action="store_true",
                   help="speak the protocol as ROS 2 messages (CDR) on the keys "
                   "zenoh-bridge-ros2dds gives the driver node's topics (--driver ros2)")
    p.add_argument("--idle-exit", type=positive_float, default=None, metavar="S",
                   help="leave after S seconds without a command (default: until interrupted)")
    transport_args(p, listen_help="listen here (default tcp/127.0.0.1:0)",
                   connect_help="the robot's, broker's or a router's endpoint (default "
                   "tcp/127.0.0.1:7447)")
    p.set_defaults(func=_controller)


def _controller(args: argparse.Namespace) -> int:
    from agents.config import ControllerConfig
    from agents.controller import cmd_controller, controller_faults

    config = ControllerConfig(args.robot_id, args.mission_id, transport_config(args),
                              noise=args.noise, seed=args.seed, faults=args.faults,
                              state_hz=args.state_hz, heartbeat_hz=args.heartbeat_hz,
                              idle_exit=args.idle_exit, ros2=args.ros2)
    controller_faults(config.faults, config.robot_id)  # a bad spec: exit 2, named
    from .commands import _timestamps

    _timestamps()
    return cmd_controller(config)
