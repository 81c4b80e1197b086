"""The console in a real browser: headless Chromium (Debian's) driven by Playwright, against
one ``mrplan run --execute --console`` shared by every test of the module.

The run: greenhouse setup 4 planned for 3 s, executed at speed-up 30 by robots that drive
a controller each (``--driver zenoh``: their poses come from it), signed with the keys
of ``mrplan keys init`` (``--team``), and the console the run starts (the launcher's key:
controls). Beside it a second console holds the viewer's key
only. The tests go in the order the run does: the page loads, the Gantt has every robot's
actions, the planning panel each agent's best, the front and the consensus round, the map
every robot, an event turns a bar from waiting to done without a reload, an amendment sent
from the page is planned, a robot killed (SIGKILL) once that revision is in force shows an
alert (acknowledged from the page) and then the revision for it, the viewer can send
nothing, a console started only then gets the whole history, and the run ends with the
amendment done. ``MRPLAN_SCREENSHOTS=DIR`` also saves the page at each stage
(docs/console.md's pictures; the run then plans for 15 s so that the page is seen
planning)."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import urllib.request
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("fastapi")
pw = pytest.importorskip("playwright.sync_api")

from procutil import ROOT, Procs, free_port, wait_until  # noqa: E402

CHROMIUM = "/usr/bin/chromium"
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
        "--disable-component-update", "--disable-sync", "--no-first-run"]
MID = "greenhouse-4"
SPEEDUP = 30
#: from the start of the run to its end, on a loaded 2-core machine
RUN_TIMEOUT = 240.0
SHOTS = os.environ.get("MRPLAN_SCREENSHOTS")
TIME_LIMIT = "15" if SHOTS else "3"
ROBOTS = {"ugv-1", "mm-1", "arm-1"}

if not Path(CHROMIUM).exists():
    pytest.skip(f"no {CHROMIUM} (apt-get install chromium; .ci/run does)",
                allow_module_level=True)


class Run:
    """The shared run: its children, the two consoles' URLs, and the run's token."""

    def __init__(self, tmp: Path) -> None:
        self.tmp = tmp
        self.procs = Procs(tmp)
        self.url = ""
        self.viewer_url = ""
        self.token = ""
        #: the robot the kill test killed
        self.victim = ""
        self.keys = tmp / "keys"
        self.endpoint = ""
        #: the port of the console the kill test starts
        self.late_port = 0

    def logs(self) -> str:
        return self.procs.logs()

    def get(self, base: str, path: str) -> Any:
        with urllib.request.urlopen(base + path, timeout=5) as r:
            return json.loads(r.read())


def _answers(url: str) -> bool:
    try:
        with urllib.request.urlopen(url + "api/session", timeout=2) as r:
            return r.status == 200
    except OSError:
        return False


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Run]:
    tmp = tmp_path_factory.mktemp("console")
    keys = tmp / "keys"
    subprocess.run([sys.executable, "-m", "mrplan", "keys", "init", str(keys), "--robots",
                    "ugv-1,mm-1,arm-1", "--mission-id", MID, "--no-ca-key"], cwd=ROOT,
                   check=True, capture_output=True, timeout=60)
    r = Run(tmp)
    broker, port, vport = free_port(), free_port(), free_port()
    ep = r.endpoint = f"tcp/127.0.0.1:{broker}"
    r.procs.start("run", "run", "greenhouse", "--setup", "4", "--time-limit", TIME_LIMIT,
                  "--execute", "--speedup", str(SPEEDUP), "--replan-time", "1",
                  "--repair-delay", "100", "--listen", ep,
                  "--team", str(keys / "team.json"), "--no-pictures", "--driver", "zenoh",
                  "--out", str(tmp / "plan.json"), "--logs", str(tmp / "logs"),
                  "--console", str(port))
    r.procs.pid_files.append(tmp / "logs" / "pids.json")
    r.procs.start("viewer", "console", MID, "--connect", ep, "--port", str(vport),
                  "--team", str(keys / "team.json"), "--key", str(keys / "viewer.key"))
    try:
        said = wait_until(lambda: re.search(r"console: (http://\S+)#token=(\S+)",
                                            r.procs.log("run")), 120, "the console's URL",
                          r.logs, poll=0.2)
        r.url, r.token = said.group(1), said.group(2)
        r.viewer_url = f"http://127.0.0.1:{vport}/"
        wait_until(lambda: _answers(r.url) and _answers(r.viewer_url), 120,
                   "both consoles answering", r.logs, poll=0.2)
        yield r
    finally:
        r.procs.kill_all()


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    with pw.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        try:
            yield b
        finally:
            b.close()


@pytest.fixture(scope="module")
def page(run: Run, browser: Any) -> Iterator[Any]:
    """The operator's page (the run's console, with its token), kept open across tests:
    what it shows must come live, without a reload."""
    pg = browser.new_page(viewport={"width": 1400, "height": 1100})
    errors: list[str] = []
    pg.on("pageerror", lambda e: errors.append(str(e)))
    pg.goto(f"{run.url}#token={run.token}")
    pg.errors = errors
    yield pg
    pg.close()


def _shot(page: Any, name: str) -> None:
    if SHOTS:
        Path(SHOTS).mkdir(parents=True, exist_ok=True)
        page.screenshot(path=str(Path(SHOTS) / f"console-{name}.png"), full_page=True)


def _wait_js(page: Any, expr: str, timeout_s: float, what: str, run: Run) -> Any:
    try:
        return page.wait_for_function(expr, timeout=timeout_s * 1000, polling=100)
    except pw.TimeoutError:
        raise AssertionError(f"timed out waiting for {what}\n{run.logs()}") from None


def test_the_page_loads_for_a_running_run(run: Run, page: Any) -> None:
    _wait_js(page, "document.getElementById('mission').textContent === 'greenhouse-4'", 30,
             "the mission's id", run)
    _wait_js(page, "document.getElementById('live').textContent === 'live'", 30,
             "the live stream", run)
    # signed with the keys init keys: the run's console holds the launcher's key
    assert page.inner_text("#who") == "launcher, control"
    assert page.is_visible("#controls")
    _wait_js(page, "['planning','consensus','executing','done'].includes("
             "document.getElementById('phase').textContent)", 60, "a phase", run)
    if SHOTS:  # the run plans for 15 s: the page while the team still plans
        _wait_js(page, "document.getElementById('phase').textContent === 'planning' && "
                 "document.querySelectorAll('#front circle.pt').length > 3", 60,
                 "points on the front while planning", run)
        _shot(page, "planning")
    assert not page.errors, page.errors


def test_the_gantt_shows_every_robots_actions(run: Run, page: Any) -> None:
    _wait_js(page, "document.querySelectorAll('#gantt rect[data-action]').length > 0",
             RUN_TIMEOUT, "the plan's bars", run)
    plan = run.get(run.url, "api/plan")
    drawn = page.evaluate("""() => { const out = {};
        for (const r of document.querySelectorAll('#gantt rect[data-action]'))
          (out[r.dataset.robot] = out[r.dataset.robot] || []).push(r.dataset.action);
        return out; }""")
    want = {r: [e["action"] for e in es] for r, es in plan["schedules"].items() if es}
    assert {r: sorted(a) for r, a in drawn.items()} == {r: sorted(a) for r, a in want.items()}
    assert set(want) == ROBOTS
    assert page.locator("#team tbody tr").count() == 3
    _shot(page, "loaded")


def test_planning_shows_each_agents_best_the_front_and_the_consensus(run: Run,
                                                                      page: Any) -> None:
    """The plan is in force, so the team planned and agreed: each agent's best over time
    (a line each), every plan heard as a point, the front through them, the proposal and
    the consensus round, on the page as in the API."""
    _wait_js(page, "document.querySelectorAll('#front circle.pt').length > 0 && "
             "document.querySelector('#front polyline.frontline') !== null && "
             "document.querySelectorAll('#front circle.prop').length === 1 && "
             "/consensus round 1/.test(document.getElementById('consensus').textContent) && "
             "document.querySelectorAll('#best polyline').length === 3", 60,
             "the planning panel", run)
    pl = run.get(run.url, "api/planning")
    assert set(pl["agents"]) == ROBOTS
    assert all(any(h["makespan"] is not None for h in hs) for hs in pl["agents"].values())
    assert pl["consensus"]["round"] == 1 and pl["consensus"]["proposal"] is not None
    front = [(p["makespan"], p["cost"]) for p in pl["front"]]
    assert front == sorted(front) and all(c1 > c2 for (_, c1), (_, c2) in zip(front, front[1:]))
    # every point heard is on the front or dominated by a point of it
    for p in pl["points"]:
        assert any(m <= p["makespan"] and c <= p["cost"] for m, c in front), p
    plan = run.get(run.url, "api/plan")
    assert (pl["consensus"]["proposal"]["makespan"], pl["consensus"]["proposal"]["cost"]) == \
        pytest.approx((plan["makespan_s"], plan["cost_kj"]), rel=1e-6)


def test_the_map_shows_the_places_and_every_robot_with_its_route(run: Run,
                                                                  page: Any) -> None:
    _wait_js(page, "document.querySelectorAll('#map circle.robot').length === 3", 30,
             "the robots on the map", run)
    on_map = set(page.evaluate("[...document.querySelectorAll('#map circle.robot')]"
                               ".map(c => c.dataset.robot)"))
    assert on_map == ROBOTS
    assert page.locator("#map circle.place").count() == \
        len(run.get(run.url, "api/mission")["places"])
    # the workstation's occupancy against its capacity (4)
    assert any(re.fullmatch(r"ws \d/4", t) for t in
               page.locator("#map text.plabel").all_text_contents())
    rb = run.get(run.url, "api/robots")["robots"]
    assert all(r["xy"] is not None for r in rb), rb
    # each robot where its controller says it is (signed by the controller's key)
    _wait_js(page, "[...document.querySelectorAll('#map circle.robot')].every("
             "c => c.dataset.pose === 'driver')", 30, "the drivers' poses on the map", run)
    assert all(r["pose_from"] == "driver" and r["heading"] is not None
               for r in run.get(run.url, "api/robots")["robots"])
    # the routes drawn are those of the robots the page holds with work ahead
    drawn, ahead = page.evaluate("[document.querySelectorAll('#map polyline.route').length, "
                                 "window.mrconsole.robots.robots.filter(r => r.xy && "
                                 "r.route && r.route.length).length]")
    assert drawn == ahead >= 1


def test_an_event_moves_a_bar_from_waiting_to_done_without_a_reload(run: Run,
                                                                    page: Any) -> None:
    page.evaluate("window.__not_reloaded = true")
    waiting = page.evaluate("""() => { const by = {};
        for (const r of document.querySelectorAll('#gantt rect[data-status="waiting"]'))
          (by[r.dataset.robot] = by[r.dataset.robot] || []).push(r.dataset.action);
        return Object.values(by).sort((a, b) => b.length - a.length)[0] || []; }""")
    assert len(waiting) >= 2, "no robot has two actions waiting"
    first, later = waiting[0], waiting[-1]
    robot = page.get_attribute(f'#gantt rect[data-action="{first}"]', "data-robot")
    page.hover(f'#gantt rect[data-action="{later}"]')
    _wait_js(page, "document.getElementById('tip').textContent.includes('waits for')", 10,
             "the tooltip of a waiting action", run)
    assert robot in page.inner_text("#tip")
    _wait_js(page, f"document.querySelector('#gantt rect[data-action=\"{first}\"]')"
             ".dataset.status === 'done'", RUN_TIMEOUT, f"{first} done", run)
    assert page.evaluate("window.__not_reloaded") is True
    _shot(page, "execution")


def test_an_amend_from_the_page_is_planned(run: Run, page: Any) -> None:
    """The fragment file chosen on the page, sent, taken by the broker, planned: a revision
    whose cause is the amendment, and the new action on the Gantt (done: the last test)."""
    frag = run.tmp / "extra.yaml"
    frag.write_text("tree: {action: extra-1}\nactions:\n"
                    "  - {id: extra-1, at: ugv_start, by: {ugv: {duration_s: 5, "
                    "cost_kj: 0.1}}}\n")
    page.set_input_files("#amend-file", str(frag))
    page.click("#amend-form button")
    _wait_js(page, "/taken/.test(document.getElementById('control-result').textContent)",
             60, "the broker taking the amendment", run)
    _wait_js(page, "[...document.querySelectorAll('#revisions summary')].some("
             "s => s.textContent.includes('amend'))", 60, "the amendment's revision", run)
    _wait_js(page, "document.querySelector('#gantt rect[data-action=\"extra-1\"]') !== null",
             30, "the new action on the Gantt", run)
    rev = run.get(run.url, "api/revisions")["revisions"][-1]
    assert rev["cause"].startswith("amend") and rev["added"][0]["action"] == "extra-1"


def test_a_robot_killed_shows_an_alert_then_the_new_revision(run: Run, page: Any) -> None:
    """The robot with the most work left (the plan differs from run to run) killed with
    SIGKILL: the page shows the alert of its loss, then the revision for it, whose moves
    all take work off it."""
    robots = run.get(run.url, "api/robots")["robots"]
    victim = max(robots, key=lambda r: r["total"] - r["done"])
    assert victim["total"] - victim["done"] >= 2, f"no robot has work left to lose: {robots}"
    rid = victim["robot"]
    run.victim = rid
    pid = json.loads((run.tmp / "logs" / "pids.json").read_text())[rid]
    os.killpg(pid, signal.SIGKILL)
    _wait_js(page, "document.querySelector('#alerts li[data-kind=\"lost\"]') !== null",
             60, f"the alert of {rid} lost", run)
    _wait_js(page, "[...document.querySelectorAll('#revisions summary')].some("
             f"s => s.textContent.includes('lost {rid}'))", 60, f"the revision for {rid}", run)
    alerts = run.get(run.url, "api/alerts")["alerts"]
    lost = next(a for a in alerts if a["kind"] == "lost")
    rev = next(a for a in alerts if a["kind"] == "revision" and a["cause"] == f"lost {rid}")
    assert rid in lost["text"] and lost["wall"] <= rev["wall"]
    revs = run.get(run.url, "api/revisions")["revisions"]
    mine = next(r for r in revs if r["cause"] == f"lost {rid}")
    assert mine["moved"] or mine["removed"] or mine["impossible"], mine
    assert all(m["from"] == rid for m in mine["moved"]), mine["moved"]
    rows = run.get(run.url, "api/gantt")["rows"]
    assert not any(a["status"] == "waiting" for a in rows.get(rid, [])), \
        f"{rid} still has work in the revision"
    # the revisions' boundaries on the Gantt, the robot lost in the team table
    _wait_js(page, f"document.querySelector('#gantt line.rev[data-revision=\"{mine['revision']}\"]')"
             " !== null", 30, "the revision's boundary on the Gantt", run)
    _wait_js(page, f"document.querySelector('#team tr[data-robot=\"{rid}\"] td:nth-child(2)')"
             ".textContent === 'lost'", 30, f"{rid} lost in the team table", run)
    # the alert acknowledged from the page: every page of this console sees it so
    page.click('#alerts li[data-kind="lost"] button')
    _wait_js(page, "(document.querySelector('#alerts li[data-kind=\"lost\"]') || {})"
             ".className === 'error acked'", 30, "the alert acknowledged", run)
    assert "acknowledged by operator" in page.inner_text('#alerts li[data-kind="lost"]')
    lost = next(a for a in run.get(run.url, "api/alerts")["alerts"] if a["kind"] == "lost")
    assert lost["acked_by"] == "operator"
    _shot(page, "fault")
    assert not page.errors, page.errors
    # a console started only now, with the viewer's key (the next tests read it)
    run.late_port = free_port()
    run.procs.start("late", "console", MID, "--connect", run.endpoint, "--port",
                    str(run.late_port), "--team", str(run.keys / "team.json"), "--key",
                    str(run.keys / "viewer.key"))


def test_a_viewer_without_the_key_cannot_amend(run: Run, browser: Any) -> None:
    pg = browser.new_page()
    pg.goto(f"{run.viewer_url}#token={run.token}")  # even with the run console's token
    _wait_js(pg, "document.getElementById('live').textContent === 'live'", 30,
             "the viewer's stream", run)
    assert pg.inner_text("#who") == "viewer, view only"
    assert not pg.is_visible("#controls")
    got = pg.evaluate("""async (token) => {
        const r = await fetch('/api/cancel', {method: 'POST', headers: {
          'Content-Type': 'application/json', 'Authorization': 'Bearer ' + token},
          body: JSON.stringify({task: 'plant(0.1.0)'})});
        return [r.status, await r.json()]; }""", run.token)
    assert got[0] == 403 and "viewer" in got[1]["error"], got
    # the viewer verifies what the team signed (the keys init team file): it saw the run
    _wait_js(pg, "document.querySelectorAll('#gantt rect[data-status=\"done\"]').length > 0",
             30, "the viewer's Gantt", run)
    assert run.get(run.viewer_url, "api/events")["total"] > 0
    assert pg.locator("#alerts button").count() == 0  # nothing to acknowledge with
    pg.close()


def test_a_console_started_late_gets_the_whole_history(run: Run, browser: Any) -> None:
    """The console started after the kill heard neither revision's plan nor the events:
    from the broker's records it has both revisions (their causes, who planned them) and
    every action done so far."""
    url = f"http://127.0.0.1:{run.late_port}/"
    wait_until(lambda: _answers(url), 60, "the late console", run.logs, poll=0.2)
    pg = browser.new_page()
    pg.goto(url)
    _wait_js(pg, "[...document.querySelectorAll('#revisions summary')].some("
             "s => s.textContent.includes('amend')) && "
             "[...document.querySelectorAll('#revisions summary')].some("
             f"s => s.textContent.includes('lost {run.victim}'))", 60,
             "the late console's revisions", run)
    revs = run.get(url, "api/revisions")["revisions"]
    # against the viewer's console, there from the start: the run's own ends with the run,
    # which on a loaded machine can be before this test (CI at load 20-50: refused)
    assert [r["cause"] for r in revs] == \
        [r["cause"] for r in run.get(run.viewer_url, "api/revisions")["revisions"]]
    assert all(r["planned_by"] for r in revs), revs
    # the same plan in force: at least the bars the viewer's console had done by now
    rows = run.get(run.viewer_url, "api/gantt")["rows"]
    done = sum(a["status"] == "done" for es in rows.values() for a in es)
    assert done > 0
    _wait_js(pg, f"document.querySelectorAll('#gantt rect[data-status=\"done\"]').length >= "
             f"{done}", 30, "the late page's done bars", run)
    pg.close()


def test_the_run_ends_with_the_amendment_done(run: Run, browser: Any) -> None:
    """The amendment's action done, on the page (the viewer's console outlives the run's)
    and in the plan as executed; the revisions of the amendment and of the kill."""
    pg = browser.new_page()
    pg.goto(run.viewer_url)
    _wait_js(pg, "(document.querySelector('#gantt rect[data-action=\"extra-1\"]') || "
             "{dataset: {}}).dataset.status === 'done'", RUN_TIMEOUT, "extra-1 done", run)
    pg.close()
    p = run.procs.by_name["run"]
    wait_until(lambda: p.poll() is not None, RUN_TIMEOUT, "the run's end", run.logs)
    assert p.returncode == 0, run.logs()
    plan = json.loads((run.tmp / "plan.json").read_text())
    done = {e["action"] for es in plan["execution"]["executed"].values() for e in es
            if e.get("status") == "done"}
    assert "extra-1" in done
    causes = [r["cause"] for r in plan["execution"]["revisions"]]
    assert any(c.startswith("amend") for c in causes) and f"lost {run.victim}" in causes, causes
