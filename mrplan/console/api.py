"""The console's HTTP API (FastAPI): JSON routes, a live stream, the operator's controls,
the OpenAPI schema at ``/openapi.json`` and the page at ``/``.

Nothing is trusted because it came over HTTP: every body is a pydantic model that forbids
unknown fields, ids are checked as key-space chunks and against the mission, a body over
``MAX_BODY`` bytes is refused before it is read whole (413), and every refusal is a 4xx
whose JSON names the problem (``{"error": ..., "problems": [...]}``). Control needs the
console's token (``Authorization: Bearer TOKEN``) and a console that holds a key allowed to
control the mission; a viewer's console has no control route that does anything but 403.
"""

from __future__ import annotations

import asyncio
import json
import secrets
from importlib import resources
from pathlib import Path
from typing import Annotated, Any

from fastapi import FastAPI, Header, Query, Request
from fastapi import Path as PathParam
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse, JSONResponse, StreamingResponse
from fastapi.staticfiles import StaticFiles
from pydantic import BaseModel, ConfigDict, Field
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from . import views
from .control import Sender
from .model import ConsoleModel

#: the largest body a POST may have (an amendment's fragment: the broker's own limit is
#: the amend message's 256 KiB)
MAX_BODY = 256 * 1024
#: live streams open at once, and how often each looks for updates (seconds)
MAX_STREAMS = 32
STREAM_TICK_S = 0.25
KEEPALIVE_S = 10.0
#: an id as the key space takes it (no / * $ ? # or white space, not starting with @)
ID_PATTERN = r"^[^/*$?#@\s][^/*$?#\s]{0,199}$"
Id = Annotated[str, Field(pattern=ID_PATTERN, description="an id of the mission")]

#: the control routes' credential (module level: FastAPI reads the annotations by name)
Auth = Annotated[str | None, Header(description="Bearer TOKEN: the console's token")]

STATIC = Path(str(resources.files("mrplan.console") / "static"))


class Problem(Exception):
    """A request refused: its HTTP status and what is wrong."""

    def __init__(self, status: int, error: str, problems: list[str] | None = None) -> None:
        super().__init__(error)
        self.status, self.error, self.problems = status, error, problems or [error]


class _Body(BaseModel):
    model_config = ConfigDict(extra="forbid")


class AmendBody(_Body):
    """Tasks to add: a mission fragment as an object (``add``) or as the text of a JSON or
    YAML file (``text``), exactly one of them."""

    add: dict[str, Any] | None = Field(None, description="tree, actions, precedence, locations")
    text: str | None = Field(None, max_length=MAX_BODY, description="the fragment file's text")


class CancelBody(_Body):
    task: Id = Field(description="a task id of the mission's tree")


class OutOfServiceBody(_Body):
    robot: Id = Field(description="a robot of the mission")


class Accepted(BaseModel):
    request: str
    state: str


class LimitBody:
    """ASGI middleware: a request body over ``limit`` bytes is refused (413) as soon as it
    is known to be, from its Content-Length or while it is read."""

    def __init__(self, app: ASGIApp, limit: int) -> None:
        self.app, self.limit = app, limit

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        length = dict(scope.get("headers") or []).get(b"content-length")
        if length is not None and (not length.isdigit() or int(length) > self.limit):
            await _send_json(send, 413, {"error": f"the body is over {self.limit} bytes",
                                         "problems": ["body: too large"]})
            return
        seen = 0

        async def counted() -> Message:
            nonlocal seen
            msg = await receive()
            seen += len(msg.get("body", b""))
            if seen > self.limit:
                raise Problem(413, f"the body is over {self.limit} bytes")
            return msg

        await self.app(scope, counted, send)


async def _send_json(send: Send, status: int, obj: Any) -> None:
    body = json.dumps(obj).encode()
    await send({"type": "http.response.start", "status": status,
                "headers": [(b"content-type", b"application/json"),
                            (b"content-length", str(len(body)).encode())]})
    await send({"type": "http.response.body", "body": body})


def _problems(exc: RequestValidationError) -> list[str]:
    return [f"{'.'.join(str(p) for p in e['loc'])}: {e['msg']}" for e in exc.errors()[:50]]


def create_app(model: ConsoleModel, sender: Sender | None, token: str | None,
               identity: str) -> FastAPI:
    """The API over ``model``; ``sender``: None for a viewer (no control); ``token``: what
    a control request must carry (None: control is off)."""
    app = FastAPI(title="mrplan console", version="1",
                  description="The live mission of one mrplan broker: plan in force, "
                  "execution, robots, revisions, alerts; the operator's controls.",
                  docs_url=None, redoc_url=None)
    app.state.streams = 0
    app.add_middleware(LimitBody, limit=MAX_BODY)
    _errors(app)
    _read_routes(app, model, sender is not None and token is not None, identity)
    _stream_route(app, model)
    _control_routes(app, model, sender, token)
    app.mount("/static", StaticFiles(directory=STATIC), name="static")

    @app.get("/favicon.ico", include_in_schema=False, status_code=204)
    def favicon() -> None:
        return None

    @app.get("/", include_in_schema=False)
    def page() -> FileResponse:
        return FileResponse(STATIC / "index.html", headers={"Cache-Control": "no-store"})

    return app


