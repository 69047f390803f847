// The c5xd dashboard: printer, queue, jobs, submission with boundary drawing, console and
// calibration, kept live by the daemon's server-sent events (GET /api/events).
"use strict";

const $ = id => document.getElementById(id);
const FINAL = ["done", "failed", "cancelled"], WAITING = ["queued", "slicing", "ready"];

// -- talking to the daemon ------------------------------------------------------------------
const params = new URLSearchParams(location.search);
const KEY_STORE = "c5xd.api_key";
if (params.get("api_key")) localStorage.setItem(KEY_STORE, params.get("api_key"));
const apiKey = params.get("api_key") || localStorage.getItem(KEY_STORE) || "";

// The daemon refused the key (or none was given): ask for one, keep it, start again with it.
function askForKey(message) {
  const form = $("key-form");
  if (!form.hidden) return;
  $("key-why").textContent = message;
  form.hidden = false;
  $("key-input").focus();
}

async function api(method, path, body) {
  const opts = {method, headers: apiKey ? {"X-Api-Key": apiKey} : {}};
  if (body instanceof FormData) opts.body = body;
  else if (body !== undefined) {
    opts.body = JSON.stringify(body);
    opts.headers["Content-Type"] = "application/json";
  }
  let resp, data;
  try {
    resp = await fetch(path, opts);
    conn.lastContact = Date.now();
    const type = resp.headers.get("Content-Type") || "";
    data = type.includes("json") ? await resp.json() : await resp.arrayBuffer();
  } catch (e) {
    // No answer at all (the daemon stopped, the network went): say so in words, never the
    // browser's "Failed to fetch", and let the connection banner take over.
    daemonLost();
    throw new Error(`No answer from the c5xd daemon (unreachable since ${clock(conn.daemonSince)}): ` +
                    `${method === "GET" ? "the page shows what it knew then" : "it may not have been done"}.`);
  }
  if (resp.status === 401) askForKey(data && data.error ? data.error.message : "an API key is required");
  if (!resp.ok) throw new Error(data && data.error ? data.error.message : `${method} ${path}: HTTP ${resp.status}`);
  return data;
}

// -- connection truth -----------------------------------------------------------------------
// What the page cannot reach it says plainly (a banner naming what is lost and since when),
// greys what it last knew and disables what cannot work; it recovers by itself.
// Each "since" says whose clock it is: the printer's loss is the daemon's record (the status's
// connection_since); the daemon's own loss can only be the page's last contact with it.
const conn = {daemon: "up", daemonSince: null, printerSince: null, timer: null, retry: null, lastContact: null};
const clock = t => t ? new Date(t).toLocaleTimeString() : "?";
const ago = (t, now = Date.now()) => { const s = Math.max(0, Math.round((now - t) / 1000)); return s < 90 ? `${s} s ago` : `${Math.round(s / 60)} min ago`; };

function daemonLost() {
  if (conn.daemon === "lost") return;
  conn.daemon = "lost";
  // the last answer or event (an open event stream counts until it broke), by the page's clock
  conn.daemonSince = conn.lastContact || Date.now();
  conn.away = conn.away || {since: conn.daemonSince};
  // ask again every 2 s; the event stream retries by itself as well
  conn.retry = setInterval(() => {
    fetch("/api/status", {headers: apiKey ? {"X-Api-Key": apiKey} : {}})
      .then(r => { if (r.status < 500) daemonBack(); }).catch(() => {});
  }, 2000);
  renderConnection();
}

function daemonBack(byEvents = false) {
  if (conn.daemon !== "lost") return;
  conn.daemon = "up";
  conn.daemonSince = null;
  clearInterval(conn.retry);
  // the API answers; the event stream may still be on its way back (its open says "live")
  if (!byEvents) { $("events-pill").textContent = "reconnecting…"; $("events-pill").className = "pill warn"; }
  // the "no answer" notices of the outage are over with it
  if ($("notice").textContent.startsWith("No answer from the c5xd daemon")) notice("");
  unlockControls();
  renderConnection();
  if (byEvents) return;   // the stream's open refreshes everything
  if (!events.src || events.src.readyState === EventSource.CLOSED) connectEvents();
  else refresh().catch(e => notice(e.message));
}

function printerSeen(s) {
  const lost = s.connection !== "connected";
  if (s._at === undefined) s._at = Date.now();   // when this status came: the daemon's "now" then
  if (lost && !conn.printerSince) conn.printerSince = Date.now();   // for a daemon that says nothing
  if (!lost) conn.printerSince = null;
}

// Controls are disabled while the daemon cannot be reached; the renderers set their own
// states again once it answers (the view buttons only move the picture: they stay).
const CONTROLS = "main button:not([data-view]), main input:not([data-view]), main select, #console-form button";
function lockControls() {
  for (const e of document.querySelectorAll(CONTROLS)) {
    if (!e.dataset.locked) { e.dataset.locked = e.disabled ? "was" : "1"; }
    e.disabled = true;
  }
}
function unlockControls() {
  for (const e of document.querySelectorAll("[data-locked]")) {
    e.disabled = e.dataset.locked === "was";
    delete e.dataset.locked;
  }
  redrawBoundary();
}

function renderConnection() {
  const lost = conn.daemon === "lost", s = state.printer;
  const printerLost = !lost && s && s.connection !== "connected";
  document.body.classList.toggle("daemon-lost", lost);
  document.body.classList.toggle("printer-lost", !!printerLost);
  const banner = $("conn-banner");
  banner.hidden = !lost && !printerLost;
  if (lost) {
    banner.replaceChildren(el("b", {}, "No connection to the c5xd daemon"),
      ` since ${clock(conn.daemonSince)} (this page's last contact with it, by this page's clock; ${ago(conn.daemonSince)}).` +
      " What you see is the last known state, greyed;" +
      " the controls are off until the daemon answers again. Trying again every 2 s…");
    const pill = $("printer-pill");
    pill.textContent = `printer unknown${s ? ` (last known: ${s.state})` : ""}`;
    pill.className = "pill bad";
    $("events-pill").textContent = "daemon lost";
    $("events-pill").className = "pill bad";
    for (const id of ["p-job-left", "j-print-left", "j-slice-left"]) if ($(id).textContent) $(id).textContent = "time left unknown";
    for (const id of ["p-job-ends", "j-print-ends"]) $(id).textContent = "";
    if (s) {
      $("p-connection").textContent = `unknown: the daemon is not answering (last known: ${s.connection})`;
      $("p-state").textContent = `unknown (last known: ${s.state})`;
    }
    lockControls();
  } else if (printerLost) {
    // the daemon's record of when the link went, and its clock for "ago" (its time at the
    // status, plus what has passed here since)
    const since = s.connection_since ? s.connection_since * 1000 : conn.printerSince;
    const now = s.connection_since ? s.time * 1000 + (Date.now() - s._at) : Date.now();
    banner.replaceChildren(el("b", {}, `The printer is not connected (${s.error || s.connection})`),
      ` — since ${clock(since)}${s.connection_since ? " by the daemon's clock" : " (first seen by this page)"} (${ago(since, now)}).` +
      " Its values are the last known," +
      " greyed; printing, console and calibration are off until it is back (Reconnect tries now).");
  }
  if ((lost || printerLost) && !conn.timer) conn.timer = setInterval(renderConnection, 1000);
  if (!lost && !printerLost && conn.timer) { clearInterval(conn.timer); conn.timer = null; }
}

function notice(text, kind = "error") {
  const n = $("notice");
  n.textContent = text;
  n.className = kind === "error" ? "" : "info";
  n.hidden = !text;
  clearTimeout(notice.timer);
  if (text) notice.timer = setTimeout(() => { n.hidden = true; }, kind === "error" ? 12000 : 4000);
}

// A button handler that reports the daemon's refusal instead of failing silently.
const act = fn => async (...a) => { try { await fn(...a); } catch (e) { notice(e.message); } };

function fmtTime(s) {
  if (s === null || s === undefined || !isFinite(s)) return "";
  s = Math.max(0, Math.round(s));
  const h = Math.floor(s / 3600), m = Math.floor(s / 60) % 60, sec = String(s % 60).padStart(2, "0");
  return (h ? `${h}:${String(m).padStart(2, "0")}` : `${m}`) + `:${sec} left`;
}

function setBar(prefix, fraction, left, finishAt) {
  const f = Math.max(0, Math.min(1, fraction || 0));
  $(prefix + "-bar").style.width = (f * 100).toFixed(1) + "%";
  $(prefix + "-pct").textContent = (f * 100).toFixed(1) + "%";
  $(prefix + "-left").textContent = fmtTime(left);
  const ends = $(prefix + "-ends");   // the finish as a clock time
  if (ends) ends.textContent = finishAt ? `· ends ${new Date(finishAt * 1000).toLocaleTimeString([], {hour: "2-digit", minute: "2-digit"})}` : "";
}

