"""``mrplan run --driver zenoh`` (or ``ros2``): one ``mrplan controller`` (``--ros2``) per
robot beside its robot process (docs/robots.md).

Each controller is a child of the launcher like the robots (its own session and log,
``<robot>.controller.log``), signs with its own key of the run's team (``<robot>.controller``:
made with the run's keys, or beside a ``--team`` file, or from a ``--keys`` directory), takes
``--noise`` (seeded by ``--seed``) and the ``--controller-faults`` items of its robot. It is
not niced: its heartbeat must keep to the lease on a crowded machine.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from transport.identity import controller_id

from .config import ControllerConfig, RunConfig, TransportConfig

if TYPE_CHECKING:
    from .launcher import Launcher


def key_members(robots: list[str], d: Path) -> tuple[str, ...]:
    """The members whose keys a ``--team`` file's directory ``d`` holds: the broker, the
    robots, the launcher, and the controllers whose keys lie there."""
    return ("broker", *robots, "launcher",
            *(controller_id(r) for r in robots if (d / f"{controller_id(r)}.key").is_file()))


def driver_fields(c: RunConfig) -> dict[str, Any]:
    """A robot's configuration's fields for the run's driver."""
    return {"driver": c.driver, "driver_lease": c.driver_lease}


def controller_config(run: Launcher, rid: str) -> ControllerConfig:
    c = run.config
    me = controller_id(rid)
    signing = run._signing(me) if me in run.key_files or run.team_file is None else \
        {"team": None, "key": None}
    transport = TransportConfig(("tcp/127.0.0.1:0" if run.proto == "tcp" else
                                 "tls/127.0.0.1:0",), tuple(run.broker_eps + run.extra_connect),
                                run._zenoh_config(me), **signing)
    return ControllerConfig(rid, run.mid, transport, noise=c.noise, seed=c.planning.seed,
                            faults=c.controller_faults, ros2=c.driver == "ros2")


def controller_children(run: Launcher, env: dict[str, str], child: Any) -> dict[str, Any]:
    """One controller per robot with ``--driver zenoh`` or ``ros2`` (none otherwise): name -> its
    ``child(name, command, log file, env)`` (the launcher's ``Child``, started; not niced:
    its heartbeat must keep to the lease)."""
    out: dict[str, Any] = {}
    if run.config.driver not in ("zenoh", "ros2"):
        return out
    for rid in run.robots:
        name = controller_id(rid)
        cmd = [sys.executable, "-m", "mrplan", *controller_config(run, rid).to_argv()]
        out[name] = child(name, cmd, run.logs / f"{name}.log", env)
    return out
