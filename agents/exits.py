"""Every exit status of every ``mrplan`` command and process, in one table: the processes
return them, ``mrplan --help`` and the README's "Exit statuses" table say what they mean
(``mrplan.conventions.EXIT_STATUSES`` is made from :data:`MEANING`)."""

from __future__ import annotations

from enum import IntEnum


class Exit(IntEnum):
    """An exit status (an ``int``: ``sys.exit(Exit.RULES)`` exits 7)."""

    OK = 0
    ERROR = 1
    #: bad input: usage, a flag, the mission, the output path, the network settings
    INPUT = 2
    #: no feasible plan; ``result``: the plan is not final yet
    NO_PLAN = 3
    #: a process lost (the robots, the broker, the launcher)
    LOST = 4
    NOBODY = 5
    NOT_WRITTEN = 6
    #: with ``--execute``: the plan as executed breaks a rule of the mission in force
    RULES = 7
    INTERRUPTED = 130


MEANING: dict[Exit, str] = {
    Exit.OK: "done: the plan (or what was asked) is written",
    Exit.ERROR: "internal error (a bug: run with --debug for the traceback); run: the broker "
                "wrote no plan",
    Exit.INPUT: "bad input: usage, a flag's value (the flag is named), the mission (every "
                "problem listed), --out not writable, endpoints or Zenoh config, a --listen "
                "address in use",
    Exit.NO_PLAN: "no plan: none feasible (plan, replan, broker, run); result: the plan is not "
                  "final yet (the status object is printed; also when --wait ran out)",
    Exit.LOST: "a process lost: broker: the robots or the launcher gone; robot: the broker "
               "gone; run: the broker died again after its 3 restarts; run --serve: planning "
               "failed",
    Exit.NOBODY: "result: nobody answers for the mission at the endpoint (or, without --team, "
                 "several processes answer and nothing tells the broker's reply)",
    Exit.NOT_WRITTEN: "the plan is made but --out could not be written: it is printed on "
                      "standard output instead (plan, replan, export, schema, result)",
    Exit.RULES: "run, broker with --execute: the plan as executed breaks a rule of the mission "
                "in force (precedence, capacity, payload, an action done twice, a task left "
                "undone that the report does not name): the plan is written, its "
                "execution.rules lists each breach",
    Exit.INTERRUPTED: "interrupted: Ctrl-C, SIGTERM or SIGHUP, in every phase of every command",
}
