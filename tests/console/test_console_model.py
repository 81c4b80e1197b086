"""The console's model and views without a network or a browser (no FastAPI needed): what a
waiting action waits for, where the map puts a robot, what is late, the revisions' causes
and diffs, the alerts (lost, back, refused by reason, a task that cannot be done, a repair
that found nothing) and their acknowledgement, a robot's CPU share, and a page opened late
getting the whole history. Each on the real execution model, fed the messages a run sends.
"""

from __future__ import annotations

import copy
import json
import math
import time
from pathlib import Path
from typing import Any

from mrplan.console import views
from mrplan.console.model import ConsoleModel

DATA = Path(__file__).resolve().parents[1] / "data"


def _model(ago_s: float, setup: int = 4) -> tuple[ConsoleModel, dict[str, Any], dict[str, Any]]:
    """Greenhouse ``setup``'s mission and a plan of it in force since ``ago_s`` mission
    seconds (speed-up 1): greenhouse 4's stored plan, or setup 2's greedy first plan."""
    from scenarios import resolve

    data, source = resolve("greenhouse", setup)
    m = ConsoleModel(f"greenhouse-{setup}")
    m.on_mission(data, "d1", 0, source)
    if setup == 4:
        plan = json.loads((DATA / "greenhouse4_plan.json").read_text())
    else:
        from agents.search import MaxIterations, solve
        from mission.problem import compile_mission

        plan = solve(compile_mission(data, source), "greedy", stop=MaxIterations(1),
                     seed=1).plan()
    plan.update(revision=0, started_at=time.time() - ago_s, execution={"speedup": 1.0})
    assert m.on_plan(plan, 0) is None
    return m, data, plan


def _done(m: ConsoleModel, robot: str, entries: list[dict[str, Any]]) -> None:
    for e in entries:
        assert m.on_event(robot, "started", e["action"], e["start_s"], 0) is None
        assert m.on_event(robot, "finished", e["action"], e["finish_s"], 0) is None


def test_what_a_waiting_action_waits_for() -> None:
    """ugv-1's four first deliveries done fill the workstation (capacity 4): its next
    delivery waits for room there and for ugv-1's own earlier work; a pick-up waits for
    its predecessor on arm-1; a robot's first action waits for its travel."""
    m, _, plan = _model(1000.0)
    ugv = plan["schedules"]["ugv-1"]
    _done(m, "ugv-1", ugv[:4])
    assert views.mission_view(m)["places"]["ws"] | {"xy": None} == \
        {"xy": None, "capacity": 4, "occupancy": 4}
    by = {e["action"]: views.waits_for(m, e["action"]) for e in ugv[4:7]}
    assert by["i_B(5.0.0)"]["waits_for"] == [
        {"kind": "predecessor", "action": "B_ready(5.0.0)", "robot": "arm-1",
         "status": "waiting", "text": "B_ready(5.0.0) on arm-1 (waiting)"}]
    kinds = {w["kind"]: w for w in by["o_C(6.0.1)"]["waits_for"]}
    assert kinds["room"]["place"] == "ws" and "capacity 4" in kinds["room"]["text"]
    assert kinds["robot"]["action"] == "i_B(5.0.0)"
    first_mm = plan["schedules"]["mm-1"][0]["action"]
    assert [w["kind"] for w in views.waits_for(m, first_mm)["waits_for"]] == ["travel"]
    done = views.waits_for(m, ugv[0]["action"])
    assert done is not None and done["status"] == "done" and done["waits_for"] == []
    assert views.waits_for(m, "no-such") is None