// The print's figures come from the daemon's one progress model (its time estimate, not the
// page's extrapolation): the latest of the printer's status and the print_progress events,
// shown alike in the printer card, the job panel and the queue.
function renderCardProgress() {
  const job = state.printer && state.printer.job, live = job && liveFigures(job.id);
  if (!live) return;
  setBar("p-job", live.progress, live.time_left, live.finish_at);
  if (live.time_left === null && live.estimate === "lines") $("p-job-left").textContent = "estimating time…";
}
function liveFigures(id) { const l = state.live; return l && l.id === id ? l : null; }
function setLive(id, f) {
  const old = state.live;
  if (old && old.id === id && old.at > f.at) return;   // an older report: keep the newer
  state.live = {id, progress: f.progress, time_left: f.time_left, finish_at: f.finish_at,
                estimate: f.estimate, at: f.at};
}

function el(tag, attrs = {}, ...children) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (k.startsWith("on")) e.addEventListener(k.slice(2), v);
    else if (k === "class") e.className = v;
    else e.setAttribute(k, v);
  }
  for (const c of children) e.append(c);
  return e;
}

// -- state ------------------------------------------------------------------------------------
const state = {printer: null, queue: null, jobs: new Map(), selected: null,
               sliceStart: new Map(), live: null, calibration: null};
window.c5x = state;  // for people poking around in the browser console, and for tests

// -- tabs -------------------------------------------------------------------------------------
function showTab(name) {
  for (const b of document.querySelectorAll(".tab")) b.classList.toggle("on", b.dataset.tab === name);
  for (const p of document.querySelectorAll(".panel")) p.hidden = p.id !== "tab-" + name;
  document.querySelector("main").dataset.tab = name;
  if (name === "console") consoleStream.open(); else consoleStream.close();
  if (name === "calibration") loadCalibration().catch(e => notice(e.message));
  (name === "new" ? drawView : jobView).draw();
}
for (const b of document.querySelectorAll(".tab")) b.addEventListener("click", () => showTab(b.dataset.tab));

// -- printer ----------------------------------------------------------------------------------
function renderPrinter(s) {
  state.printer = s;
  printerSeen(s);
  const pill = $("printer-pill");
  pill.textContent = `printer ${s.state}`;
  pill.className = "pill " + ({printing: "ok", idle: "ok", paused: "warn", pausing: "warn",
                                cancelling: "warn"}[s.state] || "bad");
  $("p-connection").textContent = s.connection + (s.error ? ` — ${s.error}` : "") + (s.simulated ? " (simulated)" : "");
  $("p-state").textContent = s.state;
  renderFirmware(s);
  renderHeaters(s);
  const letters = (s.axes || []).map(a => a.letter);
  const rotary = s.rotary || {};
  $("p-axes").replaceChildren(...(letters.length ? letters : Object.keys(s.position || {})).map(a => {
    let v = (s.position || {})[a];
    if (v === null || v === undefined) v = (state.lastPosition || {})[a];   // last known, greyed
    else (state.lastPosition = state.lastPosition || {})[a] = v;
    // a platter that turns for ever: its angle in [0, 360) and whole turns (the last known too)
    const turn = rotary[a] || ((s.position || {})[a] == null ? (state.lastRotary || {})[a] : null);
    if (rotary[a]) (state.lastRotary = state.lastRotary || {})[a] = rotary[a];
    const text = v === null || v === undefined ? "—"
      : turn ? `${(+turn.angle).toFixed(2)}° ${turn.turns >= 0 ? "+" : ""}${turn.turns} turns` : (+v).toFixed(2);
    return el("div", {}, el("b", {}, a), text);
  }));
  const job = s.job;
  $("p-job").hidden = !job;
  if (job) {
    $("p-job-name").textContent = `${job.name || job.id}: line ${job.line} / ${job.total_lines}`;
    setLive(job.id, {...job, at: s.time || 0});
    renderCardProgress();
  }
  const paused = s.state === "paused";
  // a pause or cancel is answered at once; the moves already planned run out first
  $("btn-pause").disabled = !job || paused || s.state === "pausing" || s.state === "cancelling";
  $("btn-resume").disabled = !job || !paused;
  $("btn-cancel").disabled = !job;
  const offline = s.connection !== "connected";
  $("btn-estop").disabled = offline;
  $("btn-connect").disabled = !!job;
  if (offline) for (const id of ["btn-pause", "btn-resume", "btn-cancel"]) $(id).disabled = true;
  $("console-input").disabled = $("console-form").querySelector("button").disabled = offline;
  for (const b of document.querySelectorAll("#cal-routines button")) b.disabled = offline;
  if (state.calRun) renderCalRun(state.calRun);
  renderConnection();
  renderQueue();
  if (state.selected) renderJob();
}

// What the connection kind adds (status.firmware): a Klipper printer's own state and message,
// the Moonraker it is reached through, and a print Klipper runs that is not a c5xd job (which
// holds the printer: nothing of ours starts into it). A serial printer has none: hidden.
function renderFirmware(s) {
  const fw = s.firmware;
  $("p-firmware-label").hidden = $("p-firmware").hidden = !fw;
  if (!fw) return;
  const ready = fw.state === "ready" && fw.moonraker_connected;
  const parts = [el("span", {class: "tag" + (ready ? "" : " heat"), "data-klipper": fw.state},
                    `Klipper ${fw.moonraker_connected ? fw.state : "unknown"}`)];
  // Klipper's first line (a shutdown's reason); the rest of its message on hover
  if (fw.moonraker_connected && fw.message)
    parts.push(el("span", {title: fw.message}, ` ${fw.message.split("\n")[0]}`));
  parts.push(el("div", {class: "muted"}, `via Moonraker ${fw.moonraker}` +
                (fw.moonraker_connected ? "" : " (not connected)")));
  if (fw.filename && ["printing", "paused"].includes(fw.print_state))
    parts.push(el("div", {"data-klipper-file": fw.filename}, s.job
      ? `${fw.print_state}: ${fw.filename}`
      : `Klipper is ${fw.print_state} ${fw.filename}, not a c5xd job: no job of ours starts until it ends`));
  $("p-firmware").replaceChildren(...parts);
}

// -- heaters: every one by its configured name, the tool in use marked, set and off (refused by
// the daemon while a job prints, so disabled here then), a graph of the last 10 minutes ---------
const HEAT = {history: new Map(), colours: ["#ff7a45", "#4aa3ff", "#b37feb", "#36cfc9"], drawn: 0};
state.heat = HEAT;
const heaterColour = (name, i) => name === "bed" ? "#3fbf6f" : HEAT.colours[i % HEAT.colours.length];
function renderHeaters(s) {
  const heaters = Object.entries(s.heaters || {});
  const deg = (v, d) => v === null || v === undefined ? "?" : (+v).toFixed(d);
  const now = Date.now() / 1000;   // the page's clock, as the graph's "now"
  for (const [name, h] of heaters) {   // the history: a sample a second at most, 10 minutes kept
    const list = HEAT.history.get(name) || [];
    if (h.actual !== null && (!list.length || now - list[list.length - 1][0] >= 1)) list.push([now, h.actual, h.target]);
    while (list.length && list[0][0] < now - 600) list.shift();
    HEAT.history.set(name, list);
  }
  const busy = !!s.job && s.state !== "paused", offline = s.connection !== "connected";
  const why = busy ? "a job is printing: pause it to change a heater" : offline ? "the printer is not connected" : "";
  const shown = JSON.stringify([heaters.map(([n, h]) => [n, h.tool]), s.tool, busy, offline]);
  if (renderHeaters.shown !== shown) {   // rebuilt only when its shape changes (inputs keep focus)
    renderHeaters.shown = shown;
    $("p-temps").replaceChildren(...heaters.map(([name, h], i) => {
      const input = el("input", {type: "number", min: "0", max: name === "bed" ? "150" : "350", step: "1",
                                 "aria-label": `${name} target, °C`, placeholder: "°C"});
      const set = target => act(async () => {
        if (!(target >= 0)) throw new Error(`Give ${name} a target in °C.`);
        renderPrinter((await api("POST", `/api/printer/heaters/${encodeURIComponent(name)}`, {target})).status);
      });
      return el("tr", {"data-heater": name},
        el("td", {}, el("span", {class: "swatch", style: `background:${heaterColour(name, i)}`}), name,
           h.tool !== null && h.tool === s.tool ? el("span", {class: "tag", title: "the tool in use"}, "in use") : ""),
        el("td", {class: "temp"}),
        el("td", {class: "set"}, input,
           el("button", {class: "set-btn", title: why || `set ${name}`, ...(why ? {disabled: ""} : {}),
                         onclick: e => set(+input.value)(e)}, "Set"),
           el("button", {class: "off-btn", title: why || `turn ${name} off`, ...(why ? {disabled: ""} : {}),
                         onclick: set(0)}, "Off")));
    }));
  }
  for (const [name, h] of heaters) {
    const row = document.querySelector(`#p-temps tr[data-heater="${CSS.escape(name)}"] td.temp`);
    if (!row) continue;
    const heating = h.target > 0 && h.actual !== null && h.actual < h.target - 2;
    const known = (HEAT.history.get(name) || []).slice(-1)[0];
    if (h.actual === null && known) {   // not reported (the printer is gone): the last known, said so
      row.replaceChildren(`${deg(known[1], 1)} / ${deg(known[2], 0)} °C (last known)`);
      continue;
    }
    row.replaceChildren(`${deg(h.actual, 1)} / ${deg(h.target, 0)} °C`,
      heating ? el("span", {class: "tag heat"}, "heating") : "");
  }
  if (now - HEAT.drawn >= 1) { HEAT.drawn = now; drawHeaterGraph(now); }
}

