"""``mrplan broker MISSION``: stage 1, the mission's publication, the end of planning, consensus.

Phases (the ``status`` of the status object served on ``result`` and ``status``):

``waiting``    until every robot of the mission holds its liveliness token (``--wait-timeout``:
               then it ends naming who is missing). Tokens of robots that are not in the
               mission are logged and ignored; other missions' robots live under other keys.
               It also asks the robots' ``state`` queryables: robots that already plan this
               mission mean that a broker died and this one takes over (below).
``planning``   stage 1 ran; the mission, mu, k, seed and the root alternatives are published
               (and served on ``mission`` for late joiners). The broker re-evaluates every
               elite it hears, tracks the coalition best and ends planning at the time limit
               (counted from when every robot has started its search, as the one-process
               coalition starts its clock after initialisation), after ``--stall`` seconds
               without a better coalition best, or when every live agent has used its
               iteration budget.
``consensus``  "stop" is published; each live robot answers with its archive; the archives are
               merged and the plan picked exactly as the one-process coalition does
               (``agents.search.coalition._result``: a 100-plan archive fed in robot order, then
               ``pick`` by the criteria); the proposal is published and every live robot
               acknowledges its own schedule (``--ack-timeout``: then the broker goes on with
               those that did and records who did not).
``done``       the plan is served on ``result`` (JSON), written to ``--out`` with pictures,
               and sent to the robots (``plan``), which keep it.
``failed``     no plan (robots missing, all lost, no feasible plan); ``error`` says why.

Faults (docs/distributed.md, "Faults"):

* **Rosters.** The robots taking part are the *roster*; a change is a new *revision* of the
  mission: a robot whose liveliness token goes (killed, frozen, cut off) is dropped, one
  whose token comes back (woken up, restarted, joining late) is taken back in. The broker
  compiles the mission for the new roster (``agents.roster.roster_problem``), runs stage 1
  on it again (another decomposition where the survivors cannot do the old one) and
  publishes it with ``revision`` + 1; every robot of the roster rebuilds its agent for it.
  The search goes on at least ``--replan-time`` seconds after the robots resumed; a change
  during consensus sends everyone back to planning. Messages of another revision are
  dropped (``stale``). When the survivors cannot complete the mission the broker waits
  ``--wait-timeout`` seconds for a robot to come back, then fails (exit 4).
* **After consensus** (``--serve``): a robot of the plan that is lost makes the broker plan
  what is left on its own (``mission.replan``: kept, lost and abandoned actions) with the
  survivors, at plan time ``--replan-at`` (default: seconds since consensus), and serve the
  merged plan with ``revision`` + 1.
* **A restarted broker** (same mission id, same endpoints) reads the robots' ``state``: a
  plan the robots hold is served again as it was; a search in progress goes on with the
  robots' roster, revision, elites and archives, and the time already searched counts.
* **Link faults** apply to the broker's receive path too; everything the broker needs is
  repeated until answered (mission, stop, proposal), acknowledgements must agree twice

Where each part lives:

``state``      the phase (:class:`Phase`) and the broker's state in small typed parts
``receive``    every message the broker takes in (tokens, progress, elites, archives, acks,
               fault reports, robots' states): the one place to check what comes in
``publish``    every message it sends (mission, control, plan; the proposal in ``consensus``)
``status``     the status object and the queryables' answers
``waiting``    the session, waiting for the team, stage 1 and the mission's publication
``rosters``    roster changes and the mission's revisions
``restore``    a restarted broker taking over from the robots
``planning``   when planning ends
``consensus``  stop, archives, merge, proposal, acknowledgements
``serving``    the plan served and written; replanning after a loss
``stats``      the plan's statistics, faults included
``output``     writing the plan (and its pictures, ``mission.plots``)
``main``       :class:`Broker`: the phases in order, and :func:`cmd_broker`
"""

from __future__ import annotations

from .main import Broker, cmd_broker
from .output import tidy_merged
from .state import BrokerFailure, Phase

__all__ = ["Broker", "BrokerFailure", "Phase", "cmd_broker", "tidy_merged"]
