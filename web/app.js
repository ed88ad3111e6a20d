// Entry point: routing, the safety bar (Start / Stop / E-STOP), token prompt, telemetry.
//
// E-STOP: the red button, or the Escape key from anywhere on the page (also while typing
// in a field, and while the embedded 3D view has the focus).

import { get, getToken, learnEstopUrl, setTokenPrompt, urgentEstop, urgentPost } from "./api.js";
import { startClinicIndicator } from "./clinic.js";
import { DeviceView } from "./device.js";
import { HistoryView, SessionView } from "./history.js";
import { LiveLimitsView } from "./limits.js";
import { StatusView, Telemetry } from "./live.js";
import { RunView } from "./run.js";
import { $, $$ } from "./util.js";

export const ESTOP_KEY = "Escape";

const status = new StatusView();
let lastState = null;
let noticeTimer = null;

function notify(message, { sticky = false, kind = "info" } = {}) {
  const box = $("#notice");
  box.textContent = message;
  box.className = `banner banner-${kind}`;
  box.hidden = !message;
  clearTimeout(noticeTimer);
  if (!sticky && message) noticeTimer = setTimeout(() => (box.hidden = true), 8000);
}

const run = new RunView({ notify });
const liveLimits = new LiveLimitsView({ notify, safetyNames: () => Object.keys(run.presets?.safety || {}) });
const historyView = new HistoryView();
const sessionView = new SessionView({ notify });
const deviceView = new DeviceView({ notify });

// ------------------------------------------------------------------ E-STOP
let estopAttempts = 0;

function estop(source) {
  const btn = $("#btn-estop");
  btn.classList.add("fired");
  setTimeout(() => btn.classList.remove("fired"), 600);
  notify(`E-STOP sent (${source}).`, { kind: "fault" });
  estopAttempts = 0;
  sendEstop(source);
}

// Fire-and-forget, outside the request queue; retried if the request did not get through.
function sendEstop(source) {
  estopAttempts += 1;
  urgentEstop()
    .then((res) => {
      if (res.ok) notify(`E-STOP sent (${source}) — accepted by the server.`, { kind: "fault" });
      else if (res.status >= 500 && estopAttempts < 10) setTimeout(() => sendEstop(source), 100);
      else notify(`E-STOP answered HTTP ${res.status}: use the hardware stop.`, { kind: "fault", sticky: true });
    })
    .catch(() => {
      if (estopAttempts < 10) {
        notify("E-STOP request failed — retrying…", { kind: "fault", sticky: true });
        setTimeout(() => sendEstop(source), 100);
      } else {
        notify("E-STOP could not reach the server: use the hardware stop.", { kind: "fault", sticky: true });
      }
    });
}

function estopKeyHandler(ev) {
  if (ev.key === ESTOP_KEY && !ev.repeat) {
    ev.preventDefault();
    estop("Esc key");
  }
}

function bindEstop() {
  $("#btn-estop").addEventListener("click", () => estop("button"));
  // Capture phase on window: no other handler can swallow the key first.
  window.addEventListener("keydown", estopKeyHandler, { capture: true });
  // The viser iframe is same-origin: listen there too, so the key works while it has focus.
  const frame = $("#viser-frame");
  frame.addEventListener("load", () => {
    if (frame.getAttribute("src") === "/viser/") frame.dataset.loaded = "true";
    try {
      frame.contentWindow.addEventListener("keydown", estopKeyHandler, { capture: true });
    } catch {
      /* cross-origin: the key works once the focus is back on the page */
    }
  });
}

// ------------------------------------------------------------- Start / Stop
async function start() {
  if (currentRoute().view !== "run") {
    // Never start from a page where the settings are not in view.
    location.hash = "#/run";
    notify("Check the session settings, then press Start again.");
    return;
  }
  const btn = $("#btn-start");
  btn.disabled = true;
  try {
    const session = await run.start();
    if (session) {
      $("#last-session").hidden = true;
      status.update({ state: "running", session_id: session.id, reason: "" });
    }
  } finally {
    btn.disabled = false;
  }
}

async function stop() {
  let id = status.state?.session_id;
  if (!id) {
    try {
      id = (await (await fetch("/api/status", { credentials: "same-origin", headers: token() })).json()).session_id;
    } catch {
      id = null;
    }
  }
  if (!id) {
    notify("No session is running.");
    return;
  }
  urgentPost(`/api/sessions/${id}/stop`)
    .then((res) => notify(res.ok ? `Stop requested for session ${id}.` : `Stop answered HTTP ${res.status}.`))
    .catch(() => notify("Stop request failed: press E-STOP.", { kind: "fault", sticky: true }));
}

function token() {
  const t = getToken();
  return t ? { Authorization: `Bearer ${t}` } : {};
}

// ---------------------------------------------------------------- telemetry
function onState(msg) {
  const prev = lastState;
  lastState = msg;
  status.update(msg);
  liveLimits.track(msg);
  const was = prev && (prev.state === "running" || prev.state === "stopping");
  const now = msg.state;
  if (was && now !== "running" && now !== "stopping" && prev.session_id) {
    sessionEnded(prev.session_id);
  }
}