function drawHeaterGraph(now) {
  const c = $("heater-graph"), dpr = window.devicePixelRatio || 1;
  const w = c.clientWidth, h = c.clientHeight;
  if (!w || !h) return;
  if (c.width !== Math.round(w * dpr)) { c.width = Math.round(w * dpr); c.height = Math.round(h * dpr); }
  const g = c.getContext("2d");
  g.setTransform(dpr, 0, 0, dpr, 0, 0);
  g.clearRect(0, 0, w, h);
  let top = 50;
  for (const list of HEAT.history.values()) for (const [, a, t] of list) top = Math.max(top, a || 0, t || 0);
  top = Math.ceil(top / 50) * 50;
  const x = t => w - (now - t) / 600 * (w - 30), y = v => h - 14 - (v / top) * (h - 22);
  g.fillStyle = "#8d96a3"; g.font = "10px sans-serif";
  g.fillText(`${top} °C`, 2, 10); g.fillText("−10 min", 30, h - 2); g.fillText("now", w - 22, h - 2);
  [...HEAT.history.entries()].forEach(([name, list], i) => {
    g.strokeStyle = heaterColour(name, i);
    for (const [k, dash] of [[1, []], [2, [4, 3]]]) {   // actual solid, target dashed
      g.setLineDash(dash); g.beginPath();
      list.forEach((p, j) => { if (p[k] === null || p[k] === undefined) return; j ? g.lineTo(x(p[0]), y(p[k])) : g.moveTo(x(p[0]), y(p[k])); });
      if (list.length) { const last = list[list.length - 1]; if (last[k] !== null) g.lineTo(x(now), y(last[k])); }
      g.stroke();
    }
  });
  g.setLineDash([]);
}
// The daemon keeps the last 10 minutes itself (a sample every 2 s): a page opened or reloaded
// mid-print, or back after an outage, draws all of it. Its times are the daemon's clock, moved
// onto the page's (the graph's "now") by the difference at the answer; what the page sampled
// after the daemon's last sample stays.
async function loadHeaterHistory() {
  const h = await api("GET", "/api/printer/heaters/history");
  const shift = Date.now() / 1000 - h.now, last = h.time.length ? h.time[h.time.length - 1] + shift : -Infinity;
  for (const [name, cols] of Object.entries(h.heaters)) {
    const list = h.time.map((t, i) => [t + shift, cols.actual[i], cols.target[i]]).filter(p => p[1] !== null);
    HEAT.history.set(name, [...list, ...(HEAT.history.get(name) || []).filter(p => p[0] > last)]);
  }
  HEAT.loaded = h.time.length;
  if (state.printer) renderHeaters(state.printer);   // a heater not reported now: its last known
  drawHeaterGraph(Date.now() / 1000);
}
// the graph moves on even when no status comes (temperatures steady)
setInterval(() => { if (state.printer && conn.daemon !== "lost") drawHeaterGraph(Date.now() / 1000); }, 5000);

$("btn-pause").addEventListener("click", act(async () => { NOTE.pausedHere = Date.now(); renderPrinter(await api("POST", "/api/printer/pause")); }));
$("btn-resume").addEventListener("click", act(async () => renderPrinter(await api("POST", "/api/printer/resume"))));
$("btn-cancel").addEventListener("click", act(async () => {
  if (confirm("Cancel the print in progress?")) renderPrinter(await api("POST", "/api/printer/cancel"));
}));
$("btn-estop").addEventListener("click", act(async () => {
  if (confirm("Emergency stop: halt the printer now? The print fails.")) renderPrinter(await api("POST", "/api/printer/emergency_stop"));
}));
$("btn-connect").addEventListener("click", act(async () => renderPrinter(await api("POST", "/api/printer/connect"))));

// -- queue and job lists ----------------------------------------------------------------------
function renderQueue(q) {
  if (q) state.queue = q;
  q = state.queue;
  if (!q) return;
  $("q-state").textContent = q.state;
  $("q-state").className = "pill " + (q.state === "running" ? "ok" : "warn");
  $("q-reason").textContent = q.reason || "";
  // From the printer's status: the queue's own current_job is only as fresh as its last event.
  const pjob = state.printer && state.printer.job;
  const current = pjob && (state.jobs.get(pjob.id) || pjob);
  $("q-current").hidden = !current;
  if (current) $("q-current").replaceChildren("On the printer: ",
    el("a", {href: "#", onclick: e => { e.preventDefault(); selectJob(current.id); }}, current.name || current.id));
  $("btn-q-start").disabled = q.state === "running";
  $("btn-q-pause").disabled = q.state !== "running";
  const ids = q.jobs.map(j => j.id);
  const others = [...state.jobs.values()].filter(j => !ids.includes(j.id))
    .sort((a, b) => (b.updated || 0) - (a.updated || 0)).slice(0, 12);
  // Rebuilt only when something shown changed, so a button is not replaced under the pointer.
  const shown = JSON.stringify([state.selected, ids.map(id => [id, state.jobs.get(id) ? [state.jobs.get(id).name, jobStateText(state.jobs.get(id))] : 0]),
                                others.map(j => [j.id, j.name, jobStateText(j)])]);
  if (shown === renderQueue.shown) return;
  renderQueue.shown = shown;
  $("q-list").replaceChildren(...ids.map((id, i) => {
    const job = state.jobs.get(id) || q.jobs[i];
    const move = async d => {
      const order = ids.slice();
      [order[i], order[i + d]] = [order[i + d], order[i]];
      await api("PUT", "/api/queue/order", {jobs: order});
    };
    return el("li", {class: id === state.selected ? "selected" : "", "data-id": id},
      el("span", {class: "name", onclick: () => selectJob(id)}, `${i + 1}. ${job.name || id}`),
      el("span", {class: "pill"}, jobStateText(job)),
      el("button", {title: "earlier", "aria-label": "move up", onclick: act(() => move(-1)), ...(i ? {} : {disabled: ""})}, "↑"),
      el("button", {title: "later", "aria-label": "move down", onclick: act(() => move(1)), ...(i < ids.length - 1 ? {} : {disabled: ""})}, "↓"),
      el("button", {title: "remove", "aria-label": "remove", onclick: act(() => removeJob(id))}, "✕"));
  }));
  if (!ids.length) $("q-list").replaceChildren(el("li", {class: "muted"}, "No job waiting."));
  $("recent-list").replaceChildren(...others.map(job => el("li",
    {class: job.id === state.selected ? "selected" : "", "data-id": job.id},
    el("span", {class: "name", onclick: () => selectJob(job.id)}, job.name || job.id),
    el("span", {class: "pill"}, jobStateText(job)))));
}

function jobStateText(job) {
  const p = job.progress || {};
  if (job.stored) return "stored";
  if (job.state === "slicing") return `slicing ${Math.round((p.slicing || 0) * 100)}%`;
  const live = liveFigures(job.id);
  if (job.state === "printing" || job.state === "paused") return `${job.state} ${((live ? live.progress : p.fraction) * 100 || 0).toFixed(1)}%`;
  return job.state;
}

async function removeJob(id) {
  const job = state.jobs.get(id);
  if (!confirm(`Remove job ${job ? job.name : id} and its files?`)) return;
  await api("DELETE", `/api/jobs/${id}`);
}

// The answers are not drawn: a start answers before the job it starts has left the queue, so
// the queue_changed events that follow are the truth.
$("btn-q-start").addEventListener("click", act(() => api("POST", "/api/queue/start")));
$("btn-q-pause").addEventListener("click", act(() => api("POST", "/api/queue/pause")));

