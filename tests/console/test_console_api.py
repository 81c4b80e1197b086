"""The console's HTTP API without a network: every route on a model fed the messages a run
sends (the greenhouse's mission, a plan of it, its robots' events), each bad input a 4xx
naming the problem, and the OpenAPI schema valid.

The model is the real one and the routes are the real app (FastAPI's test client speaks
HTTP to it in-process); the sender is the real one, not started, so that a request taken is
queued and nothing goes out (sending is the browser tests' business)."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("fastapi")

from fastapi.testclient import TestClient  # noqa: E402

from mrplan.console.api import MAX_BODY, create_app  # noqa: E402
from mrplan.console.control import Sender  # noqa: E402
from mrplan.console.model import ConsoleModel  # noqa: E402

DATA = Path(__file__).resolve().parents[1] / "data"
TOKEN = "s3cret-token"


def _fed() -> ConsoleModel:
    """A model with greenhouse 4's mission, its plan in force (started 200 mission seconds
    ago at speed-up 1), the first action of each robot reported started and ugv-1's
    finished."""
    from scenarios import resolve

    data, source = resolve("greenhouse", 4)
    m = ConsoleModel("greenhouse-4")
    m.on_mission(data, "d1", 0, source)
    plan = json.loads((DATA / "greenhouse4_plan.json").read_text())
    plan.update(revision=0, started_at=time.time() - 200.0, execution={"speedup": 1.0})
    assert m.on_plan(plan, 0) is None
    first = {r: es[0] for r, es in plan["schedules"].items() if es}
    for r, e in first.items():
        m.on_event(r, "started", e["action"], e["start_s"], 0)
    r, e = next(iter(first.items()))
    m.on_event(r, "finished", e["action"], e["finish_s"], 0)
    m.on_liveliness("ugv-1", True)
    m.on_progress("ugv-1", {"phase": "executing", "best_makespan": 800.0, "best_cost": 300.0,
                            "iterations": 10, "elapsed_s": 10.0, "search_s": 9.0})
    return m


@pytest.fixture(scope="module")
def model() -> ConsoleModel:
    return _fed()


@pytest.fixture(scope="module")
def client(model: ConsoleModel) -> TestClient:
    return TestClient(create_app(model, Sender(model, node=None), TOKEN, "launcher"))


@pytest.fixture(scope="module")
def viewer(model: ConsoleModel) -> TestClient:
    return TestClient(create_app(model, None, None, "viewer"))


AUTH = {"Authorization": f"Bearer {TOKEN}"}


def _problem(r: Any, status: int, *words: str) -> None:
    """A refusal with ``status`` whose error names every one of ``words``."""
    assert r.status_code == status, r.text
    body = r.json()
    assert isinstance(body["problems"], list) and body["problems"]
    text = (body["error"] + " " + " ".join(body["problems"])).lower()
    for w in words:
        assert w.lower() in text, (w, body)


def test_read_routes(client: TestClient, model: ConsoleModel) -> None:
    assert "mrplan console" in client.get("/").text
    assert client.get("/static/console.js").status_code == 200
    s = client.get("/api/session").json()
    assert s == {"mission_id": "greenhouse-4", "identity": "launcher", "control": True,
                 "cursor": model.n}
    mission = client.get("/api/mission").json()
    assert mission["plan_revision"] == 0 and mission["actions"] == 79
    assert mission["places"] and all("occupancy" in p for p in mission["places"].values())
    plan = client.get("/api/plan").json()
    assert set(plan["schedules"]) == {"ugv-1", "mm-1", "arm-1"}
    g = client.get("/api/gantt").json()
    assert {r: len(es) for r, es in g["rows"].items()} == \
        {r: len(es) for r, es in plan["schedules"].items()}
    statuses = [a["status"] for es in g["rows"].values() for a in es]
    # arm-1's start waits: its predecessor (a delivery of ugv-1's) is not reported done
    assert statuses.count("done") == 1 and statuses.count("running") == 1
    assert [e["why"] for e in model.events] == [None, None, "waits", None]
    ex = client.get("/api/executed").json()
    assert ex["over"] is False and len(ex["actions"]) == 79
    rb = client.get("/api/robots").json()["robots"]
    assert [r["robot"] for r in rb] == ["ugv-1", "mm-1", "arm-1"]
    assert all(r["xy"] is not None and "route" in r for r in rb)
    ev = client.get("/api/events", params={"after": 1, "limit": 2}).json()
    assert ev["total"] == 4 and [e["n"] for e in ev["events"]] == [2, 3] and ev["cursor"] == 3
    ev = client.get("/api/events", params={"last": 3}).json()
    assert [e["n"] for e in ev["events"]] == [2, 3, 4] and ev["cursor"] == 4
    assert len(client.get("/api/events", params={"last": 50}).json()["events"]) == 4
    assert client.get("/api/revisions").json() == {"revisions": [], "plan_revision": 0}
    assert isinstance(client.get("/api/alerts").json()["alerts"], list)
    pl = client.get("/api/planning").json()
    assert pl["agents"]["ugv-1"][0]["makespan"] == 800.0 and pl["front"]


def test_waits_for(client: TestClient, model: ConsoleModel) -> None:
    """A waiting action names what it waits for: its robot's running action first."""
    plan = client.get("/api/plan").json()
    second = plan["schedules"]["mm-1"][1]["action"]
    got = client.get(f"/api/actions/{second}").json()
    assert got["status"] == "waiting"
    assert any(w["kind"] in ("robot", "predecessor") for w in got["waits_for"]), got
    _problem(client.get("/api/actions/nope"), 404, "nope")


