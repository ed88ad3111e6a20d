// Entry point: the page modules and their routes, the safety bar (Start / Stop / E-STOP),
// notices, the token prompt, telemetry and the 3D view.
//
// E-STOP: the red button, or the Escape key from anywhere on the page (also while typing
// in a field, and while the embedded 3D view has the focus).
//
// A page module is a view object with `show(id)` (and `bind()`); to add one, add its nav
// link and its <section data-view="name"> to index.html and a line to ROUTES.

import { get, getToken, learnEstopUrl, setTokenPrompt, urgentEstop, urgentPost } from "./api.js";
import { startClinicIndicator } from "./clinic.js";
import { DeviceView } from "./device.js";
import { HistoryView } from "./history.js";
import { LiveLimitsView } from "./limits.js";
import { StatusView, Telemetry } from "./live.js";
import { PendulumView } from "./pendulum.js";
import { PatientsView } from "./patients.js";
import { loadPlotly, setSessionLive } from "./plots.js";
import { ProgressView } from "./progress.js";
import { RunView } from "./run.js";
import { loadVocabulary } from "./vocabulary.js";
import { SessionView } from "./session.js";
import { $, $$ } from "./util.js";
import { Viewer } from "./viewer.js";

export const ESTOP_KEY = "Escape";

const status = new StatusView();
let lastState = null;
let noticeTimer = null;
let noticeSession = null; // the session a notice speaks of (cleared when another one starts)
let estopUnreachable = false;

/**
 * The notice under the bar. `session`: the session it speaks of; a notice of another
 * session is cleared when a new session starts.
 */
function notify(message, { sticky = false, kind = "info", session = null } = {}) {
  const box = $("#notice");
  box.textContent = message;
  box.className = `banner banner-${kind}`;
  box.hidden = !message;
  noticeSession = session;
  clearTimeout(noticeTimer);
  if (!sticky && message) noticeTimer = setTimeout(() => (box.hidden = true), 8000);
}

function clearNoticeOfOtherSessions(id) {
  if (!$("#notice").hidden && noticeSession !== null && noticeSession !== id) notify("");
}

const run = new RunView({ notify });
const liveLimits = new LiveLimitsView({ notify, safetyNames: () => Object.keys(run.presets?.safety || {}) });
const historyView = new HistoryView();
const sessionView = new SessionView({ notify });
const deviceView = new DeviceView({ notify });
const pendulumView = new PendulumView({ notify });
const patientsView = new PatientsView({ notify });
const progressView = new ProgressView({ notify });
const viewer = new Viewer({ onEstop: (source) => estop(source) });

// One line per page module: the view, and the nav link it lights (its own by default).
const ROUTES = {
  run: { view: run },
  patients: { view: patientsView },
  progress: { view: progressView, nav: "patients" },
  history: { view: historyView },
  session: { view: sessionView, nav: "history" },
  device: { view: deviceView },
  pendulum: { view: pendulumView },
  population: { view: {} }, // web/population.js fills and loads its own section
};

// ------------------------------------------------------------------ E-STOP
let estopAttempts = 0;
let estopConfirmed = true;
let estopAlarmTimer = null;
const ESTOP_CONFIRM_MS = 1000; // no confirmation within this: the full-screen alarm

function estop(source, event = null) {
  const btn = $("#btn-estop");
  btn.classList.add("fired");
  setTimeout(() => btn.classList.remove("fired"), 600);
  const session = status.state?.session_id ?? null;
  notify(`E-STOP sent (${source}).`, { kind: "fault", sticky: true, session });
  estopAttempts = 0;
  estopConfirmed = false;
  const pressedAt = event ? event.timeStamp : performance.now();
  clearTimeout(estopAlarmTimer);
  estopAlarmTimer = setTimeout(() => {
    if (!estopConfirmed) showEstopAlarm();
  }, ESTOP_CONFIRM_MS);
  sendEstop(source, pressedAt, session);
}

/** Full screen: the stop was not confirmed; the therapist must use the hardware stop. */
function showEstopAlarm() {
  const alarm = $("#estop-alarm");
  $("#estop-alarm-text").textContent =
    "The server has not confirmed the E-STOP. Use the hardware stop on the orthosis now.";
  alarm.dataset.state = "unconfirmed";
  alarm.hidden = false;
  $("#estop-alarm-dismiss").focus();
}