// -- one job: detail, preview, report ---------------------------------------------------------
const jobView = new C5XView.View3D($("job-canvas"));
let preview = {id: null, mesh: false, toolpath: false, revision: null};

function selectJob(id) {
  state.selected = id;
  showTab("job");
  renderJob();
  renderQueue();
}

function renderJob() {
  const job = state.jobs.get(state.selected);
  $("j-body").hidden = !job;
  if (!job) {
    $("j-title").textContent = "No job selected: pick one in the queue, or submit a new job";
    document.querySelector("#tab-job .viewwrap").hidden = true;
    renderReport(null);
    return;
  }
  $("j-title").textContent = `${job.name || job.id} (${job.kind})`;
  $("j-state").textContent = job.state;
  $("j-state").className = "pill " + ({done: "ok", failed: "bad", cancelled: "warn"}[job.state] || "");
  $("j-reason").textContent = job.reason || "";
  const p = job.progress || {};
  const sliced = job.kind === "gcode" || job.files.toolpath ? 1 : (p.slicing || 0);
  let sliceLeft = null;
  if (job.state === "slicing" && p.slicing > 0.02 && state.sliceStart.has(job.id)) {
    // The daemon reports slicing as a fraction: extrapolate the time left from the rate so far.
    const spent = (Date.now() - state.sliceStart.get(job.id)) / 1000;
    sliceLeft = spent * (1 - p.slicing) / p.slicing;
  }
  setBar("j-slice", sliced, sliceLeft);
  const printing = job.state === "printing" || job.state === "paused";
  const live = printing ? liveFigures(job.id) : null;
  setBar("j-print", live ? live.progress : p.fraction, live ? live.time_left : null, live ? live.finish_at : null);
  // Review, then print: a waiting job (a stored upload too) prints when someone asks for it;
  // one still slicing is asked for now and prints once it is sliced.
  $("btn-j-start").hidden = !WAITING.includes(job.state);
  $("btn-j-start").textContent = job.state === "ready" ? "Print" : "Print when sliced";
  $("btn-j-register").hidden = job.kind !== "conformal" || !["ready", "done", "failed", "cancelled"].includes(job.state)
    || !job.files.gcode;
  $("btn-j-cancel").disabled = FINAL.includes(job.state);
  $("btn-j-remove").disabled = printing;
  for (const [id, file] of [["j-gcode", job.files.gcode], ["j-export", `/api/jobs/${job.id}/export`]]) {
    const a = $(id);
    a.hidden = !file;
    if (file) a.href = file + (apiKey ? `?api_key=${encodeURIComponent(apiKey)}` : "");
  }
  renderReport(job.report, job.kind);
  document.querySelector("#tab-job .viewwrap").hidden = job.kind !== "conformal" && !job.files.gcode;
  loadPreview(job).catch(e => notice(`preview: ${e.message}`));
}

$("btn-j-cancel").addEventListener("click", act(async () => {
  onJob(await api("POST", `/api/jobs/${state.selected}/cancel`));
}));
$("btn-j-remove").addEventListener("click", act(() => removeJob(state.selected)));
$("btn-j-start").addEventListener("click", act(async () => {
  onJob(await api("POST", `/api/jobs/${state.selected}/start`));
}));
$("btn-j-register").addEventListener("click", act(async () => {
  const id = state.selected;
  notice("Probing the part…", "info");
  const r = await api("POST", `/api/jobs/${id}/register`);
  notice(`Registered: ${r.registration.probes} probes, shift ${num(r.registration.shift_mm, 3)} mm, ` +
         `tilt ${num(r.registration.rotation_deg, 3)}°.`, "info");
  onJob(await api("GET", `/api/jobs/${id}`));
}));

// -- apps asking for a key (OctoPrint's application keys: Home Assistant, Cura, ...) ------------
function renderApps(keys) {
  const list = keys || [];
  $("apps-card").hidden = !list.length;
  $("apps-list").replaceChildren(...list.map(k => el("li", {"data-id": k.id},
    el("span", {class: "name"}, `${k.app}${k.user ? ` (${k.user})` : ""}`),
    el("button", {class: "revoke", onclick: act(async () => {
      if (confirm(`Revoke ${k.app}'s key? It will have to ask again.`))
        renderApps((await api("DELETE", `/api/c5xd/appkeys/keys/${k.id}`)).keys);
    })}, "Revoke"))));
}

function renderAppKeys(requests, keys) {
  if (keys) renderApps(keys);
  const list = requests || [];
  $("appkeys-card").hidden = !list.length;
  const decide = (id, decision) => act(async () => {
    const answer = await api("POST", `/api/c5xd/appkeys/requests/${id}`, {decision});
    renderAppKeys(answer.requests, answer.keys);
  });
  $("appkeys-list").replaceChildren(...list.map(r => el("li", {"data-id": r.id},
    el("span", {class: "name"}, `${r.app} asks for access —`),
    el("span", {class: "muted"}, `(from ${r.remote}${r.user ? `, for ${r.user}` : ""})`),
    el("button", {class: "allow", onclick: decide(r.id, true)}, "Allow"),
    el("button", {class: "deny danger", onclick: decide(r.id, false)}, "Deny"))));
}

async function loadPreview(job) {
  // a registration slices the job again on the part as probed: a new tool-path to draw
  const registered = job.report?.registration?.time ?? null;
  if (preview.id !== job.id || preview.revision !== job.revision || preview.registered !== registered) {
    preview = {id: job.id, mesh: false, toolpath: false, revision: job.revision, registered};
    $("j-placement").textContent = "";
    jobView.clearMesh();
    $("j-legend").hidden = true;
    $("j-devlegend").hidden = true;
  }
  const printing = job.state === "printing" || job.state === "paused";
  if (job.kind !== "conformal") {
    // a G-code job: its G-code replayed by the daemon through forward kinematics
    if (!preview.toolpath && job.files.gcode) {
      preview.toolpath = true;
      preview.replay = await api("GET", `/api/jobs/${job.id}/paths.json`);
      if (preview.id === job.id) jobView.setToolpath(preview.replay);
    }
    showPrinted(job);
    await loadPlacement(job);
    return;
  }
  // a job that went by printing unseen (a short one) is drawn as printed when done
  if ((printing || job.state === "done") && !preview.replay && !preview.replayAsked && job.files.gcode) {
    preview.replayAsked = true;   // for the printed-so-far overlay
    api("GET", `/api/jobs/${job.id}/paths.json`).then(r => { if (preview.id === job.id) { preview.replay = r; showPrinted(job); } })
      .catch(e => notice(`preview: ${e.message}`));
  }
  if (!preview.mesh) {
    preview.mesh = true;
    jobView.setMesh(C5XView.parseSTL(await api("GET", `/api/jobs/${job.id}/mesh.stl`)));
    if (job.files.boundary) {
      const b = await api("GET", job.files.boundary);
      showLoops(jobView, "boundary", b.boundaries);
    }
  }
  if (!preview.toolpath && job.files.toolpath) {
    preview.toolpath = true;
    const range = jobView.setToolpath(await api("GET", job.files.toolpath));
    $("j-wmin").textContent = range.min.toFixed(2);
    $("j-wmax").textContent = range.max.toFixed(2);
    $("j-legend").hidden = false;
  }
  if (!preview.deviation && job.files.registration) {
    preview.deviation = true;
    showDeviation(await api("GET", job.files.registration));
  }
  showPrinted(job);
  await loadPlacement(job);
}

// The part as probed (GET files/registration): the mesh coloured by how far the real surface
// lies off it along its normals (blue in, red out, white on it), and the probed points as
// dots in the same colours, so what the part really is shows before the layer prints.
function showDeviation(reg) {
  const faces = reg.face_deviation_mm || [], dev = reg.deviation_mm || [];
  const span = Math.max(1e-3, ...faces.map(Math.abs), ...dev.filter(v => v !== null).map(Math.abs));
  jobView.setMeshColours(faces.map(v => devColour(v / span)));
  const pts = reg.points.map((p, i) => [p, dev[i]]).filter(([p]) => p && p[0] !== null);
  jobView.setLines("probes", [pts.map(([p]) => p)], [pts.map(([, v]) => devColour((v || 0) / span))],
                   {points: true, size: 9, over: true});
  $("j-devmin").textContent = (-span).toFixed(3);
  $("j-devmax").textContent = "+" + span.toFixed(3);
  $("j-devlegend").hidden = false;
}
function devColour(t) {   // -1 blue, 0 white, +1 red (the legend's ramp)
  t = Math.max(-1, Math.min(1, t));
  const w = [0.92, 0.92, 0.92], end = t < 0 ? [0.16, 0.35, 0.86] : [0.86, 0.2, 0.16], f = Math.abs(t);
  return [0, 1, 2].map(i => w[i] + (end[i] - w[i]) * f);
}