def test_the_map_interpolates_a_robot_along_its_travel_and_its_action() -> None:
    """8.8 mission seconds in, nothing reported: ugv-1 is half way along its 17.6-s travel
    from its start to its first action's place; once that action (a delivery from a slot to
    the workstation) has run half its time, half way along it; its route ahead starts at
    its next places."""
    m, data, plan = _model(8.8)
    locs = data["locations"]
    xy = {k: (v["xy"] if isinstance(v, dict) else v) for k, v in locs.items()}
    first = plan["schedules"]["ugv-1"][0]
    assert first["action"] == "o_B(3.1.0)" and math.isclose(first["travel_s"], 17.61, abs_tol=0.01)
    a, b = xy["ugv_start"], xy["slot_3.1.0"]
    r = next(r for r in views.robots(m)["robots"] if r["robot"] == "ugv-1")
    f = 8.8 / first["travel_s"]
    want = [a[0] + (b[0] - a[0]) * f, a[1] + (b[1] - a[1]) * f]
    assert math.dist(r["xy"], want) < 0.05 * math.dist(a, b), (r["xy"], want)
    assert r["state"] == "travelling to o_B(3.1.0)"
    assert r["route"][:2] == [list(b), list(xy["ws"])]
    # 40 s in, the delivery started half its duration ago: half way from the slot to ws
    m, _, _ = _model(40.0)
    dur = first["finish_s"] - first["start_s"]
    assert m.on_event("ugv-1", "started", first["action"], 40.0 - dur / 2, 0) is None
    r = next(r for r in views.robots(m)["robots"] if r["robot"] == "ugv-1")
    mid = [(b[0] + xy["ws"][0]) / 2, (b[1] + xy["ws"][1]) / 2]
    assert math.dist(r["xy"], mid) < 0.05 * math.dist(b, xy["ws"]), (r["xy"], mid)
    assert r["state"] == "doing o_B(3.1.0)" and r["current"] == "o_B(3.1.0)"


def test_the_map_has_the_robots_at_their_starts_while_planning() -> None:
    from scenarios import resolve

    data, source = resolve("greenhouse", 4)
    m = ConsoleModel("greenhouse-4")
    m.on_mission(data, "d1", 0, source)
    rb = {r["robot"]: r for r in views.robots(m)["robots"]}
    ws = data["locations"]["ugv_start"]
    assert rb["ugv-1"]["xy"] == (ws["xy"] if isinstance(ws, dict) else ws)
    assert rb["ugv-1"]["route"] == [] and rb["ugv-1"]["state"] == "at its start (ugv_start)"


def test_late_actions_and_robots() -> None:
    """8.8 mission seconds in: mm-1's first action (planned at 1.2 s, not started) is 7.6 s
    late, on the Gantt and in the team; ugv-1's (planned at 17.6 s) is not."""
    m, _, plan = _model(8.8)
    rows = views.gantt(m)["rows"]
    mm_first = rows["mm-1"][0]
    assert mm_first["status"] == "waiting" and 7.0 < mm_first["late_s"] < 9.0
    assert rows["ugv-1"][0]["late_s"] == 0.0
    team = {r["robot"]: r for r in views.robots(m)["robots"]}
    assert 7.0 < team["mm-1"]["late_s"] < 9.0 and team["ugv-1"]["late_s"] == 0.0
    assert team["mm-1"]["done"] == 0 and team["mm-1"]["total"] == len(plan["schedules"]["mm-1"])


def test_an_event_the_model_refuses_is_shown_refused_never_done() -> None:
    m, _, plan = _model(1000.0)
    a = plan["schedules"]["ugv-1"][0]
    why = m.on_event("mm-1", "started", a["action"], a["start_s"], 0)  # not its action
    assert why is not None and m.exe is not None
    assert m.exe.actions[a["action"]].status == "waiting"
    assert m.events[-1]["why"] == why


