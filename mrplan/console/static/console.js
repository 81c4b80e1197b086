// mrplan console: the page uses only the console's HTTP API (docs/console.md) and its
// server-sent events; no library, no build step, nothing fetched from elsewhere.
"use strict";

const NS = "http://www.w3.org/2000/svg";
const ROW_H = 22, LEFT = 90, TOP = 18, WIDTH = 1200;
const S = { token: null, session: null, gantt: null, mission: null, bars: {}, scale: null,
            cursor: 0, events: [], alerts: [], revisions: [], planning: null, robots: null };
window.mrconsole = S;  // what the page holds, for a person's devtools and the browser tests

function tokenFromUrl() {
  const m = /token=([^&]+)/.exec(location.hash || "");
  return m ? decodeURIComponent(m[1]) : null;
}

async function api(path, opts = {}) {
  const headers = Object.assign({}, opts.headers || {});
  if (S.token) headers["Authorization"] = "Bearer " + S.token;
  if (opts.body !== undefined) headers["Content-Type"] = "application/json";
  const r = await fetch(path, { method: opts.method || "GET", headers,
                                body: opts.body !== undefined ? JSON.stringify(opts.body) : undefined });
  let data = null;
  try { data = await r.json(); } catch (e) { data = null; }
  if (!r.ok) { const err = new Error((data && data.error) || r.statusText); err.status = r.status; throw err; }
  return data;
}

function el(tag, attrs = {}, parent = null, text = null) {
  const e = document.createElementNS(NS, tag);
  for (const k in attrs) e.setAttribute(k, attrs[k]);
  if (text !== null) e.textContent = text;
  if (parent) parent.appendChild(e);
  return e;
}

function h(tag, attrs = {}, text = null) {
  const e = document.createElement(tag);
  for (const k in attrs) e.setAttribute(k, attrs[k]);
  if (text !== null) e.textContent = text;
  return e;
}

const fmt = (x, d = 1) => (x === null || x === undefined) ? "–" : Number(x).toFixed(d);

// ------------------------------------------------------------------ Gantt

function missionNow() {
  const m = S.mission;
  if (!m || m.t0 === null || m.t0 === undefined) return null;
  return Math.max((Date.now() / 1000 - m.t0) * (m.speedup || 1), 0);
}

