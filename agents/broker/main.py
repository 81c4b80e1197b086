"""The broker's run: its phases in order, and what ends it.

``waiting`` -> ``planning`` -> ``consensus`` -> ``done`` (-> ``executing`` -> ``done`` with
``--execute``; -> ``replanning`` -> ``done`` ... with ``--serve``), or ``failed``; a restarted
broker may go from ``waiting`` straight to ``planning``, ``done`` or ``executing``
(``restore``). Each phase lives in its module; ``transitions`` strings them together (its
table of (phase, outcome) -> the next step), and this module runs it and takes a failure.
The phase changes only through ``BrokerState.phase_change`` (docs/architecture.md).
"""

from __future__ import annotations

import logging
import sys

from agents.exits import Exit
from mission.problem import Problem
from transport.faults import parse_faults

from ..config import BrokerConfig
from ..runtime import terminate_on_sigterm
from .serving import serve_forever
from .state import BrokerFailure, BrokerState, Phase
from .transitions import run_phases

log = logging.getLogger("mrplan.broker")


class Broker:
    """``mrplan broker``: one mission's broker (see ``agents.broker`` for the phases)."""

    def __init__(self, config: BrokerConfig, problem: Problem) -> None:
        self.state = BrokerState(config, problem)

    def run(self) -> int:
        b = self.state
        terminate_on_sigterm()
        try:
            return run_phases(b)
        except BrokerFailure as exc:
            with b.phase_change(Phase.FAILED, str(exc)):
                b.error = str(exc)
            print(f"mrplan broker: {exc}", file=sys.stderr)
            if b.planning.serve and b.session.node is not None and exc.code != Exit.INPUT:
                try:
                    serve_forever(b)
                except KeyboardInterrupt:
                    pass
            return exc.code
        finally:
            b.session.close()


def cmd_broker(config: BrokerConfig) -> int:
    problem = config.source.load()  # MissionError -> message, exit 2 (cli.main)
    parse_faults(config.planning.faults, problem.robot_ids)
    return Broker(config, problem).run()