def test_a_revision_has_its_cause_time_and_diff() -> None:
    """Setup 2 (two mobile manipulators): mm-2 lost; the broker's hold names the cause;
    the revision moves mm-2's last action to mm-1, drops one and says a task cannot be
    done: the revision record and the alerts carry the cause, the time, what moved to
    whom, what was removed, the task."""
    m, _, plan = _model(100.0, setup=2)
    m.on_liveliness("mm-2", True)
    m.on_liveliness("mm-2", False)
    m.on_exec("hold", "lost mm-2", 0)
    m.on_exec("hold", "repairing; 2 robots alive", 0)  # a follow-up names no new cause
    new = copy.deepcopy(plan)
    moved = new["schedules"]["mm-2"].pop()
    end = max(e["finish_s"] for e in new["schedules"]["mm-1"])
    span = moved["finish_s"] - moved["start_s"]
    new["schedules"]["mm-1"].append({**moved, "start_s": end + 1, "finish_s": end + 1 + span})
    gone = new["schedules"]["mm-2"].pop(0)
    new["revision"] = 1
    new["replan"] = {"at_s": 100.0, "alive": ["mm-1"], "abandoned": [gone["action"]],
                     "impossible": [{"task": "plant(0.0.0)", "why": "no robot left can"}]}
    assert m.on_plan(new, 1) is None
    rev = m.revisions[-1]
    assert rev["revision"] == 1 and rev["cause"] == "lost mm-2" and rev["mission_t"] >= 100
    assert rev["moved"] == [{"action": moved["action"], "from": "mm-2", "to": "mm-1"}]
    assert rev["removed"] == [{"action": gone["action"], "from": "mm-2"}]
    assert rev["abandoned"] == [gone["action"]]
    kinds = [(a.kind, a.cause) for a in m.alerts]
    assert kinds == [("lost", "lost mm-2"), ("hold", "lost mm-2"), ("revision", "lost mm-2"),
                     ("impossible", "lost mm-2")]
    assert "plant(0.0.0) cannot be done: no robot left can" in m.alerts[-1].text
    assert m.alerts[2].revision == 1 and "1 moved, 0 added, 1 removed" in m.alerts[2].text
    # the broker's record says who planned it: the revision and its alert say so
    m.on_execution({"revision_records": [
        {"revision": 1, "cause": "lost mm-2", "at_s": 100.0,
         "planned_by": {"by": "team", "chosen": "mm-1", "asked": ["mm-1"]}},
        {"revision": 2, "cause": "delay", "error": "the robots alive cannot ..."}],
        "actions": {}})
    assert rev["planned_by"] == "the team (mm-1's plan, of mm-1)"
    assert m.alerts[2].text.endswith("; planned by the team (mm-1's plan, of mm-1)")
    assert len(m.revisions) == 1
    g = views.gantt(m)
    assert g["revision"] == 1 and [r["cause"] for r in g["revisions"]] == ["lost mm-2"]
    assert moved["action"] in [a["action"] for a in g["rows"]["mm-1"]]
    # the robot back, and a repair that found nothing
    m.on_liveliness("mm-2", True)
    m.on_exec("hold", "back mm-2", 1)
    m.on_exec("go", "no revision", 1)
    assert [a.kind for a in m.alerts[-3:]] == ["back", "hold", "repair"]
    assert m.alerts[-1].severity == "error" and "back mm-2" in m.alerts[-1].text
    # an older plan is not taken
    assert m.on_plan(plan, 0) == "not newer"


def test_refusals_by_reason_out_of_service_and_amendments_alert_once() -> None:
    m, _, _ = _model(10.0)
    st = {"status": "executing", "execution": {
        # "already done" is an honest robot's repeat around a revision: counted, no alert
        "refused_from": {"mm-1": {"too soon": 2, "already done": 5}},
        "out_of_service": {"ugv-1": {"why": "operator"}},
        "amendments": [{"request": "ab12", "ok": True, "added": ["x"], "cancelled": []},
                       {"request": "cd34", "ok": False, "error": "no task t"}]}}
    m.on_status(st)
    m.on_status(st)  # the same counts again: no new alert
    got = [(a.kind, a.text) for a in m.alerts]
    assert got == [
        ("refused", "the broker refused 2 event(s) of mm-1: too soon"),
        ("out_of_service", "robot ugv-1 is out of service (operator)"),
        ("amend", "amendment ab12 taken: 1 actions added, 0 cancelled"),
        ("amend", "amendment cd34 refused: no task t")], got
    st["execution"]["refused_from"]["mm-1"]["too soon"] = 3
    m.on_status(st)
    assert m.alerts[-1].text == "the broker refused 1 event(s) of mm-1: too soon"


def test_alerts_are_acknowledged_once_and_the_stream_says_so() -> None:
    m, _, _ = _model(10.0)
    a = m.alert("test", "to acknowledge", "error")
    cursor = m.n
    assert m.ack_alert(a.id, "operator") is a and a.acked_by == "operator"
    first = a.acked_at
    m.ack_alert(a.id, "someone else")
    assert a.acked_by == "operator" and a.acked_at == first
    got, _, lost = m.updates_after(cursor)
    assert not lost and [(u["kind"], u["data"]["acked_by"]) for u in got] == \
        [("alert", "operator")]
    assert m.ack_alert(99, "operator") is None and m.ack_alert(0, "operator") is None


def test_a_robots_cpu_share_from_its_progress() -> None:
    """Progress messages carry the process's CPU seconds: the share is their rise over the
    console's clock (a restarted process starts again; none said: unknown)."""
    m = ConsoleModel("m")
    t = time.time()
    base = {"phase": "searching", "best_makespan": 1.0, "best_cost": 1.0}
    for i, cpu in enumerate([10.0, 10.5, 11.0, 11.5]):
        m.on_progress("r", {**base, "cpu_s": cpu})
        m.latest["r"]["wall"] = t + i  # as if heard a second apart
        m.cpu_marks["r"][-1] = (t + i, cpu)
    assert m.cpu_share("r") == 0.5
    m.on_progress("r", {**base, "cpu_s": 0.2})  # a new process under the same id
    assert m.cpu_share("r") is None
    m.on_progress("s", {**base})
    assert m.cpu_share("s") is None