const ESC = { "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;" };
const esc = (x) => String(x).replace(/[&<>"']/g, (c) => ESC[c]);
const r1 = (x) => Math.round(x * 10) / 10;

// The Gantt is drawn whole as one piece of markup (a 1,000-plant mission has 3,500 bars:
// one parse, not 10,000 element creations); hovering is one listener on the whole chart;
// the bar of what was executed is made only for an action that started.
function drawGantt() {
  const g = S.gantt, svg = document.getElementById("gantt");
  S.bars = {};
  if (!g || g.revision === null) {
    svg.replaceChildren();
    el("text", { x: 10, y: 20, class: "label" }, svg, "no plan in force yet: the team is planning");
    svg.setAttribute("width", WIDTH); svg.setAttribute("height", 30);
    return;
  }
  const robots = Object.keys(g.rows);
  let end = g.makespan_s || 1;
  for (const r of robots) for (const a of g.rows[r])
    end = Math.max(end, a.planned_finish_s, a.finish_s || 0);
  end = Math.max(end, (missionNow() || 0)) * 1.04;
  const sx = (t) => LEFT + (t / end) * (WIDTH - LEFT - 10);
  S.scale = { sx, end };
  const height = TOP + robots.length * ROW_H + 6;
  svg.setAttribute("width", WIDTH); svg.setAttribute("height", height);
  const out = [];
  const step = niceStep(end / 10);
  for (let t = 0; t <= end; t += step) {
    out.push(`<line x1="${r1(sx(t))}" x2="${r1(sx(t))}" y1="${TOP}" y2="${height}" class="grid"/>`,
             `<text x="${r1(sx(t) + 2)}" y="11" class="axis">${Math.round(t)} s</text>`);
  }
  const now = missionNow() || 0;
  robots.forEach((r, i) => {
    const y = TOP + i * ROW_H;
    out.push(`<g data-robot="${esc(r)}" class="row"><text x="4" y="${y + 14}" class="label">${esc(r)}</text>`);
    // a row's travels are one path (a thousand lines fewer to lay out)
    const travel = g.rows[r].filter((a) => a.travel_s > 0)
      .map((a) => `M${r1(sx(a.planned_start_s - a.travel_s))} ${y + 8}H${r1(sx(a.planned_start_s))}`);
    if (travel.length) out.push(`<path d="${travel.join("")}" class="travel"/>`);
    for (const a of g.rows[r]) {
      out.push(`<rect x="${r1(sx(a.planned_start_s))}" y="${y + 2}" ` +
               `width="${r1(Math.max(sx(a.planned_finish_s) - sx(a.planned_start_s), 1))}" height="${ROW_H - 10}" ` +
               `class="${barClass(a, now)}" data-status="${a.status}" ` +
               `data-action="${esc(a.action)}" data-robot="${esc(r)}" data-y="${y}"/>`);
    }
    out.push("</g>");
  });
  for (const d of g.dropped || []) {
    const i = robots.indexOf(d.robot);
    if (i < 0 || d.start_s === null) continue;
    out.push(`<rect x="${r1(sx(d.start_s))}" y="${TOP + i * ROW_H + 2}" ` +
             `width="${r1(Math.max(sx(d.finish_s || d.start_s) - sx(d.start_s), 1))}" height="${ROW_H - 8}" class="dropped"/>`);
  }
  for (const rv of g.revisions || []) {
    if (rv.mission_t === null) continue;
    out.push(`<line x1="${r1(sx(rv.mission_t))}" x2="${r1(sx(rv.mission_t))}" y1="${TOP - 4}" y2="${height}" ` +
             `class="rev" data-revision="${rv.revision}"/>`,
             `<text x="${r1(sx(rv.mission_t) + 2)}" y="${TOP - 6}" class="revlabel">r${rv.revision}</text>`);
  }
  out.push(`<line x1="0" x2="0" y1="${TOP - 2}" y2="${height}" class="clock" id="clock-line"/>`);
  svg.innerHTML = out.join("");
  const states = {};
  for (const r of robots) for (const a of g.rows[r]) states[a.action] = a;
  for (const rect of svg.querySelectorAll("rect[data-action]")) {
    const bar = { rect, exec: null, state: states[rect.dataset.action], y: Number(rect.dataset.y) };
    S.bars[rect.dataset.action] = bar;
    if (bar.state.start_s !== null && bar.state.start_s !== undefined) styleBar(bar);  // its mark
  }
  S.clockLine = document.getElementById("clock-line");
  moveClock();
  S.drawnAt = performance.now();  // when the Gantt was last drawn whole (the bench reads it)
}

function niceStep(x) {
  const p = Math.pow(10, Math.floor(Math.log10(Math.max(x, 1e-9))));
  for (const m of [1, 2, 5, 10]) if (m * p >= x) return m * p;
  return 10 * p;
}

function barClass(a, now) {
  let late = a.late_s > 0;
  if (a.status === "running" && now > a.planned_finish_s + 5) late = true;
  if (a.status === "done" && a.finish_s !== null && a.finish_s > a.planned_finish_s + 5) late = true;
  return `bar ${a.status}${late ? " late" : ""}`;
}

function styleBar(bar) {
  const a = bar.state, now = missionNow() || 0;
  bar.rect.setAttribute("class", barClass(a, now));
  bar.rect.setAttribute("data-status", a.status);
  if (a.start_s !== null && a.start_s !== undefined && S.scale) {
    if (!bar.exec) {
      bar.exec = el("rect", { y: bar.y + ROW_H - 7, height: 3, class: "exec", "data-exec": a.action });
      bar.rect.after(bar.exec);
    }
    const fin = a.finish_s !== null && a.finish_s !== undefined ? a.finish_s : Math.max(now, a.start_s);
    bar.exec.setAttribute("x", S.scale.sx(a.start_s));
    bar.exec.setAttribute("width", Math.max(S.scale.sx(fin) - S.scale.sx(a.start_s), 1));
  } else if (bar.exec) {
    bar.exec.remove();
    bar.exec = null;
  }
}

function takeAction(st) {  // one action's new state from the stream
  const bar = S.bars[st.action];
  if (!bar) return;
  Object.assign(bar.state, { status: st.status, start_s: st.start_s, finish_s: st.finish_s,
                             attempts: st.attempts, failures: st.failures });
  styleBar(bar);
}

function moveClock() {
  const now = missionNow();
  if (S.clockLine && S.scale && now !== null) {
    const x = S.scale.sx(Math.min(now, S.scale.end));
    S.clockLine.setAttribute("x1", x); S.clockLine.setAttribute("x2", x);
  }
  document.getElementById("clock").textContent = now === null ? "mission time –" : `mission time ${fmt(now)} s`;
  for (const k in S.bars) if (S.bars[k].state.status === "running") styleBar(S.bars[k]);
}

async function showTip(ev, action) {
  const tip = document.getElementById("tip");
  tip.hidden = false;
  tip.style.left = (ev.clientX + 12) + "px"; tip.style.top = (ev.clientY + 12) + "px";
  tip.textContent = action;
  try {
    const d = await api(`/api/actions/${encodeURIComponent(action)}`);
    tip.replaceChildren(h("b", {}, `${d.action} on ${d.robot}: ${d.status}`));
    tip.appendChild(h("div", {}, `planned ${fmt(d.planned_start_s)}–${fmt(d.planned_finish_s)} s` +
      (d.start_s !== null ? `, ran ${fmt(d.start_s)}–${d.finish_s !== null ? fmt(d.finish_s) : "…"} s` : "")));
    if (d.waits_for && d.waits_for.length) {
      tip.appendChild(h("div", {}, "waits for:"));
      const ul = h("ul");
      for (const w of d.waits_for) ul.appendChild(h("li", { "data-kind": w.kind }, w.text));
      tip.appendChild(ul);
    }
  } catch (e) { tip.textContent = `${action}: ${e.message}`; }
}

function hideTip() { document.getElementById("tip").hidden = true; }

function hovering() {  // one listener for every bar of the chart
  const svg = document.getElementById("gantt");
  svg.addEventListener("mouseover", (ev) => {
    const a = ev.target.dataset && ev.target.dataset.action;
    if (a && ev.target.tagName === "rect") showTip(ev, a);
  });
  svg.addEventListener("mouseout", (ev) => {
    if (ev.target.dataset && ev.target.dataset.action) hideTip();
  });
}

// ------------------------------------------------------------------ map

const COLORS = ["#1d4f91", "#d9480f", "#2b8a3e", "#862e9c", "#c2255c", "#0b7285", "#5f3dc4", "#e67700"];

// The places are drawn when the mission or an occupancy changes (a 1,000-plant mission has
// 1,250 of them); the robots, their routes and poses twice a second on a layer of their own.
function drawPlaces() {
  const svg = document.getElementById("map"), m = S.mission;
  if (!m || !Object.keys(m.places).length) {
    svg.replaceChildren();
    el("text", { x: 10, y: 20, class: "plabel" }, svg, "no places with coordinates");
    S.mapScale = null; S.placesKey = null;
    return;
  }
  const key = JSON.stringify([m.mission_revision, Object.entries(m.places).filter(([, p]) => p.capacity)
    .map(([n, p]) => [n, p.occupancy])]);
  if (key === S.placesKey && S.mapScale) return;  // nothing moved
  S.placesKey = key;
  const xs = [], ys = [];
  for (const p of Object.values(m.places)) { xs.push(p.xy[0]); ys.push(p.xy[1]); }
  const x0 = Math.min(...xs), x1 = Math.max(...xs), y0 = Math.min(...ys), y1 = Math.max(...ys);
  const k = Math.min(560 / Math.max(x1 - x0, 1e-9), 360 / Math.max(y1 - y0, 1e-9));
  const px = (xy) => [20 + (xy[0] - x0) * k, 380 - (xy[1] - y0) * k];
  S.mapScale = px;
  const n = Object.keys(m.places).length, many = n > 200, out = ['<g id="map-places">'];
  for (const [name, p] of Object.entries(m.places)) {
    const [x, y] = px(p.xy);
    const full = p.capacity !== null && p.capacity !== undefined && p.occupancy >= p.capacity;
    out.push(`<circle cx="${r1(x)}" cy="${r1(y)}" r="${p.capacity ? 6 : (many ? 1.5 : 3)}" ` +
             `class="place${full ? " full" : ""}" data-place="${esc(name)}"/>`);
    if (p.capacity || n <= 24)
      out.push(`<text x="${r1(x + 5)}" y="${r1(y - 4)}" class="plabel">` +
               `${esc(p.capacity ? `${name} ${p.occupancy}/${p.capacity}` : name)}</text>`);
  }
  out.push('</g><g id="map-robots"></g>');
  svg.innerHTML = out.join("");
  drawRobots();
}

function drawRobots() {
  const layer = document.getElementById("map-robots"), rb = S.robots, px = S.mapScale;
  if (!layer || !rb || !px) return;
  const out = [];
  rb.robots.forEach((r, i) => {
    if (!r.xy) return;
    const c = COLORS[i % COLORS.length];
    if (r.route && r.route.length) {
      const pts = [r.xy, ...r.route].map(px).map(([x, y]) => `${r1(x)},${r1(y)}`).join(" ");
      out.push(`<polyline points="${pts}" class="route" stroke="${c}"/>`);
    }
    const [x, y] = px(r.xy);
    out.push(`<circle cx="${r1(x)}" cy="${r1(y)}" r="6" fill="${r.alive === false ? "#999" : c}" class="robot" ` +
             `data-robot="${esc(r.robot)}" data-pose="${esc(r.pose_from || "events")}"/>`);
    if (r.pose_from === "driver" && r.heading !== null && r.heading !== undefined)
      out.push(`<line x1="${r1(x)}" y1="${r1(y)}" x2="${r1(x + 10 * Math.cos(r.heading))}" ` +
               `y2="${r1(y - 10 * Math.sin(r.heading))}" class="heading" stroke="${c}"/>`);
    out.push(`<text x="${r1(x + 7)}" y="${r1(y + 4)}" class="rlabel" fill="${c}">${esc(r.robot)}</text>`);
  });
  layer.innerHTML = out.join("");
}

function drawMap() { drawPlaces(); drawRobots(); }

// ------------------------------------------------------------------ team, planning

function drawTeam() {
  const body = document.querySelector("#team tbody"), rb = S.robots;
  body.replaceChildren();
  if (!rb) return;
  const sel = document.getElementById("oos-robot");
  if (sel.options.length !== rb.robots.length) {
    sel.replaceChildren(...rb.robots.map((r) => h("option", { value: r.robot }, r.robot)));
  }
  for (const r of rb.robots) {
    const tr = h("tr", { "data-robot": r.robot });
    const alive = r.out_of_service ? "out of service" : r.alive === false ? "lost" : r.alive ? "alive" : "?";
    const cells = [r.robot, alive, r.phase || "–", r.current || "–",
                   r.total !== undefined ? `${r.done} / ${r.total}` : "–", r.late_s ? fmt(r.late_s) : "0",
                   `${r.msgs_in ?? "–"} / ${r.msgs_out ?? "–"}`,
                   r.cpu_share !== null && r.cpu_share !== undefined ? `${Math.round(r.cpu_share * 100)} %` : "–",
                   r.search_share !== null && r.search_share !== undefined ? `${Math.round(r.search_share * 100)} %` : "–",
                   `${fmt(r.best_makespan)} / ${fmt(r.best_cost, 2)}`];
    cells.forEach((c, i) => {
      const td = h("td", {}, String(c));
      if (i === 1) td.className = alive === "alive" ? "alive" : (alive === "?" ? "" : "lost");
      tr.appendChild(td);
    });
    body.appendChild(tr);
  }
}

function chart(svg, series, opts) {
  svg.replaceChildren();
  const W = 420, H = 220, L = 44, B = 20;
  let xs = [], ys = [];
  for (const s of series) for (const p of s.pts) { xs.push(p[0]); ys.push(p[1]); }
  if (!xs.length) { el("text", { x: 10, y: 20, class: "axis" }, svg, opts.empty); return; }
  const x0 = Math.min(...xs), x1 = Math.max(...xs), y0 = Math.min(...ys), y1 = Math.max(...ys);
  const sx = (x) => L + (x - x0) / Math.max(x1 - x0, 1e-9) * (W - L - 8);
  const sy = (y) => H - B - (y - y0) / Math.max(y1 - y0, 1e-9) * (H - B - 8);
  el("text", { x: 2, y: 12, class: "axis" }, svg, fmt(y1, 0));
  el("text", { x: 2, y: H - B, class: "axis" }, svg, fmt(y0, 0));
  el("text", { x: L, y: H - 4, class: "axis" }, svg, fmt(x0, opts.xd || 0));
  el("text", { x: W - 40, y: H - 4, class: "axis" }, svg, fmt(x1, opts.xd || 0));
  series.forEach((s, i) => {
    if (s.kind === "points") {
      for (const p of s.pts) el("circle", { cx: sx(p[0]), cy: sy(p[1]), r: s.r || 2, class: s.cls }, svg);
    } else {
      el("polyline", { points: s.pts.map((p) => `${sx(p[0])},${sy(p[1])}`).join(" "), fill: "none",
                       stroke: s.color || COLORS[i % COLORS.length], "stroke-width": 1.4, class: s.cls || "" }, svg);
    }
  });
}

function drawPlanning() {
  const p = S.planning;
  if (!p) return;
  const series = Object.entries(p.agents).map(([r, hs]) => ({
    pts: hs.filter((x) => x.makespan !== null).map((x) => [x.t_s, x.makespan]), name: r }));
  chart(document.getElementById("best"), series, { empty: "no progress heard yet", xd: 0 });
  const pts = p.points.map((x) => [x.makespan, x.cost]);
  const front = p.front.map((x) => [x.makespan, x.cost]);
  const prop = p.consensus.proposal ? [[p.consensus.proposal.makespan, p.consensus.proposal.cost]] : [];
  chart(document.getElementById("front"), [{ kind: "points", pts, cls: "pt" },
        { pts: front, cls: "frontline" }, { kind: "points", pts: prop, cls: "prop", r: 4 }],
        { empty: "no plans heard yet" });
  const c = p.consensus, acks = Object.values(c.acks || {});
  document.getElementById("consensus").textContent = c.stop_at === null ? `phase ${p.phase || "?"}` :
    `consensus round ${c.round}: ` + (c.proposal ? `proposal ${fmt(c.proposal.makespan)} s / ${fmt(c.proposal.cost, 2)} kJ, ` +
    `${acks.filter((a) => a.ok).length} ok of ${acks.length} answers` : "archives asked") + (c.done_at ? ", done" : "");
}

// ------------------------------------------------------------------ alerts, revisions, events

function drawAlerts() {
  const ol = document.getElementById("alerts");
  ol.replaceChildren();
  const open = S.alerts.filter((a) => !a.acked_by && a.severity !== "info").length;
  document.getElementById("alert-count").textContent = `${S.alerts.length} (${open} to acknowledge)`;
  for (const a of [...S.alerts].reverse()) {
    const li = h("li", { class: `${a.severity}${a.acked_by ? " acked" : ""}`, "data-kind": a.kind,
                         "data-alert": a.id });
    li.textContent = `[${a.mission_t !== null ? fmt(a.mission_t) + " s" : new Date(a.wall * 1000).toLocaleTimeString()}] ${a.text}`;
    if (a.acked_by) li.appendChild(h("span", { class: "note" }, ` acknowledged by ${a.acked_by}`));
    else if (S.session && S.session.control && S.token) {
      const b = h("button", { type: "button" }, "acknowledge");
      b.addEventListener("click", () => api(`/api/alerts/${a.id}/ack`, { method: "POST" })
        .then(upsertAlert).catch((e) => setResult(e.message)));
      li.appendChild(b);
    }
    ol.appendChild(li);
  }
}

function upsertAlert(a) {
  const i = S.alerts.findIndex((x) => x.id === a.id);
  if (i >= 0) S.alerts[i] = a; else S.alerts.push(a);
  schedule("alerts", drawAlerts, 100);
}

function drawRevisions() {
  const ol = document.getElementById("revisions");
  ol.replaceChildren();
  for (const r of [...S.revisions].reverse()) {
    const li = h("li", { "data-revision": r.revision });
    const d = h("details");
    d.appendChild(h("summary", {}, `revision ${r.revision} at ${fmt(r.mission_t)} s: ${r.cause} — ` +
      `${r.moved.length} moved, ${r.added.length} added, ${r.removed.length} removed; ` +
      `makespan ${fmt(r.makespan_s)} s` + (r.planned_by ? `; planned by ${r.planned_by}` : "") +
      (r.heard_from ? ` (from ${r.heard_from})` : "")));
    const ul = h("ul");
    for (const x of r.moved.slice(0, 200)) ul.appendChild(h("li", {}, `${x.action}: ${x.from} → ${x.to}`));
    for (const x of r.added.slice(0, 200)) ul.appendChild(h("li", {}, `${x.action}: new, to ${x.to}`));
    for (const x of r.removed.slice(0, 200)) ul.appendChild(h("li", {}, `${x.action}: off ${x.from}`));
    for (const x of r.impossible) ul.appendChild(h("li", {}, `impossible: ${x.task} (${x.why})`));
    d.appendChild(ul); li.appendChild(d); ol.appendChild(li);
  }
}

function addEvents(evs) {
  const ol = document.getElementById("events");
  for (const e of evs) {
    if (e.n <= (S.lastEvent || 0)) continue;  // already had (the load and the stream overlap)
    S.lastEvent = e.n;
    S.events.push(e); S.eventCount = (S.eventCount || 0) + 1;
    // what an honest robot sends around a revision (a repeat) is not shown as an offence
    const benign = !e.why || ["waits", "already done", "repeat", "not in the plan in force",
                              "not its action"].includes(e.why);
    const li = h("li", { class: benign ? (e.why ? "repeat" : "") : "refused" },
      `${fmt(e.mission_t)} s ${e.robot} ${e.event} ${e.action}${e.why ? " (" + e.why + ")" : ""}`);
    ol.insertBefore(li, ol.firstChild);
  }
  while (ol.childNodes.length > 300) ol.removeChild(ol.lastChild);
  if (S.events.length > 2000) S.events.splice(0, S.events.length - 1000);
  document.getElementById("event-count").textContent = `${S.eventCount} heard`;
}

// ------------------------------------------------------------------ loading and the stream

const timers = {};
function schedule(name, fn, ms) {
  if (timers[name]) return;
  timers[name] = setTimeout(() => { timers[name] = null; fn(); }, ms);
}

async function loadGantt() { S.gantt = await api("/api/gantt"); drawGantt(); }
async function loadMission() { showMission(await api("/api/mission")); }
function showMission(m, draw = true) {
  S.mission = m;
  document.getElementById("mission").textContent = m.mission_id;
  document.getElementById("phase").textContent = m.phase || "?";
  document.getElementById("revision").textContent = m.plan_revision >= 0 ? `plan revision ${m.plan_revision}` : "no plan yet";
  const b = document.getElementById("broker");
  b.textContent = m.broker_alive === false ? "broker lost" : m.broker_alive ? "broker alive" : "broker ?";
  b.className = "pill " + (m.broker_alive === false ? "bad" : m.broker_alive ? "good" : "");
  if (draw) drawPlaces();
}
async function loadRobots() { S.robots = await api("/api/robots"); drawRobots(); drawTeam(); }
async function loadPlanning() { S.planning = await api("/api/planning"); drawPlanning(); }
async function loadRevisions() { S.revisions = (await api("/api/revisions")).revisions; drawRevisions(); }
async function loadAlerts() { S.alerts = (await api("/api/alerts")).alerts; drawAlerts(); }
function showEvents(got) {  // the newest 300 events heard
  document.getElementById("events").replaceChildren();
  S.events = []; S.lastEvent = got.cursor - got.events.length; S.eventCount = S.lastEvent;
  addEvents(got.events);
}

// Everything at once (the session's cursor first: what the stream sends after it may be
// in these answers already, and taking it again changes nothing), drawn as it comes.
async function loadAll() {
  const session = api("/api/session"), mission = api("/api/mission");
  const rest = [api("/api/gantt"), api("/api/robots"), api("/api/planning"), api("/api/revisions"),
                api("/api/alerts"), api("/api/events?last=300")];
  S.session = await session;
  S.cursor = S.session.cursor;
  document.getElementById("who").textContent = S.session.identity + (S.session.control && S.token ? ", control" : ", view only");
  document.getElementById("controls").hidden = !(S.session.control && S.token);
  showMission(await mission, false);
  const [gantt, robots, planning, revisions, alerts, events] = await Promise.all(rest);
  S.gantt = gantt; drawGantt();  // the Gantt first: the map's thousand places after it
  S.robots = robots; drawPlaces(); drawTeam();
  S.planning = planning; drawPlanning();
  S.revisions = revisions.revisions; drawRevisions();
  S.alerts = alerts.alerts; drawAlerts();
  showEvents(events);
  S.loaded = true;
}

function take(batch) {
  const actions = [];
  const evs = [];
  for (const u of batch) {
    if (u.kind === "action") actions.push(u.data);
    else if (u.kind === "event") evs.push(u.data);
    else if (u.kind === "plan") { schedule("gantt", loadGantt, 200); schedule("mission", loadMission, 200); }
    else if (u.kind === "revision") { schedule("revisions", loadRevisions, 200); schedule("gantt", loadGantt, 200); }
    else if (u.kind === "alert") upsertAlert(u.data);
    else if (u.kind === "point" || u.kind === "consensus") schedule("planning", loadPlanning, 700);
    else if (u.kind === "robot" || u.kind === "phase" || u.kind === "mission" || u.kind === "report") {
      schedule("mission", loadMission, 300); schedule("robots", loadRobots, 300);
      if (u.kind === "report") schedule("gantt", loadGantt, 300);
    }
  }
  for (const a of actions) takeAction(a);
  if (evs.length) addEvents(evs);
}

function connect() {
  const live = document.getElementById("live");
  const es = new EventSource(`/api/stream?after=${S.cursor}`);
  es.addEventListener("batch", (ev) => { S.cursor = Number(ev.lastEventId) || S.cursor; take(JSON.parse(ev.data)); });
  es.addEventListener("resync", () => { es.close(); loadAll().then(connect); });
  es.onopen = () => { live.textContent = "live"; live.className = "pill good"; };
  es.onerror = () => { live.textContent = "stream lost, retrying"; live.className = "pill bad"; };
  S.stream = es;
}

// ------------------------------------------------------------------ controls

function setResult(text) { document.getElementById("control-result").textContent = text; }

async function follow(req) {
  for (let i = 0; i < 60; i++) {
    await new Promise((r) => setTimeout(r, 500));
    const st = await api(`/api/requests/${req.request}`);
    if (st.answer) {
      setResult(`request ${req.request}: ` + (st.answer.ok ? `taken (${(st.answer.added || []).length} added, ` +
        `${(st.answer.cancelled || []).length} cancelled${st.answer.out_of_service ? ", " + st.answer.out_of_service + " out of service" : ""})`
        : `refused: ${st.answer.error}`));
      return;
    }
    if (st.state === "unanswered") { setResult(`request ${req.request}: the broker did not answer`); return; }
  }
}

async function send(path, body) {
  try {
    const req = await api(path, { method: "POST", body });
    setResult(`request ${req.request} sent…`);
    follow(req);
  } catch (e) { setResult(`refused (${e.status}): ${e.message}`); }
}

function controls() {
  document.getElementById("amend-form").addEventListener("submit", async (ev) => {
    ev.preventDefault();
    const f = document.getElementById("amend-file").files[0];
    if (!f) { setResult("choose a fragment file first"); return; }
    send("/api/amend", { text: await f.text() });
  });
  document.getElementById("cancel-form").addEventListener("submit", (ev) => {
    ev.preventDefault(); send("/api/cancel", { task: document.getElementById("cancel-task").value.trim() });
  });
  document.getElementById("oos-form").addEventListener("submit", (ev) => {
    ev.preventDefault(); send("/api/out-of-service", { robot: document.getElementById("oos-robot").value });
  });
}

S.token = tokenFromUrl();
controls();
hovering();
setInterval(moveClock, 250);
setInterval(() => { if (S.loaded) loadRobots().catch(() => {}); }, 500);
setInterval(() => { if (S.loaded) loadMission().catch(() => {}); }, 2000);
loadAll().then(connect).catch((e) => {
  document.getElementById("phase").textContent = `error: ${e.message}`;
  setTimeout(() => location.reload(), 3000);
});