function estopWasConfirmed(ms) {
  estopConfirmed = true;
  clearTimeout(estopAlarmTimer);
  const alarm = $("#estop-alarm");
  if (!alarm.hidden) {
    $("#estop-alarm-text").textContent = `The server confirmed the E-STOP ${Math.round(ms)} ms after it was pressed.`;
    alarm.dataset.state = "confirmed";
  }
}

// Fire-and-forget, outside the request queue; retried if the request did not get through.
function sendEstop(source, pressedAt, session) {
  estopAttempts += 1;
  urgentEstop()
    .then((res) => {
      // Measured by benchmarks/page_responsiveness.py: press -> the server's answer.
      performance.measure("estop", { start: pressedAt, end: performance.now() });
      if (res.ok) {
        estopWasConfirmed(performance.now() - pressedAt);
        estopUnreachable = false;
        notify(`E-STOP sent (${source}) — accepted by the server.`, { kind: "fault", session });
      } else if (res.status >= 500 && estopAttempts < 10) setTimeout(() => sendEstop(source, pressedAt, session), 100);
      else notify(`E-STOP answered HTTP ${res.status}: use the hardware stop.`, { kind: "fault", sticky: true, session });
    })
    .catch(() => {
      if (estopAttempts < 10) {
        notify("E-STOP request failed — retrying…", { kind: "fault", sticky: true, session });
        setTimeout(() => sendEstop(source, pressedAt, session), 100);
      } else {
        estopUnreachable = true;
        notify("E-STOP could not reach the server: use the hardware stop.", { kind: "fault", sticky: true, session });
      }
    });
}

// The e-stop listener's health: a restart (found dead or hung) is told, once each.
let listenerRestartsSeen = null;

async function checkEstopListener() {
  let health;
  try {
    health = await get("/api/health");
  } catch {
    return; // the connection banner tells of a lost server
  }
  const listener = health.estop_listener;
  if (!listener) return;
  const box = $("#estop-port-banner");
  if (listener.state !== "up") {
    box.textContent = `The e-stop port is ${listener.state} (${listener.last_problem}). E-STOP still goes through the main port.`;
    box.hidden = false;
    return; // told again, as restarted, once it is up
  }
  if (listenerRestartsSeen !== null && listener.restarts > listenerRestartsSeen) {
    box.textContent = `The e-stop port was restarted at ${new Date().toLocaleTimeString()} (${listener.last_problem}); it answers again.`;
    box.hidden = false;
    setTimeout(() => (box.hidden = true), 30000);
  } else if (listenerRestartsSeen === listener.restarts && /is (restarting|down)/.test(box.textContent)) {
    box.hidden = true;
  }
  listenerRestartsSeen = listener.restarts;
}

function estopKeyHandler(ev) {
  if (ev.key === ESTOP_KEY && !ev.repeat) {
    ev.preventDefault();
    estop("Esc key", ev);
  }
}

function bindEstop() {
  $("#btn-estop").addEventListener("click", (ev) => estop("button", ev));
  $("#estop-alarm-dismiss").addEventListener("click", () => ($("#estop-alarm").hidden = true));
  // Capture phase on window: no other handler can swallow the key first.
  window.addEventListener("keydown", estopKeyHandler, { capture: true });
  // A 3D view served from this page's own origin (a server without a view port): listen inside it.
  const frame = $("#viser-frame");
  frame.addEventListener("load", () => {
    try {
      frame.contentWindow.addEventListener("keydown", estopKeyHandler, { capture: true });
    } catch {
      /* another origin: its own script passes the key on (viser-embed.js) */
    }
  });
}

// ------------------------------------------------------------- Start / Stop
const RUNNING = new Set(["running", "stopping"]);

async function start() {
  if (currentRoute().view !== "run") {
    // Never start from a page where the settings are not in view.
    location.hash = "#/run";
    notify("Check the session settings, then press Start again.");
    return;
  }
  if (status.connected && RUNNING.has(status.state?.state)) {
    notify(`Not started: session ${status.state.session_id} is running; stop it first.`, { kind: "warn", sticky: true });
    return;
  }
  await guardedStart(() => run.start());
}

