"""``mrplan robot ROBOT_ID``: one robot's process, a CBM agent gossiping over Zenoh.

1. Loads the schedule kernels, opens its session, declares its liveliness token
   ``mrplan/<mission_id>/robots/<robot_id>`` and its ``state/<robot_id>`` queryable (it
   prints ``READY`` in its log).
2. Waits for the mission from the broker: subscribes to ``mission`` and asks the broker's
   queryable for it, so it may start before or after the broker.
3. Compiles the mission itself, runs stage 1 with the broker's mu and k and checks that its
   root alternatives are the broker's (same mission digest, same action sets).
4. Runs its :class:`CBMAgent` (seed: the broker's seed spawned per robot index, as in the
   one-process coalition). Between cycles it drains its inboxes: peers' elites and weights
   (``agent.receive`` re-evaluates every genotype and imitates better weights) and the
   broker's control messages. When its best beats the coalition's, it publishes its elites
   and weights; it publishes progress at most ``PROGRESS_HZ`` times a second.
5. On "stop" it sends its archive and stats; on the proposal it checks the plan (a valid
   genotype of this mission, whose schedule for this robot is what it computes itself) and
   acknowledges it. On "done" it exits, or with ``--serve`` keeps its token and serves its
   own schedule on ``schedules/<robot_id>`` until interrupted.

Faults (docs/distributed.md, "Faults"):

* A new revision of the mission (a new roster: a robot lost, back or joining) makes it
  rebuild its agent for the new roster, seeded with its own elites repaired for it
  (``agents.roster``) plus greedy plans of the new stage 1 alternatives. A robot left out of
  the roster waits, ``benched``, for a roster that has it again. Messages of another
  revision are counted (``stale``) and dropped.
* The broker gone: it keeps searching (and its last consensus, if any) for ``--wait-timeout``
  seconds; a broker that comes back reads its ``state/<robot_id>`` (roster, elites, archive,
  last acknowledged proposal, the plan in force) and goes on from there.
* Every message it needs is asked for again when lost: the broker repeats the mission,
  "stop" and the proposal; it asks the broker's status when "done" may have been lost.

The loop measures where the time goes: ``search_s`` (run_cycle), ``receive_s``
(agent.receive: re-evaluating peers' elites), ``transport_s`` (encode, put, drain, decode)
and ``idle_s``, plus process and main-thread CPU, so that Zenoh's own threads show too.

Where each part lives: ``phase`` (:class:`RobotPhase`, failures), ``receive`` (every message
taken in: the one place to check what comes in), ``build`` (the agent for a revision),
``report`` (progress, elites, archive, stats and state sent out), ``main`` (:class:`Robot`:
the session and the loop, and :func:`cmd_robot`).
"""

from __future__ import annotations

from .main import Robot, cmd_robot
from .phase import RobotFailure, RobotPhase

__all__ = ["Robot", "RobotFailure", "RobotPhase", "cmd_robot"]