def test_a_late_joiner_gets_the_whole_history() -> None:
    """Everything said before a page opened is in the model's lists and in the updates
    from cursor 0: events, alerts, revisions, planning points."""
    m, _, plan = _model(1000.0, setup=2)
    m.on_progress("mm-1", {"phase": "searching", "best_makespan": 900.0, "best_cost": 10.0})
    m.on_progress("mm-1", {"phase": "searching", "best_makespan": 800.0, "best_cost": 12.0})
    m.on_proposal(1, 800.0, 12.0)
    _done(m, "mm-1", plan["schedules"]["mm-1"][:2])
    m.on_liveliness("mm-2", True)
    m.on_liveliness("mm-2", False)
    got, cursor, lost = m.updates_after(0)
    assert not lost and cursor == m.n
    kinds = [u["kind"] for u in got]
    assert kinds.count("event") == 4 and kinds.count("alert") == 1
    assert kinds.count("point") == 3 and "consensus" in kinds and "plan" in kinds
    pl = views.planning(m)
    assert [(p["makespan"], p["cost"]) for p in pl["front"]] == [(800.0, 12.0), (900.0, 10.0)]
    assert [h["makespan"] for h in pl["agents"]["mm-1"]] == [900.0, 800.0]


def test_a_console_started_after_a_revision_gets_it_from_the_broker() -> None:
    """A console that first hears revision 1 (it was not running at revision 0's end) has
    the revision's cause, time and planner from the broker's execution record."""
    from scenarios import resolve

    _m, _, plan = _model(100.0, setup=2)
    data, source = resolve("greenhouse", 2)
    m = ConsoleModel("greenhouse-2")
    m.on_mission(data, "d1", 0, source)
    assert m.on_plan({**plan, "revision": 1}, 1) is None and m.revisions == []
    m.on_execution({"revision_records": [
        {"revision": 1, "cause": "lost mm-2", "at_s": 40.0, "in_force_s": 42.5,
         "makespan_s": 900.0, "planned_by": {"by": "broker", "why": "the team did not answer"}}],
        "actions": {}})
    [rev] = m.revisions
    assert (rev["revision"], rev["cause"], rev["mission_t"], rev["heard_from"]) == \
        (1, "lost mm-2", 42.5, "the broker's record")
    assert rev["planned_by"] == "the broker (the team did not answer)"
    [a] = m.alerts
    assert a.kind == "revision" and a.revision == 1 and "planned by the broker" in a.text
    assert views.gantt(m)["revisions"] == [{"revision": 1, "mission_t": 42.5,
                                            "cause": "lost mm-2"}]


def test_the_map_takes_a_robots_pose_from_its_driver_while_it_is_fresh() -> None:
    """A pose from ugv-1's controller puts it there on the map (with its heading), over
    the events' interpolation; a pose gone stale gives the interpolation back; a pose of a
    robot not in the mission, or not finite, is not taken."""
    m, _, _ = _model(8.8)
    before = next(r for r in views.robots(m)["robots"] if r["robot"] == "ugv-1")
    assert before["pose_from"] == "events"
    m.on_pose("ugv-1", [1.25, -0.5, 0.75], "moving")
    m.on_pose("ugv-9", [0.0, 0.0, 0.0], "idle")
    m.on_pose("mm-1", [float("nan"), 0.0, 0.0], "idle")
    rb = {r["robot"]: r for r in views.robots(m)["robots"]}
    assert (rb["ugv-1"]["xy"], rb["ugv-1"]["heading"], rb["ugv-1"]["pose_from"],
            rb["ugv-1"]["driver_status"]) == ([1.25, -0.5], 0.75, "driver", "moving")
    assert rb["mm-1"]["pose_from"] == "events" and "ugv-9" not in m.poses
    m.poses["ugv-1"]["wall"] -= views.POSE_FRESH_S + 0.1
    again = next(r for r in views.robots(m)["robots"] if r["robot"] == "ugv-1")
    assert again["pose_from"] == "events" and math.dist(again["xy"], before["xy"]) < 0.5