async function guardedStart(starter) {
  const btn = $("#btn-start");
  btn.disabled = true;
  status.setStarting(true);
  try {
    const session = await starter();
    if (session) began(session);
  } finally {
    status.setStarting(false);
    btn.disabled = false;
  }
}

/** A session this page started: it is the current one; what spoke of the last one goes. */
function began(session) {
  $("#last-session").hidden = true;
  clearNoticeOfOtherSessions(session.id);
  status.setSession(session);
  status.update({ state: "running", session_id: session.id, reason: "", ending: null, exercise_end_t_s: null, t_s: null });
}

async function stop() {
  const s = status.state;
  const id = s?.session_id;
  if (status.connected && !RUNNING.has(s?.state)) {
    notify(id ? `No session is running (session #${id} has already ended).` : "No session is running.");
    return;
  }
  if (!id) {
    notify("No session is known to this page.");
    return;
  }
  urgentPost(`/api/sessions/${id}/stop`)
    .then((res) => {
      if (res.ok) notify(`Stop requested for session #${id}: the leg is brought to rest.`, { session: id });
      else if (res.status === 409) notify(`No session is running (session #${id} has already ended).`);
      else notify(`Stop was refused (HTTP ${res.status}): press E-STOP.`, { kind: "fault", sticky: true });
    })
    .catch(() => notify("Stop request failed: press E-STOP.", { kind: "fault", sticky: true }));
}

// ---------------------------------------------------------------- telemetry
let sessionSeq = 0;
let sessionLoading = null; // the id whose record is being fetched

function onState(msg) {
  const prev = lastState;
  lastState = msg;
  if (msg.session_id && msg.session_id !== status.session?.id && msg.session_id !== sessionLoading) {
    loadSession(msg.session_id);
  }
  if (prev && msg.session_id !== prev.session_id && RUNNING.has(msg.state)) clearNoticeOfOtherSessions(msg.session_id);
  setSessionLive(RUNNING.has(msg.state));
  status.update(msg);
  liveLimits.track(msg);
  const was = prev && RUNNING.has(prev.state);
  if (was && !RUNNING.has(msg.state) && prev.session_id) sessionEnded(prev.session_id);
  // A page too busy to read every message is sent the newest state only: a short session
  // may have begun and ended between two of its messages, unseen running.
  else if (prev && msg.ending && msg.session_id && msg.session_id !== prev.session_id) sessionEnded(msg.session_id);
}

async function loadSession(id) {
  const seq = ++sessionSeq;
  sessionLoading = id;
  try {
    const session = await get(`/api/sessions/${id}`);
    if (seq === sessionSeq) status.setSession(session);
  } catch {
    /* shown without patient and exercise; tried again with the next message */
  } finally {
    if (seq === sessionSeq) sessionLoading = null;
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
    showEnding(s);
    run.loadSubjects().catch(() => {}); // the patient's last session (and "Use last session's settings")
    if (currentRoute().view === "history") historyView.load().catch(() => {});
  } catch {
    /* the next status refresh shows the state anyway */
  }
}

/** How the last session ended, with its reason in words (one look per ending kind). */
function showEnding(s) {
  const p = $("#last-session");
  const e = s.ending || { kind: s.status, title: s.status, detail: s.reason };
  p.replaceChildren();
  p.className = "last-session";
  p.dataset.ending = e.kind;
  const link = document.createElement("a");
  link.href = `#/session/${s.id}`;
  link.textContent = `Session #${s.id}`;
  p.append(link, ` — ${e.title}${e.detail ? `: ${e.detail}` : ""}. `);
  const notes = document.createElement("a");
  notes.href = `#/session/${s.id}`;
  notes.textContent = "Write the note";
  p.append(notes);
  p.hidden = false;
}

let wasLost = false;