// Where the part sits on the platter (the daemon resolves the job's placement: identity, auto,
// machine, base or a matrix): the view draws the platter and the part on it, in the platter's
// frame, or the part alone in its own frame (the checkbox). The daemon resolves auto, machine
// and base before the slice as the slicer will; one it cannot comes with its reason.
async function loadPlacement(job) {
  const key = `${job.id}:${job.revision}:${job.state}`;
  if (preview.placementKey === key || (preview.placement && preview.placement.resolved)) return;
  preview.placementKey = key;
  const placed = await api("GET", `/api/jobs/${job.id}/placement`);
  if (preview.id !== job.id) return;
  preview.placement = placed;
  showPlacement();
}
const PLACEMENTS = {identity: "the part is drawn in the platter's frame as it is", auto: "on its lowest flat face, centred on B",
                    machine: "where a 3-axis slicer placed it", base: "onto what the base G-code printed",
                    matrix: "by the job's 4x4 matrix"};
function showPlacement() {
  const placed = preview.placement, on = $("j-platter").checked;
  if (!placed) return;
  jobView.setPlatter(placed.platter, placed.matrix, on && placed.resolved);
  const p = placed.platter;
  $("j-placement").textContent = !p ? "" : !placed.resolved
    ? `Placement ${placed.how}: ${placed.reason || "not resolved"}. The part is shown in its own frame.`
    : on ? `On the platter (⌀${p.diameter} mm, ${p.thickness} mm thick; the B axis in yellow). Placement: ${placed.how} — ${PLACEMENTS[placed.how] || ""}.`
      : "The part in its own frame (the platter hidden).";
}
$("j-platter").addEventListener("change", showPlacement);

// During a print, the part of the path already printed is drawn over it in white (the line
// the printer acknowledged, on the replayed G-code), at most once a second.
function showPrinted(job) {
  const live = state.printer && state.printer.job;
  if (!preview.replay || preview.id !== job.id) return;
  // a done job is printed whole, whatever the printer's last status said of it: that status
  // (its job still named, a line short of the end) can reach the page after the job's "done"
  const line = job.state === "done" ? Infinity : (live && live.id === job.id ? live.file_line : null);
  if (line === null) { if (jobView.layers.printed) jobView.clearLines("printed"); return; }
  if (preview.printedLine === line || Date.now() - (preview.printedAt || 0) < 1000 && line !== Infinity) return;
  preview.printedLine = line; preview.printedAt = Date.now();
  preview.printedPoints = jobView.setPrinted(preview.replay, line);
}

// The report's figures a person looks at first; the rest is in the JSON below it.
const REPORT_ROWS = [
  ["Coverage", r => pct(r.slicing?.coverage)],
  ["Double coverage", r => pct(r.slicing?.double_coverage)],
  ["Paths / points", r => r.slicing && `${r.slicing.paths} / ${r.slicing.points}`],
  ["Extrusion length", r => num(r.slicing?.extrusion_length_mm, 0, " mm")],
  ["Region area", r => num(r.slicing?.region_area_mm2, 0, " mm²")],
  ["Spacing median / max", r => r.slicing?.spacing_mm && `${num(r.slicing.spacing_mm.median, 3)} / ${num(r.slicing.spacing_mm.max, 3)} mm`],
  ["Width min / median / max", r => r.slicing?.widths_mm && `${num(r.slicing.widths_mm.min, 3)} / ${num(r.slicing.widths_mm.median, 3)} / ${num(r.slicing.widths_mm.max, 3)} mm`],
  ["At max width", r => pct(r.slicing?.widths_mm?.share_at_max)],
  ["Compensation", r => r.slicing?.compensation],
  // the firmware planner's time for the whole file (kinematics/motion.py), what the header says
  ["Print time", r => r.gcode?.time_s !== undefined && fmtTime(r.gcode.time_s).replace(" left", "")],
  ["Filament", r => num(r.gcode?.filament_mm, 1, " mm")],
  ["Collision", r => r.gcode?.collision && (r.gcode.collision.first ? `at ${JSON.stringify(r.gcode.collision.first)}` : "none found")],
  ["Warnings", r => r.gcode?.warnings && (r.gcode.warnings.join("; ") || "none")],
  ["Registration", r => r.registration && `${r.registration.probes} probes in ${num(r.registration.probe_seconds, 1, " s")}` +
    `${r.registration.reused ? " (reused)" : ""}: shift ${num(r.registration.shift_mm, 3, " mm")}, ` +
    `tilt ${num(r.registration.rotation_deg, 3, "°")}, deviation up to ${num(r.registration.deviation_max_mm, 3, " mm")}, ` +
    `fit rms ${num(r.registration.loo_rms_mm ?? r.registration.rms_mm, 4, " mm")}`],
];
const pct = v => (v === undefined || v === null) ? null : (v * 100).toFixed(2) + " %";
const num = (v, d, unit = "") => (v === undefined || v === null) ? null : (+v).toFixed(d) + unit;

function renderReport(report, kind) {
  const rows = report ? REPORT_ROWS.map(([k, f]) => [k, f(report)]).filter(([, v]) => v) : [];
  $("j-report").replaceChildren(...(rows.length ? rows.map(([k, v]) => el("tr", {}, el("td", {}, k), el("td", {}, String(v))))
    : [el("tr", {}, el("td", {}, "—"), el("td", {}, kind === "gcode" ? "none for a G-code job" : "available once the job is sliced"))]));
  $("j-report-json").textContent = report ? JSON.stringify(report, null, 1) : "";
}

function showLoops(view, name, loops, points = false) {
  const colour = i => i === 0 ? [1, 0.35, 0.2] : [0.3, 0.8, 1];
  // drawn over everything: a boundary stays visible above the beads that lie on it
  view.setLines(name, loops, loops.map((l, i) => l.map(() => colour(i))), points ? {points: true, size: 7, over: true} : {closed: true, over: true});
}

// -- new job: upload, drawing the boundary on the part ----------------------------------------
const drawView = new C5XView.View3D($("draw-canvas"));
const drawing = {loops: [[]], normals: [[]], on: false, meshLoaded: false};
state.drawing = drawing;
state.views = {job: jobView, draw: drawView};

function kind() { return document.querySelector("input[name=kind]:checked").value; }
for (const r of document.querySelectorAll("input[name=kind]")) r.addEventListener("change", () => {
  $("f-conformal").hidden = kind() !== "conformal";
  $("f-gcodebox").hidden = kind() !== "gcode";
});

$("f-mesh").addEventListener("change", act(async () => {
  const file = $("f-mesh").files[0];
  drawing.meshLoaded = false;
  drawView.clearMesh();
  if (!file) return;
  if (!/\.stl$/i.test(file.name)) {
    $("draw-status").textContent = "Drawing on the part needs an STL mesh; use a boundary file for other formats.";
    return;
  }
  drawView.setMesh(C5XView.parseSTL(await file.arrayBuffer()));
  drawing.meshLoaded = true;
  if ($("f-boundary").files[0]) $("f-boundary").dispatchEvent(new Event("change"));   // drawn again
  redrawBoundary();
}));

// A boundary chosen as a file is drawn on the part too (over the surface), before submitting.
$("f-boundary").addEventListener("change", act(async () => {
  const file = $("f-boundary").files[0];
  drawView.clearLines("boundary-file");
  if (!file) return;
  let loops;
  try { loops = JSON.parse(await file.text()).boundaries; } catch (e) { loops = null; }
  if (!Array.isArray(loops) || !loops.length) throw new Error(`${file.name}: not a boundary file ({"boundaries": [[[x, y, z], ...], ...]})`);
  showLoops(drawView, "boundary-file", loops);
  $("draw-status").textContent = `Boundary file ${file.name}: ${loops.length} loop(s), drawn on the part.`;
}));

function setDrawing(on) {
  drawing.on = on && drawing.meshLoaded;
  $("btn-draw").classList.toggle("on", drawing.on);
  $("btn-draw").textContent = drawing.on ? "Stop drawing" : "Draw boundary";
  drawView.onPick = drawing.on ? (p, n) => {
    drawing.loops[drawing.loops.length - 1].push(p.map(v => +v.toFixed(4)));
    drawing.normals[drawing.normals.length - 1].push(n);
    redrawBoundary();
  } : null;
}

function drawnLoops() { return drawing.loops.filter(l => l.length >= 3); }

