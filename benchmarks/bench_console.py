"""The operator's console at scale (issue 25 item 4): the 1,000-plant, 32-robot mission's
page drawn, and the console kept live at 50 events/s, with its CPU.

``python -m benchmarks.bench_console [--quick] [--seconds S] [--rate R]`` (the ``console``
section of ``make bench``). What runs, honestly: the real ``mrplan console`` process, and
a headless Chromium (Debian's) on its page. What does not: no broker and no 32 robot
processes; this process plays them on the real key space, signed with a team of its own
(``write_signing_keys``): the broker's mission, status, result and execution queryables
(the execution record is the real model's answer, as large as the broker's: 3,500 actions),
its plan on ``plan``, the 32 robots' liveliness tokens and their signed events on
``events/<robot>``, each robot's own key and chain. The events are the plan's own
(``started`` at each action's planned start, ``finished`` at its finish) on a mission clock
whose speed-up gives the asked rate, so every one makes sense to the console's execution
model (none refused). The plan is the greedy first plan of
``generate_greenhouse(1000, 250, {ugv: 16, mobile_manipulator: 10,
stationary_manipulator: 6}, seed=1)``.

Figures: the time from the page's navigation to every bar of the Gantt drawn (and the
page's own figure, ``performance.now()``), the console process's CPU share of one core over
the live window (``/proc/<pid>/stat``, Zenoh's threads and the HTTP server included) while
the page is open on the stream, the events per second the feeder sent, and how far behind
the page was at the end of the window (done bars against the actions reported done) and how
long it took to catch up.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path
from typing import Any

from agents.launcher import free_port

from .common import Context, Section, Target, benchmark

ROOT = Path(__file__).resolve().parents[1]
MID = "gh1000"
CHROMIUM = "/usr/bin/chromium"
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
        "--disable-component-update", "--disable-sync", "--no-first-run"]
RENDER_S = 2.0
MAX_CORE = 0.10
TICK = os.sysconf("SC_CLK_TCK")


def cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICK


def mission_and_plan() -> tuple[dict[str, Any], dict[str, Any]]:
    """The 1,000-plant mission and its greedy first plan (as JSON)."""
    from agents.search import MaxIterations, solve
    from mission.problem import compile_mission
    from scenarios.greenhouse import generate_greenhouse

    data = generate_greenhouse(1000, 250, {"ugv": 16, "mobile_manipulator": 10,
                                           "stationary_manipulator": 6}, seed=1)
    problem = compile_mission(data, MID)
    plan = solve(problem, "greedy", stop=MaxIterations(1), seed=1).plan()
    plan["mission_id"] = MID
    return data, plan


class Feeder:
    """The broker and the 32 robots of the run, played on the key space (see the module's
    docstring)."""

    def __init__(self, tmp: Path, data: dict[str, Any], plan: dict[str, Any], port: int,
                 speedup: float) -> None:
        from mission.execution import Execution, precedence
        from mission.plan import Plan
        from mission.problem import compile_mission
        from transport.config import SessionSettings
        from transport.envelope import SignedCodec, new_run_id
        from transport.identity import load_identity
        from transport.messages import MissionMsg, PlanMsg, mission_digest
        from transport.node import MSGPACK, Node, json_bytes
        from transport.teamkeys import write_signing_keys

        self.robots = list(plan["schedules"])
        self.keys = write_signing_keys(tmp, self.robots, MID)
        run = new_run_id()
        broker = load_identity(self.keys["team"], self.keys["broker"], "broker")
        self.node = Node(SessionSettings(listen=[f"tcp/127.0.0.1:{port}"], connect=[]),
                         "broker", MID, identity=broker, run=run)
        self.codecs = {r: SignedCodec(load_identity(self.keys["team"], self.keys[r], r), MID,
                                      run) for r in self.robots}
        self.pubs = {r: self.node.session.declare_publisher(self.node.keys.events(r),
                                                            encoding=MSGPACK)
                     for r in self.robots}
        self.speedup = speedup
        self.t0 = time.time() + 5.0
        plan.update(revision=0, started_at=self.t0, execution={"speedup": speedup})
        self.plan = plan
        problem = compile_mission(data, MID)
        self.exe = Execution(Plan.model_validate(plan), precedence(problem))
        keys = self.node.keys
        mission = MissionMsg(sender="broker", mission_id=MID, mission=data, source=MID,
                             digest=mission_digest(data, None), robots=self.robots, seed=1,
                             mu=10, k=5, alternatives=[])
        self.mission_bytes = self.node.encode(mission)
        self.plan_msg = PlanMsg(sender="broker", mission_id=MID, plan_revision=0, plan=plan)
        self.node.queryable(keys.mission, lambda: self.mission_bytes)
        self.node.queryable(keys.status, lambda: json_bytes(self.status()), kind="status")
        self.node.queryable(keys.result, lambda: json.dumps(self.plan).encode(), kind="result")
        self.node.queryable(keys.execution, lambda: json.dumps(self.execution()).encode(),
                            kind="execution")
        self.node.token(keys.broker)
        for r in self.robots:
            self.node.token(keys.robot(r))
        self.run = run
        self.events = sorted(
            [(e["start_s"], r, "started", e["action"]) for r, es in plan["schedules"].items()
             for e in es] +
            [(e["finish_s"], r, "finished", e["action"]) for r, es in plan["schedules"].items()
             for e in es])
        self.sent = 0
        self.done = 0

    def status(self) -> dict[str, Any]:
        return {"status": "executing", "mission_id": MID, "run": self.run, "revision": 0,
                "execution": {"revision": 0, "speedup": self.speedup, "t0": self.t0,
                              "amendments": [], "refused_from": {}, "out_of_service": {}}}

    def execution(self) -> dict[str, Any]:
        return {"revision": 0, "actions": {a: s.as_dict() for a, s in self.exe.actions.items()}}

    def mission_t(self) -> float:  # the console's mission clock
        return (time.time() - self.t0) * self.speedup

    def send_plan(self) -> None:
        self.node.publish(self.node.keys.plan, self.plan_msg, block=True)

    def send_due(self, since: float, rate: float, first: int) -> int:
        """The plan's events in their order, ``rate`` a second from ``since`` (wall), each
        signed by its robot. The console's clock (the plan's ``started_at``, at a speed-up
        above the pace's) is ahead of the events' times: every one is in its past."""
        from transport.messages import EventMsg

        due, n = first + int((time.time() - since) * rate), 0
        while self.sent < min(due, len(self.events)):
            t, r, ev, a = self.events[self.sent]
            codec, key = self.codecs[r], self.node.keys.events(r)
            msg = EventMsg(sender=r, mission_id=MID, seq=codec.next_seq(), event=ev, action=a,
                           mission_t=t, plan_revision=0)
            self.pubs[r].put(codec.encode_on(msg, key), attachment=r.encode())
            self.exe.apply(r, ev, a, t)
            self.done += ev == "finished"
            self.sent += 1
            n += 1
        return n

    def close(self) -> None:
        for p in self.pubs.values():
            p.undeclare()
        self.node.close()


def _get(url: str) -> Any:
    with urllib.request.urlopen(url, timeout=10) as r:
        return json.loads(r.read())


def _wait(fn: Any, timeout: float, what: str) -> Any:
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        try:
            got = fn()
        except OSError:
            got = None
        if got:
            return got
        time.sleep(0.1)
    raise RuntimeError(f"timed out waiting for {what}")


def measure(seconds: float, rate: float) -> dict[str, Any]:
    """One console on the fed mission: render time, CPU share at ``rate`` events/s."""
    data, plan = mission_and_plan()
    n_actions = sum(len(es) for es in plan["schedules"].values())
    # the console's clock runs 4 times faster than the events' pace needs on average
    speedup = 4 * rate * plan["makespan_s"] / (2 * n_actions)
    with tempfile.TemporaryDirectory(prefix="bench-console-") as tmp:
        port, http = free_port(), free_port()
        feeder = Feeder(Path(tmp), data, plan, port, speedup)
        con = subprocess.Popen(
            [sys.executable, "-m", "mrplan", "console", MID, "--connect",
             f"tcp/127.0.0.1:{port}", "--team", str(feeder.keys["team"]), "--port", str(http)],
            cwd=ROOT, stdout=subprocess.DEVNULL, stderr=open(Path(tmp) / "console.log", "w"),
            start_new_session=True)
        url = f"http://127.0.0.1:{http}/"
        try:
            return _measure(feeder, con, url, n_actions, seconds, rate)
        finally:
            con.terminate()
            try:
                con.wait(timeout=30)
            except subprocess.TimeoutExpired:
                con.kill()
                con.wait()
            feeder.close()


def _measure(feeder: Feeder, con: subprocess.Popen[bytes], url: str, n_actions: int,
             seconds: float, rate: float) -> dict[str, Any]:
    from playwright.sync_api import sync_playwright

    def has_plan() -> bool:
        feeder.send_plan()
        return _get(url + "api/mission")["plan_revision"] == 0

    _wait(has_plan, 120, "the console to take the plan")
    out: dict[str, Any] = {"actions": n_actions, "robots": len(feeder.robots),
                           "speedup": round(feeder.speedup, 2)}
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        page = b.new_page(viewport={"width": 1400, "height": 1000})
        t0 = time.perf_counter()
        page.goto(url, timeout=120_000)
        page.wait_for_function(f"document.querySelectorAll('#gantt rect[data-action]')"
                               f".length === {n_actions}", timeout=60_000, polling=20)
        out["render_s"] = round(time.perf_counter() - t0, 3)
        out["render_page_s"] = round(page.evaluate(
            "(window.mrconsole.drawnAt - performance.getEntriesByType('navigation')[0]"
            ".startTime) / 1000"), 3)
        while feeder.mission_t() < 0:  # the mission clock starts 5 s after the feeder
            time.sleep(0.05)
        c0, w0, s0 = cpu_s(con.pid), time.perf_counter(), feeder.sent
        since = time.time()
        while time.perf_counter() - w0 < seconds:
            feeder.send_due(since, rate, s0)
            time.sleep(0.02)
        c1, w1 = cpu_s(con.pid), time.perf_counter()
        out["events_per_s"] = round((feeder.sent - s0) / (w1 - w0), 1)
        out["console_cpu_share"] = round((c1 - c0) / (w1 - w0), 4)
        out["events"] = feeder.sent - s0
        done_js = "document.querySelectorAll('#gantt rect[data-status=\"done\"]').length"
        out["behind_at_end"] = feeder.done - page.evaluate(done_js)
        t_catch = time.perf_counter()
        try:
            page.wait_for_function(f"{done_js} >= {feeder.done}", timeout=20_000, polling=50)
            out["catch_up_s"] = round(time.perf_counter() - t_catch, 3)
        except Exception:  # reported as never caught up, with what the console holds
            out["catch_up_s"] = None
        ex = _get(url + "api/executed")
        out["refused"] = ex["refused"]
        out["console_done"] = sum(1 for a in ex["actions"].values() if a["status"] == "done")
        out["feeder_done"] = feeder.done
        ev = _get(url + "api/events?after=0&limit=1")
        out["console_events"] = ev["total"]
        out["page_done"] = page.evaluate(done_js)
        b.close()
    return out


@benchmark("console")
def bench_console(ctx: Context) -> Section:
    """The console at 1,000 plants / 32 robots: render time, CPU at 50 events/s."""
    seconds = 15.0 if ctx.quick else 40.0
    load = " ".join(f"{x:.2f}" for x in os.getloadavg())
    r = measure(seconds, 50.0)
    cols = ["actions", "robots", "render (s)", "render, page's clock (s)", "events/s",
            "console CPU (% of a core)", "page behind at the end (actions)", "caught up in (s)"]
    row = [r["actions"], r["robots"], r["render_s"], r["render_page_s"], r["events_per_s"],
           round(100 * r["console_cpu_share"], 1), r["behind_at_end"], r["catch_up_s"]]
    return Section(
        title="Operator's console at scale",
        text=("The real `mrplan console` process and headless Chromium on its page; the "
              "broker and the 32 robots played by the bench process on the key space "
              "(signed: each robot's own key), with the plan's own events at a mission-clock "
              f"speed-up of {r['speedup']:g} ({seconds:g} s window; benchmarks/bench_console.py "
              f"says what is and is not real). Load average at the start: {load}."),
        columns=cols, rows=[row],
        targets=[
            Target(f"the page draws every bar in under {RENDER_S:g} s", f"{r['render_s']} s",
                   r["render_s"] < RENDER_S),
            Target(f"under {100 * MAX_CORE:.0f} % of a core in the console at 50 events/s",
                   f"{100 * r['console_cpu_share']:.1f} % at {r['events_per_s']} events/s",
                   r["console_cpu_share"] < MAX_CORE and r["events_per_s"] >= 45),
            Target("the console holds every action done that was reported (none refused "
                   "but repeats of what the broker's record had settled)",
                   f"{r['console_done']} of {r['feeder_done']}; refused {r['refused'] or 0}",
                   r["console_done"] == r["feeder_done"]
                   and set(r["refused"]) <= {"already done"}),
        ],
        data={"result": r, "load": load},
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=40.0)
    ap.add_argument("--rate", type=float, default=50.0)
    a = ap.parse_args(argv)
    print(" ".join(f"{x:.2f}" for x in os.getloadavg()), file=sys.stderr)
    print(json.dumps(measure(a.seconds, a.rate), indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