def test_stream_sends_what_happened(model: ConsoleModel) -> None:
    """The live stream's first batch after a cursor holds the updates since."""
    app = create_app(model, None, None, "viewer")
    cursor = model.n
    model.alert("test", "an alert for the stream")
    with TestClient(app) as c, c.stream("GET", "/api/stream", params={"after": cursor}) as r:
        assert r.headers["content-type"].startswith("text/event-stream")
        for line in r.iter_lines():
            if line.startswith("data:"):
                batch = json.loads(line[5:])
                assert batch[0]["kind"] == "alert"
                assert batch[0]["data"]["text"] == "an alert for the stream"
                break


def test_bad_reads(client: TestClient) -> None:
    _problem(client.get("/api/events", params={"after": -1}), 422, "after")
    _problem(client.get("/api/events", params={"limit": 0}), 422, "limit")
    _problem(client.get("/api/events", params={"after": "x"}), 422, "after")
    _problem(client.get("/api/events", params={"last": 0}), 422, "last")
    _problem(client.get("/api/actions/a*b"), 422, "action")
    _problem(client.get("/api/nothing"), 404, "not found")
    _problem(client.get("/api/requests/zz"), 422, "request")
    _problem(client.get("/api/requests/abcd"), 404, "abcd")


def test_control_needs_the_token(client: TestClient) -> None:
    _problem(client.post("/api/cancel", json={"task": "plant(0.0.0)"}), 401, "token")
    _problem(client.post("/api/cancel", json={"task": "plant(0.0.0)"},
                         headers={"Authorization": "Bearer wrong"}), 403, "token")


def test_a_viewer_can_control_nothing(viewer: TestClient) -> None:
    assert viewer.get("/api/session").json()["control"] is False
    for path, body in (("/api/cancel", {"task": "plant(0.0.0)"}),
                       ("/api/out-of-service", {"robot": "ugv-1"}),
                       ("/api/amend", {"text": "tree: {action: x}\nactions: []"})):
        _problem(viewer.post(path, json=body, headers=AUTH), 403, "viewer")
    _problem(viewer.post("/api/alerts/1/ack", headers=AUTH), 403, "viewer")


def test_bad_control_input(client: TestClient, model: ConsoleModel) -> None:
    _problem(client.post("/api/cancel", json={}, headers=AUTH), 422, "task")
    _problem(client.post("/api/cancel", json={"task": "x", "more": 1}, headers=AUTH), 422,
             "more")
    _problem(client.post("/api/cancel", json={"task": "no-such"}, headers=AUTH), 422,
             "no-such")
    _problem(client.post("/api/cancel", json={"task": "a/b"}, headers=AUTH), 422, "task")
    _problem(client.post("/api/cancel", content=b"{not json", headers={
        **AUTH, "Content-Type": "application/json"}), 422, "json")
    _problem(client.post("/api/out-of-service", json={"robot": "ugv-9"}, headers=AUTH), 422,
             "ugv-9")
    _problem(client.post("/api/amend", json={}, headers=AUTH), 422, "exactly one")
    _problem(client.post("/api/amend", json={"text": "a: [b"}, headers=AUTH), 422, "yaml")
    _problem(client.post("/api/amend", json={"text": "[1, 2]"}, headers=AUTH), 422, "tree")
    big = {"text": "x" * (MAX_BODY + 10)}
    _problem(client.post("/api/amend", json=big, headers=AUTH), 413, "too large")
    _problem(client.post("/api/alerts/999999/ack", headers=AUTH), 404, "999999")
    _problem(client.post("/api/alerts/0/ack", headers=AUTH), 422, "alert_id")


def test_control_taken(client: TestClient, model: ConsoleModel) -> None:
    task = model.mission.data["tree"]["children"][0]["id"]  # type: ignore[union-attr]
    r = client.post("/api/cancel", json={"task": task}, headers=AUTH)
    assert r.status_code == 202 and r.json()["state"] == "sending"
    req = client.get(f"/api/requests/{r.json()['request']}").json()
    assert req["cancel"] == task and req["answer"] is None
    r = client.post("/api/out-of-service", json={"robot": "mm-1"}, headers=AUTH)
    assert r.status_code == 202
    r = client.post("/api/amend", json={"text": "tree: {action: extra}\nactions:\n"
                                        "  - {id: extra, at: ws, by: {ugv: {duration_s: 5}}}"},
                    headers=AUTH)
    assert r.status_code == 202, r.text
    a = model.alert("test", "to acknowledge")
    got = client.post(f"/api/alerts/{a.id}/ack", headers=AUTH).json()
    assert got["acked_by"] == "operator" and got["acked_at"] is not None


def test_openapi_schema_valid(client: TestClient) -> None:
    from openapi_spec_validator import validate

    schema = client.get("/openapi.json").json()
    validate(schema)
    paths = set(schema["paths"])
    assert {"/api/mission", "/api/plan", "/api/executed", "/api/robots", "/api/events",
            "/api/revisions", "/api/stream", "/api/amend", "/api/cancel",
            "/api/out-of-service", "/api/gantt", "/api/alerts", "/api/planning"} <= paths