function redrawBoundary() {
  const loops = drawing.loops.filter(l => l.length);
  if (loops.length) {
    // Each edge laid onto the surface, so the loop shows where it will cut the part.
    const draped = drawing.loops.map((loop, li) => loop.flatMap((p, i) => {
      const j = (i + 1) % loop.length, ns = drawing.normals[li];
      return loop.length > 1 ? drawView.drape(p, loop[j], ns[i], ns[j]).slice(0, -1) : [p];
    })).filter(l => l.length);
    showLoops(drawView, "boundary", draped, false);
    showLoops(drawView, "boundary-pts", loops, true);
  } else { drawView.clearLines("boundary"); drawView.clearLines("boundary-pts"); }
  const [outer, ...holes] = drawing.loops;
  $("draw-status").textContent = !outer.length && !holes.length ? (drawing.on ? "Click on the part to place the outer loop's points." : "No boundary drawn.")
    : `Outer loop: ${outer.length} point(s)` + (holes.length ? `; holes: ${holes.map(h => h.length).join(", ")} point(s)` : "")
      + (outer.length < 3 ? " — the outer loop needs at least 3." : "");
  $("btn-hole").disabled = drawing.loops[drawing.loops.length - 1].length < 3;
  $("btn-undo").disabled = !outer.length;
}

$("btn-draw").addEventListener("click", () => {
  if (!drawing.meshLoaded) { notice("Choose an STL mesh first: its part appears above to draw on."); return; }
  setDrawing(!drawing.on);
  redrawBoundary();
});
$("btn-hole").addEventListener("click", () => { drawing.loops.push([]); drawing.normals.push([]); setDrawing(true); redrawBoundary(); });
$("btn-undo").addEventListener("click", () => {
  const loops = drawing.loops;
  if (!loops[loops.length - 1].length && loops.length > 1) { loops.pop(); drawing.normals.pop(); }
  loops[loops.length - 1].pop();
  drawing.normals[drawing.normals.length - 1].pop();
  redrawBoundary();
});
$("btn-clear").addEventListener("click", () => { drawing.loops = [[]]; drawing.normals = [[]]; redrawBoundary(); });

// A refusal, the page's or the daemon's (its 400 message as it is), is said beside the button.
$("job-form").addEventListener("submit", act(async e => {
  e.preventDefault();
  try { await submitJob(); } catch (err) { $("f-result").textContent = err.message; throw err; }
}));
async function submitJob() {
  const form = new FormData();
  const name = $("f-name").value.trim();
  if (name) form.append("name", name);
  if (kind() === "gcode") {
    const g = $("f-gcode").files[0];
    if (!g) throw new Error("Choose a G-code file.");
    form.append("gcode", g, g.name);
  } else {
    const mesh = $("f-mesh").files[0];
    if (!mesh) throw new Error("Choose a mesh file.");
    form.append("mesh", mesh, mesh.name);
    const file = $("f-boundary").files[0], loops = drawnLoops();
    if (loops.length && drawing.loops[0].length >= 3) {
      form.append("boundary", new Blob([JSON.stringify({boundaries: loops})], {type: "application/json"}), "drawn-boundary.json");
    } else if (file) {
      form.append("boundary", file, file.name);
    } else {
      throw new Error("Give a boundary: choose a boundary file, or draw one on the part (3 points at least).");
    }
    form.append("settings", JSON.stringify(jobSettings()));
    const base = $("f-base").files[0];
    if (base) form.append("base", base, base.name);
  }
  $("btn-submit").disabled = true;
  $("f-result").textContent = "Uploading and checking…";
  try {
    const job = await api("POST", "/api/jobs", form);
    onJob(job);
    $("f-result").textContent = `Job ${job.id} accepted (${job.state}).`;
    notice(`Job ${job.name} accepted.`, "info");
    setDrawing(false);
    selectJob(job.id);
  } finally {
    $("btn-submit").disabled = false;
  }
}

// The settings part, as the daemon takes it (slicing/settings.py): what the form leaves at its
// default is not sent; lists per layer replace the single angle and pattern. The daemon checks
// the rest (a tool or material the machine lacks, a placement base without a base G-code) and
// its 400 message is shown as it is.
function jobSettings() {
  const out = {pattern: $("f-pattern").value, width: +$("f-width").value, layer_height: +$("f-layer").value,
               speed: +$("f-speed").value, angle: +$("f-angle").value, compensation: $("f-comp").checked};
  const layers = $("f-layers").value.trim();
  if (layers !== "" && +layers !== 1) {
    if (!Number.isInteger(+layers)) throw new Error(`Layers: ${JSON.stringify(layers)} is not a whole number.`);
    out.layers = +layers;
  }
  const list = id => $(id).value.split(/[,\s]+/).filter(Boolean);
  const angles = list("f-angles");
  if (angles.length) {
    const bad = angles.find(a => !isFinite(+a));
    if (bad !== undefined) throw new Error(`Angles per layer: ${JSON.stringify(bad)} is not a number of degrees (e.g. 0,90).`);
    out.angles = angles.map(Number);
    delete out.angle;
  }
  const patterns = list("f-patterns");
  if (patterns.length) { out.patterns = patterns; delete out.pattern; }
  for (const [key, id] of [["tool", "f-tool"], ["material", "f-material"], ["placement", "f-placement"],
                           ["registration", "f-registration"]])
    if ($(id).value) out[key] = $(id).value;
  return out;
}

// The machine's tools that print and its materials, for the job form (GET /api/c5xd/machine).
async function loadMachine() {
  const m = await api("GET", "/api/c5xd/machine");
  state.machine = m;
  const keep = id => $(id).value;
  const tool = keep("f-tool"), material = keep("f-material");
  $("f-tool").replaceChildren(el("option", {value: ""}, `the machine's (${m.conformal_tool || "default"})`),
    ...m.tools.filter(t => t.prints).map(t => el("option", {value: t.name},
      [t.name, t.nozzle_diameter && `${t.nozzle_diameter} mm`, t.material].filter(Boolean).join(" · "))));
  $("f-material").replaceChildren(el("option", {value: ""}, "the tool's"),
    ...m.materials.map(name => el("option", {value: name}, name)));
  $("f-tool").value = tool; $("f-material").value = material;
}

// -- console ----------------------------------------------------------------------------------
// While printing the daemon streams thousands of lines a second: they go into bounded rings
// (the last 1,000 lines shown), drawn at most once a frame, and only the rows in view exist in
// the page. The daemon tags each line (source: user, job, poll, daemon, firmware); its own
// polling is hidden unless asked for.
const CON = {max: 1000, rowH: 16, seq: 0, rings: {main: [], poll: []}, list: [], dirty: false,
             frame: 0, follow: true, dropped: 0, received: 0};