def _errors(app: FastAPI) -> None:
    @app.exception_handler(Problem)
    async def problem(_r: Request, exc: Problem) -> JSONResponse:
        return JSONResponse({"error": exc.error, "problems": exc.problems}, exc.status)

    @app.exception_handler(RequestValidationError)
    async def invalid(_r: Request, exc: RequestValidationError) -> JSONResponse:
        found = _problems(exc)
        return JSONResponse({"error": "bad request: " + "; ".join(found), "problems": found},
                            422)

    @app.exception_handler(StarletteHTTPException)
    async def http(_r: Request, exc: StarletteHTTPException) -> JSONResponse:
        return JSONResponse({"error": str(exc.detail), "problems": [str(exc.detail)]},
                            exc.status_code)


def _read_routes(app: FastAPI, m: ConsoleModel, control: bool, identity: str) -> None:
    @app.get("/api/session", summary="who this console is and whether it can control")
    def session() -> dict[str, Any]:
        with m.lock:
            return {"mission_id": m.mission_id, "identity": identity, "control": control,
                    "cursor": m.n}

    @app.get("/api/mission", summary="the mission: places (capacity, occupancy), robots, clock")
    def mission() -> dict[str, Any]:
        return views.mission_view(m)

    @app.get("/api/plan", summary="the plan in force (the contract's plan JSON)")
    def plan() -> dict[str, Any]:
        with m.lock:
            if m.plan_json is None:
                raise Problem(404, "no plan in force yet (the mission is still planned)")
            return m.plan_json

    @app.get("/api/gantt", summary="per robot, the plan in force against what was executed")
    def gantt() -> dict[str, Any]:
        return views.gantt(m)

    @app.get("/api/executed", summary="the execution so far, and the final report once over")
    def executed() -> dict[str, Any]:
        with m.lock:
            acts = {a: s.as_dict() for a, s in m.exe.actions.items()} if m.exe else {}
            return {"over": m.report is not None, "report": m.report, "actions": acts,
                    "refused": dict(m.exe.refused) if m.exe else {}}

    @app.get("/api/actions/{action}", summary="one action: its state and what it waits for")
    def action(action: Annotated[str, PathParam(pattern=ID_PATTERN)]) -> dict[str, Any]:
        found = views.waits_for(m, action)
        if found is None:
            raise Problem(404, f"no action {action!r} in the plan in force")
        return found

    @app.get("/api/robots", summary="every robot: where it is, its route ahead, its state")
    def robots() -> dict[str, Any]:
        return views.robots(m)

    @app.get("/api/events", summary="the events heard, after a cursor (or the last N)")
    def events(after: Annotated[int, Query(ge=0, le=10**9)] = 0,
               limit: Annotated[int, Query(ge=1, le=5000)] = 1000,
               last: Annotated[int | None, Query(ge=1, le=5000)] = None) -> dict[str, Any]:
        with m.lock:
            if last is not None:
                after, limit = max(len(m.events) - last, 0), last
            got = m.events[after:after + limit]
            return {"events": got, "cursor": after + len(got), "total": len(m.events)}

    @app.get("/api/revisions", summary="every revision: cause, time, what moved to whom")
    def revisions() -> dict[str, Any]:
        with m.lock:
            return {"revisions": list(m.revisions), "plan_revision": m.plan_revision}

    @app.get("/api/alerts", summary="every alert, acknowledged or not")
    def alerts() -> dict[str, Any]:
        with m.lock:
            return {"alerts": [a.as_dict() for a in m.alerts]}

    @app.get("/api/planning", summary="each agent's best over time, the front, the consensus")
    def planning() -> dict[str, Any]:
        return views.planning(m)


def _stream_route(app: FastAPI, m: ConsoleModel) -> None:
    @app.get("/api/stream", summary="server-sent events: every update after a cursor",
             response_class=StreamingResponse)
    async def stream(after: Annotated[int, Query(ge=0, le=10**12)] = 0,
                     last_event_id: Annotated[str | None, Header()] = None
                     ) -> StreamingResponse:
        if app.state.streams >= MAX_STREAMS:
            raise Problem(503, f"{MAX_STREAMS} live streams are open already")
        cursor = int(last_event_id) if last_event_id and last_event_id.isdigit() else after

        async def gen() -> Any:
            nonlocal cursor
            app.state.streams += 1
            quiet = 0.0
            try:
                while True:
                    got, cursor, lost = m.updates_after(cursor)
                    if lost:
                        yield f"id: {cursor}\nevent: resync\ndata: {{}}\n\n"
                    if got:
                        quiet = 0.0
                        yield f"id: {cursor}\nevent: batch\ndata: {json.dumps(got)}\n\n"
                    elif quiet >= KEEPALIVE_S:
                        quiet = 0.0
                        yield ": keep-alive\n\n"
                    await asyncio.sleep(STREAM_TICK_S)
                    quiet += STREAM_TICK_S
            except asyncio.CancelledError:  # the client left, or the console ends
                return
            finally:
                app.state.streams -= 1

        return StreamingResponse(gen(), media_type="text/event-stream",
                                 headers={"Cache-Control": "no-store"})


