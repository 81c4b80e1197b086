"""An operator's amendment while the plan is carried out (``mrplan amend``, ``--execute``):
tasks added or a task cancelled, on ``amend``.

The broker applies it to its mission (``mission.amend``), compiles the result (a bad addition
is refused with every problem named, in the status's ``execution.amendments``) and, when it
compiles, makes it the mission: the next revision (``agents.broker.repair``, cause
``amend``) plans the new tasks with what is left. A task with an action running cannot be
cancelled; its done actions are reported dropped. Each request is taken once (its id).
"""

from __future__ import annotations

import logging
from typing import Any

from mission.amend import add_tasks, cancel_task
from mission.errors import Issue, MissionError
from mission.execution import RUNNING, precedence
from mission.problem import compile_mission
from transport.messages import AmendMsg

from .state import BrokerState
from .supervision import Supervision

log = logging.getLogger("mrplan.broker")

#: requests remembered (and answered in the status)
MAX_AMENDMENTS = 100


def take_amendments(b: BrokerState, sup: Supervision) -> str | None:
    """Every amendment that came (several may come between two looks: each is applied in
    turn to the mission as the ones before it left it, a refused one changes nothing);
    the cause of the one revision that plans them, when one was taken, else None."""
    if b.session.amend_box is None:
        return None
    taken: list[str] = []
    for m in b.session.amend_box.drain():
        if any(a["request"] == m.request for a in sup.history.amendments) \
                or len(sup.history.amendments) >= MAX_AMENDMENTS:
            continue
        record: dict[str, Any] = {"request": m.request, "from": m.sender}
        if m.out_of_service is not None:
            _take_out(b, sup, m, record)
            continue
        try:
            problem, added, cancelled = _amended(b, sup, m)
        except MissionError as err:
            record.update(ok=False, error=str(err))
            log.warning("amendment %s refused: %s", m.request, err)
            with b.lock:
                sup.history.amendments.append(record)
            continue
        record.update(ok=True, added=added, cancelled=cancelled)
        with b.lock:
            b.base = problem
            sup.state.preds = precedence(problem)
            sup.history.amendments.append(record)
        log.warning("amendment %s: %d actions added, %d cancelled", m.request, len(added),
                    len(cancelled))
        taken.append(m.request)
    return f"amend {', '.join(taken)}" if taken else None


def _take_out(b: BrokerState, sup: Supervision, m: AmendMsg, record: dict[str, Any]) -> None:
    """An operator takes a robot out of service (the console): lost for the execution, and
    the revision for a lost robot follows (``repair_cause``: cause ``lost R``)."""
    from .supervision import out_of_service

    robot = m.out_of_service
    if robot not in b.robots or robot in sup.out_of_service:
        why = "not a robot of the mission" if robot not in b.robots else "already out of service"
        record.update(ok=False, out_of_service=robot, error=f"{robot}: {why}")
        log.warning("amendment %s refused: %s: %s", m.request, robot, why)
    else:
        record.update(ok=True, out_of_service=robot, added=[], cancelled=[])
        out_of_service(b, sup, robot, why=f"taken out by an operator ({m.request})")
    with b.lock:
        sup.history.amendments.append(record)


def _amended(b: BrokerState, sup: Supervision, m: AmendMsg) -> tuple[Any, list[str], list[str]]:
    """The amended mission compiled, the actions added and those cancelled."""
    if m.add is None and not m.cancel:
        raise MissionError([Issue(f"amend {m.request}", "nothing to add or cancel")])
    data = b.base.mission.model_dump(mode="json", exclude_none=True)
    before = {a["id"] for a in data.get("actions", [])}
    cancelled: list[str] = []
    if m.add is not None:
        data = add_tasks(data, m.add, f"amend {m.request}: add")
    if m.cancel:
        data, cancelled = cancel_task(data, m.cancel, f"amend {m.request}: cancel")
        running = [a for a in cancelled if a in sup.state.actions
                   and sup.state.actions[a].status == RUNNING]
        if running:
            raise MissionError([Issue(f"amend {m.request}: cancel",
                                      f"{a} is running: it cannot be cancelled")
                                for a in running])
    problem = compile_mission(data, f"{b.base.source} (amended)", b.criteria)
    if problem.robot_ids != b.base.robot_ids:
        raise MissionError([Issue(f"amend {m.request}", "an amendment cannot change the robots")])
    added = sorted(a for a in problem.action_ids if a not in before)
    return problem, added, cancelled