async function onConnection(connected, everConnected) {
  const conn = $("#conn");
  conn.className = `conn ${connected ? "conn-ok" : "conn-lost"}`;
  conn.textContent = connected ? "live" : everConnected ? "connection lost — reconnecting" : "no connection — retrying";
  $("#conn-banner").hidden = connected;
  status.setConnected(connected);
  if (!connected) {
    wasLost = everConnected;
    return;
  }
  if (!wasLost) return;
  wasLost = false;
  // Back after a loss (perhaps a server restart): relearn the ports, reload the 3D view.
  if (estopUnreachable || /could not reach|request failed/.test($("#notice").textContent)) {
    estopUnreachable = false;
    notify(`Connection back at ${new Date().toLocaleTimeString()}: the state shown is the server's again.`, { kind: "warn" });
  }
  run.reconnected();
  await learnEstopUrl();
  try {
    const [health, st] = await Promise.all([get("/api/health"), get("/api/status")]);
    viewer.update(health, st, { reload: true });
  } catch {
    /* the next reconnection tries again */
  }
}

// ------------------------------------------------------------------- token
function tokenPrompt(message) {
  const dialog = $("#token-dialog");
  const input = $("#token-input");
  $("#token-error").textContent = message || "";
  input.value = "";
  return new Promise((resolve) => {
    dialog.addEventListener("close", () => resolve(dialog.returnValue === "ok" && input.value ? input.value : null), { once: true });
    dialog.returnValue = "";
    // Not modal: the E-STOP button stays usable while the prompt is open.
    dialog.show();
    input.focus();
  });
}

// ------------------------------------------------------------------ routing
function currentRoute() {
  const [view, id] = location.hash.replace(/^#\/?/, "").split("/");
  if (ROUTES[view] && (id || !["session", "progress"].includes(view))) return { view, id };
  return { view: "run" };
}

async function route() {
  const r = currentRoute();
  const nav = ROUTES[r.view].nav || r.view;
  for (const v of $$(".view")) v.hidden = v.dataset.view !== r.view;
  for (const a of $$("[data-nav]")) {
    if (a.dataset.nav === nav) a.setAttribute("aria-current", "page");
    else a.removeAttribute("aria-current");
  }
  status.setScope(r);
  if (r.view !== "run" && document.body.classList.contains("patient-view")) togglePatientView();
  try {
    await ROUTES[r.view].view.show?.(r.id);
  } catch (err) {
    notify(`Could not load: ${err.message}`, { kind: "fault", sticky: true });
  }
}

function togglePatientView() {
  const on = document.body.classList.toggle("patient-view");
  $("#btn-patient-view").setAttribute("aria-pressed", String(on));
  $("#btn-patient-view").textContent = on ? "Back to the dashboard" : "Patient view";
}

// --------------------------------------------------------------------- init
async function init() {
  setTokenPrompt(tokenPrompt);
  bindEstop();
  learnEstopUrl();
  checkEstopListener();
  setInterval(checkEstopListener, 5000);
  $("#btn-start").addEventListener("click", start);
  $("#btn-stop").addEventListener("click", stop);
  $("#btn-patient-view").addEventListener("click", togglePatientView);
  $("#run-form").addEventListener("submit", (ev) => {
    ev.preventDefault();
    start();
  });
  for (const { view } of Object.values(ROUTES)) view.bind?.();
  liveLimits.bind();
  run.onSubjectsChanged = (subjects) => historyView.setSubjects(subjects);
  patientsView.onChanged = () => run.loadSubjects().catch(() => {});
  window.addEventListener("hashchange", route);
  try {
    await loadVocabulary(); // first API call: a server with a token asks for it here
    await run.init();
  } catch (err) {
    notify(`Could not load the configuration: ${err.message}`, { kind: "fault", sticky: true });
  }
  new Telemetry({ onState, onTiming: (t) => status.updateTiming(t), onConnection }).start();
  await route();
  startClinicIndicator();
  document.documentElement.dataset.ready = "true";
  performance.mark("orthosis-ready");
  // After the page is ready: the plot library (once no session is live), then the 3D view.
  loadPlotly();
  try {
    const [health, st] = await Promise.all([get("/api/health"), get("/api/status")]);
    if (!lastState) setSessionLive(RUNNING.has(st.state));
    viewer.init(health, st);
  } catch {
    viewer.init(null, null);
  }
}

init();