def _control_routes(app: FastAPI, m: ConsoleModel, sender: Sender | None,
                    token: str | None) -> None:
    def allowed(authorization: str | None) -> Sender:
        if sender is None or token is None:
            raise Problem(403, "this console holds no key allowed to control the mission "
                          "(a viewer's): nothing can be sent from it")
        if not authorization:
            raise Problem(401, "control needs the console's token "
                          "(Authorization: Bearer TOKEN)")
        given = authorization.removeprefix("Bearer ").strip()
        if not secrets.compare_digest(given.encode(), token.encode()):
            raise Problem(403, "the token is not this console's")
        return sender

    def submit(s: Sender, **what: Any) -> dict[str, Any]:
        try:
            r = s.submit(**what)
        except ValueError as exc:
            raise Problem(429, str(exc)) from None
        return {"request": r.request, "state": "sending"}

    @app.post("/api/amend", status_code=202, response_model=Accepted,
              summary="add tasks (a mission fragment) to the mission being carried out")
    def amend(body: AmendBody, authorization: Auth = None) -> dict[str, Any]:
        s = allowed(authorization)
        return submit(s, add=_fragment(body))

    @app.post("/api/cancel", status_code=202, response_model=Accepted,
              summary="cancel a task of the mission being carried out")
    def cancel(body: CancelBody, authorization: Auth = None) -> dict[str, Any]:
        s = allowed(authorization)
        _known_task(m, body.task)
        return submit(s, cancel=body.task)

    @app.post("/api/out-of-service", status_code=202, response_model=Accepted,
              summary="take a robot out of service (its work goes to the others)")
    def out_of_service(body: OutOfServiceBody, authorization: Auth = None) -> dict[str, Any]:
        s = allowed(authorization)
        with m.lock:
            ids = list(m.mission.problem.robot_ids) if m.mission is not None else []
        if body.robot not in ids:
            raise Problem(422, f"robot: {body.robot!r} is not a robot of the mission",
                          [f"body.robot: {body.robot!r} is not one of {', '.join(ids)}"])
        return submit(s, out_of_service=body.robot)

    @app.get("/api/requests/{request}", summary="what the broker made of a request")
    def request(request: Annotated[str, PathParam(pattern=r"^[0-9a-f]{1,32}$")]
                ) -> dict[str, Any]:
        r = sender.requests.get(request) if sender is not None else None
        if r is None:
            raise Problem(404, f"no request {request!r} was sent from this console")
        return r.as_dict()

    @app.post("/api/alerts/{alert_id}/ack", summary="acknowledge an alert")
    def ack(alert_id: Annotated[int, PathParam(ge=1, le=10**9)],
            authorization: Auth = None) -> dict[str, Any]:
        allowed(authorization)
        a = m.ack_alert(alert_id, "operator")
        if a is None:
            raise Problem(404, f"no alert {alert_id}")
        return a.as_dict()


def _fragment(body: AmendBody) -> dict[str, Any]:
    """The fragment of an amendment: an object, or a JSON/YAML text that parses to one."""
    if (body.add is None) == (body.text is None):
        raise Problem(422, "give exactly one of add (an object) and text (a file's text)",
                      ["body: give exactly one of add and text"])
    if body.add is not None:
        data: Any = body.add
    else:
        import yaml

        try:
            data = yaml.safe_load(body.text or "")
        except yaml.YAMLError as exc:
            raise Problem(422, f"text: not JSON or YAML ({str(exc).splitlines()[0]})",
                          [f"body.text: {exc}"]) from None
    if not isinstance(data, dict) or "tree" not in data or "actions" not in data:
        raise Problem(422, "the fragment is a mapping with tree and actions",
                      ["body: a fragment needs tree and actions"])
    return data


def _known_task(m: ConsoleModel, task: str) -> None:
    with m.lock:
        if m.mission is None:
            raise Problem(409, "no mission yet")
        found: list[str] = []

        def walk(node: Any) -> None:
            if isinstance(node, dict):
                found.append(str(node.get("id", node.get("action"))))
                for c in node.get("children") or []:
                    walk(c)

        walk(m.mission.data.get("tree"))
    if task not in found:
        raise Problem(422, f"task: {task!r} is not a task of the mission's tree",
                      [f"body.task: no task {task!r} in the mission"])