async function sessionEnded(id) {
  try {
    let s = await get(`/api/sessions/${id}`);
    // The record is finalised just after the loop ends: give it a moment.
    for (let i = 0; i < 10 && s.status === "running"; i += 1) {
      await new Promise((r) => setTimeout(r, 200));
      s = await get(`/api/sessions/${id}`);
    }
    const p = $("#last-session");
    p.replaceChildren();
    p.className = `last-session status-${s.status}`;
    const link = document.createElement("a");
    link.href = `#/session/${id}`;
    link.textContent = `Session #${id}`;
    p.append(link, ` ended: ${s.status}${s.reason ? ` — ${s.reason}` : ""}.`);
    p.hidden = false;
    if (currentRoute().view === "history") historyView.load().catch(() => {});
  } catch {
    /* the next status refresh shows the state anyway */
  }
}

function onConnection(connected, everConnected) {
  const conn = $("#conn");
  conn.className = `conn ${connected ? "conn-ok" : "conn-lost"}`;
  conn.textContent = connected ? "live" : everConnected ? "connection lost — reconnecting" : "no connection — retrying";
  $("#conn-banner").hidden = connected;
}

// ------------------------------------------------------------------- token
function tokenPrompt(message) {
  const dialog = $("#token-dialog");
  const input = $("#token-input");
  $("#token-error").textContent = message || "";
  input.value = "";
  return new Promise((resolve) => {
    dialog.addEventListener(
      "close",
      () => resolve(dialog.returnValue === "ok" && input.value ? input.value : null),
      { once: true },
    );
    dialog.returnValue = "";
    // Not modal: the E-STOP button stays usable while the prompt is open.
    dialog.show();
    input.focus();
  });
}

// ------------------------------------------------------------------ routing
function currentRoute() {
  const h = location.hash.replace(/^#\/?/, "");
  const [view, id] = h.split("/");
  if (view === "session" && id) return { view: "session", id };
  if (view === "history") return { view: "history" };
  if (view === "device") return { view: "device" };
  return { view: "run" };
}

async function route() {
  const r = currentRoute();
  for (const v of $$(".view")) v.hidden = v.dataset.view !== r.view;
  for (const a of $$("[data-nav]")) {
    const on = a.dataset.nav === r.view || (r.view === "session" && a.dataset.nav === "history");
    if (on) a.setAttribute("aria-current", "page");
    else a.removeAttribute("aria-current");
  }
  try {
    if (r.view === "history") await historyView.load();
    if (r.view === "session") await sessionView.show(r.id);
    if (r.view === "device") await deviceView.show();
  } catch (err) {
    notify(`Could not load: ${err.message}`, { kind: "fault", sticky: true });
  }
}

// The embedded viser view, unless the server runs without it (`--no-viewer`) or the
// user switched it off.
//
// The viser client renders WebGL on the main thread of its document. As a same-origin
// iframe (needed: it must send the login cookie, and viser's WebSocket worker does not
// run in a sandboxed frame) it shares the page's main thread: on a machine without GPU
// (software WebGL) loading it can stall the page for seconds, E-STOP included. The
// "3D view" switch turns it off; the setting is kept in localStorage.
const VIEW_KEY = "orthosis_3d_view";
let viewerInfo = null;

async function showViewer() {
  try {
    viewerInfo = (await get("/api/status")).viewer || null;
  } catch {
    /* unknown: try to show it anyway */
  }
  const toggle = $("#viser-toggle");
  toggle.checked = localStorage.getItem(VIEW_KEY) !== "off";
  toggle.addEventListener("change", () => {
    localStorage.setItem(VIEW_KEY, toggle.checked ? "on" : "off");
    applyViewer();
  });
  applyViewer();
}

function applyViewer() {
  const frame = $("#viser-frame");
  const note = $("#viser-note");
  const on = $("#viser-toggle").checked;
  note.hidden = true;
  if (viewerInfo && viewerInfo.enabled === false) {
    frame.hidden = true;
    $("#viser-toggle").disabled = true;
    note.textContent = "The 3D view is switched off on this server (orthosis serve --no-viewer).";
    note.hidden = false;
    return;
  }
  if (viewerInfo && viewerInfo.warning) {
    note.textContent = viewerInfo.warning;
    note.hidden = false;
  }
  frame.hidden = !on;
  const want = on ? "/viser/" : "about:blank";
  if (frame.getAttribute("src") !== want) {
    delete frame.dataset.loaded;
    frame.src = want;
  }
}

// --------------------------------------------------------------------- init
async function init() {
  setTokenPrompt(tokenPrompt);
  bindEstop();
  learnEstopUrl();
  $("#btn-start").addEventListener("click", start);
  $("#btn-stop").addEventListener("click", stop);
  $("#run-form").addEventListener("submit", (ev) => {
    ev.preventDefault();
    start();
  });
  historyView.bind();
  sessionView.bind();
  deviceView.bind();
  liveLimits.bind();
  run.onSubjectsChanged = (subjects) => historyView.setSubjects(subjects);
  window.addEventListener("hashchange", route);
  route();
  try {
    await run.init();
  } catch (err) {
    notify(`Could not load the configuration: ${err.message}`, { kind: "fault", sticky: true });
  }
  new Telemetry({ onState, onTiming: (t) => status.updateTiming(t), onConnection }).start();
  await showViewer();
  startClinicIndicator();
  document.documentElement.dataset.ready = "true";
}

init();