state.console = CON;
function consoleAdd(d) {
  const ring = d.source === "poll" ? CON.rings.poll : CON.rings.main;
  ring.push({n: ++CON.seq, dir: d.direction, line: d.line, source: d.source || "firmware"});
  if (ring.length > CON.max * 1.5) ring.splice(0, ring.length - CON.max);   // amortised trim
  CON.received++;
  CON.dirty = true;
  if (!CON.frame) CON.frame = requestAnimationFrame(consoleRender);
}
function consoleVisible() {
  const job = $("con-job").checked, poll = $("con-poll").checked;
  const main = CON.rings.main.filter(e => job || e.source !== "job");
  const polls = poll ? CON.rings.poll : [];
  const out = [];   // the two rings merged in arrival order, the last 1,000
  let i = main.length - 1, j = polls.length - 1;
  while (out.length < CON.max && (i >= 0 || j >= 0)) {
    out.push(j < 0 || (i >= 0 && main[i].n > polls[j].n) ? main[i--] : polls[j--]);
  }
  return out.reverse();
}
function consoleRender() {
  CON.frame = 0;
  const log = $("console-log"), rows = $("console-rows");
  if (CON.dirty) { CON.list = consoleVisible(); CON.dirty = false; }
  const list = CON.list, h = CON.rowH;
  // the scroll height is the whole list's; the rows drawn are those in view
  $("console-spacer").style.height = list.length * h + "px";
  if (CON.follow) log.scrollTop = log.scrollHeight;
  const first = Math.max(0, Math.floor(log.scrollTop / h) - 4);
  const count = Math.min(list.length - first, Math.ceil(log.clientHeight / h) + 8);
  rows.style.transform = `translateY(${first * h}px)`;
  while (rows.children.length < count) rows.append(document.createElement("div"));
  while (rows.children.length > count) rows.lastChild.remove();
  for (let k = 0; k < count; k++) {
    const e = list[first + k], row = rows.children[k];
    const text = `${e.dir === "send" ? "›" : "‹"} ${e.line}\n`;
    if (row.textContent !== text) row.textContent = text;
    if (row.className !== e.source) row.className = e.source;
  }
  $("con-count").textContent = `${list.length} line(s) shown` + (CON.dropped ? `, ${CON.dropped} skipped by the stream` : "");
}
function consoleRedraw() { CON.dirty = true; if (!CON.frame) CON.frame = requestAnimationFrame(consoleRender); }
$("console-log").addEventListener("scroll", () => {
  const log = $("console-log");
  CON.follow = log.scrollTop + log.clientHeight >= log.scrollHeight - 2 * CON.rowH;
  if (!CON.frame) CON.frame = requestAnimationFrame(consoleRender);
});
for (const id of ["con-job", "con-poll"]) $(id).addEventListener("change", consoleRedraw);
$("btn-con-clear").addEventListener("click", () => { CON.rings = {main: [], poll: []}; CON.follow = true; consoleRedraw(); });
// Console lines can run to thousands a second while printing: subscribed only while shown.
const consoleStream = {
  src: null,
  open() {
    if (this.src) return;
    // the daemon gathers up to 50 ms of lines into one event: [direction, source, line] each
    this.src = new EventSource(eventsURL("console_lines"));
    this.src.addEventListener("console_lines", e => {
      const m = JSON.parse(e.data);
      CON.dropped = m.dropped || 0;
      for (const [direction, source, line] of m.data.lines) consoleAdd({direction, source, line});
    });
    consoleRedraw();
  },
  close() { if (this.src) { this.src.close(); this.src = null; } },
};
// Command history, kept in this browser: ↑ and ↓ walk it, as in a terminal.
const HISTORY_KEY = "c5xd.console_history";
const history = (() => { try { return JSON.parse(localStorage.getItem(HISTORY_KEY)) || []; } catch { return []; } })();
let historyAt = history.length;
$("console-input").addEventListener("keydown", e => {
  if (e.key !== "ArrowUp" && e.key !== "ArrowDown") return;
  e.preventDefault();
  historyAt = Math.max(0, Math.min(history.length, historyAt + (e.key === "ArrowUp" ? -1 : 1)));
  $("console-input").value = history[historyAt] || "";
});
$("console-form").addEventListener("submit", act(async e => {
  e.preventDefault();
  const command = $("console-input").value;
  if (!command.trim()) return;
  if (history[history.length - 1] !== command) history.push(command);
  history.splice(0, Math.max(0, history.length - 100));
  localStorage.setItem(HISTORY_KEY, JSON.stringify(history));
  historyAt = history.length;
  // cleared as it is sent, as a terminal does (the console stream may show it before the
  // answer comes); given back if the daemon refuses it, to be corrected
  $("console-input").value = "";
  let answer;
  try { answer = await api("POST", "/api/printer/gcode", {command}); }
  catch (err) { if (!$("console-input").value) $("console-input").value = command; throw err; }
  // the console stream shows the command once, and its answer; without it, the answer here
  if (!consoleStream.src) {
    answer.command.forEach(c => consoleAdd({direction: "send", line: c, source: "user"}));
    answer.response.forEach(r => consoleAdd({direction: "recv", line: r, source: "user"}));
  }
}));

// -- calibration ------------------------------------------------------------------------------
const fmtList = v => v.map(x => typeof x === "number" ? +x.toFixed(6) : JSON.stringify(x)).join(", ");
function flat(obj, prefix = "") {
  if (Array.isArray(obj)) return [[prefix || `${obj.length} value(s), mm`, fmtList(obj)]];
  if (obj === null || typeof obj !== "object") return [[prefix || "value", obj]];
  return Object.entries(obj).flatMap(([k, v]) =>
    v !== null && typeof v === "object" && !Array.isArray(v) ? flat(v, prefix + k + ".")
      : [[prefix + k, Array.isArray(v) ? fmtList(v) : v]]);
}
function kvRows(table, obj) {
  const rows = obj === null || obj === undefined ? [] : flat(obj);
  $(table).replaceChildren(...(rows.length ? rows.map(([k, v]) => el("tr", {}, el("td", {}, k),
    el("td", {}, typeof v === "number" ? String(+v.toFixed(6)) : String(v))))
    : [el("tr", {}, el("td", {}, "—"), el("td", {}, "none"))]));
}

// A probe routine under way: its progress (probes and commands so far, the one running), the
// printer shown as calibrating, and a Stop (the daemon sends nothing after the current command
// and lifts the probe clear; nothing is stored).
function renderCalRun(run) {
  state.calRun = run;
  $("cal-running").hidden = !run;
  if (run) {
    const secs = Math.round(run.elapsed + (Date.now() / 1000 - (run.seenAt || Date.now() / 1000)));
    $("cal-running-text").textContent = `${run.stopping ? "Stopping" : "Running"} ${run.routine}: ` +
      `${run.probes} probe(s), ${run.commands} command(s), ${Math.floor(secs / 60)}:${String(secs % 60).padStart(2, "0")}` +
      (run.command ? ` — ${run.command}` : "");
    $("btn-cal-stop").disabled = run.stopping;
  }
  for (const b of document.querySelectorAll("#cal-routines button")) b.disabled = !!run || (state.printer && state.printer.connection !== "connected");
  if (state.printer) {
    $("p-state").textContent = run ? `calibrating (${run.routine})` : state.printer.state;
    $("printer-pill").textContent = `printer ${run ? "calibrating" : state.printer.state}`;
    if (run) $("printer-pill").className = "pill warn";
  }
}
$("btn-cal-stop").addEventListener("click", act(async () => renderCalRun((await api("POST", "/api/calibration/stop")).running)));

async function loadCalibration() {
  const [cal, routines] = await Promise.all([api("GET", "/api/calibration"), api("GET", "/api/calibration/routines")]);
  state.calibration = cal;
  const cur = cal.current;
  renderCalRun(cal.running);
  const fit = cur && cur.details && typeof cur.details.rms === "number"
    ? `; fit rms ${cur.details.rms.toPrecision(3)} mm, worst ${(+cur.details.max_abs).toPrecision(3)} mm` : "";
  $("cal-current").textContent = cur ? `Current: #${cur.id}, ${cur.method}, ${new Date(cur.time * 1000).toLocaleString()}${fit}`
    : "No calibration stored: jobs are sliced with the machine file's nominal offsets.";
  kvRows("cal-offsets", cur && cur.offsets);
  kvRows("cal-residuals", cur && cur.residuals);
  $("cal-routines").replaceChildren(...routines.routines.map(r => el("li", {},
    el("span", {class: "name"}, `${r.name} — ${r.description.replace(/``/g, "")}`),
    el("button", {onclick: act(async ev => {
      ev.target.disabled = true;
      try { await api("POST", "/api/calibration/run", {routine: r.name}); notice(`Calibration ${r.name} stored.`, "info"); await loadCalibration(); }
      finally { ev.target.disabled = false; }
    })}, "Run"))));
  $("cal-history").replaceChildren(...cal.history.map(c => el("li", {},
    el("span", {class: "name"}, `#${c.id} ${c.method} ${new Date(c.time * 1000).toLocaleString()}`),
    cur && cur.id === c.id ? el("span", {class: "pill ok"}, "current")
      : el("button", {onclick: act(async () => { await api("POST", `/api/calibration/${c.id}/activate`); await loadCalibration(); })}, "Use"))));
  if (!cal.history.length) $("cal-history").replaceChildren(el("li", {class: "muted"}, "No result stored yet."));
}

// -- live events ------------------------------------------------------------------------------
function eventsURL(names) {
  const q = new URLSearchParams({events: names});
  if (apiKey) q.set("api_key", apiKey);
  return `/api/events?${q}`;
}

// -- notifications: in the page, and through the browser's Notification API once allowed ------
const NOTE = {pausedHere: 0, told: new Set()};
function toast(title, body, kind) {
  const t = el("div", {class: "toast " + kind, role: kind === "bad" ? "alert" : "status"},
    el("div", {}, el("b", {}, title), body || ""),
    el("button", {"aria-label": "dismiss", onclick: () => t.remove()}, "✕"));
  $("toasts").append(t);
  if (kind !== "bad") setTimeout(() => t.remove(), 20000);   // a failure stays until dismissed
}
function notifyJob(old, job) {
  if (!old || old.state === job.state) return;
  let title = null;
  if (job.state === "done" && ["printing", "paused"].includes(old.state)) title = `${job.name}: done`;
  else if (job.state === "failed" && ["printing", "paused", "slicing"].includes(old.state)) title = `${job.name}: failed`;
  else if (job.state === "paused" && old.state === "printing" && Date.now() - NOTE.pausedHere > 15000)
    title = `${job.name}: paused by the printer or the job`;
  if (title) tell(job, title, job.reason || (job.state === "done" ? "the print finished" : ""));
}
function tell(job, title, body) {
  const key = `${job.id}:${job.state}:${job.updated}`;
  if (NOTE.told.has(key)) return;
  NOTE.told.add(key);
  toast(title, body, job.state === "done" ? "ok" : "bad");
  NOTE.last = {title, body};   // for tests and people poking around
  if ("Notification" in window && Notification.permission === "granted") {
    try { new Notification(`c5xd — ${title}`, {body, tag: key}); } catch (e) { /* a page without the right: the toast says it */ }
  }
}
// What the events did not bring (the page was cut off, or an answer outran them): a job that
// ended, known before in another state, or new to the page and ended after its last contact
// (the daemon's clock: offset is daemon minus page, from the printer's status).
function notifyMissed(old, job, away, offset) {
  // a pause is told unless this page asked for it (as notifyJob does)
  const paused = job.state === "paused" && Date.now() - NOTE.pausedHere > 15000;
  if (!(["done", "failed"].includes(job.state) || paused) || (old && old.state === job.state)) return;
  const ended = (job.finished || job.updated || 0) * 1000 - offset;   // on the page's clock
  if (!old && !(away && ended >= away.since - 1000)) return;
  const when = ended ? ` at ${clock(ended)}` : "";
  const why = job.reason ? `: ${job.reason}` : "";
  const body = {done: `the print finished${when}`, failed: `it failed${when}${why}`,
                paused: `the printer or the job paused it${when}${why}`}[job.state];
  tell(job, `${job.name}: ${job.state}${away ? " while this page was away" : ""}`, body);
}
function renderNotifyButton() {
  const b = $("btn-notify");
  b.hidden = !("Notification" in window) || Notification.permission === "granted";
  if (!b.hidden && Notification.permission === "denied") { b.textContent = "Notifications blocked"; b.disabled = true; }
}
$("btn-notify").addEventListener("click", act(async () => { await Notification.requestPermission(); renderNotifyButton(); }));
renderNotifyButton();

function onJob(job) {
  const old = state.jobs.get(job.id);
  // An HTTP answer can arrive after the events that followed it: keep the newer job.
  if (old && old !== job && (old.updated || 0) > (job.updated || 0)) return;
  notifyJob(old, job);
  if (job.state === "slicing" && (!old || old.state !== "slicing")) state.sliceStart.set(job.id, Date.now());
  state.jobs.set(job.id, job);
  renderQueue();
  if (job.id === state.selected) renderJob();
}

const events = {src: null, seen: {}, removed: new Set()};
function connectEvents() {
  if (events.src) events.src.close();
  const src = events.src = new EventSource(eventsURL("job_changed,job_removed,queue_changed,printer_status,slicing_progress,print_progress,calibration_changed,calibration_progress,registration_progress,appkeys_changed"));
  const pill = $("events-pill");
  src.onopen = () => {
    src.wasOpen = true;
    conn.lastContact = Date.now();
    pill.textContent = "live"; pill.className = "pill ok";
    daemonBack(true);
    refresh().catch(e => notice(e.message));
  };
  src.onerror = () => {
    // the stream was the daemon's word until it broke: that is the last contact, and what
    // happened after it comes by the next look at the jobs
    if (src.wasOpen) { conn.lastContact = Date.now(); src.wasOpen = false; }
    conn.away = conn.away || {since: conn.lastContact || Date.now()};
    if (conn.daemon !== "lost") { pill.textContent = "reconnecting…"; pill.className = "pill warn"; }
    // an event stream cannot say why it failed: ask the API, which says so (a 401 asks for a
    // key; no answer at all shows the connection banner)
    api("GET", "/api/status").catch(() => {});
    if (src.readyState === EventSource.CLOSED) setTimeout(() => { if (events.src === src) connectEvents(); }, 2000);
  };
  // Every event counts per name, so an HTTP answer that left before it cannot overwrite it.
  const on = (name, fn) => src.addEventListener(name, e => {
    events.seen[name] = (events.seen[name] || 0) + 1;
    conn.lastContact = Date.now();
    const m = JSON.parse(e.data);
    fn(m.data, m.time);
  });
  on("printer_status", renderPrinter);
  on("queue_changed", renderQueue);
  on("job_changed", job => { job._event = events.seen.job_changed; onJob(job); });
  on("job_removed", d => {
    events.removed.add(d.id);
    state.jobs.delete(d.id);
    if (state.selected === d.id) { state.selected = null; renderJob(); jobView.clearMesh(); }
    renderQueue();
  });
  on("slicing_progress", d => {
    const job = state.jobs.get(d.id);
    if (!job) return;
    if (!state.sliceStart.has(d.id)) state.sliceStart.set(d.id, Date.now());
    job.progress = {...job.progress, slicing: d.progress};
    onJob(job);
  });
  on("print_progress", (d, time) => {
    const job = state.jobs.get(d.id);
    setLive(d.id, {...d, at: time});
    renderCardProgress();
    if (!job) return;
    job.progress = {...job.progress, line: d.line, total_lines: d.total_lines, fraction: d.progress};
    onJob(job);
  });
  on("appkeys_changed", d => renderAppKeys(d.requests, d.keys));
  on("calibration_progress", d => renderCalRun(d.running));
  // probing a job's part (its registration): how far, on the job's own line
  on("registration_progress", d => {
    if (state.selected === d.id) $("j-reason").textContent = `probing the part: ${d.probes} of ${d.of}`;
  });
  on("calibration_changed", () => { if (!$("tab-calibration").hidden) loadCalibration().catch(e => notice(e.message)); });
}

// the state folder's free space (GET /api/c5xd/server): a full disk refuses uploads (507)
async function renderDisk() {
  const disk = (await api("GET", "/api/c5xd/server")).disk;
  const mb = n => `${(n / 1e6).toFixed(n < 1e8 ? 1 : 0)} MB`;
  const low = disk.free_for_uploads < 50e6;
  $("p-disk").textContent = `${mb(disk.free)} free of ${mb(disk.total)}` +
    (low ? ` — ${mb(disk.free_for_uploads)} left for uploads` : "");
  $("p-disk").className = low ? "bad" : "";
}
setInterval(() => { if (conn.daemon !== "lost") renderDisk().catch(() => {}); }, 30000);

async function refresh() {
  // An answer older than an event must not overwrite what the event said: each part of the
  // answer is taken only if no event of its kind came while it was on its way (jobs one by
  // one, newest "updated" wins; a job removed meanwhile stays removed).
  const seen = name => events.seen[name] || 0;
  const before = {printer: seen("printer_status"), queue: seen("queue_changed"), jobs: seen("job_changed")};
  const removedBefore = events.removed.size;
  const [printer, queue, jobs] = await Promise.all([api("GET", "/api/c5xd/printer"), api("GET", "/api/queue"), api("GET", "/api/jobs")]);
  const removedSince = new Set([...events.removed].slice(removedBefore));
  const fresh = new Map();
  for (const j of jobs.jobs) {
    if (removedSince.has(j.id)) continue;
    const known = state.jobs.get(j.id);
    fresh.set(j.id, known && (known.updated || 0) > (j.updated || 0) ? known : j);
  }
  // a job an event brought in while the answer travelled is newer than the answer
  for (const [id, j] of state.jobs) if (!fresh.has(id) && (j._event || 0) > before.jobs) fresh.set(id, j);
  // the jobs that ended unseen are told now; an outage's "away" is over with this answer
  const away = conn.away, offset = printer.time ? printer.time * 1000 - Date.now() : 0;
  conn.away = null;
  for (const [id, j] of fresh) notifyMissed(state.jobs.get(id), j, away, offset);
  state.jobs = fresh;
  if (seen("printer_status") === before.printer) renderPrinter(printer); else renderPrinter(state.printer);
  renderDisk().catch(() => {});
  if (seen("queue_changed") === before.queue) renderQueue(queue); else renderQueue();
  if (!state.selected && printer.job) state.selected = printer.job.id;
  renderJob();
  loadHeaterHistory().catch(e => notice(`heater history: ${e.message}`));
  if (!state.machine) loadMachine().catch(e => notice(`machine: ${e.message}`));
  const keysBefore = seen("appkeys_changed");
  const appkeys = await api("GET", "/api/c5xd/appkeys");
  if (seen("appkeys_changed") === keysBefore) renderAppKeys(appkeys.requests, appkeys.keys);
}

for (const b of document.querySelectorAll(".viewbtns button"))
  b.addEventListener("click", () => state.views[b.dataset.view].look(b.dataset.look));

if (!jobView.ok) notice("This browser has no WebGL: the 3D preview and boundary drawing are off; the rest works.");
redrawBoundary();
connectEvents();

$("key-form").addEventListener("submit", ev => {
  ev.preventDefault();
  const key = $("key-input").value.trim();
  if (!key) return;
  localStorage.setItem(KEY_STORE, key);
  location.replace(location.pathname);   // start again, the key from storage, none in the URL
});
